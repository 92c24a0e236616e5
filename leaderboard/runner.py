"""Run cells in parallel and record them safely: the leaderboard's execution engine.

* Executors: ``process`` (default; ``concurrent.futures.ProcessPoolExecutor`` with the
  ``spawn`` start method; ``jobs=1`` runs in this process) and ``ray`` (Ray tasks, one CPU
  each, on a local instance or ``ray_address``; Ray is imported only then).
* A cell that raises is recorded as ``status=failed`` with its error and the run goes on. A
  worker process that dies breaks the pool for every cell in flight; those cells are run
  again, each alone in a worker of its own, so only the cell whose own worker dies is
  recorded as failed (after one more attempt) and the cells beside it are not charged.
* After every completed cell the whole CSV is rewritten to a temporary file and moved into
  place with ``os.replace`` (atomic on POSIX): an interrupt or a crash loses at most the
  cells in flight and never leaves a half-written file. ``resume=True`` keeps the rows of
  the existing CSV and runs only the missing keys (failed ones too with ``retry_failed``).
* Values are written in a canonical text form (floats as ``repr``), so a resumed CSV is
  byte-identical to an uninterrupted one except for ``wall_s``.
* Traces (per-step D2, D3, errors, torques) are saved per cell as gzip CSV under
  ``traces/``, at most :data:`MAX_TRACE_ROWS` rows (uniform stride, last row kept).
"""

from __future__ import annotations

import csv
import importlib
import io
import json
import multiprocessing
import os
import platform
import re
import subprocess
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from datetime import UTC, datetime
from hashlib import sha1
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from leaderboard.cells import (
    IDENTITY_COLUMNS,
    META_COLUMNS,
    METRIC_COLUMNS,
    AgentSpec,
    Cell,
    CellResult,
    Scenario,
)

__all__ = [
    "DEFAULT_EVALUATOR",
    "MAX_TRACE_ROWS",
    "CSV_NAME",
    "JSON_NAME",
    "RunConfig",
    "RunOutcome",
    "ResumeError",
    "plan_cells",
    "execute_cell",
    "run_cells",
    "read_rows",
    "atomic_write_text",
    "atomic_write_bytes",
    "provenance_base",
]

DEFAULT_EVALUATOR = "leaderboard.evaluate:run_cell"
"""``module:function`` evaluating one cell (the lead's single-episode evaluation)."""

MAX_TRACE_ROWS = 2000
CSV_NAME = "leaderboard.csv"
JSON_NAME = "leaderboard.json"
TRACES_DIR = "traces"
FORMAT = "puma-gym-leaderboard/1"
MAX_ATTEMPTS = 2  # per cell, when its worker process dies


class ResumeError(ValueError):
    """Existing results that cannot be resumed (other scenario set, unreadable file)."""


# ----------------------------------------------------------------------------- planning
def plan_cells(
    agents: Sequence[AgentSpec],
    scenarios: Sequence[Scenario],
    seeds: Sequence[int],
    quick: bool = False,
) -> list[Cell]:
    """Every (agent, scenario, seed) cell, agent-major, in a stable order.

    A deterministic agent runs once per scenario with the first seed (which also draws the
    scenario's mismatch factors); a stochastic agent runs with every seed. An agent only
    gets the scenarios whose task it accepts (:meth:`AgentSpec.accepts`).
    """
    if not seeds:
        raise ValueError("at least one seed is needed")
    cells = []
    for agent in agents:
        agent_seeds = list(seeds) if agent.stochastic else [seeds[0]]
        for scenario in scenarios:
            if not agent.accepts(scenario):
                continue
            for seed in agent_seeds:
                cells.append(Cell(agent=agent, scenario=scenario, seed=int(seed), quick=quick))
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        raise ValueError("duplicate cells in the plan (the same agent given twice?)")
    return cells


