"""The ``random_trajectory`` tier (issue 14): seeded tool paths and their scenarios.

The sampler (:func:`sample_tool_path`)
--------------------------------------
A random tool path has the thesis trajectory's structure (``puma_gym/data/
thesis_trajectory.json``): the same duration (8 s), the same 4 position waypoint times,
alpha and beta each a 2-knot minimum-jerk step at the same knot times, the thesis's gamma
knots (33, the roll about the approach vector, which the thesis and position tasks leave
free: it only places the start configuration and the wrist), the same IK branch. Drawn
(``GENERATOR["random_trajectory"]``, base frame, m / rad):

* every waypoint = the thesis waypoint + U(-``waypoint_offset_m``, +)^3 (0.08 m; rounded
  to 0.1 mm): a box around each thesis waypoint, so the path stays in the part of the
  workspace where the arm holds the payload (waypoints drawn uniformly in the box of all
  4 thesis waypoints grown by 0.1 m passed the reachability check 1 time in 30, mostly
  over the static torque limit of joints 2-3 with 315 N);
* each alpha / beta knot value = the thesis value + U(-``angle_offset_rad``, +) (0.2 rad;
  rounded to 1e-4 rad).

Between the knots every coordinate is the clamped quintic spline of
:mod:`puma_gym.task.trajectory` (C4 inside, zero velocity and acceleration at both ends:
C2 by construction, at rest at t = 0 and 8 s).

A drawn path is kept (:func:`path_problem`, else dropped and counted by reason) if

1. **speed scale**: its path length and its peak tool speed (both of the position spline,
   sampled every 10 ms) are each within ``speed_scale`` = [0.5, 1.5] x the thesis path's
   (0.555 m, 0.162 m/s);
2. **reachable**: :func:`puma_gym.task.trajectory.check_reachable` on its IK branch with
   the static load of :data:`leaderboard.tiers.TRAJECTORY_CHECK_PAYLOAD` (the loader's
   check: singularity margins, no branch jump, static torques within the limits);
3. **torque-feasible with the base controller**, per task: the base controller
   (``smc_mdi1``, zero self-motion input, self-motion env, the planner's interface) runs the
   full 8 s episode on the path's ``near`` scenario (an obstacle the base controller ignores:
   no avoidance) with no termination, max |tau| / limit < 1 and the task within the
   planner's bound (:func:`leaderboard.planner.verify_plan`).

The scenarios of a path (:func:`random_trajectory_tier`)
-------------------------------------------------------
Per task, each kept path gives two scenarios, both of tier ``random_trajectory`` with the
path embedded (``trajectory``):

* ``...-near``: the ``near`` tier's generator on the path's own nominal run (obstacle =
  thesis centre + U(-5, 5 cm)^3, kept if inside the influence zone and at least 2 cm clear
  along the run; :func:`leaderboard.tiers._near_problem`), at most ``max_near_draws``
  draws; its env run is the feasibility run of item 3;
* ``...-blocking``: the ``blocking`` tier's placement (:func:`leaderboard.tiers.
  _blocking_candidate` on the path's nominal run) judged as in that tier
  (:func:`leaderboard.tiers._judge_blocking`: the base controller without avoidance must
  collide; on a redundant task a planned self-motion on this path must pass the dynamic
  verification, its plan stored in the plan file with the trajectory), at most
  ``max_placements_per_path`` placements.

A path without both is dropped (counted). Its own generator,
``numpy.random.default_rng([seed, 3])`` (3: the tier's index in :data:`leaderboard.tiers.
TIERS`), so no other tier's draws change.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from typing import Any

import numpy as np

from leaderboard import planner
from puma_gym.robot import params
from puma_gym.task.trajectory import (
    Trajectory,
    check_reachable,
    thesis_trajectory,
    trajectory_from_dict,
)

__all__ = [
    "path_scale",
    "sample_tool_path",
    "path_problem",
    "random_trajectory_tier",
    "DROP_REASONS",
]

DROP_REASONS: dict[str, str] = {
    "speed scale": "path length or peak tool speed outside speed_scale x the thesis path's",
    "unreachable": "check_reachable failed on the path's IK branch (singularity margin, "
    "branch jump or static torque)",
    "no near": "no near-obstacle placement in max_near_draws draws on the path's nominal run",
    "base controller": "the base controller's full episode (zero self-motion) terminated, "
    "reached a torque limit or left the task bound",
    "no blocking": "no blocking placement accepted in max_placements_per_path placements",
}
"""Why a drawn path was dropped (the report's ``dropped`` keys)."""


def path_scale(traj: Trajectory) -> tuple[float, float]:
    """(path length m, peak tool speed m/s) of the position spline, sampled every
    ``planner.STEP_DT`` s over [0, duration] (base frame)."""
    n = int(round(traj.duration / planner.STEP_DT))
    x, v, _ = traj.sample_many(np.linspace(0.0, traj.duration, n + 1))
    length = float(np.linalg.norm(np.diff(x[:, :3], axis=0), axis=1).sum())
    return length, float(np.linalg.norm(v[:, :3], axis=1).max())


def sample_tool_path(rng: np.random.Generator, cfg: dict[str, Any], label: str = "") -> Trajectory:
    """One random tool path with the thesis trajectory's structure (module docstring):
    each waypoint the thesis's + U(+-``cfg["waypoint_offset_m"]``)^3 (m, base frame),
    alpha / beta knots the thesis's + U(+-``cfg["angle_offset_rad"]``) (rad). Draws the
    (n_waypoints, 3) offsets, then the alpha knots, then the beta knots from ``rng``."""
    base = thesis_trajectory().to_dict()
    xyz = np.asarray(base["position"]["xyz"], dtype=np.float64)
    half_m = float(cfg["waypoint_offset_m"])
    doc = json.loads(json.dumps(base))
    doc["position"]["xyz"] = np.round(xyz + rng.uniform(-half_m, half_m, xyz.shape), 4).tolist()
    half = float(cfg["angle_offset_rad"])
    for name in ("alpha", "beta"):
        val = np.asarray(base[name]["value"], dtype=np.float64)
        doc[name]["value"] = np.round(val + rng.uniform(-half, half, size=val.shape), 4).tolist()
    doc["description"] = (
        "Random tool path of the random_trajectory tier (leaderboard/random_trajectory.py): "
        "the thesis trajectory's structure (duration, waypoint and knot times, gamma, IK "
        f"branch) with drawn waypoints and alpha/beta knots{f' ({label})' if label else ''}."
    )
    doc["provenance"] = {"generator": "leaderboard.random_trajectory.sample_tool_path",
                         "label": label}
    return trajectory_from_dict(doc)


def path_problem(traj: Trajectory, cfg: dict[str, Any], tool_length: float) -> str | None:
    """None if ``traj`` passes the speed-scale and reachability checks (items 1-2 of the
    module docstring), else the drop reason (a key of :data:`DROP_REASONS`)."""
    from leaderboard.tiers import TRAJECTORY_CHECK_PAYLOAD

    ref_len, ref_speed = path_scale(thesis_trajectory())
    length, speed = path_scale(traj)
    lo, hi = (float(v) for v in cfg["speed_scale"])
    if not (lo <= length / ref_len <= hi and lo <= speed / ref_speed <= hi):
        return "speed scale"
    try:
        check_reachable(traj, tool_length, payload=TRAJECTORY_CHECK_PAYLOAD)
    except ValueError:
        return "unreachable"
    return None


def random_trajectory_tier(
    seed: int, tasks: tuple[str, ...], n_paths: int, log: Any = None,
) -> tuple[list[Any], dict[str, dict[str, Any]], dict[str, Any]]:
    """The ``random_trajectory`` tier for the tasks of ``GENERATOR["random_trajectory"]
    ["tasks"]`` among ``tasks``, ``n_paths`` kept paths per task (two scenarios each):
    (scenarios, plan records by scenario name, report part)."""
    from leaderboard import tiers

    cfg = tiers.GENERATOR["random_trajectory"]
    bcfg = {**tiers.GENERATOR["blocking"], **cfg["blocking"]}
    near_half = tiers.GENERATOR["near"]["obstacle_offset_m"]
    rng = np.random.default_rng([int(seed), tiers.TIERS.index("random_trajectory")])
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
            run = tiers._run_geometry(task, tool, traj)
            near = None
            for _ in range(int(cfg["max_near_draws"])):
                centre = tiers._offset_candidate(rng, near_half)
                if tiers._near_problem(run, centre, radius) is None:
                    near = tiers.TierScenario(
                        name=f"{stem}-near", tier="random_trajectory", task=task,
                        obstacle_centre=centre, trajectory=doc,  # type: ignore[arg-type]
                        description=f"{task} task, random tool path {kept + 1}, obstacle "
                        f"{list(centre)} m (near: no collision without avoidance)",
                    )
                    break
            if near is None:
                drops["no near"] += 1
                continue
            ver = planner.verify_plan(tiers._self_motion_kwargs(near), tiers._ZeroSelfMotion())
            if not ver.ok:
                drops["base controller"] += 1
                say(f"  {stem}: base controller {ver.to_dict()}")
                continue
            blocking, rec = None, None
            for _ in range(int(cfg["max_placements_per_path"])):
                placement = _placement(rng, run, bcfg, tool, drops)
                if placement is None:
                    continue
                placements += 1
                cand = tiers._blocking_scenario(
                    f"{stem}-blocking", "random_trajectory", task, placement, radius, doc,
                )
                blocking, rec, bwhy = tiers._judge_blocking(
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
    report["drop_reasons"] = {f"random_trajectory: {k}": v for k, v in DROP_REASONS.items()}
    return out, plans, report


def _placement(
    rng: np.random.Generator, run: dict[str, np.ndarray], bcfg: dict[str, Any], tool: float,
    drops: Counter[str], max_draws: int = 200,
) -> dict[str, Any] | None:
    """The first geometrically valid blocking placement in ``max_draws`` draws of
    :func:`leaderboard.tiers._blocking_candidate` on the path's nominal run ``run`` (most
    draws reach into the base column, as in the blocking tier), or None; each rejected draw
    counted in ``drops`` under ``blocking geometry: <reason>``."""
    from leaderboard import tiers

    for _ in range(max_draws):
        placement, why = tiers._blocking_candidate(rng, run, bcfg, tool)
        if placement is not None:
            return placement
        drops[f"blocking geometry: {why}"] += 1
    return None

