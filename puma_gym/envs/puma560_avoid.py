"""``Puma560Avoid-v0``: PUMA 560 task tracking with fixed-obstacle avoidance.

The environment is thin glue: its configuration (:mod:`puma_gym.envs.config`), the
scenario draws (:mod:`puma_gym.envs.scenario`), the observation layout
(:mod:`puma_gym.envs.observation`), a plant (:mod:`puma_gym.plant`), the reference
trajectory (:mod:`puma_gym.task.trajectory`), the obstacle and its distances
(:mod:`puma_gym.task.obstacle`) and, in self-motion mode, a thesis control stack
(:mod:`baselines.stack`). See :class:`Puma560AvoidEnv` for the documentation page.
"""

from __future__ import annotations

import math
import textwrap
import time
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from puma_gym.envs import scenario as _scenario_module
from puma_gym.envs.compiled import build_stack, kernel_config, unsupported
from puma_gym.envs.config import (
    ACTION_MODES,
    CONTROLLERS,
    DEFAULT_REWARD_WEIGHTS,
    PLANTS,
    REFERENCE_MODES,
    SELF_MOTION_HOLDS,
    EnvConfig,
    UnknownKeywordError,
    thesis_payload,
)
from puma_gym.envs.measure import (
    COST_MARGIN,
    DIVERGENCE_PENALTY,
    MAX_ANGLE_ERROR,
    MAX_POSITION_ERROR,
    Measurement,
    extrema_of,
    make_fast_measure,
    measure,
    reward_terms,
    step_info,
    update_extrema,
    with_rate,
)
from puma_gym.envs.observation import (
    ANGLE_ERROR_RATE_SCALE,
    ANGLE_RATE_BOUND,
    ObservationLayout,
    decode_observation,
    env_spaces,
    observation_divisor,
    observation_table,
)
from puma_gym.envs.scenario import (
    Scenario,
    ScenarioSampler,
    max_holdable_payload,
    obstacle_placement_problem,
    start_configuration,
)
from puma_gym.fast._batch import DIVERGED as _DIVERGED
from puma_gym.fast._batch import TERMINATION_NAMES
from puma_gym.fast._mujoco import mujoco_row
from puma_gym.fast.batch import REC_LAYOUT, BatchKernel, BatchKernelError
from puma_gym.fast.measure import MEASURE_LAYOUT
from puma_gym.plant import make_plant
from puma_gym.plant.base import Plant, PlantDiverged
from puma_gym.robot.kinematics import EulerSingularityError, task_dim
from puma_gym.robot.params import TORQUE_LIMITS
from puma_gym.task.obstacle import MovingObstacle, Obstacle

__all__ = [
    "Puma560AvoidEnv",
    "make_env",
    "puma_env",
    "EnvConfig",
    "UnknownKeywordError",
    "ACTION_MODES",
    "PLANTS",
    "REFERENCE_MODES",
    "SELF_MOTION_HOLDS",
    "CONTROLLERS",
    "DEFAULT_REWARD_WEIGHTS",
    "ObservationLayout",
    "decode_observation",
    "obstacle_placement_problem",
    "start_configuration",
    "thesis_payload",
]

HUMAN_RENDER_FPS = 50.0
"""Frames per second of simulated time shown by ``render_mode="human"``."""


