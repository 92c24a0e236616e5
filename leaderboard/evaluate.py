"""One leaderboard cell: one agent, one scenario, one seed, one episode through ``env.step``.

Every agent (thesis baseline, learned residual, trivial reference, user object) runs through
the same loop: ``obs, info = env.reset(seed)``; ``action = policy.predict(obs)``;
``env.step(action)``; the metrics are computed from ``info`` only
(:class:`puma_gym.metrics.EpisodeRecorder`).
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np

import puma_gym  # noqa: F401  (registers the env ids)
from leaderboard.cells import Cell, CellResult
from puma_gym.metrics import EpisodeRecorder

__all__ = ["run_cell", "run_episode", "QUICK_DURATION_S"]

QUICK_DURATION_S = 0.5
"""Length (s) of a ``--quick`` smoke episode (the first half-second of the trajectory)."""


def run_episode(
    env: gym.Env, policy: Any, seed: int, max_time: float | None = None
) -> EpisodeRecorder:
    """Run one episode of ``policy`` on ``env`` from ``reset(seed=seed)``.

    Stops at the env's own episode end, or once the simulated time reaches ``max_time``
    (s). Returns the recorder holding every step's ``info``.
    """
    task = env.unwrapped.task
    recorder = EpisodeRecorder(task=task)
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(seed=seed)
    recorder.add(info)
    episode_start = np.ones((1,), dtype=bool)
    while True:
        action, _ = policy.predict(obs, episode_start=episode_start, deterministic=True)
        episode_start = np.zeros((1,), dtype=bool)
        obs, _reward, terminated, truncated, info = env.step(np.asarray(action).reshape(6))
        recorder.add(info)
        if terminated or truncated:
            break
        if max_time is not None and info["t"] >= max_time - 1e-9:
            break
    return recorder


def run_cell(cell: Cell) -> CellResult:
    """Evaluate ``cell`` (see :mod:`leaderboard.cells` for the contract)."""
    from leaderboard.registry import load_policy

    kwargs = cell.env_kwargs()
    env = gym.make(cell.env_id, **kwargs)
    try:
        spec = cell.agent
        if spec.kind == "baseline":
            base = env.unwrapped
            policy = load_policy(
                spec,
                seed=cell.seed,
                task=base.task,
                tool_length=base.tool_length,
                trajectory=base.trajectory,
                control_dt=base.control_dt * base.action_repeat,
            )
        else:
            policy = load_policy(spec, seed=cell.seed)
        t0 = time.perf_counter()
        recorder = run_episode(env, policy, cell.seed, QUICK_DURATION_S if cell.quick else None)
        row: dict[str, Any] = recorder.summary()
        row["episode_wall_s"] = time.perf_counter() - t0
        row["env_steps"] = len(recorder) - 1
        return CellResult(row=row, traces=recorder.traces(), error=None)
    finally:
        env.close()
