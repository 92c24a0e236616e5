"""The agents' training distribution over the scenario tiers (issue 14 item 3): drawing and
checking a seeded pool file (read by :mod:`agents.train_scenarios`, which the training uses).

``python -m leaderboard.train_pool --out agents/pools/train_pool_v2.json`` draws a pool of
reset-option mappings for the position task (``--task redundant``) by the same stated
procedure as the evaluation tiers (:mod:`leaderboard.tiers`: its ``near``/``mismatch``
acceptance test, its ``blocking`` placement and its ``moving_obstacle`` path draw are
imported, not copied) with another seed (:data:`GENERATOR`), and ``--check FILE`` verifies
a file's hash and disjointness. ``--version 1`` draws the version-1 pool
(``agents/pools/train_pool_v1.json``, no moving obstacle; :data:`GENERATORS`): the
version-2 pool is the version-1 entries plus the moving entries, drawn from their own
generator (``default_rng([seed, 5])``, 5 the tier's index in ``leaderboard.tiers.TIERS``,
as the evaluation tier does), so the static draws are unchanged.

What differs from the evaluation tiers, and why:

* the seed (:data:`GENERATOR` ``seed`` 1014; the tiers use 14, the agents' evaluation set
  20260 and validation 7), and the counts;
* blocking: the evaluation tier checks the collision of the base controller in a full env
  episode (3-7 s each); here the nominal run's kinematic clearance decides it (by
  construction each placement penetrates the capsule by 1-3 cm at its time t_s; the env
  follows the nominal run to 3.6e-7 rad, docs/SCENARIOS.md); and the proof of
  solvability is the planner's kinematic search only (``planner.plan_self_motion``), without
  the dynamic replay. **Only placements the planner solves are kept** (the evaluation tier's
  definition: an obstacle self-motion can clear); the unsolved ones are counted in the
  report;
* moving obstacle (version 2): the tier's own candidate draw
  (``leaderboard.tiers._moving_candidate``, its ``GENERATOR["moving_obstacle"]`` parameters:
  a minimum-jerk line crossing link 3's nominal path, peak speed <= 0.3 m/s, clear of the
  arm at t = 0, kinematic collision on the nominal run) and its acceptance test (the base
  controller without avoidance collides in a single-env run on the analytic plant,
  ``leaderboard.tiers._zero_action_run``); no solvability proof (the tier has none);
* every pool obstacle centre (a moving entry: its position at t = 0) is at least
  :data:`MIN_DISTANCE_TO_EVAL` from every obstacle centre of the evaluation set
  (``leaderboard/scenarios_v2.json``) of the same task, and every moving path is held out
  from every moving scenario of the evaluation set by :data:`MIN_PATH_DISTANCE_TO_EVAL`
  (:func:`path_distance`: the largest distance between the two sphere centres at the same
  time over the episode; checked at generation and by ``--check``). The rules live in
  :mod:`leaderboard.held_out`; a tier drawn after the pool (``moving_blocking``,
  :data:`HELD_OUT_FROM_THE_POOL`) holds itself out from the pool and is left out of the
  pool's draw (so the procedure still gives the shipped pool), not out of ``--check``.

The file (format :data:`POOL_FORMAT`) holds ``entries`` (name, tier, ``options``: the env's
reset options ``obstacle_centre``, ``obstacle_radius``, for ``mismatch`` ``payload`` and
``mismatch``, for ``moving_obstacle`` only ``obstacle_path``), the generator, the report and
its own SHA-256 (canonical JSON without the ``sha256`` key, as the scenario sets).
:func:`load_pool` returns the options, the sequence the env's ``scenario_pool`` draws from
uniformly per episode; a pool with moving entries needs an env with ``moving_obstacle=True``
(its static entries are then paths at rest, the same episodes as without the flag).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from agents.train_scenarios import (
    POOL_FORMAT,
    PoolFileError,
    canonical_hash,
    read_pool_file,
)
from leaderboard.held_out import (  # the rules live below the tiers (no import cycle)
    MIN_DISTANCE_TO_EVAL,
    MIN_PATH_DISTANCE_TO_EVAL,
    PATH_TIME_STEP,
    path_distance,
)
from leaderboard.held_out import entry_centre as _entry_centre
from leaderboard.held_out import episode_times as _episode_times

__all__ = [
    "GENERATOR",
    "GENERATORS",
    "MIN_DISTANCE_TO_EVAL",
    "MIN_PATH_DISTANCE_TO_EVAL",
    "PATH_TIME_STEP",
    "generate_pool",
    "path_distance",
    "check_pool",
    "main",
]

GENERATORS: dict[int, dict[str, Any]] = {
    1: {
        "seed": 1014,
        "task": "position",
        "n": {"nominal": 1, "near": 24, "mismatch": 24, "blocking": 48},
        "max_blocking_placements": 150,
        "blocking_solvable_only": False,
    },
    2: {
        "seed": 1014,
        "task": "position",
        "n": {"nominal": 1, "near": 24, "mismatch": 24, "blocking": 48, "moving_obstacle": 24},
        "max_blocking_placements": 150,
        "blocking_solvable_only": False,
        "max_moving_runs": 60,
    },
}
GENERATORS[3] = {
    **GENERATORS[2],
    # the moving entries as the moving_blocking tier draws them (a 1-3 cm crossing: the
    # moving tier's 2-6 cm has no scenario a self-motion provably clears), from that
    # tier's stream index with the pool's seed, held out from every evaluation tier
    "moving": {"stream": "moving_blocking", "overrides": {"penetration_m": [0.01, 0.03]},
               "held_out_from_every_tier": True},
}
"""The stated, seeded procedures of the pool versions (module docstring); the tier
parameters are ``leaderboard.tiers.GENERATOR``'s, recorded in the file. Version 2 is
version 1 plus 24 moving-obstacle entries; version 3 is version 2's static entries (the
same draws) plus 24 moving entries crossing link 3's path 1-3 cm deep (``moving``)."""
GENERATOR: dict[str, Any] = GENERATORS[2]
"""The current procedure (version 2, :data:`DEFAULT_POOL`)."""


