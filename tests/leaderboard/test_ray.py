"""The Ray executor, against a local Ray instance (skipped without Ray)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from leaderboard import registry, runner
from leaderboard.cells import Scenario
from leaderboard.runner import RunConfig, plan_cells, run_cells

pytestmark = pytest.mark.ray


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.pop("wall_s")
    return rows


def test_ray_executor_matches_the_process_pool(
    tmp_path: Path, fake_evaluator: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'puma-gym[ray]')")
    monkeypatch.setenv("PUMA_FAKE_CRASH", "casif1/none")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    agents = registry.resolve_agents(["smc_mdi1/none", "casif1/none", "trivial/random_self_motion"])
    cells = plan_cells(agents, [Scenario(name="thesis", group="nominal")], [0, 1])
    run_cells(cells, RunConfig(out_dir=tmp_path / "local", jobs=1, progress=False))
    out = run_cells(
        cells, RunConfig(out_dir=tmp_path / "ray", jobs=2, executor="ray", progress=False)
    )
    assert out.n_run == len(cells) == 4 and out.n_failed == 1  # the crash is recorded, not fatal
    assert _rows(tmp_path / "ray" / runner.CSV_NAME) == _rows(tmp_path / "local" / runner.CSV_NAME)
