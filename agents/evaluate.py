"""``python -m agents.evaluate MODEL``: the residual agents' evaluation set and acceptance.

Usage::

    python -m agents.evaluate runs/sac_redundant_s0_* --references
    python -m agents.evaluate runs/sac_redundant_s*/ --acceptance --json results.json

``MODEL`` is a checkpoint folder (``model.zip`` + ``config.json``) or its ``model.zip``; it is
loaded with :func:`agents.loading.load_agent` (no unpickling).

Scenario set (``--scenarios agents``, the only one here): :func:`eval_scenarios`, the
residual agents' evaluation set: ``--n-scenarios`` obstacle offsets and payloads drawn once
from the training ranges (``agents.residual.TRAIN_RANDOMISATION``) with :data:`EVAL_SEED`,
no model mismatch. Training never sees these exact scenarios (its draws come from the
training seed). The leaderboard's metrics table of an agent on the leaderboard's scenarios
is the leaderboard's: ``python -m leaderboard.evaluate MODEL`` (``agents`` does not import
``leaderboard``; docs/DESIGN.md, "Layers").

``--references`` adds the same base controller with zero self-motion (``zero_self_motion``)
and with the thesis's repulsive velocity (``repulsive_velocity``, method 3), in the same
self-motion env. ``--acceptance`` runs every MODEL (one per training seed) and both
references on the ``agents`` set and prints the acceptance statistics
(:func:`acceptance_stats`). Every episode runs through :func:`puma_gym.rollout.run_episode`
(:func:`episode_row`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agents.residual import TASK_PRESETS, TRAIN_RANDOMISATION, agent_env_kwargs, joint_range_excess
from puma_gym.robot import params
from puma_gym.rollout import run_episode
from puma_gym.stats import stratified_bootstrap

__all__ = [
    "EvalScenario",
    "EVAL_SEED",
    "VALIDATION_SEED",
    "REFERENCES",
    "eval_scenarios",
    "episode_row",
    "evaluate_policy",
    "reference_rows",
    "evaluate_policy_batched",
    "derived_metrics",
    "json_default",
    "print_table",
    "trajectory_hash",
    "acceptance_stats",
    "ZeroPolicy",
    "main",
]

EVAL_SEED = 20260
"""Seed of the evaluation scenario draw (:func:`eval_scenarios`)."""
VALIDATION_SEED = 7
"""Seed of the scenarios of the periodic evaluation during training (disjoint draw)."""

REFERENCES: dict[str, dict[str, Any]] = {
    "zero_self_motion": {"avoidance": "none"},
    "repulsive_velocity": {"avoidance": "repulsive_velocity"},
}
"""Reference rows: the agent's base controller, zero action, with these env kwargs."""

SUMMARY_KEYS = (
    "min_clearance_m",
    "max_pos_err_mm",
    "max_tau_ratio",
    "saturation_count",
    "joint_range_excess_rad",
)


@dataclass(frozen=True)
class EvalScenario:
    """One evaluation condition: obstacle centre (m, base frame) and payload (N)."""

    name: str
    obstacle_centre: tuple[float, float, float]
    payload: float

    def options(self) -> dict[str, Any]:
        return {"obstacle_centre": list(self.obstacle_centre), "payload": self.payload}


