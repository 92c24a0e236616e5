"""What the env measures at one state, the reward terms and the inner-step extrema.

:func:`measure` gives the desired task coordinates and rate, the task error (angles
wrapped), the thesis distances D2, D3 and the capsule clearances of links 2-3, from the
compiled :class:`puma_gym.fast.measure.FastMeasure` or, as the readable reference, from
the numpy functions (the two agree to rounding: ``tests/envs/test_fast_measure.py``).
:func:`reward_terms` and the extrema helpers turn measurements into the env's reward and
``info["inner_*"]`` entries, :func:`step_info` assembles the ``info`` dict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.envs.observation import ANGLE_ERROR_SCALE, POS_ERROR_SCALE, TASK_INDEX
from puma_gym.envs.scenario import Scenario
from puma_gym.robot.kinematics import (
    frames,
    task_coordinates_from_frames,
    task_jacobian_from_frames,
    wrap_angle,
)
from puma_gym.robot.params import LINK_CAPSULE_RADIUS, TORQUE_LIMITS
from puma_gym.task.obstacle import Obstacle, link_distances
from puma_gym.task.trajectory import Trajectory

__all__ = [
    "Measurement",
    "measure",
    "with_rate",
    "make_fast_measure",
    "reward_terms",
    "extrema_of",
    "update_extrema",
    "step_info",
    "CLEARANCE_MARGIN",
    "COST_MARGIN",
    "MAX_POSITION_ERROR",
    "MAX_ANGLE_ERROR",
    "DIVERGENCE_PENALTY",
    "SATURATION",
]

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


@dataclass(slots=True)
class Measurement:
    """What the env measures at one state (base frame, SI units: m, rad, s)."""

    q: NDArray[np.float64]
    """Joint angles (rad)."""
    qd: NDArray[np.float64]
    """Joint rates (rad/s)."""
    t: float
    """Episode time (s)."""
    X_d: NDArray[np.float64]
    """Desired task coordinates (m entries: position m, then angles rad)."""
    Xd_dot: NDArray[np.float64]
    """Their rate (m/s, rad/s)."""
    task_error: NDArray[np.float64]
    """X_d - X (angles wrapped to (-pi, pi])."""
    D2: float
    """Thesis distance of link 2 to the obstacle centre (m)."""
    D3: float
    """Thesis distance of link 3 to the obstacle centre (m)."""
    clearance_links: dict[int, float]
    """Capsule clearance of links 2 and 3 to the obstacle's surface (m; < 0: collision)."""
    clearance: float
    """The smaller of the two (m)."""
    task_error_rate: NDArray[np.float64] | None = None
    """Xd_dot - J(q) qd (for the observation; None until :func:`with_rate`)."""
    frames: Any = None
    """The numpy path's link frames of q (kept for :func:`with_rate`; None when compiled)."""


def make_fast_measure(trajectory: Any, task: str, tool_length: float) -> Any:
    """The compiled measurement for this env, or None (a trajectory object that is not a
    :class:`Trajectory`: the numpy path then measures)."""
    if not isinstance(trajectory, Trajectory):
        return None
    from puma_gym.fast.measure import FastMeasure  # lazy: compiles numba kernels on use

    try:
        return FastMeasure(trajectory, task, tool_length)
    except ValueError:  # a Trajectory subclass: its own sample() is the truth
        return None


def measure(
    fm: Any,
    trajectory: Trajectory,
    task: str,
    tool_length: float,
    obstacle: Obstacle,
    q: NDArray[np.float64],
    qd: NDArray[np.float64],
    t: float,
    rate: bool,
) -> Measurement:
    """The quantities of state (q rad, qd rad/s, t s) with ``obstacle``: X_d, Xd_dot, task
    error (angles wrapped), D2, D3 (m), clearances (m); with ``rate`` also the task error
    rate ``Xd_dot - J(q) qd``.

    With the compiled ``fm`` (:func:`make_fast_measure`; one call, always with the rate)
    when it is not None; else the numpy functions (the tested ground truth)."""
    if fm is not None:
        return _measure_fast(fm, obstacle, q, qd, t)
    fr = frames(q, tool_length)
    X = task_coordinates_from_frames(fr, task)
    X_d6, Xd_dot6, _ = trajectory.sample(t)
    idx = TASK_INDEX[task]
    X_d = X_d6[idx]
    e = X_d - X
    if e.shape[0] > 3:
        e[3:] = wrap_angle(e[3:])
    D2, D3 = link_distances(q, obstacle, tool_length)
    r = obstacle.radius
    clear = {2: D2 - LINK_CAPSULE_RADIUS[2] - r, 3: D3 - LINK_CAPSULE_RADIUS[3] - r}
    m = Measurement(
        q=q, qd=qd, t=t, X_d=X_d, Xd_dot=Xd_dot6[idx], task_error=e, D2=float(D2),
        D3=float(D3), clearance_links=clear, clearance=float(min(clear[2], clear[3])),
        frames=fr,
    )
    if rate:
        m = with_rate(m, task)
    return m


