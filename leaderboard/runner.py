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
* Each row carries :data:`CHECKSUM_COLUMN` (its values and its trace file's bytes); a
  resumed row must belong to the plan (or to a run recorded in ``leaderboard.json``) and
  match it, else :class:`ResumeError` names the row (:func:`verify_kept_rows`).
* A file the file system refuses (disk full, read-only, a folder in the way) raises
  :class:`WriteError` naming it: the CSV keeps its last complete version, the new trace of
  an unrecorded cell is removed, ``leaderboard.json`` says ``status: failed`` and why.
* Pool workers die with the process that started them (``PR_SET_PDEATHSIG`` and a
  watchdog thread, :func:`_worker_init`). One writer per folder: :mod:`leaderboard.lock`.
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import errno
import importlib
import io
import json
import multiprocessing
import os
import re
import signal
import stat
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from datetime import UTC, datetime
from hashlib import sha1, sha256
from pathlib import Path
from typing import Any

import pandas as pd

import puma_gym
from leaderboard.cells import (
    IDENTITY_COLUMNS,
    META_COLUMNS,
    METRIC_COLUMNS,
    AgentSpec,
    Cell,
    CellResult,
    Scenario,
)
from puma_gym import provenance
from puma_gym.ray_session import init_ray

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
    "execute_unit",
    "plan_units",
    "run_cells",
    "read_rows",
    "atomic_write_text",
    "atomic_write_bytes",
    "provenance_base",
    "CHECKSUM_COLUMN",
    "WriteError",
    "row_checksum",
    "verify_kept_rows",
    "read_json",
    "write_provenance",
    "mark_failed",
]

DEFAULT_EVALUATOR = "leaderboard.evaluate:run_cell"
"""``module:function`` evaluating one cell (the lead's single-episode evaluation)."""

MAX_TRACE_ROWS = 2000
CSV_NAME = "leaderboard.csv"
JSON_NAME = "leaderboard.json"
TRACES_DIR = "traces"
FORMAT = "puma-gym-leaderboard/1"
MAX_ATTEMPTS = 2  # per cell, when its worker process dies
CHECKSUM_COLUMN = "row_sha256"
"""Last CSV column: SHA-256 of the row's other values and of its trace file
(:func:`row_checksum`); ``--resume`` keeps a row only if it matches."""
MAX_CSV_BYTES = 256 * 1024 * 1024
"""Largest ``leaderboard.csv`` read back (a full plan is about 100 KB)."""
MAX_JSON_BYTES = 64 * 1024 * 1024
"""Largest ``leaderboard.json`` read back."""
MAX_TRACE_BYTES = 64 * 1024 * 1024
"""Largest trace file hashed on ``--resume`` (one is at most ~1 MB: MAX_TRACE_ROWS rows)."""
WATCHDOG_INTERVAL_S = 0.5
"""How often a pool worker checks that the leaderboard process is still its parent."""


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
class WriteError(RuntimeError):
    """A file of the results folder cannot be written (disk full, read-only, a folder in
    the way); the message names the file. The CLI reports it as ``error: ...``, status 2."""

    def __init__(self, path: Path, action: str, exc: OSError) -> None:
        reason = exc.strerror or str(exc)
        super().__init__(f"cannot {action} {path}: {reason} (errno {exc.errno})")
        self.path = path