def eval_scenarios(n: int = 20, seed: int = EVAL_SEED) -> list[EvalScenario]:
    """``n`` scenarios drawn from the training ranges with ``seed`` (no model mismatch)."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    rng = np.random.default_rng(seed)
    half = np.asarray(TRAIN_RANDOMISATION["obstacle_offset_range"], dtype=np.float64)
    lo, hi = TRAIN_RANDOMISATION["payload_range"]
    centre0 = np.asarray(params.OBSTACLE_CENTRE, dtype=np.float64)
    out = []
    for k in range(n):
        c = centre0 + rng.uniform(-half, half)
        w = float(round(rng.uniform(lo, hi)))
        out.append(
            EvalScenario(f"s{seed}-{k:02d}", tuple(float(round(v, 4)) for v in c), w)  # type: ignore[arg-type]
        )
    return out


class ZeroPolicy:
    """Zero self-motion (the base controller alone)."""

    action_mode = "self_motion"

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        return np.zeros(np.shape(obs)[:-1] + (6,), dtype=np.float32), state


def derived_metrics(summary: dict[str, float]) -> dict[str, Any]:
    """``summary`` plus ``max_pos_err_mm`` (max over x, y, z) and ``max_tau_ratio`` (max over
    joints of tau_max / limit)."""
    out: dict[str, Any] = dict(summary)
    out["max_pos_err_mm"] = float(max(summary[f"max_e_{a}_mm"] for a in "xyz"))
    out["max_tau_ratio"] = float(max(summary[f"max_tau_{j}_ratio"] for j in range(1, 7)))
    return out


def episode_row(
    env: Any,
    policy: Any,
    *,
    seed: int = 0,
    options: Mapping[str, Any] | None = None,
    deterministic: bool = True,
) -> dict[str, Any]:
    """One full episode of ``policy`` on ``env`` (:func:`puma_gym.rollout.run_episode`): the
    ``EpisodeRecorder`` summary plus ``max_pos_err_mm``, ``max_tau_ratio``, ``env_steps``,
    ``inner_steps``, ``joint_range_excess_rad``, ``return`` and ``wall_s``."""
    excess = [0.0]

    def track_excess(info: dict[str, Any]) -> None:
        excess[0] = max(excess[0], joint_range_excess(info["q"]))

    ep = run_episode(
        env, policy, seed, options=options, deterministic=deterministic, on_step=track_excess
    )
    out = derived_metrics(ep.recorder.summary())
    out["env_steps"] = float(ep.env_steps)
    out["inner_steps"] = float(ep.inner_steps)
    out["joint_range_excess_rad"] = excess[0]
    out["return"] = ep.episode_return
    out["wall_s"] = ep.wall_s
    return out


def trajectory_hash() -> str:
    """SHA-256 (16 hex digits) of the thesis trajectory file the env uses."""
    import hashlib
    from importlib import resources

    from puma_gym.task.trajectory import THESIS_TRAJECTORY_FILE

    data = resources.files("puma_gym.data").joinpath(THESIS_TRAJECTORY_FILE).read_bytes()
    return hashlib.sha256(data).hexdigest()[:16]


def _make_env(env_id: str, env_kwargs: Mapping[str, Any]) -> Any:
    import gymnasium as gym

    import puma_gym  # noqa: F401 - registers the ids

    return gym.make(env_id, **dict(env_kwargs))


def evaluate_policy(
    policy: Any,
    env_id: str,
    env_kwargs: Mapping[str, Any],
    scenarios: Sequence[EvalScenario],
    *,
    plant: str = "mujoco",
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    reward: Any = None,
) -> list[dict[str, Any]]:
    """Rows (one per scenario) of ``policy`` in ``gym.make(env_id, plant=plant, **env_kwargs)``;
    with ``reward`` (a ``RewardConfig`` or dict) the row's ``return`` is the training-reward
    return (else the env's own reward)."""
    env = _make_env(env_id, {**dict(env_kwargs), "plant": plant})
    if reward is not None:
        from agents.residual import ResidualReward

        env = ResidualReward(env, reward)
    check = getattr(policy, "check_env", None)
    if callable(check):
        check(env)
    rows = []
    try:
        for sc in scenarios:
            row = episode_row(env, policy, seed=seed, options=sc.options())
            row.update(
                scenario=sc.name,
                payload_N=sc.payload,
                obstacle_x_m=sc.obstacle_centre[0],
                obstacle_y_m=sc.obstacle_centre[1],
                obstacle_z_m=sc.obstacle_centre[2],
                plant=plant,
            )
            rows.append(row)
            if progress is not None:
                progress(sc.name)
    finally:
        env.close()
    return rows


def evaluate_policy_batched(
    policy: Any,
    env_kwargs: Mapping[str, Any],
    scenarios: Sequence[EvalScenario],
    *,
    seed: int = 0,
    reward: Any = None,
) -> list[dict[str, Any]]:
    """As :func:`evaluate_policy` on the analytic plant, all scenarios at once in the batched
    env (:class:`puma_gym.envs.batched.BatchedPuma560AvoidEnv`, same semantics to rounding).
    Supported: the configurations the batched env supports (avoidance "none").
    ``reward`` (a ``RewardConfig`` or dict): also return each episode's training-reward
    return (``return``)."""
    from agents.residual import joint_range_excess_rows
    from puma_gym.envs.batched import BatchedPuma560AvoidEnv
    from puma_gym.metrics import BatchEpisodeRecorder

    kw = {k: v for k, v in dict(env_kwargs).items() if k != "plant"}
    n = len(scenarios)
    env = BatchedPuma560AvoidEnv(n, plant="analytic", **kw)
    task = kw.get("task", "thesis")
    recs = BatchEpisodeRecorder(n, task=task)  # one add per step for all envs
    t0 = time.perf_counter()
    obs, _ = env.reset(seed=seed)
    reset_infos = []
    for i, sc in enumerate(scenarios):
        mask = np.zeros(n, dtype=bool)
        mask[i] = True
        obs_i, info = env.reset(options={**sc.options(), "reset_mask": mask})
        obs[i] = obs_i[i]
        reset_infos.append(info)
    recs.add_per_env(reset_infos)  # env i's t = 0 sample: row i of its own reset
    scorer = None
    if reward is not None:
        from agents.residual import ResidualReward, RewardConfig

        scorer = ResidualReward.__new__(ResidualReward)
        scorer.config = (
            reward if isinstance(reward, RewardConfig) else RewardConfig.from_dict(reward)
        )
        a_prev = np.zeros((n, 6))
    returns = np.zeros(n)
    running = np.ones(n, dtype=bool)
    excess = np.zeros(n)
    steps = np.zeros(n)
    inner = np.zeros(n)
    while running.any():
        actions, _ = policy.predict(obs, deterministic=True)
        actions = np.broadcast_to(np.asarray(actions, dtype=np.float64), (n, 6))
        obs, _, term, trunc, info = env.step(actions)
        if scorer is not None:
            for i in np.flatnonzero(running).tolist():
                scorer._a_prev = a_prev[i]
                a_i = np.clip(actions[i], -1.0, 1.0)
                returns[i] += sum(scorer.terms(a_i, _row(info, i)).values())
                a_prev[i] = a_i
        recs.add(info, active=running)
        # fmax: Python's max(a, NaN) kept a, as the per-env loop did
        ex = joint_range_excess_rows(np.asarray(info["q"], dtype=np.float64))
        excess[running] = np.fmax(excess[running], ex[running])
        steps[running] += 1
        inner[running] += np.asarray(info["inner_steps"], dtype=np.float64)[running]
        running &= ~(term | trunc)
    env.close()
    wall = time.perf_counter() - t0
    rows = []
    for i, sc in enumerate(scenarios):
        row = derived_metrics(recs.summary(i))
        row.update(
            env_steps=float(steps[i]),
            joint_range_excess_rad=float(excess[i]),
            **({"return": float(returns[i])} if scorer is not None else {}),
            inner_steps=float(inner[i]),
            wall_s=wall / n,
            scenario=sc.name,
            payload_N=sc.payload,
            obstacle_x_m=sc.obstacle_centre[0],
            obstacle_y_m=sc.obstacle_centre[1],
            obstacle_z_m=sc.obstacle_centre[2],
            plant="analytic",
        )
        rows.append(row)
    return rows


def _row(info: Mapping[str, Any], i: int) -> dict[str, Any]:
    """Env ``i``'s info dict from a batched info (arrays over envs)."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        if k.startswith("_") or isinstance(v, dict):
            continue
        out[k] = v[i]
    return out


def reference_rows(
    task: str,
    scenarios: Sequence[EvalScenario],
    *,
    plant: str = "mujoco",
    env_kwargs: Mapping[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
    batched: bool | None = None,
) -> dict[str, list[dict[str, Any]]]:
    """Rows of each :data:`REFERENCES` entry on ``scenarios`` (zero action, same stack).

    ``batched`` (default: on the analytic plant): the configurations the batched env
    supports run there, the others in the single env."""
    preset = TASK_PRESETS[task]
    base = dict(env_kwargs) if env_kwargs is not None else agent_env_kwargs(task)
    base["task"] = preset.task
    use_batched = (plant == "analytic") if batched is None else bool(batched)
    out = {}
    for name, kw in REFERENCES.items():
        full = {**base, **kw}
        if use_batched and _batched_supported(full):
            out[name] = evaluate_policy_batched(ZeroPolicy(), full, scenarios)
        else:
            out[name] = evaluate_policy(
                ZeroPolicy(), preset.env_id, full, scenarios, plant=plant, progress=progress
            )
    return out


def _batched_supported(env_kwargs: Mapping[str, Any]) -> bool:
    """Whether the batched env runs this self-motion configuration (see its docstring)."""
    return (
        env_kwargs.get("avoidance", "none") == "none"
        and env_kwargs.get("base_controller", "smc_mdi1") == "smc_mdi1"
        and env_kwargs.get("reference_mode", "clik") == "clik"
        and env_kwargs.get("task") in ("thesis", "position")
    )


def evaluate_agent(
    agent: Any,
    scenarios: Sequence[EvalScenario],
    *,
    plant: str = "mujoco",
    task: str | None = None,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Rows of a loaded agent on ``scenarios`` (task preset ``task``, default its own);
    on the analytic plant in the batched env when it supports the configuration."""
    preset = TASK_PRESETS[task or _preset_of(agent)]
    kw = dict(agent.env_kwargs)
    kw["task"] = preset.task
    env = _make_env(preset.env_id, {**kw, "plant": plant})
    try:
        agent.check_env(env)
    finally:
        env.close()
    if plant == "analytic" and _batched_supported(kw):
        rows = evaluate_policy_batched(agent, kw, scenarios, seed=seed)
    else:
        rows = evaluate_policy(
            agent, preset.env_id, kw, scenarios, plant=plant, seed=seed, progress=progress
        )
    for r in rows:
        r["agent"] = agent.path.parent.name
    return rows


def print_table(rows: list[dict[str, Any]], columns: Sequence[str], file: Any = None) -> None:
    file = file or sys.stdout
    header = ["agent", "scenario", *columns]
    cells = [
        [str(r.get("agent", "")), str(r.get("scenario", ""))] + [_fmt(r.get(c)) for c in columns]
        for r in rows
    ]
    widths = [
        max(len(h), *(len(row[i]) for row in cells)) if cells else len(h)
        for i, h in enumerate(header)
    ]
    print(
        "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |", file=file
    )
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|", file=file)
    for row in cells:
        print(
            "| " + " | ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)) + " |",
            file=file,
        )


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float | np.floating):
        if math.isnan(v):
            return "-"
        a = abs(float(v))
        if a != 0 and (a < 1e-3 or a >= 1e4):
            return f"{float(v):.3e}"
        return f"{float(v):.4f}"
    return str(v)


