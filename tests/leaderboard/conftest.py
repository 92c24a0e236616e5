"""Fixtures of the leaderboard tests.

``fake_evaluator`` replaces the single-episode evaluation (``leaderboard.evaluate.run_cell``,
the lead's physics) by :func:`fake_run_cell`, a deterministic fake producing plausible rows
and traces, so the CSV / resume / report / rliable tests do not depend on the simulator.
The fake is a module-level function, importable by spawned worker processes and Ray tasks.
Environment variables steer it (inherited by workers): ``PUMA_FAKE_CRASH`` (comma-separated
agent names whose cells raise), ``PUMA_FAKE_INTERRUPT_AFTER`` (raise KeyboardInterrupt on
that call number in this process, to simulate an interrupted run), ``PUMA_FAKE_SLEEP``
(seconds each cell takes), ``PUMA_FAKE_DIE`` (comma-separated agent names whose cells kill
their worker process with ``os._exit``; in the main process they raise instead) and
``PUMA_FAKE_SYNC`` (a folder: a dying cell waits until another cell is running, and a cell
running when the death happens stays in flight a moment longer, so that the death breaks the
pool under it).
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from leaderboard.cells import Cell, CellResult

FAKE_EVALUATOR = "tests.leaderboard.conftest:fake_run_cell"
REPO = Path(__file__).resolve().parents[2]

_CALLS = {"n": 0}

_CONTROLLER_ERROR_MM = {
    "computed_torque": 0.30,
    "smc_mdi1": 0.10,
    "smc_mdi2": 0.09,
    "smc_mdd1": 0.20,
    "smc_mdd2": 0.18,
    "casif1": 0.15,
    "casif2": 0.14,
}
_AVOIDANCE_CLEARANCE_M = {
    "none": 0.06,
    "repulsive_forces": 0.09,
    "repulsive_torques": 0.12,
    "repulsive_velocity": 0.08,
}
_AXES = {
    "thesis": ("x", "y", "z", "alpha", "beta"),
    "vertical_free": ("x", "y", "z", "beta", "gamma"),
    "position": ("x", "y", "z"),
}


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "ray: needs Ray (skipped when Ray is not installed)")


def _rng(cell: Cell) -> np.random.Generator:
    text = f"{cell.agent.name}|{cell.scenario.name}|{cell.scenario.plant}|{cell.seed}|{cell.quick}"
    return np.random.default_rng(int(hashlib.sha256(text.encode()).hexdigest()[:12], 16))


def _wait_for(predicate, timeout: float = 30.0) -> bool:
    """Poll ``predicate`` until it holds (True) or ``timeout`` s pass (False)."""
    t_end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > t_end:
            return False
        time.sleep(0.02)
    return True


def _maybe_die(cell: Cell) -> None:
    sync = os.environ.get("PUMA_FAKE_SYNC")
    folder = Path(sync) if sync else None
    if cell.agent.name in os.environ.get("PUMA_FAKE_DIE", "").split(","):
        if multiprocessing.parent_process() is None:
            raise RuntimeError(f"fake death of {cell.agent.name} (would kill the main process)")
        if folder is not None:
            _wait_for(lambda: any(folder.glob("running-*")))
            (folder / "dying").touch()
        os._exit(3)
    if folder is not None:
        (folder / f"running-{os.getpid()}").touch()
        if not (folder / "dying").exists() and _wait_for(
            lambda: (folder / "dying").exists(), timeout=5.0
        ):
            time.sleep(1.0)  # in flight while the pool notices the death


def fake_run_cell(cell: Cell) -> CellResult:
    """Deterministic stand-in for ``leaderboard.evaluate.run_cell``."""
    _CALLS["n"] += 1
    _maybe_die(cell)
    stop = os.environ.get("PUMA_FAKE_INTERRUPT_AFTER")
    if stop and _CALLS["n"] >= int(stop):
        raise KeyboardInterrupt
    if os.environ.get("PUMA_FAKE_SLEEP"):
        time.sleep(float(os.environ["PUMA_FAKE_SLEEP"]))
    if cell.agent.name in os.environ.get("PUMA_FAKE_CRASH", "").split(","):
        raise RuntimeError(f"fake crash of {cell.agent.name}")
    rng = _rng(cell)
    err = _CONTROLLER_ERROR_MM.get(cell.agent.controller, 0.2) * rng.uniform(0.8, 1.2)
    if cell.agent.name.endswith("random_self_motion"):
        err *= 1.5
    clearance = _AVOIDANCE_CLEARANCE_M.get(cell.agent.avoidance, 0.06) + rng.uniform(-0.01, 0.01)
    clearance -= 0.1 * (cell.scenario.payload_for(cell.agent.controller) - 300.0) / 1000.0
    n = 50 if cell.quick else 200
    duration = 0.5 if cell.quick else 8.0
    t = np.linspace(0.0, duration, n)
    bump = np.sin(np.pi * t / duration)
    d2 = 0.30 + clearance - 0.1 * bump
    d3 = 0.25 + clearance - 0.08 * bump
    traces: dict[str, np.ndarray] = {"t": t}
    row: dict[str, float] = {}
    for k, axis in enumerate(_AXES[cell.scenario.task]):
        unit, scale = ("mm", err) if axis in ("x", "y", "z") else ("deg", err / 5.0)
        e = scale * np.sin(2 * np.pi * (k + 1) * t / duration + k)
        traces[f"e_{axis}_{unit}"] = e
        row[f"max_e_{axis}_{unit}"] = float(np.max(np.abs(e)))
        row[f"rms_e_{axis}_{unit}"] = float(np.sqrt(np.mean(e**2)))
    limits = np.array([97.6, 107.36, 89.4, 24.2, 20.1, 21.3])
    for j in range(6):
        tau = limits[j] * (0.3 + 0.2 * rng.uniform()) * np.cos(2 * np.pi * t / duration + j)
        traces[f"tau_{j + 1}"] = tau
        row[f"max_tau_{j + 1}"] = float(np.max(np.abs(tau)))
        row[f"max_tau_{j + 1}_ratio"] = row[f"max_tau_{j + 1}"] / limits[j]
    traces["D2"], traces["D3"] = d2, d3
    traces["clearance"] = np.minimum(d2, d3) - 0.2
    row.update(
        {
            "min_D2_m": float(d2.min()),
            "min_D3_m": float(d3.min()),
            "min_clearance_m": float(traces["clearance"].min()),
            "chattering_Nm_per_step": float(rng.uniform(0.01, 0.1)),
            "control_energy": float(rng.uniform(1e3, 1e4)),
            "duration_s": duration,
            "collided": float(traces["clearance"].min() < 0),
            "diverged": 0.0,
            "tracking_failed": 0.0,
            "agent": "ignored: the runner writes the identity columns",
        }
    )
    return CellResult(row=row, traces=pd.DataFrame(traces), error=None)


@pytest.fixture
def fake_evaluator(monkeypatch: pytest.MonkeyPatch) -> str:
    """Make the runner evaluate cells with :func:`fake_run_cell` (in this process and in
    workers); returns its ``module:function`` path."""
    import leaderboard.runner

    monkeypatch.setattr(leaderboard.runner, "DEFAULT_EVALUATOR", FAKE_EVALUATOR)
    monkeypatch.delenv("PUMA_FAKE_CRASH", raising=False)
    monkeypatch.delenv("PUMA_FAKE_INTERRUPT_AFTER", raising=False)
    monkeypatch.delenv("PUMA_FAKE_SLEEP", raising=False)
    monkeypatch.delenv("PUMA_FAKE_DIE", raising=False)
    monkeypatch.delenv("PUMA_FAKE_SYNC", raising=False)
    _CALLS["n"] = 0
    return FAKE_EVALUATOR


@pytest.fixture
def sigint_deliverable() -> Any:
    """SIGINT as a fresh interpreter has it, for the tests that send it: not blocked in this
    thread's signal mask (a thread or child started here inherits the mask) and handled by
    ``default_int_handler`` (a child inherits an ignored SIGINT, and Python then leaves it
    ignored). A suite started in the background by a non-interactive shell (``make test &``,
    ``nohup ... &``) inherits SIGINT ignored (POSIX: asynchronous commands without job
    control): the fresh-clone check of session 6, started so, failed both Ctrl-C tests at
    once. Restored after."""
    import signal

    blocked = signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)


@pytest.fixture(scope="session")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny SAC checkpoint of the redundant (position) task, as agents.train writes it."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path_factory.mktemp("train") / "run"
    subprocess.run(
        [
            sys.executable, "-m", "agents.train", "--algo", "sac", "--task", "redundant",
            "--timesteps", "200", "--eval-scenarios", "0", "--out", str(out), "--no-progress",
        ],
        cwd=REPO, check=True, capture_output=True, text=True,
    )  # fmt: skip
    return out


@pytest.fixture
def checkpoints(trained: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """``agents/checkpoints/`` with one shipped agent ``sac_tiny`` (model.zip + config.json)
    and a folder without a model (``not_an_agent``, which discovery must ignore)."""
    from leaderboard import registry

    root = tmp_path / "checkpoints"
    (root / "sac_tiny").mkdir(parents=True)
    for name in ("model.zip", "config.json"):
        shutil.copy(trained / name, root / "sac_tiny" / name)
    (root / "not_an_agent").mkdir()
    monkeypatch.setattr(registry, "CHECKPOINT_DIR", root)
    return root