HELD_OUT_FROM_THE_POOL: tuple[str, ...] = ("moving_blocking",)
"""Evaluation tiers drawn after the pool and held out from it by their own generator
(:class:`leaderboard.held_out.PoolHoldOut`): left out of the pool's draw, so that the stated
procedure still gives the shipped pool (its recorded path distances are to the tiers it was
drawn against); :func:`check_pool` still compares the pool with every scenario."""


def _eval_centres(task: str, every_tier: bool = True) -> np.ndarray:
    from leaderboard.tiers import load_tier_set

    ts = load_tier_set(check_plans=False)
    return np.array([s.obstacle_centre for s in ts.scenarios if s.task == task
                     and (every_tier or s.tier not in HELD_OUT_FROM_THE_POOL)], dtype=float)


def _eval_paths(task: str, every_tier: bool = True) -> list[dict[str, Any]]:
    """The obstacle paths of the evaluation set's moving scenarios of ``task`` (without the
    tiers of :data:`HELD_OUT_FROM_THE_POOL` unless ``every_tier``)."""
    from leaderboard.tiers import load_tier_set

    ts = load_tier_set(check_plans=False)
    return [dict(s.obstacle_path) for s in ts.scenarios if s.task == task and s.obstacle_path
            and (every_tier or s.tier not in HELD_OUT_FROM_THE_POOL)]


def _moving_entries(
    gen: dict[str, Any], run: dict[str, np.ndarray], held_out: np.ndarray,
    report: dict[str, Any], say: Any,
) -> list[dict[str, Any]]:
    """The moving-obstacle entries: ``leaderboard.tiers``' candidate draw and acceptance
    test, the tier's own generator stream with the pool's seed (module docstring)."""
    from leaderboard import tiers
    from puma_gym.robot import params
    from puma_gym.task.trajectory import thesis_trajectory

    n = int(gen["n"].get("moving_obstacle", 0))
    if n == 0:
        return []
    t0 = time.perf_counter()
    how = gen.get("moving", {})  # version 3: another stream and crossing depth
    cfg = {**tiers.GENERATOR["moving_obstacle"], **how.get("overrides", {})}
    stream = tiers.TIERS.index(how.get("stream", "moving_obstacle"))
    rng = np.random.default_rng([int(gen["seed"]), stream])
    tool = params.DEFAULT_TOOL_LENGTH
    duration = float(thesis_trajectory().duration)
    every = bool(how.get("held_out_from_every_tier", False))
    eval_paths = _eval_paths(str(gen["task"]), every_tier=every)
    if every:
        held_out = _eval_centres(str(gen["task"]), every_tier=True)
    times = _episode_times()
    out: list[dict[str, Any]] = []
    draws = runs = 0
    drops: Counter[str] = Counter()
    while len(out) < n and draws < cfg["max_draws_per_task"] * 5 and runs < gen["max_moving_runs"]:
        draws += 1
        cand, why = tiers._moving_candidate(rng, run, cfg, tool, duration)
        if cand is None:
            drops[f"moving_obstacle: {why}"] += 1
            continue
        spec = cand["path"]
        from puma_gym.task.obstacle import MovingObstacle

        start = MovingObstacle.from_dict(spec).position(0.0)
        if float(np.linalg.norm(held_out - start, axis=1).min()) < MIN_DISTANCE_TO_EVAL:
            drops[f"moving_obstacle: start within {MIN_DISTANCE_TO_EVAL} m of an eval scenario"] += 1
            continue
        d_path = min((path_distance(spec, e, times) for e in eval_paths), default=np.inf)
        if d_path < MIN_PATH_DISTANCE_TO_EVAL:
            drops[f"moving_obstacle: path within {MIN_PATH_DISTANCE_TO_EVAL} m of an eval path"] += 1
            continue
        runs += 1
        scen = tiers.TierScenario(  # the tier's own env run (moving_tier)
            name="candidate", tier="moving_obstacle", task=str(gen["task"]),
            obstacle_centre=tuple(float(v) for v in start),  # type: ignore[arg-type]
            obstacle_radius=float(spec["radius"]), obstacle_path=spec,
        )
        kw = tiers._self_motion_kwargs(scen)
        kw["plant"] = cfg["plant"]
        term, _ = tiers._zero_action_run(kw)
        if term != "collision":
            drops["moving_obstacle: no collision"] += 1
            continue
        name = f"train-moving_obstacle-{len(out) + 1:02d}"
        out.append({"name": name, "tier": "moving_obstacle",
                    "options": {"obstacle_path": dict(spec)},
                    "moving": {k: v for k, v in cand.items() if k != "path"}
                    | {"min_path_distance_to_eval_m": round(float(d_path), 4)}})
        say(f"  {name}: kept ({draws} draws, {runs} env runs)")
    report["counts"]["moving_obstacle"] = len(out)
    report["seconds"]["moving_obstacle"] = round(time.perf_counter() - t0, 1)
    report["draws"]["moving_obstacle"] = draws
    report["runs"] = {"moving_obstacle": runs}
    report["dropped"].update(drops)
    return out


