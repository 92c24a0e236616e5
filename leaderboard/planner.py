"""Offline planner over the self-motion: a proof that a blocking scenario can be solved.

For a redundant task (``position``, ``vertical_free``) and a blocking obstacle, the planner
looks for a smooth joint path ``q*(t)`` that realises the task exactly (analytic IK of the
task pose) and keeps links 2-3 clear of the obstacle, then the motion is *verified* in the
full dynamic closed loop through the public env API (:func:`verify_plan`).

The plan (the decision variables)
---------------------------------
The base controller's nominal run fixes the reference's tool orientation ``R_nom(t)`` (the
orientation of its CLIK joint reference ``q_d(t)`` with a zero self-motion input). The plan
turns it by small base-frame rotation angles ``u(t)``, one per axis of
:data:`OFFSET_AXES` (``position``: about x then y, the two angles that move the wrist
centre on its sphere of radius l6 about the tool point; ``vertical_free``: about z, i.e. an
offset of the free Euler angle alpha, the only rotation that keeps beta and gamma)::

    T*(t) = [Rz(u_z) Rx(u_x) Ry(u_y) R_nom(t), p_nom(t)],   q*(t) = IK(T*(t)) (nearest branch)

Each angle is a clamped cubic B-spline on [0, T] with :data:`N_COEF` control points whose
first two are 0 (value and slope 0 at t = 0, so ``q*(0) = q0`` and the motion starts at
rest); the other ``N_COEF - 2`` are the coefficients stored in the shipped plan file. The
search (a seeded (mu/mu, lambda) evolution strategy with step-size adaptation, a few
hundred evaluations of the vectorised kinematic path at the env-step rate, a few seconds)
maximises the minimum capsule clearance along ``q*`` up to :data:`TARGET_CLEARANCE`, with
penalties on the self-motion joint speed beyond :data:`SPEED_LIMIT`, its acceleration
beyond :data:`ACCEL_LIMIT` and on the wrist singularity.

The replay (the env input)
--------------------------
:class:`leaderboard.planned.PlannedSelfMotionPolicy` drives the self-motion env
(``action_mode="self_motion"``, base controller ``smc_mdi1``, no avoidance, clik reference,
the ``Puma560AvoidRedundant-v0`` defaults) with the null-space input
``z_k = N(q_k) [(q*_{k+1} - q*_k) / dt + FEEDBACK_GAIN (q*_k - q_k)]`` (``N`` the null-space
projector of the task Jacobian at the measured q): the planned self-motion velocity with a
proportional pull onto the planned path. ``z`` lies in the null space, so the task is
tracked by the base controller exactly as without it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import BSpline

from baselines.nominal import BASE_CONTROLLER, STEP_DT, NominalRun, nominal_run  # re-exported
from puma_gym.robot import params
from puma_gym.robot.ik import (
    arm_ik_batch,
    branch_of,
    null_space_projector,
    unwrap_to,
    wrist_ik_batch,
)
from puma_gym.robot.kinematics import axis_rotations, task_jacobian
from puma_gym.task.obstacle import link_clearances  # the vectorised clearance's one home
from puma_gym.task.trajectory import Trajectory

__all__ = [
    "BASE_CONTROLLER",
    "OFFSET_AXES",
    "N_COEF",
    "STEP_DT",
    "TARGET_CLEARANCE",
    "SPEED_LIMIT",
    "ACCEL_LIMIT",
    "FEEDBACK_GAIN",
    "SELF_MOTION_SCALE",
    "TASK_BOUND",
    "NominalRun",
    "PlanResult",
    "Verification",
    "nominal_run",
    "link_clearances",
    "offset_angles",
    "planned_path",
    "plan_self_motion",
    "null_space_input",
    "verify_plan",
]


OFFSET_AXES: dict[str, tuple[str, ...]] = {"position": ("x", "y"), "vertical_free": ("z",)}
"""Base-frame rotation axes of the plan's orientation offset, per redundant task."""

N_COEF = 8
"""Control points per offset angle (the first two are fixed at 0: N_COEF - 2 free)."""


PLAN_INTERFACE: dict[str, Any] = {
    "action_repeat": 10,
    "self_motion_hold": "zero_order",
    "self_motion_scale": 0.5,
    "reference_mode": "clik",
}
"""The self-motion interface the plans are made and verified in (``STEP_DT`` = 10 control
steps, the input held between them): the env's generic self-motion defaults, written out
because the registered self-motion ids now default to the agents' interface (40 steps,
first-order hold, ``puma_gym.SELF_MOTION_INTERFACE``), in which a replayed plan would be
another motion. Everything that runs a plan passes these (a test holds them to
``STEP_DT`` and the env's defaults)."""

