"""Scenario tiers (issue 14): a seeded, stated generator of a versioned, hashed scenario set.

``python -m leaderboard.tiers --out leaderboard/scenarios_v2.json`` writes the set (format
``puma-gym-scenarios/2``) and the plan file of its blocking proofs
(``leaderboard/planned/planned_self_motion.json``), and prints the generation report
(counts per tier, dropped candidates and why). ``python -m leaderboard.tiers --check FILE``
verifies a file. Both exit 2 on bad input, naming the scenario and the field, and write
nothing. The version-1 set (``leaderboard/scenarios.json``, :mod:`leaderboard.scenarios`)
is untouched and still loads.

Tiers (docs/SCENARIOS.md states each generator and its parameters):

* ``nominal``: the thesis scenario and its task variants, exactly as in version 1;
* ``near``: the obstacle at the thesis centre plus a uniform offset (version 1's +-5 cm),
  kept if along the base controller's nominal run the obstacle is inside the influence
  zone (thesis distance D < D0 = 0.4 m) and no capsule comes within
  :data:`NEAR_MIN_CLEARANCE` of it (no collision without avoidance);
* ``blocking``: the obstacle placed on the region swept by links 2-3 along the base
  controller's nominal run (see :func:`_blocking_candidate`), so that without avoidance
  the arm collides; for the redundant tasks each scenario carries a proof of solvability
  (a planned self-motion verified in the dynamic closed loop, :mod:`leaderboard.planner`);
  candidates without a proof are dropped and counted;
* ``mismatch``: version 1's payload and model-mismatch ranges (obstacle as ``near``);
* ``moving_obstacle``: the sphere moves on a minimum-jerk line (peak speed <= 0.3 m/s)
  that crosses the region link 3 sweeps along the base controller's nominal run at a drawn
  time (see :func:`_moving_candidate`), clear of the arm at t = 0; kept when the base
  controller without avoidance collides with it (an env run on the analytic plant). Drawn
  with its own generator (``seed``, tier index), so the other tiers' draws are unchanged.
  No solvability proof: the planner optimises a self-motion against a fixed sphere;
* ``random_trajectory``: tool paths drawn with the thesis path's structure and speed scale
  (:mod:`leaderboard.random_trajectory`: 8 s, 4 waypoints, clamped quintic splines, kept if
  reachable on their IK branch and torque-feasible with the base controller), each with a
  ``near`` and a ``blocking`` obstacle on its own nominal run (the blocking one with a proof
  on a redundant task, its plan carrying the trajectory). Its own generator ``(seed, 3)``.
  ``python -m leaderboard.tiers --extend-random-trajectory FILE`` redraws only this tier;
* ``moving_blocking`` (redundant tasks): the ``moving_obstacle`` path draw with the blocking
  tier's 1-3 cm crossing depth, kept only when it is held out from the agents' training pool
  (:mod:`leaderboard.held_out`), the planner finds a self-motion against the moving sphere
  (``planner.path_centres``), the base controller without avoidance collides and the plan
  passes the env verification; each scenario carries its ``proof``, its plan the
  ``obstacle_path`` (:func:`moving_blocking_tier`). Its own generator ``(seed, 6)``;
  ``python -m leaderboard.tiers --extend-moving-blocking FILE`` (re)draws only this tier.

Every scenario's ``trajectory`` (an embedded ``puma_gym.trajectory`` document) is checked
reachable on its IK branch. ``obstacle_path`` (a
:class:`puma_gym.task.obstacle.MovingObstacle`) is checked well formed, starting at
``obstacle_centre``, clear of links 2-3 at t = 0 and placeable (outside the base, above the
floor, in the workspace) over the whole trajectory.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from collections import Counter
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from leaderboard import planner
from leaderboard.cells import TASKS, Scenario, env_ready
from leaderboard.random_trajectory import DROP_REASONS as RT_DROP_REASONS
from leaderboard.random_trajectory import (
    TRAJECTORY_CHECK_PAYLOAD,
    path_problem,
    sample_tool_path,
)
from leaderboard.scenarios import RANGES as V1_RANGES
from leaderboard.scenarios import _nominal_scenarios, content_hash
from puma_gym.robot import params
from puma_gym.task.obstacle import link_points, segment_distances

if TYPE_CHECKING:
    from puma_gym.task.trajectory import Trajectory

__all__ = [
    "FORMAT",
    "TIERS",
    "GENERATED_TIERS",
    "REDUNDANT_TASKS",
    "DEFAULT_OUT",
    "MAX_FILE_BYTES",
    "GENERATOR",
    "TierScenario",
    "TierSet",
    "TierFileError",
    "generate",
    "load_tier_set",
    "main",
]

FORMAT = "puma-gym-scenarios/2"
TIERS: tuple[str, ...] = (
    "nominal", "near", "blocking", "random_trajectory", "mismatch", "moving_obstacle",
    "moving_blocking",
)
"""Every tier name a version-2 file may use (a new tier is appended: a tier's own generator
is ``default_rng([seed, TIERS.index(tier)])``, so the others' draws do not change)."""

GENERATED_TIERS: tuple[str, ...] = TIERS
"""The tiers :func:`generate` draws: all of them (``random_trajectory`` since its sampler,
:mod:`leaderboard.random_trajectory`)."""

BLOCKING_TIERS: tuple[str, ...] = ("blocking", "random_trajectory")
"""Tiers whose scenarios may carry a blocking placement (``blocking``) and its proof
(``proof``): every ``blocking`` scenario, the blocking half of ``random_trajectory``.
(``moving_blocking`` carries a proof but no ``blocking`` field: its crossing is its
``obstacle_path``.)"""

REDUNDANT_TASKS: tuple[str, ...] = tuple(planner.OFFSET_AXES)
"""Tasks with a self-motion that moves links 2-3: their blocking scenarios need a proof."""

DEFAULT_OUT = Path(__file__).with_name("scenarios_v2.json")
MAX_FILE_BYTES = 2_000_000
"""A scenario file larger than this (bytes) is refused before it is read."""

NEAR_MIN_CLEARANCE = 0.02
"""A ``near`` scenario keeps every capsule at least this far (m) from the obstacle along the
nominal run (margin over the base controller's tracking error, < 1 mm)."""

INFLUENCE_DISTANCE = 0.4
"""The thesis influence distance D0 (m): ``near`` needs min(D2, D3) < D0 on the run."""

GENERATOR: dict[str, Any] = {
    "seed": 14,
    "n_per_task": {"near": 10, "mismatch": 10, "blocking": 10, "moving_obstacle": 10,
                   "random_trajectory": 4, "moving_blocking": 10},
    "near": {"obstacle_offset_m": list(V1_RANGES["obstacle_offset_m"])},
    "mismatch": {
        "obstacle_offset_m": list(V1_RANGES["obstacle_offset_m"]),
        "payload_N": list(V1_RANGES["payload_N"]),
        "mismatch": list(V1_RANGES["mismatch"]),
    },
    "blocking": {
        "radius_m": params.OBSTACLE_RADIUS,
        "penetration_m": [0.01, 0.03],
        "time_s": [0.5, 7.5],
        "links": [3],
        "link_fraction": [0.5, 0.95],
        "start_clearance_min_m": 0.03,
        "tool_path_margin_m": 0.03,
        "max_draws_per_task": 4000,
        "max_placements_per_task": 30,
        "planner_evaluations": 500,
    },
    "moving_obstacle": {
        "tasks": ["thesis", "vertical_free", "position"],
        "radius_m": params.OBSTACLE_RADIUS,
        "crossing_time_s": [1.5, 6.5],
        "link": 3,
        "link_fraction": [0.4, 0.95],
        "penetration_m": [0.02, 0.06],
        "travel_m": [0.2, 0.4],
        "peak_speed_m_s": [0.1, 0.29],
        "start_clearance_min_m": 0.03,
        "tool_path_margin_m": 0.03,
        "plant": "analytic",
        "max_draws_per_task": 400,
        "max_runs_per_task": 30,
    },
    "moving_blocking": {
        # the moving_obstacle draw (its parameters but these), judged as the blocking tier
        "tasks": ["vertical_free", "position"],
        "penetration_m": [0.01, 0.03],
        "planner_evaluations": 500,
        "max_draws_per_task": 2000,
        "max_plans_per_task": 120,
        "max_runs_per_task": 40,
        "pool_file": "agents/pools/train_pool_v2.json",
    },
    "blocking_extension": {
        # the blocking tier of these tasks grown to this many scenarios: the same placement
        # draw and judgement, from the tier's own generator default_rng([seed, 2]), held
        # out from the training pool (drawn after it); the acceptance of issue 14 needs
        # about 18 proved position scenarios to separate an agent from the repulsive
        # velocity (docs/notes/agents_results.md, section 0.3)
        "n_per_task": {"position": 20},
        "max_placements_per_task": 80,
        "max_draws_per_task": 4000,
        "pool_file": "agents/pools/train_pool_v2.json",
    },
    "random_trajectory": {
        # n_per_task["random_trajectory"] counts kept tool paths; each gives 2 scenarios
        "tasks": ["thesis", "position", "vertical_free"],
        "waypoint_offset_m": 0.08,
        "angle_offset_rad": 0.2,
        "speed_scale": [0.5, 1.5],
        "max_paths_per_task": 80,
        "max_near_draws": 20,
        "max_placements_per_path": 6,
        "blocking": {},  # overrides of GENERATOR["blocking"] (none: the blocking tier's)
    },
}
"""The stated, seeded generation procedure (docs/SCENARIOS.md)."""


class TierFileError(ValueError):
    """A version-2 scenario file that is missing, too large, malformed, or whose content
    fails a check; the message names the file, the scenario and the field."""


# --------------------------------------------------------------------------------------
# The scenario record
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TierScenario:
    """One version-2 scenario: the version-1 fields plus its tier and tier data.

    ``blocking``: the placement (link, time s, link fraction, penetration m, nominal-run
    minimum clearance m); ``proof``: the blocking proof (plan name in the plan file and the
    verification numbers), required for the blocking tier of a redundant task;
    ``trajectory``: None (thesis) or an embedded trajectory document; ``obstacle_path``:
    None (fixed sphere) or a MovingObstacle description.
    """

    name: str
    tier: str
    task: str = "thesis"
    plant: str = "mujoco"
    obstacle_centre: tuple[float, float, float] = tuple(float(v) for v in params.OBSTACLE_CENTRE)  # type: ignore[assignment]
    payload: float | None = None
    mismatch: float = 0.0
    tool_length: float = params.DEFAULT_TOOL_LENGTH
    obstacle_radius: float = params.OBSTACLE_RADIUS
    description: str = ""
    trajectory: dict[str, Any] | None = field(default=None, hash=False)
    obstacle_path: dict[str, Any] | None = field(default=None, hash=False)
    blocking: dict[str, Any] | None = field(default=None, hash=False)
    proof: dict[str, Any] | None = field(default=None, hash=False)

    def to_scenario(self) -> Scenario:
        """The leaderboard's :class:`~leaderboard.cells.Scenario` of the common fields and
        the obstacle path (group ``nominal`` for the nominal tier, else ``eval``)."""
        return Scenario(
            name=self.name, task=self.task, plant=self.plant,
            obstacle_centre=self.obstacle_centre, payload=self.payload,
            mismatch=self.mismatch, tool_length=self.tool_length,
            obstacle_radius=self.obstacle_radius,
            group="nominal" if self.tier == "nominal" else "eval",
            description=self.description, obstacle_path=self.obstacle_path,
            trajectory=self.trajectory,
        )

    def env_kwargs(self, controller: str) -> dict[str, Any]:
        """``gym.make`` kwargs of the scenario (its trajectory, if it has one, as the
        Trajectory the env takes: :func:`leaderboard.cells.env_ready`)."""
        kw = env_ready(self.to_scenario().env_kwargs(controller))  # moving_obstacle with a path
        if self.obstacle_path is not None:  # the path as a one-entry pool: every episode
            kw["moving_obstacle"] = True
            kw["scenario_pool"] = [{"obstacle_path": dict(self.obstacle_path)}]
        return kw

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["obstacle_centre"] = list(self.obstacle_centre)
        return {k: v for k, v in d.items() if v is not None or k == "payload"}


_FIELDS = tuple(TierScenario.__dataclass_fields__)


def _scenario_from_dict(data: Any, index: int, plans: dict[str, Any] | None) -> TierScenario:
    """Validate one entry; ValueError('scenario NAME: field F: ...') on any problem."""
    if not isinstance(data, dict):
        raise ValueError(f"scenarios[{index}]: must be a JSON object, got {data!r:.60}")
    name = data.get("name", f"scenarios[{index}]")
    where = f"scenario {name!r}"
    unknown = sorted(set(data) - set(_FIELDS))
    if unknown:
        raise ValueError(f"{where}: unknown fields {unknown} (allowed: {list(_FIELDS)})")
    tier = data.get("tier")
    if not isinstance(tier, str) or tier not in TIERS:
        raise ValueError(f"{where}: field 'tier' must be one of {list(TIERS)}, got {tier!r}")
    # the path and the trajectory are checked below (_check_geometry: its messages name the
    # tier file's field)
    common = {
        k: v for k, v in data.items()
        if k in Scenario.__dataclass_fields__ and k not in ("obstacle_path", "trajectory")
    }
    common["group"] = "nominal" if tier == "nominal" else "eval"
    try:
        base = Scenario.from_dict(common)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}".replace(f"{where}: {where}", where)) from None
    for key in ("trajectory", "obstacle_path", "blocking", "proof"):
        val = data.get(key)
        if val is not None and not isinstance(val, dict):
            raise ValueError(f"{where}: field {key!r} must be a JSON object or absent, got {val!r:.60}")
    scen = TierScenario(
        name=base.name, tier=tier, task=base.task, plant=base.plant,
        obstacle_centre=base.obstacle_centre, payload=base.payload, mismatch=base.mismatch,
        tool_length=base.tool_length, obstacle_radius=base.obstacle_radius,
        description=base.description, trajectory=data.get("trajectory"),
        obstacle_path=data.get("obstacle_path"), blocking=data.get("blocking"),
        proof=data.get("proof"),
    )
    _check_geometry(scen, where)
    _check_tier_fields(scen, where, plans)
    return scen


