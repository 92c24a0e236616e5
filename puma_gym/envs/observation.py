"""The observation of ``Puma560Avoid-v0``: its blocks, their scales and the decoder.

One home for the layout (which block sits where), the scale each block is divided by, and
the inverse a controller needs (:func:`decode_observation`); the single env, the batched
env, the baselines and the leaderboard all read it from here.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from puma_gym.envs import scenario as sc
from puma_gym.plant.base import Plant
from puma_gym.robot.kinematics import reach_bound, task_dim
from puma_gym.robot.params import LINK_CAPSULE_RADIUS
from puma_gym.task.obstacle import MAX_OBSTACLE_SPEED
from puma_gym.task.trajectory import Trajectory

__all__ = [
    "ObservationLayout",
    "StateDecoder",
    "decode_observation",
    "observation_divisor",
    "error_scales",
    "TASK_INDEX",
    "observation_table",
    "env_spaces",
    "observation_bounds",
    "ANGLE_RATE_BOUND",
]

# Observation scales: each block is divided by its scale so that typical values are O(1).
Q_SCALE = np.pi  # rad
QD_SCALE = 2.0  # rad/s, PUMA joint speeds are at most ~2-4 rad/s
POS_ERROR_SCALE = 1.0e-3  # m: errors are reported in mm
ANGLE_ERROR_SCALE = 1.0e-2  # rad (~0.57 deg)
POS_ERROR_RATE_SCALE = 1.0e-2  # m/s
ANGLE_ERROR_RATE_SCALE = 1.0e-1  # rad/s
POSITION_SCALE = 1.0  # m, desired positions and the obstacle centre
ANGLE_SCALE = np.pi  # rad, desired angles
DISTANCE_SCALE = 0.4  # m, D2, D3 (= the thesis influence distance D0) and clearances
PAYLOAD_SCALE = 300.0  # N
VELOCITY_SCALE = 0.3  # m/s, the obstacle velocity (task.obstacle.MAX_OBSTACLE_SPEED)

TASK_INDEX: dict[str, list[int]] = {
    "thesis": [0, 1, 2, 3, 4],
    "vertical_free": [0, 1, 2, 4, 5],
    "position": [0, 1, 2],
}
"""Which of the trajectory's (x, y, z, alpha, beta, gamma) each task tracks."""


@dataclass(frozen=True)
class ObservationLayout:
    """Index ranges of the observation blocks for a task of dimension ``m``; ``moving``
    (an env with ``moving_obstacle=True``) adds the obstacle velocity after its centre."""

    m: int
    moving: bool = False

    @property
    def blocks(self) -> list[tuple[str, int]]:
        m = self.m
        velocity = [("obstacle_velocity", 3)] if self.moving else []
        return [
            ("q", 6),
            ("qd", 6),
            ("task_error", m),
            ("task_error_rate", m),
            ("task_desired", m),
            ("obstacle_centre", 3),
            *velocity,
            ("distances", 2),
            ("clearance", 2),
            ("phase", 1),
            ("payload", 1),
        ]

    @property
    def size(self) -> int:
        return sum(n for _, n in self.blocks)

    def slices(self) -> dict[str, slice]:
        out, i = {}, 0
        for name, n in self.blocks:
            out[name] = slice(i, i + n)
            i += n
        return out


def _s(x: float) -> str:
    return "pi" if x == np.pi else f"{x:g}"


