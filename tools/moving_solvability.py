"""Is the moving_obstacle tier solvable by a planned self-motion? (issue 14, a finding)

    python tools/moving_solvability.py [--evaluations 500] [--depth LO HI --candidates N]

Without ``--depth``: for every ``moving_obstacle`` scenario of a redundant task in the
shipped tier set, the offline planner (``leaderboard.planner.plan_self_motion``, the
blocking tier's search, given the sphere's centre at every instant of the nominal run:
``planner.path_centres``) looks for a self-motion that keeps links 2-3 at least
``planner.TARGET_CLEARANCE`` clear of the *moving* sphere within the plans' speed and
acceleration limits; a plan found is replayed in the env (``planner.verify_plan``, the
blocking proofs' check). Prints one JSON line per scenario (the nominal run's min
clearance, the best planned clearance, found, verified) and a summary.

With ``--depth LO HI``: the same for ``N`` fresh candidates of the tier's own candidate
draw (``leaderboard.tiers._moving_candidate``) with the crossing depth drawn in [LO, HI] m
instead of the tier's range (seeded), to see which depths self-motion can clear.

A plan not found is not a proof of impossibility (the search is local), but it is the same
search that proves every blocking scenario of the set.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np


def _judge(scen: Any, evaluations: int, seed: int) -> dict[str, Any]:
    from leaderboard import planner, tiers
    from puma_gym.task.obstacle import MovingObstacle

    t0 = time.perf_counter()
    path = MovingObstacle.from_dict(dict(scen.obstacle_path))
    nominal = planner.nominal_run(scen.task, float(scen.tool_length))
    centres = planner.path_centres(path, nominal)
    radius = float(scen.obstacle_radius)
    zero = float(planner.link_clearances(nominal.q_d, centres, radius).min())
    res = planner.plan_self_motion(
        scen.task, centres, radius, float(scen.tool_length), seed=seed,
        max_evaluations=evaluations,
    )
    verified = None
    if res.found:
        rec = tiers.plan_record(scen.task, scen.obstacle_centre, radius, float(scen.tool_length), res)
        verified = tiers.verify_record(scen, rec).ok
    return {
        "name": scen.name, "nominal_min_clearance_m": round(zero, 4), "found": res.found,
        "planned_min_clearance_m": round(res.min_clearance, 4), "evaluations": res.evaluations,
        "verified": verified, "seconds": round(time.perf_counter() - t0, 1),
    }


def _candidates(task: str, depth: tuple[float, float], n: int) -> list[Any]:
    from leaderboard import tiers
    from puma_gym.robot import params
    from puma_gym.task.obstacle import MovingObstacle
    from puma_gym.task.trajectory import thesis_trajectory

    cfg = {**tiers.GENERATOR["moving_obstacle"], "penetration_m": list(depth)}
    tool = params.DEFAULT_TOOL_LENGTH
    run = tiers._run_geometry(task, tool)
    rng = np.random.default_rng([99, round(1000 * depth[0]), round(1000 * depth[1])])
    out: list[Any] = []
    draws = 0
    while len(out) < n and draws < 100 * n:
        draws += 1
        cand, _why = tiers._moving_candidate(rng, run, cfg, tool, thesis_trajectory().duration)
        if cand is None:
            continue
        path = MovingObstacle.from_dict(cand["path"])
        out.append(tiers.TierScenario(
            name=f"candidate-{task}-{len(out) + 1:02d}", tier="moving_obstacle", task=task,
            obstacle_centre=tuple(float(v) for v in path.position(0.0)),
            obstacle_radius=path.radius, obstacle_path=cand["path"],
        ))
    return out


def main(argv: list[str] | None = None) -> int:
    from leaderboard import tiers

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--evaluations", type=int, default=500, help="planner budget per scenario")
    ap.add_argument("--depth", type=float, nargs=2, metavar=("LO", "HI"), default=None,
                    help="fresh candidates with this crossing depth range (m)")
    ap.add_argument("--candidates", type=int, default=20)
    ap.add_argument("--tasks", default="position,vertical_free")
    args = ap.parse_args(argv)
    tasks = [t for t in args.tasks.split(",") if t]
    if args.depth is None:
        scens = [s for s in tiers.load_tier_set().scenarios
                 if s.tier == "moving_obstacle" and s.task in tasks]
    else:
        scens = [s for t in tasks for s in _candidates(t, tuple(args.depth), args.candidates)]
    rows = []
    for i, s in enumerate(scens):
        rows.append(_judge(s, args.evaluations, seed=i + 1))
        print(json.dumps(rows[-1]), flush=True)
    for task in tasks:
        mine = [r for r in rows if f"-{task}-" in r["name"]]
        print(f"{task}: {len(mine)} scenarios, planned {sum(r['found'] for r in mine)}, "
              f"verified {sum(bool(r['verified']) for r in mine)}; best planned clearance "
              f"{max((r['planned_min_clearance_m'] for r in mine), default=float('nan'))} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