@lru_cache(maxsize=256)
def _reachability_problem(traj: Trajectory, tool_length: float, payload: float) -> str | None:
    """None if ``check_reachable`` passes (IK branch of the trajectory, static load
    ``payload`` N), else its message. Cached: a tool path's near and blocking scenarios
    share it (a check is ~0.2 s; a Trajectory hashes by its content)."""
    from puma_gym.task.trajectory import check_reachable

    try:
        check_reachable(traj, tool_length, payload=payload)
    except ValueError as exc:
        return str(exc)
    return None


def _check_geometry(scen: TierScenario, where: str) -> None:
    """Trajectory reachable on its branch; obstacle (at t = 0) clear of the base, the floor
    and links 2-3 at the start configuration; the obstacle path valid."""
    from puma_gym.envs.puma560_avoid import obstacle_placement_problem, start_configuration
    from puma_gym.task.obstacle import MovingObstacle
    from puma_gym.task.trajectory import thesis_trajectory, trajectory_from_dict

    if scen.trajectory is None:
        traj = thesis_trajectory()
    else:
        try:
            traj = trajectory_from_dict(scen.trajectory)
        except (TypeError, ValueError, KeyError) as exc:
            raise ValueError(f"{where}: field 'trajectory' is malformed: {exc}") from None
        problem = _reachability_problem(
            traj, scen.tool_length, scen.payload or TRAJECTORY_CHECK_PAYLOAD
        )
        if problem is not None:
            raise ValueError(f"{where}: field 'trajectory' is unreachable: {problem}")
    try:
        q0 = start_configuration(traj, scen.tool_length)
    except ValueError as exc:
        raise ValueError(f"{where}: field 'trajectory': its start is unreachable: {exc}") from None
    centre = np.asarray(scen.obstacle_centre)
    field_name = "obstacle_centre"
    if scen.obstacle_path is not None:
        try:
            path = MovingObstacle.from_dict(scen.obstacle_path)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: field 'obstacle_path' is malformed: {exc}") from None
        if not np.allclose(path.position(0.0), centre, atol=1e-9) or not math.isclose(
            path.radius, scen.obstacle_radius
        ):
            raise ValueError(
                f"{where}: field 'obstacle_path' must start at obstacle_centre "
                f"{list(scen.obstacle_centre)} with obstacle_radius {scen.obstacle_radius}"
            )
        from puma_gym.envs.scenario import path_placement_problem

        problem = path_placement_problem(path, traj.duration, q0, scen.tool_length)
        if problem is not None:
            raise ValueError(f"{where}: field 'obstacle_path': the obstacle {problem}")
        field_name = "obstacle_path"
    problem = obstacle_placement_problem(centre, scen.obstacle_radius, q0, scen.tool_length)
    if problem is not None:
        raise ValueError(f"{where}: field {field_name!r}: the obstacle at t = 0 {problem}")


def _canonical(doc: Any) -> str:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"))


def _check_tier_fields(scen: TierScenario, where: str, plans: dict[str, Any] | None) -> None:
    if scen.tier == "random_trajectory" and scen.trajectory is None:
        raise ValueError(f"{where}: tier 'random_trajectory' needs the field 'trajectory'")
    if scen.tier == "moving_obstacle" and scen.obstacle_path is None:
        raise ValueError(f"{where}: tier 'moving_obstacle' needs the field 'obstacle_path'")
    if scen.tier == "nominal" and (scen.payload is not None or scen.mismatch or scen.trajectory):
        raise ValueError(f"{where}: field 'tier' 'nominal' is the thesis scenario: payload "
                         "null, mismatch 0, no trajectory")
    if scen.tier == "moving_blocking":
        _check_moving_blocking(scen, where, plans)
        return
    if scen.tier not in BLOCKING_TIERS:
        for key in ("blocking", "proof"):
            if getattr(scen, key) is not None:
                raise ValueError(
                    f"{where}: field {key!r} belongs to the blocking tier only (and the "
                    "blocking scenarios of random_trajectory)"
                )
        return
    if scen.tier == "random_trajectory" and scen.blocking is None:
        if scen.proof is not None:  # a near placement on a random tool path
            raise ValueError(f"{where}: field 'proof' needs the field 'blocking' (a placement)")
        return
    if scen.blocking is None:
        raise ValueError(f"{where}: tier 'blocking' needs the field 'blocking' (its placement)")
    pen = scen.blocking.get("nominal_min_clearance_m")
    if isinstance(pen, bool) or not isinstance(pen, (int, float)) or not pen < 0.0:
        raise ValueError(
            f"{where}: field 'blocking': nominal_min_clearance_m must be a negative number "
            f"(m; the base run collides), got {pen!r}"
        )
    if scen.task in REDUNDANT_TASKS:
        if scen.proof is None:
            raise ValueError(
                f"{where}: field 'proof' is required for a blocking scenario of the redundant "
                f"task {scen.task!r} (the planned self-motion that solves it)"
            )
        _check_proof(scen, where, plans)


def _check_moving_blocking(scen: TierScenario, where: str, plans: dict[str, Any] | None) -> None:
    """A ``moving_blocking`` scenario: a redundant task, a moving sphere (``obstacle_path``)
    and its proof (a plan planned against that path); no ``blocking`` field (the crossing
    is the path) and no trajectory (the thesis tool path, the moving tier's)."""
    if scen.task not in REDUNDANT_TASKS:
        raise ValueError(f"{where}: field 'task': tier 'moving_blocking' is for the redundant "
                         f"tasks {list(REDUNDANT_TASKS)} only, got {scen.task!r}")
    if scen.obstacle_path is None:
        raise ValueError(f"{where}: tier 'moving_blocking' needs the field 'obstacle_path'")
    if scen.blocking is not None:
        raise ValueError(f"{where}: field 'blocking' does not belong to tier 'moving_blocking' "
                         "(its crossing is its obstacle_path)")
    if scen.trajectory is not None:
        raise ValueError(f"{where}: field 'trajectory': tier 'moving_blocking' runs on the "
                         "thesis tool path (no trajectory)")
    if scen.proof is None:
        raise ValueError(f"{where}: field 'proof' is required for tier 'moving_blocking' (the "
                         "planned self-motion that clears the moving sphere)")
    _check_proof(scen, where, plans)


_PROOF_KEYS = ("plan", "planned_min_clearance_m", "verified_min_clearance_m",
               "verified_max_position_error_m", "verified_max_torque_ratio")


