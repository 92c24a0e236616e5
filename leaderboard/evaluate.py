"""One leaderboard cell: one agent, one scenario, one seed, one episode through ``env.step``.

Also ``python -m leaderboard.evaluate MODEL [MODEL ...]``: the leaderboard's metrics table of
trained agents (checkpoint folders) on the leaderboard's scenarios of their task, each env
built exactly as a cell builds it (``Cell.env_kwargs()``: the agent's interface kwargs, then
the scenario's), with the leaderboard's metric columns (``METRIC_COLUMNS``) and cell score
(``leaderboard.aggregate.row_scores``); ``--references`` adds the agent's base controller with
zero self-motion and with the repulsive velocity.

Every agent (thesis baseline, learned residual, trivial reference, user object) runs through
the same loop, :func:`puma_gym.rollout.run_episode`: ``obs, info = env.reset(seed)``;
``action = policy.predict(obs)``; ``env.step(action)``; the metrics are computed from
``info`` only (:class:`puma_gym.metrics.EpisodeRecorder`).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym

import puma_gym  # noqa: F401  (registers the env ids)
from agents.evaluate import (
    REFERENCES,
    ZeroPolicy,
    derived_metrics,
    json_default,
    print_table,
    torch_threads,
    trajectory_hash,
)
from agents.residual import TASK_PRESETS
from leaderboard.aggregate import row_scores
from leaderboard.cells import METRIC_COLUMNS, OWN_HORIZON, AgentSpec, Cell, CellResult
from leaderboard.scenarios import load_scenarios
from puma_gym.rollout import run_episode

__all__ = ["run_cell", "agent_rows", "main", "QUICK_DURATION_S"]

QUICK_DURATION_S = 0.5
"""Length (s) of a ``--quick`` smoke episode (the first half-second of the trajectory)."""


def run_cell(cell: Cell) -> CellResult:
    """Evaluate ``cell`` (see :mod:`leaderboard.cells` for the contract)."""
    from leaderboard.registry import load_policy

    kwargs = cell.make_kwargs()
    env = gym.make(cell.env_id, max_episode_steps=OWN_HORIZON, **kwargs)
    try:
        spec = cell.agent
        if spec.kind == "baseline":
            base: Any = env.unwrapped  # Puma560AvoidEnv
            policy = load_policy(
                spec,
                seed=cell.seed,
                task=base.task,
                tool_length=base.tool_length,
                trajectory=base.trajectory,
                control_dt=base.control_dt * base.action_repeat,
            )
        else:
            from leaderboard.adapter import adapt_policy

            policy = load_policy(spec, seed=cell.seed)
            # a learned agent without the obstacle velocity on a moving-obstacle cell
            task = str(cell.scenario.task)
            policy = adapt_policy(policy, cell.observation_adapter, task)
            if hasattr(policy, "check_env"):  # a learned agent: trained for this env's spaces?
                policy.check_env(env)
        # the baselines' stacks and the self-motion env's stack run on their default,
        # compiled backend (ControlStack(backend="compiled")); a moving obstacle's path is
        # the reset option obstacle_path (Cell.reset_options)
        episode = run_episode(
            env,
            policy,
            cell.seed,
            options=cell.reset_options(),
            max_time=QUICK_DURATION_S if cell.quick else None,
        )
        row: dict[str, Any] = episode.recorder.summary()
        row["episode_wall_s"] = episode.wall_s
        row["env_steps"] = episode.env_steps
        return CellResult(row=row, traces=episode.recorder.traces(), error=None)
    finally:
        env.close()


# ------------------------------------------------------------------ a trained agent's table
def agent_spec(agent: Any) -> AgentSpec:
    """The leaderboard's AgentSpec of a loaded checkpoint (``agents.loading.load_agent``)."""
    kw = dict(agent.env_kwargs)
    for key in ("action_mode", "base_controller", "avoidance", "task"):
        kw.pop(key, None)
    return AgentSpec(
        name=f"user:{agent.path.parent.name}",
        kind="sb3",
        controller=agent.base_controller,
        avoidance=agent.avoidance,
        path=str(agent.path),
        action_mode=agent.action_mode,
        task=agent.task,
        algo=agent.algo,
        env_id=agent.env_id or TASK_PRESETS["redundant"].env_id,
        env_kwargs=kw,
    )


def agent_rows(
    agent: Any,
    *,
    plant: str = "mujoco",
    seed: int = 0,
    task: str | None = None,
    reference: str | None = None,
) -> list[dict[str, Any]]:
    """The agent on the leaderboard's scenarios of its task (``task`` overrides it, for an
    agent evaluated on another variant of the same observation size), one row per scenario:
    each env built as the leaderboard's cell builds it and run by the one episode loop
    (:func:`puma_gym.rollout.run_episode`), the agent loaded safely. ``reference`` (an
    ``agents.evaluate.REFERENCES`` name): the agent's base controller and interface with zero
    action and that avoidance instead of the agent."""
    spec = agent_spec(agent)
    if task is not None:
        spec = replace(spec, task=task)
    policy: Any = agent
    if reference is not None:
        spec = replace(spec, name=reference, kind="trivial", **REFERENCES[reference])
        policy = ZeroPolicy()
    rows = []
    for sc in load_scenarios().scenarios:
        sc = replace(sc, plant=plant)
        if not spec.accepts(sc):
            continue
        cell = Cell(spec, sc, seed)
        env = gym.make(cell.env_id, max_episode_steps=OWN_HORIZON, **cell.make_kwargs())
        try:
            agent.check_env(env)
            row = derived_metrics(run_episode(env, policy, seed).recorder.summary())
        finally:
            env.close()
        row.update(cell.identity())
        row["status"] = "ok"
        rows.append(row)
    return rows


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m leaderboard.evaluate",
        description="The leaderboard's metrics table of trained agents on the leaderboard's "
        "scenarios of their task.",
    )
    ap.add_argument("models", nargs="+", metavar="MODEL", help="checkpoint folder or its model.zip")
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
    ap.add_argument("--seed", type=int, default=0, help="reset seed of every episode")
    ap.add_argument(
        "--json", type=Path, default=None, metavar="FILE", help="write the rows as JSON"
    )
    return ap


def main(argv: list[str] | None = None) -> int:
    import pandas as pd

    from agents.loading import CheckpointError, load_agent

    args = build_parser().parse_args(argv)
    try:
        torch_threads()
        agents = [load_agent(m) for m in args.models]
    except CheckpointError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out: dict[str, Any] = {
        "models": [str(a.path) for a in agents],
        "plant": args.plant,
        "trajectory_sha256": trajectory_hash(),
        "command": [
            "python", "-m", "leaderboard.evaluate", *(sys.argv[1:] if argv is None else argv)
        ],
    }
    rows = []
    task = TASK_PRESETS[args.task].task if args.task else None
    for agent in agents:
        try:
            rows.extend(agent_rows(agent, plant=args.plant, seed=args.seed, task=task))
            if args.references and agent is agents[0]:
                for ref in REFERENCES:
                    rows.extend(
                        agent_rows(agent, plant=args.plant, seed=args.seed, task=task,
                                   reference=ref)
                    )
        except CheckpointError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    if rows:
        scores = row_scores(pd.DataFrame(rows))
        for r, s in zip(rows, scores["score"], strict=True):
            r["score"] = float(s)
    print_table(rows, [*METRIC_COLUMNS, "score"])
    out["rows"] = rows
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=1, default=json_default))
        print(f"wrote {args.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