# the kernel's record and measurement offsets as plain ints (_step_compiled reads ~30 of
# them per step; an IntEnum attribute costs ~0.2 us, a dict lookup at import nothing)
_RO, _MO = REC_LAYOUT.offset, MEASURE_LAYOUT.offset
_R_N_DONE, _R_CODE, _R_MEAS, _R_CLEAR, _R_CLEARANCE, _R_TERMS = (
    _RO[k] for k in ("N_DONE", "CODE", "MEAS", "CLEAR", "CLEARANCE", "TERMS")
)
_R_TAU, _R_TAU_CMD, _R_COST, _R_SELF_MOTION, _R_REWARD = (
    _RO[k] for k in ("TAU", "TAU_CMD", "COST", "SELF_MOTION", "REWARD")
)
_R_EX_TAU, _R_EX_ERR, _R_EX_D, _R_EX_DTAU, _R_MJ_WARN, _R_STATUS = (
    _RO[k] for k in ("EX_TAU", "EX_ERR", "EX_D", "EX_DTAU", "MJ_WARN", "STATUS")
)
_M_X_D, _M_XD_DOT, _M_E, _M_E_RATE, _M_D2, _M_D3 = (
    _MO[k] for k in ("X_D", "XD_DOT", "E", "E_RATE", "D2", "D3")
)
_TERM_NAMES = ("tracking", "effort", "clearance")  # the kernel's TERMS order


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

    ``Box(low, high, (N,), float64)``, N = 21 + 3 m (m = task dimension: 5 for
    ``"thesis"``/``"vertical_free"``, 3 for ``"position"``; 24 + 3 m with
    ``moving_obstacle=True``, which adds the ``obstacle_velocity`` block). The bounds are
    finite, each one the env guarantees (:func:`~puma_gym.envs.observation.observation_bounds`:
    the divergence bound for q and qd, the arm's reach, the trajectory's extents, the
    workspace); the one quantity the physics does not bound, the Euler-angle error rate
    near the ZYZ singularity, is saturated at ``ANGLE_RATE_BOUND`` (1e6 rad/s). float64 by
    default: float32 quantises q to ~1e-7 rad, the size of the SMC laws' tracking error
    (docs/notes/observation_dtype.md); ``observation_dtype="float32"`` on request. Blocks
    in this order:

    {OBSERVATION_TABLE}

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

    ``gym.make("Puma560Avoid-v0", **kwargs)``, ``Puma560AvoidEnv(**kwargs)`` or
    ``Puma560AvoidEnv(config)``: the keywords are the fields of
    :class:`~puma_gym.envs.config.EnvConfig` (this table is generated from them). An
    unknown keyword raises ``UnknownKeywordError`` (a ``ValueError`` and a ``TypeError``:
    "got an unexpected keyword argument 'x'", with a suggestion); every value is validated
    at construction (the error names the parameter). The trajectory must be reachable (no
    singularity within the margins of :func:`puma_gym.task.trajectory.check_reachable`, no
    IK branch jump) with a static holding torque within the limits for the largest
    payload; the obstacle must not reach into the robot base or touch links 2-3 at the
    start configuration, and its centre (or the whole box of its offsets) must lie in the
    workspace, |x|, |y|, |z| <= 3 m in the base frame (the arm reaches about 0.9 m from its
    shoulder; the bound keeps every distance finite). The registered ids set
    ``spec.max_episode_steps`` to their default horizon (8000 env steps in torque mode,
    800 in self-motion mode), where the env truncates itself; keywords that lengthen the
    episode need ``gym.make(..., max_episode_steps=env.unwrapped.horizon)``. They run
    without gymnasium's ``PassiveEnvChecker``, which in gymnasium 1.4 breaks for good
    after a refused first ``reset`` (every id passes ``check_env`` in the tests instead).

    {KEYWORD_TABLE}

    ``reset(seed=..., options=...)`` options (this episode only; unknown keys raise
    ``ValueError``): ``obstacle_centre`` (m, explicit), ``obstacle_offset_range``
    (half-widths, m: sample an offset of the nominal centre), ``obstacle_radius`` (m,
    explicit), ``obstacle_radius_range`` ((low, high) m: sample), ``payload`` (N, explicit),
    ``payload_range`` ((low, high) N: sample), ``mismatch`` (a float r: sample the factors
    in [1-r, 1+r]; or a dict of explicit factors with keys in mass, friction, payload,
    each in [0.1, 10]), ``obstacle_path`` (``moving_obstacle=True`` only: a
    ``MovingObstacle.to_dict()`` mapping, the sphere's path over the episode; it sets the
    centre and radius, clear of links 2-3 at t = 0 and placeable over the whole
    trajectory). Explicit values override sampled ones. The episode's obstacle is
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
    mismatch["payload"]``), ``obstacle_centre`` (m, where the obstacle is at ``t``),
    ``obstacle_velocity`` (m/s, zero unless it moves), ``obstacle_radius`` (m),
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

    ## Vector envs

    ``gym.make_vec(id, num_envs=N, **kwargs)`` accepts every keyword of ``gym.make(id,
    **kwargs)`` (plus ``autoreset_mode``) and gives its episodes: a ``SyncVectorEnv`` of N
    ``gym.make`` envs (bit for bit; the default plant is MuJoCo), or, when
    ``plant="analytic"`` is asked for in a configuration the compiled batch implements,
    :class:`~puma_gym.envs.batched.BatchedPuma560AvoidEnv` (N envs in one compiled call,
    equal to single analytic envs to rounding); see :mod:`puma_gym.envs.batched`.
    ``vectorization_mode="sync"`` or ``"async"`` always runs single envs.

    ## Attributes

    ``env.unwrapped``: ``config`` (the :class:`~puma_gym.envs.config.EnvConfig`; its
    fields the env uses are also attributes, with ``plant_name``, ``nominal_payload``,
    ``nominal_obstacle_centre`` and ``mismatch_range`` for plant, payload, obstacle_centre
    and mismatch), ``horizon`` (env steps of a full episode), ``plant`` (the
    :class:`~puma_gym.plant.base.Plant`), ``stack`` (the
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

    def __init__(self, config: EnvConfig | None = None, /, **kwargs: Any) -> None:
        super().__init__()
        if config is None:
            config = EnvConfig.from_kwargs("Puma560AvoidEnv", **kwargs)
        elif not isinstance(config, EnvConfig) or kwargs:
            raise ValueError(
                "Puma560AvoidEnv takes an EnvConfig or keyword arguments, not both; "
                f"got {type(config).__name__} and {sorted(kwargs)}"
            )
        cfg = self.config = config
        # ---- the configuration, as the attributes the env has always had
        self.plant_name = cfg.plant
        self.task = cfg.task
        self.tool_length = cfg.tool_length
        self.action_mode = cfg.action_mode
        self.reference_mode = cfg.reference_mode
        self.self_motion_scale = cfg.self_motion_scale
        self.self_motion_hold = cfg.self_motion_hold
        self.nominal_payload = cfg.payload
        self.payload_range = cfg.payload_range
        self.nominal_obstacle_centre = cfg.obstacle_centre
        self.obstacle_radius = cfg.obstacle_radius
        self.obstacle_offset_range = cfg.obstacle_offset_range
        self.mismatch_range = cfg.mismatch
        self.control_dt = cfg.control_dt
        self.action_repeat = cfg.action_repeat
        self.reward_weights = dict(cfg.reward_weights)
        self.render_mode = cfg.render_mode
        self.width, self.height = cfg.width, cfg.height
        self.render_quality = cfg.render_quality
        self.render_every = cfg.render_every
        self.reading = cfg.reading
        self.trajectory = cfg.trajectory
        self.ik_branch = cfg.ik_branch
        self.reachability = cfg.reachability
        self._q0 = cfg.q0
        self._scenario = ScenarioSampler(cfg)
        # this instance's modes (human only where a window can open) and the real-time rate
        # of a video of every render_every-th step
        self.metadata = {
            **type(self).metadata,
            "render_modes": ["rgb_array", "human"] if cfg.has_display else ["rgb_array"],
            "render_fps": 1.0 / (self.control_dt * self.action_repeat * self.render_every),
        }

        # ---- spaces
        self.moving_obstacle = cfg.moving_obstacle
        self.observation_layout = ObservationLayout(task_dim(self.task), self.moving_obstacle)
        self._obs_divisor = observation_divisor(
            self.task, self.trajectory.duration, self.moving_obstacle
        )
        self._fast_measure = make_fast_measure(self.trajectory, self.task, self.tool_length)
        self.observation_space, self.action_space = env_spaces(
            self.task, self.moving_obstacle, self.trajectory, self.tool_length, self.control_dt,
            cfg.observation_dtype,
        )
        self._obs_dtype = np.dtype(cfg.observation_dtype)
        # the Euler-angle entries of the error rate, saturated at their declared bound
        # (observation.ANGLE_RATE_BOUND: the one block the physics does not bound)
        m = task_dim(self.task)
        self._angle_rate = slice(12 + m + 3, 12 + 2 * m) if m > 3 else None
        self._angle_rate_bound = ANGLE_RATE_BOUND / ANGLE_ERROR_RATE_SCALE

        # ---- plant and control stack
        self._plant: Plant = make_plant(
            self.plant_name,
            dt=self.control_dt,
            payload=self.nominal_payload,
            tool_length=self.tool_length,
            reading=self.reading,
        )
        self._stack: Any = None
        if self.action_mode == "self_motion":
            self._stack = build_stack(cfg)
        # ---- one compiled call per env.step on MuJoCo: N = 1 of the batched env's kernel
        # (mj_step, stack, measurement, reward, extrema in numba; the plant's mjData is
        # stepped in place, so rendering and plant.q see every step)
        self._kernel: Any = None
        if (
            cfg.step_kernel
            and self.plant_name == "mujoco"
            and unsupported(cfg, batched=False) is None
            and (self._stack is None or self._stack.fast)  # not controller_params backend=numpy
        ):
            self._kernel = BatchKernel(1, kernel_config(cfg, self._stack))
            self._kernel.attach_mujoco(0, self._plant)
            self._kernel_action = np.zeros((1, 6))
            self._bind_kernel()
            self._task_m = task_dim(self.task)
            self._t_end = self.trajectory.duration - 0.5 * self.control_dt
            # the kernel's terms are (tracking, effort, clearance); info keeps the weights' order
            self._terms_reordered = list(self.reward_weights) != list(_TERM_NAMES)
            self._kernel_friction: tuple[Any, bool] = (None, True)  # what mjf was made of
            self._kernel_clock = 0  # the plant's step count the kernel left (self-motion)

        # ---- per-episode state
        self.obstacle = Obstacle(self.nominal_obstacle_centre, self.obstacle_radius)
        self.obstacle_path: MovingObstacle | None = None  # moving_obstacle=True: this episode's
        self.payload = self.nominal_payload
        self.mismatch: dict[str, float] = dict.fromkeys(_scenario_module.MISMATCH_KEYS, 1.0)
        self._renderer: Any = None
        self._needs_reset = True
        self._data_fresh = False
        self._t = 0.0
        self._tau_prev = np.zeros(6)
        self._z_prev = np.zeros(6)
        self._last: Measurement | None = None
        # (obstacle, payload, mismatch, Scenario of them): _info's scenario, made on change
        self._info_scenario: tuple[Any, ...] = (None, None, None, None)
        self._human_frame_t = -np.inf
        self._human_wall = 0.0

    @property
    def horizon(self) -> int:
        """Env steps of an episode that runs to its truncation (:attr:`EnvConfig.horizon`)."""
        return self.config.horizon

    def max_holdable_payload(self) -> float:
        """The largest payload (N, at most 1000) the arm holds along the trajectory's joint
        path within :data:`TORQUE_LIMITS`; every payload in [0, it] is holdable."""
        return max_holdable_payload(self.trajectory, self.tool_length, self.ik_branch.code)

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        super().reset(seed=seed)
        # every option checked and every draw made before the env changes: a refused reset
        # changes only the generator (reseeded / advanced), the env stays usable
        sc = self._scenario.draw(self.np_random, options)
        centre, radius, payload, mismatch = sc.centre, sc.radius, sc.payload, sc.mismatch
        # ---- apply
        self.obstacle = Obstacle(centre, radius)
        self.obstacle_path = sc.path
        self.payload = payload
        self.mismatch = mismatch
        plant = self._plant
        plant.set_mismatch(mass_scale=mismatch["mass"], friction_scale=mismatch["friction"])
        plant.payload = min(payload * mismatch["payload"], 1000.0)
        if self.plant_name == "mujoco":  # the scene shows (and collides with) the obstacle
            plant.set_obstacle(centre, radius)  # type: ignore[attr-defined]
        plant.reset(self._q0, np.zeros(6))
        if self._stack is not None:
            self._stack.set_scenario(obstacle=self.obstacle, payload=payload)
            if sc.path is not None:  # (the avoidance may still hold the last episode's centre)
                self._stack.move_obstacle(self.obstacle.centre)
            self._stack.reset(self._q0)
        if self._kernel is not None:  # the kernel's episode: scenario, stack packs, clock
            self._kernel_friction = (None, True)
            self._kernel_clock = 0
            self._kernel.set_scenario(
                0, centre, radius, payload, mismatch["mass"], mismatch["friction"],
                plant.payload, sc.path,
            )  # fmt: skip
            self._kernel.reset_envs([0])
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
            cost=float(measure.clearance < COST_MARGIN),
            termination=None,
            clipped=False,
            self_motion=np.zeros(6),
            extrema=extrema_of(measure, np.zeros(6), 0),
        )
        if self.render_mode == "human":
            self._render_human_throttled()
        return self._observation(measure), info

    @staticmethod
    def _check_action(action: Any) -> tuple[NDArray[np.float64], bool]:
        """The validated action as float64 within [-1, 1] (clipped) and whether it was
        clipped; ValueError for a wrong shape, a non-numeric dtype or NaN/inf. An in-range
        float64 array is returned itself, not copied: step only reads it (the kernel's
        buffer and the Python loop's products are copies) and keeps nothing of it."""
        if (
            type(action) is np.ndarray
            and action.shape == (6,)
            and action.dtype.kind == "f"
            and action.dtype.itemsize <= 8  # (a longdouble may overflow float64)
        ):
            # fast path: a float array within [-1, 1] (the usual case). Python comparisons
            # of its 6 entries (False for NaN: proves finiteness too) cost a third of
            # np.abs(arr).max(), a numpy reduction
            a0, a1, a2, a3, a4, a5 = action.tolist()
            if (
                -1.0 <= a0 <= 1.0 and -1.0 <= a1 <= 1.0 and -1.0 <= a2 <= 1.0
                and -1.0 <= a3 <= 1.0 and -1.0 <= a4 <= 1.0 and -1.0 <= a5 <= 1.0
            ):  # fmt: skip
                return action.astype(np.float64, copy=False), False
        arr = np.asarray(action)
        if arr.shape != (6,):
            raise ValueError(f"action must have shape (6,), got shape {arr.shape}")
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"action must be real numbers (float or int), got dtype {arr.dtype}")
        with np.errstate(over="ignore"):  # beyond float64 becomes inf, refused below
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
        if self._kernel is not None:
            return self._step_compiled(a, clipped)
        plant, stack = self._plant, self._stack
        dt = self.control_dt
        t_end = self.trajectory.duration - 0.5 * dt
        weights = self.reward_weights
        terms = dict.fromkeys(weights, 0.0)
        cost = 0.0
        termination: str | None = None
        extrema: dict[str, Any] | None = None  # set at the first inner step
        measure = self._last
        assert measure is not None  # step() checked that reset() ran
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
                    self._t,
                    plant.q,
                    plant.qd,
                    dt,
                    extra_self_motion=extra,
                    extra_self_motion_rate=z_rate,
                )
            if not math.isfinite(float(tau_cmd.sum())):
                termination = "diverged"
                tau = np.zeros(6)
                break
            # torque mode: |a| <= 1, so a * limit is within the limits already (a rounded
            # product of |a| <= 1 and a representable limit never exceeds the limit)
            # (the stack's command: saturate; minimum(maximum()) is np.clip for the finite
            # values checked above, at half its cost)
            tau = (
                tau_cmd
                if stack is None
                else np.minimum(np.maximum(tau_cmd, -TORQUE_LIMITS), TORQUE_LIMITS)
            )
            try:
                plant.step(tau)
            except PlantDiverged:
                termination = "diverged"
                break
            self._t = plant.t
            if self.obstacle_path is not None:
                self._move_obstacle(self._t)
            measure = self._measure(plant.q, plant.qd, self._t, rate=False)
            for k, v in reward_terms(measure, tau, weights, self.config.clearance_margin).items():
                terms[k] += v
            if measure.clearance < COST_MARGIN:
                cost = 1.0
            if extrema is None:  # the first inner step: the extrema are this step's
                extrema = extrema_of(measure, tau, 1, self._tau_prev)
            else:
                update_extrema(extrema, measure, tau, self._tau_prev)
            self._tau_prev = tau
            n_done += 1
            if measure.clearance < 0.0:
                termination = "collision"
                break
            e = measure.task_error.tolist()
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
        measure = with_rate(measure, self.task)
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
            extrema if extrema is not None else extrema_of(measure, np.zeros(6), 0),
        )
        if self.render_mode == "human":
            self._render_human_throttled()
        return self._observation(measure), reward, terminated, truncated, info

    def _step_compiled(
        self, a: NDArray[np.float64], clipped: bool
    ) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        """:meth:`step` as one call of the compiled kernel (N = 1): the same inner steps,
        reward, extrema, terminations and info as the Python loop below it, bit for bit
        (``tests/envs/test_step_kernel.py``)."""
        kern, plant = self._kernel, self._plant
        # the plant's state, clock and friction law are the truth (a caller may change
        # them between steps: MujocoPlant allows friction and mismatch changes any time);
        # the kernel reads the state from the plant's MjData itself
        k0 = plant.steps  # type: ignore[attr-defined]
        if self._stack is not None and k0 != self._kernel_clock:
            raise RuntimeError(
                f"Puma560AvoidEnv: the plant was stepped or reset outside env.step (its clock "
                f"is at step {k0}, the episode at step {self._kernel_clock}); the compiled "
                "step's control stack cannot follow that: call env.reset(), or make the env "
                "with step_kernel=False"
            )
        kern.k[0] = k0
        friction = (plant._friction_terms, plant.friction)  # type: ignore[attr-defined]
        if friction[0] is not self._kernel_friction[0] or friction[1] != self._kernel_friction[1]:
            kern.mjf[0] = mujoco_row(plant)[1]
            self._kernel_friction = friction
        self._kernel_action[0] = a
        self._kernel_step()  # (unchecked: STATUS is tested below, in the record's floats)
        # one private copy of the record: every array below is a view of it (the next
        # step overwrites the kernel's record, not this copy). The info owns these views
        # (step_info(owned=True) copies nothing); self._last shares them, which is safe
        # because the compiled step never reads self._last (it reads the plant's state).
        rec = self._kernel_rec.copy()
        vals = rec.tolist()
        if vals[_R_STATUS] != 0.0:  # a compiled piece failed: nothing below has changed
            try:
                kern.check()
            except BatchKernelError as exc:
                if exc.kind == "rate":  # as the Python path's measurement raises it
                    raise EulerSingularityError(str(exc)) from None
                raise
        n_done = int(vals[_R_N_DONE])
        plant.advance_clock(n_done)  # type: ignore[attr-defined]
        self._kernel_clock = k0 + n_done
        code = int(vals[_R_CODE])
        if code == _DIVERGED and math.isfinite(sum(vals[_R_TAU_CMD : _R_TAU_CMD + 6])):
            # the plant diverged (not the command): the kernel restored its last state, as
            # MujocoPlant.step does; the plant's flag and clock say so too
            plant.note_divergence()  # type: ignore[attr-defined]
        f64 = np.float64  # info's scalars are numpy float64 (step_info says why)
        self._t = t = (k0 + n_done) * self.control_dt  # = plant.t, without its lookups
        if self.obstacle_path is not None:
            self._move_obstacle(t)
        termination = TERMINATION_NAMES[code]
        m = self._task_m
        x = self._kernel_state.copy()
        e = _R_MEAS + _M_E
        measure = Measurement(
            x[:6], x[6:], f64(t), rec[_R_MEAS + _M_X_D : _R_MEAS + _M_X_D + m],
            rec[_R_MEAS + _M_XD_DOT : _R_MEAS + _M_XD_DOT + m], rec[e : e + m],
            f64(vals[_R_MEAS + _M_D2]), f64(vals[_R_MEAS + _M_D3]),
            {2: vals[_R_CLEAR], 3: vals[_R_CLEAR + 1]}, f64(vals[_R_CLEARANCE]),
            rec[_R_MEAS + _M_E_RATE : _R_MEAS + _M_E_RATE + m],
        )  # fmt: skip
        t0 = _R_TERMS
        terms = {"tracking": vals[t0], "effort": vals[t0 + 1], "clearance": vals[t0 + 2]}
        if self._terms_reordered:
            terms = {k: terms[k] for k in self.reward_weights}
        tau = rec[_R_TAU : _R_TAU + 6]
        extrema = {
            "inner_max_abs_tau": rec[_R_EX_TAU : _R_EX_TAU + 6],
            "inner_max_abs_task_error": rec[_R_EX_ERR : _R_EX_ERR + m],
            "inner_min_D2": f64(vals[_R_EX_D]),
            "inner_min_D3": f64(vals[_R_EX_D + 1]),
            "inner_min_clearance": f64(vals[_R_EX_D + 2]),
            "inner_abs_dtau_sum": rec[_R_EX_DTAU : _R_EX_DTAU + 6],
            "inner_steps": n_done,
        }
        # (the previous torque lives in the kernel, kern.tau_prev: self._tau_prev is the
        # Python loop's, which this path never reads; so is self._z_prev, which the kernel
        # changes in the self-motion mode only: torque mode leaves it at reset's zeros)
        if self._stack is not None:
            self._z_prev = self._kernel_z_prev.copy()
        self._last = measure
        self._data_fresh = False
        terminated = termination is not None
        truncated = (not terminated) and t >= self._t_end
        if terminated or truncated:
            self._needs_reset = True
        info = self._info(
            measure, tau, rec[_R_TAU_CMD : _R_TAU_CMD + 6], terms, f64(vals[_R_COST]),
            termination, clipped, rec[_R_SELF_MOTION : _R_SELF_MOTION + 6], extrema,
            warned=vals[_R_MJ_WARN] != 0.0, owned=True,
        )  # fmt: skip
        if self.render_mode == "human":
            self._render_human_throttled()
        return (
            self._kernel_obs.astype(self._obs_dtype),
            vals[_R_REWARD],
            terminated,
            truncated,
            info,
        )

    # ------------------------------------------------------------------ moving obstacle
    def _move_obstacle(self, t: float) -> None:
        """Put the obstacle where its path is at plant time ``t`` (s), right after the plant
        step that reached t: the measurement of this state, the MuJoCo scene (its mocap
        body: contacts and frames of the next physics step) and the stack's avoidance (the
        command of the next inner step, computed from this state) all use that centre."""
        path = self.obstacle_path
        assert path is not None
        self.obstacle = path.at(t)
        centre = self.obstacle.centre
        if self.plant_name == "mujoco":
            self._plant.set_obstacle(centre)  # type: ignore[attr-defined]
        if self._stack is not None:
            self._stack.move_obstacle(centre)

    def _obstacle_velocity(self, t: float) -> NDArray[np.float64]:
        """The obstacle's velocity (m/s, base frame) at ``t`` (zero without a path)."""
        path = self.obstacle_path
        return np.zeros(3) if path is None else path.velocity(t)

    # ------------------------------------------------------------------ measurements
    def _measure(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], t: float, rate: bool
    ) -> Measurement:
        """:func:`~puma_gym.envs.measure.measure` of this state: compiled, or the numpy
        reference when ``_fast_measure`` is None (the tests set it so to compare)."""
        return measure(
            self._fast_measure, self.trajectory, self.task, self.tool_length, self.obstacle,
            q, qd, t, rate,
        )  # fmt: skip

    def _observation(self, m: Measurement) -> NDArray[np.float64]:
        """The scaled observation (layout: :class:`ObservationLayout`, scales: module
        constants), as one division of the raw values by ``_obs_divisor``."""
        clear = m.clearance_links
        rate = m.task_error_rate
        assert rate is not None, "observations are made of measurements with the rate"
        centre: Any = self.obstacle.centre
        if self.moving_obstacle:  # the layout with the velocity block after the centre
            centre = np.concatenate((centre, self._obstacle_velocity(m.t)))
        raw: NDArray[np.float64] = np.concatenate(
            (
                m.q,
                m.qd,
                m.task_error,
                rate,
                m.X_d,
                centre,
                (m.D2, m.D3, clear[2], clear[3], m.t, self.payload),
            )
        )
        obs = np.divide(raw, self._obs_divisor, out=raw)
        if self._angle_rate is not None:
            v = obs[self._angle_rate]
            b = self._angle_rate_bound
            np.minimum(np.maximum(v, -b, out=v), b, out=v)
        return obs if self._obs_dtype == np.float64 else obs.astype(self._obs_dtype)

    def decode_observation(self, obs: NDArray[np.float64]) -> dict[str, Any]:
        """Invert the observation scaling for the blocks a controller needs."""
        return decode_observation(obs, self.task, self.trajectory.duration)

    def _info(
        self,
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
        warned: bool | None = None,
        owned: bool = False,
    ) -> dict[str, Any]:
        """:func:`~puma_gym.envs.measure.step_info` of measurement ``m`` in this episode
        (``warned``: whether MuJoCo counted a warning since reset, when the caller knows;
        ``owned``: as step_info's)."""
        warnings = self._mujoco_warnings() if warned is None or warned else {}
        obstacle, payload, mismatch = self.obstacle, self.payload, self.mismatch
        # the scenario now, made again only when one of its parts was replaced (the
        # obstacle is immutable; step_info copies the mismatch dict and the centre)
        made = self._info_scenario
        if made[0] is not obstacle or made[1] is not payload or made[2] is not mismatch:
            sc = Scenario(obstacle.centre, payload, mismatch, obstacle.radius)
            made = self._info_scenario = (obstacle, payload, mismatch, sc)
        path = self.obstacle_path
        return step_info(
            m, tau, tau_cmd, terms, cost, termination, clipped, self_motion, extrema,
            scenario=made[3],
            mujoco_warnings=warnings,
            obstacle_velocity=np.zeros(3) if path is None else path.velocity(m.t),
            owned=owned,
        )  # fmt: skip

    def _mujoco_warnings(self) -> dict[str, int]:
        """The MuJoCo plant's warning counts since reset ({} when none, or another plant)."""
        if self.plant_name != "mujoco":
            return {}
        if not self._plant.data.warning.number.any():  # type: ignore[attr-defined]
            return {}  # (a cheap test of the counters)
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
        """The self-motion mode's control stack (``None`` in torque mode). On the compiled
        step (``step_kernel``, MuJoCo) it holds the configuration and the kernel holds its
        state: its reference is not advanced by ``env.step``."""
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
        t = self._t if self._last is not None else None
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
        for key in _KERNEL_BINDINGS:  # views and a closure over the kernel's buffers: re-made
            state.pop(key, None)
        return state  # (a MuJoCo plant re-points its views at its MjData when unpickled)

    def __setstate__(self, state: dict[str, Any]) -> None:
        state.setdefault("_info_scenario", (None, None, None, None))  # (older pickles)
        self.__dict__.update(state)
        if self._kernel is not None:
            self._bind_kernel()

    def _bind_kernel(self) -> None:
        """The compiled step's bound stepper and its views of the kernel's buffers (made once: each lookup costs a view per step; re-made after unpickling,
        which copies views as separate arrays)."""
        kern = self._kernel
        self._kernel_step = kern.stepper(self._kernel_action, checked=False)
        self._kernel_state = kern.state[0]
        self._kernel_rec = kern.rec[0]
        self._kernel_obs = kern.obs[0]
        self._kernel_z_prev = kern.z_prev[0]