def _check_proof(scen: TierScenario, where: str, plans: dict[str, Any] | None) -> None:
    """The scenario's proof names a plan of the plan file for its task, its obstacle centre
    (a moving path's start), its trajectory and its obstacle path (both absent when the
    scenario has none)."""
    assert scen.proof is not None
    plan = scen.proof.get("plan")
    if scen.tier == "moving_blocking":  # the new tier's proofs are written complete
        missing = [k for k in _PROOF_KEYS if k not in scen.proof]
        if missing:
            raise ValueError(f"{where}: field 'proof' lacks {missing}")
    if plans is None:
        return
    if not isinstance(plan, str) or plan not in plans:
        raise ValueError(f"{where}: field 'proof': plan {plan!r} is not in the plan file")
    rec = plans[plan]
    if rec.get("task") != scen.task or not np.allclose(
        rec.get("obstacle_centre", [np.nan] * 3), scen.obstacle_centre, atol=1e-9
    ):
        raise ValueError(
            f"{where}: field 'proof': plan {plan!r} is for another task or obstacle"
        )
    if _canonical(rec.get("trajectory")) != _canonical(scen.trajectory):
        raise ValueError(
            f"{where}: field 'proof': plan {plan!r} was planned on another trajectory "
            "(the plan's 'trajectory' must be the scenario's, absent for the thesis's)"
        )
    if _canonical(rec.get("obstacle_path")) != _canonical(scen.obstacle_path):
        raise ValueError(
            f"{where}: field 'proof': plan {plan!r} was planned against another obstacle "
            "path (the plan's 'obstacle_path' must be the scenario's, absent for a fixed sphere)"
        )


# --------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TierSet:
    """A loaded, verified version-2 scenario set."""

    scenarios: tuple[TierScenario, ...]
    sha256: str
    path: str
    plan_file: str | None

    def tier(self, name: str) -> list[TierScenario]:
        return [s for s in self.scenarios if s.tier == name]

    def by_name(self, name: str) -> TierScenario:
        for s in self.scenarios:
            if s.name == name:
                return s
        raise KeyError(name)