def _measure_fast(
    fm: Any, obstacle: Obstacle, q: NDArray[np.float64], qd: NDArray[np.float64], t: float
) -> Measurement:
    out = fm(q, qd, t, obstacle.centre, rate=True)
    # the task's views of MEASURE_LAYOUT, named once by the FastMeasure (no per-step lookup)
    s_xd, s_xd_dot, s_e, s_e_rate, i_d2, i_d3 = fm.task_views

    # X_d, Xd_dot come from the compiled sampler; the batched env's table uses the same
    # one (puma_gym.fast.measure.sample_grid), so they stay bitwise equal across both
    D2, D3 = float(out[i_d2]), float(out[i_d3])
    r = obstacle.radius
    clear = {2: D2 - LINK_CAPSULE_RADIUS[2] - r, 3: D3 - LINK_CAPSULE_RADIUS[3] - r}
    return Measurement(
        q=q, qd=qd, t=t, X_d=out[s_xd], Xd_dot=out[s_xd_dot], task_error=out[s_e],
        D2=D2, D3=D3, clearance_links=clear, clearance=float(min(clear[2], clear[3])),
        task_error_rate=out[s_e_rate],
    )


def with_rate(m: Measurement, task: str) -> Measurement:
    """Add ``task_error_rate`` (Xd_dot - J qd) to a measurement of ``task`` (for the
    observation only; the compiled measurement has it already)."""
    if m.task_error_rate is None:  # the numpy path, which keeps the frames of q
        m.task_error_rate = m.Xd_dot - task_jacobian_from_frames(m.frames, task) @ m.qd
    return m


def reward_terms(
    m: Measurement,
    tau: NDArray[np.float64],
    w: dict[str, float],
    margin: float = CLEARANCE_MARGIN,
) -> dict[str, float]:
    """The reward terms of one inner step (the env docstring's formulas) with weights ``w``
    and the clearance term's ``margin`` (m)."""
    e = m.task_error.tolist()  # Python floats: cheaper than numpy on 3-5 entries
    e_pos = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) / POS_ERROR_SCALE
    e_ang = math.sqrt(sum(v * v for v in e[3:])) / ANGLE_ERROR_SCALE if len(e) > 3 else 0.0
    u = tau / TORQUE_LIMITS
    effort = float(u.dot(u)) / 6.0
    pen = 0.0
    for c in m.clearance_links.values():
        x = 1.0 - c / margin
        if x > 0.0:
            pen += x * x
    return {
        "tracking": -w["tracking"] * (e_pos + e_ang) / 10.0,
        "effort": -w["effort"] * effort,
        "clearance": -w["clearance"] * pen,
    }


def extrema_of(
    m: Measurement,
    tau: NDArray[np.float64],
    steps: int,
    tau_prev: NDArray[np.float64] | None = None,
) -> dict[str, Any]:
    """Extrema initialised at one measurement (``steps`` inner steps counted); with
    ``tau_prev`` (N m) the torque change of that step starts the sum, so that
    ``extrema_of(m, tau, 1, tau_prev)`` equals ``extrema_of(m, tau, 0)`` followed by
    ``update_extrema(.., m, tau, tau_prev)``, bit for bit, at half the cost."""
    return {
        "inner_max_abs_tau": np.abs(tau),
        "inner_max_abs_task_error": np.abs(m.task_error),
        "inner_min_D2": m.D2,
        "inner_min_D3": m.D3,
        "inner_min_clearance": m.clearance,
        "inner_abs_dtau_sum": np.zeros(6) if tau_prev is None else np.abs(tau - tau_prev),
        "inner_steps": steps,
    }


