"""One leaderboard cell: one agent, one scenario, one seed, one episode through ``env.step``.

Every agent (thesis baseline, learned residual, trivial reference, user object) runs through
the same loop: ``obs, info = env.reset(seed)``; ``action = policy.predict(obs)``;
``env.step(action)``; the metrics are computed from ``info`` only
(:class:`puma_gym.metrics.EpisodeRecorder`).
"""

from __future__ import annotations

import os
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


FAST = True
"""Run the thesis control stacks on their compiled path (``ControlStack.fast``, numba: the
same torques to rounding as the numpy path, tested in ``tests/fast``); about twice as fast.
``PUMA_LEADERBOARD_FAST=0`` in the environment turns it off."""


def _use_fast_path(stack: Any) -> None:
    """Switch ``stack`` (a ``baselines`` ControlStack, or None) to its compiled path when it
    has one; keep the numpy path if numba is missing or the stack has no kernel."""
    if stack is None or not FAST or os.environ.get("PUMA_LEADERBOARD_FAST", "1") == "0":
        return
    if not hasattr(type(stack), "fast"):
        return
    try:
        stack.fast = True
    except (ImportError, ValueError):  # no numba, or a stack option without a kernel
        pass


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
            _use_fast_path(getattr(policy, "stack", None))
        else:
            policy = load_policy(spec, seed=cell.seed)
            if hasattr(policy, "check_env"):  # a learned agent: trained for this env's spaces?
                policy.check_env(env)
        # self-motion mode: the env runs the thesis control stack itself at every inner step
        _use_fast_path(getattr(env.unwrapped, "_stack", None))
        t0 = time.perf_counter()
        recorder = run_episode(env, policy, cell.seed, QUICK_DURATION_S if cell.quick else None)
        row: dict[str, Any] = recorder.summary()
        row["episode_wall_s"] = time.perf_counter() - t0
        row["env_steps"] = len(recorder) - 1
        return CellResult(row=row, traces=recorder.traces(), error=None)
    finally:
        env.close()
