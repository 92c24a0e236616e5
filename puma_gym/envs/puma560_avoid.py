"""``Puma560Avoid-v0``: PUMA 560 task tracking with fixed-obstacle avoidance.

The environment is thin glue: a plant (:mod:`puma_gym.plant`), the reference trajectory
(:mod:`puma_gym.task.trajectory`), the obstacle and its distances
(:mod:`puma_gym.task.obstacle`) and, in self-motion mode, a thesis control stack
(:mod:`baselines.stack`). See :class:`Puma560AvoidEnv` for the documentation page.
"""

from __future__ import annotations

import difflib
import inspect
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from puma_gym.plant import make_plant
from puma_gym.plant.base import Plant, PlantDiverged, validate_dt, validate_payload
from puma_gym.robot import params
from puma_gym.robot.ik import IKBranch, ik_pose
from puma_gym.robot.kinematics import (
    TASKS,
    euler_to_rotation,
    frames,
    task_coordinates_from_frames,
    task_dim,
    task_jacobian_from_frames,
    wrap_angle,
)
from puma_gym.robot.params import LINK_CAPSULE_RADIUS, TORQUE_LIMITS, validate_tool_length
from puma_gym.task.obstacle import Obstacle, capsule_clearance, link_distances
from puma_gym.task.trajectory import (
    ReachabilityReport,
    Trajectory,
    check_reachable,
    joint_path,
    load_trajectory,
    thesis_trajectory,
)

__all__ = [
    "Puma560AvoidEnv",
    "make_env",
    "ACTION_MODES",
    "PLANTS",
    "REFERENCE_MODES",
    "CONTROLLERS",
    "DEFAULT_REWARD_WEIGHTS",
    "ObservationLayout",
    "decode_observation",
    "start_configuration",
    "thesis_payload",
]

ACTION_MODES = ("torque", "self_motion")
PLANTS = ("mujoco", "analytic")
REFERENCE_MODES = ("thesis", "clik")
SELF_MOTION_HOLDS = ("zero_order", "first_order")
"""How the self-motion mode's null-space input moves between two actions (env kwarg
``self_motion_hold``): held, or ramped linearly over the action's inner steps."""

DEFAULT_REWARD_WEIGHTS: dict[str, float] = {"tracking": 1.0, "effort": 0.1, "clearance": 1.0}
"""Weights of the reward terms (see the class docstring for the formula)."""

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

CLEARANCE_MARGIN = 0.10
"""Clearance (m) below which the clearance reward term becomes negative."""
COST_MARGIN = 0.05
"""Clearance (m) below which ``info["cost"]`` is 1 (a safety-gymnasium style cost)."""
MAX_POSITION_ERROR = 0.05
"""Tracking bound (m): a position error beyond it terminates the episode."""
MAX_ANGLE_ERROR = 0.5
"""Tracking bound (rad): an orientation error beyond it terminates the episode."""
DIVERGENCE_PENALTY = 100.0
"""Tracking-term penalty (times ``w_tracking``) of a step that ends in divergence."""

BASE_COLUMN_RADIUS = 0.2
"""Radius (m) about joint axis 1 of the region swept by the pedestal, trunk and shoulder."""
BASE_COLUMN_Z = (-0.66, 0.25)
"""Vertical extent (m, base frame) of that region: floor to above the shoulder housing."""
FLOOR_Z = -0.66
"""Floor height (m, base frame; ``scene.xml``)."""
REACHABILITY_DT = 0.02
"""Sampling period (s) of the construction-time reachability check of the trajectory."""
HUMAN_RENDER_FPS = 50.0
"""Frames per second of simulated time shown by ``render_mode="human"``."""

_THESIS_PAYLOAD_BY_CONTROLLER = {
    "computed_torque": params.PAYLOAD_N["computed_torque"],
    "smc_mdi1": params.PAYLOAD_N["smc"],
    "smc_mdi2": params.PAYLOAD_N["smc"],
    "smc_mdd1": params.PAYLOAD_N["smc"],
    "smc_mdd2": params.PAYLOAD_N["smc"],
    "casif1": params.PAYLOAD_N["casif"],
    "casif2": params.PAYLOAD_N["casif"],
}
CONTROLLERS: tuple[str, ...] = tuple(_THESIS_PAYLOAD_BY_CONTROLLER)
"""Names accepted by ``base_controller`` (the thesis controllers, ``baselines.CONTROLLER_NAMES``)."""

_RESET_OPTIONS = (
    "obstacle_centre",
    "obstacle_offset_range",
    "obstacle_radius",
    "obstacle_radius_range",
    "payload",
    "payload_range",
    "mismatch",
)
_MISMATCH_KEYS = ("mass", "friction", "payload")


def thesis_payload(controller: str) -> float:
    """The thesis's payload weight (N) for the test of ``controller``."""
    try:
        return _THESIS_PAYLOAD_BY_CONTROLLER[controller]
    except (KeyError, TypeError):
        raise ValueError(
            f"controller must be one of {sorted(_THESIS_PAYLOAD_BY_CONTROLLER)}, got {controller!r}"
        ) from None