TARGET_CLEARANCE = 0.005
"""Planned minimum capsule clearance (m) the search aims for. The margin over 0 absorbs the
closed loop's tracking of q*, which is far smaller: verified clearances match the planned
ones to ~0.1 mm (smc_mdi1 tracks its joint reference to ~1e-6 rad)."""

SELF_MOTION_SCALE = float(PLAN_INTERFACE["self_motion_scale"])
"""rad/s per unit action: the plans' ``self_motion_scale`` (the replay clips |a| <= 1)."""

ACCEL_LIMIT = 2.0
"""Largest planned self-motion joint acceleration (rad/s^2) without penalty."""

SPEED_LIMIT = 0.45
"""Largest planned self-motion joint speed (rad/s, per joint) without penalty: below the
0.5 rad/s an action can ask for (self_motion_scale), leaving room for the feedback term."""

FEEDBACK_GAIN = 5.0
"""Gain (1/s) of the replay's pull onto the planned path (null-space part only)."""

TASK_BOUND: dict[str, float] = {"position_m": 0.005, "angle_rad": 0.02}
"""Task-exactness bound of the verification: max tool position error 5 mm, max task angle
error 0.02 rad over the episode (the base controller's own nominal run stays below 1 mm)."""

_WRIST_MARGIN = 0.1  # rad: a plan with |sin q5| below sin(0.1) is refused (wrist singularity)


# --------------------------------------------------------------------------------------
# Geometry: vectorised capsule clearance (the twin of obstacle.capsule_clearance)
# --------------------------------------------------------------------------------------


def path_centres(path: Any, nominal: NominalRun) -> NDArray[np.float64]:
    """A moving obstacle's centre (m, base frame) at each instant of ``nominal`` (n, 3):
    the ``centre`` that makes :func:`plan_self_motion` plan against the moving sphere."""
    return np.array([path.position(float(t)) for t in nominal.t])


# --------------------------------------------------------------------------------------
# The plan: orientation offsets -> joint path
# --------------------------------------------------------------------------------------


def _basis(t: NDArray[np.float64], duration: float) -> NDArray[np.float64]:
    """Clamped cubic B-spline basis (n, N_COEF) on [0, duration], uniform interior knots."""
    k = 3
    interior = np.linspace(0.0, duration, N_COEF - k + 1)[1:-1]
    knots = np.concatenate([[0.0] * (k + 1), interior, [duration] * (k + 1)])
    out = np.empty((len(t), N_COEF))
    tt = np.clip(t, 0.0, duration)
    for i in range(N_COEF):
        c = np.zeros(N_COEF)
        c[i] = 1.0
        out[:, i] = BSpline(knots, c, k, extrapolate=False)(tt)
    return np.nan_to_num(out)


@lru_cache(maxsize=4)
def _basis_cached(n: int, duration: float) -> NDArray[np.float64]:
    b = _basis(np.arange(n, dtype=np.float64) * STEP_DT, duration)
    b.setflags(write=False)
    return b


def offset_angles(coef: NDArray[np.float64], n: int, duration: float) -> NDArray[np.float64]:
    """Offset angles (n, n_axes) rad at the n env-step instants from the free coefficients
    ``coef`` (n_axes, N_COEF - 2): the first two control points of each angle are 0."""
    coef = np.asarray(coef, dtype=np.float64)
    full = np.concatenate([np.zeros((coef.shape[0], 2)), coef], axis=1)
    return _basis_cached(n, float(duration)) @ full.T


def _offset_rotations(task: str, coef: NDArray[np.float64], n: int, duration: float) -> tuple[
    NDArray[np.float64], NDArray[np.float64]
]:
    """(rotation offsets (n, 3, 3), offset angles (n, n_axes)) of the plan ``coef``."""
    axes = OFFSET_AXES[task]
    coef = np.asarray(coef, dtype=np.float64).reshape(len(axes), N_COEF - 2)
    ang = offset_angles(coef, n, duration)
    rot = np.broadcast_to(np.eye(3), (n, 3, 3))
    for j in sorted(range(len(axes)), key=lambda i: "zxy".index(axes[i]), reverse=True):
        rot = axis_rotations(axes[j], ang[:, j]) @ rot  # Rz Rx Ry, applied in that order from the left
    return rot, ang