def generate_pool(gen: dict[str, Any] | None = None, log: Any = None) -> dict[str, Any]:
    """Draw the pool document (with its sha256) by :data:`GENERATOR`'s procedure."""
    from leaderboard import planner, tiers
    from puma_gym.robot import params

    gen = dict(GENERATOR if gen is None else gen)
    say = log or (lambda *_: None)
    task = str(gen["task"])
    rng = np.random.default_rng(int(gen["seed"]))
    tool = params.DEFAULT_TOOL_LENGTH
    radius = float(params.OBSTACLE_RADIUS)
    run = tiers._run_geometry(task, tool)
    held_out = _eval_centres(task, every_tier=False)
    entries: list[dict[str, Any]] = []
    report: dict[str, Any] = {"counts": {}, "dropped": Counter(), "seconds": {}}

    def far_from_eval(centre: Any) -> bool:
        d = np.linalg.norm(held_out - np.asarray(centre), axis=1).min()
        return bool(d >= MIN_DISTANCE_TO_EVAL)

    if gen["n"].get("nominal", 0):
        entries.append({"name": "nominal-position", "tier": "nominal", "options": {
            "obstacle_centre": [float(v) for v in params.OBSTACLE_CENTRE],
            "obstacle_radius": radius}})
    for tier in ("near", "mismatch"):
        t0 = time.perf_counter()
        cfg = tiers.GENERATOR[tier]
        got = tries = 0
        while got < gen["n"][tier] and tries < 20 * gen["n"][tier]:
            tries += 1
            centre = tiers._offset_candidate(rng, cfg["obstacle_offset_m"])
            opts: dict[str, Any] = {"obstacle_centre": list(centre), "obstacle_radius": radius}
            if tier == "mismatch":
                opts["payload"] = float(round(rng.uniform(*cfg["payload_N"])))
                opts["mismatch"] = round(float(rng.uniform(*cfg["mismatch"])), 2)
            why = tiers._near_problem(run, centre, radius)
            if why is not None:
                report["dropped"][f"{tier}: {why.split(' (')[0].split(' ')[0]}"] += 1
                continue
            if not far_from_eval(centre):
                report["dropped"][f"{tier}: within {MIN_DISTANCE_TO_EVAL} m of an eval scenario"] += 1
                continue
            got += 1
            entries.append({"name": f"train-{tier}-{got:02d}", "tier": tier, "options": opts})
        report["counts"][tier] = got
        report["seconds"][tier] = round(time.perf_counter() - t0, 1)
    t0 = time.perf_counter()
    cfg = tiers.GENERATOR["blocking"]
    got = placements = draws = 0
    while (
        got < gen["n"]["blocking"]
        and placements < gen["max_blocking_placements"]
        and draws < cfg["max_draws_per_task"] * 5
    ):
        draws += 1
        placement, why = tiers._blocking_candidate(rng, run, cfg, tool)
        if placement is None:
            report["dropped"][f"blocking: {why}"] += 1
            continue
        placements += 1
        bcentre = list(placement.pop("centre"))
        placement.pop("radius")
        if placement["nominal_min_clearance_m"] >= 0.0:  # cannot happen (penetration >= 1 cm)
            report["dropped"]["blocking: no nominal collision"] += 1
            continue
        if not far_from_eval(bcentre):
            report["dropped"][f"blocking: within {MIN_DISTANCE_TO_EVAL} m of an eval scenario"] += 1
            continue
        if gen["blocking_solvable_only"]:
            res = planner.plan_self_motion(
                task, bcentre, radius, tool, seed=int(rng.integers(2**31)),
                max_evaluations=int(cfg["planner_evaluations"]),
            )
            if not res.found:
                report["dropped"]["blocking: no plan"] += 1
                say(f"  placement {placements}: no plan (best {res.min_clearance:.4f} m)")
                continue
            placement["planned_min_clearance_m"] = round(float(res.min_clearance), 5)
        got += 1
        entries.append({"name": f"train-blocking-{got:02d}", "tier": "blocking",
                        "options": {"obstacle_centre": bcentre, "obstacle_radius": radius},
                        "blocking": placement})
        say(f"  train-blocking-{got:02d}: kept ({placements} placements, {draws} draws)")
    report["counts"]["blocking"] = got
    report["seconds"]["blocking"] = round(time.perf_counter() - t0, 1)
    report["draws"] = {"blocking": draws}
    report["placements"] = {"blocking": placements}
    moving = int(gen["n"].get("moving_obstacle", 0)) > 0
    entries.extend(_moving_entries(gen, run, held_out, report, say))
    report["dropped"] = dict(sorted(report["dropped"].items()))
    record: dict[str, Any] = {
        **gen, "tiers": {k: tiers.GENERATOR[k] for k in ("near", "mismatch", "blocking")},
        "min_distance_to_eval_m": MIN_DISTANCE_TO_EVAL,
    }
    if moving:
        record["tiers"]["moving_obstacle"] = {
            **tiers.GENERATOR["moving_obstacle"], **gen.get("moving", {}).get("overrides", {})}
        record["min_path_distance_to_eval_m"] = MIN_PATH_DISTANCE_TO_EVAL
    doc = {
        "format": POOL_FORMAT,
        "description": "Training scenario pool of the residual self-motion agents "
        "(agents/train_scenarios.py; the leaderboard tiers' procedure with another seed)",
        "generator": record,
        "entries": entries,
        "report": report,
    }
    doc["sha256"] = canonical_hash(doc)
    return doc


