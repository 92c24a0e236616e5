"""``EnvConfig``: every keyword argument of ``Puma560Avoid-v0``, validated once.

Each field carries its unit, allowed range (or choices) and a one-line meaning in its
``dataclasses.field`` metadata; :meth:`EnvConfig.keyword_table` renders them as the
keyword table of the env's class docstring, so the documentation cannot drift from the
checks. Construction validates every value (the error names the parameter and what is
allowed, with a "did you mean" for misspelt names), resolves the defaults that depend on
other fields (payload, action_repeat, trajectory, IK branch), checks the trajectory is
reachable and holdable, and the obstacle placeable; the single env and the batched env
both build from one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.avoidance import AVOIDANCE_METHODS
from puma_gym.envs import scenario as sc
from puma_gym.envs.measure import CLEARANCE_MARGIN
from puma_gym.envs.rendering import (
    RENDER_EVERY_BOUNDS,
    default_render_every,
    display_available,
    render_quality,
)
from puma_gym.envs.scenario import suggest
from puma_gym.plant.base import validate_dt
from puma_gym.readings import coerce_reading
from puma_gym.robot import params
from puma_gym.robot.ik import IKBranch
from puma_gym.robot.kinematics import TASKS
from puma_gym.robot.params import TORQUE_LIMITS, validate_tool_length
from puma_gym.task.trajectory import (
    ReachabilityReport,
    Trajectory,
    load_trajectory,
    thesis_trajectory,
)

__all__ = [
    "EnvConfig",
    "UnknownKeywordError",
    "ACTION_MODES",
    "PLANTS",
    "REFERENCE_MODES",
    "SELF_MOTION_HOLDS",
    "CONTROLLERS",
    "RENDER_MODES",
    "DEFAULT_REWARD_WEIGHTS",
    "thesis_payload",
]

ACTION_MODES = ("torque", "self_motion")
PLANTS = ("mujoco", "analytic")
REFERENCE_MODES = ("thesis", "clik")
SELF_MOTION_HOLDS = ("zero_order", "first_order")
"""How the self-motion mode's null-space input moves between two actions (env kwarg
``self_motion_hold``): held, or ramped linearly over the action's inner steps."""
RENDER_MODES = ("rgb_array", "human")
AVOIDANCE_NAMES: tuple[str, ...] = tuple(AVOIDANCE_METHODS)
"""The avoidance methods (``puma_gym.avoidance.AVOIDANCE_METHODS``)."""

DEFAULT_REWARD_WEIGHTS: dict[str, float] = {"tracking": 1.0, "effort": 0.1, "clearance": 1.0}
"""Weights of the reward terms (see the env's class docstring for the formula)."""

SELF_MOTION_SCALE_BOUNDS = (0.0, 10.0)
ACTION_REPEAT_BOUNDS = (1, 1000)
REWARD_WEIGHT_BOUNDS = (0.0, 1.0e6)
FRAME_SIZE_BOUNDS = (16, 4096)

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
"""Names accepted by ``base_controller`` (the thesis controllers)."""


def thesis_payload(controller: str) -> float:
    """The thesis's payload weight (N) for the test of ``controller``."""
    try:
        return _THESIS_PAYLOAD_BY_CONTROLLER[controller]
    except (KeyError, TypeError):
        raise ValueError(
            f"controller must be one of {sorted(_THESIS_PAYLOAD_BY_CONTROLLER)}, got {controller!r}"
        ) from None


class UnknownKeywordError(TypeError, ValueError):
    """An unknown keyword argument of the env. Both a ``TypeError`` (the standard
    "got an unexpected keyword argument 'x'", on which clients such as TorchRL's
    ``GymEnv`` retry without their optional keywords) and a ``ValueError`` (the error type
    of every other bad argument of the env)."""


OBSERVATION_DTYPES = ("float64", "float32")
"""The observation dtypes an env can give (``observation_dtype``)."""


def check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    """``value`` if it is one of ``allowed``; else ValueError with a suggestion."""
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(
            f"{name} must be one of {list(allowed)}, got {value!r}{suggest(value, allowed)}"
        )
    return value


