"""The scenario of an episode: obstacle, payload and plant-vs-model mismatch.

* the bounds of every scenario quantity (typed once here; :class:`~puma_gym.envs.config.
  EnvConfig`'s field metadata and the reset options read them) and their validators;
* the geometry checks: where an obstacle may be placed (:func:`obstacle_placement_problem`,
  inside the workspace, outside the robot base, above the floor, clear of links 2-3 at
  the start configuration) and which payload the arm can hold along the trajectory;
* :class:`ScenarioSampler`: the per-episode draws of the single and the batched env alike
  (one generator per env, the draws in a fixed order, only those enabled).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from puma_gym.plant.base import validate_payload
from puma_gym.robot import params
from puma_gym.robot.ik import IKBranch, ik_pose
from puma_gym.robot.kinematics import euler_to_rotation
from puma_gym.robot.params import TORQUE_LIMITS
from puma_gym.task.obstacle import MovingObstacle, Obstacle, capsule_clearance
from puma_gym.task.trajectory import ReachabilityReport, Trajectory, check_reachable, joint_path


class ScenarioConfig(Protocol):
    """What :class:`ScenarioSampler` reads of a validated config (an
    :class:`~puma_gym.envs.config.EnvConfig`; a protocol, so that this module, which the
    config imports for its bounds, does not import the config back)."""

    @property
    def trajectory(self) -> Trajectory: ...
    @property
    def tool_length(self) -> float: ...  # m
    @property
    def ik_branch(self) -> IKBranch: ...
    @property
    def obstacle_centre(self) -> NDArray[np.float64]: ...  # m, base frame
    @property
    def obstacle_radius(self) -> float: ...  # m
    @property
    def obstacle_offset_range(self) -> Any: ...
    @property
    def obstacle_radius_range(self) -> Any: ...
    @property
    def payload(self) -> float: ...  # N
    @property
    def payload_range(self) -> Any: ...
    @property
    def mismatch(self) -> float: ...
    @property
    def q0(self) -> NDArray[np.float64]: ...  # rad, start configuration
    @property
    def scenario_pool(self) -> tuple[dict[str, Any], ...] | None: ...
    @property
    def moving_obstacle(self) -> bool: ...

__all__ = [
    "Scenario",
    "ScenarioSampler",
    "obstacle_placement_problem",
    "start_configuration",
    "RESET_OPTIONS",
    "MISMATCH_KEYS",
    "POOL_KEYS",
    "POOL_MAX_SIZE",
    "check_scenario_pool",
    "check_obstacle_path",
    "path_placement_problem",
]

# ------------------------------------------------------------------------------ bounds
PAYLOAD_BOUNDS = (0.0, 1000.0)
"""Payload weight at the tool (N); ``puma_gym.plant.base.validate_payload`` holds the check."""
OBSTACLE_RADIUS_BOUNDS = (1e-3, 1.0)
"""Obstacle radius (m)."""
OFFSET_BOUNDS = (0.0, 1.0)
"""Half-widths (m) of the uniform offset of the obstacle centre."""
MISMATCH_BOUNDS = (0.0, 0.5)
"""Relative plant-vs-model mismatch r: the factors are drawn in [1 - r, 1 + r]."""
MISMATCH_FACTOR_BOUNDS = (0.1, 10.0)
"""An explicit mismatch factor (``reset(options={"mismatch": {...}})``)."""
WORKSPACE_HALF_WIDTH = 3.0
"""Every obstacle centre lies in the cube |x|, |y|, |z| <= 3 m about the base origin (base
frame). The arm reaches about 0.9 m from the shoulder, so a sphere (radius <= 1 m) centred
farther away never comes near it; the bound keeps every distance, and so the observation,
finite (a centre at 1e155 m made D2, D3 and the clearances inf)."""

BASE_COLUMN_RADIUS = 0.2
"""Radius (m) about joint axis 1 of the region swept by the pedestal, trunk and shoulder."""
BASE_COLUMN_Z = (-0.66, 0.25)
"""Vertical extent (m, base frame) of that region: floor to above the shoulder housing."""
FLOOR_Z = -0.66
"""Floor height (m, base frame; ``scene.xml``)."""
REACHABILITY_DT = 0.02
"""Sampling period (s) of the construction-time reachability check of the trajectory."""
PATH_CHECK_DT = 0.01
"""Sampling period (s) of the check that an obstacle path stays placeable (outside the
base, above the floor, inside the workspace) over the episode: at the largest speed,
0.3 m/s, consecutive samples are 3 mm apart."""
MOVING_FLAG_HINT = "pass moving_obstacle=True to the env to use a moving obstacle"

RESET_OPTIONS = (
    "obstacle_centre",
    "obstacle_offset_range",
    "obstacle_radius",
    "obstacle_radius_range",
    "payload",
    "payload_range",
    "mismatch",
    "obstacle_path",
)
"""The keys ``reset(options=...)`` accepts."""
MISMATCH_KEYS = ("mass", "friction", "payload")
"""The plant's mismatch factors, in the order they are drawn."""
POOL_KEYS = ("obstacle_centre", "obstacle_radius", "payload", "mismatch", "obstacle_path")
"""The keys of an entry of ``scenario_pool`` (a subset of :data:`RESET_OPTIONS`: the
values of one scenario, not ranges to draw from)."""
POOL_MAX_SIZE = 10_000
"""The most entries ``scenario_pool`` may have (each is validated at construction)."""