def _read_json(p: Path, what: str) -> Any:
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise TierFileError(f"{what} {p} not found") from None
    except OSError as exc:
        raise TierFileError(f"{what} {p} cannot be read: {exc}") from None
    if size > MAX_FILE_BYTES:
        raise TierFileError(f"{what} {p} has {size} bytes, more than the {MAX_FILE_BYTES} allowed")
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
        return json.loads(raw.decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TierFileError(f"{what} {p} is not valid JSON: {exc}") from None


def load_tier_set(path: str | Path | None = None, check_plans: bool = True) -> TierSet:
    """Load and verify a version-2 scenario file (default: ``leaderboard/scenarios_v2.json``).

    Checks: size bound, format, the embedded content hash, and every scenario (tier and its
    fields, trajectory reachable, obstacle clear of the arm at the start, blocking proofs
    present in the plan file the document names, whose hash must match). Raises
    :class:`TierFileError` naming the file, the scenario and the field.
    """
    p = Path(path) if path is not None else DEFAULT_OUT
    doc = _read_json(p, "scenario file")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise TierFileError(f"scenario file {p} is not a {FORMAT} document")
    actual = content_hash(doc)
    if doc.get("sha256") != actual:
        raise TierFileError(
            f"scenario file {p}: its content hash {actual} does not match the hash it records "
            f"({doc.get('sha256')}); regenerate it with `python -m leaderboard.tiers`"
        )
    plans = None
    plan_path = None
    ref = doc.get("plan_file")
    if check_plans and ref is not None:
        if not isinstance(ref, dict) or not isinstance(ref.get("path"), str):
            raise TierFileError(f"scenario file {p}: field 'plan_file' must be {{path, sha256}}")
        plan_path = (p.parent / ref["path"]).resolve()
        pdoc = _read_json(plan_path, "plan file")
        if not isinstance(pdoc, dict) or content_hash(pdoc) != ref.get("sha256"):
            raise TierFileError(
                f"scenario file {p}: field 'plan_file': {plan_path} does not have the recorded "
                f"sha256 {ref.get('sha256')}"
            )
        plans = pdoc.get("plans", {})
    entries = doc.get("scenarios")
    if not isinstance(entries, list) or not entries:
        raise TierFileError(f"scenario file {p}: 'scenarios' must be a non-empty list")
    out = []
    for i, entry in enumerate(entries):
        try:
            out.append(_scenario_from_dict(entry, i, plans))
        except ValueError as exc:
            raise TierFileError(f"scenario file {p}: {exc}") from None
    names = [s.name for s in out]
    dup = sorted(n for n, c in Counter(names).items() if c > 1)
    if dup:
        raise TierFileError(f"scenario file {p}: duplicate scenario names {dup}")
    return TierSet(tuple(out), actual, str(p), None if plan_path is None else str(plan_path))


# --------------------------------------------------------------------------------------
# Generation
# --------------------------------------------------------------------------------------


def _run_geometry(
    task: str, tool_length: float, trajectory: Trajectory | None = None
) -> dict[str, np.ndarray]:
    """Nominal run (base controller, zero self-motion; along ``trajectory``, None: the
    thesis's) and its link / tool points (m, base frame) at the env-step instants."""
    nom = planner.nominal_run(task, tool_length, trajectory)
    o2, o3, o4 = link_points(np.asarray(nom.q_d))
    return {"q": np.asarray(nom.q_d), "t": np.asarray(nom.t), "o2": o2, "o3": o3, "o4": o4,
            "tool": np.asarray(nom.tool[:, :3, 3])}


def _thesis_distance_min(run: dict[str, np.ndarray], centre: np.ndarray) -> float:
    d2 = segment_distances(run["o2"], run["o3"], np.broadcast_to(centre, run["o2"].shape))
    d3 = segment_distances(run["o3"], run["o4"], np.broadcast_to(centre, run["o3"].shape))
    return float(min(d2.min(), d3.min()))


def _offset_candidate(rng: np.random.Generator, half: list[float]) -> tuple[float, ...]:
    centre = np.asarray(params.OBSTACLE_CENTRE) + rng.uniform(-np.asarray(half), np.asarray(half))
    return tuple(round(float(v), 3) for v in centre)


def _near_problem(run: dict[str, np.ndarray], centre: tuple[float, ...], radius: float) -> str | None:
    c = np.asarray(centre)
    clear = float(planner.link_clearances(run["q"], c, radius).min())
    if clear < NEAR_MIN_CLEARANCE:
        return f"clearance {clear:.3f} m < {NEAR_MIN_CLEARANCE} m on the nominal run"
    dmin = _thesis_distance_min(run, c)
    if dmin >= INFLUENCE_DISTANCE:
        return f"outside the influence zone (min D {dmin:.3f} m >= D0 {INFLUENCE_DISTANCE} m)"
    return None


def _blocking_candidate(
    rng: np.random.Generator, run: dict[str, np.ndarray], cfg: dict[str, Any], tool_length: float
) -> tuple[dict[str, Any] | None, str | None]:
    """Draw one blocking placement: a time t_s, a link (2 or 3), a point at fraction lam of
    the link's axis segment at t_s, a direction perpendicular to the link, and a
    penetration p; the sphere centre is put at (capsule radius + sphere radius - p) from the
    point along that direction. Returns (placement, None) or (None, why it was rejected)."""
    from puma_gym.envs.puma560_avoid import obstacle_placement_problem

    radius = float(cfg["radius_m"])
    t_s = float(rng.uniform(*cfg["time_s"]))
    link = int(rng.choice(cfg["links"]))
    lam = float(rng.uniform(*cfg["link_fraction"]))
    pen = float(rng.uniform(*cfg["penetration_m"]))
    u = rng.standard_normal(3)
    k = int(round(t_s / planner.STEP_DT))
    a, b = (run["o2"][k], run["o3"][k]) if link == 2 else (run["o3"][k], run["o4"][k])
    axis = (b - a) / np.linalg.norm(b - a)
    u = u - (u @ axis) * axis
    u /= np.linalg.norm(u)
    dist = params.LINK_CAPSULE_RADIUS[link] + radius - pen
    centre = tuple(round(float(v), 4) for v in a + lam * (b - a) + dist * u)
    c = np.asarray(centre)
    problem = obstacle_placement_problem(c, radius, run["q"][0], tool_length)
    if problem is not None:
        return None, "base/floor" if "base" in problem or "floor" in problem else "start"
    start = float(planner.link_clearances(run["q"][:1], c, radius).min())
    if start < cfg["start_clearance_min_m"]:
        return None, "start"
    tool_gap = float(np.linalg.norm(run["tool"] - c, axis=1).min()) - radius
    if tool_gap < cfg["tool_path_margin_m"]:
        return None, "tool path"
    clear = float(planner.link_clearances(run["q"], c, radius).min())
    if clear < -float(cfg["penetration_m"][1]):
        return None, "deeper"
    return {
        "link": link, "time_s": round(t_s, 2), "link_fraction": round(lam, 3),
        "penetration_m": round(pen, 4), "nominal_min_clearance_m": round(clear, 4),
        "radius": radius, "centre": centre,
    }, None


_DROP_REASONS = {
    "base/floor": "the sphere reaches into the robot base or below the floor",
    "start": "the sphere is within 3 cm of links 2-3 at t = 0 (start_clearance_min_m)",
    "tool path": "the sphere comes within 3 cm of the tool path (it would enclose the task)",
    "deeper": "the sphere penetrates deeper than 3 cm elsewhere on the nominal run",
    "no plan": "the planner found no self-motion (kinematic clearance >= target, speed, "
    "acceleration and wrist limits)",
    "verification": "the planned self-motion failed the dynamic closed-loop verification",
    "no collision": "the base controller without avoidance did not collide in the env",
}


class _ZeroSelfMotion:
    """The zero self-motion input (the base controller alone), as a ``predict`` policy."""

    def predict(self, obs: Any, **_: Any) -> tuple[np.ndarray, None]:
        return np.zeros(6, np.float32), None


def _zero_action_run(kw: dict[str, Any]) -> tuple[str | None, float]:
    """(termination, min clearance m) of the base controller with a zero self-motion input."""
    v = planner.verify_plan(kw, _ZeroSelfMotion())
    return v.termination, v.min_clearance


def _collides(scen: TierScenario) -> bool:
    """Whether the base controller without avoidance collides on ``scen`` (env run)."""
    term, _ = _zero_action_run(_self_motion_kwargs(scen))
    return term == "collision"


def _self_motion_kwargs(scen: TierScenario) -> dict[str, Any]:
    kw = scen.env_kwargs(planner.BASE_CONTROLLER)
    kw.update(action_mode="self_motion", base_controller=planner.BASE_CONTROLLER)
    kw.update(planner.PLAN_INTERFACE)
    return kw


def _blocking_scenario(
    name: str, tier: str, task: str, placement: dict[str, Any], radius: float,
    trajectory: dict[str, Any] | None = None,
) -> TierScenario:
    """The candidate scenario of a blocking placement (:func:`_blocking_candidate`; its
    ``centre`` and ``radius`` become the obstacle's, the rest the ``blocking`` field), on
    the thesis trajectory or ``trajectory`` (an embedded document)."""
    placement = dict(placement)
    centre = placement.pop("centre")
    placement.pop("radius")
    return TierScenario(
        name=name, tier=tier, task=task, obstacle_centre=centre, obstacle_radius=radius,
        blocking=placement, trajectory=trajectory,
        description=f"{task} task, obstacle on link {placement['link']}'s path at "
        f"t = {placement['time_s']} s, {100 * placement['penetration_m']:.1f} cm deep"
        + (", random tool path" if trajectory is not None else ""),
    )


def _judge_blocking(
    cand: TierScenario, rng: np.random.Generator, cfg: dict[str, Any], say: Any,
    label: str = "",
) -> tuple[TierScenario | None, dict[str, Any] | None, str | None]:
    """The env's and the planner's judgement of a blocking candidate: (the scenario, with
    its ``proof`` on a redundant task; the plan record or None; None) or (None, None, the
    drop reason, a key of :data:`_DROP_REASONS`). The base controller without avoidance
    must collide (env run); on a redundant task the planner (its seed drawn from ``rng``
    first, the order the blocking tier's draws have always had) must find a self-motion on
    the scenario's trajectory that passes the dynamic verification. The plan record embeds
    the trajectory document when the scenario has one (the replay rebuilds its nominal
    run from it)."""

    task = cand.task
    if task not in REDUNDANT_TASKS:
        if not _collides(cand):
            return None, None, "no collision"
        return cand, None, None
    from puma_gym.task.trajectory import trajectory_from_dict

    traj = None if cand.trajectory is None else trajectory_from_dict(cand.trajectory)
    centre, radius, tool = cand.obstacle_centre, cand.obstacle_radius, cand.tool_length
    res = planner.plan_self_motion(
        task, centre, radius, tool, seed=int(rng.integers(2**31)),
        max_evaluations=int(cfg["planner_evaluations"]), trajectory=traj,
    )
    if not res.found:
        say(f"  {label}: no plan (best {res.min_clearance:.4f} m)")
        return None, None, "no plan"
    if not _collides(cand):
        return None, None, "no collision"
    extra = {} if cand.trajectory is None else {"trajectory": cand.trajectory}
    rec = plan_record(task, centre, radius, tool, res, **extra)
    ver = verify_record(cand, rec)
    if not ver.ok:
        say(f"  {label}: verification failed {ver.to_dict()}")
        return None, None, "verification"
    rec["verification"] = ver.to_dict()
    return _with_proof(cand, rec), rec, None


def plan_record(
    task: str, centre: Any, radius: float, tool: float, res: Any, **extra: Any
) -> dict[str, Any]:
    """The plan file's record of the planner result ``res`` for an obstacle (centre m,
    radius m) on ``task`` with tool length ``tool`` (m); ``extra``: the trajectory or the
    obstacle path the plan was made on (the replay rebuilds its nominal run from them)."""
    return {
        "task": task, "obstacle_centre": list(centre), "obstacle_radius": radius,
        "tool_length": tool, "coef": np.round(res.coef, 6).tolist(),
        "planned_min_clearance_m": round(res.min_clearance, 5),
        "planned_max_speed_rad_s": round(res.max_speed, 4),
        "evaluations": res.evaluations, **extra,
    }


def verify_record(scen: TierScenario, rec: dict[str, Any]) -> Any:
    """:func:`planner.verify_plan` of the plan ``rec`` replayed on ``scen`` (through a
    one-plan file, as the shipped reference reads it)."""
    from leaderboard.planned import PlannedSelfMotionPolicy, plans_document

    with tempfile.TemporaryDirectory() as tmp:
        one = Path(tmp) / "plan.json"
        one.write_text(json.dumps(plans_document({scen.name: rec})))
        return planner.verify_plan(_self_motion_kwargs(scen), PlannedSelfMotionPolicy(one))


def _with_proof(scen: TierScenario, rec: dict[str, Any]) -> TierScenario:
    """``scen`` with its ``proof`` field from the verified plan record ``rec``."""
    return TierScenario(**{**asdict(scen), "proof": {
        "plan": scen.name, "planned_min_clearance_m": rec["planned_min_clearance_m"],
        "verified_min_clearance_m": rec["verification"]["min_clearance_m"],
        "verified_max_position_error_m": rec["verification"]["max_position_error_m"],
        "verified_max_torque_ratio": rec["verification"]["max_torque_ratio"],
    }})


def _moving_candidate(
    rng: np.random.Generator, run: dict[str, np.ndarray], cfg: dict[str, Any],
    tool_length: float, duration: float,
) -> tuple[dict[str, Any] | None, str | None]:
    """Draw one moving-obstacle path: a crossing time t_c, a point at fraction lam of link
    3's axis at t_c on the nominal run, a direction u perpendicular to the link; the point
    P at (capsule radius + sphere radius - p) from the axis along u is where the sphere's
    centre is at t_c. It moves on a minimum-jerk line through P along w = +-(axis x u)
    (sideways past the link), ``travel`` m long, centred on t_c, its duration set by the
    drawn peak speed (1.875 travel / duration). Returns (path dict, None) or (None, why it
    was rejected): placement (base, floor, workspace at any t), start (within
    ``start_clearance_min_m`` of links 2-3 at t = 0), tool path (the sphere within
    ``tool_path_margin_m`` of the desired tool point at the same time), no kinematic
    collision (the nominal run keeps every capsule clear of the moving sphere)."""
    from puma_gym.envs.scenario import path_placement_problem
    from puma_gym.task.obstacle import MovingObstacle

    radius = float(cfg["radius_m"])
    t_c = float(rng.uniform(*cfg["crossing_time_s"]))
    lam = float(rng.uniform(*cfg["link_fraction"]))
    pen = float(rng.uniform(*cfg["penetration_m"]))
    travel = float(rng.uniform(*cfg["travel_m"]))
    vmax = float(rng.uniform(*cfg["peak_speed_m_s"]))
    u = rng.standard_normal(3)
    sign = 1.0 if rng.uniform() < 0.5 else -1.0
    k = int(round(t_c / planner.STEP_DT))
    a, b = run["o3"][k], run["o4"][k]
    axis = (b - a) / np.linalg.norm(b - a)
    u = u - (u @ axis) * axis
    u /= np.linalg.norm(u)
    w = sign * np.cross(axis, u)
    p = a + lam * (b - a) + (params.LINK_CAPSULE_RADIUS[3] + radius - pen) * u
    h = 1.875 * travel / vmax
    spec = {
        "kind": "linear",
        "start": [round(float(v), 4) for v in p - 0.5 * travel * w],
        "end": [round(float(v), 4) for v in p + 0.5 * travel * w],
        "t0": round(t_c - 0.5 * h, 3), "t1": round(t_c + 0.5 * h, 3), "radius": radius,
    }
    try:
        path = MovingObstacle.from_dict(spec)
    except ValueError:
        return None, "speed"
    problem = path_placement_problem(path, duration, run["q"][0], tool_length)
    if problem is not None:
        return None, "start" if "intersect" in problem else "placement"
    centres = np.array([path.position(float(t)) for t in run["t"]])
    if float(planner.link_clearances(run["q"][:1], centres[:1], radius).min()) < float(
        cfg["start_clearance_min_m"]
    ):
        return None, "start"
    tool_gap = float(np.linalg.norm(run["tool"] - centres, axis=1).min()) - radius
    if tool_gap < cfg["tool_path_margin_m"]:
        return None, "tool path"
    clear = float(planner.link_clearances(run["q"], centres, radius).min())
    if clear >= 0.0:
        return None, "no kinematic collision"
    return {"path": spec, "t_c": round(t_c, 2), "nominal_min_clearance_m": round(clear, 4),
            "peak_speed_m_s": round(path.max_speed, 3)}, None


_MOVING_DROP_REASONS = {
    "speed": "the rounded path exceeds the 0.3 m/s peak speed",
    "placement": "the moving sphere reaches into the base, below the floor or out of the "
    "workspace at some t",
    "start": "the sphere is within 3 cm of links 2-3 at t = 0 (start_clearance_min_m)",
    "tool path": "the sphere comes within 3 cm of the desired tool point at the same time",
    "no kinematic collision": "the nominal run keeps every capsule clear of the moving sphere",
    "no collision": "the base controller without avoidance did not collide in the env",
}


def _moving_description(task: str, cand: dict[str, Any]) -> str:
    """The description of a moving-obstacle scenario drawn by :func:`_moving_candidate`."""
    return (
        f"{task} task, the sphere crosses link 3's path at t = {cand['t_c']} s, peak speed "
        f"{cand['peak_speed_m_s']} m/s, nominal-run clearance "
        f"{100 * cand['nominal_min_clearance_m']:.1f} cm"
    )


def _base_collides(scen: TierScenario, plant: str) -> bool:
    """Whether the base controller without avoidance (zero self-motion) collides in the env
    on ``scen`` (plant ``plant``): the moving tiers' acceptance test."""
    kw = _self_motion_kwargs(scen)
    kw["plant"] = plant
    term, _ = _zero_action_run(kw)
    return term == "collision"


def moving_tier(
    seed: int, tasks: tuple[str, ...], n: int, log: Any = None,
    runs: dict[str, dict[str, np.ndarray]] | None = None,
) -> tuple[list[TierScenario], dict[str, Any]]:
    """The ``moving_obstacle`` tier for the tasks of ``GENERATOR["moving_obstacle"]["tasks"]``
    among ``tasks``, ``n`` per task: (scenarios, report part). Its own generator,
    ``np.random.default_rng([seed, 5])`` (5: the tier's index in :data:`TIERS`), so the
    other tiers' draws do not depend on it."""
    from puma_gym.task.trajectory import thesis_trajectory

    cfg = GENERATOR["moving_obstacle"]
    rng = np.random.default_rng([int(seed), TIERS.index("moving_obstacle")])
    say = log or (lambda *_: None)
    duration = thesis_trajectory().duration
    tool = params.DEFAULT_TOOL_LENGTH
    out: list[TierScenario] = []
    report: dict[str, Any] = {"counts": {}, "dropped": {}, "draws": {}, "runs": {}}
    for task in (t for t in cfg["tasks"] if t in tasks):
        run = (runs or {}).get(task) or _run_geometry(task, tool)
        got, draws, n_runs = 0, 0, 0
        drops: Counter[str] = Counter()
        while got < n and draws < cfg["max_draws_per_task"] and n_runs < cfg["max_runs_per_task"]:
            draws += 1
            cand, why = _moving_candidate(rng, run, cfg, tool, duration)
            if cand is None:
                drops[str(why)] += 1
                continue
            spec = cand["path"]
            from puma_gym.task.obstacle import MovingObstacle

            start = MovingObstacle.from_dict(spec).position(0.0)
            name = f"moving_obstacle-{task}-{got + 1:02d}"
            scen = TierScenario(
                name=name, tier="moving_obstacle", task=task,
                obstacle_centre=tuple(float(v) for v in start),  # type: ignore[arg-type]
                obstacle_radius=float(spec["radius"]), obstacle_path=spec,
                description=_moving_description(task, cand),
            )
            n_runs += 1
            if not _base_collides(scen, cfg["plant"]):
                drops["no collision"] += 1
                continue
            got += 1
            out.append(scen)
            say(f"  {name}: accepted ({draws} draws, {n_runs} env runs)")
        report["counts"][f"moving_obstacle/{task}"] = got
        report["dropped"].update(
            {f"moving_obstacle/{task}: {k}": v for k, v in sorted(drops.items())}
        )
        report["draws"][f"moving_obstacle/{task}"] = draws
        report["runs"][f"moving_obstacle/{task}"] = n_runs
    report["drop_reasons"] = {f"moving_obstacle: {k}": v for k, v in _MOVING_DROP_REASONS.items()}
    return out, report


_MOVING_BLOCKING_DROP_REASONS = {
    **{k: v for k, v in _MOVING_DROP_REASONS.items() if k != "no collision"},
    "pool centre": "the start centre is within MIN_DISTANCE_TO_EVAL of a training-pool "
    "entry's (leaderboard.held_out)",
    "pool path": "the path is within MIN_PATH_DISTANCE_TO_EVAL of a training-pool moving "
    "path (leaderboard.held_out.path_distance)",
    "no plan": "the planner found no self-motion clearing the moving sphere (target "
    "clearance, speed, acceleration and wrist limits)",
    "no collision": "the base controller without avoidance did not collide in the env",
    "verification": "the planned self-motion failed the dynamic closed-loop verification",
}


def _stream_key(seed: int, tier: str, draw: int | None) -> list[int]:
    """The generator key of a tier's own draw: ``[seed, TIERS.index(tier)]`` (the shipped
    set's), with a fresh verdict draw's number appended (:mod:`leaderboard.verdict_set`)."""
    key = [int(seed), TIERS.index(tier)]
    return key if draw is None else [*key, int(draw)]


def moving_blocking_tier(
    seed: int, tasks: tuple[str, ...], n: int, log: Any = None,
    runs: dict[str, dict[str, np.ndarray]] | None = None,
    hold_out: Any = None, draw: int | None = None, budget_scale: int = 1,
) -> tuple[list[TierScenario], dict[str, dict[str, Any]], dict[str, Any]]:
    """The ``moving_blocking`` tier for the tasks of ``GENERATOR["moving_blocking"]["tasks"]``
    among ``tasks``, ``n`` per task: (scenarios, plan records by name, report part).

    A candidate is the moving tier's path draw (:func:`_moving_candidate`, the
    ``moving_obstacle`` parameters with this tier's overrides: crossing depth in the
    blocking tier's [1, 3] cm); it is kept when, in this order, (d) it is held out from the
    agents' training pool (``hold_out``: a :class:`leaderboard.held_out.PoolHoldOut`,
    default the config's ``pool_file``), (b) the planner finds a self-motion against the
    sphere's centre at every nominal instant (:func:`planner.path_centres`; its seed drawn
    from the tier's generator for every candidate that gets this far), (a) the base
    controller without avoidance collides in the env (the moving tier's plant) and (c) the
    plan passes :func:`planner.verify_plan` in the scenario's env. Its own generator,
    ``np.random.default_rng([seed, 6])`` (6: the tier's index in :data:`TIERS`);
    ``draw`` (a fresh verdict draw, :mod:`leaderboard.verdict_set`) appends itself to that
    key: ``default_rng([seed, 6, draw])``, a stream independent of the shipped tier's, and
    may scale the draw, planner and env-run caps by ``budget_scale`` (a larger tier)."""
    from leaderboard.held_out import PoolHoldOut
    from puma_gym.task.obstacle import MovingObstacle
    from puma_gym.task.trajectory import thesis_trajectory

    own = GENERATOR["moving_blocking"]
    cfg = {**GENERATOR["moving_obstacle"], **own}
    if budget_scale != 1:
        for cap in ("max_draws_per_task", "max_plans_per_task", "max_runs_per_task"):
            cfg[cap] = int(own[cap]) * int(budget_scale)
    if hold_out is None:
        hold_out = PoolHoldOut(Path(__file__).resolve().parents[1] / own["pool_file"])
    rng = np.random.default_rng(_stream_key(seed, "moving_blocking", draw))
    say = log or (lambda *_: None)
    duration = thesis_trajectory().duration
    tool = params.DEFAULT_TOOL_LENGTH
    out: list[TierScenario] = []
    plans: dict[str, dict[str, Any]] = {}
    report: dict[str, Any] = {"counts": {}, "dropped": {}, "draws": {}, "plans": {}, "runs": {},
                              "seconds": {}}
    for task in (t for t in cfg["tasks"] if t in tasks):
        t0 = time.perf_counter()
        run = (runs or {}).get(task) or _run_geometry(task, tool)
        nominal = planner.nominal_run(task, tool)
        got = draws = n_plans = n_runs = 0
        drops: Counter[str] = Counter()
        while (got < n and draws < cfg["max_draws_per_task"]
               and n_plans < cfg["max_plans_per_task"] and n_runs < cfg["max_runs_per_task"]):
            draws += 1
            cand, why = _moving_candidate(rng, run, cfg, tool, duration)
            if cand is None:
                drops[str(why)] += 1
                continue
            spec = cand["path"]
            path = MovingObstacle.from_dict(spec)
            start = tuple(float(v) for v in path.position(0.0))
            why = hold_out.problem(task, start, spec)
            if why is not None:
                drops[str(why)] += 1
                continue
            n_plans += 1
            radius = float(spec["radius"])
            res = planner.plan_self_motion(
                task, planner.path_centres(path, nominal), radius, tool,
                seed=int(rng.integers(2**31)), max_evaluations=int(cfg["planner_evaluations"]),
            )
            if not res.found:
                drops["no plan"] += 1
                continue
            name = f"moving_blocking-{task}-{got + 1:02d}"
            scen = TierScenario(
                name=name, tier="moving_blocking", task=task,
                obstacle_centre=start, obstacle_radius=radius,  # type: ignore[arg-type]
                obstacle_path=spec,
                description=_moving_description(task, cand) + "; a planned self-motion clears it",
            )
            n_runs += 1
            if not _base_collides(scen, cfg["plant"]):
                drops["no collision"] += 1
                continue
            rec = plan_record(task, start, radius, tool, res, obstacle_path=dict(spec))
            ver = verify_record(scen, rec)
            if not ver.ok:
                drops["verification"] += 1
                say(f"  {task} candidate {n_plans}: verification failed {ver.to_dict()}")
                continue
            rec["verification"] = ver.to_dict()
            got += 1
            plans[name] = rec
            out.append(_with_proof(scen, rec))
            say(f"  {name}: accepted ({draws} draws, {n_plans} plans, {n_runs} env runs)")
        key = f"moving_blocking/{task}"
        report["counts"][key] = got
        report["dropped"].update({f"{key}: {k}": v for k, v in sorted(drops.items())})
        report["draws"][key] = draws
        report["plans"][key] = n_plans
        report["runs"][key] = n_runs
        report["seconds"][key] = round(time.perf_counter() - t0, 1)
    report["drop_reasons"] = {
        f"moving_blocking: {k}": v for k, v in _MOVING_BLOCKING_DROP_REASONS.items()
    }
    return out, plans, report


def random_trajectory_tier(
    seed: int, tasks: tuple[str, ...], n_paths: int, log: Any = None,
) -> tuple[list[Any], dict[str, dict[str, Any]], dict[str, Any]]:
    """The ``random_trajectory`` tier for the tasks of ``GENERATOR["random_trajectory"]
    ["tasks"]`` among ``tasks``, ``n_paths`` kept paths per task (two scenarios each):
    (scenarios, plan records by scenario name, report part). The procedure (sampler,
    criteria, the near and blocking halves) is stated in :mod:`leaderboard.random_trajectory`
    and docs/SCENARIOS.md; its own generator ``default_rng([seed, 3])`` (3: the tier's
    index in :data:`TIERS`), so no other tier's draws depend on it."""
    cfg = GENERATOR["random_trajectory"]
    bcfg = {**GENERATOR["blocking"], **cfg["blocking"]}
    near_half = GENERATOR["near"]["obstacle_offset_m"]
    rng = np.random.default_rng([int(seed), TIERS.index("random_trajectory")])
    say = log or (lambda *_: None)
    tool = params.DEFAULT_TOOL_LENGTH
    radius = params.OBSTACLE_RADIUS
    out: list[Any] = []
    plans: dict[str, dict[str, Any]] = {}
    report: dict[str, Any] = {"counts": {}, "dropped": {}, "draws": {}, "placements": {},
                              "seconds": {}}
    for task in (t for t in cfg["tasks"] if t in tasks):
        t0 = time.perf_counter()
        kept, drawn, placements = 0, 0, 0
        drops: Counter[str] = Counter()
        while kept < n_paths and drawn < cfg["max_paths_per_task"]:
            drawn += 1
            stem = f"random_trajectory-{task}-{kept + 1:02d}"
            traj = sample_tool_path(rng, cfg, f"{task} draw {drawn}")
            why = path_problem(traj, cfg, tool)
            if why is not None:
                drops[why] += 1
                continue
            doc = traj.to_dict()
            run = _run_geometry(task, tool, traj)
            near = None
            for _ in range(int(cfg["max_near_draws"])):
                centre = _offset_candidate(rng, near_half)
                if _near_problem(run, centre, radius) is None:
                    near = TierScenario(
                        name=f"{stem}-near", tier="random_trajectory", task=task,
                        obstacle_centre=centre, trajectory=doc,  # type: ignore[arg-type]
                        description=f"{task} task, random tool path {kept + 1}, obstacle "
                        f"{list(centre)} m (near: no collision without avoidance)",
                    )
                    break
            if near is None:
                drops["no near"] += 1
                continue
            ver = planner.verify_plan(_self_motion_kwargs(near), _ZeroSelfMotion())
            if not ver.ok:
                drops["base controller"] += 1
                say(f"  {stem}: base controller {ver.to_dict()}")
                continue
            blocking, rec = None, None
            for _ in range(int(cfg["max_placements_per_path"])):
                placement = _first_blocking_placement(rng, run, bcfg, tool, drops)
                if placement is None:
                    continue
                placements += 1
                cand = _blocking_scenario(
                    f"{stem}-blocking", "random_trajectory", task, placement, radius, doc,
                )
                blocking, rec, bwhy = _judge_blocking(
                    cand, rng, bcfg, say, label=f"{stem} placement {placements}"
                )
                if blocking is not None:
                    break
                drops[f"blocking: {bwhy}"] += 1
            if blocking is None:
                drops["no blocking"] += 1
                continue
            kept += 1
            out += [near, blocking]
            if rec is not None:
                plans[blocking.name] = rec
            say(f"  {stem}: accepted ({drawn} paths drawn)")
        report["counts"][f"random_trajectory/{task}"] = 2 * kept
        report["dropped"].update(
            {f"random_trajectory/{task}: {k}": v for k, v in sorted(drops.items())}
        )
        report["draws"][f"random_trajectory/{task}"] = drawn
        report["placements"][f"random_trajectory/{task}"] = placements
        report["seconds"][f"random_trajectory/{task}"] = round(time.perf_counter() - t0, 1)
    report["drop_reasons"] = {f"random_trajectory: {k}": v for k, v in RT_DROP_REASONS.items()}
    return out, plans, report


def blocking_extension(
    seed: int, tasks: tuple[str, ...], have: dict[str, int], log: Any = None,
    runs: dict[str, dict[str, np.ndarray]] | None = None, hold_out: Any = None,
    draw: int | None = None, n_per_task: dict[str, int] | None = None,
    max_placements_per_task: int | None = None,
) -> tuple[list[TierScenario], dict[str, dict[str, Any]], dict[str, Any]]:
    """More ``blocking`` scenarios for the tasks of ``GENERATOR["blocking_extension"]``
    among ``tasks``: each grown from ``have[task]`` (its main draw's count) to the
    extension's count, named on from there (``blocking-position-10``, ...). The blocking
    tier's placement draw (:func:`_blocking_candidate`, ``GENERATOR["blocking"]``) and
    judgement (:func:`_judge_blocking`: the base controller collides, a verified plan), from
    its own generator ``np.random.default_rng([seed, 2])`` (2: the tier's index in
    :data:`TIERS`; the main draw's stream is untouched), and held out from the agents'
    training pool (``hold_out``: a :class:`leaderboard.held_out.PoolHoldOut`, default the
    extension's ``pool_file``), which was drawn before these scenarios existed.
    Returns (scenarios, plan records by name, report part with ``names``: the extension's
    scenarios, which a redraw replaces). A fresh verdict draw (:mod:`leaderboard.verdict_set`)
    passes ``draw`` (the generator becomes ``default_rng([seed, 2, draw])``), its own
    ``n_per_task`` and ``max_placements_per_task`` (default the extension's)."""
    from leaderboard.held_out import PoolHoldOut

    ext = GENERATOR["blocking_extension"]
    counts = dict(ext["n_per_task"] if n_per_task is None else n_per_task)
    cfg = {**GENERATOR["blocking"],
           "max_placements_per_task": int(ext["max_placements_per_task"]
                                          if max_placements_per_task is None
                                          else max_placements_per_task),
           "max_draws_per_task": ext["max_draws_per_task"]}
    if hold_out is None:
        hold_out = PoolHoldOut(Path(__file__).resolve().parents[1] / ext["pool_file"])
    rng = np.random.default_rng(_stream_key(seed, "blocking", draw))
    say = log or (lambda *_: None)
    tool = params.DEFAULT_TOOL_LENGTH
    out: list[TierScenario] = []
    plans: dict[str, dict[str, Any]] = {}
    report: dict[str, Any] = {"counts": {}, "dropped": {}, "draws": {}, "placements": {},
                              "names": {}, "seconds": {}}
    for task in (t for t in counts if t in tasks):
        t0 = time.perf_counter()
        run = (runs or {}).get(task) or _run_geometry(task, tool)
        got = start = int(have.get(task, 0))
        tries = draws = 0
        drops: Counter[str] = Counter()
        names: list[str] = []
        while (got < int(counts[task]) and tries < cfg["max_placements_per_task"]
               and draws < cfg["max_draws_per_task"]):
            draws += 1
            placement, why = _blocking_candidate(rng, run, cfg, tool)
            if placement is None:
                drops[str(why)] += 1
                continue
            why = hold_out.problem(task, placement["centre"], None)
            if why is not None:
                drops[str(why)] += 1
                continue
            tries += 1
            name = f"blocking-{task}-{got + 1:02d}"
            judged, rec, why = _judge_blocking(
                _blocking_scenario(name, "blocking", task, placement, float(cfg["radius_m"])),
                rng, cfg, say, label=f"{task} extension candidate {tries}",
            )
            if judged is None:
                drops[str(why)] += 1
                continue
            if rec is not None:
                plans[name] = rec
            got += 1
            names.append(name)
            out.append(judged)
            say(f"  {name}: accepted (extension: {tries} placements, {draws} draws)")
        key = f"blocking_extension/{task}"
        report["counts"][key] = got - start
        report["dropped"].update({f"{key}: {k}": v for k, v in sorted(drops.items())})
        report["draws"][key] = draws
        report["placements"][key] = tries
        report["names"][key] = names
        report["seconds"][key] = round(time.perf_counter() - t0, 1)
    return out, plans, report


def _main_blocking_counts(doc: dict[str, Any]) -> dict[str, int]:
    """Per task, the blocking scenarios of the main draw (the report's ``blocking/<task>``)."""
    counts = doc.get("report", {}).get("counts", {})
    return {k.split("/", 1)[1]: int(v) for k, v in counts.items() if k.startswith("blocking/")}


def extend_blocking(
    path: Path, log: Any = None,
) -> tuple[dict[str, Any], dict[str, Any], Path, dict[str, Any]]:
    """The ``blocking`` tier of the verified set at ``path`` grown by
    :func:`blocking_extension` (seed and tasks from the file's generator record): (the
    set's document, its new plan file's document, the plan file's path, the wall times s).
    A previous extension's scenarios and plans are replaced; every other entry and plan is
    kept as it is (the extension has its own generator: these are the entries a full
    regeneration gives). Nothing is written here."""

    ts = load_tier_set(path)
    doc = _read_json(path, "scenario file")
    gen = doc["generator"]
    plan_path, old = _plan_basis_document(ts, path)
    report = doc.setdefault("report", {})
    previous = {n for names in report.get("names", {}).values() for n in names}
    scen, new_plans, part = blocking_extension(
        int(gen["seed"]), tuple(gen["tasks"]), _main_blocking_counts(doc), log
    )
    seconds = part.pop("seconds")
    pdoc = _swap_entries(doc, path, plan_path, old, lambda e: e.get("name") not in previous,
                         previous, scen, new_plans)
    gen["blocking_extension"] = GENERATOR["blocking_extension"]
    _replace_tier_report(doc, "blocking_extension", part)
    return doc, pdoc, plan_path, seconds


def _first_blocking_placement(
    rng: np.random.Generator, run: dict[str, np.ndarray], bcfg: dict[str, Any], tool: float,
    drops: Counter[str], max_draws: int = 200,
) -> dict[str, Any] | None:
    """The first geometrically valid blocking placement in ``max_draws`` draws of
    :func:`_blocking_candidate` on the path's nominal run ``run`` (most
    draws reach into the base column, as in the blocking tier), or None; each rejected draw
    counted in ``drops`` under ``blocking geometry: <reason>``."""
    for _ in range(max_draws):
        placement, why = _blocking_candidate(rng, run, bcfg, tool)
        if placement is not None:
            return placement
        drops[f"blocking geometry: {why}"] += 1
    return None


def _merge_report(report: dict[str, Any], part: dict[str, Any]) -> None:
    for key, val in part.items():
        if isinstance(val, dict):
            report.setdefault(key, {}).update(val)
        else:
            report[key] = val


def generate(
    seed: int = GENERATOR["seed"],
    n_per_task: dict[str, int] | None = None,
    tasks: tuple[str, ...] = TASKS,
    log: Any = None,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """Draw the set: (scenario document without plan_file/sha256, plan records, report)."""
    counts = dict(GENERATOR["n_per_task"] if n_per_task is None else n_per_task)
    rng = np.random.default_rng(seed)
    tool = params.DEFAULT_TOOL_LENGTH
    radius = params.OBSTACLE_RADIUS
    scen: list[TierScenario] = []
    report: dict[str, Any] = {"counts": {}, "dropped": {}, "seconds": {}}
    say = log or (lambda *_: None)
    for s in _nominal_scenarios():
        if s.task in tasks:
            d = s.to_dict()
            d.pop("group")
            scen.append(TierScenario(tier="nominal", **d))
    runs = {task: _run_geometry(task, tool) for task in tasks}
    for tier in ("near", "mismatch"):
        t0 = time.perf_counter()
        cfg = GENERATOR[tier]
        for task in tasks:
            got, tries = 0, 0
            while got < counts[tier] and tries < 20 * counts[tier]:
                tries += 1
                centre = _offset_candidate(rng, cfg["obstacle_offset_m"])
                payload: float | None = None
                mism: float | None = None
                if tier == "mismatch":
                    payload = float(round(rng.uniform(*cfg["payload_N"])))
                    mism = round(float(rng.uniform(*cfg["mismatch"])), 2)
                why = _near_problem(runs[task], centre, radius)
                if why is not None:
                    key = f"{tier}/{task}: {why.split(' (')[0].split(' ')[0]}"
                    report["dropped"][key] = report["dropped"].get(key, 0) + 1
                    continue
                got += 1
                desc = f"{task} task, obstacle {list(centre)} m"
                if tier == "mismatch":
                    desc += f", payload {payload:.0f} N, mismatch +-{100 * (mism or 0.0):.0f}%"
                scen.append(TierScenario(
                    name=f"{tier}-{task}-{got:02d}", tier=tier, task=task,
                    obstacle_centre=centre, payload=payload, mismatch=mism or 0.0,  # type: ignore[arg-type]
                    description=desc,
                ))
            report["counts"][f"{tier}/{task}"] = got
        report["seconds"][tier] = round(time.perf_counter() - t0, 1)
    # ---- blocking
    cfg = GENERATOR["blocking"]
    plans: dict[str, dict[str, Any]] = {}
    for task in tasks:
        t0 = time.perf_counter()
        got, tries, draws = 0, 0, 0
        drops: Counter[str] = Counter()
        while (
            got < counts["blocking"]
            and tries < cfg["max_placements_per_task"]
            and draws < cfg["max_draws_per_task"]
        ):
            draws += 1
            placement, why = _blocking_candidate(rng, runs[task], cfg, tool)
            if placement is None:
                drops[str(why)] += 1
                continue
            tries += 1  # a geometrically valid placement: the env and the planner judge it
            name = f"blocking-{task}-{got + 1:02d}"
            judged, rec, why = _judge_blocking(
                _blocking_scenario(name, "blocking", task, placement, radius),
                rng, cfg, say, label=f"{task} candidate {tries}",
            )
            if judged is None:
                drops[str(why)] += 1
                continue
            cand = judged
            if rec is not None:
                plans[name] = rec
            got += 1
            scen.append(cand)
            say(f"  {name}: accepted ({tries} placements, {draws} draws)")
        report["counts"][f"blocking/{task}"] = got
        report["seconds"][f"blocking/{task}"] = round(time.perf_counter() - t0, 1)
        report["dropped"].update({f"blocking/{task}: {k}": v for k, v in sorted(drops.items())})
        report.setdefault("draws", {})[f"blocking/{task}"] = draws
        report.setdefault("placements", {})[f"blocking/{task}"] = tries
    report["drop_reasons"] = {k: v for k, v in _DROP_REASONS.items()}
    # ---- moving obstacle (its own generator: the draws above do not depend on it)
    t0 = time.perf_counter()
    moving, part = moving_tier(seed, tasks, counts.get("moving_obstacle", 0), log, runs)
    scen.extend(moving)
    _merge_report(report, part)
    report["seconds"]["moving_obstacle"] = round(time.perf_counter() - t0, 1)
    # ---- random trajectory (its own generator, too)
    rt, rt_plans, part = random_trajectory_tier(
        seed, tasks, counts.get("random_trajectory", 0), log
    )
    scen.extend(rt)
    plans.update(rt_plans)
    _merge_report(report, part)
    # ---- moving blocking (its own generator, too; held out from the training pool)
    mb, mb_plans, part = moving_blocking_tier(
        seed, tasks, counts.get("moving_blocking", 0), log, runs
    )
    scen.extend(mb)
    plans.update(mb_plans)
    _merge_report(report, part)
    # ---- the blocking tier's extension (its own generator; held out from the pool)
    have = {k.split("/", 1)[1]: v for k, v in report["counts"].items()
            if k.startswith("blocking/")}
    more, more_plans, part = blocking_extension(seed, tasks, have, log, runs)
    scen.extend(more)
    plans.update(more_plans)
    _merge_report(report, part)
    doc = {
        "format": FORMAT,
        "description": "puma-gym scenario tiers (issue 14); see leaderboard/tiers.py and "
        "docs/SCENARIOS.md",
        "generator": {**GENERATOR, "seed": int(seed), "n_per_task": counts,
                      "tasks": list(tasks), "planner": {
                          "target_clearance_m": planner.TARGET_CLEARANCE,
                          "speed_limit_rad_s": planner.SPEED_LIMIT,
                          "accel_limit_rad_s2": planner.ACCEL_LIMIT,
                          "task_bound": planner.TASK_BOUND,
                      }},
        "tiers": list(TIERS),
        "scenarios": [s.to_dict() for s in scen],
    }
    return doc, plans, report


THESIS_METHODS: tuple[str, ...] = (
    "none", "repulsive_forces", "repulsive_torques", "repulsive_velocity",
)


def thesis_blocking_trade(ts: TierSet) -> list[dict[str, Any]]:
    """The thesis avoidance methods on the thesis task's blocking scenarios: one row per
    (scenario, method) with the env's termination, its time (s), the minimum clearance (m)
    and the max tool position error (m, per axis). Self-motion env, base ``smc_mdi1``,
    the method in the stack, zero action (docs/SCENARIOS.md, "tool error for clearance")."""
    rows = []
    for s in ts.tier("blocking"):
        if s.task != "thesis":
            continue
        for method in THESIS_METHODS:
            kw = _self_motion_kwargs(s)
            kw["avoidance"] = method
            v = planner.verify_plan(kw, _ZeroSelfMotion())
            rows.append({
                "scenario": s.name, "avoidance": method, "termination": v.termination,
                "t_end_s": v.t_end, "min_clearance_m": v.min_clearance,
                "max_position_error_m": v.max_position_error,
            })
    return rows


def extend_moving(path: Path, n: int | None = None, log: Any = None) -> dict[str, Any]:
    """The document of the verified set at ``path`` with its ``moving_obstacle`` tier
    (re)drawn by :func:`moving_tier` (seed and tasks from the file's generator record):
    every other entry is kept as it is (the tier's own generator makes these the entries a
    full regeneration gives), the generator record, report and hash updated. Nothing is
    written here."""
    load_tier_set(path)  # a valid set (raises TierFileError naming the problem)
    doc = _read_json(path, "scenario file")
    gen = doc["generator"]
    count = int(GENERATOR["n_per_task"]["moving_obstacle"] if n is None else n)
    moving, part = moving_tier(int(gen["seed"]), tuple(gen["tasks"]), count, log)
    kept = [e for e in doc["scenarios"] if e.get("tier") != "moving_obstacle"]
    doc["scenarios"] = kept + [sc.to_dict() for sc in moving]
    gen["n_per_task"]["moving_obstacle"] = count
    gen["moving_obstacle"] = GENERATOR["moving_obstacle"]
    _replace_tier_report(doc, "moving_obstacle", part)
    return doc


def _replace_tier_report(doc: dict[str, Any], tier: str, part: dict[str, Any]) -> None:
    """Swap the generator report's entries of ``tier`` for ``part`` (a redrawn tier) and
    re-hash the document."""
    report = doc.setdefault("report", {})
    for val in report.values():
        if isinstance(val, dict):
            for key in [k for k in val if k.startswith(tier)]:
                del val[key]
    _merge_report(report, part)
    doc.pop("sha256", None)
    doc["sha256"] = content_hash(doc)


def _plan_basis_document(ts: TierSet, path: Path) -> tuple[Path, dict[str, Any]]:
    """(the plan file's path, its document) of a loaded set; TierFileError if its basis is
    not this planner's (an extension would mix two bases)."""
    from leaderboard.planned import plans_document

    plan_path = Path(ts.plan_file) if ts.plan_file else path.parent / "planned" / (
        "planned_self_motion.json"
    )
    old = _read_json(plan_path, "plan file") if ts.plan_file else plans_document({})
    if {k: v for k, v in old.items() if k not in ("plans", "sha256")} != {
        k: v for k, v in plans_document({}).items() if k not in ("plans", "sha256")
    }:
        raise TierFileError(f"plan file {plan_path}: its basis differs from this planner's; "
                            "regenerate the whole set")
    return plan_path, old


def extend_moving_blocking(
    path: Path, n: int | None = None, log: Any = None,
) -> tuple[dict[str, Any], dict[str, Any], Path, dict[str, Any]]:
    """The ``moving_blocking`` tier of the verified set at ``path`` (re)drawn by
    :func:`moving_blocking_tier` (seed and tasks from the file's generator record, ``n`` per
    task, default ``GENERATOR["n_per_task"]["moving_blocking"]``): (the set's document, its
    new plan file's document, the plan file's path, the wall times s). Every other scenario
    entry and every other plan are kept as they are (the tier has its own generator: these
    are the entries a full regeneration gives); the tier's plans are added to the plan file,
    whose new hash the set records; generator record (``tiers`` too), report and hash
    updated. Nothing is written here."""
    return _extend_proved_tier(path, "moving_blocking", moving_blocking_tier, n, log,
                               record_tiers=True)


def extend_random_trajectory(
    path: Path, n: int | None = None, log: Any = None,
) -> tuple[dict[str, Any], dict[str, Any], Path, dict[str, Any]]:
    """The ``random_trajectory`` tier of the verified set at ``path`` (re)drawn by
    :func:`random_trajectory_tier` (seed and tasks from the
    file's generator record, ``n`` kept paths per task, default
    ``GENERATOR["n_per_task"]["random_trajectory"]``): (the set's document, its new plan
    file's document, the plan file's path, the wall times s). Every other scenario entry and
    every other plan are kept as they are (the tier has its own generator: these are the
    entries a full regeneration gives); the tier's blocking proofs are added to the plan
    file, whose new hash the set records; generator record, report and hash updated.
    Nothing is written here."""
    return _extend_proved_tier(path, "random_trajectory", random_trajectory_tier, n, log,
                               record_tiers=False)


def _extend_proved_tier(
    path: Path, tier: str, draw: Any, n: int | None, log: Any, record_tiers: bool,
) -> tuple[dict[str, Any], dict[str, Any], Path, dict[str, Any]]:
    """The shared body of the extensions of a tier with plans: redraw ``tier`` with
    ``draw(seed, tasks, n, log) -> (scenarios, plans, report part with "seconds")``, keep
    every other entry and plan, swap the tier's plans in the plan file and re-hash
    (``record_tiers``: also record the current :data:`TIERS` in the set)."""

    ts = load_tier_set(path)  # a valid set (raises TierFileError naming the problem)
    doc = _read_json(path, "scenario file")
    gen = doc["generator"]
    plan_path, old = _plan_basis_document(ts, path)
    count = int(GENERATOR["n_per_task"][tier] if n is None else n)
    scen, new_plans, part = draw(int(gen["seed"]), tuple(gen["tasks"]), count, log)
    seconds = part.pop("seconds")
    dropped = {e["proof"]["plan"] for e in doc["scenarios"]
               if e.get("tier") == tier and e.get("proof")}
    pdoc = _swap_entries(doc, path, plan_path, old, lambda e: e.get("tier") != tier, dropped,
                         scen, new_plans)
    if record_tiers:
        doc["tiers"] = list(TIERS)
    gen["n_per_task"][tier] = count
    gen[tier] = GENERATOR[tier]
    _replace_tier_report(doc, tier, part)
    return doc, pdoc, plan_path, seconds


def _swap_entries(
    doc: dict[str, Any], path: Path, plan_path: Path, old: dict[str, Any], keep: Any,
    dropped: set[str], scen: list[TierScenario], new_plans: dict[str, Any],
) -> dict[str, Any]:
    """An extension's swap in the set document ``doc`` (file ``path``): the entries ``keep``
    accepts, then ``scen``; the old plan file's plans but ``dropped``, then ``new_plans``;
    the set's record of the new plan file (at ``plan_path``). Returns the plan document."""
    from leaderboard.planned import plans_document

    doc["scenarios"] = [e for e in doc["scenarios"] if keep(e)] + [sc.to_dict() for sc in scen]
    plans = {k: v for k, v in old.get("plans", {}).items() if k not in dropped}
    plans.update(new_plans)
    pdoc = plans_document(plans)
    doc["plan_file"] = {
        "path": os.path.relpath(plan_path.resolve(), path.resolve().parent),
        "sha256": pdoc["sha256"],
    }
    return pdoc


def _write_extended(target: Path, doc: dict[str, Any], pdoc: dict[str, Any], plan_path: Path) -> None:
    """Write an extended set and its plan file after verifying them together: both are
    first written to a scratch directory with the same relative layout and loaded there
    (TierFileError if they do not verify; nothing is then written), then each replaces its
    target atomically, the plan file first (the set records its hash)."""
    rel = doc["plan_file"]["path"]
    with tempfile.TemporaryDirectory() as tmp:
        scratch = Path(tmp) / "a" / "b" / target.name  # room for a '../' in the plan path
        (scratch.parent / rel).parent.mkdir(parents=True, exist_ok=True)
        (scratch.parent / rel).write_text(json.dumps(pdoc, indent=1) + "\n")
        scratch.write_text(json.dumps(doc, indent=1) + "\n")
        load_tier_set(scratch)
    _atomic_write(plan_path, json.dumps(pdoc, indent=1) + "\n")
    _atomic_write(target, json.dumps(doc, indent=1) + "\n")


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would differ from a normal written file
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m leaderboard.tiers",
        description="Generate (--out) or verify (--check) a version-2 scenario set.",
    )
    ap.add_argument("--out", type=Path, help="scenario file to write (e.g. leaderboard/scenarios_v2.json)")
    ap.add_argument("--plans", type=Path, default=None,
                    help="plan file to write (default: planned/planned_self_motion.json beside --out)")
    ap.add_argument("--seed", type=int, default=GENERATOR["seed"])
    ap.add_argument("--n", type=int, default=None, help="scenarios per tier and task (default: "
                    f"{GENERATOR['n_per_task']})")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated task variants")
    ap.add_argument("--check", type=Path, help="verify this scenario file and print its tiers")
    ap.add_argument("--extend-moving", type=Path, default=None, metavar="FILE",
                    help="redraw only the moving_obstacle tier of the set FILE, in place "
                    "(the other entries kept byte for byte)")
    ap.add_argument("--extend-random-trajectory", type=Path, default=None, metavar="FILE",
                    help="redraw only the random_trajectory tier of the set FILE and its plans, "
                    "in place (every other entry and plan kept as it is)")
    ap.add_argument("--extend-moving-blocking", type=Path, default=None, metavar="FILE",
                    help="(re)draw only the moving_blocking tier of the set FILE and its plans, "
                    "in place (every other entry and plan kept as it is)")
    ap.add_argument("--extend-blocking", type=Path, default=None, metavar="FILE",
                    help="(re)draw only the blocking tier's extension of the set FILE and its "
                    "plans, in place (every other entry and plan kept as it is)")
    ap.add_argument("--thesis-trade", action="store_true",
                    help="with --check: run the thesis methods on the thesis task's blocking tier")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    modes = [x for x in (args.out, args.check, args.extend_moving, args.extend_random_trajectory,
                         args.extend_moving_blocking, args.extend_blocking) if x is not None]
    if len(modes) != 1:
        print("error: give exactly one of --out FILE, --check FILE, --extend-moving FILE, "
              "--extend-random-trajectory FILE, --extend-moving-blocking FILE or "
              "--extend-blocking FILE", file=sys.stderr)
        return 2
    if args.extend_blocking is not None and args.n is not None:
        print("error: --n does not apply to --extend-blocking (its counts are "
              "GENERATOR['blocking_extension']['n_per_task'])", file=sys.stderr)
        return 2
    extension = {"random_trajectory": (args.extend_random_trajectory, extend_random_trajectory),
                 "moving_blocking": (args.extend_moving_blocking, extend_moving_blocking),
                 "blocking_extension": (args.extend_blocking,
                                        lambda target, n, log: extend_blocking(target, log))}
    for tier, (target, extend) in extension.items():
        if target is None:
            continue
        if args.n is not None and not 1 <= args.n <= 100:
            print(f"error: --n must be in [1, 100], got {args.n}", file=sys.stderr)
            return 2
        t0 = time.perf_counter()
        try:
            doc, pdoc, plan_path, seconds = extend(target, args.n, log=print)
            _write_extended(target, doc, pdoc, plan_path)
        except TierFileError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        part = {k: {kk: vv for kk, vv in v.items() if kk.startswith(tier)}
                for k, v in doc["report"].items() if isinstance(v, dict) and k != "drop_reasons"}
        part = {k: v for k, v in part.items() if v}
        print(json.dumps({**part, "seconds": seconds}, indent=1))
        print(f"wrote {target} (sha256 {doc['sha256']}) and {plan_path} in "
              f"{time.perf_counter() - t0:.0f} s")
        return 0
    if args.extend_moving is not None:
        if args.n is not None and not 1 <= args.n <= 100:
            print(f"error: --n must be in [1, 100], got {args.n}", file=sys.stderr)
            return 2
        try:
            doc = extend_moving(args.extend_moving, args.n, log=print)
        except TierFileError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        target = args.extend_moving
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".json")
        os.close(fd)
        try:  # written beside the target, verified, then moved over it
            Path(tmp).write_text(json.dumps(doc, indent=1) + "\n")
            load_tier_set(tmp)
            os.chmod(tmp, 0o644)
            os.replace(tmp, target)
        except TierFileError as exc:
            print(f"error: the extended set does not verify: {exc}", file=sys.stderr)
            return 2
        finally:
            Path(tmp).unlink(missing_ok=True)
        print(json.dumps({k: v for k, v in doc["report"].items() if k != "drop_reasons"},
                         indent=1))
        print(f"wrote {target} (sha256 {doc['sha256']})")
        return 0
    if args.check is not None:
        try:
            ts = load_tier_set(args.check)
        except TierFileError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{ts.path}: sha256 {ts.sha256}, {len(ts.scenarios)} scenarios")
        for tier, n in Counter(s.tier for s in ts.scenarios).items():
            print(f"  {tier:18s} {n}")
        if args.thesis_trade:
            for r in thesis_blocking_trade(ts):
                print(f"  {r['scenario']:20s} {r['avoidance']:19s} {r['termination'] or 'ok':9s} "
                      f"t {r['t_end_s']:.2f} s  clearance {1000 * r['min_clearance_m']:7.1f} mm  "
                      f"max error {1000 * r['max_position_error_m']:5.1f} mm")
        return 0
    tasks = tuple(t.strip() for t in args.tasks.split(",") if t.strip())
    bad = [t for t in tasks if t not in TASKS]
    if bad or not tasks:
        print(f"error: --tasks must name task variants in {list(TASKS)}, got {args.tasks!r}",
              file=sys.stderr)
        return 2
    if args.seed < 0:
        print(f"error: --seed must be >= 0, got {args.seed}", file=sys.stderr)
        return 2
    if args.n is not None and not 1 <= args.n <= 100:
        print(f"error: --n must be in [1, 100], got {args.n}", file=sys.stderr)
        return 2
    if args.out.exists() and args.out.is_dir():
        print(f"error: --out {args.out} is a directory", file=sys.stderr)
        return 2
    counts = None if args.n is None else dict.fromkeys(GENERATOR["n_per_task"], args.n)
    from leaderboard.planned import plans_document

    t0 = time.perf_counter()
    doc, plans, report = generate(args.seed, counts, tasks, log=print)
    plan_path = args.plans or args.out.parent / "planned" / "planned_self_motion.json"
    pdoc = plans_document(plans)
    doc["plan_file"] = {
        "path": os.path.relpath(plan_path.resolve(), args.out.resolve().parent),
        "sha256": pdoc["sha256"],
    }
    seconds = report.pop("seconds")  # wall times vary: printed, not part of the hashed set
    doc["report"] = report
    doc["sha256"] = content_hash(doc)
    _atomic_write(plan_path, json.dumps(pdoc, indent=1) + "\n")
    _atomic_write(args.out, json.dumps(doc, indent=1) + "\n")
    print(json.dumps({**report, "seconds": seconds}, indent=1))
    print(f"wrote {args.out} (sha256 {doc['sha256']}) and {plan_path} in "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