_BLOCK_DOC = {
    "q": ("joint angles (rad)", _s(Q_SCALE)),
    "qd": ("joint velocities (rad/s)", _s(QD_SCALE)),
    "task_error": (
        "X_d - X: position (m), angles (rad)",
        f"{_s(POS_ERROR_SCALE)} m, {_s(ANGLE_ERROR_SCALE)} rad",
    ),
    "task_error_rate": (
        "Xd_dot - J qd",
        f"{_s(POS_ERROR_RATE_SCALE)} m/s, {_s(ANGLE_ERROR_RATE_SCALE)} rad/s",
    ),
    "task_desired": ("X_d", f"{_s(POSITION_SCALE)} m, {_s(ANGLE_SCALE)} rad"),
    "obstacle_centre": ("base frame (m), at the current time", _s(POSITION_SCALE)),
    "obstacle_velocity": (
        "base frame (m/s); only with moving_obstacle=True", f"{_s(VELOCITY_SCALE)} m/s"
    ),
    "distances": ("thesis D2, D3 (m)", _s(DISTANCE_SCALE)),
    "clearance": ("capsule-sphere clearance of links 2, 3 (m)", _s(DISTANCE_SCALE)),
    "phase": ("t / duration", "1"),
    "payload": ("nominal payload weight (N)", _s(PAYLOAD_SCALE)),
}
"""Content and scale of each block, for :func:`observation_table`."""


def observation_table() -> str:
    """The Markdown table of the blocks (the env docstring's), from the scales above."""
    lines = ["| block | size | content | scale (divided by) |", "|---|---|---|---|"]
    layout = ObservationLayout(0, moving=True)  # sizes that depend on m print as m
    for name, n in layout.blocks:
        content, scale = _BLOCK_DOC[name]
        lines.append(f"| {name} | {n if n else 'm'} | {content} | {scale} |")
    return "\n".join(lines)