# --------------------------------------------------------------------------- validators
def suggest(value: Any, allowed: Sequence[str]) -> str:
    """`` (did you mean 'x'?)`` for the closest name in ``allowed``, or ``""``."""
    close = difflib.get_close_matches(str(value), list(allowed), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_range(name: str, value: Any, low: float, high: float) -> float:
    """``value`` as a float in [low, high]; ValueError naming ``name`` (no bool, no NaN)."""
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


def check_centre(name: str, value: Any) -> NDArray[np.float64]:
    """An obstacle centre: 3 finite numbers (m, base frame); where it may lie is
    :func:`obstacle_placement_problem`'s question."""
    msg = f"{name} must be 3 finite numbers (m, base frame), got {value!r}"
    if value is None or isinstance(value, (str, bytes)):
        raise ValueError(msg)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(msg) from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(msg)
    return arr


def check_offset_range(name: str, value: Any) -> NDArray[np.float64] | None:
    """3 half-widths (m) in :data:`OFFSET_BOUNDS`, or None (no offset)."""
    if value is None:
        return None
    msg = f"{name} must be 3 finite numbers (m, base frame), got {value!r}"
    if isinstance(value, (str, bytes)):
        raise ValueError(msg)
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(msg) from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(msg)
    low, high = OFFSET_BOUNDS
    if np.any(arr < low) or np.any(arr > high):
        raise ValueError(f"{name} must be 3 half-widths in [{low:g}, {high:g}] m, got {value!r}")
    return arr


def _check_pair(
    name: str, value: Any, bounds: tuple[float, float], unit: str, unit_word: str
) -> tuple[float, float] | None:
    if value is None:
        return None
    low_b, high_b = bounds
    # a set or a mapping has no order: (low, high) would depend on iteration order
    ordered = isinstance(value, (Sequence, np.ndarray)) and not isinstance(value, (str, bytes))
    try:
        if not ordered:
            raise TypeError
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (low, high) in {unit_word}, got {value!r}") from None
    for v in (low, high):
        if not math.isfinite(v) or v < low_b or v > high_b:
            raise ValueError(
                f"{name} must be (low, high) within [{low_b:g}, {high_b:g}] {unit}, got {value!r}"
            )
    if low > high:
        raise ValueError(f"{name} must have low <= high, got {value!r}")
    return (low, high)


def check_payload_range(name: str, value: Any) -> tuple[float, float] | None:
    """(low, high) N within :data:`PAYLOAD_BOUNDS` (a list, tuple or array), or None."""
    return _check_pair(name, value, PAYLOAD_BOUNDS, "N", "newtons")


def check_radius_range(name: str, value: Any) -> tuple[float, float] | None:
    """(low, high) m within :data:`OBSTACLE_RADIUS_BOUNDS` (a list, tuple or array), or None."""
    return _check_pair(name, value, OBSTACLE_RADIUS_BOUNDS, "m", "metres")


def check_radius(name: str, value: Any) -> float:
    """An obstacle radius (m) in :data:`OBSTACLE_RADIUS_BOUNDS`."""
    return check_range(name, value, *OBSTACLE_RADIUS_BOUNDS)


def check_payload(name: str, value: Any) -> float:
    """The payload weight (N) in [0, 1000] N; ValueError naming ``name`` (no bool, no str)."""
    return validate_payload(value, name)


def check_mismatch(name: str, value: Any) -> float:
    """The relative mismatch r in :data:`MISMATCH_BOUNDS`."""
    return check_range(name, value, *MISMATCH_BOUNDS)


# ----------------------------------------------------------------------------- geometry
def obstacle_placement_problem(
    centre: NDArray[np.float64],
    radius: float,
    q0: NDArray[np.float64] | None = None,
    tool_length: float = params.DEFAULT_TOOL_LENGTH,
) -> str | None:
    """Why a spherical obstacle (centre m, radius m) cannot be placed there, or None.

    Rejected: a sphere reaching into the region swept by the robot base (a vertical column
    of :data:`BASE_COLUMN_RADIUS` about axis 1, :data:`BASE_COLUMN_Z`), a centre below the
    floor or outside the workspace (:data:`WORKSPACE_HALF_WIDTH`), and (given ``q0``) a
    sphere that already intersects link 2 or 3 at ``q0``.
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
    if max(abs(float(c)) for c in centre) > WORKSPACE_HALF_WIDTH:
        return (
            "puts the obstacle centre outside the workspace (|x|, |y|, |z| <= "
            f"{WORKSPACE_HALF_WIDTH} m, base frame)"
        )
    if q0 is not None:
        clear = capsule_clearance(q0, Obstacle(centre, radius), tool_length=tool_length)
        for link, c in clear.items():
            if c < 0.0:
                return (
                    f"makes the obstacle (radius {radius} m) intersect link {link} at the "
                    f"start configuration (clearance {c:.3f} m)"
                )
    return None


def check_obstacle_path(name: str, value: Any) -> MovingObstacle:
    """A :class:`MovingObstacle` from its ``to_dict()`` mapping (or the object itself);
    ValueError naming ``name`` and what is wrong."""
    if isinstance(value, MovingObstacle):
        return value
    if not isinstance(value, Mapping):
        raise ValueError(
            f"{name} must be a MovingObstacle.to_dict() mapping (kind, start, radius, ...), "
            f"got {value!r:.80}"
        )
    try:
        return MovingObstacle.from_dict(dict(value))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: {exc}") from None


def path_placement_problem(
    path: MovingObstacle,
    duration: float,
    q0: NDArray[np.float64] | None = None,
    tool_length: float = params.DEFAULT_TOOL_LENGTH,
) -> str | None:
    """Why an obstacle path cannot be used in an episode of ``duration`` s, or None: the
    sphere at t = 0 must be placeable at ``q0`` (:func:`obstacle_placement_problem`, clear
    of links 2-3), and stay outside the base, above the floor and inside the workspace at
    every t in [0, duration] (sampled every :data:`PATH_CHECK_DT` s, plus the ends)."""
    problem = obstacle_placement_problem(path.position(0.0), path.radius, q0, tool_length)
    if problem is not None:
        return f"at t = 0 s {problem}"
    if path.is_static:
        return None
    n = max(1, math.ceil(duration / PATH_CHECK_DT))
    for t in np.linspace(0.0, duration, n + 1)[1:]:
        problem = obstacle_placement_problem(path.position(float(t)), path.radius)
        if problem is not None:
            return f"at t = {float(t):.3f} s {problem}"
    return None


def check_offset_box(
    centre: NDArray[np.float64],
    half: NDArray[np.float64],
    radius: float,
    q0: NDArray[np.float64],
    tool_length: float,
    name: str,
) -> None:
    """Every centre of the box ``centre +- half`` is placeable with ``radius``: outside the
    base and above the floor (exact, on the whole box), inside the workspace and clear of
    the start posture (at its corners: the box is inside the cube iff its corners are)."""
    lo, hi = centre - half, centre + half
    nearest = np.clip(0.0, lo, hi)  # the box point nearest to axis 1, in x and y
    z_near = float(np.clip(np.clip(centre[2], *BASE_COLUMN_Z), lo[2], hi[2]))
    base = obstacle_placement_problem(np.array([nearest[0], nearest[1], z_near]), radius)
    if base is not None or lo[2] <= FLOOR_Z:
        why = base or f"puts the obstacle centre below the floor (z = {FLOOR_Z} m)"
        raise ValueError(f"{name} {half.tolist()} around obstacle_centre {centre.tolist()} {why}")
    for sx in (-1, 1):
        for sy in (-1, 1):
            for sz in (-1, 1):
                corner = centre + half * np.array([sx, sy, sz])
                problem = obstacle_placement_problem(corner, radius, q0, tool_length)
                if problem is not None:
                    raise ValueError(
                        f"{name} {half.tolist()}: the corner {np.round(corner, 6).tolist()} "
                        f"{problem}"
                    )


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


@lru_cache(maxsize=64)
def reachability(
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
def static_torque_profile(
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


def max_holdable_payload(trajectory: Trajectory, tool_length: float, branch: str) -> float:
    """The largest payload (N, at most 1000) whose static torque ``|G + w B|`` stays
    within :data:`TORQUE_LIMITS` along the trajectory's joint path (sampled every
    :data:`REACHABILITY_DT` s); every payload in [0, it] is holdable (convexity)."""
    g, b = static_torque_profile(trajectory, tool_length, branch)
    lim = np.broadcast_to(TORQUE_LIMITS, g.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        upper = np.where(b > 0.0, (lim - g) / b, np.where(b < 0.0, (-lim - g) / b, np.inf))
    return float(min(1000.0, max(0.0, float(np.min(upper)))))


def check_holdable(
    trajectory: Trajectory, tool_length: float, branch: str, payload: float, name: str
) -> None:
    """Raise ValueError naming ``name`` if holding ``payload`` N along the trajectory
    needs a static torque beyond :data:`TORQUE_LIMITS` (N m), the check the config makes
    for ``payload`` and ``payload_range``. The static torque is convex in the payload, so
    checking the largest payload of a range checks the whole range (the arm alone, 0 N,
    holds every reachable trajectory)."""
    g, b = static_torque_profile(trajectory, tool_length, branch)
    tau = np.max(np.abs(g + payload * b), axis=0)
    if np.any(tau > TORQUE_LIMITS):
        j = int(np.argmax(tau / TORQUE_LIMITS))
        largest = max_holdable_payload(trajectory, tool_length, branch)
        raise ValueError(
            f"{name}: holding {payload} N along the trajectory needs a static torque of "
            f"{tau[j]:.1f} N m on joint {j + 1}, beyond its limit {TORQUE_LIMITS[j]} N m "
            f"(trajectory, tool_length={tool_length} m; the largest payload it "
            f"holds is {math.floor(largest * 10) / 10} N)"
        )


def _check_pool_mismatch(name: str, value: Any) -> float | dict[str, float]:
    """A pool entry's ``mismatch``: a dict of factors (keys in :data:`MISMATCH_KEYS`, each
    in :data:`MISMATCH_FACTOR_BOUNDS`) or a relative range r in :data:`MISMATCH_BOUNDS`."""
    if isinstance(value, Mapping):
        bad = [k for k in value if k not in MISMATCH_KEYS]
        if bad:
            raise ValueError(f"{name} has unknown keys {bad}; allowed: {list(MISMATCH_KEYS)}")
        return {
            k: check_range(f"{name}[{k!r}]", v, *MISMATCH_FACTOR_BOUNDS) for k, v in value.items()
        }
    return check_mismatch(name, value)


def check_scenario_pool(
    value: Any, config: ScenarioConfig, name: str = "scenario_pool"
) -> tuple[dict[str, Any], ...] | None:
    """``scenario_pool`` validated and normalised: None, or a tuple of 1 to
    :data:`POOL_MAX_SIZE` dicts with keys in :data:`POOL_KEYS` (centre a tuple of 3 floats
    in m, radius m, payload N, mismatch a float r or a dict of factors).

    Each entry is checked as the reset options it stands for would be at the draw: the
    obstacle placeable with the entry's centre and radius (the config's where the entry
    has none, the largest radius of ``obstacle_radius_range`` and every centre of
    ``obstacle_offset_range`` where those are drawn), the payload holdable along the
    trajectory. Errors name ``scenario_pool[i]`` and the key."""
    if value is None:
        return None
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (Sequence, np.ndarray)):
        raise ValueError(
            f"{name} must be None or a sequence (list or tuple) of scenario dicts, got "
            f"{type(value).__name__}"
        )
    n = len(value)
    if not 1 <= n <= POOL_MAX_SIZE:
        raise ValueError(f"{name} must have 1 to {POOL_MAX_SIZE} entries, got {n}")
    cfg = config
    out: list[dict[str, Any]] = []
    for i, entry in enumerate(value):
        here = f"{name}[{i}]"
        if not isinstance(entry, Mapping):
            raise ValueError(f"{here} must be a dict with keys in {list(POOL_KEYS)}, got {entry!r}")
        unknown = [k for k in entry if k not in POOL_KEYS]
        if unknown:
            raise ValueError(
                f"{here} has unknown keys {unknown}{suggest(unknown[0], POOL_KEYS)}; "
                f"allowed: {list(POOL_KEYS)}"
            )
        norm: dict[str, Any] = {}
        if "obstacle_centre" in entry:
            c = check_centre(f"{here}['obstacle_centre']", entry["obstacle_centre"])
            norm["obstacle_centre"] = tuple(float(x) for x in c)
        if "obstacle_radius" in entry:
            norm["obstacle_radius"] = check_radius(
                f"{here}['obstacle_radius']", entry["obstacle_radius"]
            )
        if "payload" in entry:
            payload = check_payload(f"{here}['payload']", entry["payload"])
            check_holdable(
                cfg.trajectory, cfg.tool_length, cfg.ik_branch.code, payload, f"{here}['payload']"
            )
            norm["payload"] = payload
        if "mismatch" in entry:
            norm["mismatch"] = _check_pool_mismatch(f"{here}['mismatch']", entry["mismatch"])
        if "obstacle_path" in entry:
            pname = f"{here}['obstacle_path']"
            if not getattr(cfg, "moving_obstacle", False):
                raise ValueError(f"{pname}: {MOVING_FLAG_HINT}")
            both = [k for k in ("obstacle_centre", "obstacle_radius") if k in entry]
            if both:
                raise ValueError(
                    f"{here} gives obstacle_path and {both}: the path has its own centre and "
                    "radius"
                )
            path = check_obstacle_path(pname, entry["obstacle_path"])
            problem = path_placement_problem(
                path, cfg.trajectory.duration, cfg.q0, cfg.tool_length
            )
            if problem is not None:
                raise ValueError(f"{pname} {problem}")
            norm["obstacle_path"] = path
        _check_pool_placement(norm, cfg, here)
        out.append(norm)
    return tuple(out)


def _check_pool_placement(entry: Mapping[str, Any], cfg: ScenarioConfig, here: str) -> None:
    """The obstacle of a pool entry is placeable whatever the draws around it give."""
    if "obstacle_radius" in entry:
        radius, rname = float(entry["obstacle_radius"]), f"{here}['obstacle_radius']"
    else:
        radius = max(cfg.obstacle_radius, (cfg.obstacle_radius_range or (0.0, 0.0))[1])
        rname = "the config's obstacle radius"
    if "obstacle_centre" in entry:
        centre = np.array(entry["obstacle_centre"], dtype=np.float64)
        problem = obstacle_placement_problem(centre, radius, cfg.q0, cfg.tool_length)
        if problem is not None:
            raise ValueError(
                f"{here}['obstacle_centre'] {np.round(centre, 6).tolist()} (radius {radius} m, "
                f"{rname}) {problem}"
            )
    elif "obstacle_radius" in entry:
        centre = cfg.obstacle_centre
        if cfg.obstacle_offset_range is not None:
            check_offset_box(
                centre, cfg.obstacle_offset_range, radius, cfg.q0, cfg.tool_length,
                f"{rname}: with obstacle_offset_range",
            )
        else:
            problem = obstacle_placement_problem(centre, radius, cfg.q0, cfg.tool_length)
            if problem is not None:
                raise ValueError(
                    f"{rname} {radius}: with obstacle_centre {np.round(centre, 6).tolist()} "
                    f"{problem}"
                )


# ------------------------------------------------------------------------------ sampler
@dataclass(frozen=True)
class Scenario:
    """One episode's scenario: obstacle centre (m, base frame) and radius (m), nominal
    payload (N, known to the controller) and the plant's mismatch factors (unknown to it)."""

    centre: NDArray[np.float64]
    payload: float
    mismatch: dict[str, float]
    radius: float
    path: MovingObstacle | None = None
    """The obstacle's path (``moving_obstacle=True`` envs; a static obstacle is a path at
    rest), None otherwise; ``centre`` is then its position at t = 0."""


