"""The thesis reproduction command on a shortened trajectory (0.5 s episodes)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from leaderboard import thesis


def test_thesis_reproduction_quick(tmp_path: Path) -> None:
    out = tmp_path / "thesis"
    rc = thesis.main(["--quick", "--plant", "analytic", "--out", str(out), "--no-progress", "--jobs", "2"])
    assert rc == 0
    cmp = pd.read_csv(out / "thesis_tables.csv")
    ref = thesis.thesis_values()
    # one comparison row per printed thesis value, every one evaluated, ratio = ours / thesis
    assert len(cmp) == len(ref)
    assert cmp["ours"].notna().all()
    nonzero = cmp["thesis"] != 0
    pd.testing.assert_series_equal(
        cmp.loc[nonzero, "ratio"], cmp.loc[nonzero, "ours"] / cmp.loc[nonzero, "thesis"], check_names=False
    )
    text = (out / "THESIS_TABLES.md").read_text()
    for table in ("2.1", "4.1", "4.8", "5.4"):
        assert f"Table {table}" in text
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert len(figures) == 7, figures  # one D2/D3 figure per controller