_KERNEL_BINDINGS = (
    "_kernel_step",
    "_kernel_state",
    "_kernel_rec",
    "_kernel_obs",
    "_kernel_z_prev",
)
"""What :meth:`Puma560AvoidEnv._bind_kernel` makes (not pickled: re-made on unpickling)."""

_ENV_PARAMETERS = EnvConfig.keywords()

if Puma560AvoidEnv.__doc__:  # (None under python -OO) the table generated from EnvConfig
    for _key, _table in (
        ("{KEYWORD_TABLE}", EnvConfig.keyword_table()),
        ("{OBSERVATION_TABLE}", observation_table()),
    ):
        Puma560AvoidEnv.__doc__ = Puma560AvoidEnv.__doc__.replace(
            _key, textwrap.indent(_table, "    ").lstrip()
        )


def puma_env(env: gym.Env[Any, Any]) -> Puma560AvoidEnv:
    """The :class:`Puma560AvoidEnv` under ``env``'s wrappers (``env.unwrapped``, typed);
    TypeError naming what it is otherwise."""
    base = env.unwrapped
    if not isinstance(base, Puma560AvoidEnv):
        raise TypeError(f"expected a Puma560Avoid env (gym.make of a puma_gym id), got {type(base).__name__}")
    return base


def make_env(**kwargs: Any) -> Puma560AvoidEnv:
    """Entry point of the registered ids. An unknown keyword raises
    :class:`~puma_gym.envs.config.UnknownKeywordError` (``gym.make`` appends the id used)."""
    return Puma560AvoidEnv(EnvConfig.from_kwargs("Puma560AvoidEnv", **kwargs))


# gym.make reads the entry point's metadata to add RenderCollection ("rgb_array_list")
make_env.metadata = Puma560AvoidEnv.metadata  # type: ignore[attr-defined]