# ----------------------------------------------------------------------------- atomic files
def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_path(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


# ----------------------------------------------------------------------------- canonical rows
def _fmt(value: Any) -> str:
    """Canonical CSV text of a value (floats round-trip exactly, NaN/None empty)."""
    if value is None:
        return ""
    if isinstance(value, str):
        return value.replace("\r", " ").replace("\n", " | ")
    if isinstance(value, bool):
        return "1" if value else "0"
    try:
        import numpy as np

        if isinstance(value, np.bool_):
            return "1" if bool(value) else "0"
        if isinstance(value, np.integer):
            return str(int(value))
        if isinstance(value, np.floating):
            value = float(value)
        if isinstance(value, np.ndarray):
            return json.dumps(value.tolist())
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if value != value:
            return ""
        return repr(value)
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    return str(value)


def _canonical(row: dict[str, Any]) -> dict[str, str]:
    return {str(k): _fmt(v) for k, v in row.items()}


def _columns(rows: Iterable[dict[str, str]]) -> list[str]:
    fixed = [*IDENTITY_COLUMNS, *METRIC_COLUMNS]
    meta = list(META_COLUMNS)
    extra: set[str] = set()
    for r in rows:
        extra.update(k for k in r if k not in fixed and k not in meta)
    return fixed + sorted(extra) + meta


def _csv_text(rows: list[dict[str, str]]) -> str:
    cols = _columns(rows)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n", extrasaction="raise")
    writer.writeheader()
    for r in rows:
        writer.writerow({c: r.get(c, "") for c in cols})
    return buf.getvalue()


def read_rows(path: str | Path) -> list[dict[str, str]]:
    """The rows of a leaderboard CSV as canonical strings (raises :class:`ResumeError`)."""
    path = Path(path)
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            rows = [dict(r) for r in reader]
            header = reader.fieldnames or []
    except (OSError, csv.Error, UnicodeDecodeError) as exc:
        raise ResumeError(f"cannot read existing results {path}: {exc}") from None
    if "key" not in header or "status" not in header:
        raise ResumeError(
            f"existing results {path} are not a leaderboard CSV (no key/status column)"
        )
    for r in rows:
        if None in r or any(v is None for v in r.values()):
            raise ResumeError(f"existing results {path} have a malformed row: {r.get('key')}")
    return rows


# ----------------------------------------------------------------------------- worker side
def _resolve_evaluator(path: str) -> Callable[[Cell], CellResult]:
    module_name, _, attr = path.partition(":")
    if not attr:
        raise ValueError(f"evaluator must be 'module:function', got {path!r}")
    module = importlib.import_module(module_name)
    return getattr(module, attr)


def execute_cell(
    cell: Cell,
    evaluator: str | None = None,
    sys_path: Sequence[str] | None = None,
    keep_traces: bool = True,
) -> tuple[dict[str, Any], pd.DataFrame | None]:
    """Evaluate one cell (in a worker) and return its CSV row and traces (downsampled to
    :data:`MAX_TRACE_ROWS`; ``None`` unless ``keep_traces``). Never raises an ``Exception``:
    a failure becomes a row with ``status="failed"`` and the error."""
    if sys_path:
        for entry in reversed(list(sys_path)):
            if entry not in sys.path:
                sys.path.insert(0, entry)
    t0 = time.perf_counter()
    metrics: dict[str, Any] = {}
    traces: pd.DataFrame | None = None
    error: str | None = None
    try:
        evaluator = evaluator or DEFAULT_EVALUATOR
        fn = _resolve_evaluator(evaluator)
        result = fn(cell)
        if not isinstance(result, CellResult):
            raise TypeError(f"{evaluator} returned {type(result).__name__}, not CellResult")
        metrics = dict(result.row or {})
        traces = _downsample(result.traces) if keep_traces and result.traces is not None else None
        error = result.error
    except Exception as exc:  # noqa: BLE001 - a crashing cell is recorded, the run goes on
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        error = f"{type(exc).__name__}: {exc}{where}"
    wall = time.perf_counter() - t0
    row: dict[str, Any] = {
        k: v for k, v in metrics.items() if k not in IDENTITY_COLUMNS and k not in META_COLUMNS
    }
    row.update(cell.identity())
    row["wall_s"] = round(wall, 3)
    row["status"] = "failed" if error else "ok"
    row["error"] = error or ""
    row["key"] = cell.key
    return row, traces


def _failed_row(cell: Cell, error: str) -> dict[str, Any]:
    row: dict[str, Any] = dict(cell.identity())
    row.update({"wall_s": 0.0, "status": "failed", "error": error, "key": cell.key})
    return row


# ----------------------------------------------------------------------------- provenance
def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", *args],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def provenance_base() -> dict[str, Any]:
    """Version, git commit, libraries and machine: the parts of the provenance that do not
    depend on the run."""
    commit = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--untracked-files=no")
    try:
        import puma_gym

        version = puma_gym.__version__
    except ImportError:  # pragma: no cover
        version = _version("puma-gym")
    return {
        "package": {"name": "puma-gym", "version": version},
        "git": {"commit": commit, "dirty": bool(status) if status is not None else None},
        "libraries": {
            d: _version(d)
            for d in (
                "numpy",
                "mujoco",
                "gymnasium",
                "pandas",
                "rliable",
                "stable_baselines3",
                "torch",
                "ray",
                "matplotlib",
            )
        },
        "machine": {
            "hostname": platform.node(),
            "platform": platform.platform(),
            "machine": platform.machine(),
            "processor": platform.processor(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
        },
    }


# ----------------------------------------------------------------------------- store
def _safe_name(key: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", key)[:120]
    return f"{stem}-{sha1(key.encode()).hexdigest()[:8]}.csv.gz"


class _Store:
    """The results folder: CSV, provenance JSON, traces."""

    def __init__(self, out_dir: Path, order: dict[str, int]) -> None:
        self.out = out_dir
        self.csv = out_dir / CSV_NAME
        self.json = out_dir / JSON_NAME
        self.traces = out_dir / TRACES_DIR
        self.order = order
        self.rows: dict[str, dict[str, str]] = {}
        self.previous_order: dict[str, int] = {}

    def load(self, rows: list[dict[str, str]]) -> None:
        for i, r in enumerate(rows):
            self.rows[r["key"]] = r
            self.previous_order[r["key"]] = i

    def _sorted(self) -> list[dict[str, str]]:
        big = len(self.order)

        def rank(key: str) -> tuple[int, int]:
            if key in self.order:
                return (0, self.order[key])
            return (1, self.previous_order.get(key, big))

        return [self.rows[k] for k in sorted(self.rows, key=rank)]

    def add(
        self, row: dict[str, Any], traces: pd.DataFrame | None, save_traces: bool
    ) -> dict[str, str]:
        row = dict(row)
        row["traces"] = ""
        if save_traces and traces is not None and len(traces):
            name = _safe_name(str(row["key"]))
            _write_traces(self.traces / name, traces)
            row["traces"] = f"{TRACES_DIR}/{name}"
        canon = _canonical(row)
        self.rows[canon["key"]] = canon
        self.write_csv()
        return canon

    def write_csv(self) -> None:
        atomic_write_text(self.csv, _csv_text(self._sorted()))

    def all_rows(self) -> list[dict[str, str]]:
        return self._sorted()


def _downsample(df: pd.DataFrame) -> pd.DataFrame:
    """At most MAX_TRACE_ROWS (+1) rows: a uniform stride, the last row kept."""
    if len(df) <= MAX_TRACE_ROWS:
        return df
    step = -(-len(df) // MAX_TRACE_ROWS)
    idx = list(range(0, len(df), step))
    if idx[-1] != len(df) - 1:
        idx.append(len(df) - 1)
    return df.iloc[idx].reset_index(drop=True)


def _write_traces(path: Path, traces: pd.DataFrame) -> None:
    df = _downsample(traces)
    buf = io.BytesIO()
    df.to_csv(buf, index=False, float_format="%.7g", compression={"method": "gzip", "mtime": 0})
    atomic_write_bytes(path, buf.getvalue())


# ----------------------------------------------------------------------------- run
@dataclass
class RunConfig:
    """How to run: where to write, how many jobs, which executor, resume, traces policy."""

    out_dir: Path
    jobs: int = 1
    executor: str = "process"
    resume: bool = False
    retry_failed: bool = False
    traces: str = "nominal"
    progress: bool = True
    evaluator: str | None = None
    ray_address: str | None = None
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.out_dir = Path(self.out_dir)
        if self.executor not in ("process", "ray"):
            raise ValueError(f"executor must be 'process' or 'ray', got {self.executor!r}")
        if self.traces not in ("nominal", "all", "none"):
            raise ValueError(f"traces must be 'nominal', 'all' or 'none', got {self.traces!r}")
        if int(self.jobs) < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs!r}")
        self.jobs = int(self.jobs)
        if self.evaluator is None:
            self.evaluator = DEFAULT_EVALUATOR


@dataclass
class RunOutcome:
    rows: list[dict[str, str]]
    n_planned: int
    n_run: int
    n_skipped: int
    n_failed: int
    wall_s: float
    interrupted: bool = False


def _check_resumable(cfg: RunConfig, store: _Store) -> None:
    if not store.csv.exists():
        return
    if not store.json.exists():
        raise ResumeError(f"cannot resume: {store.csv} has no provenance file {store.json}")
    try:
        prev = json.loads(store.json.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ResumeError(
            f"cannot resume: provenance file {store.json} is unreadable: {exc}"
        ) from None
    want = cfg.provenance.get("scenario_sha256")
    have = prev.get("scenario_sha256")
    if want and have and want != have:
        raise ResumeError(
            f"cannot resume: results in {cfg.out_dir} were made with scenario set {have}, "
            f"this run uses {want}; use another --out or run without --resume"
        )
    for key, what in (("quick", "--quick"), ("plant", "--plant")):
        if key in cfg.provenance and key in prev and cfg.provenance[key] != prev[key]:
            raise ResumeError(
                f"cannot resume: results in {cfg.out_dir} have {key}={prev[key]!r}, this run "
                f"{key}={cfg.provenance[key]!r} ({what}); use another --out or run without --resume"
            )
    store.load(read_rows(store.csv))
    cfg.provenance["_previous"] = prev


def _clean_outputs(out: Path) -> None:
    for name in (CSV_NAME, JSON_NAME):
        if (out / name).exists():
            (out / name).unlink()
    traces = out / TRACES_DIR
    if traces.is_dir():
        for p in traces.glob("*.csv.gz"):
            p.unlink()


def _merge_provenance(
    cfg: RunConfig, cells: list[Cell], status: str, t_start: float, counts: dict[str, int]
) -> dict[str, Any]:
    prev = cfg.provenance.get("_previous") or {}
    doc: dict[str, Any] = {"format": FORMAT, "status": status}
    doc.update({k: v for k, v in cfg.provenance.items() if not k.startswith("_")})
    agents = dict(prev.get("agents", {}))
    scenarios = dict(prev.get("scenarios", {}))
    env = dict(prev.get("cells", {}))
    for c in cells:
        agents[c.agent.name] = c.agent.to_dict()
        scenarios[c.scenario.name] = c.scenario.to_dict()
        env[c.key] = {"env_id": c.env_id, "env_kwargs": c.env_kwargs()}
    doc["agents"] = agents
    doc["scenarios"] = scenarios
    doc["seeds_by_agent"] = {}
    for c in cells:
        doc["seeds_by_agent"].setdefault(c.agent.name, [])
        if c.seed not in doc["seeds_by_agent"][c.agent.name]:
            doc["seeds_by_agent"][c.agent.name].append(c.seed)
    doc["executor"] = cfg.executor
    doc["jobs"] = cfg.jobs
    doc["started_utc"] = cfg.provenance.get("_started_utc")
    doc["finished_utc"] = (
        datetime.now(UTC).isoformat(timespec="seconds") if status != "running" else None
    )
    doc["wall_s"] = round(time.perf_counter() - t_start, 3)
    doc["counts"] = counts
    runs = list(prev.get("runs", []))
    runs.append(
        {
            "started_utc": doc["started_utc"],
            "finished_utc": doc["finished_utc"],
            "status": status,
            "command": doc.get("command"),
            "counts": counts,
        }
    )
    doc["runs"] = runs
    doc["cells"] = env
    return doc


def run_cells(cells: list[Cell], cfg: RunConfig) -> RunOutcome:
    """Run ``cells`` (skipping those already in the CSV with ``cfg.resume``) and record them.

    Writes ``<out>/leaderboard.csv`` after every cell, ``<out>/leaderboard.json`` (the
    provenance) at the start and at the end, traces under ``<out>/traces/``. On
    ``KeyboardInterrupt`` the files stay consistent and the interrupt is re-raised.
    """
    t_start = time.perf_counter()
    if "package" not in cfg.provenance:
        cfg.provenance.update(provenance_base())
    cfg.provenance.setdefault("_started_utc", datetime.now(UTC).isoformat(timespec="seconds"))
    order = {c.key: i for i, c in enumerate(cells)}
    store = _Store(cfg.out_dir, order)
    if cfg.resume:
        _check_resumable(cfg, store)
    cfg.out_dir.mkdir(parents=True, exist_ok=True)
    if not cfg.resume:
        _clean_outputs(cfg.out_dir)

    def done(key: str) -> bool:
        r = store.rows.get(key)
        return r is not None and (r.get("status") == "ok" or not cfg.retry_failed)

    todo = [c for c in cells if not done(c.key)]
    counts = {"planned": len(cells), "skipped": len(cells) - len(todo), "run": 0, "failed": 0}
    atomic_write_text(
        store.json,
        json.dumps(_merge_provenance(cfg, cells, "running", t_start, counts), indent=2) + "\n",
    )

    def record(row: dict[str, Any], traces: pd.DataFrame | None, cell: Cell) -> None:
        canon = store.add(row, traces, _keep(cfg, cell))
        counts["run"] += 1
        if canon.get("status") != "ok":
            counts["failed"] += 1
        if bar is not None:
            bar.set_postfix_str(f"failed={counts['failed']} last={cell.agent.name}", refresh=False)
            bar.update(1)

    bar = _progress_bar(len(todo), cfg.progress, counts["skipped"])
    interrupted = False
    try:
        if not todo:
            pass
        elif cfg.executor == "ray":
            _run_ray(todo, cfg, record)
        elif cfg.jobs == 1:
            for cell in todo:
                row, traces = execute_cell(cell, cfg.evaluator, None, _keep(cfg, cell))
                record(row, traces, cell)
        else:
            _run_pool(todo, cfg, record)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        if bar is not None:
            bar.close()
        status = "interrupted" if interrupted else "complete"
        if store.rows:
            store.write_csv()
        atomic_write_text(
            store.json,
            json.dumps(_merge_provenance(cfg, cells, status, t_start, counts), indent=2) + "\n",
        )
    return RunOutcome(
        rows=store.all_rows(),
        n_planned=len(cells),
        n_run=counts["run"],
        n_skipped=counts["skipped"],
        n_failed=counts["failed"],
        wall_s=time.perf_counter() - t_start,
        interrupted=interrupted,
    )


def _keep(cfg: RunConfig, cell: Cell) -> bool:
    """Whether the traces of ``cell`` are saved (``cfg.traces``: nominal, all, none)."""
    return cfg.traces == "all" or (cfg.traces == "nominal" and cell.scenario.group == "nominal")


def _progress_bar(total: int, enabled: bool, skipped: int) -> Any:
    if not enabled or total == 0:
        return None
    from tqdm import tqdm

    desc = "cells" if not skipped else f"cells ({skipped} resumed)"
    return tqdm(
        total=total, desc=desc, unit="cell", dynamic_ncols=True, smoothing=0.05, file=sys.stderr
    )


def _run_pool(todo: list[Cell], cfg: RunConfig, record: Callable[..., None]) -> None:
    """Run ``todo`` on a pool of ``cfg.jobs`` spawned worker processes.

    A worker that dies (``os._exit``, a segfault, the OOM killer) breaks the whole
    ``ProcessPoolExecutor``, and every cell in flight gets ``BrokenProcessPool``: the pool
    cannot say whose worker died. So at most ``jobs`` cells are in flight at a time, and
    the cells in flight at a breakage are *suspects*: each is run again alone, in a worker
    of its own, where a death can only be its own. A suspect that completes there is
    recorded as usual (a sound cell beside a dying one is never charged with the death);
    one whose own worker dies is retried once more alone, then recorded as failed.
    """
    ctx = multiprocessing.get_context("spawn")
    attempts: dict[str, int] = {}
    queue = list(todo)
    queue.reverse()  # pop() from the end: the plan's order
    suspects: list[Cell] = []
    sys_path = list(sys.path)
    died_msg = "worker process died while evaluating this cell (alone in its own worker)"

    def charge(cell: Cell) -> None:
        attempts[cell.key] = attempts.get(cell.key, 0) + 1
        if attempts[cell.key] >= MAX_ATTEMPTS:
            record(_failed_row(cell, died_msg), None, cell)
        else:
            suspects.append(cell)

    while queue or suspects:
        if suspects:
            batch, suspects[:] = suspects[: cfg.jobs], suspects[cfg.jobs :]
            for cell in _run_isolated(batch, cfg, record, ctx, sys_path):
                charge(cell)
            continue
        in_flight = _run_shared(queue, cfg, record, ctx, sys_path)
        if len(in_flight) == 1:  # alone in flight: the death was its own
            charge(in_flight[0])
        else:
            suspects.extend(in_flight)


def _collect(fut: Any, cell: Cell, record: Callable[..., None]) -> bool:
    """Record the result of ``fut``; False if its worker process died (BrokenProcessPool)."""
    try:
        row, traces = fut.result()
    except BrokenProcessPool:
        return False
    except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable result
        row, traces = _failed_row(cell, f"{type(exc).__name__}: {exc}"), None
    record(row, traces, cell)
    return True


def _run_shared(
    queue: list[Cell],
    cfg: RunConfig,
    record: Callable[..., None],
    ctx: Any,
    sys_path: list[str],
) -> list[Cell]:
    """Run cells popped from ``queue`` on one shared pool, at most ``cfg.jobs`` in flight,
    until the queue is empty (returns ``[]``) or the pool breaks (returns the cells that
    were in flight and lost; the ones not yet submitted stay in ``queue``)."""
    ex = ProcessPoolExecutor(max_workers=min(cfg.jobs, len(queue)), mp_context=ctx)
    in_flight: dict[Any, Cell] = {}
    lost: list[Cell] = []
    try:
        while queue or in_flight:
            while queue and len(in_flight) < cfg.jobs and not lost:
                cell = queue.pop()
                try:
                    fut = ex.submit(execute_cell, cell, cfg.evaluator, sys_path, _keep(cfg, cell))
                except BrokenProcessPool:
                    queue.append(cell)
                    break
                in_flight[fut] = cell
            if not in_flight:
                break
            finished, _ = wait(set(in_flight), return_when=FIRST_COMPLETED)
            for fut in finished:
                cell = in_flight.pop(fut)
                if not _collect(fut, cell, record):
                    lost.append(cell)
            if lost:  # the pool is broken: collect what the others finished, then stop
                rest, _ = wait(set(in_flight))
                for fut in rest:
                    cell = in_flight.pop(fut)
                    if not _collect(fut, cell, record):
                        lost.append(cell)
                break
    except KeyboardInterrupt:
        ex.shutdown(wait=False, cancel_futures=True)
        _terminate_workers(ex)
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)
    return lost


def _run_isolated(
    cells: list[Cell],
    cfg: RunConfig,
    record: Callable[..., None],
    ctx: Any,
    sys_path: list[str],
) -> list[Cell]:
    """Run each cell in a one-worker pool of its own (all at once); returns the cells whose
    own worker died."""
    pools = [ProcessPoolExecutor(max_workers=1, mp_context=ctx) for _ in cells]
    died: list[Cell] = []
    try:
        futures = {
            ex.submit(execute_cell, c, cfg.evaluator, sys_path, _keep(cfg, c)): c
            for ex, c in zip(pools, cells, strict=True)
        }
        remaining = set(futures)
        while remaining:
            finished, remaining = wait(remaining, return_when=FIRST_COMPLETED)
            for fut in finished:
                if not _collect(fut, futures[fut], record):
                    died.append(futures[fut])
    except KeyboardInterrupt:
        for ex in pools:
            ex.shutdown(wait=False, cancel_futures=True)
            _terminate_workers(ex)
        raise
    finally:
        for ex in pools:
            ex.shutdown(wait=True, cancel_futures=True)
    return died


def _terminate_workers(ex: ProcessPoolExecutor) -> None:
    procs = getattr(ex, "_processes", None) or {}
    for p in list(procs.values()):
        try:
            p.terminate()
        except Exception:  # noqa: BLE001,S110 - best effort on shutdown
            pass


def _run_ray(todo: list[Cell], cfg: RunConfig, record: Callable[..., None]) -> None:
    try:
        import ray
    except ImportError:
        raise RuntimeError(
            "--executor ray needs Ray: pip install 'puma-gym[ray]' (or pip install ray)"
        ) from None
    import logging

    started = False
    if not ray.is_initialized():
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "logging_level": logging.WARNING,
            "configure_logging": True,
        }
        if cfg.ray_address:
            kwargs["address"] = cfg.ray_address
        else:
            kwargs["num_cpus"] = cfg.jobs
        ray.init(**kwargs)
        started = True
    remote = ray.remote(num_cpus=1, max_retries=MAX_ATTEMPTS - 1)(execute_cell)
    sys_path = list(sys.path)
    refs = {remote.remote(c, cfg.evaluator, sys_path, _keep(cfg, c)): c for c in todo}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                cell = refs[ref]
                try:
                    row, traces = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a lost worker, a Ray error
                    row, traces = _failed_row(cell, f"ray: {type(exc).__name__}: {exc}"), None
                record(row, traces, cell)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
