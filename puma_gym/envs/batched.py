"""``BatchedPuma560AvoidEnv``: N copies of ``Puma560Avoid-v0`` (analytic plant) stepped together.

A :class:`gymnasium.vector.VectorEnv` whose N environments share one set of numpy arrays:
the closed-form dynamics, RK4, kinematics, distances, rewards and observations are
computed for all N at once (:mod:`puma_gym.envs.batched_dynamics`), so the per-env cost of
an inner step falls well below the single env's. :class:`BatchedSB3VecEnv` adapts it to
Stable-Baselines3::

    from puma_gym.envs.batched import BatchedPuma560AvoidEnv
    from puma_gym.envs.batched_sb3 import BatchedSB3VecEnv
    envs = BatchedPuma560AvoidEnv(64, mismatch=0.2, payload_range=(250, 315))
    obs, info = envs.reset(seed=0)                    # (64, 36); env i seeded with 0 + i
    obs, reward, terminated, truncated, info = envs.step(actions)   # actions (64, 6)
    venv = BatchedSB3VecEnv(num_envs=64, action_mode="self_motion")  # for SB3 (PPO, SAC)

Semantics are those of ``gymnasium.vector.SyncVectorEnv`` over N
``Puma560AvoidEnv(plant="analytic", **kwargs)`` (tested in ``tests/envs/test_batched.py``):
the same observation layout, action scaling and clipping, reward terms, cost, termination
and truncation rules and info keys (as arrays over envs, with the ``_key`` masks of
gymnasium's vector info), the same per-env scenario draws (obstacle offset and radius,
payload, mismatch) from per-env generators seeded as ``SyncVectorEnv`` seeds them
(``seed + i``), and the same autoreset (``metadata["autoreset_mode"]``: ``NEXT_STEP`` by
default, ``SAME_STEP`` on request).

Differences from ``SyncVectorEnv`` of single envs:

* numbers agree to rounding, not bitwise (other associations of the same sums, another
  exact 6x6 / 5x5 solver); measured over hundreds of steps: ~1e-13 in the observations,
  ~1e-15 in q, qd; torques of the self-motion mode ~1e-9 N m (high-gain SMC);
* info arrays computed afresh each step are returned as transposed views (not
  C-contiguous), and all ``_key`` masks of one info dict are one shared array;
  ``mujoco_warnings`` is always ``{}``;
* divergence is detected from the state (non-finite or beyond ``DIVERGENCE_BOUND``); the
  scalar plant also treats arithmetic exceptions as divergence, which for finite states
  cannot occur (A(q) is positive definite);
* extra: ``set_state(q, qd, mask)`` (tests and diagnostics), ``full_info=False`` (skip the
  info dict, about 15 % of a torque step at N = 64);
* supported: ``plant="analytic"``; ``action_mode="torque"`` (any task, any
  ``action_repeat``); ``action_mode="self_motion"`` with ``base_controller="smc_mdi1"``,
  ``reference_mode="clik"``, ``avoidance="none"`` and ``task="thesis"`` or ``"position"``
  (the residual agents' configuration: ``Puma560AvoidSelfMotion-v0`` and
  ``Puma560AvoidRedundant-v0``). Other configurations raise ``NotImplementedError``. No
  rendering.

Cost (this 2-core machine shared with other jobs; ``python -m puma_gym.envs.batched``;
"best" = the best block of 10 steps, i.e. without preemption, "CPU" = median on thread CPU
time), inner steps per second in aggregate:

==================  ==========  ==========  ===========  ===========================
mode                N = 1       N = 8       N = 64       one single env (best block)
==================  ==========  ==========  ===========  ===========================
torque, best        3,300       25,500      155,000      6,100 (SyncVectorEnv x64:
torque, CPU         2,800       22,800      120,000      4,100)
self_motion, best   2,100       15,500      90,000       2,600
==================  ==========  ==========  ===========  ===========================

At N = 64 an inner step costs about 6.5 us per env in torque mode (0.4 ms per batched
step) against about 160 us for the single env; at N = 1 the batched env is about half as
fast as the single env (numpy call overhead on one-element arrays).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray

from puma_gym.envs import puma560_avoid as single
from puma_gym.envs.batched_dynamics import (
    DIVERGENCE_BOUND,
    BatchedDynamics,
    BatchedKinematics,
    BatchedStack,
    wrap_angle,
)
from puma_gym.envs.config import EnvConfig
from puma_gym.envs.observation import ObservationLayout, env_spaces, error_scales
from puma_gym.envs.scenario import ScenarioSampler
from puma_gym.robot.kinematics import EULER_SINGULARITY_TOL, EulerSingularityError
from puma_gym.robot.params import LINK_CAPSULE_RADIUS, TORQUE_LIMITS
from puma_gym.task.trajectory import Trajectory

__all__ = ["BatchedPuma560AvoidEnv", "make_batched_env"]  # BatchedSB3VecEnv: batched_sb3

Arr = NDArray[np.float64]

_TL = np.asarray(TORQUE_LIMITS, dtype=np.float64)[:, None]  # (6, 1)
_SAT = _TL - 1e-12
_TERMINATIONS = (None, "collision", "diverged", "tracking")
_COLLISION, _DIVERGED, _TRACKING = 1, 2, 3
_EULER_ROWS = {"thesis": (0, 1), "vertical_free": (1, 2), "position": ()}


@lru_cache(maxsize=8)
def _trajectory_table(trajectory: Trajectory, dt: float, task: str) -> tuple[Arr, Arr, Arr, int]:
    """(X_d, Xd_dot, Xdd_d) of ``task`` at t = k dt for k = 0..k_end (rows k), and k_end,
    the first step index with ``k dt >= duration - dt / 2`` (the truncation step)."""
    t_end = trajectory.duration - 0.5 * dt
    k_end = max(int(t_end / dt) - 2, 0)
    while k_end * dt < t_end:
        k_end += 1
    idx = single._TASK_INDEX[task]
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


class BatchedPuma560AvoidEnv(VectorEnv):
    """N ``Puma560Avoid-v0`` environments on the analytic plant, stepped as one batch.

    Args:
        num_envs: N >= 1.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default, as ``SyncVectorEnv``: the
            step after an episode end resets that env, ignores its action and returns
            reward 0) or ``AutoresetMode.SAME_STEP`` (the env is reset in the step that
            ends the episode; ``info["final_obs"]`` and ``info["final_info"]`` hold the
            terminal observation and info). ``DISABLED`` is not supported.
        full_info: build the full info dict (the single env's keys as arrays, with masks).
            ``False`` returns only ``final_obs`` / ``final_info`` (SAME_STEP) and saves
            about a third of the step time at N = 64.
        **kwargs: the keyword arguments of ``Puma560AvoidEnv`` (validated by
            :class:`~puma_gym.envs.config.EnvConfig`, as the single env's), or
            ``config=EnvConfig(...)``; ``plant`` defaults to (and must be) ``"analytic"``.

    Observations are ``(N, 21 + 3 m)`` float64, actions ``(N, 6)`` in [-1, 1] (float32
    space; any real dtype accepted, as the single env). ``reset(seed=int)`` seeds env i
    with ``seed + i``; ``reset(seed=[...])`` one seed per env; ``options`` are the single
    env's reset options (applied to every env being reset) plus ``reset_mask`` (bool
    (N,)): reset only those envs.
    """

    def __init__(
        self,
        num_envs: int = 64,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        full_info: bool = True,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, (int, np.integer)):
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        mode = AutoresetMode(autoreset_mode)
        if mode is AutoresetMode.DISABLED:
            raise NotImplementedError("autoreset_mode DISABLED is not supported")
        if isinstance(kwargs.get("config"), EnvConfig):
            if len(kwargs) > 1:
                raise ValueError("pass an EnvConfig or keyword arguments, not both")
            cfg = kwargs["config"]
        else:
            kwargs.setdefault("plant", "analytic")
            cfg = EnvConfig.from_kwargs("BatchedPuma560AvoidEnv", **kwargs)
        if cfg.plant != "analytic":
            raise NotImplementedError("BatchedPuma560AvoidEnv runs the analytic plant only")
        if cfg.render_mode is not None:
            raise NotImplementedError("BatchedPuma560AvoidEnv does not render")
        self.config = cfg
        self._scenario = ScenarioSampler(cfg)
        if cfg.action_mode == "self_motion":
            if cfg.task not in ("thesis", "position"):
                raise NotImplementedError(
                    f"self_motion mode is batched for task 'thesis' or 'position', got {cfg.task!r}"
                )
            unsupported = {
                "base_controller": (cfg.base_controller, "smc_mdi1"),
                "reference_mode": (cfg.reference_mode, "clik"),
                "avoidance": (cfg.avoidance, "none"),
            }
            for name, (got, want) in unsupported.items():
                if got != want:
                    raise NotImplementedError(
                        f"self_motion mode is batched for {name}={want!r} only, got {got!r}"
                    )
        self.kwargs = dict(kwargs)
        n = self.num_envs = int(num_envs)
        self.autoreset_mode = mode
        self.full_info = bool(full_info)
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = None
        self.spec = None
        self.closed = False

        # ---- configuration
        self.task = cfg.task
        self.m = m = single.task_dim(self.task)
        self.tool_length = cfg.tool_length
        self.action_mode = cfg.action_mode
        self.dt = cfg.control_dt
        self.action_repeat = cfg.action_repeat
        self.trajectory = cfg.trajectory
        self.duration = cfg.trajectory.duration
        self.reward_weights = dict(cfg.reward_weights)
        self.observation_layout = ObservationLayout(m)
        self._q0 = np.array(cfg.q0, dtype=np.float64)
        self._t_end = self.duration - 0.5 * self.dt
        self._xd_tab, self._xdd_tab, self._xddd_tab, self._k_end = _trajectory_table(
            self.trajectory, self.dt, self.task
        )
        self._euler_rows = _EULER_ROWS[self.task]
        err, rate = error_scales(self.task)
        self._err_scale = err[:, None]
        self._rate_scale = rate[:, None]
        self._desired_scale = np.array(
            [single.POSITION_SCALE] * 3 + [single.ANGLE_SCALE] * (m - 3)
        )[:, None]

        # ---- spaces (those of the single env)
        self.single_observation_space, self.single_action_space = env_spaces(self.task)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n)

        # ---- batched model and state
        self._dyn = BatchedDynamics(n, self.tool_length, friction=True)
        self._kin = BatchedKinematics(n, self.tool_length)
        self._trig_valid = False  # kin.sin/cos are those of the current state
        self._state = np.zeros((12, n))
        self._state_new = np.zeros((12, n))
        self._k = np.zeros(n, dtype=np.int64)
        self._tau_prev = np.zeros((6, n))
        self._z_prev = np.zeros((6, n))  # last action's null-space input (self_motion_hold)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._centre = np.tile(cfg.obstacle_centre[:, None], (1, n))
        self._payload = np.full(n, cfg.payload)
        self._mismatch = np.ones((3, n))  # mass, friction, payload
        self._radius = np.full(n, float(cfg.obstacle_radius))
        self._capsule = np.array([LINK_CAPSULE_RADIUS[2], LINK_CAPSULE_RADIUS[3]])[:, None]
        self._autoreset = np.zeros(n, dtype=bool)
        self._needs_reset = True
        self._obs_buf = np.empty((self.observation_layout.size, n))
        s = self.observation_layout.slices()
        self._slices = {k: (v.start, v.stop) for k, v in s.items()}
        self._stack: Any = None
        if self.action_mode == "self_motion":
            self._stack = BatchedStack(n, _StackSource(cfg), _trajectory_table)
        # measurement of the current state (filled by _measure)
        self._meas: dict[str, Arr] = {}

    # ------------------------------------------------------------------ properties
    @property
    def unwrapped(self) -> BatchedPuma560AvoidEnv:
        return self

    @property
    def t(self) -> Arr:
        """Simulated time of each env (s), ``steps * control_dt``."""
        return np.asarray(self._k * self.dt, dtype=np.float64)

    # ------------------------------------------------------------------ scenario
    def _rng(self, i: int) -> np.random.Generator:
        rng = self._rngs[i]
        if rng is None:
            rng, _ = seeding.np_random()
            self._rngs[i] = rng
        return rng

    def _draw_scenario(
        self, rng: np.random.Generator, options: Mapping[str, Any]
    ) -> tuple[Arr, float, dict[str, float], float]:
        """Obstacle centre, nominal payload, mismatch factors and obstacle radius of one
        episode: the single env's draws and checks (:class:`ScenarioSampler`)."""
        sc = self._scenario.draw(rng, options)
        return sc.centre, sc.payload, sc.mismatch, sc.radius

    def _reset_envs(
        self,
        mask: NDArray[np.bool_],
        seeds: Sequence[int | None] | None = None,
        options: Mapping[str, Any] | None = None,
    ) -> None:
        """Draw the scenarios of the envs in ``mask`` and put them at the start state."""
        options = self._scenario.check_options(options)
        idx = np.flatnonzero(mask)
        drawn = []
        for i in idx.tolist():
            seed_i = None if seeds is None else seeds[i]
            if seed_i is not None:
                self._rngs[i], _ = seeding.np_random(int(seed_i))
            drawn.append(self._draw_scenario(self._rng(i), options))
        for i, (centre, payload, mismatch, radius) in zip(idx.tolist(), drawn, strict=True):
            self._centre[:, i] = centre
            self._radius[i] = radius
            self._payload[i] = payload
            self._mismatch[:, i] = (mismatch["mass"], mismatch["friction"], mismatch["payload"])
        ms = self._mismatch[:, idx]
        self._dyn.set_params(
            idx,
            inertia_scale=ms[0],
            gravity_scale=ms[0],
            friction_scale=ms[1],
            payload=np.minimum(self._payload[idx] * ms[2], 1000.0),
        )
        self._trig_valid = False
        self._state[:6, idx] = self._q0[:, None]
        self._state[6:, idx] = 0.0
        self._k[idx] = 0
        self._tau_prev[:, idx] = 0.0
        self._z_prev[:, idx] = 0.0
        if self._stack is not None:
            self._stack.reset(idx, self._payload[idx])

    # ------------------------------------------------------------------ gym API
    def reset(
        self,
        *,
        seed: int | Sequence[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Arr, dict[str, Any]]:
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)  # type: ignore[arg-type]
            if len(seeds) != n:
                raise ValueError(
                    f"If seeds are passed as a list the length must match num_envs={n} "
                    f"but got length={len(seeds)}."
                )
        options = dict(options or {})
        mask = np.ones(n, dtype=bool)
        if "reset_mask" in options:
            mask = options.pop("reset_mask")
            if not isinstance(mask, np.ndarray) or mask.shape != (n,) or mask.dtype != np.bool_:
                raise ValueError(f"options['reset_mask'] must be a bool array of shape ({n},)")
            if not mask.any():
                raise ValueError("options['reset_mask'] must contain at least one True value")
            if self._needs_reset and not mask.all():
                raise ValueError("the first reset must reset every env")
        self._reset_envs(mask, seeds, options)
        self._autoreset[mask] = False
        self._needs_reset = False
        self._measure(rate=True)
        obs = self._observation()
        zeros6 = np.zeros((6, n))
        info: dict[str, Any] = {}
        if self.full_info:
            info = self._info(
                tau=zeros6,
                tau_cmd=zeros6,
                terms=np.zeros((3, n)),
                cost=(self._meas["clearance"] < single.COST_MARGIN).astype(np.float64),
                code=np.zeros(n, dtype=np.int8),
                clipped=np.zeros(n, dtype=bool),
                self_motion=zeros6,
                extrema=self._extrema_empty(),
            )
            if not mask.all():  # only the envs reset report an info (as SyncVectorEnv)
                info = _mask_info(info, mask)
        return obs, info

    def set_state(self, q: Any, qd: Any, mask: NDArray[np.bool_] | None = None) -> Arr:
        """Put the envs in ``mask`` (default all) at joint state (q, qd), each (N, 6) (rad,
        rad/s), keeping their clock and scenario; return the observations (N, obs).

        For tests and diagnostics, as ``plant.reset(q, qd)`` on a single env's plant."""
        if self._needs_reset:
            raise RuntimeError("BatchedPuma560AvoidEnv: call reset() before set_state()")
        n = self.num_envs
        qa = np.asarray(q, dtype=np.float64).reshape(n, 6).T
        qda = np.asarray(qd, dtype=np.float64).reshape(n, 6).T
        if not (np.all(np.isfinite(qa)) and np.all(np.isfinite(qda))):
            raise ValueError("q and qd must be finite")
        sel = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        self._state[:6, sel] = qa[:, sel]
        self._state[6:, sel] = qda[:, sel]
        self._trig_valid = False
        self._measure(rate=True)
        return self._observation()

    def _check_actions(self, actions: Any) -> tuple[Arr, NDArray[np.bool_]]:
        arr = np.asarray(actions)
        n = self.num_envs
        if arr.shape != (n, 6):
            raise ValueError(f"actions must have shape ({n}, 6), got shape {arr.shape}")
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers (float or int), got dtype {arr.dtype}")
        a = arr.T.astype(np.float64)  # (6, N)
        if -1.0 <= a.min() and a.max() <= 1.0:  # the usual case; also proves finiteness
            return a, np.zeros(n, dtype=bool)
        fin = np.isfinite(a).all(axis=0)
        if not fin.all():
            bad = np.flatnonzero(~fin)
            raise ValueError(f"actions must be finite (envs {bad.tolist()})")
        clipped = np.asarray((np.abs(a) > 1.0).any(axis=0), dtype=bool)
        np.clip(a, -1.0, 1.0, out=a)
        return a, clipped

    def step(
        self, actions: Any
    ) -> tuple[Arr, Arr, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("BatchedPuma560AvoidEnv: call reset() before step()")
        a, clipped = self._check_actions(actions)
        n = self.num_envs
        dt = self.dt
        reset_now = self._autoreset
        any_reset = bool(reset_now.any())
        if any_reset:
            reset_now = reset_now.copy()
            self._reset_envs(reset_now)
            clipped &= ~reset_now
        if self._stack is None and self.action_repeat == 1:
            return self._step_torque_once(a, clipped, reset_now, any_reset)
        active = ~reset_now
        state, new = self._state, self._state_new
        k = self._k
        tau_prev = self._tau_prev
        stack = self._stack
        repeat = self.action_repeat
        terms = np.zeros((3, n))
        cost = np.zeros(n, dtype=bool)
        code = np.zeros(n, dtype=np.int8)
        n_done = np.zeros(n, dtype=np.int64)
        tau = np.zeros((6, n))
        tau_cmd = np.zeros((6, n))
        self_motion = np.zeros((6, n))
        ex_tau = np.zeros((6, n))
        ex_err = np.zeros((self.m, n))
        ex_d = np.full((3, n), np.inf)  # D2, D3, clearance
        ex_dtau = np.zeros((6, n))
        if stack is None:
            cmd_r = a * _TL
            tau_r = np.minimum(cmd_r, _TL)
            np.maximum(tau_r, -_TL, out=tau_r)
            z = z_rate = None
        else:
            z = z_target = a * self.config.self_motion_scale
            ramp = self.config.self_motion_hold == "first_order"
            z_from = self._z_prev.copy()
            self._z_prev[:] = z_target
            self._z_prev[:, reset_now] = 0.0  # a reset env ignores this step's action
            # the ramp's slope (rad/s^2), fed to the reference's qdd_d (the single env's)
            z_rate = (z_target - z_from) / (repeat * dt) if ramp else None
        for r in range(repeat):
            if stack is not None and ramp:  # same expression as the single env: same bits
                z = z_from + (z_target - z_from) * ((r + 1) / repeat)
            if r:
                active &= (n_done == 0) | (k * dt < self._t_end)
                if not active.any():
                    break
            all_active = not any_reset and (r == 0 or bool(active.all()))
            if stack is not None:
                trig = self._kin.dyn_trig() if self._trig_valid else None
                cmd_r = stack.step(k, k * dt, state, z, active, dt, trig, z_rate)
                tau_r = np.minimum(cmd_r, _TL)
                np.maximum(tau_r, -_TL, out=tau_r)
                if not np.isfinite(tau_r.sum()):
                    finite = np.isfinite(cmd_r).all(axis=0)
                    bad = active & ~finite
                    code[bad] = _DIVERGED
                    tau_r[:, ~finite] = 0.0
                    tau[:, bad] = 0.0
                    tau_cmd[:, bad] = cmd_r[:, bad]
                    active &= finite
                    all_active = False
            if all_active:
                tau_cmd[:] = cmd_r
                tau[:] = tau_r
            else:
                tau_cmd[:, active] = cmd_r[:, active]
                tau[:, active] = tau_r[:, active]
            trig = self._kin.dyn_trig() if self._trig_valid else None
            with np.errstate(all="ignore"):
                self._dyn.rk4(state, tau_r, dt, new, trig)
                ok_all = bool(np.abs(new).max() < DIVERGENCE_BOUND)
            if ok_all and all_active:
                stepped = active
                div = None
                state[:] = new
            else:
                with np.errstate(invalid="ignore"):
                    ok = (np.abs(new) < DIVERGENCE_BOUND).all(axis=0)
                stepped = active & ok
                div = active & ~ok
                np.copyto(state, new, where=stepped)
                all_active = False
            self._trig_valid = False
            k += stepped
            self._measure(rate=False)
            mm = self._meas
            st = self._reward_terms(tau_r)
            abs_tau = np.abs(tau_r)
            dtau = np.abs(tau_r - tau_prev)
            low = mm["clearance"] < single.COST_MARGIN
            if all_active:
                terms += st
                cost |= low
                np.maximum(ex_tau, abs_tau, out=ex_tau)
                np.maximum(ex_err, np.abs(mm["task_error"]), out=ex_err)
                np.minimum(ex_d, mm["dc"][0:3], out=ex_d)
                ex_dtau += dtau
                tau_prev[:] = tau_r
            else:
                terms += np.where(stepped, st, 0.0)
                cost |= stepped & low
                np.maximum(ex_tau, np.where(stepped, abs_tau, 0.0), out=ex_tau)
                np.maximum(ex_err, np.where(stepped, np.abs(mm["task_error"]), 0.0), out=ex_err)
                np.minimum(ex_d, np.where(stepped, mm["dc"][0:3], np.inf), out=ex_d)
                ex_dtau += np.where(stepped, dtau, 0.0)
                np.copyto(tau_prev, tau_r, where=stepped)
            n_done += stepped
            if div is not None:
                code[div] = _DIVERGED
            coll = mm["clearance"] < 0.0
            track = mm["pos_err"] > single.MAX_POSITION_ERROR
            if self.m > 3:
                track |= np.abs(mm["task_error"][3:]).max(axis=0) > single.MAX_ANGLE_ERROR
            ended = coll | track
            if ended.any():
                coll &= stepped
                track &= stepped & ~coll
                code[coll] = _COLLISION
                code[track] = _TRACKING
                active &= ~(coll | track)
            if div is not None:
                active &= ~div
            if repeat > 1 and not active.any():
                break
        if stack is not None:
            # info: the null-space projection of the action at the final q_d (zero for a
            # zero action and for the envs reset this step)
            moving = np.any(z != 0.0, axis=0) & ~reset_now
            if moving.any():
                np.copyto(self_motion, stack.null_space_velocity(z), where=moving)
        # per-step averages; divergence penalty
        terms /= np.maximum(n_done, 1)
        diverged = code == _DIVERGED
        if diverged.any():
            terms[:, diverged] = 0.0
            terms[0, diverged] = -self.reward_weights["tracking"] * single.DIVERGENCE_PENALTY
        reward = terms[0] + terms[1]
        reward += terms[2]
        self._measure(rate=True, kinematics_done=True)
        terminated = code != 0
        truncated = ~terminated & (k * dt >= self._t_end)
        obs = self._observation()
        info: dict[str, Any] = {}
        if self.full_info:
            extrema = self._extrema_final(ex_tau, ex_err, ex_d, ex_dtau, n_done.copy())
            cost_f = cost.astype(np.float64)
            if any_reset:  # the envs reset this step report their reset info (SyncVectorEnv)
                cost_f[reset_now] = self._meas["clearance"][reset_now] < single.COST_MARGIN
            info = self._info(tau, tau_cmd, terms, cost_f, code, clipped, self_motion, extrema)
        if any_reset:
            reward[reset_now] = 0.0
        return self._finish(obs, reward, terminated, truncated, info)

    def _finish(
        self,
        obs: Arr,
        reward: Arr,
        terminated: NDArray[np.bool_],
        truncated: NDArray[np.bool_],
        info: dict[str, Any],
    ) -> tuple[Arr, Arr, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Autoreset bookkeeping (NEXT_STEP: flag; SAME_STEP: reset now, final_obs/info)."""
        n = self.num_envs
        done = terminated | truncated
        if self.autoreset_mode is AutoresetMode.SAME_STEP and done.any():
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i]
            final_info = _mask_info(info, done) if self.full_info else {}
            self._reset_envs(done)
            self._measure(rate=True)
            obs = self._observation()
            if self.full_info:
                info = _merge_info(info, self._reset_info(), done)
            info["final_obs"] = final_obs
            info["_final_obs"] = done.copy()
            info["final_info"] = final_info
            info["_final_info"] = done.copy()
            self._autoreset = np.zeros(n, dtype=bool)
        else:
            self._autoreset = done
        return obs, reward, terminated, truncated, info

    def _step_torque_once(
        self,
        a: Arr,
        clipped: NDArray[np.bool_],
        reset_now: NDArray[np.bool_],
        any_reset: bool,
    ) -> tuple[Arr, Arr, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """``step`` for torque actions with one inner step (the default torque mode)."""
        n = self.num_envs
        dt = self.dt
        state, new = self._state, self._state_new
        k = self._k
        tau_cmd = a * _TL
        tau = np.minimum(tau_cmd, _TL)
        np.maximum(tau, -_TL, out=tau)
        if any_reset:
            tau_cmd[:, reset_now] = 0.0
            tau[:, reset_now] = 0.0
        trig = self._kin.dyn_trig() if self._trig_valid else None
        with np.errstate(all="ignore"):
            self._dyn.rk4(state, tau, dt, new, trig)
            ok_all = bool(np.abs(new).max() < DIVERGENCE_BOUND)
        div = None
        if ok_all and not any_reset:
            stepped = None
            state[:] = new
            k += 1
        else:
            with np.errstate(invalid="ignore"):
                ok = (np.abs(new) < DIVERGENCE_BOUND).all(axis=0)
            stepped = ~reset_now & ok
            div = ~reset_now & ~ok
            np.copyto(state, new, where=stepped)
            k += stepped
        self._trig_valid = False
        self._measure(rate=False)
        mm = self._meas
        terms = self._reward_terms(tau)
        code = np.zeros(n, dtype=np.int8)
        cost = mm["clearance"] < single.COST_MARGIN
        coll = mm["clearance"] < 0.0
        track = mm["pos_err"] > single.MAX_POSITION_ERROR
        if self.m > 3:
            track |= np.abs(mm["task_error"][3:]).max(axis=0) > single.MAX_ANGLE_ERROR
        if stepped is not None:
            terms[:, ~stepped] = 0.0
            cost &= stepped
            coll &= stepped
            track &= stepped
        if coll.any() or track.any():
            code[track] = _TRACKING
            code[coll] = _COLLISION
        if div is not None and div.any():
            code[div] = _DIVERGED
            terms[:, div] = 0.0
            terms[0, div] = -self.reward_weights["tracking"] * single.DIVERGENCE_PENALTY
        reward = terms[0] + terms[1]
        reward += terms[2]
        self._measure(rate=True, kinematics_done=True)
        terminated = code != 0
        truncated = k * dt >= self._t_end
        truncated &= ~terminated
        obs = self._observation()
        tau_prev = self._tau_prev
        info: dict[str, Any] = {}
        if self.full_info:
            abs_tau = np.abs(tau)
            dtau = np.abs(tau - tau_prev)
            if stepped is not None:
                abs_tau[:, ~stepped] = 0.0
                dtau[:, ~stepped] = 0.0
                steps = stepped.astype(np.int64)
            else:
                steps = np.ones(n, dtype=np.int64)
            dc = mm["dc"]
            extrema = {
                "inner_max_abs_tau": abs_tau.T,
                "inner_max_abs_task_error": np.abs(mm["task_error"]).T,
                "inner_min_D2": dc[0].copy(),
                "inner_min_D3": dc[1].copy(),
                "inner_min_clearance": dc[2].copy(),
                "inner_abs_dtau_sum": dtau.T,
                "inner_steps": steps,
            }
            cost_f = cost.astype(np.float64)
            if any_reset:  # the envs reset this step report their reset info (SyncVectorEnv)
                cost_f[reset_now] = mm["clearance"][reset_now] < single.COST_MARGIN
            info = self._info(tau, tau_cmd, terms, cost_f, code, clipped, np.zeros((6, n)), extrema)
        if stepped is None:
            tau_prev[:] = tau
        else:
            np.copyto(tau_prev, tau, where=stepped)
        if any_reset:
            reward[reset_now] = 0.0
        return self._finish(obs, reward, terminated, truncated, info)

    def _reset_info(self) -> dict[str, Any]:
        n = self.num_envs
        zeros6 = np.zeros((6, n))
        return self._info(
            tau=zeros6,
            tau_cmd=zeros6,
            terms=np.zeros((3, n)),
            cost=(self._meas["clearance"] < single.COST_MARGIN).astype(np.float64),
            code=np.zeros(n, dtype=np.int8),
            clipped=np.zeros(n, dtype=bool),
            self_motion=zeros6,
            extrema=self._extrema_empty(),
        )

    # ------------------------------------------------------------------ measurements
    def _measure(self, rate: bool, kinematics_done: bool = False) -> None:
        """Task error, distances, clearances (and the error rate) of the current state."""
        state = self._state
        kin = self._kin
        mm = self._meas
        n = self.num_envs
        if not kinematics_done:
            kin.forward(state[:6])
            self._trig_valid = True
            x_d = self._xd_tab.take(self._k, axis=0).T  # (m, N)
            m = self.m
            e = np.empty((m, n))
            np.subtract(x_d[:3], kin.p, out=e[:3])
            if m > 3:
                alpha, beta, gamma = kin.euler()
                angles = (alpha, beta, gamma)
                r0, r1 = self._euler_rows
                np.subtract(x_d[3], angles[r0], out=e[3])
                np.subtract(x_d[4], angles[r1], out=e[4])
                e[3:] = wrap_angle(e[3:])
                mm["alpha"], mm["beta"] = alpha, beta
            mm["x_d"] = x_d
            mm["task_error"] = e
            sq = e[:3] * e[:3]
            pos = sq[0] + sq[1]
            pos += sq[2]
            mm["pos_err"] = np.sqrt(pos)
            # thesis segment distances of links 2 (O2 -> O3) and 3 (O3 -> O4)
            o = kin.o
            a = o[1:3]
            seg = o[2:4] - a
            v = a - self._centre
            ss = seg * seg
            den = ss[:, 0] + ss[:, 1]
            den += ss[:, 2]
            ss = v * seg
            num = ss[:, 0] + ss[:, 1]
            num += ss[:, 2]
            np.negative(num, out=num)
            if den.min() > 0.0:
                num /= den
            else:
                num = np.divide(num, den, out=np.zeros_like(num), where=den > 0.0)
            np.clip(num, 0.0, 1.0, out=num)
            seg *= num[:, None]
            seg += v  # N_i - centre
            seg *= seg
            dc = np.empty((5, n))  # D2, D3, min clearance, clearance of links 2, 3
            d = dc[0:2]
            np.add(seg[:, 0], seg[:, 1], out=d)
            d += seg[:, 2]
            np.sqrt(d, out=d)
            clear = dc[3:5]
            np.subtract(d, self._capsule, out=clear)
            clear -= self._radius
            np.minimum(clear[0], clear[1], out=dc[2])
            mm["dc"] = dc
            mm["clearance_links"] = clear
            mm["clearance"] = dc[2]
        if rate:
            v_t, omega = kin.tool_twist(state[6:])
            xdot = self._xdd_tab.take(self._k, axis=0).T
            er = np.empty((self.m, n))
            np.subtract(xdot[:3], v_t, out=er[:3])
            if self.m > 3:
                # Euler rates E^-1 omega (kinematics.euler_rate_matrix_inverse rows)
                ab = np.empty((2, n))
                ab[0], ab[1] = mm["alpha"], mm["beta"]
                cs, sn = np.cos(ab), np.sin(ab)
                ca, cb, sa, sb = cs[0], cs[1], sn[0], sn[1]
                if float(np.abs(sb).min()) < EULER_SINGULARITY_TOL:
                    raise EulerSingularityError("sin(beta) = 0: the Euler-rate matrix is singular")
                u = ca * omega[0]
                u += sa * omega[1]  # omega . (Ca, Sa, 0)
                rates = {}
                if 0 in self._euler_rows:
                    rates[0] = omega[2] - u * (cb / sb)  # alpha_dot
                if 1 in self._euler_rows:
                    rates[1] = ca * omega[1] - sa * omega[0]  # beta_dot
                if 2 in self._euler_rows:
                    rates[2] = u / sb  # gamma_dot
                r0, r1 = self._euler_rows
                np.subtract(xdot[3], rates[r0], out=er[3])
                np.subtract(xdot[4], rates[r1], out=er[4])
            mm["task_error_rate"] = er

    def _reward_terms(self, tau: Arr) -> Arr:
        """(3, N): tracking, effort, clearance terms of one inner step."""
        w = self.reward_weights
        mm = self._meas
        out = np.empty((3, self.num_envs))
        e = mm["task_error"]
        track = mm["pos_err"] / single.POS_ERROR_SCALE
        if self.m > 3:
            sa = e[3:] * e[3:]
            ang = np.sqrt(sa.sum(axis=0))
            ang /= single.ANGLE_ERROR_SCALE
            track += ang
        np.multiply(track, -w["tracking"], out=out[0])
        out[0] /= 10.0
        u = tau / _TL
        u *= u
        np.sum(u, axis=0, out=out[1])
        out[1] /= 6.0
        out[1] *= -w["effort"]
        x = mm["clearance_links"] / -single.CLEARANCE_MARGIN
        x += 1.0
        np.maximum(x, 0.0, out=x)
        x *= x
        np.add(x[0], x[1], out=out[2])
        out[2] *= -w["clearance"]
        return out

    def _observation(self) -> Arr:
        mm = self._meas
        o = self._obs_buf
        s = self._slices
        state = self._state
        np.divide(state[:6], single.Q_SCALE, out=o[slice(*s["q"])])
        np.divide(state[6:], single.QD_SCALE, out=o[slice(*s["qd"])])
        np.divide(mm["task_error"], self._err_scale, out=o[slice(*s["task_error"])])
        np.divide(mm["task_error_rate"], self._rate_scale, out=o[slice(*s["task_error_rate"])])
        np.divide(mm["x_d"], self._desired_scale, out=o[slice(*s["task_desired"])])
        np.divide(self._centre, single.POSITION_SCALE, out=o[slice(*s["obstacle_centre"])])
        np.divide(mm["dc"][0:2], single.DISTANCE_SCALE, out=o[slice(*s["distances"])])
        np.divide(mm["clearance_links"], single.DISTANCE_SCALE, out=o[slice(*s["clearance"])])
        np.divide(self._k * self.dt, self.duration, out=o[s["phase"][0]])
        np.divide(self._payload, single.PAYLOAD_SCALE, out=o[s["payload"][0]])
        return o.T.copy()

    # ------------------------------------------------------------------ info
    def _extrema_empty(self) -> dict[str, Any]:
        mm = self._meas
        n = self.num_envs
        dc = mm["dc"]
        return {
            "inner_max_abs_tau": np.zeros((n, 6)),
            "inner_max_abs_task_error": np.abs(mm["task_error"]).T,
            "inner_min_D2": dc[0].copy(),
            "inner_min_D3": dc[1].copy(),
            "inner_min_clearance": dc[2].copy(),
            "inner_abs_dtau_sum": np.zeros((n, 6)),
            "inner_steps": np.zeros(n, dtype=np.int64),
        }

    def _extrema_final(
        self, ex_tau: Arr, ex_err: Arr, ex_d: Arr, ex_dtau: Arr, ex_steps: NDArray[np.int64]
    ) -> dict[str, Any]:
        none = ex_steps == 0
        if none.any():  # no inner step completed: the extrema of the current measurement
            mm = self._meas
            ex_err[:, none] = np.abs(mm["task_error"][:, none])
            ex_d[:, none] = mm["dc"][0:3][:, none]
        return {
            "inner_max_abs_tau": ex_tau.T,
            "inner_max_abs_task_error": ex_err.T,
            "inner_min_D2": ex_d[0],
            "inner_min_D3": ex_d[1],
            "inner_min_clearance": ex_d[2],
            "inner_abs_dtau_sum": ex_dtau.T,
            "inner_steps": ex_steps,
        }

    def _info(
        self,
        tau: Arr,
        tau_cmd: Arr,
        terms: Arr,
        cost: Arr,
        code: NDArray[np.int8],
        clipped: NDArray[np.bool_],
        self_motion: Arr,
        extrema: dict[str, Any],
    ) -> dict[str, Any]:
        """The single env's info keys as (N, ...) arrays with gymnasium's ``_key`` masks."""
        n = self.num_envs
        mm = self._meas
        ones = np.ones(n, dtype=bool)
        state = self._state
        term = np.array(_TERMINATIONS, dtype=object)[code]
        clear = mm["clearance_links"]
        # arrays computed afresh for this step are returned as (transposed) views
        info: dict[str, Any] = {
            "q": state[:6].T.copy(),
            "qd": state[6:].T.copy(),
            "tau": tau.T,
            "tau_cmd": tau_cmd.T,
            "task_error": mm["task_error"].T,
            "D2": mm["dc"][0],
            "D3": mm["dc"][1],
            "clearance": mm["dc"][2],
            "clearance_links": {2: clear[0], 3: clear[1], "_2": ones, "_3": ones},
            "cost": cost,
            "t": self._k * self.dt,
            "reward_terms": {
                "tracking": terms[0],
                "effort": terms[1],
                "clearance": terms[2],
                "_tracking": ones,
                "_effort": ones,
                "_clearance": ones,
            },
            "termination": term,
            "diverged": code == _DIVERGED,
            "action_clipped": clipped,
            "saturated": (np.abs(tau) >= _SAT).T,
            "self_motion": self_motion.T,
            "mismatch": {
                "mass": self._mismatch[0].copy(),
                "friction": self._mismatch[1].copy(),
                "payload": self._mismatch[2].copy(),
                "_mass": ones,
                "_friction": ones,
                "_payload": ones,
            },
            "payload": self._payload.copy(),
            "obstacle_centre": self._centre.T.copy(),
            "mujoco_warnings": {},
        }
        info["obstacle_radius"] = self._radius.copy()
        info.update(extrema)
        for key in list(info):
            info[f"_{key}"] = ones
        return info

    def close_extras(self, **kwargs: Any) -> None:
        pass  # no renderer, no simulator resources


def _mask_info(info: dict[str, Any], mask: NDArray[np.bool_]) -> dict[str, Any]:
    """``info`` restricted to the envs in ``mask`` (zeros / None elsewhere), as gymnasium's
    ``_add_info`` builds ``final_info`` from the done envs only."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, dict):
            out[key] = _mask_info(value, mask)
        elif isinstance(key, str) and key.startswith("_"):
            out[key] = mask.copy()
        else:
            v = np.array(value, copy=True)
            if v.dtype == object:
                v[~mask] = None
            else:
                v[~mask] = 0
            out[key] = v
    return out


def _merge_info(
    step_info: dict[str, Any], reset_info: dict[str, Any], mask: NDArray[np.bool_]
) -> dict[str, Any]:
    """Per key: ``reset_info`` for the envs in ``mask``, ``step_info`` elsewhere."""
    out: dict[str, Any] = {}
    for key, value in step_info.items():
        if isinstance(value, dict):
            out[key] = _merge_info(value, reset_info[key], mask)
        elif isinstance(key, str) and key.startswith("_"):
            out[key] = value
        else:
            v = np.array(value, copy=True)
            v[mask] = reset_info[key][mask]
            out[key] = v
    return out


class _StackSource:
    """What :class:`BatchedStack` reads of a single env: the config's control stack, tool
    length (m), start configuration (rad), trajectory and control step (s)."""

    def __init__(self, cfg: EnvConfig) -> None:
        self.stack = single.build_stack(cfg)
        self.tool_length = cfg.tool_length
        self._q0 = cfg.q0
        self.trajectory = cfg.trajectory
        self.control_dt = cfg.control_dt


def make_batched_env(
    num_envs: int = 64, max_episode_steps: int | None = None, **kwargs: Any
) -> BatchedPuma560AvoidEnv:
    """``BatchedPuma560AvoidEnv(num_envs, **kwargs)`` (the vector entry point).

    ``gym.make_vec`` passes the spec's ``max_episode_steps`` (the default horizon): each env
    truncates at its horizon itself, so a limit at or beyond it changes nothing; a shorter
    one is not implemented (it would need a per-env step counter)."""
    env = BatchedPuma560AvoidEnv(num_envs, **kwargs)
    horizon = env.config.horizon
    if max_episode_steps is not None and not (
        isinstance(max_episode_steps, (int, np.integer)) and max_episode_steps >= horizon
    ):
        env.close()
        raise NotImplementedError(
            f"max_episode_steps={max_episode_steps!r}: the batched env truncates at its "
            f"horizon, {horizon} env steps; a shorter limit is not supported"
        )
    return env