# ------------------------------------------------------------------------- statistics
def _bootstrap_mean_ci(
    matrix: np.ndarray, reps: int = 2000, seed: int = 0
) -> tuple[float, float, float, str]:
    """Mean of ``matrix`` (runs x scenarios) and its 95 % CI: rliable's stratified bootstrap
    (:func:`puma_gym.stats.stratified_bootstrap`: runs resampled within each scenario, and
    scenarios resampled). Returns (point, lo, hi, method)."""
    x = np.asarray(matrix, dtype=np.float64)
    point = float(np.mean(x))
    _, ci = stratified_bootstrap(x, lambda m: np.array([np.mean(m)]), reps=reps, seed=seed)
    lo, hi = (float(v) for v in np.asarray(ci).ravel()[:2])
    return point, lo, hi, "rliable stratified bootstrap"


def _matrix(rows_by_run: Sequence[Sequence[Mapping[str, Any]]], key: str) -> np.ndarray:
    return np.array([[float(r[key]) for r in run] for run in rows_by_run])


def acceptance_stats(
    agent_runs: Sequence[Sequence[Mapping[str, Any]]],
    references: Mapping[str, Sequence[Mapping[str, Any]]],
    *,
    tracking_tolerance: float = 0.10,
    reps: int = 2000,
) -> dict[str, Any]:
    """Acceptance statistics of the agents (one row list per training seed, same scenarios
    in the same order) against the references (deterministic: one row list each).

    For each metric (min clearance m, max position error mm, max torque ratio, saturated
    joint-steps): mean and 95 % CI of the agent (runs x scenarios) and of each reference
    (over scenarios), and the paired effect ``agent - reference`` per (run, scenario) with
    its CI; ``significant`` when the CI excludes 0. Tracking criterion: the agent's
    maximum position error over all scenarios and seeds is at most (1 + tolerance) times
    the base controller's (``zero_self_motion``) over the same scenarios, and per scenario.
    """
    out: dict[str, Any] = {
        "n_runs": len(agent_runs),
        "n_scenarios": len(agent_runs[0]) if agent_runs else 0,
    }
    method = None
    for key in SUMMARY_KEYS:
        a = _matrix(agent_runs, key)
        entry: dict[str, Any] = {}
        pt, lo, hi, method = _bootstrap_mean_ci(a, reps)
        entry["agent"] = {
            "mean": pt,
            "lo": lo,
            "hi": hi,
            "min": float(a.min()),
            "max": float(a.max()),
        }
        for name, rows in references.items():
            r = _matrix([rows], key)
            rpt, rlo, rhi, _ = _bootstrap_mean_ci(r, reps)
            d = a - r  # broadcast over runs: paired by scenario
            dpt, dlo, dhi, _ = _bootstrap_mean_ci(d, reps)
            entry[name] = {
                "mean": rpt,
                "lo": rlo,
                "hi": rhi,
                "min": float(r.min()),
                "max": float(r.max()),
            }
            entry[f"effect_vs_{name}"] = {
                "mean": dpt,
                "lo": dlo,
                "hi": dhi,
                "significant": bool(dlo > 0 or dhi < 0),
                "per_run_mean": [float(v) for v in d.mean(axis=1)],
            }
        out[key] = entry
    out["bootstrap"] = method
    if "zero_self_motion" in references:
        base = _matrix([references["zero_self_motion"]], "max_pos_err_mm")[0]
        a = _matrix(agent_runs, "max_pos_err_mm")
        ratio = a / np.maximum(base, 1e-12)
        out["tracking"] = {
            "base_max_mm": float(base.max()),
            "agent_max_mm": float(a.max()),
            "overall_ratio": float(a.max() / max(base.max(), 1e-12)),
            "overall_ok": bool(a.max() <= (1.0 + tracking_tolerance) * base.max()),
            "per_scenario_ratio_max": float(ratio.max()),
            "per_scenario_ratio_median": float(np.median(ratio)),
            "cells_within_tolerance": float(np.mean(ratio <= 1.0 + tracking_tolerance)),
            "tolerance": tracking_tolerance,
        }
    sat = _matrix(agent_runs, "saturation_count")
    out["torque"] = {
        "agent_max_ratio": float(_matrix(agent_runs, "max_tau_ratio").max()),
        "agent_cells_saturated": float(np.mean(sat > 0)),
    }
    return out