def _tmp_path(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and ``os.replace``: ``path`` holds
    either its old content or the new one, never a part. Raises :class:`WriteError` naming
    ``path`` (the temporary file removed) when the file system refuses."""
    path = Path(path)
    tmp = _tmp_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise WriteError(path, "write", exc) from None
    finally:
        _unlink_quietly(tmp)


def atomic_write_text(path: str | Path, text: str) -> None:
    """:func:`atomic_write_bytes` of ``text`` in UTF-8."""
    atomic_write_bytes(path, text.encode("utf-8"))


_DEFERRED_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def _interrupts_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM back for the body; deliver the first one that came right after.

    Why: recording a row is two writes (its trace file, then the CSV); a Ctrl-C landing just
    after the CSV's ``os.replace`` made the rollback delete a trace file the CSV on disk
    already referenced, and ``--resume`` then refused the folder. The handlers are swapped
    (not the thread's signal mask: a process-directed signal is taken by whichever thread
    does not block it, e.g. the process pool's manager thread, and Python then interrupts
    the main thread anyway). Main thread only: Python installs handlers and raises
    ``KeyboardInterrupt`` there alone.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[signal.Signals] = []

    def hold(signum: int, frame: Any) -> None:
        pending.append(signal.Signals(signum))

    previous = {s: signal.signal(s, hold) for s in _DEFERRED_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if pending:
            signum = pending[0]
            handler = previous[signum]
            if callable(handler):
                handler(signum, None)  # e.g. default_int_handler: KeyboardInterrupt here
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)


def _unlink_quietly(path: Path) -> None:
    try:
        path.unlink(missing_ok=True)
    except OSError:  # a read-only folder: nothing was created there either
        pass


def _write_in_place(path: Path, data: bytes) -> None:
    """Overwrite the regular file ``path`` in place (not atomic): the last resort for the
    provenance file when the disk is too full for a temporary copy (overwriting reuses the
    file's own blocks)."""
    try:
        if not path.is_file() or path.is_symlink():
            raise FileNotFoundError(errno.ENOENT, "no regular file to overwrite", str(path))
        with open(path, "r+b") as fh:
            fh.write(data)
            fh.truncate()
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        raise WriteError(path, "write", exc) from None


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


_FIXED_LEAD = [*IDENTITY_COLUMNS, *METRIC_COLUMNS]
_FIXED_TAIL = [*META_COLUMNS, CHECKSUM_COLUMN]
_FIXED_COLUMNS = frozenset(_FIXED_LEAD) | frozenset(_FIXED_TAIL)


def _columns(rows: Iterable[dict[str, str]]) -> list[str]:
    extra: set[str] = set()
    for r in rows:
        extra.update(k for k in r if k not in _FIXED_COLUMNS)
    return _FIXED_LEAD + sorted(extra) + _FIXED_TAIL


_UNCHECKED = frozenset({CHECKSUM_COLUMN, "wall_s"})


def row_checksum(row: dict[str, str], traces_sha256: str | None) -> str:
    """SHA-256 (hex) of a canonical row's non-empty values and of the SHA-256 of its trace
    file (``None``: no trace file). Left out: the checksum column itself, ``wall_s`` (wall
    clock, not a result: a resumed CSV stays identical to an uninterrupted one but for
    ``wall_s``) and empty values (the CSV gives a row the empty value of every column that
    only other rows have)."""
    items = sorted((k, v) for k, v in row.items() if k not in _UNCHECKED and v != "")
    doc = json.dumps({"row": items, "traces_sha256": traces_sha256 or ""}, separators=(",", ":"))
    return sha256(doc.encode("utf-8")).hexdigest()


def _csv_line(cols: list[str], row: dict[str, str]) -> str:
    """One CSV line of ``row`` in ``cols`` (as ``csv.DictWriter`` writes it: "" for a
    missing column; a column not in ``cols`` raises ValueError)."""
    wrong = sorted(set(row) - set(cols))
    if wrong:
        raise ValueError(f"dict contains fields not in fieldnames: {wrong}")
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow([row.get(c, "") for c in cols])
    return buf.getvalue()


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
    _check_readable(path, MAX_CSV_BYTES, ResumeError)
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


def _check_readable(path: Path, max_bytes: int, error: type[Exception]) -> None:
    """``path`` must be a regular file of at most ``max_bytes`` (no FIFO, device or
    unbounded file is opened); raises ``error`` naming it."""
    try:
        st = os.stat(path)
    except OSError as exc:
        raise error(f"cannot read {path}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"cannot read {path}: not a regular file")
    if st.st_size > max_bytes:
        raise error(f"cannot read {path}: {st.st_size} bytes, more than the {max_bytes} allowed")


def read_json(path: str | Path, error: type[Exception] = ResumeError) -> dict[str, Any]:
    """The provenance document ``path`` (size-bounded; raises ``error`` naming it)."""
    path = Path(path)
    _check_readable(path, MAX_JSON_BYTES, error)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise error(f"provenance file {path} is unreadable: {exc}") from None
    if not isinstance(doc, dict):
        raise error(f"provenance file {path} is not a JSON object")
    return doc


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
    _extend_sys_path(sys_path)
    t0 = time.perf_counter()
    result: CellResult | None = None
    error: str | None = None
    try:
        evaluator = evaluator or DEFAULT_EVALUATOR
        fn = _resolve_evaluator(evaluator)
        result = fn(cell)
        if not isinstance(result, CellResult):
            raise TypeError(f"{evaluator} returned {type(result).__name__}, not CellResult")
    except Exception as exc:  # noqa: BLE001 - a crashing cell is recorded, the run goes on
        result, error = None, _error_text(exc)
    return _cell_row(cell, result, error, time.perf_counter() - t0, keep_traces)


def execute_unit(
    cells: Sequence[Cell],
    evaluator: str | None = None,
    sys_path: Sequence[str] | None = None,
    keep_traces: Sequence[bool] | None = None,
) -> list[tuple[dict[str, Any], pd.DataFrame | None]]:
    """Evaluate a unit of work: one cell (:func:`execute_cell`), or a batch of cells of one
    agent and configuration in the batched env (:func:`leaderboard.batched.run_batch`;
    units of several cells are only formed for the default evaluator, :func:`plan_units`).
    A batch that raises is recorded as failed for each of its cells. ``wall_s`` of a
    batched cell is the batch's wall time divided by its number of cells."""
    keeps = list(keep_traces) if keep_traces is not None else [True] * len(cells)
    if len(cells) == 1:
        return [execute_cell(cells[0], evaluator, sys_path, keeps[0])]
    _extend_sys_path(sys_path)
    t0 = time.perf_counter()
    try:
        from leaderboard.batched import run_batch

        results: list[CellResult | None] = list(run_batch(cells))
        if len(results) != len(cells):
            raise RuntimeError(f"run_batch returned {len(results)} results for {len(cells)} cells")
        errors: list[str | None] = [r.error for r in results]  # type: ignore[union-attr]
    except Exception as exc:  # noqa: BLE001 - recorded for every cell of the batch
        results, errors = [None] * len(cells), [_error_text(exc)] * len(cells)
    wall = (time.perf_counter() - t0) / len(cells)
    return [
        _cell_row(c, r, e, wall, k) for c, r, e, k in zip(cells, results, errors, keeps, strict=True)
    ]


def _extend_sys_path(sys_path: Sequence[str] | None) -> None:
    if sys_path:
        for entry in reversed(list(sys_path)):
            if entry not in sys.path:
                sys.path.insert(0, entry)


def _error_text(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _cell_row(
    cell: Cell, result: CellResult | None, error: str | None, wall: float, keep_traces: bool
) -> tuple[dict[str, Any], pd.DataFrame | None]:
    """The CSV row (identity columns from the cell, then bookkeeping) and traces of a cell."""
    metrics: dict[str, Any] = {}
    traces: pd.DataFrame | None = None
    if result is not None:
        metrics = dict(result.row or {})
        traces = _downsample(result.traces) if keep_traces and result.traces is not None else None
        error = error or result.error
    row: dict[str, Any] = {
        k: v for k, v in metrics.items() if k not in IDENTITY_COLUMNS and k not in META_COLUMNS
    }
    row.update(cell.identity())
    row["wall_s"] = round(wall, 3)
    row["status"] = "failed" if error else "ok"
    row["error"] = error or ""
    row["key"] = cell.key
    return row, traces


def plan_units(cells: Sequence[Cell], cfg: RunConfig) -> list[list[Cell]]:
    """Group ``cells`` into units of work: with ``cfg.batch`` and the default evaluator,
    the cells that :func:`leaderboard.batched.batch_support` accepts are grouped by
    :func:`leaderboard.batched.batch_key` into batches of at most ``cfg.batch`` cells; every
    other cell is a unit of its own (the single env). The batches come first (each in the
    plan's order of its first cell), then the single cells in the plan's order: the many
    cells of the batches are recorded early, and an interrupted run resumed with
    ``--resume`` has the fast part done. (The CSV is in the plan's order either way.)"""
    if not cfg.batch or cfg.evaluator != DEFAULT_EVALUATOR:
        return [[c] for c in cells]
    from leaderboard.batched import batch_key, batch_support

    units: list[list[Cell]] = []
    open_units: dict[str, list[Cell]] = {}
    for c in cells:
        if batch_support(c) is not None:
            units.append([c])
            continue
        key = batch_key(c)
        unit = open_units.get(key)
        if unit is None or len(unit) >= cfg.batch:
            unit = []
            open_units[key] = unit
            units.append(unit)
        unit.append(c)
    return [u for u in units if len(u) > 1 or batch_support(u[0]) is None] + [
        u for u in units if len(u) == 1 and batch_support(u[0]) is not None
    ]


def _failed_row(cell: Cell, error: str) -> dict[str, Any]:
    row: dict[str, Any] = dict(cell.identity())
    row.update({"wall_s": 0.0, "status": "failed", "error": error, "key": cell.key})
    return row


# ----------------------------------------------------------------------------- provenance
def provenance_base() -> dict[str, Any]:
    """Version, git commit, libraries and machine: the parts of the provenance that do not
    depend on the run (from :mod:`puma_gym.provenance`, which writes nothing)."""
    return {
        "package": {"name": "puma-gym", "version": puma_gym.__version__},
        "git": provenance.git_state(),
        "libraries": provenance.versions(provenance.DEFAULT_LIBRARIES),
        "machine": provenance.machine(),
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
        # the CSV is rewritten whole after every unit (atomic, so an interrupted run keeps a
        # readable file): its column set and each row's rendered line are kept between
        # writes, so a write costs O(rows) joins instead of O(rows x columns) formatting
        self._extra: Counter[str] = Counter()
        self._lines: dict[str, tuple[dict[str, str], str]] = {}
        self._lines_cols: list[str] = []

    def _put(self, key: str, row: dict[str, str] | None) -> None:
        """Set (or, with None, remove) the row of ``key``, keeping the column count."""
        old = self.rows.pop(key, None)
        if old is not None:
            self._extra.subtract(k for k in old if k not in _FIXED_COLUMNS)
        if row is not None:
            self.rows[key] = row
            self._extra.update(k for k in row if k not in _FIXED_COLUMNS)

    def load(self, rows: list[dict[str, str]]) -> None:
        for i, r in enumerate(rows):
            self._put(r["key"], r)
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
        """Record ``row`` (and its traces): the trace file first, then the whole CSV. If the
        CSV cannot be written, the row is forgotten and its new trace file removed, so the
        folder never holds a trace file that no row references."""
        return self.add_many([(row, traces, save_traces)])[0]

    def add_many(
        self, items: Sequence[tuple[dict[str, Any], pd.DataFrame | None, bool]]
    ) -> list[dict[str, str]]:
        """Record the rows of one unit of work (``(row, traces, save_traces)`` each) as
        :meth:`add` does, with one CSV write for all of them (the CSV is rewritten whole:
        one write per row made a 2000-cell run spend a minute of CPU on it). If the CSV
        cannot be written, every row of the unit is forgotten and its new trace files
        removed."""
        with _interrupts_deferred():
            return self._add_many(items)

    def _add_many(
        self, items: Sequence[tuple[dict[str, Any], pd.DataFrame | None, bool]]
    ) -> list[dict[str, str]]:
        undo: list[tuple[str, dict[str, str] | None, Path | None]] = []
        out: list[dict[str, str]] = []
        try:
            for row, traces, save_traces in items:
                row = dict(row)
                row["traces"] = ""
                trace_path: Path | None = None
                trace_sha: str | None = None
                key = str(row["key"])
                before = self.rows.get(key)
                if save_traces and traces is not None and len(traces):
                    name = _safe_name(key)
                    trace_path = self.traces / name
                    undo.append((key, before, trace_path))  # before the file is written
                    trace_sha = _write_traces(trace_path, traces)
                    row["traces"] = f"{TRACES_DIR}/{name}"
                else:
                    undo.append((key, before, None))
                canon = _canonical(row)
                canon[CHECKSUM_COLUMN] = row_checksum(canon, trace_sha)
                self._put(key, canon)
                out.append(canon)
            self.write_csv()
        except BaseException:
            for key, before, trace_path in reversed(undo):
                self._put(key, before)
                if trace_path is not None and (before is None or not before.get("traces")):
                    _unlink_quietly(trace_path)
            raise
        return out

    def write_csv(self) -> None:
        atomic_write_text(self.csv, self._csv_text())

    def _csv_text(self) -> str:
        """:func:`_csv_text` of the sorted rows (the same text), from the kept lines."""
        cols = _FIXED_LEAD + sorted(k for k, n in self._extra.items() if n > 0) + _FIXED_TAIL
        if cols != self._lines_cols:
            self._lines.clear()
            self._lines_cols = cols
        parts = [_csv_line(cols, {c: c for c in cols})]
        for r in self._sorted():
            kept = self._lines.get(r["key"])
            if kept is None or kept[0] is not r:
                kept = (r, _csv_line(cols, r))
                self._lines[r["key"]] = kept
            parts.append(kept[1])
        return "".join(parts)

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


def _write_traces(path: Path, traces: pd.DataFrame) -> str:
    """Write the (downsampled) traces as gzip CSV; returns the file's SHA-256 (hex)."""
    df = _downsample(traces)
    buf = io.BytesIO()
    df.to_csv(buf, index=False, float_format="%.7g", compression={"method": "gzip", "mtime": 0})
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return sha256(data).hexdigest()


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
    batch: int = 0
    """Largest batch of cells run together in the batched env (:func:`plan_units`);
    0: every cell alone in the single env (the default)."""

    def __post_init__(self) -> None:
        self.out_dir = Path(self.out_dir)
        if self.executor not in ("process", "ray"):
            raise ValueError(f"executor must be 'process' or 'ray', got {self.executor!r}")
        if self.traces not in ("nominal", "all", "none"):
            raise ValueError(f"traces must be 'nominal', 'all' or 'none', got {self.traces!r}")
        if int(self.jobs) < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs!r}")
        self.jobs = int(self.jobs)
        if isinstance(self.batch, bool) or int(self.batch) < 0:
            raise ValueError(f"batch must be an integer >= 0, got {self.batch!r}")
        self.batch = int(self.batch)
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


def _check_resumable(cfg: RunConfig, store: _Store, cells: list[Cell]) -> None:
    if not store.csv.exists():
        return
    if not store.json.exists():
        raise ResumeError(f"cannot resume: {store.csv} has no provenance file {store.json}")
    prev = read_json(store.json)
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
    rows = read_rows(store.csv)
    verify_kept_rows(rows, cells, prev, store.out)
    store.load(rows)
    cfg.provenance["_previous"] = prev


def verify_kept_rows(
    rows: list[dict[str, str]], cells: list[Cell], prev: dict[str, Any], out_dir: Path
) -> None:
    """Check every row ``--resume`` would keep; raises :class:`ResumeError` naming the first
    bad row (decided: refuse, never recompute silently; the message says how to proceed).

    A row is kept only if (1) its key is a cell of this run's plan, or of an earlier run of
    this folder recorded in ``leaderboard.json`` (``cells``: a run on a subset of agents
    merges into the folder), (2) its identity columns are those of that cell (agent,
    scenario, seed, ... for a planned cell; the agent of the key otherwise), (3) its trace
    file, if it names one, is the cell's own file under ``traces/`` and (4) its
    :data:`CHECKSUM_COLUMN` matches its values and the trace file's bytes. So a hand-added
    row (``evil/agent``), a hand-edited value or trace, and rows of a CSV copied from
    elsewhere are refused. (A forger who also edits ``leaderboard.json`` and recomputes the
    checksum is not stopped: the checksum has no secret; it guards against accidents and
    casual edits, not against someone who can write the folder.)"""
    csv_path = out_dir / CSV_NAME
    plan = {c.key: c for c in cells}
    cells_doc = prev.get("cells")
    recorded: dict[str, Any] = cells_doc if isinstance(cells_doc, dict) else {}
    hint = "remove the row from the CSV, or run without --resume to recompute everything"
    seen: set[str] = set()
    for line, r in enumerate(rows, start=2):  # line 1 is the header
        key = r.get("key", "")
        where = f"cannot resume: {csv_path} line {line} (key {key!r})"
        if key in seen:
            raise ResumeError(f"{where}: the key appears twice; {hint}")
        seen.add(key)
        cell = plan.get(key)
        if cell is not None:
            ident = _canonical(cell.identity())
            for col, want in ident.items():
                if r.get(col, "") != want:
                    raise ResumeError(
                        f"{where}: {col}={r.get(col, '')!r}, but the planned cell has "
                        f"{col}={want!r}; {hint}"
                    )
        elif key not in recorded:
            raise ResumeError(
                f"{where}: agent {r.get('agent', '')!r} on scenario {r.get('scenario', '')!r} "
                f"is a cell neither of this plan nor of the runs recorded in "
                f"{out_dir / JSON_NAME}; {hint}"
            )
        elif r.get("agent", "") != key.split("|", 1)[0]:
            raise ResumeError(f"{where}: agent {r.get('agent', '')!r} is not the key's; {hint}")
        digest = r.get(CHECKSUM_COLUMN, "")
        if not digest:
            raise ResumeError(
                f"{where}: the row has no {CHECKSUM_COLUMN} (written by hand or by an older "
                f"version); {hint}"
            )
        trace_sha = None
        if r.get("traces"):
            expected = f"{TRACES_DIR}/{_safe_name(key)}"
            if r["traces"] != expected:
                raise ResumeError(
                    f"{where}: traces={r['traces']!r} is not the cell's trace file {expected!r}; "
                    f"{hint}"
                )
            trace_file = out_dir / expected
            if trace_file.is_symlink():
                raise ResumeError(f"{where}: its trace file {trace_file} is a symlink; {hint}")
            try:
                _check_readable(trace_file, MAX_TRACE_BYTES, ResumeError)
            except ResumeError as exc:  # the bare "cannot read <file>" named no row
                raise ResumeError(f"{where}: {exc}; {hint}") from None
            try:
                trace_sha = sha256(trace_file.read_bytes()).hexdigest()
            except OSError as exc:
                raise ResumeError(
                    f"{where}: cannot read its trace file {trace_file}: {exc}"
                ) from None
        if row_checksum(r, trace_sha) != digest:
            what = "its values or its trace file" if trace_sha else "its values"
            raise ResumeError(
                f"{where}: {what} do not match its {CHECKSUM_COLUMN} (edited after the run?); "
                f"{hint}"
            )


def _clean_outputs(out: Path) -> None:
    paths = [out / CSV_NAME, out / JSON_NAME]
    traces = out / TRACES_DIR
    if traces.is_dir() and not traces.is_symlink():
        paths += sorted(traces.glob("*.csv.gz"))
    for path in paths:
        if path.exists() or path.is_symlink():
            try:
                path.unlink()
            except OSError as exc:
                raise WriteError(path, "remove the previous", exc) from None


def _merge_provenance(
    cfg: RunConfig,
    cells: list[Cell],
    status: str,
    t_start: float,
    counts: dict[str, int],
    error: str | None = None,
) -> dict[str, Any]:
    prev = cfg.provenance.get("_previous") or {}
    doc: dict[str, Any] = {"format": FORMAT, "status": status}
    if error is not None:
        doc["error"] = error
    doc.update({k: v for k, v in cfg.provenance.items() if not k.startswith("_")})
    agents = dict(prev.get("agents", {}))
    scenarios = dict(prev.get("scenarios", {}))
    env = dict(prev.get("cells", {}))
    for c in cells:
        agents[c.agent.name] = c.agent.to_dict()
        scenarios[c.scenario.name] = c.scenario.to_dict()
        env[c.key] = {"env_id": c.env_id, "env_kwargs": c.env_kwargs()}
        options = c.reset_options()  # a moving obstacle's path: how the env was reset
        if options is not None:
            env[c.key]["reset_options"] = options
        if c.observation_adapter is not None:
            env[c.key]["observation_adapter"] = c.observation_adapter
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
            **({"error": error} if error is not None else {}),
        }
    )
    doc["runs"] = runs
    doc["cells"] = env
    return doc


def run_cells(cells: list[Cell], cfg: RunConfig) -> RunOutcome:
    """Run ``cells`` (skipping those already in the CSV with ``cfg.resume``) and record them.

    Writes ``<out>/leaderboard.csv`` after every cell, ``<out>/leaderboard.json`` (the
    provenance) at the start and at the end, traces under ``<out>/traces/``. On
    ``KeyboardInterrupt`` the files stay consistent and the interrupt is re-raised. Any
    other error (e.g. :class:`WriteError`: disk full, read-only folder) is re-raised after
    ``leaderboard.json`` is set to ``status: failed`` with the reason (``error``); the CSV
    then holds the cells recorded before it, each with its trace file. The caller holds
    the folder's lock (:mod:`leaderboard.lock`; ``python -m leaderboard`` takes it).
    """
    t_start = time.perf_counter()
    if "package" not in cfg.provenance:
        cfg.provenance.update(provenance_base())
    cfg.provenance.setdefault("_started_utc", datetime.now(UTC).isoformat(timespec="seconds"))
    order = {c.key: i for i, c in enumerate(cells)}
    store = _Store(cfg.out_dir, order)
    if cfg.resume:
        _check_resumable(cfg, store, cells)

    def done(key: str) -> bool:
        r = store.rows.get(key)
        return r is not None and (r.get("status") == "ok" or not cfg.retry_failed)

    todo = [c for c in cells if not done(c.key)]
    counts = {"planned": len(cells), "skipped": len(cells) - len(todo), "run": 0, "failed": 0}

    def record_many(items: Sequence[tuple[dict[str, Any], pd.DataFrame | None, Cell]]) -> None:
        """Record the rows of one unit (one CSV write)."""
        canons = store.add_many([(row, traces, _keep(cfg, cell)) for row, traces, cell in items])
        for canon, (_, _, cell) in zip(canons, items, strict=True):
            counts["run"] += 1
            if canon.get("status") != "ok":
                counts["failed"] += 1
            if bar is not None:
                bar.set_postfix_str(
                    f"failed={counts['failed']} last={cell.agent.name}", refresh=False
                )
                bar.update(1)

    def record(row: dict[str, Any], traces: pd.DataFrame | None, cell: Cell) -> None:
        record_many([(row, traces, cell)])

    record.many = record_many  # type: ignore[attr-defined]  # a unit's rows at once

    bar = None
    interrupted = False
    failure: str | None = None
    try:
        try:
            cfg.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise WriteError(cfg.out_dir, "create the results folder", exc) from None
        if not cfg.resume:
            _clean_outputs(cfg.out_dir)
        write_provenance(store.json, _merge_provenance(cfg, cells, "running", t_start, counts))
        bar = _progress_bar(len(todo), cfg.progress, counts["skipped"])
        units = plan_units(todo, cfg)
        if not todo:
            pass
        elif cfg.executor == "ray":
            _run_ray(units, cfg, record)
        elif cfg.jobs == 1:
            for unit in units:
                keeps = [_keep(cfg, c) for c in unit]
                results = execute_unit(unit, cfg.evaluator, None, keeps)
                record_many(
                    [(row, traces, cell) for cell, (row, traces) in zip(unit, results, strict=True)]
                )
        else:
            _run_pool(units, cfg, record)
        if store.rows:
            store.write_csv()  # this run's cells first (a resume merges earlier ones after)
    except KeyboardInterrupt:
        interrupted = True
        raise
    except BaseException as exc:
        failure = str(exc) if isinstance(exc, WriteError) else f"{type(exc).__name__}: {exc}"
        raise
    finally:
        if bar is not None:
            bar.close()
        status = "interrupted" if interrupted else "failed" if failure else "complete"
        doc = _merge_provenance(cfg, cells, status, t_start, counts, error=failure)
        try:
            write_provenance(store.json, doc)
        except WriteError as exc:
            if failure is None and not interrupted:
                raise
            print(f"warning: {exc}; it may still say status 'running'", file=sys.stderr)
    return RunOutcome(
        rows=store.all_rows(),
        n_planned=len(cells),
        n_run=counts["run"],
        n_skipped=counts["skipped"],
        n_failed=counts["failed"],
        wall_s=time.perf_counter() - t_start,
        interrupted=interrupted,
    )


def write_provenance(path: Path, doc: dict[str, Any]) -> None:
    """Write the provenance document atomically; when the file system refuses (a full
    disk has no room for the temporary copy), overwrite the existing file in place."""
    data = (json.dumps(doc, indent=2) + "\n").encode("utf-8")
    try:
        atomic_write_bytes(path, data)
    except WriteError as first:
        try:
            _write_in_place(path, data)
        except WriteError:
            raise first from None


def mark_failed(out_dir: Path, reason: str) -> None:
    """Set ``<out_dir>/leaderboard.json`` (and its last ``runs`` entry) to ``status:
    failed`` with ``error: reason`` (a step after the cells failed, e.g. the report).
    Raises :class:`ResumeError` if the file is unreadable, :class:`WriteError`."""
    path = Path(out_dir) / JSON_NAME
    doc = read_json(path, error=ResumeError)
    doc["status"] = "failed"
    doc["error"] = reason
    runs = doc.get("runs")
    if isinstance(runs, list) and runs and isinstance(runs[-1], dict):
        runs[-1]["status"] = "failed"
        runs[-1]["error"] = reason
    write_provenance(path, doc)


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


# ----------------------------------------------------------------------------- worker lifetime
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def set_parent_death_signal(sig: int = signal.SIGKILL) -> bool:
    """Ask Linux to send ``sig`` to this process when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``); False where that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def start_parent_watchdog(parent_pid: int, interval_s: float = WATCHDOG_INTERVAL_S) -> None:
    """Exit this process (``os._exit``) as soon as ``parent_pid`` is no longer its parent
    (an orphan is re-parented to init or a subreaper): a daemon thread polling
    ``os.getppid()`` every ``interval_s`` seconds, the portable fallback of
    :func:`set_parent_death_signal`."""

    def watch() -> None:
        while True:
            if os.getppid() != parent_pid:
                os._exit(70)  # EX_SOFTWARE: the leaderboard that owned this worker is gone
            time.sleep(interval_s)

    threading.Thread(target=watch, name="puma-gym-parent-watchdog", daemon=True).start()


def _worker_init(parent_pid: int, threads: int = 0) -> None:
    """Pool-worker initializer: the worker dies with the leaderboard process (issue 18 R7:
    a ``kill -9`` of the leaderboard left its ~270 MB workers, and through them the
    multiprocessing resource tracker, running). ``PR_SET_PDEATHSIG`` kills it at once on
    Linux; the watchdog thread covers other systems and the moment before ``prctl``.

    ``threads`` (> 0): the worker's share of the cores for numba's ``prange`` (the batched
    env's kernel) and torch. Two workers on two cores each running two kernel threads made
    the batched kernel 15 % slower than one thread each (measured, session 11)."""
    set_parent_death_signal()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(70)
    start_parent_watchdog(parent_pid)
    if threads > 0:
        os.environ["OMP_NUM_THREADS"] = str(threads)  # torch, if it is imported later
        try:
            import numba

            most = int(getattr(numba.config, "NUMBA_NUM_THREADS", threads))
            numba.set_num_threads(max(1, min(threads, most)))
        except ImportError:  # pragma: no cover - numba is a core dependency
            pass
        if "torch" in sys.modules:
            sys.modules["torch"].set_num_threads(threads)


def worker_threads(workers: int) -> int:
    """Threads per worker so that ``workers`` processes share this machine's cores (>= 1)."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return max(1, cores // max(1, int(workers)))


def _pool(ctx: Any, workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=ctx, initializer=_worker_init,
        initargs=(os.getpid(), worker_threads(workers)),
    )


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """``workers`` spawned worker processes that die with this process (:func:`_worker_init`);
    spawned, not forked: the parent may hold OpenMP threads (numba), which fork does not
    survive."""
    return _pool(multiprocessing.get_context("spawn"), workers)


def _run_pool(todo: list[list[Cell]], cfg: RunConfig, record: Callable[..., None]) -> None:
    """Run the units ``todo`` on a pool of ``cfg.jobs`` spawned worker processes.

    A worker that dies (``os._exit``, a segfault, the OOM killer) breaks the whole
    ``ProcessPoolExecutor``, and every cell in flight gets ``BrokenProcessPool``: the pool
    cannot say whose worker died. So at most ``jobs`` cells are in flight at a time, and
    the cells in flight at a breakage are *suspects*: each is run again alone, in a worker
    of its own, where a death can only be its own. A suspect that completes there is
    recorded as usual (a sound cell beside a dying one is never charged with the death);
    one whose own worker dies is retried once more alone, then recorded as failed. A
    batch of several cells (:func:`plan_units`) lost with its worker is a set of suspects
    too: its cells are run again one by one.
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
        lost_units = _run_shared(queue, cfg, record, ctx, sys_path)
        if len(lost_units) == 1 and len(lost_units[0]) == 1:  # alone: the death was its own
            charge(lost_units[0][0])
        else:
            suspects.extend(c for unit in lost_units for c in unit)


def _collect(fut: Any, unit: Any, record: Callable[..., None]) -> bool:
    """Record the result of ``fut`` (one cell's, or a unit's list of them); False if its
    worker process died (BrokenProcessPool)."""
    cells = unit if isinstance(unit, list) else [unit]
    try:
        result = fut.result()
        results = result if isinstance(unit, list) else [result]
    except BrokenProcessPool:
        return False
    except Exception as exc:  # noqa: BLE001 - e.g. an unpicklable result
        results = [(_failed_row(c, f"{type(exc).__name__}: {exc}"), None) for c in cells]
    items = [(row, traces, cell) for cell, (row, traces) in zip(cells, results, strict=True)]
    many = getattr(record, "many", None)
    if many is not None:  # one CSV write for the unit
        many(items)
    else:
        for row, traces, cell in items:
            record(row, traces, cell)
    return True


def _run_shared(
    queue: list[list[Cell]],
    cfg: RunConfig,
    record: Callable[..., None],
    ctx: Any,
    sys_path: list[str],
) -> list[list[Cell]]:
    """Run units popped from ``queue`` on one shared pool, at most ``cfg.jobs`` in flight,
    until the queue is empty (returns ``[]``) or the pool breaks (returns the units that
    were in flight and lost; the ones not yet submitted stay in ``queue``)."""
    ex = _pool(ctx, min(cfg.jobs, len(queue)))
    in_flight: dict[Any, list[Cell]] = {}
    lost: list[list[Cell]] = []
    try:
        while queue or in_flight:
            while queue and len(in_flight) < cfg.jobs and not lost:
                unit = queue.pop()
                keeps = [_keep(cfg, c) for c in unit]
                try:
                    fut = ex.submit(execute_unit, unit, cfg.evaluator, sys_path, keeps)
                except BrokenProcessPool:
                    queue.append(unit)
                    break
                in_flight[fut] = unit
            if not in_flight:
                break
            finished, _ = wait(set(in_flight), return_when=FIRST_COMPLETED)
            for fut in finished:
                unit = in_flight.pop(fut)
                if not _collect(fut, unit, record):
                    lost.append(unit)
            if lost:  # the pool is broken: collect what the others finished, then stop
                rest, _ = wait(set(in_flight))
                for fut in rest:
                    unit = in_flight.pop(fut)
                    if not _collect(fut, unit, record):
                        lost.append(unit)
                break
    except BaseException:  # an interrupt, or record() failing (disk full): stop the workers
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
    pools = [_pool(ctx, 1) for _ in cells]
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
    except BaseException:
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


def _run_ray(todo: list[list[Cell]], cfg: RunConfig, record: Callable[..., None]) -> None:
    try:
        import ray
    except ImportError:
        raise RuntimeError(
            "--executor ray needs Ray: pip install 'puma-gym[ray]' (or pip install ray)"
        ) from None
    started = init_ray(cfg.ray_address, cfg.jobs)
    remote = ray.remote(num_cpus=1, max_retries=MAX_ATTEMPTS - 1)(execute_unit)
    sys_path = list(sys.path)
    refs = {
        remote.remote(u, cfg.evaluator, sys_path, [_keep(cfg, c) for c in u]): u for u in todo
    }
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                unit = refs[ref]
                try:
                    results = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 - a lost worker, a Ray error
                    msg = f"ray: {type(exc).__name__}: {exc}"
                    results = [(_failed_row(c, msg), None) for c in unit]
                for cell, (row, traces) in zip(unit, results, strict=True):
                    record(row, traces, cell)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()