def error_scales(task: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The divisors of the task error (m, rad) and of its rate (m/s, rad/s) for ``task``."""
    m = task_dim(task)
    err = np.array([POS_ERROR_SCALE] * 3 + [ANGLE_ERROR_SCALE] * (m - 3))
    rate = np.array([POS_ERROR_RATE_SCALE] * 3 + [ANGLE_ERROR_RATE_SCALE] * (m - 3))
    return err, rate


def observation_divisor(
    task: str, duration: float, moving: bool = False
) -> NDArray[np.float64]:
    """One divisor per observation entry, in the layout's order (the phase block is t over
    the trajectory's ``duration`` in s; ``moving``: the layout with the obstacle velocity):
    the env divides the raw values once (IEEE division per entry gives the same bits as
    dividing block by block)."""
    m = task_dim(task)
    err, rate = error_scales(task)
    return np.concatenate(
        [
            np.full(6, Q_SCALE),
            np.full(6, QD_SCALE),
            err,
            rate,
            np.array([POSITION_SCALE] * 3 + [ANGLE_SCALE] * (m - 3)),
            np.full(3, POSITION_SCALE),
            np.full(3 if moving else 0, VELOCITY_SCALE),
            np.full(4, DISTANCE_SCALE),
            [duration, PAYLOAD_SCALE],
        ]
    )


ANGLE_RATE_BOUND = 1.0e6
"""rad/s: the Euler-angle entries of ``task_error_rate`` are saturated at +-this bound.

The only observed quantity that the physics does not bound: Euler rates are E^-1 w, and
E^-1 grows as 1/|sin(beta)| near the ZYZ singularity. Every other block has a bound the
env guarantees (:func:`observation_bounds`); with |qd| < ``Plant.DIVERGENCE_BOUND`` the
angular velocity is below 6e4 rad/s, so the saturation acts only within |sin(beta)| < 0.06
at that (divergent) speed, and within 1e-6 of the singularity at 1 rad/s: in no state a
controlled run reaches (the thesis path keeps beta near pi/2)."""


def observation_bounds(
    task: str,
    moving: bool,
    trajectory: Trajectory,
    tool_length: float,
    control_dt: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The declared (low, high) of every observation entry, scaled like the observation.

    Each bound is one the env guarantees (raw units; ``R`` = :func:`reach_bound`, the
    largest distance from the base origin to any point of the arm or the tool):

    * q, qd: +-``Plant.DIVERGENCE_BOUND`` (rad, rad/s): a state beyond it ends the
      episode as diverged and the last state within it is observed;
    * task error: position +-(R + the trajectory's |X_d|), angles wrapped to [-pi, pi];
    * task error rate: position +-(|Xd_dot| + 6 * 2R * the qd bound) (a column of J_v is
      z_j x (p - o_j), at most 2R long); Euler angles +-:data:`ANGLE_RATE_BOUND`
      (saturated: the one block the physics does not bound);
    * X_d: the trajectory's :meth:`~puma_gym.task.trajectory.Trajectory.extents`;
    * obstacle centre: the workspace (``scenario.WORKSPACE_HALF_WIDTH``, validated for
      every centre; a moving centre checked every ``PATH_CHECK_DT`` s may pass it between
      checks by its speed times that step, and runs up to one control step past the end);
      velocity: ``MAX_OBSTACLE_SPEED`` (+ 1e-9 m/s for the accepted tolerance and
      rounding) per axis;
    * D2, D3: R + |centre| (both points are in those balls); clearances: at least minus
      (largest radius + largest capsule radius), at most D;
    * phase: [0, 1 + control_dt / duration] (the last step ends before duration + dt/2);
    * payload: ``scenario.PAYLOAD_BOUNDS``.
    """
    m = task_dim(task)
    reach = reach_bound(tool_length)
    q_bound = float(Plant.DIVERGENCE_BOUND)
    xd_abs, xd_dot_abs = trajectory.extents()
    idx = TASK_INDEX[task]
    xd_abs, xd_dot_abs = xd_abs[idx], xd_dot_abs[idx]
    centre = sc.WORKSPACE_HALF_WIDTH + MAX_OBSTACLE_SPEED * (sc.PATH_CHECK_DT + control_dt)
    distance = reach + math.sqrt(3.0) * centre
    deepest = sc.OBSTACLE_RADIUS_BOUNDS[1] + max(LINK_CAPSULE_RADIUS.values())
    err = np.concatenate([reach + xd_abs[:3], np.full(m - 3, np.pi)])
    rate = np.concatenate(
        [xd_dot_abs[:3] + 6.0 * 2.0 * reach * q_bound, np.full(m - 3, ANGLE_RATE_BOUND)]
    )
    high = np.concatenate(
        [
            np.full(12, q_bound),
            err,
            rate,
            xd_abs,
            np.full(3, centre),
            # (a path is accepted up to MAX_OBSTACLE_SPEED + 1e-12, plus rounding)
            np.full(3 if moving else 0, MAX_OBSTACLE_SPEED + 1e-9),
            np.full(4, distance),
            [trajectory.duration + control_dt, sc.PAYLOAD_BOUNDS[1]],
        ]
    )
    low = -high
    n_before = 12 + 3 * m + 3 + (3 if moving else 0)
    low[n_before : n_before + 2] = 0.0  # D2, D3
    low[n_before + 2 : n_before + 4] = -deepest  # clearances
    low[-2:] = 0.0  # t, payload
    div = observation_divisor(task, trajectory.duration, moving)
    return low / div, high / div


def env_spaces(
    task: str,
    moving: bool,
    trajectory: Trajectory,
    tool_length: float,
    control_dt: float,
    dtype: str = "float64",
) -> tuple[spaces.Box, spaces.Box]:
    """The single env's observation space (the layout of ``task``, ``dtype``, within
    :func:`observation_bounds`; ``moving``: with the obstacle velocity) and action space
    (6 entries in [-1, 1], float32); the batched env batches these. In float32 the bounds
    are rounded to nearest like the values, so a value within them stays within them."""
    low, high = observation_bounds(task, moving, trajectory, tool_length, control_dt)
    dt = np.dtype(dtype)
    obs = spaces.Box(low.astype(dt), high.astype(dt), dtype=dt)
    return obs, spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)