def _check_mapping(name: str, value: Any) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ValueError(f"{name} must be a dict of keyword arguments or None, got {value!r}")
    return dict(value)


def _check_int(name: str, value: Any, low: int, high: int) -> int:
    """An integer (no bool, no float) in [low, high]."""
    if (
        isinstance(value, (bool, np.bool_))
        or not isinstance(value, (int, np.integer))
        or not low <= int(value) <= high
    ):
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {value!r}")
    return int(value)


CLEARANCE_MARGIN_BOUNDS = (0.01, 1.0)
"""The clearance reward's margin (m): above 1 m the term would never be zero in the arm's
workspace."""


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
                f"reward_weights has unknown key {key!r}{suggest(key, allowed)}; "
                f"allowed: {sorted(allowed)}"
            )
        weights[key] = sc.check_range(f"reward_weights[{key!r}]", w, *REWARD_WEIGHT_BOUNDS)
    return weights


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
        "trajectory must be None, a path to a trajectory JSON file or a Trajectory, "
        f"got {trajectory!r}"
    )


def _kw(
    default: Any, doc: str, unit: str = "", allowed: Any = None, shown: str | None = None
) -> Any:
    """A field with its documentation: ``allowed`` is a (low, high) range, a tuple of
    choices or a phrase; ``shown`` the default as the table prints it."""
    meta = {"doc": doc, "unit": unit, "allowed": allowed, "shown": shown}
    return field(default=default, metadata=meta)  # every default is immutable


def _fmt_allowed(allowed: Any) -> str:
    if allowed is None:
        return ""
    if isinstance(allowed, str):
        return allowed
    if all(isinstance(a, str) for a in allowed):
        return ", ".join(f'"{a}"' for a in allowed)
    low, high = allowed
    return f"[{low:g}, {high:g}]"