def format_acceptance(stats: Mapping[str, Any]) -> str:
    lines = [
        f"acceptance: {stats['n_runs']} training seeds x {stats['n_scenarios']} scenarios; "
        f"95% CIs by {stats.get('bootstrap')}",
        "",
        "| metric | agent | zero_self_motion | repulsive_velocity | agent - zero | agent - repulsive |",
        "|---|---|---|---|---|---|",
    ]
    for key in SUMMARY_KEYS:
        e = stats[key]

        def ci(d: Mapping[str, Any]) -> str:
            return f"{d['mean']:.4g} [{d['lo']:.4g}, {d['hi']:.4g}]"

        cols = [ci(e["agent"])]
        for name in REFERENCES:
            cols.append(ci(e[name]) if name in e else "-")
        for name in REFERENCES:
            k = f"effect_vs_{name}"
            cols.append(ci(e[k]) + (" *" if e[k]["significant"] else "") if k in e else "-")
        lines.append(f"| {key} | " + " | ".join(cols) + " |")
    if "tracking" in stats:
        t = stats["tracking"]
        lines.append("")
        lines.append(
            f"tracking: agent max {t['agent_max_mm']:.4g} mm vs base {t['base_max_mm']:.4g} mm "
            f"(ratio {t['overall_ratio']:.3g}; within +{t['tolerance']:.0%}: {t['overall_ok']}); per "
            f"scenario ratio median {t['per_scenario_ratio_median']:.3g}, max {t['per_scenario_ratio_max']:.3g}, "
            f"{t['cells_within_tolerance']:.0%} of cells within"
        )
    tq = stats["torque"]
    lines.append(
        f"torque: agent max ratio to the limit {tq['agent_max_ratio']:.4f}; cells with a saturated "
        f"joint {tq['agent_cells_saturated']:.0%}"
    )
    lines.append("(* = 95% CI excludes 0)")
    return "\n".join(lines)