def planned_path(nominal: NominalRun, coef: NDArray[np.float64]) -> NDArray[np.float64]:
    """The planned joint path q* (n, 6) rad at the env-step instants (see module docstring),
    vectorised: the arm joints from the wrist centre ``p - l6 R* e_z`` of the planned tool
    pose, the wrist joints from its rotation, on the nominal's IK branch, unwrapped about
    the nominal path. NaN where the wrist centre is out of reach."""
    n = len(nominal.t)
    rot, _ = _offset_rotations(nominal.task, coef, n, float(nominal.t[-1]))
    r_plan = rot @ nominal.tool[:, :3, :3]
    pw = nominal.tool[:, :3, 3] - nominal.tool_length * r_plan[:, :, 2]
    b = branch_of(nominal.q_d[0])
    arm = arm_ik_batch(pw, b.shoulder, b.elbow)
    wrist = wrist_ik_batch(r_plan, arm, b.wrist == "flip")
    q = unwrap_to(np.concatenate([arm, wrist], axis=1), nominal.q_d)
    # unwrap along time too (a wrist angle may drift by more than pi from the nominal)
    q[:, 3:] = np.unwrap(q[:, 3:], axis=0)
    return q


# --------------------------------------------------------------------------------------
# Search
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlanResult:
    """Outcome of :func:`plan_self_motion`.

    ``coef`` (n_axes, N_COEF - 2) rad; ``min_clearance`` (m) along the planned path (the
    kinematic value); ``max_speed`` (rad/s) the largest planned self-motion joint speed;
    ``evaluations`` of the path; ``found`` True if ``min_clearance >= TARGET_CLEARANCE``
    with no penalty (speed, acceleration, wrist singularity within their limits).
    """

    coef: NDArray[np.float64]
    min_clearance: float
    max_speed: float
    evaluations: int
    found: bool


def _score(
    nominal: NominalRun, coef: NDArray[np.float64], centre: Any, radius: float
) -> tuple[float, float, float, float]:
    """(cost, min clearance m, max self-motion joint speed rad/s, penalty) of a candidate (lower is
    better): the planned path's clearance up to the target, penalties on its deviation
    speed and acceleration from the nominal beyond the limits and on the wrist singularity."""
    q = planned_path(nominal, coef)
    if not np.all(np.isfinite(q)):
        return 10.0, -1.0, math.inf, 10.0
    clear = float(link_clearances(q, centre, radius).min())
    dev = np.diff(q - nominal.q_d, axis=0) / STEP_DT
    speed = float(np.abs(dev).max())
    accel = float(np.abs(np.diff(dev, axis=0)).max()) / STEP_DT
    wrist = float(np.abs(np.sin(q[:, 4])).min())
    penalty = 0.2 * max(0.0, speed - SPEED_LIMIT) + 0.02 * max(0.0, accel - ACCEL_LIMIT)
    penalty += 1.0 * max(0.0, math.sin(_WRIST_MARGIN) - wrist)
    cost = -min(clear, TARGET_CLEARANCE) + penalty
    cost += 1e-4 * float(np.mean(np.square(coef)))  # prefer the smaller motion among ties
    return cost, clear, speed, penalty


def plan_self_motion(
    task: str,
    centre: Any,
    radius: float,
    tool_length: float = params.DEFAULT_TOOL_LENGTH,
    seed: int = 0,
    max_evaluations: int = 300,
    trajectory: Trajectory | None = None,
) -> PlanResult:
    """Search the orientation-offset coefficients (seeded (mu/mu, lambda)-ES, step-size
    rule of the success ratio) for a path clear of the obstacle; stops at the target.
    ``trajectory``: the scenario's tool path (None: the thesis trajectory). ``centre``: the
    sphere's centre (3,) m, base frame, or one centre per instant of the nominal run (n, 3)
    for a moving obstacle (:func:`path_centres`)."""
    if task not in OFFSET_AXES:
        raise ValueError(f"task must be a redundant task {list(OFFSET_AXES)}, got {task!r}")
    nominal = nominal_run(task, float(tool_length), trajectory)
    rng = np.random.default_rng(seed)
    shape = (len(OFFSET_AXES[task]), N_COEF - 2)
    mean = np.zeros(shape)
    best_cost, best_clear, best_speed, best_pen = _score(nominal, mean, centre, radius)
    best = mean.copy()
    evals = 1
    sigma = 0.4  # rad: a tilt of the approach that moves the wrist centre by ~2 cm
    lam, mu = 8, 3
    weights = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    weights /= weights.sum()
    while evals + lam <= max_evaluations and not (
        best_clear >= TARGET_CLEARANCE and best_pen == 0.0
    ):
        cands = mean + sigma * rng.standard_normal((lam, *shape))
        scored = [_score(nominal, c, centre, radius) for c in cands]
        evals += lam
        order = np.argsort([s[0] for s in scored])
        improved = 0
        for i in order:
            if scored[i][0] < best_cost:
                best_cost, best_clear, best_speed, best_pen = scored[i]
                best = cands[i].copy()
                improved += 1
        mean = np.tensordot(weights, cands[order[:mu]], axes=1)
        sigma *= 1.3 if improved else 0.85
        sigma = float(np.clip(sigma, 0.02, 1.2))
    found = best_clear >= TARGET_CLEARANCE and best_pen == 0.0
    return PlanResult(best, best_clear, best_speed, evals, found)


