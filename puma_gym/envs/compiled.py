"""The compiled N-env kernel's configuration, read once from an :class:`EnvConfig`.

One home for what the single env (N = 1, on MuJoCo) and the batched env (any N, either
plant) hand :class:`puma_gym.fast.batch.BatchKernel`: which configurations it implements
(:func:`unsupported`), the trajectory table it samples (:func:`trajectory_table`), its
:class:`~puma_gym.fast.batch.BatchConfig` (:func:`kernel_config`) and the self-motion
mode's control stack (:func:`build_stack`, which the Python step runs too).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.envs import observation as obs_mod
from puma_gym.envs.config import EnvConfig
from puma_gym.envs.measure import (
    COST_MARGIN,
    DIVERGENCE_PENALTY,
    MAX_ANGLE_ERROR,
    MAX_POSITION_ERROR,
    SATURATION,
)
from puma_gym.envs.observation import TASK_INDEX, observation_divisor
from puma_gym.fast.batch import BatchConfig
from puma_gym.plant import make_plant
from puma_gym.plant.base import Plant
from puma_gym.robot.params import LINK_CAPSULE_RADIUS, TORQUE_LIMITS
from puma_gym.task.obstacle import Obstacle
from puma_gym.task.trajectory import Trajectory

__all__ = [
    "BATCHED_SELF_MOTION",
    "build_stack",
    "kernel_config",
    "trajectory_table",
    "unsupported",
]

Arr = NDArray[np.float64]

BATCHED_SELF_MOTION: dict[str, tuple[str, ...]] = {
    "base_controller": ("smc_mdi1", "casif1", "casif2"),
    "avoidance": ("none",),
}
"""The self-motion stacks the batched env runs (with task ``thesis`` or ``position`` and
the clik reference, as every compiled self-motion step); :func:`unsupported` is the one
capability check."""


def unsupported(cfg: EnvConfig, *, batched: bool = True) -> str | None:
    """Why the kernel cannot run ``cfg`` (a sentence), or None if it can: the consistent
    reading; torque mode (any task) or the self-motion mode with the clik reference on the
    thesis or position task.

    ``batched=True`` (the batched env): also no ``render_mode`` and only the
    :data:`BATCHED_SELF_MOTION` stacks, the ones whose batched episodes are tested against
    single envs (to rounding on the analytic plant; widening the list would change what
    ``gym.make_vec`` and the leaderboard route to the batch). ``batched=False`` (the single
    env on MuJoCo, which renders the plant the kernel steps): every controller and
    avoidance method (each of the 28 held bit for bit to the Python step loop)."""
    if batched and cfg.render_mode is not None:
        return "the batched env does not render"
    if not cfg.reading.is_consistent:
        return f"the kernel runs the consistent reading only, got {cfg.reading.name!r}"
    if cfg.action_mode == "self_motion":
        if cfg.task not in ("thesis", "position"):
            return f"self_motion mode is compiled for task 'thesis' or 'position', got {cfg.task!r}"
        if cfg.reference_mode != "clik":
            return f"self_motion mode is compiled for reference_mode 'clik', got {cfg.reference_mode!r}"
        for name, want in BATCHED_SELF_MOTION.items() if batched else ():
            got = getattr(cfg, name)
            if got not in want:
                return f"self_motion mode is batched for {name} in {want} only, got {got!r}"
    return None


@lru_cache(maxsize=8)
def trajectory_table(trajectory: Trajectory, dt: float, task: str) -> tuple[Arr, Arr, Arr, int]:
    """(X_d, Xd_dot, Xdd_d) of ``task`` at t = k dt for k = 0..k_end (rows k), and k_end,
    the first step index with ``k dt >= duration - dt / 2`` (the truncation step)."""
    t_end = trajectory.duration - 0.5 * dt
    k_end = max(int(t_end / dt) - 2, 0)
    while k_end * dt < t_end:
        k_end += 1
    idx = TASK_INDEX[task]
    try:  # the single env measures with the same compiled sampler: the same bits here
        from puma_gym.fast.measure import sample_grid
    except ImportError:  # no numba: the single env samples with numpy too
        grid = None
    else:
        grid = sample_grid(trajectory, dt, k_end + 1)  # None unless a plain Trajectory
    if grid is not None:
        ix = np.asarray(idx)
        out = tuple(np.ascontiguousarray(grid[:, off + ix]) for off in (0, 6, 12))
    else:
        xs, vs, acs = [], [], []
        for k in range(k_end + 1):
            x, v, a = trajectory.sample(k * dt)
            xs.append(x[idx])
            vs.append(v[idx])
            acs.append(a[idx])
        out = tuple(np.ascontiguousarray(np.array(z)) for z in (xs, vs, acs))
    for a in out:
        a.setflags(write=False)
    return out[0], out[1], out[2], k_end


def build_stack(cfg: EnvConfig) -> Any:
    """The self-motion mode's control stack of ``cfg`` (its base controller, avoidance and
    reference on the nominal scenario and the config's reading), on the compiled path unless
    the reading has no kernel (see :func:`puma_gym.control.make_stack`)."""
    from puma_gym.control import make_stack  # lazy: keeps gym.make light in torque mode

    stack = make_stack(
        cfg.base_controller,
        avoidance=cfg.avoidance,
        task=cfg.task,
        tool_length=cfg.tool_length,
        trajectory=cfg.trajectory,
        payload=cfg.payload,
        obstacle=Obstacle(cfg.obstacle_centre, cfg.obstacle_radius),
        reference_mode=cfg.reference_mode,
        ik_branch=cfg.ik_branch,
        avoidance_params=cfg.avoidance_params,
        reading=cfg.reading,
        control_dt=cfg.control_dt,  # the self-motion stack steps at every inner step
        **cfg.controller_params,
    )
    return stack


def kernel_config(cfg: EnvConfig, stack: Any = None) -> BatchConfig:
    """The compiled step's configuration of the validated ``cfg`` (the plant's integration
    settings from the plant the single env builds for it). ``stack``: the self-motion
    mode's control stack (default: a new :func:`build_stack`; the kernel copies its packs
    and leaves it unchanged)."""
    dt = float(cfg.control_dt)
    xd_tab, xdd_tab, _, _ = trajectory_table(cfg.trajectory, dt, cfg.task)
    plant = make_plant(
        cfg.plant, dt=dt, payload=cfg.payload, tool_length=cfg.tool_length, reading=cfg.reading
    )
    w = dict(cfg.reward_weights)
    self_motion = cfg.action_mode == "self_motion"
    if self_motion and stack is None:
        stack = build_stack(cfg)
    return BatchConfig(
        task=cfg.task,
        tool_length=float(cfg.tool_length),
        control_dt=dt,
        action_repeat=int(cfg.action_repeat),
        t_end=float(cfg.trajectory.duration - 0.5 * dt),
        xd_tab=xd_tab,
        xdd_tab=xdd_tab,
        obs_divisor=observation_divisor(cfg.task, cfg.trajectory.duration, cfg.moving_obstacle),
        reward_weights=(float(w["tracking"]), float(w["effort"]), float(w["clearance"])),
        torque_limits=np.asarray(TORQUE_LIMITS, dtype=np.float64),
        saturation=SATURATION,
        capsule_radii=(float(LINK_CAPSULE_RADIUS[2]), float(LINK_CAPSULE_RADIUS[3])),
        q0=np.array(cfg.q0, dtype=np.float64),
        pos_error_scale=obs_mod.POS_ERROR_SCALE,
        angle_error_scale=obs_mod.ANGLE_ERROR_SCALE,
        clearance_margin=float(cfg.clearance_margin),
        cost_margin=COST_MARGIN,
        max_position_error=MAX_POSITION_ERROR,
        max_angle_error=MAX_ANGLE_ERROR,
        divergence_penalty=DIVERGENCE_PENALTY,
        divergence_bound=float(Plant.DIVERGENCE_BOUND),
        substeps=int(getattr(plant, "substeps", 1)),
        friction=bool(plant.friction),
        wrist_friction=bool(getattr(getattr(plant, "model", None), "wrist_friction", False)),
        action_mode=cfg.action_mode,
        self_motion_scale=float(cfg.self_motion_scale),
        ramp=cfg.self_motion_hold == "first_order",
        stack=stack if self_motion else None,
        moving=cfg.moving_obstacle,
        angle_rate_bound=obs_mod.ANGLE_RATE_BOUND / obs_mod.ANGLE_ERROR_RATE_SCALE,
        plant=cfg.plant,
    )
