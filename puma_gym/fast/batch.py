"""Python side of the compiled N-env step (:mod:`puma_gym.fast._batch`): :class:`BatchKernel`.

``BatchKernel`` owns the per-env buffers (state, clock, scenario, control-stack packs) and
steps all N environments with one compiled call, on the analytic plant or on MuJoCo (each
env's ``MujocoPlant``, attached with :meth:`BatchKernel.attach_mujoco`, stepped by
``mj_step`` from the kernel). It knows nothing of
Gymnasium: the env classes validate their arguments, draw the scenarios, build the info
dicts and hand the kernel plain numbers. :class:`puma_gym.envs.batched.BatchedPuma560AvoidEnv`
runs on it (N >= 1); the single env is N = 1 of the same kernel.

Usage (what an env does)::

    kern = BatchKernel(n, config)                     # config: BatchConfig
    kern.set_scenario(i, centre, radius, payload, mass_scale, friction_scale, plant_payload)
    kern.reset_envs(idx)                              # q0 at rest, clock 0
    kern.observe(mask)                                # measurement + observation rows
    step = kern.bind(actions)                         # actions (N, 6) in [-1, 1], refilled
    summary = step()                                  # one env step of all N; summary bits
    kern.rec, kern.obs                                # per-env record (REC_LAYOUT), obs
    kern.field("TAU")                                 # (N, 6) view of one record field
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.fast import _batch, _ref, _stack
from puma_gym.fast._batch import CFG_LAYOUT, ENV_LAYOUT, ICFG_LAYOUT, REC_LAYOUT
from puma_gym.fast._kin import TASK_IDS, TASK_M
from puma_gym.fast._mujoco import FRICTION_SIZE, MJ_LAYOUT, mujoco_row, quiet_mujoco_warnings
from puma_gym.fast._path import pack_path

__all__ = [
    "BatchConfig", "BatchKernel", "BatchKernelError", "ENV_LAYOUT", "REC_LAYOUT", "entry_point",
]

Arr = NDArray[np.float64]


@dataclass(frozen=True)
class BatchConfig:
    """What the compiled step needs to know about the envs (all already validated).

    Units: s, m, rad, N m, N. ``xd_tab`` / ``xdd_tab``: X_d and Xd_dot of the task at
    t = k dt (rows k = 0..K-1; the truncation step is at most K - 1). ``obs_divisor``: the
    single env's observation scales in its order (q, qd, e, e_rate, X_d, centre, D2, D3,
    clearances, t, payload). ``stack``: the control stack of the self-motion mode (a
    ``ControlStack`` already built for this configuration), None in torque mode.
    """

    task: str
    tool_length: float
    control_dt: float
    action_repeat: int
    t_end: float
    xd_tab: Arr
    xdd_tab: Arr
    obs_divisor: Arr
    reward_weights: tuple[float, float, float]
    torque_limits: Arr
    saturation: Arr  # (6,) N m: |tau| at or beyond this is reported saturated (rec SAT)
    capsule_radii: tuple[float, float]
    q0: Arr
    pos_error_scale: float
    angle_error_scale: float
    clearance_margin: float
    cost_margin: float
    max_position_error: float
    max_angle_error: float
    divergence_penalty: float
    divergence_bound: float
    substeps: int = 1
    friction: bool = True
    wrist_friction: bool = False
    action_mode: str = "torque"
    self_motion_scale: float = 0.0
    ramp: bool = False
    stack: Any = None
    moving: bool = False  # moving obstacle: paths per env, velocity observed after the centre
    plant: str = "analytic"  # or "mujoco": each env's MujocoPlant, attached by attach_mujoco
    angle_rate_bound: float = np.inf  # saturation of the observed Euler-angle error rates
    # (scaled, as the observation: observation.ANGLE_RATE_BOUND / ANGLE_ERROR_RATE_SCALE)


class BatchKernelError(RuntimeError):
    """A compiled piece failed for some envs: ``kind`` is ``"stack"`` (the control stack's
    reference, controller or null-space projection) or ``"rate"`` (the task error rate:
    the Euler-rate matrix is singular); ``envs`` lists them."""

    def __init__(self, message: str, kind: str, envs: list[int]) -> None:
        super().__init__(message)
        self.kind = kind
        self.envs = envs


class BatchKernel:
    """Buffers and compiled step of N envs (see the module docstring)."""

    def __init__(self, n: int, config: BatchConfig) -> None:
        n = int(n)
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        cfg = config
        self.n = n
        self.config = cfg
        task = TASK_IDS[cfg.task]
        m = int(TASK_M[task])
        self.m = m
        if cfg.xd_tab.shape[1] != m or cfg.xdd_tab.shape != cfg.xd_tab.shape:
            raise ValueError(f"xd_tab, xdd_tab must be (K, {m}), got {cfg.xd_tab.shape}")
        ic = ICFG_LAYOUT.zeros(np.int64)
        at = ICFG_LAYOUT.at
        sm = cfg.action_mode == "self_motion"
        ic[at.MODE] = _batch.MODE_SELF_MOTION if sm else _batch.MODE_TORQUE
        ic[at.REPEAT] = int(cfg.action_repeat)
        ic[at.TASK] = task
        ic[at.M] = m
        ic[at.SUBSTEPS] = int(cfg.substeps)
        ic[at.RAMP] = 1 if (sm and cfg.ramp) else 0
        ic[at.K_LAST] = cfg.xd_tab.shape[0] - 1
        ic[at.MOVING] = 1 if cfg.moving else 0
        if cfg.plant not in ("analytic", "mujoco"):
            raise ValueError(f"plant must be 'analytic' or 'mujoco', got {cfg.plant!r}")
        mujoco_plant = cfg.plant == "mujoco"
        ic[at.PLANT] = _batch.PLANT_MUJOCO if mujoco_plant else _batch.PLANT_ANALYTIC
        fc = CFG_LAYOUT.zeros()
        c = CFG_LAYOUT.at
        fc[c.DT] = cfg.control_dt
        fc[c.T_END] = cfg.t_end
        CFG_LAYOUT.view(fc, "W")[:] = cfg.reward_weights
        fc[c.SM_SCALE] = cfg.self_motion_scale
        fc[c.L6] = cfg.tool_length
        fc[c.STACK_L6] = float(cfg.stack.tool_length) if sm else cfg.tool_length
        fc[c.POS_ERR_SCALE] = cfg.pos_error_scale
        fc[c.ANG_ERR_SCALE] = cfg.angle_error_scale
        fc[c.CLEAR_MARGIN] = cfg.clearance_margin
        fc[c.COST_MARGIN] = cfg.cost_margin
        fc[c.MAX_POS_ERR] = cfg.max_position_error
        fc[c.MAX_ANG_ERR] = cfg.max_angle_error
        fc[c.DIV_PENALTY] = cfg.divergence_penalty
        fc[c.DIV_BOUND] = cfg.divergence_bound
        CFG_LAYOUT.view(fc, "TL")[:] = cfg.torque_limits
        CFG_LAYOUT.view(fc, "SAT")[:] = cfg.saturation
        CFG_LAYOUT.view(fc, "CAPSULE")[:] = cfg.capsule_radii
        fc[c.ANG_RATE_OBS] = cfg.angle_rate_bound
        self.icfg, self.cfg = ic, fc
        self.div = np.ascontiguousarray(cfg.obs_divisor, dtype=np.float64)
        size = 21 + 3 * m + (3 if cfg.moving else 0)
        if self.div.shape != (size,):
            raise ValueError(f"obs_divisor must have shape ({size},), got {self.div.shape}")
        self.xd_tab = np.ascontiguousarray(cfg.xd_tab, dtype=np.float64)
        self.xdd_tab = np.ascontiguousarray(cfg.xdd_tab, dtype=np.float64)
        self.q0 = np.array(cfg.q0, dtype=np.float64)
        # per-env buffers
        self.state = np.zeros((n, 12))
        self.k = np.zeros(n, dtype=np.int64)
        self.tau_prev = np.zeros((n, 6))
        self.z_prev = np.zeros((n, 6))
        self.envp = np.zeros((n, ENV_LAYOUT.size))
        # MuJoCo plant: each env's mjData addresses and friction (attach_mujoco); a row of
        # zeros would be a null pointer, so step() refuses until every env is attached
        self.mj = np.zeros((n, MJ_LAYOUT.size), dtype=np.int64)
        self.mjf = np.zeros((n, FRICTION_SIZE))
        self._plants: list[Any] = [None] * n if mujoco_plant else []
        self.rec = np.zeros((n, REC_LAYOUT.size))
        self.scr = np.empty((n, _batch.ENV_WS))  # each env step's scratch (no allocation)
        self.obs = np.zeros((n, self.div.size))
        # the controller's adaptive state per env (CASIF's kernel_state; else unused)
        self._theta = np.zeros((n, 6, 5))
        self._theta0: Any = None
        self._no_skip = np.zeros(n, dtype=np.bool_)
        self._step_fn = (
            _batch.batch_step if n >= _batch.PARALLEL_MIN_ENVS else _batch.batch_step_serial
        )
        self._stack_template: Any = None
        if sm:
            self._init_stack(cfg.stack)
        else:
            self.ii = np.zeros((n, _stack.II_LAYOUT.size), dtype=np.int64)
            self.ff = np.zeros((n, _stack.FF_LAYOUT.size))
            self.rs = np.zeros((n, _ref.STATE))
            self.buf = np.zeros((n, _ref.BUF))
            self.tb, self.tc, self.tse = np.zeros(1), np.zeros((1, 6, 6)), np.zeros((2, 3, 6))
        self.sst = np.zeros((n, 2))
        rest = None
        if cfg.moving:
            from puma_gym.task.obstacle import MovingObstacle

            rest = MovingObstacle.static(np.zeros(3), 0.1)
        for i in range(n):
            self.set_scenario(i, np.zeros(3), 0.1, 0.0, 1.0, 1.0, 0.0, rest)

    # ------------------------------------------------------------------ control stack
    def _init_stack(self, stack: Any) -> None:
        """Packs of the self-motion mode's stack; the reference's episode start is the same
        for every episode (q0 is fixed), so it is computed once here."""
        from puma_gym.fast.pieces import (
            CTRL_CASIF,
            CTRL_NONE,
            CTRL_SMC,
            AvoidancePack,
            ControllerPack,
            controller_theta,
        )
        from puma_gym.fast.stack import StackKernel

        sk = StackKernel(stack)
        if sk.cpack.kind == CTRL_NONE or sk.apack.kind < 0:
            raise NotImplementedError(
                f"the batched self-motion mode needs a compiled controller and avoidance, got "
                f"{type(stack.controller).__name__} / {type(stack.avoidance).__name__}"
            )
        if not sk.rk.use_sampler:
            raise NotImplementedError(
                "the batched self-motion mode needs a puma_gym.task.trajectory.Trajectory"
            )
        stack.reset(self.q0)
        rk = stack.reference._fast
        if not rk.owned:
            rk.pack()
        self._stack_template = stack
        self._rk = rk
        self._pack_types = (ControllerPack, AvoidancePack)
        self._stask, self._sm, self._ct_l6 = sk.stask, sk.sm, sk.ct_l6
        n = self.n
        ii0, ff0 = _stack_packs(stack, rk, sk.cpack, sk.apack, sk.stask, sk.sm, sk.ct_l6)
        self._rs0, self._buf0, self._ii0 = rk.rs.copy(), rk.buf.copy(), ii0
        self.ii = np.tile(ii0, (n, 1))
        self.ff = np.tile(ff0, (n, 1))
        self.rs = np.tile(self._rs0, (n, 1))
        self.buf = np.tile(self._buf0, (n, 1))
        self.tb, self.tc, self.tse = rk.tb, rk.tc, rk.tse
        if sk.cpack.kind == CTRL_CASIF:  # per-env adaptive state, as after stack.reset
            self._theta0 = stack.controller.kernel_state.copy()
            self._theta = np.tile(self._theta0, (n, 1, 1))
        elif sk.cpack.kind == CTRL_SMC and sk.cpack.ci[3] != 0:
            # MDI2 / MDD2: the adaptive parameters theta (6, regressor size), the same slot
            # of the fused stack the single env passes (pieces.controller_theta), per env
            self._theta0 = controller_theta(stack.controller).copy()
            self._theta = np.tile(self._theta0, (n, 1, 1))

    def _load_stack(self, i: int, centre: Arr, radius: float, payload: float) -> None:
        """Env i's stack packs for its scenario (the avoidance's obstacle and the nominal
        payload, as ``stack.set_scenario``) and the reference at the episode start."""
        from puma_gym.task.obstacle import Obstacle

        stack = self._stack_template
        stack.set_scenario(obstacle=Obstacle(centre, radius), payload=payload)
        cpack_t, apack_t = self._pack_types
        cp, ap = cpack_t(stack.controller), apack_t(stack.avoidance)
        ii, ff = _stack_packs(stack, self._rk, cp, ap, self._stask, self._sm, self._ct_l6)
        ii[_stack.II_LAYOUT.slice("FL")] = self._ii0[_stack.II_LAYOUT.slice("FL")]
        self.ii[i] = ii
        self.ff[i] = ff
        self.rs[i] = self._rs0
        self.buf[i] = self._buf0
        self.sst[i] = 0.0
        if self._theta0 is not None:
            self._theta[i] = self._theta0

    # ------------------------------------------------------------------ episodes
    def set_scenario(
        self, i: int, centre: Any, radius: float, payload: float,
        mass_scale: float, friction_scale: float, plant_payload: float, path: Any = None,
    ) -> None:
        """Env i's obstacle (m), nominal payload (N, observed and given to the stack) and
        its plant: inertia and gravity x ``mass_scale``, friction x ``friction_scale``,
        ``plant_payload`` (N) at the tool (``AnalyticPlant.set_mismatch`` / ``payload``).
        ``path``: the obstacle's ``MovingObstacle`` (``moving`` configs; ``centre`` is then
        its position at t = 0), evaluated by the kernel after every plant step."""
        e = self.envp[i]
        ENV_LAYOUT.view(e, "CENTRE")[:] = centre
        if self.config.moving:
            if path is None:
                raise ValueError("a moving-obstacle kernel needs each env's obstacle path")
            ENV_LAYOUT.view(e, "PATH")[:] = pack_path(path)
            ENV_LAYOUT.view(e, "VELOCITY")[:] = path.velocity(0.0)
        e[ENV_LAYOUT.at.RADIUS] = radius
        e[ENV_LAYOUT.at.PAYLOAD] = payload
        cfg = self.config
        ENV_LAYOUT.view(e, "PLANT")[:] = (
            mass_scale, mass_scale, friction_scale, 1.0 if cfg.friction else 0.0,
            1.0 if cfg.wrist_friction else 0.0, plant_payload, cfg.tool_length,
            0.0,  # load6: the batched env runs the consistent reading only
        )
        plant = self._plants[i] if self._plants else None
        if plant is not None:  # the MuJoCo plant's model, as the single env's reset does
            plant.set_mismatch(mass_scale=mass_scale, friction_scale=friction_scale)
            plant.payload = plant_payload
            plant.set_obstacle(centre, radius)
            self.mjf[i] = mujoco_row(plant)[1]
        if self._stack_template is not None and self.icfg[ICFG_LAYOUT.at.MODE] != 0:
            self._load_stack(i, np.array(centre, dtype=np.float64), float(radius), float(payload))

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["mj"] = np.zeros_like(self.mj)  # addresses are process-local: re-made on load
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        for i, plant in enumerate(self._plants):  # the unpickled plants' new mjData
            if plant is not None:
                self.mj[i] = mujoco_row(plant)[0]

    def attach_mujoco(self, i: int, plant: Any) -> None:
        """Step env i on ``plant`` (a :class:`~puma_gym.plant.mujoco_plant.MujocoPlant`
        owned by the caller; ``plant="mujoco"`` configs): its addresses and its current
        friction (call again after ``plant.set_mismatch``). The state is the plant's."""
        if not self._plants:
            raise RuntimeError("attach_mujoco needs a BatchConfig with plant='mujoco'")
        self.mj[i], self.mjf[i] = mujoco_row(plant)
        self._plants[i] = plant  # keeps the mjData (whose addresses the row holds) alive
        self.state[i, :6] = plant.data.qpos
        self.state[i, 6:] = plant.data.qvel

    def reset_envs(self, idx: Sequence[int] | NDArray[np.intp]) -> None:
        """Put envs ``idx`` at the start state (q0 at rest, clock 0; their stacks were
        reset by :meth:`set_scenario`)."""
        self.state[idx, :6] = self.q0
        self.state[idx, 6:] = 0.0
        if self._plants:  # the mjData too: clock, warnings, applied forces, state
            for i in np.atleast_1d(np.arange(self.n)[idx]):
                self._plants[i].reset(self.q0, np.zeros(6))
        self.k[idx] = 0
        self.tau_prev[idx] = 0.0
        self.z_prev[idx] = 0.0

    def set_state(self, q: Arr, qd: Arr, sel: NDArray[np.bool_]) -> None:
        """Joint state (N, 6) q (rad), qd (rad/s) of the envs in ``sel`` (clock kept)."""
        self.state[sel, :6] = q[sel]
        self.state[sel, 6:] = qd[sel]
        for i in np.flatnonzero(sel) if self._plants else ():
            self._plants[i].data.qpos[:] = q[i]
            self._plants[i].data.qvel[:] = qd[i]
        self.observe(sel)

    def observe(self, sel: NDArray[np.bool_]) -> None:
        """Measure (with the error rate) and observe the envs in ``sel``."""
        _batch.batch_observe(
            self.icfg, self.cfg, self.div, self.xd_tab, self.xdd_tab,
            np.ascontiguousarray(sel, dtype=np.bool_), self.state, self.k, self.envp,
            self.rec, self.obs,
        )
        self._check()

    def bind(self, actions: Arr, skip: NDArray[np.bool_] | None = None) -> Callable[[], int]:
        """The env step of every env as a no-argument call, on ``actions`` (N, 6)
        C-contiguous float64 in [-1, 1] (the env validates and clips) and ``skip`` (N,) bool
        (default: none; the envs reset for this step, which ignore their action and report
        their reset state), arrays the caller keeps and refills. The buffers are bound once
        and the compiled function's entry point for their types is looked up once (the
        dispatcher's per-call type matching of the 26 arguments costs ~1 us). Results in
        :attr:`rec` (:data:`REC_LAYOUT` rows, overwritten by the next call) and :attr:`obs`;
        the call returns the summary bits (``_batch.SUMMARY_DONE``: some env terminated or
        truncated) and does not raise: the caller calls :meth:`check` when
        ``_batch.SUMMARY_STATUS`` is set."""
        if actions.shape != (self.n, 6) or actions.dtype != np.float64:
            raise ValueError(f"actions must be a ({self.n}, 6) float64 array")
        args = self._step_args(actions, self._no_skip if skip is None else skip)
        if self._plants and self._step_fn is _batch.batch_step:  # (warnings silenced)
            return lambda: self._run(args)
        call = entry_point(self._step_fn, args)
        return lambda: call(*args)

    def stepper(self, actions: Arr, checked: bool = True) -> Callable[[], None]:
        """:meth:`bind` without a skip mask (the single env's hot path), returning nothing.
        ``checked=False``: no status test; the caller reads ``STATUS`` of :attr:`rec` and
        calls :meth:`check` when it is not zero."""
        call = self.bind(actions)
        if not checked:
            return call  # type: ignore[return-value]  # (its summary is ignored)

        def step() -> None:
            if call() & _batch.SUMMARY_STATUS:
                self._check()

        return step

    def _step_args(self, actions: Arr, skip: NDArray[np.bool_]) -> tuple[Any, ...]:
        """The compiled step's arguments: the actions, the skip mask and every buffer."""
        if self._plants and any(p is None for p in self._plants):
            raise RuntimeError("BatchKernel.step: attach_mujoco() every env first")
        return (
            self.icfg, self.cfg, self.div, self.xd_tab, self.xdd_tab, actions, skip,
            self.state, self.k, self.tau_prev, self.z_prev, self.envp, self.mj, self.mjf,
            self.ii, self.ff, self.rs, self.buf, self.sst, self.tb, self.tc, self.tse,
            self._theta, self.rec, self.obs, self.scr,
        )

    def _run(self, args: tuple[Any, ...]) -> int:
        """The compiled step on ``args`` (its summary bits); a parallel MuJoCo step with
        MuJoCo's warning text silenced (:func:`~puma_gym.fast._mujoco.quiet_mujoco_warnings`
        says why)."""
        if self._plants and self._step_fn is _batch.batch_step:
            with quiet_mujoco_warnings():
                return int(self._step_fn(*args))
        return int(self._step_fn(*args))

    def check(self) -> None:
        """Raise :class:`BatchKernelError` if the last step or observation reported a
        failed compiled piece in some env (``STATUS`` of :attr:`rec`); else nothing."""
        self._check()

    def _check(self) -> None:
        status = self.rec[:, REC_LAYOUT.at.STATUS]
        if status.any():
            bad = np.flatnonzero(status)
            code = int(status[bad[0]])
            kind = "stack" if code < _batch.ERR_RATE else "rate"
            what = (
                "the control stack's compiled step (reference, controller or null-space "
                "projection)" if kind == "stack"
                else "the task error rate (Euler-rate matrix singular: sin(beta) = 0)"
            )
            raise BatchKernelError(
                f"envs {bad.tolist()}: {what} failed (status {code})", kind, bad.tolist()
            )

    def field(self, name: str) -> Arr:
        """The (N, width) view of one :data:`REC_LAYOUT` field of :attr:`rec`."""
        return REC_LAYOUT.view(self.rec, name)


def entry_point(fn: Any, args: tuple[Any, ...]) -> Callable[..., Any]:
    """The compiled overload of the numba function ``fn`` for the types of ``args``
    (compiled or loaded from the cache now if needed), callable with arguments of exactly
    those types: a caller whose arguments are fixed buffers skips the dispatcher's per-call
    type matching (about 40 ns an argument). ``fn`` itself when it is not a numba
    dispatcher (``NUMBA_DISABLE_JIT``)."""
    compile_ = getattr(fn, "compile", None)
    typeof = getattr(fn, "typeof_pyval", None)
    if compile_ is None or typeof is None:
        return fn
    return compile_(tuple(typeof(a) for a in args))


def _stack_packs(
    stack: Any, rk: Any, cp: Any, ap: Any, stask: int, sm: int, ct_l6: float
) -> tuple[np.ndarray, np.ndarray]:
    from puma_gym.fast.stack import pack_stack

    return pack_stack(stack, rk, cp, ap, stask, sm, ct_l6)
