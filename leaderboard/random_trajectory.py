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
   the static load of :data:`TRAJECTORY_CHECK_PAYLOAD` (the loader's
   check: singularity margins, no branch jump, static torques within the limits);
3. **torque-feasible with the base controller**, per task: the base controller
   (``smc_mdi1``, zero self-motion input, self-motion env, the planner's interface) runs the
   full 8 s episode on the path's ``near`` scenario (an obstacle the base controller ignores:
   no avoidance) with no termination, max |tau| / limit < 1 and the task within the
   planner's bound (:func:`leaderboard.planner.verify_plan`).

The scenarios of a path (:func:`leaderboard.tiers.random_trajectory_tier`)
-------------------------------------------------------------------------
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
from typing import Any

import numpy as np

from leaderboard import planner
from puma_gym.task.trajectory import (
    Trajectory,
    check_reachable,
    thesis_trajectory,
    trajectory_from_dict,
)

__all__ = [
    "TRAJECTORY_CHECK_PAYLOAD",
    "path_scale",
    "sample_tool_path",
    "path_problem",
    "DROP_REASONS",
]

TRAJECTORY_CHECK_PAYLOAD = 315.0
"""Static load (N) of the reachability check of a scenario's trajectory: the largest thesis
payload (smc_mdi1's; ``leaderboard.cells.thesis_payload``), so a path holds it with any
thesis controller; a scenario with its own payload is checked with that (the tier loader,
:mod:`leaderboard.tiers`, uses the same value)."""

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