# -------------------------------------------------------------------------------- CLI
def _progress_printer(enabled: bool, total: int, label: str) -> Callable[[str], None] | None:
    if not enabled:
        return None
    state = {"n": 0}

    def tick(name: str) -> None:
        state["n"] += 1
        print(f"  [{label}] {state['n']}/{total} {name}", file=sys.stderr, flush=True)

    return tick


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m agents.evaluate",
        description="Evaluate residual self-motion agents: the agents' evaluation set with "
        "references, or the multi-seed acceptance statistics (the leaderboard's metrics table "
        "of an agent: python -m leaderboard.evaluate MODEL).",
    )
    ap.add_argument("models", nargs="+", metavar="MODEL", help="checkpoint folder or its model.zip")
    ap.add_argument(
        "--scenarios",
        choices=("agents",),
        default="agents",
        help="the agents' evaluation set (the leaderboard's scenarios: python -m "
        "leaderboard.evaluate MODEL)",
    )
    ap.add_argument(
        "--n-scenarios", type=int, default=20, metavar="N", help="size of the agents set"
    )
    ap.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    ap.add_argument(
        "--task",
        choices=tuple(TASK_PRESETS),
        default=None,
        help="evaluate on this task preset instead of the agent's own (same observation size only)",
    )
    ap.add_argument(
        "--references", action="store_true", help="add zero self-motion and repulsive velocity rows"
    )
    ap.add_argument(
        "--acceptance", action="store_true", help="multi-seed acceptance statistics (agents set)"
    )
    ap.add_argument("--seed", type=int, default=0, help="reset seed of every episode")
    ap.add_argument(
        "--json", type=Path, default=None, metavar="FILE", help="write rows and stats as JSON"
    )
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    """The CLI. Every refused input (a model file, its config, an env kwarg or space it asks
    for, an unwritable ``--json``) ends with ``error: ...`` on stderr and exit status 2,
    never a traceback."""
    args = build_parser().parse_args(argv)
    from gymnasium import error as gym_error

    try:
        return _run(args, argv)
    except (ValueError, gym_error.Error, OSError) as exc:  # CheckpointError is a ValueError
        print(f"error: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace, argv: list[str] | None) -> int:
    from agents.loading import load_agent

    agents = [load_agent(m) for m in args.models]  # refusals come before torch is imported
    torch_threads()
    out: dict[str, Any] = {
        "models": [str(a.path) for a in agents],
        "plant": args.plant,
        "trajectory_sha256": trajectory_hash(),
        "command": ["python", "-m", "agents.evaluate", *(sys.argv[1:] if argv is None else argv)],
    }
    progress = not args.no_progress
    n = args.n_scenarios
    scenarios = eval_scenarios(n)
    runs = []
    for agent in agents:
        runs.append(
            evaluate_agent(
                agent,
                scenarios,
                plant=args.plant,
                task=args.task,
                seed=args.seed,
                progress=_progress_printer(progress, n, agent.path.parent.name),
            )
        )
    refs: dict[str, list[dict[str, Any]]] = {}
    if args.references or args.acceptance:
        preset_name = args.task or _preset_of(agents[0])
        refs = reference_rows(
            preset_name,
            scenarios,
            plant=args.plant,
            env_kwargs=dict(agents[0].env_kwargs),
            progress=_progress_printer(progress, n, "references"),
        )
        for name, rows in refs.items():
            for r in rows:
                r["agent"] = name
    cols = [
        "min_clearance_m",
        "min_D2_m",
        "min_D3_m",
        "max_pos_err_mm",
        "max_tau_ratio",
        "saturation_count",
        "collided",
    ]
    all_rows = [r for run in runs for r in run] + [r for rows in refs.values() for r in rows]
    print_table(all_rows, cols)
    out["runs"] = runs
    out["references"] = refs
    if args.acceptance:
        stats = acceptance_stats(runs, refs)
        print()
        print(format_acceptance(stats))
        out["acceptance"] = stats
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1, default=json_default))
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


def _preset_of(agent: Any) -> str:
    preset = agent.config.get("task_preset")
    if preset in TASK_PRESETS:
        return str(preset)
    for name, p in TASK_PRESETS.items():
        if p.task == agent.task:
            return name
    return "redundant"


def json_default(v: Any) -> Any:
    """JSON encoding of numpy scalars and arrays (else their str)."""
    if isinstance(v, np.integer | np.floating):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


def torch_threads(n: int = 1) -> None:
    """One torch thread (the machine is shared; inference of a small MLP needs no more)."""
    import torch

    torch.set_num_threads(n)


if __name__ == "__main__":
    raise SystemExit(main())
