"""The command line: --help, --list, the quick run, bad input, the HTML page in Chromium."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
import zipfile
from pathlib import Path

import pandas as pd
import pytest

from leaderboard import registry, runner
from leaderboard import scenarios as sc
from leaderboard.__main__ import main, parse_seeds
from leaderboard.cells import REQUIRED_COLUMNS

from .conftest import FAKE_EVALUATOR

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


def _quick(out: Path, *extra: str) -> int:
    args = ["--quick", "--out", str(out), "--jobs", "1", "--no-progress"]
    return main([*args, "--evaluator", FAKE_EVALUATOR, *extra])


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``python -m leaderboard --quick`` with the fake evaluation and every default agent
    (tables only; the figures are tested on the smaller run below)."""
    out = tmp_path_factory.mktemp("quick") / "results"
    assert _quick(out, "--no-figures") == 0
    return out


@pytest.fixture(scope="session")
def page_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A quick run with figures, on two controllers and the trivial references."""
    out = tmp_path_factory.mktemp("page") / "results"
    assert _quick(out, "--agent", "smc_mdi1/*", "--agent", "casif2/*", "--agent", "trivial/*") == 0
    return out


def test_help_lists_agents_scenarios_and_options(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    for word in (
        "--quick",
        "--jobs",
        "--executor",
        "--resume",
        "--agent",
        "--scenarios",
        "--plant",
        "--out",
        "--seeds",
        "--list",
        "smc_mdd2",
        "repulsive_velocity",
        "trivial/random_self_motion",
        "eval-06",
        "thesis-position",
        sc.PINNED_SHA256,
    ):
        assert word in text, word


def test_list(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--list"]) == 0
    text = capsys.readouterr().out
    assert "casif2/repulsive_torques" in text and "eval-01" in text


def test_parse_seeds() -> None:
    assert parse_seeds("0,1,2") == [0, 1, 2]
    assert parse_seeds("3-5,1") == [3, 4, 5, 1]
    with pytest.raises(ValueError, match="--seeds"):
        parse_seeds("a")


def test_quick_run_csv_has_the_required_columns_and_one_row_per_cell(quick_run: Path) -> None:
    df = pd.read_csv(quick_run / runner.CSV_NAME)
    assert set(REQUIRED_COLUMNS) <= set(df.columns)
    agents = [a for a in registry.all_agents() if a.task in (None, "thesis")]
    expected = {
        f"{a.name}|{s}"
        for a in agents
        for s in (["thesis"])
        for seed in ([0, 1] if a.stochastic else [0])
        for s in [f"thesis|s{seed}"]
    }
    got = {f"{r.agent}|{r.scenario}|s{r.seed}" for r in df.itertuples()}
    assert got == expected and len(df) == len(expected)
    assert (df["status"] == "ok").all() and df["key"].str.endswith("|quick").all()
    prov = json.loads((quick_run / runner.JSON_NAME).read_text())
    assert prov["scenario_sha256"] == sc.PINNED_SHA256 and prov["quick"] is True
    assert prov["seeds"] == [0, 1] and prov["git"]["commit"] and prov["package"]["version"]
    assert prov["env_id"] == "Puma560Avoid-v0" and prov["machine"]["cpu_count"]
    summary = pd.read_csv(quick_run / "summary.csv")
    assert len(summary) == len(agents) and summary["rank"].tolist() == list(
        range(1, len(agents) + 1)
    )
    md = (quick_run / "LEADERBOARD.md").read_text()
    assert "## Ranking" in md and "Table 4.1: smc_mdi1" in md and "python -m leaderboard" in md
    assert sc.PINNED_SHA256 in md
    # ours beside the thesis: the smc_mdi1 / none row carries the thesis's 0.0935 mm
    assert re.search(r"\| none \| [0-9.]+ \| 0\.0935 \|", md)
    assert not (quick_run / "figures").exists()


@pytest.mark.parametrize(
    "make_args, message",
    [
        (lambda d: ["--agent", "smc_mdi1/nonee"], "unknown agent 'smc_mdi1/nonee'"),
        (lambda d: ["--agent", str(d / "missing.zip")], "missing.zip not found"),
        (lambda d: ["--agent", str(_corrupt(d))], "corrupt.zip"),
        (
            lambda d: ["--agent", str(_wrong_obs(d))],
            "wrong_obs.zip was trained for observation shape (7,)",
        ),
        (lambda d: ["--scenario-file", str(_tampered(d))], "tampered.json"),
        (lambda d: ["--scenarios", "nope"], "unknown scenario 'nope'"),
        (lambda d: ["--seeds", "x"], "--seeds"),
    ],
)
def test_bad_input_is_named_and_nothing_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make_args, message: str
) -> None:
    out = tmp_path / "results"
    rc = main(
        [*make_args(tmp_path), "--out", str(out), "--jobs", "1", "--evaluator", FAKE_EVALUATOR]
    )
    assert rc == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def _corrupt(d: Path) -> Path:
    p = d / "corrupt.zip"
    p.write_bytes(b"PK\x03\x04 definitely not a model")
    return p


def _wrong_obs(d: Path) -> Path:
    p = d / "wrong_obs.zip"
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr(
            "data",
            json.dumps({"observation_space": {"_shape": "[7]"}, "action_space": {"_shape": "[6]"}}),
        )
    return p


def _tampered(d: Path) -> Path:
    doc = json.loads(sc.SCENARIO_FILE.read_text())
    doc["scenarios"][0]["mismatch"] = 0.3
    p = d / "tampered.json"
    p.write_text(json.dumps(doc))
    return p


def test_cli_resume_and_subset_merge(tmp_path: Path, fake_evaluator: str) -> None:
    out = tmp_path / "r"
    base = ["--out", str(out), "--jobs", "1", "--no-progress", "--quick", "--reps", "50"]
    base.append("--no-figures")
    assert main([*base, "--agent", "smc_mdi1/none"]) == 0
    assert main([*base, "--agent", "casif1/none", "--resume"]) == 0
    df = pd.read_csv(out / runner.CSV_NAME)
    assert df["agent"].tolist() == ["casif1/none", "smc_mdi1/none"]  # merged, this run's first
    full = [x for x in base if x != "--quick"]
    assert main([*full, "--agent", "casif1/none", "--resume"]) == 2  # quick and full never mix
    assert main([*base, "--agent", "casif1/none", "--resume", "--plant", "analytic"]) == 2
    assert len(pd.read_csv(out / runner.CSV_NAME)) == 2


@pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason="Debian chromium not installed (make sysdeps)"
)
def test_html_page_in_headless_chromium(page_run: Path, tmp_path: Path) -> None:
    figures = {p.name for p in (page_run / "figures").glob("*.png")}
    assert {"pareto.png", "scores.png", "distances_smc_mdi1.png", "torques_casif2.png"} <= figures
    assert {"distances_self_motion.png", "errors_casif2.png"} <= figures
    page = page_run / "index.html"
    text = page.read_text()
    assert 'src="http' not in text and "<link" not in text  # self-contained
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
    ]
    with tempfile.TemporaryDirectory() as profile:
        dom = subprocess.run(
            [CHROMIUM, *flags, f"--user-data-dir={profile}", "--dump-dom", page.as_uri()],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        ).stdout
    n_img = dom.count('<img alt="')
    assert dom.count("<table>") >= 10 and "Table 5.4: casif2" in dom
    assert n_img == len(figures) and dom.count('src="data:image/png;base64,') == n_img
    m = re.search(r'data-images-loaded="(\d+)/(\d+)"', dom)
    assert m and m[1] == m[2] == str(n_img), "the browser did not decode every embedded figure"
    shot = tmp_path / "page.png"
    with tempfile.TemporaryDirectory() as profile:
        subprocess.run(
            [
                CHROMIUM,
                *flags,
                f"--user-data-dir={profile}",
                f"--screenshot={shot}",
                "--window-size=1280,2000",
                page.as_uri(),
            ],
            capture_output=True,
            timeout=60,
            check=True,
            cwd=tmp_path,
        )
    assert shot.exists() and shot.stat().st_size > 20_000


def test_sigint_during_a_parallel_run_then_resume(
    tmp_path: Path, fake_evaluator: str, sigint_deliverable: None
) -> None:
    """Ctrl-C (SIGINT to the process group) during a --jobs 2 run: a complete CSV of the
    cells done, exit status 130; --resume then gives the uninterrupted run's CSV."""
    import os
    import signal
    import sys
    import time

    out, ref = tmp_path / "run", tmp_path / "ref"
    sel = ["--quick", "--agent", "smc_mdi1/*", "--agent", "casif1/*", "--agent", "trivial/*"]
    sel += ["--no-figures", "--no-progress", "--reps", "50", "--evaluator", FAKE_EVALUATOR]
    env = {**os.environ, "PUMA_FAKE_SLEEP": "0.3"}  # 11 cells: ~1.7 s at 2 jobs, time to land
    root = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen(
        [sys.executable, "-m", "leaderboard", *sel, "--out", str(out), "--jobs", "2"],
        cwd=root,
        env=env,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    csv_path = out / runner.CSV_NAME
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 4:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "--resume" in err
    partial = pd.read_csv(csv_path)
    assert 3 <= len(partial) < 11 and (partial["status"] == "ok").all()
    assert json.loads((out / runner.JSON_NAME).read_text())["status"] == "interrupted"
    assert not list(out.glob(".*.tmp"))
    assert main([*sel, "--out", str(out), "--jobs", "1", "--resume"]) == 0
    assert main([*sel, "--out", str(ref), "--jobs", "1"]) == 0

    def rows(p: Path) -> list[dict]:
        return pd.read_csv(p / runner.CSV_NAME).drop(columns="wall_s").to_dict("records")

    assert len(rows(out)) == 11 and str(rows(out)) == str(rows(ref))


def _scenario_file(d: Path, mutate) -> Path:
    """The shipped scenario file with ``mutate`` applied and the hash recomputed (so only
    the mutation is wrong)."""
    doc = json.loads(sc.SCENARIO_FILE.read_text())
    mutate(doc)
    doc["sha256"] = sc.content_hash(doc)
    p = d / "edited.json"
    p.write_text(json.dumps(doc))
    return p


def _thesis(key: str, value):
    return lambda doc: doc["scenarios"][0].__setitem__(key, value)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--reps", "0"], "--reps (bootstrap resamples) must be an integer >= 1"),
        (["--reps", "-5"], "--reps"),
        (["--evaluator", "nope_xyz:run"], "--evaluator nope_xyz:run: cannot import module"),
        (["--evaluator", "leaderboard.evaluate:nope"], "has no 'nope'"),
        (["--evaluator", "no_colon"], "--evaluator must be MODULE:FUNCTION"),
        (_thesis("payload", "heavy"), "'thesis': payload must be a number"),
        (_thesis("obstacle_centre", "abc"), "obstacle_centre must be 3 numbers"),
        (_thesis("obstacle_centre", [float("nan"), 0, 0]), "obstacle_centre must be 3 finite"),
        (_thesis("group", "x"), "group must be one of ['nominal', 'eval']"),
        (_thesis("tool_length", 56.25), "tool_length must be a length in [0, 1] m"),
        (_thesis("obstacle_radius", 100), "obstacle_radius must be a radius in [0.001, 1] m"),
        (lambda doc: doc.update(scenarios=5), "'scenarios' must be a non-empty list"),
        (lambda doc: doc.update(scenarios=["thesis"]), "scenarios[0]: a scenario must be a JSON"),
        (
            _thesis("obstacle_centre", [0, 0, 0]),
            "'thesis' is not one the env accepts: obstacle_centre",
        ),
        (_thesis("payload", 900), "'thesis' is not one the env accepts: payload"),
    ],
)
def test_bad_options_and_scenarios_are_refused_up_front(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv, message: str
) -> None:
    """B8-B15: refused by prepare (exit status 2, the field named), no cell run, no file."""
    if callable(argv):
        argv = ["--scenario-file", str(_scenario_file(tmp_path, argv))]
    out = tmp_path / "results"
    base = ["--quick", "--plant", "analytic", "--scenarios", "thesis", "--seeds", "0"]
    rc = main([*base, "--agent", "smc_mdi1/none", "--jobs", "1", *argv, "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and message in err, err
    assert "Traceback" not in err and not out.exists()


def test_out_that_is_a_file_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "results.txt"
    f.write_text("keep me")
    for out in (f, f / "sub"):
        rc = main(["--quick", "--agent", "smc_mdi1/none", "--jobs", "1", "--out", str(out)])
        assert rc == 2 and "--out" in capsys.readouterr().err
    assert f.read_text() == "keep me"


def test_summary_line_counts_failures_as_the_table() -> None:
    """Regression (issue 14): the summary line said ``0 failed`` while the ranking table
    listed 3 failed cells (it counted only the cells that raised). It now counts the
    table's ``failed`` (raised, collided, diverged or lost tracking)."""
    import pandas as pd

    from leaderboard.__main__ import summary_line
    from leaderboard.aggregate import aggregate, failed_cells
    from leaderboard.runner import RunOutcome

    base = {"agent": "a", "kind": "baseline", "controller": "smc_mdi1", "avoidance": "none",
            "task": "thesis", "scenario": "s", "status": "ok", "max_e_x_mm": 0.1,
            "min_clearance_m": 0.1, "collided": 0.0, "diverged": 0.0}
    base.update({f"max_tau_{j}": 1.0 for j in range(1, 7)})
    rows = [dict(base, seed=i, collided=float(i < 3)) for i in range(5)]
    df = pd.DataFrame(rows)
    table_failed = int(aggregate(df, reps=10)["n_failed"].sum())
    assert table_failed == 3 == int(failed_cells(df).sum())
    line = summary_line(RunOutcome(rows=[], n_planned=5, n_run=5, n_skipped=0, n_failed=0,
                                   wall_s=1.0), int(failed_cells(df).sum()), 1.0)
    assert "3 failed" in line and "0 raised" in line
