"""Timing primitives, the result table and the machine description of ``make bench``."""

from __future__ import annotations

import os
import platform
import statistics
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata

__all__ = ["Row", "Table", "time_blocks", "time_calls", "machine_lines", "Settings"]


@dataclass
class Settings:
    """How much to time: blocks of ``block`` steps, ``repeats`` of them, after ``warmup``."""

    block: int = 1000
    repeats: int = 8
    warmup: int = 200
    quick: bool = False

    @classmethod
    def make(cls, quick: bool) -> Settings:
        if quick:
            return cls(block=250, repeats=4, warmup=50, quick=True)
        return cls()


@dataclass
class Row:
    """One line of the table: a figure in microseconds per step (``us``), or ``n/a``."""

    section: str
    name: str
    us: float | None = None
    note: str = ""
    rate: float | None = None  # aggregate steps per second, for vector rows
    spread: tuple[float, float] | None = None  # min and max over the repeats (us)


@dataclass
class Table:
    rows: list[Row] = field(default_factory=list)
    base_us: float | None = None
    base_name: str = ""

    def add(self, row: Row) -> Row:
        self.rows.append(row)
        return row

    def guarded(self, section: str, name: str, fn: Callable[[], Row | None]) -> Row:
        """Run ``fn`` (which returns the row, or None = n/a); any exception gives n/a + reason."""
        try:
            row = fn()
            if row is None:
                row = Row(section, name, note="n/a")
        except Exception as exc:  # noqa: BLE001 - a benchmark row must never crash the table
            reason = f"{type(exc).__name__}: {exc}".replace("\n", " ")
            if os.environ.get("BENCH_TRACEBACK"):
                traceback.print_exc()
            row = Row(section, name, note=f"n/a ({reason[:150]})")
        row.section, row.name = section, name
        return self.add(row)

    def render(self) -> str:
        w_name = max([len(r.name) for r in self.rows] + [20]) + 2
        head = f"{'':<{w_name}}{'us/step':>10}{'x mj_step':>11}{'min-max us':>17}  note"
        out: list[str] = []
        section = None
        for r in self.rows:
            if r.section != section:
                section = r.section
                out.append("")
                out.append(f"== {section} ==")
                out.append(head)
            if r.us is None:
                out.append(f"{r.name:<{w_name}}{'n/a':>10}{'':>11}{'':>17}  {r.note}")
                continue
            ratio = f"{r.us / self.base_us:.2f}" if self.base_us else "n/a"
            spread = f"{r.spread[0]:.1f}-{r.spread[1]:.1f}" if r.spread else ""
            note = r.note
            if r.rate is not None:
                note = f"{r.rate:,.0f} inner steps/s. " + note
            out.append(f"{r.name:<{w_name}}{r.us:>10.2f}{ratio:>11}{spread:>17}  {note}")
        return "\n".join(out)


def _summary(per_step: list[float]) -> tuple[float, tuple[float, float]]:
    return statistics.median(per_step), (min(per_step), max(per_step))


def time_blocks(run: Callable[[int], object], s: Settings, steps_per_call: int = 1) -> Row:
    """Median over ``s.repeats`` blocks of ``run(s.block)`` (consecutive steps), per step (us).

    ``run(n)`` performs n steps; ``steps_per_call`` divides further (e.g. N envs per call).
    """
    run(s.warmup)
    per: list[float] = []
    for _ in range(s.repeats):
        t0 = time.perf_counter()
        run(s.block)
        per.append((time.perf_counter() - t0) / (s.block * steps_per_call) * 1e6)
    med, spread = _summary(per)
    return Row("", "", med, spread=spread)


def time_calls(run: Callable[[int], float], s: Settings, steps_per_call: int = 1) -> Row:
    """Like :func:`time_blocks` for a ``run(n)`` that returns its own timed seconds (so that
    resets between episodes are excluded)."""
    run(s.warmup)
    per: list[float] = []
    for _ in range(s.repeats):
        sec = run(s.block)
        per.append(sec / (s.block * steps_per_call) * 1e6)
    med, spread = _summary(per)
    return Row("", "", med, spread=spread)


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_lines() -> list[str]:
    """Machine and versions, stated with the table."""
    try:
        load = "load average {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())
    except OSError:
        load = "load average n/a"
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 0
    pkgs = ("numpy", "mujoco", "gymnasium", "numba", "llvmlite", "puma-gym")
    return [
        f"machine: {_cpu_model()}, {cpus} CPUs usable, {platform.system()} "
        f"{platform.release()}, {load} at start",
        f"python {platform.python_version()} ({platform.python_implementation()}); "
        + ", ".join(f"{p} {_version(p)}" for p in pkgs),
    ]
