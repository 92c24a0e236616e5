"""Timing primitives, the result table and the machine description of ``make bench``."""

from __future__ import annotations

import os
import platform
import statistics
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field

from puma_gym import provenance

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
    dropped: int = 0  # mini-blocks dropped as OS preemptions


@dataclass
class Table:
    rows: list[Row] = field(default_factory=list)
    base_us: float | None = None
    base_name: str = ""
    probes: list[float] = field(default_factory=list)
    probe: Callable[[], None] | None = None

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
        if self.probe is not None:
            self.probe()  # a bare mj_step sample between rows (the ratio denominator)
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
            if r.dropped:
                note += f" [{r.dropped} preempted mini-blocks dropped]"
            if r.rate is not None:
                note = f"{r.rate:,.0f} inner steps/s. " + note
            out.append(f"{r.name:<{w_name}}{r.us:>10.2f}{ratio:>11}{spread:>17}  {note}")
        return "\n".join(out)


MINI = 10
"""Steps per timed mini-block. A repeat of ``block`` steps is timed as mini-blocks of 10
steps; a mini-block that took more than OUTLIER times the repeat's median mini-block *and*
more than PREEMPT seconds longer than it was interrupted by the OS scheduler (a time slice
on a loaded machine is ~4 ms, far more than 10 genuinely expensive steps) and is dropped
(the count is reported). Every other step is kept, so steps that are genuinely more
expensive (avoidance active, IK branch fallback) stay in the mean."""
OUTLIER = 3.0
PREEMPT = 1.0e-3


def _repeat(run: Callable[[int], float | None], n: int) -> tuple[float, int]:
    """Per-step seconds over n steps (mini-blocks, preemptions dropped), and the drop count."""
    times: list[float] = []
    for _ in range(max(1, n // MINI)):
        t0 = time.perf_counter()
        spent = run(MINI)
        dt = time.perf_counter() - t0 if spent is None else spent
        times.append(dt)
    med = statistics.median(times)
    kept = [x for x in times if x <= OUTLIER * med or x - med <= PREEMPT]
    return sum(kept) / (len(kept) * MINI), len(times) - len(kept)


def _row(run: Callable[[int], float | None], s: Settings, steps_per_call: int) -> Row:
    run(s.warmup)
    per: list[float] = []
    dropped = 0
    for _ in range(s.repeats):
        sec, d = _repeat(run, s.block)
        per.append(sec / steps_per_call * 1e6)
        dropped += d
    row = Row("", "", statistics.median(per), spread=(min(per), max(per)))
    row.dropped = dropped
    return row


def time_blocks(run: Callable[[int], object], s: Settings, steps_per_call: int = 1) -> Row:
    """Median over ``s.repeats`` repeats of ``s.block`` consecutive steps, per step (us).

    ``run(n)`` performs n steps; ``steps_per_call`` divides further (e.g. N envs per call).
    """
    return _row(lambda n: (run(n), None)[1], s, steps_per_call)


def time_calls(run: Callable[[int], float], s: Settings, steps_per_call: int = 1) -> Row:
    """Like :func:`time_blocks` for a ``run(n)`` that returns its own timed seconds (so that
    resets between episodes are excluded)."""
    return _row(run, s, steps_per_call)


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
    pkgs = provenance.versions(("numpy", "mujoco", "gymnasium", "numba", "llvmlite", "puma-gym"))
    git = provenance.git_state()
    dirty = {True: " (dirty tree)", False: "", None: ""}[git["dirty"]]
    return [
        f"machine: {_cpu_model()}, {cpus} CPUs usable, {platform.system()} "
        f"{platform.release()}, {load} at start",
        f"python {platform.python_version()} ({platform.python_implementation()}); "
        + ", ".join(f"{p} {v or 'not installed'}" for p, v in pkgs.items()),
        f"git commit {git['commit'] or 'unknown'}{dirty}",
    ]
