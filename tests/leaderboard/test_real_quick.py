"""The real quick leaderboard (physics, no fake evaluator) on a few agents.

The full ``--quick`` run (31 cells, about 45 s on 2 cores) is exercised by
``make leaderboard``; here a representative subset keeps the default suite fast.
"""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest

from leaderboard.cells import REQUIRED_COLUMNS

AGENTS = ["smc_mdi1/none", "casif1/repulsive_forces", "trivial/zero_self_motion"]


@pytest.mark.parametrize("plant", ["mujoco", "analytic"])
def test_quick_leaderboard_runs_real_cells(tmp_path: Path, plant: str) -> None:
    out = tmp_path / "results"
    cmd = [sys.executable, "-m", "leaderboard", "--quick", "--no-progress", "--no-figures",
           "--jobs", "1", "--plant", plant, "--out", str(out)]
    for a in AGENTS:
        cmd += ["--agent", a]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(out / "leaderboard.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    # deterministic agents on the deterministic thesis scenario run once (first seed)
    assert sorted(r["agent"] for r in rows) == sorted(AGENTS)
    for col in REQUIRED_COLUMNS:
        assert col in rows[0], col
    for r in rows:
        assert r["status"] == "ok", r["error"]
        assert r["plant"] == plant
        # half a second of the thesis trajectory: sub-millimetre tracking, no collision
        assert float(r["max_e_x_mm"]) < 1.0
        assert r["collided"] in ("0", "0.0", "False")
        assert float(r["min_clearance_m"]) > 0.0