def update_extrema(
    ex: dict[str, Any],
    m: Measurement,
    tau: NDArray[np.float64],
    tau_prev: NDArray[np.float64],
) -> None:
    """Fold one inner step (measurement ``m``, torque ``tau`` N m after ``tau_prev``) into
    the extrema ``ex``."""
    np.maximum(ex["inner_max_abs_tau"], np.abs(tau), out=ex["inner_max_abs_tau"])
    np.maximum(
        ex["inner_max_abs_task_error"],
        np.abs(m.task_error),
        out=ex["inner_max_abs_task_error"],
    )
    ex["inner_min_D2"] = min(ex["inner_min_D2"], m.D2)
    ex["inner_min_D3"] = min(ex["inner_min_D3"], m.D3)
    ex["inner_min_clearance"] = min(ex["inner_min_clearance"], m.clearance)
    ex["inner_abs_dtau_sum"] += np.abs(tau - tau_prev)
    ex["inner_steps"] += 1


SATURATION = TORQUE_LIMITS - 1e-12
"""|tau| at or beyond this (N m) is reported as saturated (the limit, less rounding)."""


def _f(v: Any) -> Any:
    """A Python float as numpy float64; anything else unchanged."""
    return np.float64(v) if type(v) is float else v


def step_info(
    m: Measurement,
    tau: NDArray[np.float64],
    tau_cmd: NDArray[np.float64],
    terms: dict[str, float],
    cost: float,
    termination: str | None,
    clipped: bool,
    self_motion: NDArray[np.float64],
    extrema: dict[str, Any],
    *,
    scenario: Scenario,
    mujoco_warnings: dict[str, int],
    obstacle_velocity: NDArray[np.float64] | None = None,
    owned: bool = False,
) -> dict[str, Any]:
    """The env's ``info`` (the keys of its docstring) after a reset or step: measurement
    ``m``, applied and commanded torque (N m), reward terms, cost, termination, whether the
    action was clipped, the self-motion velocity (rad/s), the inner-step extrema and the
    episode's scenario (its ``centre``: the obstacle's now) and the obstacle's velocity
    (m/s, base frame; None: at rest). Every array is a copy (the caller may keep it):
    made here, or, with ``owned``, by the caller, who passes float64 arrays that nothing
    else refers to and a ``terms`` dict of its own (the compiled step: views of one private
    copy of its record)."""
    # Scalars as numpy float64 (a subclass of float, so JSON and arithmetic are unchanged):
    # readers that ask every info value for its ``.dtype`` (TorchRL's default_info_dict_reader)
    # can then read them. (_f converts exactly the Python floats, once, where they are put;
    # an ``owned`` caller passes the measurement's, the cost's and the extrema's scalars as
    # float64 already, and the velocity as a fresh array.)
    q, qd, error = m.q, m.qd, m.task_error
    D2, D3, clearance, t = m.D2, m.D3, m.clearance, m.t
    if not owned:
        q, qd, error = q.copy(), qd.copy(), error.copy()
        tau = np.array(tau, dtype=np.float64)
        tau_cmd = np.array(tau_cmd, dtype=np.float64)
        self_motion = np.array(self_motion, dtype=np.float64)
        extrema = {k: v.copy() if isinstance(v, np.ndarray) else _f(v) for k, v in extrema.items()}
        D2, D3, clearance, t, cost = _f(D2), _f(D3), _f(clearance), _f(t), _f(cost)
        obstacle_velocity = (
            np.zeros(3) if obstacle_velocity is None else np.array(obstacle_velocity, dtype=float)
        )
    info = {
        "q": q,
        "qd": qd,
        "tau": tau,
        "tau_cmd": tau_cmd,
        "task_error": error,
        "D2": D2,
        "D3": D3,
        "clearance": clearance,
        "clearance_links": dict(m.clearance_links),
        "cost": cost,
        "t": t,
        "reward_terms": terms if owned else dict(terms),
        "termination": termination,
        "diverged": termination == "diverged",
        "action_clipped": clipped,
        "saturated": np.abs(tau) >= SATURATION,
        "self_motion": self_motion,
        "mismatch": dict(scenario.mismatch),
        "payload": _f(scenario.payload),
        "obstacle_centre": scenario.centre.copy(),
        "obstacle_velocity": obstacle_velocity,
        "obstacle_radius": _f(scenario.radius),
        "mujoco_warnings": mujoco_warnings,
    }
    info.update(extrema)
    return info
