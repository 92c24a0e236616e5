"""The runner: planning, atomic CSV, crashes, interruption and resume, the process pool."""

from __future__ import annotations

import csv
import gzip
import io
import json
from pathlib import Path

import pandas as pd
import pytest

from leaderboard import registry, runner
from leaderboard.cells import REQUIRED_COLUMNS, Scenario
from leaderboard.runner import ResumeError, RunConfig, plan_cells, run_cells

SCENARIOS = [
    Scenario(name="thesis", group="nominal"),
    Scenario(name="eval-a", task="position", payload=200.0, mismatch=0.1),
]


def _agents(*names: str):
    return registry.resolve_agents(list(names))


def _cells():
    return plan_cells(
        _agents("smc_mdi1/*", "computed_torque/none", "trivial/random_self_motion"),
        SCENARIOS,
        [0, 1],
    )


def _csv_without_wall(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.pop("wall_s")
    return rows


def test_plan_deterministic_and_stochastic_agents() -> None:
    cells = _cells()
    # 5 deterministic agents x 2 scenarios x first seed, 1 stochastic x 2 x 2 seeds
    assert len(cells) == 5 * 2 + 2 * 2
    assert {c.seed for c in cells if not c.agent.stochastic} == {0}
    assert len({c.key for c in cells}) == len(cells)
    only_pos = registry.AgentSpec(name="p", kind="sb3", controller="smc_mdi1", task="position")
    assert [c.scenario.name for c in plan_cells([only_pos], SCENARIOS, [0])] == ["eval-a"]
    with pytest.raises(ValueError, match="duplicate"):
        plan_cells(_agents("smc_mdi1/none") * 2, SCENARIOS, [0])


def test_run_writes_one_row_per_cell(tmp_path: Path, fake_evaluator: str) -> None:
    cells = _cells()
    out = run_cells(cells, RunConfig(out_dir=tmp_path, jobs=1, progress=False))
    assert out.n_run == len(cells) and out.n_failed == 0
    df = pd.read_csv(tmp_path / runner.CSV_NAME)
    assert list(df.columns[: len(REQUIRED_COLUMNS) - 1]) == list(REQUIRED_COLUMNS[:-1])
    assert set(REQUIRED_COLUMNS) <= set(df.columns)
    assert list(df["key"]) == [c.key for c in cells]  # plan order
    assert (df["status"] == "ok").all() and (df["wall_s"] >= 0).all()
    assert set(df["agent"]) == {c.agent.name for c in cells}  # identity from the cell, not run_cell
    pos = df[df["task"] == "position"]
    assert pos["max_e_alpha_deg"].isna().all() and pos["max_e_x_mm"].notna().all()
    # traces saved for the nominal scenario only, gzip CSV, referenced from the row
    nominal = df[df["scenario"] == "thesis"]
    assert nominal["traces"].notna().all() and df[df["scenario"] != "thesis"]["traces"].isna().all()
    tr = pd.read_csv(tmp_path / nominal["traces"].iloc[0])
    assert {"t", "D2", "D3", "tau_1", "e_x_mm"} <= set(tr.columns)
    prov = json.loads((tmp_path / runner.JSON_NAME).read_text())
    assert prov["status"] == "complete" and prov["counts"]["run"] == len(cells)
    key = cells[0].key
    assert prov["cells"][key]["env_kwargs"]["payload"] == 315.0
    assert {"package", "git", "machine", "libraries", "agents", "scenarios"} <= set(prov)
    assert not list(tmp_path.glob(".*.tmp"))


def test_crashing_cell_is_recorded_and_the_run_goes_on(
    tmp_path: Path, fake_evaluator: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("PUMA_FAKE_CRASH", "smc_mdi1/repulsive_forces")
    cells = _cells()
    out = run_cells(cells, RunConfig(out_dir=tmp_path, jobs=1, progress=False))
    df = pd.read_csv(tmp_path / runner.CSV_NAME)
    bad = df[df["status"] == "failed"]
    assert out.n_failed == 2 and len(df) == len(cells)
    assert set(bad["agent"]) == {"smc_mdi1/repulsive_forces"}
    assert bad["error"].str.contains("RuntimeError: fake crash").all()
    # --resume --retry-failed runs the failed cells again
    monkeypatch.delenv("PUMA_FAKE_CRASH")
    again = run_cells(
        cells, RunConfig(out_dir=tmp_path, jobs=1, progress=False, resume=True, retry_failed=True)
    )
    assert again.n_run == 2 and again.n_failed == 0


def test_a_dying_worker_fails_only_its_own_cell(
    tmp_path: Path, fake_evaluator: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """F4: a cell whose evaluator kills its worker (os._exit) breaks the pool under the
    sound cell running beside it; only the dying cell is recorded as failed, the sound
    one (and every later cell) is re-run and recorded ok, once each."""
    sync = tmp_path / "sync"
    sync.mkdir()
    monkeypatch.setenv("PUMA_FAKE_DIE", "computed_torque/none")
    monkeypatch.setenv("PUMA_FAKE_SYNC", str(sync))
    agents = _agents("computed_torque/none", "smc_mdi1/none", "casif1/none", "casif2/none")
    cells = plan_cells(agents, SCENARIOS[:1], [0])
    out = run_cells(cells, RunConfig(out_dir=tmp_path / "out", jobs=2, progress=False))
    assert (sync / "dying").exists()  # the death happened (with a sound cell in flight)
    df = pd.read_csv(tmp_path / "out" / runner.CSV_NAME, keep_default_na=False)
    assert len(df) == len(cells) and df["key"].is_unique
    by = df.set_index("agent")
    assert by.loc["computed_torque/none", "status"] == "failed"
    assert "worker process died" in by.loc["computed_torque/none", "error"]
    sound = df[df["agent"] != "computed_torque/none"]
    assert (sound["status"] == "ok").all(), sound[["agent", "status", "error"]]
    assert (sound["error"] == "").all()
    assert out.n_failed == 1 and out.n_run == len(cells)


def test_resume_after_interruption_gives_the_same_csv(
    tmp_path: Path, fake_evaluator: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    cells = _cells()
    ref_dir, dir_ = tmp_path / "ref", tmp_path / "run"
    run_cells(cells, RunConfig(out_dir=ref_dir, jobs=1, progress=False))
    monkeypatch.setenv("PUMA_FAKE_INTERRUPT_AFTER", "6")
    import tests.leaderboard.conftest as conf

    conf._CALLS["n"] = 0
    with pytest.raises(KeyboardInterrupt):
        run_cells(cells, RunConfig(out_dir=dir_, jobs=1, progress=False))
    partial = pd.read_csv(dir_ / runner.CSV_NAME)  # a complete, readable file
    assert len(partial) == 5
    assert json.loads((dir_ / runner.JSON_NAME).read_text())["status"] == "interrupted"
    monkeypatch.delenv("PUMA_FAKE_INTERRUPT_AFTER")
    out = run_cells(cells, RunConfig(out_dir=dir_, jobs=1, progress=False, resume=True))
    assert out.n_skipped == 5 and out.n_run == len(cells) - 5
    assert _csv_without_wall(dir_ / runner.CSV_NAME) == _csv_without_wall(ref_dir / runner.CSV_NAME)
    # resuming a complete run runs nothing
    assert run_cells(cells, RunConfig(out_dir=dir_, jobs=1, progress=False, resume=True)).n_run == 0


def test_resume_refuses_another_scenario_set(tmp_path: Path, fake_evaluator: str) -> None:
    cells = _cells()[:2]
    run_cells(
        cells,
        RunConfig(
            out_dir=tmp_path, jobs=1, progress=False, provenance={"scenario_sha256": "a" * 64}
        ),
    )
    before = (tmp_path / runner.CSV_NAME).read_bytes()
    with pytest.raises(ResumeError, match="scenario set"):
        run_cells(
            cells,
            RunConfig(
                out_dir=tmp_path,
                jobs=1,
                progress=False,
                resume=True,
                provenance={"scenario_sha256": "b" * 64},
            ),
        )
    assert (tmp_path / runner.CSV_NAME).read_bytes() == before
    (tmp_path / runner.CSV_NAME).write_text("garbage\n")
    with pytest.raises(ResumeError, match="not a leaderboard CSV"):
        run_cells(cells, RunConfig(out_dir=tmp_path, jobs=1, progress=False, resume=True))


def test_process_pool_matches_in_process(tmp_path: Path, fake_evaluator: str) -> None:
    cells = _cells()
    run_cells(cells, RunConfig(out_dir=tmp_path / "serial", jobs=1, progress=False))
    out = run_cells(cells, RunConfig(out_dir=tmp_path / "pool", jobs=2, progress=False))
    assert out.n_run == len(cells) and out.n_failed == 0
    assert _csv_without_wall(tmp_path / "pool" / runner.CSV_NAME) == _csv_without_wall(
        tmp_path / "serial" / runner.CSV_NAME
    )


def test_canonical_values_and_trace_downsampling(tmp_path: Path) -> None:
    assert runner._fmt(0.1 + 0.2) == "0.30000000000000004"
    assert runner._fmt(float("nan")) == "" and runner._fmt(None) == ""
    assert runner._fmt(True) == "1" and runner._fmt("a\nb") == "a | b"
    df = pd.DataFrame({"t": range(10_001), "D2": 1.0})
    path = tmp_path / "tr.csv.gz"
    runner._write_traces(path, df)
    back = pd.read_csv(io.BytesIO(gzip.decompress(path.read_bytes())))
    assert len(back) <= runner.MAX_TRACE_ROWS + 1 and back["t"].iloc[-1] == 10_000


def test_ctrl_c_just_after_the_csv_replace_keeps_row_and_trace(
    tmp_path: Path, fake_evaluator: str, monkeypatch: pytest.MonkeyPatch,
    sigint_deliverable: None,
) -> None:
    """Regression (CI, stop 19): a SIGINT landing between the CSV's ``os.replace`` and the
    end of recording made the rollback delete the trace file the CSV on disk already named,
    so ``--resume`` refused the folder. The signal is now held until the row is recorded:
    the interrupt still arrives, and the folder on disk stays consistent."""
    import os
    import select
    import signal
    import threading

    # The signal goes to another thread, as a process-directed Ctrl-C may (the process
    # pool's manager thread): blocking it in the main thread alone is not enough.
    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=True)
    other.start()
    real_replace = os.replace
    # The C-level handler writes to the wakeup fd when it runs: waiting for that byte makes
    # sure the signal was taken right after the replace, inside the recording. (pthread_kill
    # only queues it for the other thread, which a loaded machine may schedule late: the
    # interrupt then came after the recording, a legitimate Ctrl-C elsewhere, and the test
    # flaked.)
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    old_wakeup = signal.set_wakeup_fd(wake_w)

    def replace_then_sigint(src, dst):  # type: ignore[no-untyped-def]
        real_replace(src, dst)
        if str(dst).endswith(runner.CSV_NAME):
            signal.pthread_kill(other.ident, signal.SIGINT)
            taken = b""
            while bytes([signal.SIGINT]) not in taken:  # (another signal's byte: wait on)
                assert select.select([wake_r], [], [], 30.0)[0], "SIGINT not taken within 30 s"
                taken += os.read(wake_r, 16)

    monkeypatch.setattr(runner.os, "replace", replace_then_sigint)
    cells = _cells()
    try:
        with pytest.raises(KeyboardInterrupt):
            run_cells(cells, RunConfig(out_dir=tmp_path, jobs=1, progress=False, traces="all"))
    finally:
        signal.set_wakeup_fd(old_wakeup)
        os.close(wake_r)
        os.close(wake_w)
    monkeypatch.setattr(runner.os, "replace", real_replace)
    stop.set()
    rows = pd.read_csv(tmp_path / runner.CSV_NAME, keep_default_na=False)
    assert len(rows) == 1 and rows["traces"].iloc[0] != ""
    assert (tmp_path / rows["traces"].iloc[0]).is_file()
    out = run_cells(
        cells, RunConfig(out_dir=tmp_path, jobs=1, progress=False, resume=True, traces="all")
    )
    assert out.n_skipped == 1 and out.n_run == len(cells) - 1


def test_resume_with_a_missing_trace_file_names_the_row(
    tmp_path: Path, fake_evaluator: str
) -> None:
    """A row whose trace file was deleted (by hand, or by the stop-19 bug) is refused with
    the CSV line, the key and what to do, not a bare "cannot read <file>"."""
    cells = _cells()[:2]
    run_cells(cells, RunConfig(out_dir=tmp_path, jobs=1, progress=False, traces="all"))
    rows = pd.read_csv(tmp_path / runner.CSV_NAME, keep_default_na=False)
    (tmp_path / rows["traces"].iloc[0]).unlink()
    with pytest.raises(ResumeError, match=r"line 2 \(key .*No such file.*remove the row"):
        run_cells(
            cells, RunConfig(out_dir=tmp_path, jobs=1, progress=False, resume=True, traces="all")
        )


def test_store_csv_text_is_the_reference_text(tmp_path: Path) -> None:
    """The store's kept lines give the text of ``_csv_text`` of its sorted rows, through
    adds, replacements, a row with a column no other row has, and its removal."""
    from leaderboard import runner

    base = {"agent": "a", "scenario": "s", "seed": "0", "status": "ok", "row_sha256": "x"}
    rows = [{**base, "key": f"k{i}", "max_e_x_mm": str(i / 7)} for i in range(6)]
    st = runner._Store(tmp_path, {r["key"]: 5 - i for i, r in enumerate(rows)})

    def same() -> bool:
        return st._csv_text() == runner._csv_text(st._sorted())

    st.load(rows[:2])
    assert same()
    for r in rows[2:]:
        st._put(r["key"], r)
        assert same()
    odd = {**rows[3], "extra_col": "1,2"}  # a quoted value in a column of its own
    st._put(odd["key"], odd)
    assert same() and "extra_col" in st._csv_text().splitlines()[0]
    st._put(odd["key"], rows[3])
    assert same() and "extra_col" not in st._csv_text().splitlines()[0]
    st._put("k0", None)
    assert same()


def test_worker_threads_share_the_cores() -> None:
    """Pool workers get their share of the cores for numba/torch (at least one thread)."""
    import os

    from leaderboard.runner import worker_threads

    cores = len(os.sched_getaffinity(0))
    assert worker_threads(1) == cores
    assert worker_threads(cores) == 1
    assert worker_threads(10 * cores) == 1
    assert worker_threads(0) == cores  # (a pool of no workers is not made; no division by 0)
