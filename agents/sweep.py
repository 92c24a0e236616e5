"""``python -m agents.sweep``: train algorithms x seeds x task presets as one command.

Usage::

    python -m agents.sweep --algos sac,ppo --seeds 0-4 --tasks redundant --out runs/sweep
    python -m agents.sweep --algos sac --seeds 0,1 --out runs/sweep --jobs 2 --resume
    python -m agents.sweep --algos sac,ppo --seeds 0-9 --out runs/sweep \\
        --executor ray --ray-address auto

Each run is one call of :func:`agents.train.train` (nothing is re-implemented here), so its
folder ``<out>/<algo>_<task>_s<seed>/`` is exactly what ``python -m agents.train`` writes
(``model.zip``, ``last_model.zip``, ``config.json``, ``evaluations.json``, ``progress.csv``);
its ``config.json`` ``command`` is the ``agents.train`` command line that reproduces that run
alone. Executors:

* ``local`` (default): ``--jobs 1`` trains in this process, one run after the other;
  ``--jobs N`` runs N training processes at once (``spawn`` start method: torch and fork
  do not mix);
* ``ray``: one Ray task per run, each reserving ``--threads`` CPUs, on a local Ray
  instance of ``--jobs`` CPUs or on the cluster at ``--ray-address`` (Ray is imported only
  then: ``pip install 'puma-gym[ray]'``).

Resuming (``--resume``): a run whose folder is complete (:func:`run_complete`: its
``config.json`` and ``evaluations.json`` parse and its models exist, ``config.json`` being
written after the models and ``evaluations.json`` last) is skipped; an incomplete folder is
removed and its run trained again. Without ``--resume`` an ``--out`` that already holds run
folders is refused (exit 2), so two sweeps never mix in one folder. A complete run whose
``config.json`` says another algorithm, task, seed or budget than the plan is refused too.

The sweep's own record is ``<out>/sweep.json`` (the plan, each run's status, wall time and
error) and ``<out>/logs/<run>.log`` (each run's stderr: the periodic evaluation lines).
A failed run does not stop the others; the exit code is then 1. Bad input exits with 2 and
``error: ...`` naming the option.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from agents.residual import TASK_PRESETS
from agents.train import ALGOS, ConfigError, _parse_overrides
from puma_gym.ray_session import init_ray

__all__ = ["RunSpec", "SweepConfig", "plan_runs", "run_complete", "run_sweep", "main"]

SWEEP_FORMAT = "puma-gym-sweep/1"
SWEEP_FILE = "sweep.json"
LOG_DIR = "logs"
# the files agents.train writes before its last one (evaluations.json); config.json and
# evaluations.json are also parsed, so a write cut short counts as incomplete
_RUN_FILES = ("model.zip", "last_model.zip", "config.json", "evaluations.json")
MAX_JSON_BYTES = 64 << 20  # a run's evaluations.json of a long run stays far below


class SweepError(ValueError):
    """Bad sweep input (exit 2)."""


@dataclass(frozen=True)
class RunSpec:
    """One training run of the sweep: the arguments of :func:`agents.train.train`."""

    algo: str
    task: str
    seed: int
    timesteps: int | None
    out: str
    overrides: dict[str, Any] = field(default_factory=dict)
    plant: str | None = None
    threads: int = 1
    eval_freq: int | None = None
    eval_scenarios: int | None = None
    randomise: bool = True

    @property
    def name(self) -> str:
        """The run's folder name (agents.train's default name without the time stamp)."""
        return f"{self.algo}_{self.task}_s{self.seed}"

    def command(self) -> list[str]:
        """The ``agents.train`` command line that trains this run alone."""
        cmd = ["python", "-m", "agents.train", "--algo", self.algo, "--task", self.task]
        cmd += ["--seed", str(self.seed), "--out", self.out, "--threads", str(self.threads)]
        if self.timesteps is not None:
            cmd += ["--timesteps", str(self.timesteps)]
        if self.plant is not None:
            cmd += ["--plant", self.plant]
        if self.eval_freq is not None:
            cmd += ["--eval-freq", str(self.eval_freq)]
        if self.eval_scenarios is not None:
            cmd += ["--eval-scenarios", str(self.eval_scenarios)]
        if not self.randomise:
            cmd.append("--no-randomise")
        for key, value in self.overrides.items():
            cmd += ["--hp", f"{key}={json.dumps(value)}"]  # JSON is YAML: parsed back the same
        return cmd + ["--no-progress"]


@dataclass
class SweepConfig:
    """Where and how to run the sweep (see the module docstring)."""

    out_dir: Path
    executor: str = "local"
    jobs: int = 1
    ray_address: str | None = None
    resume: bool = False

    def __post_init__(self) -> None:
        if self.executor not in ("local", "ray"):
            raise SweepError(f"--executor must be 'local' or 'ray', got {self.executor!r}")
        if isinstance(self.jobs, bool) or not isinstance(self.jobs, int) or self.jobs < 1:
            raise SweepError(f"--jobs must be an integer >= 1, got {self.jobs!r}")
        if self.ray_address is not None and self.executor != "ray":
            raise SweepError("--ray-address needs --executor ray")
        self.out_dir = Path(self.out_dir)


# ----------------------------------------------------------------------------- planning
def parse_list(text: str, option: str, allowed: Sequence[str]) -> list[str]:
    """Comma-separated names, each in ``allowed`` (no duplicates)."""
    items = [s.strip() for s in str(text).split(",") if s.strip()]
    if not items:
        raise SweepError(f"{option} needs at least one of {list(allowed)}")
    bad = [s for s in items if s not in allowed]
    if bad:
        raise SweepError(f"{option}: unknown {bad}; allowed: {list(allowed)}")
    if len(set(items)) != len(items):
        raise SweepError(f"{option} lists a name twice: {text!r}")
    return items


def parse_seeds(text: str) -> list[int]:
    """``"0-4"``, ``"0,3,7"`` or a mix (``"0-2,10"``): distinct seeds >= 0, in order."""
    seeds: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            if sep:
                a, b = int(lo), int(hi)
                if b < a:
                    raise ValueError
                seeds.extend(range(a, b + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise SweepError(
                f"--seeds expects integers >= 0 and ranges like 0-4, separated by commas; "
                f"got {text!r}"
            ) from None
    if any(s < 0 for s in seeds):
        raise SweepError(f"--seeds must be >= 0, got {text!r}")
    if len(set(seeds)) != len(seeds):
        raise SweepError(f"--seeds lists a seed twice: {text!r}")
    if len(seeds) > 1000:
        raise SweepError(f"--seeds gives {len(seeds)} seeds; at most 1000")
    return seeds


def split_overrides(items: Sequence[str] | None) -> dict[str, dict[str, Any]]:
    """``--hp [ALGO:]KEY=VALUE`` items -> {algo: overrides}; no prefix = every algorithm."""
    out: dict[str, dict[str, Any]] = {a: {} for a in ALGOS}
    for item in items or []:
        head, sep, _ = item.partition("=")
        prefix, colon, _key = head.partition(":")
        targets = list(ALGOS)
        if colon:
            if prefix not in ALGOS:
                raise SweepError(f"--hp {item!r}: prefix {prefix!r} must be one of {ALGOS}")
            targets = [prefix]
            item = item[len(prefix) + 1 :]
        try:
            parsed = _parse_overrides([item])
        except ConfigError as exc:
            raise SweepError(str(exc)) from None
        for a in targets:
            out[a].update(parsed)
    return out


def plan_runs(
    algos: Sequence[str],
    tasks: Sequence[str],
    seeds: Sequence[int],
    out_dir: Path,
    *,
    timesteps: int | None = None,
    overrides: dict[str, dict[str, Any]] | None = None,
    **train_kwargs: Any,
) -> list[RunSpec]:
    """Every (algo, task, seed) run, each checked the way agents.train checks it, before
    anything is trained (a bad hyperparameter fails the sweep at once, not after hours)."""
    if timesteps is not None and timesteps < 1:
        raise SweepError(f"--timesteps must be >= 1, got {timesteps}")
    runs = []
    for algo in algos:
        for task in tasks:
            hp_over = dict((overrides or {}).get(algo, {}))
            _check_hyperparams(algo, task, hp_over)
            for seed in seeds:
                name = f"{algo}_{task}_s{seed}"
                runs.append(
                    RunSpec(
                        algo,
                        task,
                        int(seed),
                        timesteps,
                        str(Path(out_dir) / name),
                        hp_over,
                        **train_kwargs,
                    )
                )
    return runs


def _check_hyperparams(algo: str, task: str, overrides: dict[str, Any]) -> None:
    from agents.residual import RewardConfig
    from agents.train import _policy_kwargs, _sb3_kwargs, load_hyperparams

    try:
        hp = load_hyperparams(algo, task)
        hp.update(overrides)
        RewardConfig.from_dict(hp.get("reward"))
        _policy_kwargs(hp.get("policy_kwargs"))
        _sb3_kwargs(algo, hp)
    except (ConfigError, ValueError) as exc:
        raise SweepError(f"--hp / hyperparameters of {algo} on {task}: {exc}") from None


# ---------------------------------------------------------------------------- run state
def _read_json(path: Path) -> Any:
    if path.stat().st_size > MAX_JSON_BYTES:
        raise ValueError(f"{path} is larger than {MAX_JSON_BYTES} bytes")
    return json.loads(path.read_text())


def run_complete(run_dir: str | Path) -> bool:
    """True if ``run_dir`` holds a finished agents.train run (see the module docstring)."""
    d = Path(run_dir)
    if not all((d / f).is_file() for f in _RUN_FILES):
        return False
    try:
        cfg = _read_json(d / "config.json")
        _read_json(d / "evaluations.json")
    except (OSError, ValueError):
        return False
    return isinstance(cfg, dict) and "env_steps" in cfg


def _check_matches(spec: RunSpec) -> None:
    """A complete folder must be the planned run (not one of another sweep)."""
    cfg = _read_json(Path(spec.out) / "config.json")
    want = {"algo": spec.algo.upper(), "task_preset": spec.task, "seed": spec.seed}
    if spec.timesteps is not None:
        want["timesteps"] = spec.timesteps
    got = {k: cfg.get(k) for k in want}
    if got != want:
        raise SweepError(
            f"--resume: {spec.out} is a complete run of {got}, not the planned {want}; "
            "use another --out or remove that folder"
        )


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


# ------------------------------------------------------------------------------ running
def execute_run(spec: RunSpec, sys_path: list[str] | None = None) -> dict[str, Any]:
    """Train one run (in this process, a pool worker or a Ray worker); never raises.

    Returns the run's record for ``sweep.json``. ``sys_path``: the driver's ``sys.path``
    (a Ray worker on this machine then imports the same code as the driver).
    """
    if sys_path:
        for p in reversed(sys_path):
            if p not in sys.path:
                sys.path.insert(0, p)
    from agents.train import train

    out = Path(spec.out)
    log_path = out.parent / LOG_DIR / f"{spec.name}.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"name": spec.name, "status": "ok", "error": None}
    with open(log_path, "w") as log, contextlib.redirect_stderr(log):
        try:
            train(
                spec.algo,
                spec.task,
                spec.timesteps,
                spec.seed,
                plant=spec.plant,
                out=out,
                overrides=dict(spec.overrides),
                progress=False,
                threads=spec.threads,
                eval_freq=spec.eval_freq,
                eval_scenarios=spec.eval_scenarios,
                command=spec.command(),
                randomise=spec.randomise,
            )
        except Exception as exc:  # noqa: BLE001 - recorded; the other runs go on
            traceback.print_exc(file=log)
            rec.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    rec["wall_s"] = round(time.perf_counter() - t0, 1)
    return rec


def _run_pool(todo: list[RunSpec], jobs: int, record: Callable[[dict[str, Any]], None]) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
        futures = {pool.submit(execute_run, s): s for s in todo}
        for fut in as_completed(futures):
            spec = futures[fut]
            try:
                record(fut.result())
            except Exception as exc:  # noqa: BLE001 - a worker that died
                record({"name": spec.name, "status": "failed", "error": f"worker: {exc}"})


def _run_ray(
    todo: list[RunSpec], cfg: SweepConfig, threads: int, record: Callable[[dict[str, Any]], None]
) -> None:
    import ray

    started = init_ray(cfg.ray_address, cfg.jobs * threads)
    remote = ray.remote(num_cpus=threads, max_retries=0)(execute_run)
    refs = {remote.remote(s, list(sys.path)): s for s in todo}
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                spec = refs[ref]
                try:
                    record(ray.get(ref))
                except Exception as exc:  # noqa: BLE001 - a lost worker, a Ray error
                    record({"name": spec.name, "status": "failed", "error": f"ray: {exc}"})
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def run_sweep(runs: list[RunSpec], cfg: SweepConfig, command: list[str] | None = None) -> dict:
    """Train ``runs`` (skipping complete ones with ``cfg.resume``); returns the summary that
    is also written to ``<out>/sweep.json``."""
    out = cfg.out_dir
    existing = [r for r in runs if Path(r.out).exists()]
    if existing and not cfg.resume:
        raise SweepError(
            f"--out {out} already has run folders ({', '.join(Path(r.out).name for r in existing[:3])}"
            f"{', ...' if len(existing) > 3 else ''}); pass --resume to continue that sweep "
            "or choose another --out"
        )
    if cfg.executor == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            raise SweepError(
                "--executor ray needs Ray: pip install 'puma-gym[ray]' (or pip install ray)"
            ) from None
    todo, skipped = [], []
    for r in runs:
        if run_complete(r.out):
            _check_matches(r)
            skipped.append(r)
        else:
            if Path(r.out).exists():
                shutil.rmtree(r.out)  # an interrupted run: train it again from scratch
            todo.append(r)
    out.mkdir(parents=True, exist_ok=True)
    records: dict[str, dict[str, Any]] = {
        r.name: {"name": r.name, "status": "skipped (complete)", "error": None} for r in skipped
    }
    summary: dict[str, Any] = {
        "format": SWEEP_FORMAT,
        "command": command,
        "started_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "executor": cfg.executor,
        "jobs": cfg.jobs,
        "ray_address": cfg.ray_address,
        "resume": cfg.resume,
        "plan": [asdict(r) | {"name": r.name} for r in runs],
        "runs": records,
        "status": "running",
    }
    _atomic_write(out / SWEEP_FILE, json.dumps(summary, indent=2) + "\n")

    def record(rec: dict[str, Any]) -> None:
        records[rec["name"]] = rec
        _atomic_write(out / SWEEP_FILE, json.dumps(summary, indent=2) + "\n")
        wall = f" ({rec['wall_s']} s)" if "wall_s" in rec else ""
        error = f" {rec['error']}" if rec.get("error") else ""
        print(
            f"[sweep] {rec['name']}: {rec['status']}{error}{wall}",
            file=sys.stderr,
            flush=True,
        )

    threads = max((r.threads for r in runs), default=1)
    try:
        if not todo:
            pass
        elif cfg.executor == "ray":
            _run_ray(todo, cfg, threads, record)
        elif cfg.jobs == 1:
            for r in todo:
                record(execute_run(r))
        else:
            _run_pool(todo, cfg.jobs, record)
        summary["status"] = "complete"
    except KeyboardInterrupt:
        summary["status"] = "interrupted"
        raise
    finally:
        summary["finished_utc"] = datetime.now(UTC).isoformat(timespec="seconds")
        _atomic_write(out / SWEEP_FILE, json.dumps(summary, indent=2) + "\n")
    return summary


# ---------------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m agents.sweep",
        description="Train algorithms x seeds x task presets (agents.train runs), locally or on Ray.",
    )
    ap.add_argument("--algos", default="sac", help=f"comma-separated, of {list(ALGOS)}")
    ap.add_argument(
        "--tasks", default="redundant", help=f"comma-separated presets, of {sorted(TASK_PRESETS)}"
    )
    ap.add_argument("--seeds", default="0", help="e.g. 0-4 or 0,3,7 (default 0)")
    ap.add_argument("--out", type=Path, required=True, metavar="DIR", help="the sweep's folder")
    ap.add_argument(
        "--timesteps", type=int, default=None, help="env steps per run (default: the YAML's)"
    )
    ap.add_argument(
        "--hp",
        action="append",
        metavar="[ALGO:]KEY=VALUE",
        help="override a hyperparameter (YAML value) of every algorithm, or of ALGO only",
    )
    ap.add_argument("--plant", choices=("mujoco", "analytic"), default=None)
    ap.add_argument("--eval-freq", type=int, default=None, metavar="N")
    ap.add_argument("--eval-scenarios", type=int, default=None, metavar="N")
    ap.add_argument("--no-randomise", action="store_true")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (and CPUs) per run")
    ap.add_argument("--executor", choices=("local", "ray"), default="local")
    ap.add_argument(
        "--jobs", type=int, default=1, help="runs at once (local), CPUs of a local Ray instance"
    )
    ap.add_argument(
        "--ray-address", default=None, help="an existing Ray cluster ('auto', host:port)"
    )
    ap.add_argument(
        "--resume", action="store_true", help="skip complete runs, redo incomplete ones"
    )
    ap.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command = ["python", "-m", "agents.sweep", *(sys.argv[1:] if argv is None else argv)]
    try:
        if args.threads < 1:
            raise SweepError(f"--threads must be >= 1, got {args.threads}")
        for opt in ("eval_freq", "eval_scenarios"):
            v = getattr(args, opt)
            if v is not None and v < 0:
                raise SweepError(f"--{opt.replace('_', '-')} must be >= 0, got {v}")
        cfg = SweepConfig(args.out, args.executor, args.jobs, args.ray_address, args.resume)
        runs = plan_runs(
            parse_list(args.algos, "--algos", ALGOS),
            parse_list(args.tasks, "--tasks", tuple(TASK_PRESETS)),
            parse_seeds(args.seeds),
            args.out,
            timesteps=args.timesteps,
            overrides=split_overrides(args.hp),
            plant=args.plant,
            threads=args.threads,
            eval_freq=args.eval_freq,
            eval_scenarios=args.eval_scenarios,
            randomise=not args.no_randomise,
        )
        if args.dry_run:
            for r in runs:
                state = "complete" if run_complete(r.out) else "to run"
                print(f"{r.name}: {state}: {' '.join(r.command())}")
            return 0
        summary = run_sweep(runs, cfg, command)
    except SweepError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    recs = summary["runs"].values()
    failed = [r["name"] for r in recs if r["status"] == "failed"]
    print(
        f"sweep {args.out}: {len(runs)} runs, "
        f"{sum(r['status'] == 'ok' for r in recs)} trained, "
        f"{sum(r['status'].startswith('skipped') for r in recs)} skipped (complete), "
        f"{len(failed)} failed{': ' + ', '.join(failed) if failed else ''}; "
        f"record: {args.out / SWEEP_FILE}"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
