"""The learned agents on their own training pool's entries (not held out).

    python tools/agents_train_pool_check.py --tiers blocking,moving_obstacle \\
        DIR [DIR ...]

A diagnosis for docs/notes/agents_results.md section 0.3: whether a failure on the
held-out tiers is a generalisation gap or a failure to learn. Each checkpoint (and the base
controller, zero self-motion, in the first checkpoint's interface) runs one deterministic
episode per selected pool entry in the batched env (``leaderboard.acceptance.run_batched``, the
entry's own reset options); prints the successes per tier (``leaderboard.acceptance.success``)
and the collisions.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from types import SimpleNamespace


def main(argv: list[str] | None = None) -> int:
    from agents.loading import load_agent
    from agents.train_scenarios import DEFAULT_POOL
    from leaderboard.acceptance import _Zero, run_batched
    from leaderboard.train_pool import check_pool

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoints", nargs="+", type=Path)
    ap.add_argument("--pool", type=Path, default=DEFAULT_POOL)
    ap.add_argument("--tiers", default="blocking,moving_obstacle")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    tiers = args.tiers.split(",")
    entries = [e for e in check_pool(args.pool)["entries"] if e["tier"] in tiers]
    if not entries:
        ap.error(f"--tiers {args.tiers}: no entry of {args.pool} is in these tiers")
    names = [SimpleNamespace(name=e["name"]) for e in entries]
    options = [e["options"] for e in entries]
    out: dict[str, list[dict]] = {}
    interface = None
    for path in args.checkpoints:
        agent = load_agent(path, task="position")
        kw = dict(agent.env_kwargs)
        interface = interface or kw
        out[str(path)] = run_batched(agent, kw, names, options)
    out["base"] = run_batched(_Zero(), interface or {}, names, options)
    for who, rows in out.items():
        per = []
        for t in tiers:
            sel = [r for r, e in zip(rows, entries, strict=True) if e["tier"] == t]
            ok = sum(r["success"] for r in sel)
            col = sum(r["termination"] == "collision" for r in sel)
            per.append(f"{t} {ok}/{len(sel)} (collisions {col})")
        print(f"{who}: " + ", ".join(per), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