@dataclass(frozen=True)
class ObservationLayout:
    """Index ranges of the observation blocks for a task of dimension ``m``."""

    m: int

    @property
    def blocks(self) -> list[tuple[str, int]]:
        m = self.m
        return [
            ("q", 6),
            ("qd", 6),
            ("task_error", m),
            ("task_error_rate", m),
            ("task_desired", m),
            ("obstacle_centre", 3),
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


def _error_scales(task: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    m = task_dim(task)
    err = np.array([POS_ERROR_SCALE] * 3 + [ANGLE_ERROR_SCALE] * (m - 3))
    rate = np.array([POS_ERROR_RATE_SCALE] * 3 + [ANGLE_ERROR_RATE_SCALE] * (m - 3))
    return err, rate


# ---------------------------------------------------------------------------- validators
def _suggest(value: Any, allowed: tuple[str, ...]) -> str:
    close = difflib.get_close_matches(str(value), allowed, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _check_range(name: str, value: Any, low: float, high: float) -> float:
    msg = f"{name} must be a number in [{low}, {high}], got {value!r}"
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(msg)
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(msg) from None
    if not math.isfinite(x) or x < low or x > high:
        raise ValueError(msg)
    return x


def _check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(
            f"{name} must be one of {list(allowed)}, got {value!r}{_suggest(value, allowed)}"
        )
    return value


def _check_vec3(name: str, value: Any) -> NDArray[np.float64]:
    msg = f"{name} must be 3 finite numbers (m, base frame), got {value!r}"
    if value is None or isinstance(value, (str, bytes)):
        raise ValueError(msg)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(msg) from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(msg)
    return arr


def _check_offset_range(name: str, value: Any) -> NDArray[np.float64] | None:
    if value is None:
        return None
    arr = _check_vec3(name, value)
    if np.any(arr < 0.0) or np.any(arr > 1.0):
        raise ValueError(f"{name} must be 3 half-widths in [0, 1] m, got {value!r}")
    return arr


def _check_payload_range(name: str, value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (low, high) in newtons, got {value!r}") from None
    for v in (low, high):
        if not math.isfinite(v) or v < 0.0 or v > 1000.0:
            raise ValueError(f"{name} must be (low, high) within [0, 1000] N, got {value!r}")
    if low > high:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    return (low, high)


def _check_radius_range(name: str, value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (low, high) in metres, got {value!r}") from None
    for v in (low, high):
        if not math.isfinite(v) or v < 1e-3 or v > 1.0:
            raise ValueError(f"{name} must be (low, high) within [0.001, 1] m, got {value!r}")
    if low > high:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    return (low, high)


def _check_payload(name: str, value: Any) -> float:
    """The payload weight (N) in [0, 1000] N; ValueError naming ``name`` (no bool, no str)."""
    return validate_payload(value, name)


def _check_mapping(name: str, value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a dict of keyword arguments or None, got {value!r}")
    return dict(value)


AVOIDANCE_NAMES = ("none", "repulsive_forces", "repulsive_torques", "repulsive_velocity")
"""The thesis avoidance settings (``puma_gym.avoidance.AVOIDANCE_METHODS``)."""


def _avoidance_names() -> tuple[str, ...]:
    """The registered avoidance methods (the thesis's four if the registry is unavailable)."""
    try:
        from puma_gym.avoidance import AVOIDANCE_METHODS
    except ImportError:
        return AVOIDANCE_NAMES
    return tuple(AVOIDANCE_METHODS)


@lru_cache(maxsize=64)
def _reachability(
    trajectory: Trajectory, tool_length: float, branch: str, payload: float
) -> ReachabilityReport:
    """``check_reachable`` without the torque check (cached: about 0.5 s for 8 s)."""
    return check_reachable(
        trajectory,
        tool_length,
        payload=payload,
        branch=branch,
        dt=REACHABILITY_DT,
        torque_limits=None,
    )


@lru_cache(maxsize=64)
def _static_torque_profile(
    trajectory: Trajectory, tool_length: float, branch: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Along the trajectory's joint path (sampled every :data:`REACHABILITY_DT` s, as the
    reachability check): the gravity torque G (n, 6) in N m and the holding torque of a
    1 N payload B (n, 6) in N m/N. A payload of ``w`` N needs the static torque
    ``|G + w B|``, which is linear in ``w`` (``dynamics.payload_torque``)."""
    from puma_gym.robot.dynamics import gravity_torque, payload_torque

    n = int(round(trajectory.duration / REACHABILITY_DT))
    ts = np.linspace(0.0, trajectory.duration, n + 1)
    path = joint_path(trajectory, tool_length, branch, ts)
    g = np.array([gravity_torque(q) for q in path.q])
    b = np.array([payload_torque(q, 1.0, tool_length) for q in path.q])
    for arr in (g, b):
        arr.setflags(write=False)
    return g, b


def obstacle_placement_problem(
    centre: NDArray[np.float64],
    radius: float,
    q0: NDArray[np.float64] | None = None,
    tool_length: float = params.DEFAULT_TOOL_LENGTH,
) -> str | None:
    """Why a spherical obstacle (centre m, radius m) cannot be placed there, or None.

    Rejected: a sphere reaching into the region swept by the robot base (a vertical column
    of :data:`BASE_COLUMN_RADIUS` about axis 1, :data:`BASE_COLUMN_Z`), a centre below the
    floor, and (given ``q0``) a sphere that already intersects link 2 or 3 at ``q0``.
    """
    radial = math.hypot(float(centre[0]), float(centre[1]))
    z = float(centre[2])
    dr = max(0.0, radial - BASE_COLUMN_RADIUS)
    dz = max(0.0, BASE_COLUMN_Z[0] - z, z - BASE_COLUMN_Z[1])
    if math.hypot(dr, dz) < radius:
        return (
            f"puts the obstacle (radius {radius} m) inside the robot base (the column of "
            f"radius {BASE_COLUMN_RADIUS} m about axis 1, z in {list(BASE_COLUMN_Z)} m)"
        )
    if z <= FLOOR_Z:
        return f"puts the obstacle centre below the floor (z = {FLOOR_Z} m)"
    if q0 is not None:
        clear = capsule_clearance(q0, Obstacle(centre, radius), tool_length=tool_length)
        for link, c in clear.items():
            if c < 0.0:
                return (
                    f"makes the obstacle (radius {radius} m) intersect link {link} at the "
                    f"start configuration (clearance {c:.3f} m)"
                )
    return None


class Puma560AvoidEnv(gym.Env):
    r"""PUMA 560 tracking a 5-D tool task while links 2-3 avoid a spherical obstacle.

    The scenario of the source thesis (chapters 2-5): the tool point follows a desired
    position and two ZYZ Euler angles (alpha, beta) along an 8 s trajectory; the third
    angle is free, leaving one redundant degree of freedom; a fixed sphere sits near the
    path of links 2 and 3. The defaults are the thesis scenario; randomisation (obstacle
    position and radius, payload, plant-vs-model mismatch) is opt-in, through the kwargs or
    ``reset(options=...)``.

    ## Action space

    ``Box(-1, 1, (6,), float32)``.

    | mode | action | unit after scaling |
    |---|---|---|
    | ``"torque"`` | joint torques, ``tau = a * TORQUE_LIMITS`` | N m |
    | ``"self_motion"`` | null-space input ``z = a * self_motion_scale`` | rad/s |

    In ``"torque"`` mode the action is held over the ``action_repeat`` inner steps. In
    ``"self_motion"`` mode a thesis control stack (``base_controller`` with ``avoidance``,
    :func:`baselines.make_stack`) runs at every inner step, and the projection
    ``(I - J+ J) z`` of the action on the null space of the task Jacobian (at the stack's
    joint reference q_d, at every inner step) is added to its joint reference velocity, the
    thesis's method-3 channel: it does not move the task to first order
    (``info["self_motion"]`` is that projection at the end of the env.step). With a zero
    action the env runs exactly the baseline ``baselines.make(base_controller, avoidance,
    reference_mode=...)`` with the same ``reference_mode`` (the env's default is "clik", in
    which self-motion accumulates; ``baselines.make``'s is "thesis").

    Actions outside [-1, 1] are clipped (``info["action_clipped"]`` is True). An action of
    the wrong shape, a non-numeric dtype, or NaN/inf raises ``ValueError``.

    ## Observation space

    ``Box(-inf, inf, (N,), float64)``, N = 21 + 3 m (m = task dimension: 5 for
    ``"thesis"``/``"vertical_free"``, 3 for ``"position"``), blocks in this order:

    | block | size | content | scale (divided by) |
    |---|---|---|---|
    | q | 6 | joint angles (rad) | pi |
    | qd | 6 | joint velocities (rad/s) | 2 |
    | task_error | m | X_d - X: position (m), angles (rad) | 1e-3 m, 1e-2 rad |
    | task_error_rate | m | Xd_dot - J qd | 1e-2 m/s, 0.1 rad/s |
    | task_desired | m | X_d | 1 m, pi rad |
    | obstacle_centre | 3 | base frame (m) | 1 |
    | distances | 2 | thesis D2, D3 (m) | 0.4 |
    | clearance | 2 | capsule-sphere clearance of links 2, 3 (m) | 0.4 |
    | phase | 1 | t / duration | 1 |
    | payload | 1 | nominal payload weight (N) | 300 |

    ``env.unwrapped.observation_layout.slices()`` gives the index ranges and
    :func:`decode_observation` inverts the scaling.

    ## Rewards

    Per inner step, averaged over the inner steps of an ``env.step``:

    * ``tracking = -w_tracking * (|e_p| / 1 mm + |e_a| / 0.01 rad) / 10``
    * ``effort = -w_effort * mean((tau / TORQUE_LIMITS)^2)``
    * ``clearance = -w_clearance * sum_i max(0, 1 - c_i / 0.1 m)^2`` for links i = 2, 3

    (``e_p``, ``e_a``: position and angle parts of the task error, ``tau`` the applied
    torque, ``c_i`` the capsule clearances.) A step that ends in divergence gets
    ``tracking = -100 w_tracking`` and zero for the other terms. ``reward`` is exactly the
    sum of ``info["reward_terms"]``. ``info["cost"]`` is 1.0 if the clearance went below
    0.05 m at any inner step of the ``env.step``, else 0.0 (a constrained-RL safety cost).

    ## Starting state

    The arm starts at rest on the analytic inverse kinematics of the trajectory's first
    pose (branch ``ik_branch``), so the initial tracking error is zero.

    ## Episode end

    * truncated when t reaches the trajectory's duration (the last ``env.step`` stops
      there even if fewer than ``action_repeat`` inner steps remain);
    * terminated on collision (a link-2/3 capsule clearance below 0), divergence (the plant
      state became non-finite or beyond ``Plant.DIVERGENCE_BOUND``, or the commanded torque
      was non-finite: the plant keeps the last finite state, which the final observation
      and info show), or a tracking error beyond 0.05 m (position norm) or 0.5 rad (an
      angle). ``info["termination"]`` says which (``"collision"``, ``"diverged"``,
      ``"tracking"``, or ``None``); ``info["diverged"]`` is True on divergence.

    After the episode ends, ``step`` raises ``RuntimeError`` until ``reset``.

    ## Arguments

    ``gym.make("Puma560Avoid-v0", **kwargs)``; an unknown keyword raises ``ValueError``
    with a suggestion, and every value is validated at construction (the error names the
    parameter). The trajectory is checked to be reachable (no singularity within the
    margins of :func:`puma_gym.task.trajectory.check_reachable`, no IK branch jump) with a
    static holding torque within the limits for the largest payload; the obstacle must not
    reach into the robot base or touch links 2-3 at the start configuration.

    | kwarg | default | meaning |
    |---|---|---|
    | plant | "mujoco" | "mujoco" or "analytic" (closed-form model, RK4) |
    | task | "thesis" | "thesis", "vertical_free", "position" (see kinematics.TASKS) |
    | tool_length | 0.05625 | l6 (m), tool point on z6 |
    | action_mode | "torque" | "torque" or "self_motion" |
    | base_controller | "smc_mdi1" | controller of the self-motion mode (one of ``CONTROLLERS``); also sets the default payload |
    | avoidance | "none" | avoidance method of the self-motion mode's stack ("none", "repulsive_forces", "repulsive_torques", "repulsive_velocity"); must be "none" in torque mode |
    | reference_mode | "clik" | joint reference of the stack: "thesis" (IK, self-motion pulled back) or "clik" (self-motion accumulates) |
    | controller_params | None | extra kwargs of the base controller (self-motion mode only) |
    | avoidance_params | None | extra kwargs of the avoidance method (self-motion mode only) |
    | self_motion_scale | 0.5 | rad/s per unit action, in [0, 10] |
    | self_motion_hold | "zero_order" | how the null-space input moves between actions: "zero_order" (held for the action_repeat inner steps) or "first_order" (ramps linearly from the previous action's input to this one over the inner steps, so the self-motion velocity is continuous and the joint accelerations it asks for are bounded by the change per step; with the clik reference the ramp's slope is fed to qdd_d, so the base controller's acceleration feedforward is exact for this input (a velocity-type avoidance's own rate is still taken as 0); the input is 0 before the first action) |
    | payload | None | weight (N) at the tool, in [0, 1000]; None: the thesis value for ``base_controller`` (310, 315 or 250 N) |
    | payload_range | None | (low, high) N: payload sampled uniformly per episode |
    | obstacle_centre | (-0.25, -0.5, -0.4) | m, base frame |
    | obstacle_radius | 0.1 | m, in [0.001, 1] |
    | obstacle_offset_range | None | half-widths (m, each in [0, 1]) of a uniform offset of the centre per episode |
    | obstacle_radius_range | None | (low, high) m within [0.001, 1]: radius sampled uniformly per episode |
    | mismatch | 0.0 | relative plant-vs-model mismatch r in [0, 0.5]: mass/inertia, friction and payload factors of the plant sampled in [1-r, 1+r] per episode (the controller keeps the nominal model) |
    | control_dt | 0.001 | inner control and plant step (s), in (0, 0.1] |
    | action_repeat | None | inner steps per env.step, in [1, 1000]; None: 1 (torque), 10 (self_motion) |
    | trajectory | None | None (thesis), a path to a trajectory JSON, or a Trajectory |
    | ik_branch | None | IK branch of the start configuration (e.g. "ldn"); None: the trajectory's |
    | reward_weights | see DEFAULT_REWARD_WEIGHTS | dict with keys in tracking, effort, clearance (>= 0) |
    | render_mode | None | "rgb_array" or "human" (needs a display) |
    | width, height | 640, 480 | rendered frame size (px) |
    | render_quality | "fast" | "fast" (no shadows, no multisampling, no reflections, path as a line), "pretty" (shadows 4096 px, 4x multisampling, reflections, path as a tube) or a dict of those fields (see puma_gym.envs.rendering.RenderQuality) |
    | render_every | None | env steps per video frame, in [1, 10000]; None: 1 if the env-step rate is at most 60 Hz, else the smallest stride giving at most 50 fps (20 at 1 kHz); sets render_fps |

    ``reset(seed=..., options=...)`` options (this episode only; unknown keys raise
    ``ValueError``): ``obstacle_centre`` (m, explicit), ``obstacle_offset_range``
    (half-widths, m: sample an offset of the nominal centre), ``obstacle_radius`` (m,
    explicit), ``obstacle_radius_range`` ((low, high) m: sample), ``payload`` (N, explicit),
    ``payload_range`` ((low, high) N: sample), ``mismatch`` (a float r: sample the factors
    in [1-r, 1+r]; or a dict of explicit factors with keys in mass, friction, payload,
    each in [0.1, 10]). Explicit values override sampled ones. The episode's obstacle is
    checked like ``obstacle_centre`` (``ValueError`` naming the option or range if it
    fails; construction already checked the corners of the offset box at the largest
    radius). Random draws, in this order and only when enabled: centre offset (3), payload
    (1), mismatch factors (3: mass, friction, payload), radius (1).

    ## info

    After ``reset`` and every step: ``q``, ``qd`` (rad, rad/s), ``tau`` (applied, N m, after
    saturation at ``TORQUE_LIMITS``), ``tau_cmd`` (commanded), ``task_error`` (x, y, z in
    m; angles in rad; desired minus actual), ``D2``, ``D3`` (m, thesis segment distances),
    ``clearance`` (m, min over links 2-3), ``clearance_links`` ({2: m, 3: m}), ``cost``,
    ``t`` (s), ``reward_terms``, ``termination``, ``diverged``, ``action_clipped``,
    ``saturated`` (bool per joint at the torque limit), ``self_motion`` (rad/s, the
    null-space velocity the action added; zeros in torque mode), ``mismatch`` (the plant's
    factors this episode), ``payload`` (nominal N; the plant's is ``payload *
    mismatch["payload"]``), ``obstacle_centre`` (m), ``obstacle_radius`` (m),
    ``mujoco_warnings``, and the extrema over the inner steps of the env.step:
    ``inner_max_abs_tau``, ``inner_max_abs_task_error``, ``inner_min_D2``, ``inner_min_D3``,
    ``inner_min_clearance``, ``inner_abs_dtau_sum``, ``inner_steps`` (after ``reset``, or
    when no inner step completed, the values at the current state with zero torque and
    ``inner_steps = 0``). The other values are those after the last inner step.

    ## Rendering

    ``render_mode="rgb_array"``: ``render()`` returns a (height, width, 3) uint8 frame drawn
    offscreen (EGL by default, ``MUJOCO_GL=osmesa`` for software rendering) from a free
    camera that frames the arm, the obstacle (semi-transparent red), the desired tool path
    (green tube) and the desired tool point now (yellow dot); see
    :mod:`puma_gym.envs.rendering`. ``render_mode="human"`` opens the passive MuJoCo viewer
    (needs a display; frames at 50 per simulated second, paced to real time; ``close()``
    closes it). ``metadata["render_fps"]`` is 1 / (control_dt * action_repeat * render_every):
    the env-step rate where that is at most 60 Hz, else 50 fps (at 1 kHz) by default, the
    rate of a video made of every ``render_every``-th step.
    ``puma_gym.envs.video.RecordVideo`` (Gymnasium's ``RecordVideo`` that captures the reset
    and every ``render_every``-th step) records clips that play in real time; Gymnasium's
    own wrapper captures every step, so use it with ``render_every=1`` (at 1 kHz that is a
    1000-fps clip). ``gym.make(id, render_mode="rgb_array_list")`` adds Gymnasium's
    ``RenderCollection``.

    ## Attributes

    ``env.unwrapped``: ``plant`` (the :class:`~puma_gym.plant.base.Plant`), ``stack`` (the
    self-motion mode's :class:`~baselines.stack.ControlStack`, else None), ``trajectory``,
    ``obstacle`` (this episode's), ``payload``, ``mismatch``, ``reachability`` (the
    :class:`~puma_gym.task.trajectory.ReachabilityReport` of the construction check),
    ``observation_layout``. With ``plant="mujoco"``, ``model`` and ``data`` are the plant's
    ``MjModel`` / ``MjData`` (``data``'s derived quantities are refreshed at the current
    state when the property is read). Rendering uses its own copy of the scene.

    The env can be pickled (also mid-episode; the copy continues identically); the
    renderer and viewer are not pickled and are recreated on the next ``render()``.

    ## Version history

    * v0: initial release.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 1000}

    def __init__(
        self,
        plant: str = "mujoco",
        task: str = "thesis",
        tool_length: float = params.DEFAULT_TOOL_LENGTH,
        action_mode: str = "torque",
        base_controller: str = "smc_mdi1",
        avoidance: str = "none",
        reference_mode: str = "clik",
        controller_params: Mapping[str, Any] | None = None,
        avoidance_params: Mapping[str, Any] | None = None,
        self_motion_scale: float = 0.5,
        self_motion_hold: str = "zero_order",
        payload: float | None = None,
        payload_range: tuple[float, float] | None = None,
        obstacle_centre: Any = tuple(params.OBSTACLE_CENTRE),
        obstacle_radius: float = params.OBSTACLE_RADIUS,
        obstacle_offset_range: Any = None,
        obstacle_radius_range: tuple[float, float] | None = None,
        mismatch: float = 0.0,
        control_dt: float = 1.0e-3,
        action_repeat: int | None = None,
        trajectory: str | Path | Trajectory | None = None,
        ik_branch: Any = None,
        reward_weights: Mapping[str, float] | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        render_quality: Any = "fast",
        render_every: int | None = None,
    ) -> None:
        super().__init__()
        # ---- scalar and choice arguments
        self.plant_name = _check_choice("plant", plant, PLANTS)
        self.task = _check_choice("task", task, TASKS)
        self.tool_length = validate_tool_length(tool_length)  # its message names tool_length
        self.action_mode = _check_choice("action_mode", action_mode, ACTION_MODES)
        self.base_controller_name = _check_choice("base_controller", base_controller, CONTROLLERS)
        self.avoidance_name = _check_choice("avoidance", avoidance, _avoidance_names())
        self.reference_mode = _check_choice("reference_mode", reference_mode, REFERENCE_MODES)
        self.controller_params = _check_mapping("controller_params", controller_params)
        self.avoidance_params = _check_mapping("avoidance_params", avoidance_params)
        if self.action_mode == "torque":
            for name, given in (
                ("avoidance", self.avoidance_name != "none"),
                ("controller_params", bool(self.controller_params)),
                ("avoidance_params", bool(self.avoidance_params)),
            ):
                if given:
                    raise ValueError(
                        f"{name} configures the control stack of action_mode='self_motion'; "
                        "in action_mode='torque' the agent is the controller (pass it to "
                        "baselines.make instead)"
                    )
        self.self_motion_scale = _check_range("self_motion_scale", self_motion_scale, 0.0, 10.0)
        if self_motion_hold not in SELF_MOTION_HOLDS:
            raise ValueError(
                f"self_motion_hold must be one of {SELF_MOTION_HOLDS}, got {self_motion_hold!r}"
            )
        self.self_motion_hold = self_motion_hold
        self._z_prev = np.zeros(6)
        if payload is None:
            payload = thesis_payload(self.base_controller_name)
        self.nominal_payload = _check_payload("payload", payload)
        self.payload_range = _check_payload_range("payload_range", payload_range)
        self.nominal_obstacle_centre = _check_vec3("obstacle_centre", obstacle_centre)
        self.obstacle_radius = _check_range("obstacle_radius", obstacle_radius, 1e-3, 1.0)
        self.obstacle_radius_range = _check_radius_range(
            "obstacle_radius_range", obstacle_radius_range
        )
        self.obstacle_offset_range = _check_offset_range(
            "obstacle_offset_range", obstacle_offset_range
        )
        self.mismatch_range = _check_range("mismatch", mismatch, 0.0, 0.5)
        self.control_dt = validate_dt(control_dt, "control_dt")
        if action_repeat is None:
            action_repeat = 1 if self.action_mode == "torque" else 10
        if (
            isinstance(action_repeat, (bool, np.bool_))
            or not isinstance(action_repeat, (int, np.integer))
            or not 1 <= int(action_repeat) <= 1000
        ):
            raise ValueError(
                f"action_repeat must be an integer in [1, 1000], got {action_repeat!r}"
            )
        self.action_repeat = int(action_repeat)
        self.reward_weights = self._check_reward_weights(reward_weights)
        if render_mode is not None and render_mode not in type(self).metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {type(self).metadata['render_modes']} or None, "
                f"got {render_mode!r}"
            )
        from puma_gym.envs.rendering import display_available

        has_display = display_available()
        if render_mode == "human" and not has_display:
            raise ValueError(
                "render_mode='human' needs a display (DISPLAY is not set); use "
                "render_mode='rgb_array' (offscreen, MUJOCO_GL=egl) instead"
            )
        self.render_mode = render_mode
        for name, value in (("width", width), ("height", height)):
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be an integer number of pixels, got {value!r}")
        self.width = int(_check_range("width", width, 16, 4096))
        self.height = int(_check_range("height", height, 16, 4096))
        from puma_gym.envs.rendering import default_render_every
        from puma_gym.envs.rendering import render_quality as _render_quality

        self.render_quality = _render_quality(render_quality)
        step_rate = 1.0 / (self.control_dt * self.action_repeat)
        self.render_every = default_render_every(step_rate, render_every)
        # this instance's modes (human only where a window can open) and the real-time rate
        # of a video of every render_every-th step
        self.metadata = {
            **type(self).metadata,
            "render_modes": ["rgb_array", "human"] if has_display else ["rgb_array"],
            "render_fps": step_rate / self.render_every,
        }

        # ---- trajectory: loadable, reachable, static torque within the limits
        self.trajectory = self._load_trajectory(trajectory)
        if ik_branch is None:
            branch = IKBranch.coerce(self.trajectory.ik_branch or IKBranch())
        else:
            try:
                branch = IKBranch.coerce(ik_branch)
            except ValueError as exc:
                raise ValueError(f"ik_branch: {exc}") from None
        self.ik_branch = branch
        self.reachability = self._check_trajectory()
        self._q0 = self._start_configuration()

        # ---- obstacle placement (nominal, and the corners of its randomisation box), with
        # the largest radius it can have (both checks are monotone in the radius)
        r_max = max(self.obstacle_radius, (self.obstacle_radius_range or (0.0, 0.0))[1])
        name = (
            "obstacle_centre"
            if r_max == self.obstacle_radius
            else ("obstacle_centre (with obstacle_radius_range)")
        )
        self._check_obstacle(self.nominal_obstacle_centre, r_max, name)
        if self.obstacle_offset_range is not None:
            self._check_offset_box(self.obstacle_offset_range, r_max, "obstacle_offset_range")

        # ---- spaces
        m = task_dim(self.task)
        self.observation_layout = ObservationLayout(m)
        self._slices = self.observation_layout.slices()
        self._obs_size = self.observation_layout.size
        self._err_scale, self._err_rate_scale = _error_scales(self.task)
        # one divisor per observation entry, in the layout's order: _observation divides the
        # raw values once (IEEE division per entry: the same bits as dividing block by block)
        self._obs_divisor = np.concatenate(
            [
                np.full(6, Q_SCALE),
                np.full(6, QD_SCALE),
                self._err_scale,
                self._err_rate_scale,
                np.array([POSITION_SCALE] * 3 + [ANGLE_SCALE] * (m - 3)),
                np.full(3, POSITION_SCALE),
                np.full(4, DISTANCE_SCALE),
                [self.trajectory.duration, PAYLOAD_SCALE],
            ]
        )
        self._task_index = _TASK_INDEX[self.task]
        self._fast_measure = _make_fast_measure(self.trajectory, self.task, self.tool_length)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(self.observation_layout.size,), dtype=np.float64
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)

        # ---- plant and control stack
        self._plant: Plant = make_plant(
            self.plant_name,
            dt=self.control_dt,
            payload=self.nominal_payload,
            tool_length=self.tool_length,
        )
        self._stack: Any = None
        if self.action_mode == "self_motion":
            self._stack = self._build_stack()

        # ---- per-episode state
        self.obstacle = Obstacle(self.nominal_obstacle_centre, self.obstacle_radius)
        self.payload = self.nominal_payload
        self.mismatch: dict[str, float] = dict.fromkeys(_MISMATCH_KEYS, 1.0)
        self._renderer: Any = None
        self._needs_reset = True
        self._data_fresh = False
        self._t = 0.0
        self._tau_prev = np.zeros(6)
        self._last: dict[str, Any] = {}
        self._human_frame_t = -np.inf
        self._human_wall = 0.0

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _check_reward_weights(value: Mapping[str, float] | None) -> dict[str, float]:
        weights = dict(DEFAULT_REWARD_WEIGHTS)
        if value is None:
            return weights
        if not isinstance(value, Mapping):
            raise ValueError(f"reward_weights must be a dict, got {value!r}")
        allowed = tuple(DEFAULT_REWARD_WEIGHTS)
        for key, w in dict(value).items():
            if key not in DEFAULT_REWARD_WEIGHTS:
                raise ValueError(
                    f"reward_weights has unknown key {key!r}{_suggest(key, allowed)}; "
                    f"allowed: {sorted(allowed)}"
                )
            weights[key] = _check_range(f"reward_weights[{key!r}]", w, 0.0, 1.0e6)
        return weights

    @staticmethod
    def _load_trajectory(trajectory: str | Path | Trajectory | None) -> Trajectory:
        if trajectory is None:
            return thesis_trajectory()
        if isinstance(trajectory, Trajectory):
            return trajectory
        if isinstance(trajectory, (str, Path)):
            try:
                return load_trajectory(trajectory)
            except (OSError, ValueError) as exc:
                raise ValueError(f"trajectory: {exc}") from None
        raise ValueError(
            f"trajectory must be None, a path to a trajectory JSON file or a Trajectory, got {trajectory!r}"
        )

    def _payload_bound(self) -> float:
        high = self.payload_range[1] if self.payload_range is not None else 0.0
        return max(self.nominal_payload, high)

    def _check_trajectory(self) -> ReachabilityReport:
        """Reject an unreachable trajectory (naming ``trajectory``) or a payload it cannot hold."""
        payload = self._payload_bound()
        try:
            report = _reachability(self.trajectory, self.tool_length, self.ik_branch.code, payload)
        except ValueError as exc:
            reason = str(exc).splitlines()[0].rstrip(":")
            raise ValueError(
                f"trajectory is not reachable with tool_length={self.tool_length} m on IK "
                f"branch {self.ik_branch.code!r}: {reason}"
            ) from None
        tau = np.asarray(report.max_static_torque)
        if np.any(tau > TORQUE_LIMITS):
            j = int(np.argmax(tau / TORQUE_LIMITS))
            name = "payload_range" if payload > self.nominal_payload else "payload"
            raise ValueError(
                f"{name}: holding {payload} N along the trajectory needs a static torque of "
                f"{tau[j]:.1f} N m on joint {j + 1}, beyond its limit {TORQUE_LIMITS[j]} N m "
                f"(trajectory, tool_length={self.tool_length} m)"
            )
        return report

    def _check_holdable(self, payload: float, name: str) -> None:
        """Raise ValueError naming ``name`` if holding ``payload`` N along the trajectory
        needs a static torque beyond :data:`TORQUE_LIMITS` (N m), the check ``__init__``
        makes for ``payload`` and ``payload_range``. The static torque is convex in the
        payload, so checking the largest payload of a range checks the whole range (the
        arm alone, 0 N, holds every reachable trajectory)."""
        g, b = _static_torque_profile(self.trajectory, self.tool_length, self.ik_branch.code)
        tau = np.max(np.abs(g + payload * b), axis=0)
        if np.any(tau > TORQUE_LIMITS):
            j = int(np.argmax(tau / TORQUE_LIMITS))
            raise ValueError(
                f"{name}: holding {payload} N along the trajectory needs a static torque of "
                f"{tau[j]:.1f} N m on joint {j + 1}, beyond its limit {TORQUE_LIMITS[j]} N m "
                f"(trajectory, tool_length={self.tool_length} m; the largest payload it "
                f"holds is {math.floor(self.max_holdable_payload() * 10) / 10} N)"
            )

    def max_holdable_payload(self) -> float:
        """The largest payload (N, at most 1000) whose static torque ``|G + w B|`` stays
        within :data:`TORQUE_LIMITS` along the trajectory's joint path (sampled every
        :data:`REACHABILITY_DT` s); every payload in [0, it] is holdable (convexity)."""
        g, b = _static_torque_profile(self.trajectory, self.tool_length, self.ik_branch.code)
        lim = np.broadcast_to(TORQUE_LIMITS, g.shape)
        with np.errstate(divide="ignore", invalid="ignore"):
            upper = np.where(b > 0.0, (lim - g) / b, np.where(b < 0.0, (-lim - g) / b, np.inf))
        return float(min(1000.0, max(0.0, float(np.min(upper)))))

    def _check_obstacle(self, centre: NDArray[np.float64], radius: float, name: str) -> None:
        problem = obstacle_placement_problem(centre, radius, self._q0, self.tool_length)
        if problem is not None:
            raise ValueError(f"{name} {np.round(centre, 6).tolist()} {problem}")

    def _check_offset_box(self, half: NDArray[np.float64], radius: float, name: str) -> None:
        """The base check on the whole box (exact), the start-posture check at its corners."""
        c = self.nominal_obstacle_centre
        lo, hi = c - half, c + half
        nearest = np.clip(0.0, lo, hi)  # the box point nearest to axis 1, in x and y
        z_near = float(np.clip(np.clip(c[2], *BASE_COLUMN_Z), lo[2], hi[2]))
        base = obstacle_placement_problem(np.array([nearest[0], nearest[1], z_near]), radius)
        if base is not None or lo[2] <= FLOOR_Z:
            why = base or f"puts the obstacle centre below the floor (z = {FLOOR_Z} m)"
            raise ValueError(
                f"{name} {half.tolist()} around obstacle_centre {c.tolist()} {why}"
            )
        for sx in (-1, 1):
            for sy in (-1, 1):
                for sz in (-1, 1):
                    corner = c + half * np.array([sx, sy, sz])
                    problem = obstacle_placement_problem(corner, radius, self._q0, self.tool_length)
                    if problem is not None:
                        raise ValueError(
                            f"{name} {half.tolist()}: the corner {np.round(corner, 6).tolist()} "
                            f"{problem}"
                        )

    # ------------------------------------------------------------------ construction
    def _build_stack(self) -> Any:
        from puma_gym.control import make_stack  # lazy: keeps gym.make light in torque mode

        stack = make_stack(
            self.base_controller_name,
            avoidance=self.avoidance_name,
            task=self.task,
            tool_length=self.tool_length,
            trajectory=self.trajectory,
            payload=self.nominal_payload,
            obstacle=Obstacle(self.nominal_obstacle_centre, self.obstacle_radius),
            reference_mode=self.reference_mode,
            ik_branch=self.ik_branch,
            avoidance_params=self.avoidance_params,
            **self.controller_params,
        )
        try:  # the compiled stack (same torques to rounding as numpy: tests/fast)
            stack.fast = True
        except ImportError:  # numba is a core dependency; a broken install stays on numpy
            pass
        return stack

    def _start_configuration(self) -> NDArray[np.float64]:
        """Analytic IK of the trajectory's first pose on the chosen branch (rad)."""
        try:
            return start_configuration(self.trajectory, self.tool_length, self.ik_branch)
        except ValueError as exc:
            raise ValueError(f"trajectory: its first pose is not reachable: {exc}") from None

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        super().reset(seed=seed)
        if options is None:
            options = {}
        if not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict or None, got {options!r}")
        unknown = [k for k in options if k not in _RESET_OPTIONS]
        if unknown:
            hint = _suggest(unknown[0], _RESET_OPTIONS)
            raise ValueError(
                f"reset options has unknown keys {unknown}{hint}; allowed: {list(_RESET_OPTIONS)}"
            )
        rng = self.np_random
        # ---- obstacle (known to the controller, as in the thesis)
        offset_range = self.obstacle_offset_range
        offset_name = "obstacle_offset_range"
        if "obstacle_offset_range" in options:
            offset_name = "options['obstacle_offset_range']"
            offset_range = _check_offset_range(offset_name, options["obstacle_offset_range"])
        centre = self.nominal_obstacle_centre.copy()
        if offset_range is not None:
            centre = centre + rng.uniform(-offset_range, offset_range)
        if "obstacle_centre" in options:
            centre = _check_vec3("options['obstacle_centre']", options["obstacle_centre"])
        # ---- payload (nominal, known to the controller)
        payload_range = self.payload_range
        if "payload_range" in options:
            payload_range = _check_payload_range(
                "options['payload_range']", options["payload_range"]
            )
            if payload_range is not None:
                self._check_holdable(payload_range[1], "options['payload_range']")
        payload = self.nominal_payload
        if payload_range is not None:
            payload = float(rng.uniform(*payload_range))
        if "payload" in options:
            payload = _check_payload("options['payload']", options["payload"])
            self._check_holdable(payload, "options['payload']")
        # ---- plant-vs-model mismatch (unknown to the controller)
        r = self.mismatch_range
        given: Mapping[str, Any] = {}
        if "mismatch" in options:
            value = options["mismatch"]
            if isinstance(value, Mapping):
                given = value
                bad = [k for k in given if k not in _MISMATCH_KEYS]
                if bad:
                    raise ValueError(
                        f"options['mismatch'] has unknown keys {bad}; allowed: {list(_MISMATCH_KEYS)}"
                    )
            else:
                r = _check_range("options['mismatch']", value, 0.0, 0.5)
        mismatch = dict.fromkeys(_MISMATCH_KEYS, 1.0)
        if r > 0.0:
            mismatch = {k: float(rng.uniform(1.0 - r, 1.0 + r)) for k in _MISMATCH_KEYS}
        for k, v in given.items():
            mismatch[k] = _check_range(f"options['mismatch'][{k!r}]", v, 0.1, 10.0)
        # ---- obstacle radius (drawn last: the draws above keep their order without it)
        radius_range = self.obstacle_radius_range
        if "obstacle_radius_range" in options:
            radius_range = _check_radius_range(
                "options['obstacle_radius_range']", options["obstacle_radius_range"]
            )
        radius = self.obstacle_radius
        if radius_range is not None:
            radius = float(rng.uniform(*radius_range))
        if "obstacle_radius" in options:
            radius = _check_range(
                "options['obstacle_radius']", options["obstacle_radius"], 1e-3, 1.0
            )
        # ---- the episode's obstacle must be placeable
        problem = obstacle_placement_problem(centre, radius, self._q0, self.tool_length)
        if problem is not None:
            if "obstacle_centre" in options:
                name = "options['obstacle_centre']"
            elif "obstacle_radius" in options:
                name = "options['obstacle_radius']: with the obstacle centre"
            elif offset_range is not None:
                name = f"{offset_name}: the sampled obstacle centre"
            else:
                name = "obstacle_radius_range: the sampled radius, with the obstacle centre"
            raise ValueError(f"{name} {np.round(centre, 6).tolist()} {problem}")

        # ---- apply
        self.obstacle = Obstacle(centre, radius)
        self.payload = payload
        self.mismatch = mismatch
        plant = self._plant
        plant.set_mismatch(mass_scale=mismatch["mass"], friction_scale=mismatch["friction"])
        plant.payload = min(payload * mismatch["payload"], 1000.0)
        if hasattr(plant, "set_obstacle"):
            plant.set_obstacle(centre, radius)
        plant.reset(self._q0, np.zeros(6))
        if self._stack is not None:
            self._stack.set_scenario(obstacle=self.obstacle, payload=payload)
            self._stack.reset(self._q0)
        self._t = 0.0
        self._tau_prev = np.zeros(6)
        self._z_prev = np.zeros(6)
        self._needs_reset = False
        self._data_fresh = False
        self._human_frame_t = -np.inf
        measure = self._measure(plant.q, plant.qd, 0.0, rate=True)
        self._last = measure
        info = self._info(
            measure,
            tau=np.zeros(6),
            tau_cmd=np.zeros(6),
            terms=dict.fromkeys(self.reward_weights, 0.0),
            cost=float(measure["clearance"] < COST_MARGIN),
            termination=None,
            clipped=False,
            self_motion=np.zeros(6),
            extrema=self._extrema_of(measure, np.zeros(6), 0),
        )
        if self.render_mode == "human":
            self._render_human_throttled()
        return self._observation(measure), info

    @staticmethod
    def _check_action(action: Any) -> tuple[NDArray[np.float64], bool]:
        if type(action) is np.ndarray and action.shape == (6,) and action.dtype.kind == "f":
            arr = action.astype(np.float64)  # fast path: a float array (the usual case)
            lo, hi = arr.min(), arr.max()
            if -1.0 <= lo and hi <= 1.0:  # also proves finiteness (NaN fails comparisons)
                return arr, False
        arr = np.asarray(action)
        if arr.shape != (6,):
            raise ValueError(f"action must have shape (6,), got shape {arr.shape}")
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"action must be real numbers (float or int), got dtype {arr.dtype}")
        arr = arr.astype(np.float64)
        if not np.all(np.isfinite(arr)):  # (a sum would overflow for huge finite entries)
            raise ValueError(f"action must be finite, got {arr.tolist()}")
        clipped = bool(np.any(np.abs(arr) > 1.0))
        if clipped:
            arr = np.clip(arr, -1.0, 1.0)
        return arr, clipped

    def step(self, action: Any) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError(
                "Puma560AvoidEnv: call reset() before step() (and after an episode ends)"
            )
        a, clipped = self._check_action(action)
        plant, stack = self._plant, self._stack
        dt = self.control_dt
        t_end = self.trajectory.duration - 0.5 * dt
        weights = self.reward_weights
        terms = dict.fromkeys(weights, 0.0)
        cost = 0.0
        termination: str | None = None
        extrema: dict[str, Any] | None = None  # set at the first inner step
        measure = self._last
        tau = np.zeros(6)
        tau_cmd = np.zeros(6)
        self_motion = np.zeros(6)
        z = z_target = a * self.self_motion_scale
        ramp = (
            stack is not None
            and self.self_motion_hold == "first_order"
            and not np.array_equal(z_target, self._z_prev)
        )
        z_from = self._z_prev
        self._z_prev = z_target.copy()
        # the ramp's slope (rad/s^2), fed to the clik reference's qdd_d (N z_dot)
        z_rate = (
            (z_target - z_from) / (self.action_repeat * dt)
            if ramp and self.reference_mode == "clik"
            else None
        )
        moving = stack is not None and (bool(np.any(z_target)) or (ramp and bool(np.any(z_from))))
        # thesis reference mode adds qs_dot to qd_d as given: project it here at every inner
        # step; the clik reference projects it itself (I - J+ J at its q_d)
        project_each_step = moving and self.reference_mode == "thesis"
        n_done = 0
        for r in range(self.action_repeat):
            if n_done and self._t >= t_end:
                break
            if ramp:
                z = z_from + (z_target - z_from) * ((r + 1) / self.action_repeat)
            if stack is None:
                tau_cmd = a * TORQUE_LIMITS
            else:
                extra = self_motion
                if project_each_step:
                    extra = self_motion = stack.null_space_velocity(stack.reference.q_d, z)
                elif moving:
                    extra = z  # the clik reference projects it at its own q_d, exactly
                tau_cmd = stack.torque(
                    self._t, plant.q, plant.qd, dt, extra_self_motion=extra,
                    extra_self_motion_rate=z_rate,
                )
            if not math.isfinite(float(np.sum(tau_cmd))):
                termination = "diverged"
                tau = np.zeros(6)
                break
            tau = np.clip(tau_cmd, -TORQUE_LIMITS, TORQUE_LIMITS)
            try:
                plant.step(tau)
            except PlantDiverged:
                termination = "diverged"
                break
            self._t = plant.t
            measure = self._measure(plant.q, plant.qd, self._t, rate=False)
            for k, v in self._reward_terms(measure, tau).items():
                terms[k] += v
            if measure["clearance"] < COST_MARGIN:
                cost = 1.0
            if extrema is None:
                extrema = self._extrema_of(measure, tau, 0)
            self._update_extrema(extrema, measure, tau)
            n_done += 1
            if measure["clearance"] < 0.0:
                termination = "collision"
                break
            e = measure["task_error"].tolist()
            if math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) > MAX_POSITION_ERROR or (
                len(e) > 3 and max(map(abs, e[3:])) > MAX_ANGLE_ERROR
            ):
                termination = "tracking"
                break
        if n_done:
            terms = {k: v / n_done for k, v in terms.items()}
        if termination == "diverged":
            # the state is not trustworthy: a fixed, finite penalty and the last finite state
            terms = dict.fromkeys(weights, 0.0)
            terms["tracking"] = -weights["tracking"] * DIVERGENCE_PENALTY
        reward = float(sum(terms.values()))
        if moving and not project_each_step:  # for info: the projection at the end of the step
            self_motion = stack.null_space_velocity(stack.reference.q_d, z)
        measure = self._with_rate(measure)
        self._last = measure
        self._data_fresh = False
        terminated = termination is not None
        truncated = (not terminated) and self._t >= t_end
        if terminated or truncated:
            self._needs_reset = True
        info = self._info(
            measure,
            tau,
            tau_cmd,
            terms,
            cost,
            termination,
            clipped,
            self_motion,
            extrema if extrema is not None else self._extrema_of(self._last, np.zeros(6), 0),
        )
        if self.render_mode == "human":
            self._render_human_throttled()
        return self._observation(measure), reward, terminated, truncated, info

    # ------------------------------------------------------------------ measurements
    def _measure(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], t: float, rate: bool
    ) -> dict[str, Any]:
        """The quantities of one state: X_d, Xd_dot, task error (angles wrapped), D2, D3,
        clearances; with ``rate`` also the task error rate ``Xd_dot - J(q) qd``.

        The compiled :class:`puma_gym.fast.measure.FastMeasure` (one call, always with the
        rate) when numba imports and the trajectory is a :class:`Trajectory`; else the
        numpy functions (the tested ground truth; the two agree to rounding,
        ``tests/envs/test_fast_measure.py``)."""
        fm = self._fast_measure
        if fm is not None:
            return self._measure_fast(fm, q, qd, t)
        fr = frames(q, self.tool_length)
        X = task_coordinates_from_frames(fr, self.task)
        X_d6, Xd_dot6, _ = self.trajectory.sample(t)
        idx = self._task_index
        X_d = X_d6[idx]
        e = X_d - X
        if e.shape[0] > 3:
            e[3:] = wrap_angle(e[3:])
        D2, D3 = link_distances(q, self.obstacle, self.tool_length)
        r = self.obstacle.radius
        clear = {2: D2 - LINK_CAPSULE_RADIUS[2] - r, 3: D3 - LINK_CAPSULE_RADIUS[3] - r}
        m = {
            "q": q,
            "qd": qd,
            "t": t,
            "X_d": X_d,
            "Xd_dot": Xd_dot6[idx],
            "task_error": e,
            "D2": float(D2),
            "D3": float(D3),
            "clearance_links": clear,
            "clearance": float(min(clear[2], clear[3])),
            "_frames": fr,
        }
        if rate:
            m = self._with_rate(m)
        return m

    def _measure_fast(
        self, fm: Any, q: NDArray[np.float64], qd: NDArray[np.float64], t: float
    ) -> dict[str, Any]:
        m_dim = fm.m
        out = fm(q, qd, t, self.obstacle.centre, rate=True)
        # X_d, Xd_dot come from the compiled sampler; the batched env's table uses the same
        # one (puma_gym.fast.measure.sample_grid), so they stay bitwise equal across both
        D2, D3 = float(out[25]), float(out[26])
        r = self.obstacle.radius
        clear = {2: D2 - LINK_CAPSULE_RADIUS[2] - r, 3: D3 - LINK_CAPSULE_RADIUS[3] - r}
        return {
            "q": q,
            "qd": qd,
            "t": t,
            "X_d": out[5 : 5 + m_dim],
            "Xd_dot": out[10 : 10 + m_dim],
            "task_error": out[15 : 15 + m_dim],
            "D2": D2,
            "D3": D3,
            "clearance_links": clear,
            "clearance": float(min(clear[2], clear[3])),
            "task_error_rate": out[20 : 20 + m_dim],
        }

    def _with_rate(self, m: dict[str, Any]) -> dict[str, Any]:
        """Add ``task_error_rate`` (Xd_dot - J qd) to a measurement (observation only)."""
        if "task_error_rate" not in m:
            jac = task_jacobian_from_frames(m["_frames"], self.task)
            m["task_error_rate"] = m["Xd_dot"] - jac @ m["qd"]
        return m

    def _reward_terms(self, m: dict[str, Any], tau: NDArray[np.float64]) -> dict[str, float]:
        w = self.reward_weights
        e = m["task_error"].tolist()  # Python floats: cheaper than numpy on 3-5 entries
        e_pos = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) / POS_ERROR_SCALE
        e_ang = math.sqrt(sum(v * v for v in e[3:])) / ANGLE_ERROR_SCALE if len(e) > 3 else 0.0
        u = tau / TORQUE_LIMITS
        effort = float(u.dot(u)) / 6.0
        pen = 0.0
        for c in m["clearance_links"].values():
            x = 1.0 - c / CLEARANCE_MARGIN
            if x > 0.0:
                pen += x * x
        return {
            "tracking": -w["tracking"] * (e_pos + e_ang) / 10.0,
            "effort": -w["effort"] * effort,
            "clearance": -w["clearance"] * pen,
        }

    @staticmethod
    def _extrema_of(m: dict[str, Any], tau: NDArray[np.float64], steps: int) -> dict[str, Any]:
        """Extrema initialised at one measurement (``steps`` inner steps counted)."""
        return {
            "inner_max_abs_tau": np.abs(tau),
            "inner_max_abs_task_error": np.abs(m["task_error"]),
            "inner_min_D2": m["D2"],
            "inner_min_D3": m["D3"],
            "inner_min_clearance": m["clearance"],
            "inner_abs_dtau_sum": np.zeros(6),
            "inner_steps": steps,
        }

    def _update_extrema(
        self, ex: dict[str, Any], m: dict[str, Any], tau: NDArray[np.float64]
    ) -> None:
        np.maximum(ex["inner_max_abs_tau"], np.abs(tau), out=ex["inner_max_abs_tau"])
        np.maximum(
            ex["inner_max_abs_task_error"],
            np.abs(m["task_error"]),
            out=ex["inner_max_abs_task_error"],
        )
        ex["inner_min_D2"] = min(ex["inner_min_D2"], m["D2"])
        ex["inner_min_D3"] = min(ex["inner_min_D3"], m["D3"])
        ex["inner_min_clearance"] = min(ex["inner_min_clearance"], m["clearance"])
        ex["inner_abs_dtau_sum"] += np.abs(tau - self._tau_prev)
        self._tau_prev = tau
        ex["inner_steps"] += 1

    def _observation(self, m: dict[str, Any]) -> NDArray[np.float64]:
        """The scaled observation (layout: :class:`ObservationLayout`, scales: module
        constants), as one division of the raw values by ``_obs_divisor``."""
        clear = m["clearance_links"]
        raw = np.concatenate(
            (
                m["q"],
                m["qd"],
                m["task_error"],
                m["task_error_rate"],
                m["X_d"],
                self.obstacle.centre,
                (m["D2"], m["D3"], clear[2], clear[3], m["t"], self.payload),
            )
        )
        return np.divide(raw, self._obs_divisor, out=raw)

    def decode_observation(self, obs: NDArray[np.float64]) -> dict[str, Any]:
        """Invert the observation scaling for the blocks a controller needs."""
        return decode_observation(obs, self.task, self.trajectory.duration)

    def _info(
        self,
        m: dict[str, Any],
        tau: NDArray[np.float64],
        tau_cmd: NDArray[np.float64],
        terms: dict[str, float],
        cost: float,
        termination: str | None,
        clipped: bool,
        self_motion: NDArray[np.float64],
        extrema: dict[str, Any],
    ) -> dict[str, Any]:
        warnings = self._mujoco_warnings()
        tau = np.array(tau, dtype=np.float64)
        info = {
            "q": m["q"].copy(),
            "qd": m["qd"].copy(),
            "tau": tau,
            "tau_cmd": np.array(tau_cmd, dtype=np.float64),
            "task_error": m["task_error"].copy(),
            "D2": m["D2"],
            "D3": m["D3"],
            "clearance": m["clearance"],
            "clearance_links": dict(m["clearance_links"]),
            "cost": cost,
            "t": m["t"],
            "reward_terms": dict(terms),
            "termination": termination,
            "diverged": termination == "diverged",
            "action_clipped": clipped,
            "saturated": np.abs(tau) >= TORQUE_LIMITS - 1e-12,
            "self_motion": np.array(self_motion, dtype=np.float64),
            "mismatch": dict(self.mismatch),
            "payload": self.payload,
            "obstacle_centre": self.obstacle.centre.copy(),
            "obstacle_radius": self.obstacle.radius,
            "mujoco_warnings": warnings,
        }
        for k, v in extrema.items():
            info[k] = v.copy() if isinstance(v, np.ndarray) else v
        return info

    def _mujoco_warnings(self) -> dict[str, int]:
        """The MuJoCo plant's warning counts since reset ({} when none, or another plant)."""
        data = getattr(self._plant, "data", None)
        if data is None or not data.warning.number.any():  # cheap test of the counters
            return {}
        return self._plant.warnings()  # type: ignore[attr-defined]

    # ------------------------------------------------------------------ MuJoCo access
    @property
    def model(self) -> Any:
        """The MuJoCo ``MjModel`` (MuJoCo plant only), as in Gymnasium's MuJoCo envs."""
        if self.plant_name != "mujoco":
            raise AttributeError("model exists only with plant='mujoco'")
        return self._plant.model  # type: ignore[attr-defined]

    @property
    def data(self) -> Any:
        """The MuJoCo ``MjData`` (MuJoCo plant only), derived quantities at the current state."""
        if self.plant_name != "mujoco":
            raise AttributeError("data exists only with plant='mujoco'")
        if not self._data_fresh:
            self._plant.forward()  # type: ignore[attr-defined]
            self._data_fresh = True
        return self._plant.data  # type: ignore[attr-defined]

    @property
    def plant(self) -> Plant:
        """The simulated arm (:class:`puma_gym.plant.base.Plant`)."""
        return self._plant

    @property
    def stack(self) -> Any:
        """The self-motion mode's control stack (``None`` in torque mode)."""
        return self._stack

    # ------------------------------------------------------------------ rendering
    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn(
                "render() called with render_mode=None; pass render_mode='rgb_array' to gym.make."
            )
            return None
        if self._renderer is None:
            from puma_gym.envs.rendering import SceneRenderer

            self._renderer = SceneRenderer(
                self.trajectory,
                self.tool_length,
                self.width,
                self.height,
                human=self.render_mode == "human",
                quality=self.render_quality,
            )
        t = self._t if self._last else None
        return self._renderer.render(self._plant.q, self.obstacle, t=t)

    def _render_human_throttled(self) -> None:
        """Show at most HUMAN_RENDER_FPS frames per simulated second, paced to wall time."""
        if self._t - self._human_frame_t < 1.0 / HUMAN_RENDER_FPS - 1e-12:
            return
        wait = (self._t - self._human_frame_t) - (time.perf_counter() - self._human_wall)
        if np.isfinite(wait) and 0.0 < wait < 0.5:
            time.sleep(wait)
        self._human_frame_t = self._t
        self._human_wall = time.perf_counter()
        self.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_renderer"] = None  # OpenGL contexts and viewer windows are process-local
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        _rebind_plant_views(self._plant)


