"""A freshly drawn verdict set for one retraining of the agents (issue 14 item 3).

The acceptance of a retraining is decided on the held-out ``blocking`` and
``moving_blocking`` tiers of the position task. Once a retraining has been evaluated on
them, a later one designed after seeing those results would be selected on them; so each
retraining is evaluated on tiers **drawn for it, before it trains** (the rule of
docs/notes/agents_results.md, section 0.5). This module draws such a set:

* the ``blocking`` tier (position task, :data:`N_BLOCKING` scenarios) with the blocking
  tier's placement draw and judgement (:func:`leaderboard.tiers.blocking_extension`: the base
  controller collides, a verified plan of the self-motion clears the sphere) from the
  generator ``default_rng([seed, 2, draw])``;
* the ``moving_blocking`` tier (position, :data:`N_MOVING_BLOCKING`) with
  :func:`leaderboard.tiers.moving_blocking_tier` from ``default_rng([seed, 6, draw])``;
* both held out from the training pool the retraining uses (``pool_file``,
  :class:`leaderboard.held_out.PoolHoldOut`: start centres >= 5 mm, paths >= 5 cm away);
* the other tiers' position-task entries (``nominal``, ``near``, ``mismatch``,
  ``random_trajectory``, ``moving_obstacle``, on which the tracking criterion is also judged)
  and their plans copied unchanged from the shipped set (``leaderboard/scenarios_v2.json``;
  the pools were drawn held out from them: ``python -m leaderboard.train_pool --check``).

The result is a set of the shipped format (:data:`leaderboard.tiers.FORMAT`, its own plan
file, verified by :func:`leaderboard.tiers.load_tier_set` before it is written) that
``python -m leaderboard.acceptance --scenarios FILE`` evaluates. The leaderboard does not read
it: its ranking stays on the shipped set.

``python -m leaderboard.verdict_set --draw 4 --pool agents/pools/train_pool_v3.json
--out leaderboard/verdict/verdict_v4.json`` (about a minute on the shared 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from leaderboard.scenarios import content_hash
from leaderboard.tiers import (
    DEFAULT_OUT,
    FORMAT,
    GENERATOR,
    TIERS,
    TierFileError,
    _read_json,
    _write_extended,
    blocking_extension,
    load_tier_set,
    moving_blocking_tier,
)

__all__ = ["TASK", "VERDICT_TIERS", "KEPT_TIERS", "N_BLOCKING", "N_MOVING_BLOCKING",
           "MAX_BLOCKING_PLACEMENTS", "draw_verdict_set", "main"]

TASK = "position"
VERDICT_TIERS: tuple[str, ...] = ("blocking", "moving_blocking")
KEPT_TIERS: tuple[str, ...] = ("nominal", "near", "mismatch", "random_trajectory", "moving_obstacle")
N_BLOCKING = 20
"""Blocking scenarios drawn (the shipped position tier's count, section 0.4's test)."""
N_MOVING_BLOCKING = 10
MAX_BLOCKING_PLACEMENTS = 200
"""Planner runs allowed for the blocking tier: about 1 placement in 4 gets a verified plan
(the extension's 11 of 43), so 200 leave room for 20."""
ROOT = Path(__file__).resolve().parents[1]


def _rel(path: Path) -> str:
    try:
        return str(path.resolve().relative_to(ROOT))
    except ValueError:
        return str(path.resolve())


def draw_verdict_set(
    draw: int, pool_file: str | Path, source: str | Path = DEFAULT_OUT, log: Any = None,
    tiers: tuple[str, ...] = VERDICT_TIERS, n_blocking: int = N_BLOCKING,
    n_moving_blocking: int = N_MOVING_BLOCKING,
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """(the set's document without ``plan_file``/``sha256``, its plan records by name, the
    wall times s) of verdict draw ``draw`` (an integer >= 1, the stream key appended to the
    shipped set's seed and tier index), held out from the training pool ``pool_file``, the
    kept tiers taken from the verified set ``source``. ``tiers``: the verdict tiers drawn (a
    power extension may draw one alone), ``n_blocking`` / ``n_moving_blocking`` their sizes
    (1-100; the caps of the draw grow with them). TierFileError names a bad file."""
    from leaderboard.held_out import PoolHoldOut

    if isinstance(draw, bool) or not isinstance(draw, int) or draw < 1:
        raise ValueError(f"draw must be an integer >= 1, got {draw!r}")
    if not tiers or len(set(tiers)) != len(tiers) or any(t not in VERDICT_TIERS for t in tiers):
        raise ValueError(f"tiers must name verdict tiers of {list(VERDICT_TIERS)}, each once, "
                         f"got {list(tiers)}")
    for name, n in (("n_blocking", n_blocking), ("n_moving_blocking", n_moving_blocking)):
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 100:
            raise ValueError(f"{name} must be an integer in [1, 100], got {n!r}")
    src_path = Path(source)
    src = load_tier_set(src_path)
    src_doc = _read_json(src_path, "scenario file")
    src_plans = {} if src.plan_file is None else _read_json(Path(src.plan_file), "plan file")["plans"]
    seed = int(src_doc["generator"]["seed"])
    pool = Path(pool_file)
    hold_out = PoolHoldOut(pool)  # raises naming the pool file if it is not a pool
    if hold_out.task != TASK:
        raise ValueError(f"pool_file {pool}: its task is {hold_out.task!r}; a verdict set is drawn "
                         f"for the {TASK!r} task's pool")
    kept = [e for e in src_doc["scenarios"] if e.get("task") == TASK and e.get("tier") in KEPT_TIERS]
    plans: dict[str, Any] = {}
    for e in kept:
        plan = (e.get("proof") or {}).get("plan")
        if plan is not None:
            plans[plan] = src_plans[plan]
    seconds: dict[str, Any] = {}
    block: list[Any] = []
    moving: list[Any] = []
    report: dict[str, Any] = {}
    max_placements = MAX_BLOCKING_PLACEMENTS * -(-n_blocking // N_BLOCKING)
    if "blocking" in tiers:
        t0 = time.perf_counter()
        block, bplans, report["blocking"] = blocking_extension(
            seed, (TASK,), {TASK: 0}, log, hold_out=hold_out, draw=draw,
            n_per_task={TASK: n_blocking}, max_placements_per_task=max_placements,
        )
        seconds["blocking"] = round(time.perf_counter() - t0, 1)
        plans.update(bplans)
    if "moving_blocking" in tiers:
        t0 = time.perf_counter()
        moving, mplans, report["moving_blocking"] = moving_blocking_tier(
            seed, (TASK,), n_moving_blocking, log, hold_out=hold_out, draw=draw,
            budget_scale=-(-n_moving_blocking // N_MOVING_BLOCKING),
        )
        seconds["moving_blocking"] = round(time.perf_counter() - t0, 1)
        plans.update(mplans)
    for part in report.values():
        part.pop("seconds", None)
    doc: dict[str, Any] = {
        "format": FORMAT,
        "description": (
            f"Verdict draw {draw} (leaderboard/verdict_set.py): the {TASK} task's "
            + " and ".join(f"{t} ({n_blocking if t == 'blocking' else n_moving_blocking})"
                           for t in tiers)
            + f" drawn afresh, held out from the training pool {_rel(pool)}; the other tiers' "
            f"{TASK} entries copied from {_rel(src_path)}. For leaderboard.acceptance "
            "--scenarios; the leaderboard does not read it."
        ),
        "generator": {
            "seed": seed,
            "draw": draw,
            "streams": {"blocking": [seed, TIERS.index("blocking"), draw],
                        "moving_blocking": [seed, TIERS.index("moving_blocking"), draw]},
            "tasks": [TASK],
            "source": {"path": _rel(src_path), "sha256": src.sha256},
            # sha256: the file's bytes (draws 4 and 5 recorded only this); pool_sha256: the
            # pool's own content hash, the one a checkpoint's config.json records
            "pool_file": {"path": _rel(pool), "sha256": _pool_sha(pool),
                          "pool_sha256": _pool_content_sha(pool)},
            "verdict_tiers": list(tiers),
            "blocking": GENERATOR["blocking"],
            "n_blocking": n_blocking if "blocking" in tiers else 0,
            "max_blocking_placements": max_placements,
            "moving_obstacle": GENERATOR["moving_obstacle"],
            "moving_blocking": GENERATOR["moving_blocking"],
            "n_moving_blocking": n_moving_blocking if "moving_blocking" in tiers else 0,
            "moving_blocking_budget_scale": -(-n_moving_blocking // N_MOVING_BLOCKING),
            "planner": src_doc["generator"].get("planner"),
        },
        "tiers": list(TIERS),
        "scenarios": kept + [s.to_dict() for s in block] + [s.to_dict() for s in moving],
        "report": report,
    }
    return doc, plans, seconds


def _pool_content_sha(pool: Path) -> str:
    from agents.train_scenarios import pool_sha256

    return pool_sha256(pool)


def _pool_sha(pool: Path) -> str:
    import hashlib

    from agents.train_scenarios import read_pool_file

    read_pool_file(pool)  # size-bounded and validated
    return hashlib.sha256(pool.read_bytes()).hexdigest()


def write_verdict_set(doc: dict[str, Any], plans: dict[str, Any], out: Path) -> dict[str, Any]:
    """Write the set at ``out`` and its plan file at ``out``'s ``planned/<stem>_plans.json``,
    verified together first (:func:`leaderboard.tiers._write_extended`); returns the document
    as written (with ``plan_file`` and ``sha256``)."""
    from leaderboard.planned import plans_document

    plan_path = out.parent / "planned" / f"{out.stem}_plans.json"
    pdoc = plans_document(plans)
    doc = dict(doc)
    doc["plan_file"] = {"path": os.path.relpath(plan_path.resolve(), out.resolve().parent),
                        "sha256": pdoc["sha256"]}
    doc["sha256"] = content_hash(doc)
    _write_extended(out, doc, pdoc, plan_path)
    return doc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m leaderboard.verdict_set",
                                 description=__doc__.split("\n")[0])
    ap.add_argument("--draw", type=int, required=True, help="the verdict draw's number (>= 1)")
    ap.add_argument("--pool", type=Path, required=True,
                    help="the training pool the retraining uses (held out from it)")
    ap.add_argument("--source", type=Path, default=DEFAULT_OUT,
                    help="the set whose other tiers are copied (default: the shipped set)")
    ap.add_argument("--out", type=Path, required=True, help="the set file to write")
    ap.add_argument("--tiers", default=",".join(VERDICT_TIERS),
                    help=f"the verdict tiers to draw (default: {','.join(VERDICT_TIERS)})")
    ap.add_argument("--n-blocking", type=int, default=N_BLOCKING)
    ap.add_argument("--n-moving-blocking", type=int, default=N_MOVING_BLOCKING)
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    if args.out.exists():
        print(f"error: --out {args.out} exists; a verdict draw is written once "
              "(remove it to redraw)", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        chosen = tuple(t for t in args.tiers.split(",") if t)
        doc, plans, seconds = draw_verdict_set(
            args.draw, args.pool, args.source, log=print, tiers=chosen,
            n_blocking=args.n_blocking, n_moving_blocking=args.n_moving_blocking,
        )
        for tier, n in (("blocking", args.n_blocking), ("moving_blocking", args.n_moving_blocking)):
            if tier not in chosen:
                continue
            got = sum(1 for e in doc["scenarios"] if e["tier"] == tier)
            if got < n:
                print(f"error: draw {args.draw}: only {got} of {n} {tier} scenarios within the "
                      "budget; nothing written", file=sys.stderr)
                return 2
        doc = write_verdict_set(doc, plans, args.out)
    except (TierFileError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({**doc["report"], "seconds": seconds}, indent=1))
    print(f"wrote {args.out} (sha256 {doc['sha256']}, {len(doc['scenarios'])} scenarios) in "
          f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
