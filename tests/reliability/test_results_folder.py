"""The results folder of ``python -m leaderboard`` (issue 18 R6, R8, R11).

* R6 one writer per folder: the lock file ``.leaderboard.lock`` (pid, host, start, command);
  a second run exits 2 naming the first; a stale lock (its owner killed) is taken over with
  a note; a lock of another host is left alone; the lock is released on every exit path.
* R8 file-system errors end with ``error: ...`` naming the file, status 2, no traceback; the
  CSV intact, ``leaderboard.json`` at ``status: failed`` with the reason, no trace file
  that no row references, no temporary file left: ``leaderboard.csv`` being a folder, a
  full disk (a real 200 KB tmpfs when this process may mount one, and an injected ENOSPC
  on the n-th write everywhere), a read-only ``traces/`` (a read-only bind mount).
* R11 ``--resume`` keeps a row only if it belongs to the plan (or to a run recorded in
  ``leaderboard.json``), has the planned cell's identity, and matches its checksum and
  trace file; anything else is refused (exit 2 naming the row), never kept silently.
* R11 provenance writes nothing: ``.git/index`` is untouched by :func:`git_state`.

The cells are evaluated by the deterministic fake of ``tests/leaderboard/conftest.py`` (the
folder handling is under test here, not the physics).
"""

from __future__ import annotations

import contextlib
import csv
import errno
import gzip
import io
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from leaderboard import lock, runner
from leaderboard.__main__ import main
from puma_gym import provenance
from tests.leaderboard.conftest import FAKE_EVALUATOR

REPO = Path(__file__).resolve().parents[2]
BASE = [
    "--quick", "--plant", "analytic", "--scenarios", "thesis", "--seeds", "0", "--jobs", "1",
    "--no-figures", "--no-progress", "--reps", "10", "--evaluator", FAKE_EVALUATOR,
]  # fmt: skip
TWO = ["--agent", "smc_mdi1/none", "--agent", "casif1/none"]