def _rebind_plant_views(plant: Plant) -> None:
    """Re-point a MuJoCo plant's cached views at its (unpickled) ``MjData`` buffers.

    ``MujocoPlant`` caches numpy views of ``data.qpos`` etc.; pickle copies them as separate
    arrays, so an unpickled plant would step a state that nothing reads. No-op otherwise.
    """
    data = getattr(plant, "data", None)
    if data is None:
        return
    for attr, field in (
        ("_qpos", "qpos"),
        ("_qvel", "qvel"),
        ("_ctrl", "ctrl"),
        ("_qfrc_applied", "qfrc_applied"),
    ):
        if hasattr(plant, attr):
            setattr(plant, attr, getattr(data, field))


_TASK_INDEX: dict[str, list[int]] = {
    "thesis": [0, 1, 2, 3, 4],
    "vertical_free": [0, 1, 2, 4, 5],
    "position": [0, 1, 2],
}
"""Which of the trajectory's (x, y, z, alpha, beta, gamma) each task tracks."""


def decode_observation(obs: NDArray[np.float64], task: str, duration: float) -> dict[str, Any]:
    """Joint state (rad, rad/s), time (s), obstacle centre (m) and nominal payload (N) from
    an observation of a ``task`` env whose trajectory lasts ``duration`` seconds."""
    obs = np.asarray(obs, dtype=np.float64)
    layout = ObservationLayout(task_dim(task))
    if obs.shape != (layout.size,):
        raise ValueError(
            f"observation must have shape ({layout.size},) for task {task!r}, got {obs.shape}"
        )
    s = layout.slices()
    return {
        "q": obs[s["q"]] * Q_SCALE,
        "qd": obs[s["qd"]] * QD_SCALE,
        "t": float(obs[s["phase"]][0]) * duration,
        "obstacle_centre": obs[s["obstacle_centre"]] * POSITION_SCALE,
        "payload": float(obs[s["payload"]][0]) * PAYLOAD_SCALE,
    }