# --------------------------------------------------------------------------------------
# Replay input and verification
# --------------------------------------------------------------------------------------


def null_space_input(
    q_plan: NDArray[np.float64], k: int, q: NDArray[np.float64], task: str, tool_length: float
) -> NDArray[np.float64]:
    """The replay's null-space input z (rad/s, (6,)) at env step k from the measured q:
    ``N(q) [(q*_{k+1} - q*_k) / STEP_DT + FEEDBACK_GAIN (q*_k - q)]``."""
    k = int(min(max(k, 0), len(q_plan) - 2))
    v = (q_plan[k + 1] - q_plan[k]) / STEP_DT + FEEDBACK_GAIN * (q_plan[k] - q)
    n_proj = null_space_projector(task_jacobian(q, task, tool_length))
    return n_proj @ v


@dataclass(frozen=True)
class Verification:
    """The dynamic closed-loop check of a plan (public env API, full episode).

    ``min_clearance`` (m) over every inner step; ``max_position_error`` (m),
    ``max_angle_error`` (rad, 0 for the position task); ``max_torque_ratio`` max |tau| /
    TORQUE_LIMITS; ``termination`` the env's (None at the horizon); ``t_end`` (s);
    ``clipped`` True if any action left [-1, 1]; ``ok`` all checks passed.
    """

    min_clearance: float
    max_position_error: float
    max_angle_error: float
    max_torque_ratio: float
    termination: str | None
    t_end: float
    clipped: bool
    ok: bool

    def to_dict(self) -> dict[str, Any]:
        return {
            "min_clearance_m": round(self.min_clearance, 5),
            "max_position_error_m": round(self.max_position_error, 6),
            "max_angle_error_rad": round(self.max_angle_error, 6),
            "max_torque_ratio": round(self.max_torque_ratio, 4),
            "termination": self.termination,
            "t_end_s": round(self.t_end, 3),
            "action_clipped": self.clipped,
            "ok": self.ok,
        }


def verify_plan(env_kwargs: dict[str, Any], policy: Any, seed: int = 0) -> Verification:
    """Run ``policy`` (``predict(obs) -> (action, state)``) for one full episode of
    ``gym.make("Puma560Avoid-v0", **env_kwargs)`` and check it: no collision (clearance > 0
    at every inner step), the task within :data:`TASK_BOUND`, torques within the limits
    (the commanded torque never saturated), the episode reaching the horizon."""
    import gymnasium as gym

    import puma_gym  # noqa: F401  (registers the env ids)
    from puma_gym.envs.puma560_avoid import puma_env

    env = gym.make("Puma560Avoid-v0", **env_kwargs)
    try:
        obs, info = env.reset(seed=seed)
        if hasattr(policy, "reset"):
            policy.reset(seed=seed)
        task = puma_env(env).task
        n_pos = 3
        min_c, max_p, max_a, max_tau = math.inf, 0.0, 0.0, 0.0
        clipped = False
        limits = np.asarray(params.TORQUE_LIMITS, dtype=np.float64)
        while True:
            action, _ = policy.predict(obs, deterministic=True)
            obs, _r, term, trunc, info = env.step(action)
            clipped = clipped or bool(info["action_clipped"])
            min_c = min(min_c, float(info["inner_min_clearance"]))
            err = np.asarray(info["inner_max_abs_task_error"], dtype=np.float64)
            max_p = max(max_p, float(np.max(err[:n_pos])))
            if task != "position":
                max_a = max(max_a, float(np.max(err[n_pos:])))
            max_tau = max(max_tau, float(np.max(np.asarray(info["inner_max_abs_tau"]) / limits)))
            if term or trunc:
                break
        termination = info["termination"]
        t_end = float(info["t"])
    finally:
        env.close()
    ok = (
        termination is None
        and min_c > 0.0
        and max_p <= TASK_BOUND["position_m"]
        and max_a <= TASK_BOUND["angle_rad"]
        and max_tau < 1.0
    )
    return Verification(min_c, max_p, max_a, max_tau, termination, t_end, clipped, ok)