@pytest.fixture(autouse=True)
def _no_fake_switches(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in ("CRASH", "INTERRUPT_AFTER", "SLEEP", "DIE", "SYNC"):
        monkeypatch.delenv(f"PUMA_FAKE_{name}", raising=False)
    import tests.leaderboard.conftest as conf

    conf._CALLS["n"] = 0


def run(out: Path, *argv: str) -> tuple[int, str, str]:
    """``python -m leaderboard`` in this process: (status, stdout, stderr)."""
    err, std = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
        rc = main([*BASE, "--out", str(out), *argv])
    return rc, std.getvalue(), err.getvalue()


def rows(out: Path) -> list[dict[str, str]]:
    with open(out / runner.CSV_NAME, newline="") as fh:
        return list(csv.DictReader(fh))


def write_rows(out: Path, table: list[dict[str, str]]) -> None:
    with open(out / runner.CSV_NAME, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(table[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(table)


def reseal(row: dict[str, str], out: Path) -> None:
    """Recompute a row's checksum as the runner would (a forger who knows the scheme)."""
    trace_sha = None
    if row.get("traces") and (out / row["traces"]).is_file():
        import hashlib

        trace_sha = hashlib.sha256((out / row["traces"]).read_bytes()).hexdigest()
    row[runner.CHECKSUM_COLUMN] = runner.row_checksum(row, trace_sha)


def doc(out: Path) -> dict:
    return json.loads((out / runner.JSON_NAME).read_text())


def assert_consistent(out: Path) -> None:
    """The folder after any failure: a readable CSV whose trace files exist, no trace file
    that no row references, no temporary file, no lock file."""
    referenced: set[str] = set()
    if (out / runner.CSV_NAME).is_file():
        df = pd.read_csv(out / runner.CSV_NAME, keep_default_na=False)
        for t in df["traces"]:
            if t:
                assert (out / t).is_file(), f"row references a missing trace {t}"
                referenced.add(t)
    traces = out / runner.TRACES_DIR
    present = (
        {f"{runner.TRACES_DIR}/{p.name}" for p in traces.glob("*")} if traces.is_dir() else set()
    )
    assert present <= referenced, f"orphaned trace files: {sorted(present - referenced)}"
    leftovers = [p for p in out.rglob("*") if p.name.endswith(".tmp")]
    assert not leftovers, leftovers
    assert not (out / lock.LOCK_NAME).exists()


def assert_failed_doc(out: Path, *needles: str) -> None:
    d = doc(out)
    assert d["status"] == "failed", d["status"]
    for n in needles:
        assert n in d["error"], (n, d["error"])
    assert d["runs"][-1]["status"] == "failed"


# ----------------------------------------------------------------------------- R6: the lock
_HOLDER = (
    "import sys, time\n"
    "from leaderboard import lock\n"
    "held = lock.acquire(sys.argv[1], ['held', 'by', 'the', 'test'])\n"
    "print('locked', flush=True)\n"
    "time.sleep(120)\n"
)


@contextlib.contextmanager
def holder(out: Path) -> Iterator[subprocess.Popen[str]]:
    """Another process holding the folder's lock (killed with SIGKILL on exit)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLDER, str(out)], cwd=REPO, env=env, stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "locked"
        yield proc
    finally:
        proc.kill()
        proc.wait(timeout=30)


def test_a_second_writer_exits_2_naming_the_first_and_a_killed_ones_lock_is_taken_over(
    tmp_path: Path,
) -> None:
    out = tmp_path / "out"
    with holder(out) as proc:
        rc, _, err = run(out, *TWO)
        assert rc == 2, err
        assert err.startswith("error: results folder") or "\nerror: results folder" in err
        assert f"pid {proc.pid} on host {socket.gethostname()}" in err
        assert "held by the test" in err and "Traceback" not in err
        assert sorted(p.name for p in out.iterdir()) == [lock.LOCK_NAME]  # wrote nothing
    # the holder was killed with SIGKILL: its lock file names a dead pid, the flock is free
    assert json.loads((out / lock.LOCK_NAME).read_text())["pid"] == proc.pid
    rc, _, err = run(out, *TWO)
    assert rc == 0, err
    assert "note: taking over the stale lock" in err and f"pid {proc.pid}" in err
    assert [r["agent"] for r in rows(out)] == ["smc_mdi1/none", "casif1/none"]
    assert_consistent(out)  # the lock file is gone after the run


def gated_cell(cell: Any) -> Any:
    """Evaluator of the concurrency test: the fake evaluation, once
    ``$PUMA_REL_GATE/release`` exists (so the first run is mid-cells for as long as the
    test needs, however loaded the machine)."""
    from tests.leaderboard.conftest import fake_run_cell

    release = Path(os.environ["PUMA_REL_GATE"]) / "release"
    t_end = time.monotonic() + 300
    while not release.exists() and time.monotonic() < t_end:
        time.sleep(0.05)
    return fake_run_cell(cell)


def test_two_concurrent_leaderboard_runs_on_one_folder(tmp_path: Path) -> None:
    """The issue's reproduction: two ``python -m leaderboard --out C`` seconds apart. The
    second exits 2 naming the first; the first completes with its own rows only."""
    out = tmp_path / "out"
    gate = tmp_path / "gate"
    gate.mkdir()
    env = dict(os.environ, PYTHONPATH=str(REPO), PUMA_REL_GATE=str(gate))
    argv = [*BASE, "--out", str(out), "--agent", "smc_mdi1/*"]
    argv[argv.index(FAKE_EVALUATOR)] = "tests.reliability.test_results_folder:gated_cell"
    first = subprocess.Popen(
        [sys.executable, "-m", "leaderboard", *argv],
        cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        lock_file = out / lock.LOCK_NAME
        t_end = time.monotonic() + 300
        while not (lock_file.is_file() and lock_file.read_text().strip()):
            assert first.poll() is None and time.monotonic() < t_end, first.stderr
            time.sleep(0.1)
        rc, _, err = run(out, "--agent", "casif1/*")
        assert first.poll() is None
        assert rc == 2 and f"pid {first.pid} on host {socket.gethostname()}" in err, err
        (gate / "release").touch()
        _, first_err = first.communicate(timeout=300)
    finally:
        first.kill()
    assert first.returncode == 0, first_err
    agents = [r["agent"] for r in rows(out)]
    assert len(agents) == 4 and all(a.startswith("smc_mdi1/") for a in agents)
    assert doc(out)["status"] == "complete"
    assert_consistent(out)


def test_a_lock_file_of_another_host_is_not_taken_over(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    owner = {"pid": 4242, "host": "other-host.example", "started_utc": "x", "command": ["a"]}
    (out / lock.LOCK_NAME).write_text(json.dumps(owner))
    rc, _, err = run(out, *TWO)
    assert rc == 2 and "another host" in err and "other-host.example" in err, err
    assert "remove" in err and str(out / lock.LOCK_NAME) in err
    assert sorted(p.name for p in out.iterdir()) == [lock.LOCK_NAME]


def _lock_is_free(out: Path) -> bool:
    held = lock.acquire(out, ["probe"])
    free = held.took_over is None
    held.release()
    return free and not (out / lock.LOCK_NAME).exists()


def test_the_lock_is_released_on_every_exit_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "out"
    assert run(out, *TWO)[0] == 0  # normal end
    assert _lock_is_free(out)
    monkeypatch.setenv("PUMA_FAKE_INTERRUPT_AFTER", "1")  # Ctrl-C in the first cell
    rc, _, err = run(tmp_path / "int", *TWO)
    assert rc == 130 and "interrupted" in err
    assert _lock_is_free(tmp_path / "int")
    monkeypatch.delenv("PUMA_FAKE_INTERRUPT_AFTER")
    table = rows(out)
    table[0]["max_e_x_mm"] = "0.001"
    write_rows(out, table)
    assert run(out, *TWO, "--resume")[0] == 2  # a refused resume (ResumeError)
    assert _lock_is_free(out)
    bad = tmp_path / "bad"
    (bad / runner.CSV_NAME).mkdir(parents=True)
    assert run(bad, *TWO)[0] == 2  # a file-system error (WriteError)
    assert _lock_is_free(bad)


# ----------------------------------------------------------------------------- R11: resume
@pytest.fixture
def done(tmp_path: Path) -> Path:
    """A complete run of two agents on the thesis scenario (traces saved)."""
    out = tmp_path / "done"
    rc, _, err = run(out, *TWO)
    assert rc == 0, err
    assert all(r["traces"] and r[runner.CHECKSUM_COLUMN] for r in rows(out))
    return out


def refused(out: Path, *needles: str) -> str:
    before = (out / runner.CSV_NAME).read_bytes()
    rc, _, err = run(out, *TWO, "--resume")
    assert rc == 2, err
    assert "error: cannot resume:" in err and "Traceback" not in err
    for n in needles:
        assert n in err, (n, err)
    assert (out / runner.CSV_NAME).read_bytes() == before  # nothing rewritten
    return err


def test_resume_keeps_verified_rows(done: Path) -> None:
    before = rows(done)
    rc, std, err = run(done, *TWO, "--resume")
    assert rc == 0, err
    assert "0 cells run, 2 resumed" in std
    assert rows(done) == before


def test_resume_refuses_a_foreign_row_even_with_a_valid_checksum(done: Path) -> None:
    table = rows(done)
    evil = dict(table[0])
    evil["agent"] = "evil/agent"
    evil["key"] = "evil/agent|" + evil["key"].split("|", 1)[1]
    evil["traces"] = ""
    for col in ("max_e_x_mm", "max_e_y_mm", "max_e_z_mm"):
        evil[col] = "1e-09"  # would rank first
    reseal(evil, done)
    write_rows(done, [*table, evil])
    refused(done, "evil/agent", "line 4", "neither of this plan nor of the runs recorded")


def test_resume_refuses_a_hand_edited_value(done: Path) -> None:
    table = rows(done)
    table[1]["min_clearance_m"] = "0.5"
    write_rows(done, table)
    refused(done, table[1]["key"], "line 3", "do not match its row_sha256")


def test_resume_refuses_a_resealed_row_whose_identity_is_not_the_planned_cells(
    done: Path,
) -> None:
    table = rows(done)
    table[0]["payload_N"] = "0.0"  # a lighter payload than the plan's, checksum recomputed
    reseal(table[0], done)
    write_rows(done, table)
    refused(done, "payload_N='0.0'", "the planned cell has payload_N='315.0'")


def test_resume_refuses_an_edited_trace_file(done: Path) -> None:
    trace = done / rows(done)[0]["traces"]
    text = gzip.decompress(trace.read_bytes()).decode()
    trace.write_bytes(gzip.compress(text.replace("0.", "1.", 1).encode()))
    refused(done, "its values or its trace file do not match")


def test_resume_refuses_a_trace_path_outside_the_cells_own_file(done: Path) -> None:
    table = rows(done)
    table[0]["traces"] = "../../etc/passwd"
    reseal(table[0], done)
    write_rows(done, table)
    refused(done, "traces='../../etc/passwd' is not the cell's trace file")


def test_resume_refuses_rows_without_a_checksum(done: Path) -> None:
    table = rows(done)
    for r in table:
        del r[runner.CHECKSUM_COLUMN]
    write_rows(done, table)
    refused(done, "has no row_sha256", "older version")


def test_resume_still_merges_a_run_on_other_agents(done: Path) -> None:
    """Rows of an earlier run on other agents are not in this plan but are recorded in
    leaderboard.json, so a subset run merges into the folder (issue 6)."""
    rc, _, err = run(done, "--agent", "smc_mdd1/none", "--resume")
    assert rc == 0, err
    assert [r["agent"] for r in rows(done)] == ["smc_mdd1/none", "smc_mdi1/none", "casif1/none"]
    rc, _, err = run(done, *TWO, "--resume")  # and the merged rows verify again
    assert rc == 0, err


# ----------------------------------------------------------------------------- R8: file system
def test_a_folder_named_leaderboard_csv_is_an_error_naming_it(tmp_path: Path) -> None:
    out = tmp_path / "out"
    (out / runner.CSV_NAME).mkdir(parents=True)
    (out / runner.CSV_NAME / "keep.txt").write_text("mine")
    rc, _, err = run(out, *TWO)
    assert rc == 2 and "Traceback" not in err
    assert f"error: cannot remove the previous {out / runner.CSV_NAME}: Is a directory" in err
    assert (out / runner.CSV_NAME / "keep.txt").read_text() == "mine"  # untouched
    assert_failed_doc(out, str(out / runner.CSV_NAME), "Is a directory")
    assert_consistent(out)


@pytest.mark.parametrize("fail_at", ["trace", "csv"])
def test_a_full_disk_injected_at_the_fourth_cell(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fail_at: str
) -> None:
    """ENOSPC from ``fsync`` of every new (temporary) file from the fourth cell's trace
    (or its CSV rewrite) on: the cells before it stay recorded; the new trace of the cell
    whose CSV write failed is removed; leaderboard.json is rewritten in place (no room for
    a temporary copy) with status failed."""
    out = tmp_path / "out"
    calls = {"n": 0}
    real_fsync = os.fsync
    # fsync calls: 1 = leaderboard.json (running); then per cell its trace and the CSV
    first_bad = {"trace": 8, "csv": 9}[fail_at]

    def fsync(fd: int) -> None:
        calls["n"] += 1
        if calls["n"] >= first_bad and os.readlink(f"/proc/self/fd/{fd}").endswith(".tmp"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    rc, _, err = run(out, "--agent", "smc_mdi1/*", "--agent", "casif1/none")
    monkeypatch.setattr(os, "fsync", real_fsync)
    assert rc == 2 and "Traceback" not in err
    what = out / (runner.CSV_NAME if fail_at == "csv" else runner.TRACES_DIR)
    assert f"error: cannot write {what}" in err and "No space left on device" in err, err
    assert [r["agent"] for r in rows(out)] == [f"smc_mdi1/{a}" for a in
                                               ("none", "repulsive_forces", "repulsive_torques")]  # fmt: skip
    assert_failed_doc(out, "No space left on device")
    assert_consistent(out)


def test_a_report_file_that_cannot_be_written_marks_the_run_failed(tmp_path: Path) -> None:
    """The cells are recorded (status complete), then the report fails: leaderboard.json
    is set back to failed with the reason, exit 2 naming the file."""
    out = tmp_path / "out"
    (out / "LEADERBOARD.md").mkdir(parents=True)
    rc, _, err = run(out, *TWO)
    assert rc == 2 and "Traceback" not in err
    assert f"error: cannot write {out / 'LEADERBOARD.md'}: Is a directory" in err, err
    assert len(rows(out)) == 2  # the cells are kept
    assert_failed_doc(out, "report: cannot write", "LEADERBOARD.md")
    assert_consistent(out)


def _mount(*args: str) -> bool:
    if os.geteuid() != 0 or shutil.which("mount") is None:
        return False
    return subprocess.run(["mount", *args], capture_output=True).returncode == 0


def _umount(path: Path) -> None:
    subprocess.run(["umount", "-l", str(path)], capture_output=True, check=False)


def test_a_real_full_disk_200k_tmpfs(tmp_path: Path) -> None:
    """``--out`` on a 200 KB tmpfs and 48 cells with traces (about 250 KB): the disk fills
    during the cells."""
    out = tmp_path / "full"
    out.mkdir()
    if not _mount("-t", "tmpfs", "-o", "size=200k", "tmpfs", str(out)):
        pytest.skip("cannot mount a tmpfs here (needs root); the injected ENOSPC test covers it")
    try:
        rc, _, err = run(
            out, "--agent", "smc_*/*", "--agent", "casif*/*", "--scenarios", "thesis,eval-01",
            "--traces", "all",
        )  # fmt: skip
        assert rc == 2 and "Traceback" not in err
        assert f"error: cannot write {out}" in err and "No space left on device" in err, err
        assert_failed_doc(out, "No space left on device")
        n = len(rows(out)) if (out / runner.CSV_NAME).exists() else 0
        assert 0 < n < 48  # it filled during the cells
        assert_consistent(out)
    finally:
        _umount(out)


def test_a_read_only_traces_folder(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run(out, *TWO)[0] == 0
    traces = out / runner.TRACES_DIR
    if not (_mount("--bind", str(traces), str(traces))):
        pytest.skip("cannot bind-mount here (needs root)")
    try:
        assert _mount("-o", "remount,bind,ro", str(traces))
        before = (out / runner.CSV_NAME).read_bytes()
        rc, _, err = run(out, *TWO, "--agent", "smc_mdd1/none", "--resume")
        assert rc == 2 and "Traceback" not in err
        assert f"error: cannot write {traces}/smc_mdd1_none" in err, err
        assert "Read-only file system" in err
        assert (out / runner.CSV_NAME).read_bytes() == before  # intact
        assert_failed_doc(out, "Read-only file system")
        assert_consistent(out)
    finally:
        _umount(traces)


# ----------------------------------------------------------------------------- R11: provenance
def _git(repo: Path, *args: str) -> str:
    return subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@example.org", *args],
        cwd=repo, capture_output=True, text=True, check=True,
    ).stdout.strip()  # fmt: skip


def test_provenance_git_state_writes_nothing(tmp_path: Path) -> None:
    """A tracked file whose timestamp changed (content unchanged): ``git status`` would
    refresh and rewrite ``.git/index``; :func:`provenance.git_state` must not."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    repo = tmp_path / "repo"
    repo.mkdir()
    _git(repo, "init", "-q")
    (repo / "f.txt").write_text("a\n")
    _git(repo, "add", "f.txt")
    _git(repo, "commit", "-qm", "x")
    head = _git(repo, "rev-parse", "HEAD")
    os.utime(repo / "f.txt", (946684800, 946684800))  # year 2000: the index entry is stale
    index = repo / ".git" / "index"
    before = (index.stat().st_mtime_ns, index.read_bytes())
    time.sleep(0.05)
    assert provenance.git_state(repo) == {"commit": head, "dirty": False}
    assert (index.stat().st_mtime_ns, index.read_bytes()) == before
    _git(repo, "status", "--porcelain")  # the control: plain git status does write it
    assert index.read_bytes() != before[1]
    (repo / "f.txt").write_text("b\n")
    assert provenance.git_state(repo)["dirty"] is True
    assert provenance.git_state(tmp_path) == {"commit": None, "dirty": None}  # not a repo


def test_provenance_is_one_module_used_by_the_leaderboard_training_and_bench() -> None:
    base = runner.provenance_base()
    assert base["git"] == provenance.git_state()
    assert base["libraries"]["numpy"] == provenance.package_version("numpy")
    assert set(base["machine"]) >= {"hostname", "python", "cpu_count"}
    for path in ("leaderboard/runner.py", "agents/train.py", "benchmarks/core.py"):
        text = (REPO / path).read_text()
        assert "from puma_gym import provenance" in text, path
        assert '"git", *args' not in text and "metadata.version(" not in text, path
