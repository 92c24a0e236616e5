"""Can the acceptance of issue 14 item 3 be passed at all on the shipped held-out tiers?

The criterion asks a learned agent's success rate to beat the base controller's and every
thesis avoidance method's with the 95 % CI of the paired difference above zero. This runs
the same paired statistic (``leaderboard.acceptance._ci``: stratified bootstrap over
scenarios) for the oracle, ``reference/planned_self_motion``, whose proofs are the headroom
an agent could reach, against each reference, from the stored acceptance rows
(docs/notes/agents/acceptance_tiers_v2.json). If the oracle cannot pass, no agent can on
this tier set, whatever it learns.

    python tools/acceptance_power.py                       # the session-4 rows and tiers
    python tools/acceptance_power.py ROWS.json blocking,moving_blocking   # another run's
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from leaderboard.acceptance import THESIS_METHODS, _ci, _success_matrix

ROWS = Path(__file__).resolve().parents[1] / "docs/notes/agents/acceptance_tiers_v2.json"


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    path = Path(argv[0]) if argv else ROWS
    if path.stat().st_size > 64 << 20:
        raise SystemExit(f"error: {path} is larger than 64 MiB")
    data = json.loads(path.read_text())
    rows, tiers = data["rows"], data["tiers"]
    for tier in (argv[1].split(",") if len(argv) > 1 else ("blocking", "moving_obstacle")):
        wanted = list(tiers[tier])
        planned = _success_matrix(rows["planned"], wanted)
        print(f"{tier} ({len(wanted)} scenarios): planned success {planned.mean():.2f}")
        for ref in ("base", *THESIS_METHODS):
            r = _success_matrix(rows[ref], wanted)[0]
            ci = _ci(planned - r[None, :])
            wins = int(((planned[0] == 1) & (r == 0)).sum())
            losses = int(((planned[0] == 0) & (r == 1)).sum())
            verdict = "above zero" if ci["lo"] > 0 else "NOT above zero"
            print(f"  planned - {ref:18s} {ci['mean']:+.2f} [{ci['lo']:+.2f}, {ci['hi']:+.2f}]"
                  f"  ({wins} won, {losses} lost): {verdict}")
    # how many scenarios the tier would need: the oracle's observed win rate against the
    # repulsive velocity on blocking, replicated to n scenarios (a resampling sketch)
    wanted = list(tiers["blocking"])
    p = _success_matrix(rows["planned"], wanted)[0]
    r = _success_matrix(rows["repulsive_velocity"], wanted)[0]
    d = p - r
    for n in (9, 18, 30, 45):
        reps = np.resize(d, n)
        ci = _ci(reps[None, :])
        print(f"  blocking with {n:2d} scenarios of the same mix: planned - repulsive_velocity "
              f"{ci['mean']:+.2f} [{ci['lo']:+.2f}, {ci['hi']:+.2f}]")


if __name__ == "__main__":
    main()
