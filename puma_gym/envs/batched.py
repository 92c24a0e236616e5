"""``BatchedPuma560AvoidEnv``: N copies of ``Puma560Avoid-v0`` stepped together.

A :class:`gymnasium.vector.VectorEnv` whose N environments are stepped by one compiled call
(:class:`puma_gym.fast.batch.BatchKernel`, a numba kernel looping over the envs with
``prange``): per env the command (torque, or the fused control stack of the self-motion
mode), the plant step (the closed-form plant's RK4, or MuJoCo's ``mj_step`` called from the
kernel on each env's own ``MujocoPlant``), the measurement, the reward terms and the observation,
with the same compiled pieces the single env runs. This module keeps what is Gymnasium:
validation (:class:`~puma_gym.envs.config.EnvConfig`, as the single env's), scenario draws
(:class:`~puma_gym.envs.scenario.ScenarioSampler`, the single env's), autoreset and the info
dicts.
:class:`BatchedSB3VecEnv` adapts it to Stable-Baselines3::

    from puma_gym.envs.batched import BatchedPuma560AvoidEnv
    from puma_gym.envs.batched_sb3 import BatchedSB3VecEnv
    envs = BatchedPuma560AvoidEnv(64, mismatch=0.2, payload_range=(250, 315))
    obs, info = envs.reset(seed=0)                    # (64, 36); env i seeded with 0 + i
    obs, reward, terminated, truncated, info = envs.step(actions)   # actions (64, 6)
    venv = BatchedSB3VecEnv(num_envs=64, action_mode="self_motion")  # for SB3 (PPO, SAC)

Semantics are those of ``gymnasium.vector.SyncVectorEnv`` over N
``Puma560AvoidEnv(**kwargs)`` (tested in ``tests/envs/test_batched.py``,
``tests/envs/test_make_vec.py`` and ``tests/fast/test_mujoco_kernel.py``):
the same observation layout, action scaling and clipping, reward terms, cost, termination
and truncation rules and info keys (as arrays over envs, with the ``_key`` masks of
gymnasium's vector info), the same per-env scenario draws (obstacle offset and radius,
payload, mismatch) from per-env generators seeded as ``SyncVectorEnv`` seeds them
(``seed + i``), and the same autoreset (``metadata["autoreset_mode"]``: ``NEXT_STEP`` by
default, ``SAME_STEP`` on request).

Differences from ``SyncVectorEnv`` of single envs:

* MuJoCo plant: the same episodes bit for bit (the same ``mj_step`` on the same inputs;
  the friction law, the divergence check and the obstacle's mocap body as
  ``MujocoPlant``); ``mujoco_warnings`` as ``SyncVectorEnv`` batches the single env's
  dicts; the warning text of a step run in parallel (N >= 16) is dropped
  (``puma_gym.fast._mujoco.quiet_mujoco_warnings``);
* analytic plant: numbers agree to rounding (the plant's RK4 and the control stack are the
  same expressions as the single env's numpy plant and compiled stack; the rewards and
  observations differ in the last bits where numpy sums in another order); divergence: a
  state non-finite or beyond ``DIVERGENCE_BOUND``, or a mass matrix that is not positive
  definite at an RK4 stage (the scalar plant's arithmetic failure); ``mujoco_warnings``
  is ``{}``;
* the info arrays of one step are views of one copy of the kernel's record or of one copy
  of the envs' scenario values (not C-contiguous), and all ``_key`` masks of one info dict
  are one shared array;
* extra: ``set_state(q, qd, mask)`` (tests and diagnostics), ``full_info=False`` (skip the
  info dict);
* supported: either plant (the consistent reading); ``action_mode="torque"`` (any task, any
  ``action_repeat``); ``action_mode="self_motion"`` with ``base_controller`` one of
  ``"smc_mdi1"``, ``"casif1"``, ``"casif2"``, ``reference_mode="clik"``, ``avoidance="none"``
  (:data:`BATCHED_SELF_MOTION`) and ``task="thesis"`` or ``"position"`` (the residual
  agents' configuration: ``Puma560AvoidSelfMotion-v0`` and ``Puma560AvoidRedundant-v0``). Other configurations raise ``NotImplementedError``. No
  rendering.

``gym.make_vec(id, num_envs=N, **kwargs)`` (default ``vectorization_mode=
"vector_entry_point"``) calls :func:`make_vector_env`, which resolves ``kwargs`` with
:class:`~puma_gym.envs.config.EnvConfig` as ``gym.make`` does and returns

* this env when the configuration is one it implements (above: either plant; no
  ``render_mode``, the env checker off as registered, ``max_episode_steps`` at or beyond
  the horizon, autoreset ``NEXT_STEP`` or ``SAME_STEP``): ``gym.make``'s episodes, bit
  for bit on MuJoCo and to rounding on the analytic plant;
* otherwise (rendering, avoidance, other base controllers, readings, a shorter
  ``max_episode_steps``, autoreset ``DISABLED``) a ``gymnasium.vector.SyncVectorEnv`` of N
  ``gym.make(id, **kwargs)``: the same code path, so the same episodes bit for bit and the
  same errors (tested in ``tests/envs/test_make_vec.py``).

``vectorization_mode="sync"`` / ``"async"`` are gymnasium's own (single envs always).
``make_batched_env`` builds this env whatever the plant keyword says (``plant`` defaults to
``"analytic"`` here), for benchmarks and direct use.

Cost: ``make bench`` (section "Vector env") rows ``batched env N=...`` in inner steps per
second, beside the floor rows ``compiled plant floor N=64`` (N bare compiled RK4 steps) and
``N bare mj_step`` (the MuJoCo rows' reference) and ``SyncVectorEnv`` of single envs, all
measured in the same run.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray

from puma_gym.envs.compiled import (
    BATCHED_SELF_MOTION,
    kernel_config,
    trajectory_table,
    unsupported,
)
from puma_gym.envs.config import EnvConfig
from puma_gym.envs.measure import COST_MARGIN
from puma_gym.envs.observation import ObservationLayout, env_spaces
from puma_gym.envs.scenario import ScenarioSampler
from puma_gym.fast._batch import (
    ACTIONS_BEYOND,
    ACTIONS_IN_RANGE,
    DIVERGED,
    SUMMARY_DONE,
    SUMMARY_STATUS,
    TERMINATION_NAMES,
    action_status,
)
from puma_gym.fast.batch import (
    ENV_LAYOUT,
    REC_LAYOUT,
    BatchKernel,
    BatchKernelError,
    entry_point,
)
from puma_gym.fast.measure import MEASURE_LAYOUT
from puma_gym.plant import make_plant
from puma_gym.plant.base import Plant
from puma_gym.robot.kinematics import EulerSingularityError, task_dim

__all__ = [
    "BATCHED_SELF_MOTION", "BatchedPuma560AvoidEnv", "make_batched_env", "make_vector_env",
]  # BatchedSB3VecEnv: batched_sb3

Arr = NDArray[np.float64]

_TERMINATIONS = np.array(TERMINATION_NAMES, dtype=object)
DIVERGENCE_BOUND = Plant.DIVERGENCE_BOUND
"""Joint states (rad, rad/s) at or beyond this magnitude count as divergence (as the plants)."""
_M = MEASURE_LAYOUT.at
_REC = REC_LAYOUT
# plain-int offsets for the per-step Python code (IntEnum lookups cost ~0.2 us each)
_REC_SLICES = {k: REC_LAYOUT.slice(k) for k in REC_LAYOUT.widths}
_M_E, _M_D2, _M_D3 = (MEASURE_LAYOUT.offset[k] for k in ("E", "D2", "D3"))
_R_CLEARANCE, _R_COST, _R_N_DONE, _R_REWARD, _R_CODE, _R_MJ_WARN, _R_T, _R_TRUNC = (
    REC_LAYOUT.offset[k]
    for k in ("CLEARANCE", "COST", "N_DONE", "REWARD", "CODE", "MJ_WARN", "T", "TRUNC")
)
_S_TAU, _S_TAU_CMD, _S_CLEAR, _S_TERMS, _S_EX_D, _S_EX_TAU, _S_EX_DTAU = (
    _REC_SLICES[k] for k in ("TAU", "TAU_CMD", "CLEAR", "TERMS", "EX_D", "EX_TAU", "EX_DTAU")
)
_S_SAT, _S_SELF_MOTION = _REC_SLICES["SAT"], _REC_SLICES["SELF_MOTION"]
_R_E = REC_LAYOUT.offset["MEAS"] + _M_E  # the task error's columns in the record
_R_D2, _R_D3 = (REC_LAYOUT.offset["MEAS"] + k for k in (_M_D2, _M_D3))
_R_EX_ERR = REC_LAYOUT.offset["EX_ERR"]
_ENV_CENTRE, _ENV_VELOCITY = ENV_LAYOUT.slice("CENTRE"), ENV_LAYOUT.slice("VELOCITY")
# the per-episode scenario values of the info dict, one (N, 8) buffer (one copy per step)
_EP_MISMATCH, _EP_PAYLOAD, _EP_CENTRE, _EP_RADIUS = slice(0, 3), 3, slice(4, 7), 7


class BatchedPuma560AvoidEnv(VectorEnv):
    """N ``Puma560Avoid-v0`` environments stepped as one compiled batch (either plant).

    Args:
        num_envs: N >= 1.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (default, as ``SyncVectorEnv``: the
            step after an episode end resets that env, ignores its action and returns
            reward 0) or ``AutoresetMode.SAME_STEP`` (the env is reset in the step that
            ends the episode; ``info["final_obs"]`` and ``info["final_info"]`` hold the
            terminal observation and info). ``DISABLED`` is not supported.
        full_info: build the full info dict (the single env's keys as arrays, with masks).
            ``False`` returns only ``final_obs`` / ``final_info`` (SAME_STEP) and saves
            about a sixth of the step time at N = 64 (``make bench``: the rows ``batched
            env N=64`` and ``... full_info=False``).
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
        why = unsupported(cfg)
        if why is not None:
            raise NotImplementedError(f"BatchedPuma560AvoidEnv: {why}")
        self.config = cfg
        self._scenario = ScenarioSampler(cfg)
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
        self.m = task_dim(self.task)
        self.tool_length = cfg.tool_length
        self.action_mode = cfg.action_mode
        self.dt = cfg.control_dt
        self.action_repeat = cfg.action_repeat
        self.trajectory = cfg.trajectory
        self.duration = cfg.trajectory.duration
        self.reward_weights = dict(cfg.reward_weights)
        self.moving_obstacle = cfg.moving_obstacle
        self.observation_layout = ObservationLayout(self.m, self.moving_obstacle)
        self._q0 = np.array(cfg.q0, dtype=np.float64)
        self._t_end = self.duration - 0.5 * self.dt
        self._xd_tab, self._xdd_tab, self._xddd_tab, self._k_end = trajectory_table(
            self.trajectory, self.dt, self.task
        )
        # ---- spaces (those of the single env)
        self.single_observation_space, self.single_action_space = env_spaces(
            self.task, self.moving_obstacle, self.trajectory, cfg.tool_length, self.dt,
            cfg.observation_dtype,
        )
        self._obs_dtype = np.dtype(cfg.observation_dtype)
        self.observation_space = gym.vector.utils.batch_space(self.single_observation_space, n)
        self.action_space = gym.vector.utils.batch_space(self.single_action_space, n)

        # ---- the compiled N-env step and its buffers (puma_gym.fast.batch)
        self._rngs: list[np.random.Generator | None] = [None] * n
        # each env's scenario, as the info dict reports it: one buffer, which _info copies
        # once per step (_mismatch, _payload, _centre, _radius: views of it)
        self._episode = np.zeros((n, 8))
        self._mismatch[:] = 1.0
        self._payload[:] = cfg.payload
        self._centre[:] = cfg.obstacle_centre
        self._radius[:] = float(cfg.obstacle_radius)
        self._autoreset = np.zeros(n, dtype=bool)
        self._any_autoreset = False  # self._autoreset.any(), kept (a numpy any() is ~1 us)
        self._needs_reset = True
        self._kernel = BatchKernel(n, kernel_config(cfg))
        # the compiled step's own action and skip buffers, bound once (step() copies the
        # caller's actions in; BatchKernel.bind says what binding saves)
        self._actions = np.zeros((n, 6))
        self._skip = np.zeros(n, dtype=bool)
        self._bound: tuple[Any, Any, Any] | None = None  # (step, step with skip, check)
        self._all_envs = np.ones(n, dtype=bool)  # the info's "_key" masks (copied per step)
        # the MuJoCo plant: one MujocoPlant per env (its own mjModel, for the per-env
        # mismatch), stepped by the kernel through its mjData (puma_gym.fast._mujoco)
        self._plants: list[Any] = []
        if cfg.plant == "mujoco":
            for i in range(n):
                plant = make_plant(
                    "mujoco", dt=cfg.control_dt, payload=cfg.payload,
                    tool_length=cfg.tool_length, reading=cfg.reading,
                )
                self._plants.append(plant)
                self._kernel.attach_mujoco(i, plant)
        self._mask_keys: tuple[str, ...] | None = None

    # ------------------------------------------------------------------ properties
    # The scenario's columns of self._episode, as properties rather than attributes: a view
    # kept as an attribute would be pickled (and deep-copied) as an array of its own, and
    # a copied env would then write its next scenarios where _info does not read them.
    @property
    def _mismatch(self) -> Arr:
        """(N, 3) mismatch factors: mass, friction, payload."""
        return self._episode[:, _EP_MISMATCH]

    @property
    def _payload(self) -> Arr:
        """(N,) nominal payload (N)."""
        return self._episode[:, _EP_PAYLOAD]

    @property
    def _centre(self) -> Arr:
        """(N, 3) obstacle centre of the episode (m)."""
        return self._episode[:, _EP_CENTRE]

    @property
    def _radius(self) -> Arr:
        """(N,) obstacle radius (m)."""
        return self._episode[:, _EP_RADIUS]

    @property
    def unwrapped(self) -> BatchedPuma560AvoidEnv:
        return self

    @property
    def t(self) -> Arr:
        """Simulated time of each env (s), ``steps * control_dt``."""
        return np.asarray(self._kernel.k * self.dt, dtype=np.float64)

    # ------------------------------------------------------------------ scenario
    def _rng(self, i: int) -> np.random.Generator:
        rng = self._rngs[i]
        if rng is None:
            rng, _ = seeding.np_random()
            self._rngs[i] = rng
        return rng

    def _draw_scenario(
        self, rng: np.random.Generator, options: Mapping[str, Any]
    ) -> tuple[Arr, float, dict[str, float], float, Any]:
        """Obstacle centre, nominal payload, mismatch factors, obstacle radius and path (or
        None) of one episode: the single env's draws and checks (:class:`ScenarioSampler`)."""
        sc = self._scenario.draw(rng, options)
        return sc.centre, sc.payload, sc.mismatch, sc.radius, sc.path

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
        kern = self._kernel
        for i, (centre, payload, mismatch, radius, path) in zip(
            idx.tolist(), drawn, strict=True
        ):
            ms = (mismatch["mass"], mismatch["friction"], mismatch["payload"])
            self._centre[i] = centre
            self._radius[i] = radius
            self._payload[i] = payload
            self._mismatch[i] = ms
            kern.set_scenario(
                i, centre, radius, payload, ms[0], ms[1], min(payload * ms[2], 1000.0), path
            )
        kern.reset_envs(idx)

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
        self._any_autoreset = bool(self._autoreset.any())
        self._needs_reset = False
        self._observe(mask)
        obs = self._kernel.obs.astype(self._obs_dtype)
        info: dict[str, Any] = {}
        if self.full_info:
            info = self._reset_info()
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
        qa = np.asarray(q, dtype=np.float64).reshape(n, 6)
        qda = np.asarray(qd, dtype=np.float64).reshape(n, 6)
        if not (np.all(np.isfinite(qa)) and np.all(np.isfinite(qda))):
            raise ValueError("q and qd must be finite")
        sel = np.ones(n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        try:
            self._kernel.set_state(qa, qda, sel)
        except BatchKernelError as exc:  # the single env raises this from its measurement
            raise EulerSingularityError(str(exc)) from None
        return self._kernel.obs.astype(self._obs_dtype)

    def _observe(self, sel: NDArray[np.bool_]) -> None:
        try:
            self._kernel.observe(sel)
        except BatchKernelError as exc:  # the single env raises this from its measurement
            raise EulerSingularityError(str(exc)) from None

    def _calls(self) -> tuple[Any, Any, Any]:
        """The bound compiled calls: the step without and with the skip mask, the action
        check (made on first use: they hold entry points, which do not pickle)."""
        if self._bound is None:
            kern = self._kernel
            self._bound = (
                kern.bind(self._actions),
                kern.bind(self._actions, self._skip),
                entry_point(action_status, (self._actions,)),
            )
        return self._bound

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_bound"] = None
        return state

    def _load_actions(self, actions: Any, check: Any) -> NDArray[np.bool_] | None:
        """Validate ``actions`` (N, 6), copy them into the kernel's buffer and clip them to
        [-1, 1]; returns the envs whose action was clipped, or None when none was."""
        arr = np.asarray(actions)
        n = self.num_envs
        if arr.shape != (n, 6):
            raise ValueError(f"actions must have shape ({n}, 6), got shape {arr.shape}")
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"actions must be real numbers (float or int), got dtype {arr.dtype}")
        a = self._actions
        np.copyto(a, arr, casting="unsafe")  # (any real dtype, as np.asarray(float64) would)
        st = check(a)
        if st == ACTIONS_IN_RANGE:  # the usual case
            return None
        if st != ACTIONS_BEYOND:
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
            raise ValueError(f"actions must be finite (envs {bad.tolist()})")
        clipped = np.asarray((np.abs(a) > 1.0).any(axis=1), dtype=bool)
        np.clip(a, -1.0, 1.0, out=a)
        return clipped

    def step(
        self, actions: Any
    ) -> tuple[Arr, Arr, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError("BatchedPuma560AvoidEnv: call reset() before step()")
        step_all, step_skip, check = self._bound or self._calls()
        clipped = self._load_actions(actions, check)
        kern = self._kernel
        if self._any_autoreset:
            reset_now = self._autoreset.copy()
            self._reset_envs(reset_now)
            if clipped is not None:
                clipped &= ~reset_now
            np.copyto(self._skip, reset_now)
            summary = step_skip()
        else:
            summary = step_all()
        if summary & SUMMARY_STATUS:
            try:
                kern.check()
            except BatchKernelError as exc:
                if exc.kind == "rate":  # the single env raises this from its measurement
                    raise EulerSingularityError(str(exc)) from None
                raise
        rec = kern.rec.copy()  # one copy per step: every info array is a view of it
        obs = kern.obs.astype(self._obs_dtype)
        reward = rec[:, _R_REWARD].copy()
        terminated = rec[:, _R_CODE].astype(bool)  # (codes 0..3; faster than != 0)
        truncated = rec[:, _R_TRUNC].astype(bool)  # the kernel's: not terminated, k dt >= t_end
        any_done = bool(summary & SUMMARY_DONE)
        info: dict[str, Any] = {}
        if self.full_info:
            info = self._info(rec, any_done, clipped)
        return self._finish(obs, reward, terminated, truncated, info, any_done)

    def _finish(
        self,
        obs: Arr,
        reward: Arr,
        terminated: NDArray[np.bool_],
        truncated: NDArray[np.bool_],
        info: dict[str, Any],
        any_done: bool,
    ) -> tuple[Arr, Arr, NDArray[np.bool_], NDArray[np.bool_], dict[str, Any]]:
        """Autoreset bookkeeping (NEXT_STEP: flag; SAME_STEP: reset now, final_obs/info)."""
        n = self.num_envs
        if not any_done:
            if self._any_autoreset:
                self._autoreset = np.zeros(n, dtype=bool)
                self._any_autoreset = False
            return obs, reward, terminated, truncated, info
        done = terminated | truncated
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            final_obs = np.full(n, None, dtype=object)
            for i in np.flatnonzero(done):
                final_obs[i] = obs[i]
            final_info = _mask_info(info, done) if self.full_info else {}
            self._reset_envs(done)
            self._observe(done)
            obs = obs.copy()
            obs[done] = self._kernel.obs[done]
            if self.full_info:
                info = _merge_info(info, self._reset_info(), done)
            info["final_obs"] = final_obs
            info["_final_obs"] = done.copy()
            info["final_info"] = final_info
            info["_final_info"] = done.copy()
            self._autoreset = np.zeros(n, dtype=bool)
            self._any_autoreset = False
        else:
            self._autoreset = done
            self._any_autoreset = True
        return obs, reward, terminated, truncated, info

    # ------------------------------------------------------------------ info
    def _reset_info(self) -> dict[str, Any]:
        """The info of envs at their reset state (the single env's reset info)."""
        rec = self._kernel.rec.copy()
        at = _REC.at
        m = self.m
        for name in ("TAU", "TAU_CMD", "TERMS", "CODE", "N_DONE", "EX_TAU", "EX_DTAU",
                     "SELF_MOTION", "MJ_WARN", "TRUNC", "SAT"):  # (a reset plant has no warning)
            _REC.view(rec, name)[:] = 0.0
        meas = _REC.view(rec, "MEAS")
        rec[:, at.EX_ERR : at.EX_ERR + m] = np.abs(meas[:, _M.E : _M.E + m])
        rec[:, at.EX_D] = meas[:, _M.D2]
        rec[:, at.EX_D + 1] = meas[:, _M.D3]
        rec[:, at.EX_D + 2] = rec[:, at.CLEARANCE]
        rec[:, at.COST] = rec[:, at.CLEARANCE] < COST_MARGIN
        rec[:, at.T] = self._kernel.k * self.dt
        return self._info(rec, False, None)

    def _info(
        self, rec: Arr, any_done: bool, clipped: NDArray[np.bool_] | None
    ) -> dict[str, Any]:
        """The single env's info keys as (N, ...) arrays with gymnasium's ``_key`` masks:
        views of ``rec`` (this step's copy of the kernel's record) and of one copy of the
        scenario buffer. ``any_done``: some env terminated (else no termination code is
        read); ``clipped``: the envs whose action was clipped (None: none).

        This runs at every step of a vector loop, so it is written for speed: each numpy
        call costs about a microsecond whatever its size, and a step whose Python outlasts
        the OpenMP worker's spin (``puma_gym.fast._batch``) pays the worker's wake-up."""
        n = self.num_envs
        m = self.m
        ones = self._all_envs.copy()  # (np.ones: 4x the time of a copy)
        tau = rec[:, _S_TAU]
        clear = rec[:, _S_CLEAR]
        terms = rec[:, _S_TERMS]
        ex_d = rec[:, _S_EX_D]
        state = self._kernel.state.copy()
        ep = self._episode.copy()
        if any_done:
            code = rec[:, _R_CODE].astype(np.int8)
            termination = _TERMINATIONS[code]
            diverged = code == DIVERGED
        else:
            termination = np.empty(n, dtype=object)  # (None everywhere: no termination)
            diverged = np.zeros(n, dtype=bool)
        if self.moving_obstacle:
            envp = self._kernel.envp
            centre = envp[:, _ENV_CENTRE].copy()
            velocity = envp[:, _ENV_VELOCITY].copy()
        else:
            centre = ep[:, _EP_CENTRE]
            velocity = np.zeros((n, 3))
        info: dict[str, Any] = {
            "q": state[:, :6],
            "qd": state[:, 6:],
            "tau": tau,
            "tau_cmd": rec[:, _S_TAU_CMD],
            "task_error": rec[:, _R_E : _R_E + m],
            "D2": rec[:, _R_D2],
            "D3": rec[:, _R_D3],
            "clearance": rec[:, _R_CLEARANCE],
            "clearance_links": {2: clear[:, 0], 3: clear[:, 1], "_2": ones, "_3": ones},
            "cost": rec[:, _R_COST],
            "t": rec[:, _R_T],
            "reward_terms": {
                "tracking": terms[:, 0],
                "effort": terms[:, 1],
                "clearance": terms[:, 2],
                "_tracking": ones,
                "_effort": ones,
                "_clearance": ones,
            },
            "termination": termination,
            "diverged": diverged,
            "action_clipped": np.zeros(n, dtype=bool) if clipped is None else clipped,
            "saturated": rec[:, _S_SAT].astype(bool),  # (0.0 / 1.0; 2x faster than != 0)
            "self_motion": rec[:, _S_SELF_MOTION],
            "mismatch": {
                "mass": ep[:, 0],
                "friction": ep[:, 1],
                "payload": ep[:, 2],
                "_mass": ones,
                "_friction": ones,
                "_payload": ones,
            },
            "payload": ep[:, _EP_PAYLOAD],
            "obstacle_centre": centre,
            "obstacle_velocity": velocity,
            "obstacle_radius": ep[:, _EP_RADIUS],
            "mujoco_warnings": self._mujoco_warnings(rec),
            "inner_max_abs_tau": rec[:, _S_EX_TAU],
            "inner_max_abs_task_error": rec[:, _R_EX_ERR : _R_EX_ERR + m],
            "inner_min_D2": ex_d[:, 0],
            "inner_min_D3": ex_d[:, 1],
            "inner_min_clearance": ex_d[:, 2],
            "inner_abs_dtau_sum": rec[:, _S_EX_DTAU],
            "inner_steps": rec[:, _R_N_DONE].astype(np.int64),
        }
        keys = self._mask_keys
        if keys is None:  # the "_key" masks of gymnasium's vector info, one per key
            keys = self._mask_keys = tuple(f"_{k}" for k in info)
        for key in keys:  # (faster than dict.fromkeys + update)
            info[key] = ones
        return info

    def _mujoco_warnings(self, rec: Arr) -> dict[str, Any]:
        """MuJoCo's warning counts since each env's reset, as ``SyncVectorEnv`` batches the
        single env's dicts: ``{name: counts (N,), "_name": envs that have it}``; ``{}``
        when no env has a warning (always on the analytic plant)."""
        counts = rec[:, _R_MJ_WARN]
        if not self._plants or not counts.any():
            return {}
        n = self.num_envs
        out: dict[str, Any] = {}
        for i in np.flatnonzero(counts):
            for name, c in self._plants[i].warnings().items():
                if name not in out:
                    out[name] = np.zeros(n, dtype=np.int64)
                    out["_" + name] = np.zeros(n, dtype=bool)
                out[name][i] = c
                out["_" + name][i] = True
        return out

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
            out[key] = mask & np.asarray(value, dtype=bool)  # envs that have the key and are in mask
        else:
            v = np.array(value, copy=True)
            if v.dtype == object:
                v[~mask] = None
            else:
                v[~mask] = 0
            out[key] = v
    for key in [k for k in out if isinstance(k, str) and k.startswith("_")]:
        if not out[key].any() and key[1:] in out:  # no env in mask reports it (a MuJoCo
            del out[key], out[key[1:]]  # warning of another env): as gymnasium, no key
    return out


def _merge_info(
    step_info: dict[str, Any], reset_info: dict[str, Any], mask: NDArray[np.bool_]
) -> dict[str, Any]:
    """Per key: ``reset_info`` for the envs in ``mask``, ``step_info`` elsewhere."""
    out: dict[str, Any] = {}
    for key, value in step_info.items():
        if isinstance(value, dict):
            out[key] = _merge_info(value, reset_info.get(key, {}), mask)
        elif isinstance(key, str) and key.startswith("_"):
            out[key] = value
        elif key not in reset_info:
            # a key the reset envs do not report (a MuJoCo warning counted before their
            # episode ended): as SyncVectorEnv, those envs drop out of its mask, and the key
            # goes when no env reports it any more
            keep = np.asarray(step_info.get(f"_{key}", np.ones(mask.shape, bool))) & ~mask
            if keep.any():
                v = np.array(value, copy=True)
                v[mask] = 0
                out[key] = v
                out[f"_{key}"] = keep
        else:
            v = np.array(value, copy=True)
            v[mask] = reset_info[key][mask]
            out[key] = v
    for key in [k for k in out if isinstance(k, str) and k.startswith("_")]:
        if key[1:] not in out and key[1:] in step_info:
            del out[key]  # its key was dropped above
    return out


def make_batched_env(
    num_envs: int = 64, max_episode_steps: int | None = None, **kwargs: Any
) -> BatchedPuma560AvoidEnv:
    """``BatchedPuma560AvoidEnv(num_envs, **kwargs)`` (:func:`make_vector_env` returns it
    where it applies).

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


_MAKE_KEYWORDS = ("max_episode_steps", "disable_env_checker")
"""Keywords of ``gym.make`` itself (not of the env) that ``gym.make_vec`` passes on."""


def make_vector_env(env_id: str, num_envs: int = 1, **kwargs: Any) -> VectorEnv:
    """The vector entry point of the registered id ``env_id`` (``gym.make_vec(env_id,
    num_envs=N, **kwargs)``, whose default ``vectorization_mode`` is
    ``"vector_entry_point"``): N envs with the episodes of ``gym.make(env_id, **kwargs)``.

    ``kwargs`` are those of ``gym.make`` (the env's keywords, resolved by
    :class:`~puma_gym.envs.config.EnvConfig` as ``gym.make``'s; ``max_episode_steps``,
    ``disable_env_checker``) plus ``autoreset_mode`` (default ``NEXT_STEP``) and
    ``full_info`` (default True; False only for the batched env). Returns

    * :class:`BatchedPuma560AvoidEnv` (through :func:`make_batched_env`) when the batch
      implements the configuration (either plant; no ``render_mode``, the consistent
      reading, the supported self-motion stacks, the env checker disabled as the ids
      register it, ``max_episode_steps`` at or beyond the horizon, autoreset ``NEXT_STEP``
      or ``SAME_STEP``): the episodes of ``gym.make`` bit for bit on MuJoCo (the same
      ``mj_step`` on the same inputs; tested) and to rounding on the analytic plant
      (``tests/envs/test_batched.py``);
    * else ``gymnasium.vector.SyncVectorEnv`` over N ``gym.make(env_id, **kwargs)``: the
      same code path as ``gym.make``, so the same episodes bit for bit, every keyword
      (rendering, ``rgb_array_list``, a shorter ``max_episode_steps``) and the same errors
      (an unknown keyword names itself and ``env_id``). The default plant is MuJoCo, as
      ``gym.make``'s; ``vectorization_mode="sync"`` always gives this.
    """
    if isinstance(num_envs, (bool, np.bool_)) or not isinstance(num_envs, (int, np.integer)):
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    if num_envs < 1:
        raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
    autoreset_mode = AutoresetMode(kwargs.pop("autoreset_mode", AutoresetMode.NEXT_STEP))
    full_info = kwargs.pop("full_info", True)
    make_kwargs = {k: kwargs.pop(k) for k in _MAKE_KEYWORDS if k in kwargs}
    if kwargs.get("render_mode") is None and make_kwargs.get("disable_env_checker") is not False:
        try:
            cfg: EnvConfig | None = EnvConfig.from_kwargs("Puma560AvoidEnv", **kwargs)
        except (TypeError, ValueError):
            cfg = None  # gym.make below raises its own error (naming the id)
        if cfg is not None:
            try:
                return make_batched_env(
                    int(num_envs),
                    make_kwargs.get("max_episode_steps"),
                    autoreset_mode=autoreset_mode,
                    full_info=full_info,
                    config=cfg,
                )
            except NotImplementedError:
                pass  # a configuration the batch does not implement: single envs
    if full_info is not True:
        raise ValueError(
            f"full_info={full_info!r} is implemented by the batched env only (plant='analytic' "
            f"in a configuration it supports); gym.make_vec({env_id!r}) runs SyncVectorEnv here"
        )
    spec = copy.deepcopy(gym.spec(env_id))
    spec.kwargs = {}  # kwargs already holds the spec's, merged with the user's by make_vec

    def make_one() -> gym.Env[Any, Any]:
        return gym.make(spec, **make_kwargs, **kwargs)

    return gym.vector.SyncVectorEnv([make_one] * int(num_envs), autoreset_mode=autoreset_mode)