_STATIC_KEYS = ("obstacle_centre", "obstacle_radius")


class ScenarioSampler:
    """Draws the scenario of each episode from a validated :class:`EnvConfig`.

    ``draw(rng, options)`` makes the random draws in this order, each only when enabled:
    the entry of ``scenario_pool`` (1 integer, uniform; its values are then applied as
    reset options, the explicit ``options`` overriding them), centre offset (3 uniforms), payload (1), mismatch factors (3: mass, friction, payload),
    radius (1); explicit options override the drawn values. The single env calls it with
    its ``np_random``, the batched env with env i's generator, so both see the same
    streams. Every option is validated, the payload checked to be holdable along the
    trajectory and the episode's obstacle to be placeable (ValueError naming the option).
    """

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config

    def check_options(self, options: Any) -> Mapping[str, Any]:
        """``options`` as a mapping with known keys only ({} for None)."""
        if options is None:
            return {}
        if not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict or None, got {options!r}")
        unknown = [k for k in options if k not in RESET_OPTIONS]
        if unknown:
            hint = suggest(unknown[0], RESET_OPTIONS)
            raise ValueError(
                f"reset options has unknown keys {unknown}{hint}; allowed: {list(RESET_OPTIONS)}"
            )
        return options

    def check_holdable(self, payload: float, name: str) -> None:
        """:func:`check_holdable` along this config's trajectory."""
        cfg = self.config
        check_holdable(cfg.trajectory, cfg.tool_length, cfg.ik_branch.code, payload, name)

    def draw(self, rng: np.random.Generator, options: Any) -> Scenario:
        """The scenario of one episode (``options``: the reset options, a dict or None)."""
        cfg = self.config
        options = self.check_options(options)
        # ---- the pool's entry (drawn first, and only with a pool: without one no draw
        # below changes); it acts as reset options, the explicit ones winning
        pool = getattr(cfg, "scenario_pool", None)
        if pool is not None:
            entry = pool[int(rng.integers(len(pool)))]
            if "obstacle_path" in options:  # the explicit obstacle wins over the entry's
                entry = {k: v for k, v in entry.items() if k not in _STATIC_KEYS}
            elif any(k in options for k in _STATIC_KEYS):
                entry = {k: v for k, v in entry.items() if k != "obstacle_path"}
            options = {**entry, **options}
        # ---- obstacle centre (known to the controller, as in the thesis)
        offset_range = cfg.obstacle_offset_range
        offset_name = "obstacle_offset_range"
        if "obstacle_offset_range" in options:
            offset_name = "options['obstacle_offset_range']"
            offset_range = check_offset_range(offset_name, options["obstacle_offset_range"])
        centre = cfg.obstacle_centre.copy()
        if offset_range is not None:
            centre = centre + rng.uniform(-offset_range, offset_range)
        if "obstacle_centre" in options:
            centre = check_centre("options['obstacle_centre']", options["obstacle_centre"])
        # ---- payload (nominal, known to the controller)
        payload_range = cfg.payload_range
        if "payload_range" in options:
            payload_range = check_payload_range(
                "options['payload_range']", options["payload_range"]
            )
            if payload_range is not None:
                self.check_holdable(payload_range[1], "options['payload_range']")
        payload = cfg.payload
        if payload_range is not None:
            payload = float(rng.uniform(*payload_range))
        if "payload" in options:
            payload = check_payload("options['payload']", options["payload"])
            self.check_holdable(payload, "options['payload']")
        # ---- plant-vs-model mismatch (unknown to the controller)
        r = cfg.mismatch
        given: Mapping[str, Any] = {}
        if "mismatch" in options:
            value = options["mismatch"]
            if isinstance(value, Mapping):
                given = value
                bad = [k for k in given if k not in MISMATCH_KEYS]
                if bad:
                    raise ValueError(
                        f"options['mismatch'] has unknown keys {bad}; allowed: {list(MISMATCH_KEYS)}"
                    )
            else:
                r = check_mismatch("options['mismatch']", value)
        mismatch = dict.fromkeys(MISMATCH_KEYS, 1.0)
        if r > 0.0:
            mismatch = {k: float(rng.uniform(1.0 - r, 1.0 + r)) for k in MISMATCH_KEYS}
        for k, v in given.items():
            mismatch[k] = check_range(f"options['mismatch'][{k!r}]", v, *MISMATCH_FACTOR_BOUNDS)
        # ---- obstacle radius (drawn last: the draws above keep their order without it)
        radius_range = cfg.obstacle_radius_range
        if "obstacle_radius_range" in options:
            radius_range = check_radius_range(
                "options['obstacle_radius_range']", options["obstacle_radius_range"]
            )
        radius = cfg.obstacle_radius
        if radius_range is not None:
            radius = float(rng.uniform(*radius_range))
        if "obstacle_radius" in options:
            radius = check_radius("options['obstacle_radius']", options["obstacle_radius"])
        # ---- a moving obstacle: the path sets the centre and radius
        moving = bool(getattr(cfg, "moving_obstacle", False))
        if "obstacle_path" in options:
            if not moving:
                raise ValueError(f"options['obstacle_path']: {MOVING_FLAG_HINT}")
            both = [k for k in _STATIC_KEYS if k in options]
            if both:
                raise ValueError(
                    f"reset options give obstacle_path and {both}: the path has its own "
                    "centre and radius"
                )
            path = check_obstacle_path("options['obstacle_path']", options["obstacle_path"])
            problem = path_placement_problem(
                path, cfg.trajectory.duration, cfg.q0, cfg.tool_length
            )
            if problem is not None:
                raise ValueError(f"options['obstacle_path'] {problem}")
            return Scenario(
                centre=path.position(0.0), payload=payload, mismatch=mismatch,
                radius=path.radius, path=path,
            )
        # ---- the episode's obstacle must be placeable
        problem = obstacle_placement_problem(centre, radius, cfg.q0, cfg.tool_length)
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
        rest = MovingObstacle.static(centre, radius) if moving else None
        return Scenario(centre=centre, payload=payload, mismatch=mismatch, radius=radius,
                        path=rest)