def _make_fast_measure(trajectory: Any, task: str, tool_length: float) -> Any:
    """The compiled measurement for this env, or None (numba missing, or a trajectory
    object that is not a :class:`Trajectory`: the numpy path then measures)."""
    if not isinstance(trajectory, Trajectory):
        return None
    try:
        from puma_gym.fast.measure import FastMeasure
    except ImportError:  # numba is a core dependency; a broken install falls back
        return None
    try:
        return FastMeasure(trajectory, task, tool_length)
    except ValueError:  # a Trajectory subclass: its own sample() is the truth
        return None


def start_configuration(
    trajectory: Trajectory, tool_length: float, branch: Any = None
) -> NDArray[np.float64]:
    """Joint angles (rad) placing the tool on the trajectory's first pose (x, y, z, ZYZ
    angles), by analytic IK on ``branch`` (default: the trajectory's ``ik_branch``)."""
    X0 = trajectory.sample(0.0)[0]
    T = np.eye(4)
    T[:3, :3] = euler_to_rotation(X0[3], X0[4], X0[5])
    T[:3, 3] = X0[:3]
    if branch is None:
        branch = trajectory.ik_branch or IKBranch()
    return ik_pose(T, tool_length, IKBranch.coerce(branch))


_ENV_PARAMETERS = tuple(
    p for p in inspect.signature(Puma560AvoidEnv.__init__).parameters if p != "self"
)


def make_env(**kwargs: Any) -> Puma560AvoidEnv:
    """Entry point of the registered ids: rejects unknown keywords with a suggestion."""
    for key in kwargs:
        if key not in _ENV_PARAMETERS:
            raise ValueError(
                f"Puma560Avoid-v0 got an unknown keyword argument {key!r}"
                f"{_suggest(key, _ENV_PARAMETERS)}; allowed: {list(_ENV_PARAMETERS)}"
            )
    return Puma560AvoidEnv(**kwargs)


# gym.make reads the entry point's metadata to add RenderCollection ("rgb_array_list")
make_env.metadata = Puma560AvoidEnv.metadata  # type: ignore[attr-defined]