@dataclass(frozen=True, eq=False)
class EnvConfig:
    """The validated configuration of one ``Puma560Avoid-v0`` environment.

    ``EnvConfig(**kwargs)`` (or :meth:`from_kwargs`, which also rejects unknown keywords
    with a suggestion) validates every field and stores it normalised: ``payload`` and
    ``action_repeat`` resolved from their ``None`` defaults, ``trajectory`` a
    :class:`Trajectory`, ``ik_branch`` an :class:`IKBranch`, ``reward_weights`` all three
    weights, ``obstacle_centre`` a float array. Derived at construction: ``q0`` (the start
    configuration, rad), ``reachability`` (the trajectory check's report) and
    ``has_display``.
    """

    plant: str = _kw("mujoco", "the simulator; analytic: closed-form model, RK4", allowed=PLANTS)
    task: str = _kw("thesis", "the tracked coordinates (see kinematics.TASKS)", allowed=TASKS)
    tool_length: float = _kw(params.DEFAULT_TOOL_LENGTH, "l6, tool point on z6", "m", (0.0, 1.0))
    action_mode: str = _kw("torque", "what the action is", allowed=ACTION_MODES)
    base_controller: str = _kw(
        "smc_mdi1",
        "controller of the self-motion mode; also sets the default payload",
        allowed="one of ``CONTROLLERS``",
    )
    avoidance: str = _kw(
        "none",
        'avoidance method of the self-motion mode\'s stack; must be "none" in torque mode',
        allowed=AVOIDANCE_NAMES,
    )
    reference_mode: str = _kw(
        "clik",
        "joint reference of the stack: thesis (IK, self-motion pulled back) or clik "
        "(self-motion accumulates)",
        allowed=REFERENCE_MODES,
    )
    controller_params: Any = _kw(
        None, "extra kwargs of the base controller (self-motion mode only)"
    )
    avoidance_params: Any = _kw(
        None, "extra kwargs of the avoidance method (self-motion mode only)"
    )
    self_motion_scale: float = _kw(
        0.5, "null-space input per unit action", "rad/s", SELF_MOTION_SCALE_BOUNDS
    )
    self_motion_hold: str = _kw(
        "zero_order",
        "how the null-space input moves between actions: zero_order (held for the "
        "action_repeat inner steps) or first_order (ramps linearly from the previous "
        "action's input to this one over the inner steps, so the self-motion velocity is "
        "continuous and the joint accelerations it asks for are bounded by the change per "
        "step; with the clik reference the ramp's slope is fed to qdd_d, so the base "
        "controller's acceleration feedforward is exact for this input (a velocity-type "
        "avoidance's own rate is still taken as 0); the input is 0 before the first action)",
        allowed=SELF_MOTION_HOLDS,
    )
    payload: Any = _kw(
        None,
        "weight at the tool; None: the thesis value for ``base_controller`` (310, 315 or 250 N)",
        "N",
        sc.PAYLOAD_BOUNDS,
    )
    payload_range: Any = _kw(
        None, "(low, high): payload sampled uniformly per episode", "N", sc.PAYLOAD_BOUNDS
    )
    obstacle_centre: Any = _kw(
        tuple(params.OBSTACLE_CENTRE),
        "centre of the obstacle sphere, base frame",
        "m",
        f"each coordinate in [-{sc.WORKSPACE_HALF_WIDTH:g}, {sc.WORKSPACE_HALF_WIDTH:g}]",
        shown=str(tuple(float(x) for x in params.OBSTACLE_CENTRE)),
    )
    obstacle_radius: float = _kw(
        params.OBSTACLE_RADIUS, "radius of the obstacle sphere", "m", sc.OBSTACLE_RADIUS_BOUNDS
    )
    obstacle_offset_range: Any = _kw(
        None,
        "3 half-widths of a uniform offset of the centre per episode (the whole box inside "
        "the workspace)",
        "m",
        sc.OFFSET_BOUNDS,
    )
    obstacle_radius_range: Any = _kw(
        None,
        "(low, high): radius sampled uniformly per episode",
        "m",
        sc.OBSTACLE_RADIUS_BOUNDS,
    )
    mismatch: float = _kw(
        0.0,
        "relative plant-vs-model mismatch r: mass/inertia, friction and payload factors of "
        "the plant sampled in [1-r, 1+r] per episode (the controller keeps the nominal model)",
        "",
        sc.MISMATCH_BOUNDS,
    )
    control_dt: float = _kw(1.0e-3, "inner control and plant step", "s", "(0, 0.1]")
    action_repeat: Any = _kw(
        None,
        "inner steps per env.step; None: 1 (torque), 10 (self_motion)",
        "",
        ACTION_REPEAT_BOUNDS,
    )
    trajectory: Any = _kw(None, "None (thesis), a path to a trajectory JSON, or a Trajectory")
    ik_branch: Any = _kw(
        None, 'IK branch of the start configuration (e.g. "ldn"); None: the trajectory\'s'
    )
    reward_weights: Any = _kw(
        None,
        "weights of the reward terms (missing keys keep their default)",
        "",
        f"keys in {', '.join(DEFAULT_REWARD_WEIGHTS)}; each in "
        f"[{REWARD_WEIGHT_BOUNDS[0]:g}, {REWARD_WEIGHT_BOUNDS[1]:g}]",
        shown=str(DEFAULT_REWARD_WEIGHTS).replace("'", '"'),
    )
    clearance_margin: Any = _kw(
        None,
        "clearance of links 2-3 below which the clearance reward term is negative; None: "
        "the module default (puma_gym.envs.measure.CLEARANCE_MARGIN)",
        "m",
        CLEARANCE_MARGIN_BOUNDS,
        shown="None",
    )
    render_mode: Any = _kw(None, "rgb_array or human (needs a display)", allowed=RENDER_MODES)
    width: int = _kw(640, "rendered frame width", "px", FRAME_SIZE_BOUNDS)
    height: int = _kw(480, "rendered frame height", "px", FRAME_SIZE_BOUNDS)
    render_quality: Any = _kw(
        "fast",
        "cost and look of rgb_array frames: fast (no shadows, multisampling or reflections, "
        "path as a line), pretty (shadows, 4x multisampling, reflections, path as a tube), or "
        "a dict of RenderQuality fields (the rest from fast)",
        allowed="fast, pretty, or a dict (puma_gym.envs.rendering.RenderQuality)",
    )
    render_every: Any = _kw(
        None,
        "env steps per video frame (sets render_fps); None: 1 if the env-step rate is at "
        "most 60 Hz, else the smallest stride giving at most 50 fps (20 at 1 kHz)",
        "env steps",
        RENDER_EVERY_BOUNDS,
    )
    reading: Any = _kw(
        None,
        "model reading (puma_gym.readings): consistent (None) or thesis (the thesis's own "
        "model choices adopted in docs/REPRODUCTION.md), or a Reading; a reading other than "
        "consistent runs the numpy control stack (no kernel)",
        allowed="None, consistent, thesis, or a Reading",
    )
    moving_obstacle: bool = _kw(
        False,
        "the obstacle may move on a known path (reset option obstacle_path, a "
        "MovingObstacle.to_dict() mapping; else at rest): the observation gains its velocity "
        "(3 entries after obstacle_centre) and every measurement, the avoidance and the "
        "MuJoCo scene follow its position at each inner step",
        allowed="False, True",
        shown="False",
    )
    scenario_pool: Any = _kw(
        None,
        "scenarios drawn per episode: a sequence of dicts with keys in obstacle_centre, "
        "obstacle_radius, payload, mismatch (a float r or a dict of factors), obstacle_path "
        "(moving_obstacle=True); at each reset "
        "one entry is picked uniformly with the env's generator (the first draw, made only "
        "with a pool) and applied as reset options (explicit reset options override it); "
        "each entry is validated at construction (placeable obstacle, holdable payload)",
        "",
        f"None, or 1 to {sc.POOL_MAX_SIZE} dicts",
    )
    observation_dtype: str = _kw(
        "float64",
        "dtype of the observations and of the observation space; float32 quantises q to "
        "~1e-7 rad, which costs the thesis controllers about 10 % of their tracking accuracy "
        "(docs/notes/observation_dtype.md)",
        allowed="float64, float32",
    )
    step_kernel: bool = _kw(
        True,
        "run each env.step as one compiled call (mj_step, control stack, measurement, "
        "reward in one numba kernel) on the MuJoCo plant where the kernel implements the "
        "configuration (puma_gym.envs.compiled.unsupported); False: the Python step loop "
        "around the same compiled pieces (the reference the tests compare it with; the "
        "same episodes bit for bit)",
        allowed="True, False",
        shown="True",
    )
    # ---- derived at construction (not arguments)
    q0: NDArray[np.float64] = field(init=False, repr=False)
    reachability: ReachabilityReport = field(init=False, repr=False)
    has_display: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:  # one check per field, in signature order
        put = self._put
        # ---- scalar and choice arguments
        put("plant", check_choice("plant", self.plant, PLANTS))
        put("task", check_choice("task", self.task, TASKS))
        put("tool_length", validate_tool_length(self.tool_length))  # names tool_length
        put("action_mode", check_choice("action_mode", self.action_mode, ACTION_MODES))
        put("base_controller", check_choice("base_controller", self.base_controller, CONTROLLERS))
        put("avoidance", check_choice("avoidance", self.avoidance, AVOIDANCE_NAMES))
        put("reference_mode", check_choice("reference_mode", self.reference_mode, REFERENCE_MODES))
        put("controller_params", _check_mapping("controller_params", self.controller_params))
        put("avoidance_params", _check_mapping("avoidance_params", self.avoidance_params))
        if self.action_mode == "torque":
            for name, given in (
                ("avoidance", self.avoidance != "none"),
                ("controller_params", bool(self.controller_params)),
                ("avoidance_params", bool(self.avoidance_params)),
            ):
                if given:
                    raise ValueError(
                        f"{name} configures the control stack of action_mode='self_motion'; "
                        "in action_mode='torque' the agent is the controller (pass it to "
                        "baselines.make instead)"
                    )
        put(
            "self_motion_scale",
            sc.check_range("self_motion_scale", self.self_motion_scale, *SELF_MOTION_SCALE_BOUNDS),
        )
        if self.self_motion_hold not in SELF_MOTION_HOLDS:
            raise ValueError(
                f"self_motion_hold must be one of {SELF_MOTION_HOLDS}, got {self.self_motion_hold!r}"
            )
        payload = thesis_payload(self.base_controller) if self.payload is None else self.payload
        put("payload", sc.check_payload("payload", payload))
        put("payload_range", sc.check_payload_range("payload_range", self.payload_range))
        put("obstacle_centre", sc.check_centre("obstacle_centre", self.obstacle_centre))
        put("obstacle_radius", sc.check_radius("obstacle_radius", self.obstacle_radius))
        put(
            "obstacle_radius_range",
            sc.check_radius_range("obstacle_radius_range", self.obstacle_radius_range),
        )
        put(
            "obstacle_offset_range",
            sc.check_offset_range("obstacle_offset_range", self.obstacle_offset_range),
        )
        put("mismatch", sc.check_mismatch("mismatch", self.mismatch))
        put("control_dt", validate_dt(self.control_dt, "control_dt"))
        repeat = self.action_repeat
        if repeat is None:
            repeat = 1 if self.action_mode == "torque" else 10
        put("action_repeat", _check_int("action_repeat", repeat, *ACTION_REPEAT_BOUNDS))
        put("reward_weights", _check_reward_weights(self.reward_weights))
        margin = CLEARANCE_MARGIN if self.clearance_margin is None else self.clearance_margin
        put("clearance_margin", sc.check_range("clearance_margin", margin, *CLEARANCE_MARGIN_BOUNDS))
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode must be one of {list(RENDER_MODES)} or None, got {self.render_mode!r}"
            )
        put("has_display", display_available())
        if self.render_mode == "human" and not self.has_display:
            raise ValueError(
                "render_mode='human' needs a display (DISPLAY is not set); use "
                "render_mode='rgb_array' (offscreen, MUJOCO_GL=egl) instead"
            )
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be an integer number of pixels, got {value!r}")
            put(name, int(sc.check_range(name, value, *FRAME_SIZE_BOUNDS)))
        put("render_quality", render_quality(self.render_quality))
        step_rate = 1.0 / (self.control_dt * self.action_repeat)  # env steps per second
        put("render_every", default_render_every(step_rate, self.render_every))
        put("reading", coerce_reading(self.reading).check_runtime("Puma560AvoidEnv"))

        # ---- trajectory: loadable, reachable, static torque within the limits
        put("trajectory", _load_trajectory(self.trajectory))
        try:
            branch = IKBranch.coerce(
                self.trajectory.ik_branch or IKBranch()
                if self.ik_branch is None
                else self.ik_branch
            )
        except ValueError as exc:
            raise ValueError(f"ik_branch: {exc}") from None
        put("ik_branch", branch)
        put("reachability", self._check_trajectory())
        try:
            q0 = sc.start_configuration(self.trajectory, self.tool_length, self.ik_branch)
        except ValueError as exc:
            raise ValueError(f"trajectory: its first pose is not reachable: {exc}") from None
        q0.setflags(write=False)
        put("q0", q0)

        # ---- obstacle placement (nominal, and the box of its offsets), with the largest
        # radius it can have (both checks are monotone in the radius)
        r_max = max(self.obstacle_radius, (self.obstacle_radius_range or (0.0, 0.0))[1])
        name = (
            "obstacle_centre"
            if r_max == self.obstacle_radius
            else "obstacle_centre (with obstacle_radius_range)"
        )
        centre = self.obstacle_centre
        problem = sc.obstacle_placement_problem(centre, r_max, self.q0, self.tool_length)
        if problem is not None:
            raise ValueError(f"{name} {np.round(centre, 6).tolist()} {problem}")
        if self.obstacle_offset_range is not None:
            sc.check_offset_box(
                centre,
                self.obstacle_offset_range,
                r_max,
                self.q0,
                self.tool_length,
                "obstacle_offset_range",
            )
        for arr in (self.obstacle_centre, self.obstacle_offset_range):
            if arr is not None:
                arr.setflags(write=False)
        if not isinstance(self.moving_obstacle, (bool, np.bool_)):
            raise ValueError(f"moving_obstacle must be True or False, got {self.moving_obstacle!r}")
        put("moving_obstacle", bool(self.moving_obstacle))
        put("observation_dtype", check_choice(
            "observation_dtype", self.observation_dtype, OBSERVATION_DTYPES
        ))  # fmt: skip
        if not isinstance(self.step_kernel, (bool, np.bool_)):
            raise ValueError(f"step_kernel must be True or False, got {self.step_kernel!r}")
        put("step_kernel", bool(self.step_kernel))
        # ---- the scenario pool (after everything its entries are checked against)
        put("scenario_pool", sc.check_scenario_pool(self.scenario_pool, self))

    def _put(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)  # frozen: set once, here

    def _check_trajectory(self) -> ReachabilityReport:
        """Reject an unreachable trajectory (naming ``trajectory``) or a payload it cannot hold."""
        payload = max(self.payload, self.payload_range[1] if self.payload_range else 0.0)
        branch = self.ik_branch.code
        try:
            report = sc.reachability(self.trajectory, self.tool_length, branch, payload)
        except ValueError as exc:
            reason = str(exc).splitlines()[0].rstrip(":")
            raise ValueError(
                f"trajectory is not reachable with tool_length={self.tool_length} m on IK "
                f"branch {branch!r}: {reason}"
            ) from None
        tau = np.asarray(report.max_static_torque)
        if np.any(tau > TORQUE_LIMITS):
            j = int(np.argmax(tau / TORQUE_LIMITS))
            name = "payload_range" if payload > self.payload else "payload"
            raise ValueError(
                f"{name}: holding {payload} N along the trajectory needs a static torque of "
                f"{tau[j]:.1f} N m on joint {j + 1}, beyond its limit {TORQUE_LIMITS[j]} N m "
                f"(trajectory, tool_length={self.tool_length} m)"
            )
        return report

    @property
    def horizon(self) -> int:
        """Env steps of an episode that runs to its truncation: the first inner step k with
        k control_dt >= duration - control_dt / 2, in steps of ``action_repeat``."""
        dt = self.control_dt
        t_end = self.trajectory.duration - 0.5 * dt
        k_end = max(int(t_end / dt) - 2, 0)
        while k_end * dt < t_end:
            k_end += 1
        return max(1, math.ceil(k_end / self.action_repeat))

    # ------------------------------------------------------------------ constructors
    @classmethod
    def keywords(cls) -> tuple[str, ...]:
        """The keyword arguments, in signature order."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.init)

    @classmethod
    def from_kwargs(cls, owner: str = "Puma560AvoidEnv", **kwargs: Any) -> EnvConfig:
        """``EnvConfig(**kwargs)``, an unknown keyword raising :class:`UnknownKeywordError`
        (named after ``owner``, with a suggestion and the allowed keywords)."""
        allowed = cls.keywords()
        for key in kwargs:
            if key not in allowed:
                raise UnknownKeywordError(
                    f"{owner} got an unexpected keyword argument {key!r}: unknown keyword"
                    f"{suggest(key, allowed)}; allowed: {list(allowed)}"
                )
        return cls(**kwargs)

    # ------------------------------------------------------------------ documentation
    @classmethod
    def keyword_table(cls) -> str:
        """The Markdown table of the keyword arguments (the env docstring's)."""
        lines = ["| kwarg | default | unit | allowed | meaning |", "|---|---|---|---|---|"]
        for f in dataclasses.fields(cls):
            if not f.init:
                continue
            meta = f.metadata
            shown = meta["shown"]
            if shown is None:
                default = f.default
                shown = repr(default).replace("'", '"') if default is not None else "None"
                if isinstance(default, float) and math.isfinite(default):
                    shown = f"{default:g}"
            lines.append(
                f"| {f.name} | {shown} | {meta['unit']} | {_fmt_allowed(meta['allowed'])} "
                f"| {meta['doc']} |"
            )
        return "\n".join(lines)