def check_pool(path: str | Path) -> dict[str, Any]:
    """Verify a pool file: hash, and every centre held out from the evaluation set."""
    doc = read_pool_file(Path(path))
    task = doc["generator"]["task"]
    held_out = _eval_centres(task)
    eval_paths = _eval_paths(task)
    times = _episode_times()
    for e in doc["entries"]:
        if e["tier"] == "nominal":
            continue
        d = float(np.linalg.norm(held_out - _entry_centre(e), axis=1).min())
        if d < MIN_DISTANCE_TO_EVAL:
            raise PoolFileError(f"scenario pool {path}: {e['name']} is {d:.4f} m from an eval scenario")
        if "obstacle_path" in e["options"]:
            dp = min((path_distance(e["options"]["obstacle_path"], q, times) for q in eval_paths),
                     default=np.inf)
            if dp < MIN_PATH_DISTANCE_TO_EVAL:
                raise PoolFileError(
                    f"scenario pool {path}: {e['name']}'s path is {dp:.4f} m from an eval "
                    f"moving scenario's (at least {MIN_PATH_DISTANCE_TO_EVAL} m)"
                )
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m leaderboard.train_pool", description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--out", type=Path, help="write a new pool file (seeded, GENERATOR)")
    g.add_argument("--check", type=Path, help="verify a pool file")
    ap.add_argument("--version", type=int, choices=sorted(GENERATORS), default=2,
                    help="the pool version's procedure (GENERATORS; default 2)")
    args = ap.parse_args(argv)
    try:
        if args.check is not None:
            doc = check_pool(args.check)
        else:
            doc = generate_pool(GENERATORS[args.version],
                                log=lambda m: print(m, file=sys.stderr, flush=True))
            args.out.parent.mkdir(parents=True, exist_ok=True)
            tmp = args.out.with_suffix(".tmp")
            tmp.write_text(json.dumps(doc, indent=1) + "\n")
            tmp.replace(args.out)
    except PoolFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({"sha256": doc["sha256"], **doc["report"]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