@functools.cache
def _decode_plans(m: int) -> dict[int, tuple[bool, dict[str, slice], NDArray[np.float64]]]:
    """Observation size -> (moving layout?, block slices, per-entry decode scale) for a task
    of dimension ``m``: computed once per ``m`` (a policy decodes every step; the layout
    never changes). The scale is that of each entry the decoder reads (1 elsewhere; the
    phase's, the trajectory's duration, is applied by the caller). Read-only: callers
    must not modify what is returned."""
    plans = {}
    for mv in (False, True):
        layout = ObservationLayout(m, mv)
        s = layout.slices()
        scale = np.ones(layout.size)
        for name, value in (
            ("q", Q_SCALE),
            ("qd", QD_SCALE),
            ("obstacle_centre", POSITION_SCALE),
            ("payload", PAYLOAD_SCALE),
        ):
            scale[s[name]] = value
        if mv:
            scale[s["obstacle_velocity"]] = VELOCITY_SCALE
        scale.flags.writeable = False
        plans[layout.size] = (mv, s, scale)
    return plans


def decode_observation(obs: NDArray[np.float64], task: str, duration: float) -> dict[str, Any]:
    """Joint state (rad, rad/s), time (s), obstacle centre (m), obstacle velocity (m/s;
    zero in the layout without it) and nominal payload (N) from an observation of a
    ``task`` env whose trajectory lasts ``duration`` seconds. Both layouts are read (that
    of ``moving_obstacle=True`` is 3 entries longer, so the size tells them apart).
    The arrays are views of one fresh array (one multiplication: a policy decodes every
    step), each entry the same product as ``obs[block] * SCALE``."""
    obs = np.asarray(obs, dtype=np.float64)
    plans = _decode_plans(task_dim(task))
    if obs.ndim != 1 or obs.shape[0] not in plans:
        raise ValueError(
            f"observation must have shape ({min(plans)},) or ({max(plans)},) (moving "
            f"obstacle) for task {task!r}, got {obs.shape}"
        )
    moving, s, scale = plans[obs.shape[0]]
    raw = obs * scale
    return {
        "q": raw[s["q"]],
        "qd": raw[s["qd"]],
        "t": float(obs[s["phase"].start]) * duration,
        "obstacle_centre": raw[s["obstacle_centre"]],
        "obstacle_velocity": raw[s["obstacle_velocity"]] if moving else np.zeros(3),
        "payload": float(raw[s["payload"].start]),
    }


class StateDecoder:
    """:func:`decode_observation`'s joint state, time, obstacle centre and payload as a
    tuple, for the observations of a ``task`` env: ``decoder(obs, duration) -> (q, qd, t,
    obstacle_centre, payload)`` (rad, rad/s, s, m, N; ``duration``: the trajectory's, s),
    each value the same bits as decode_observation's (the same products, views of one
    fresh array). For a policy that decodes every step: the layouts are looked up once
    and no dict is built. ``obs`` must be a float64 array (``np.asarray(obs, float64)``);
    a wrong shape raises decode_observation's ``ValueError``."""

    def __init__(self, task: str) -> None:
        self.task = task
        self._plans = {
            size: (scale, s["q"], s["qd"], s["phase"].start, s["obstacle_centre"],
                   s["payload"].start)
            for size, (_, s, scale) in _decode_plans(task_dim(task)).items()
        }  # fmt: skip

    def __call__(
        self, obs: NDArray[np.float64], duration: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], float, NDArray[np.float64], float]:
        plan = self._plans.get(obs.shape[0]) if obs.ndim == 1 else None
        if plan is None:
            decode_observation(obs, self.task, duration)  # raises its shape error
            raise AssertionError("unreachable: decode_observation accepted the shape")
        scale, s_q, s_qd, i_phase, s_centre, i_payload = plan
        raw = obs * scale
        return (
            raw[s_q], raw[s_qd], float(obs[i_phase]) * duration, raw[s_centre],
            float(raw[i_payload]),
        )  # fmt: skip
