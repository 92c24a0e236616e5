"""The one episode loop: ``reset``, then ``policy.predict`` / ``env.step`` until the episode ends.

Every evaluation in the project runs through :func:`run_episode`: the leaderboard's cells
(``leaderboard.evaluate.run_cell``), the agents' evaluation sets and the training callback
(``agents.evaluate.episode_row``), the tools. A *policy* is anything with SB3's
``predict(observation, state=None, episode_start=None, deterministic=True) -> (action, state)``
(a thesis baseline, a loaded checkpoint, a trivial reference, a user object), and optionally
``reset(seed=None)``, called after ``env.reset``. The metrics come from the env's ``info``
only (:class:`puma_gym.metrics.EpisodeRecorder`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from puma_gym.metrics import EpisodeRecorder

__all__ = ["Episode", "run_episode"]


@dataclass
class Episode:
    """What one episode gave: every info (recorder), its length, return and wall time."""

    recorder: EpisodeRecorder
    """Every step's info, the reset info first (t = 0)."""
    env_steps: int
    """Number of ``env.step`` calls."""
    inner_steps: int
    """Plant steps: the sum of ``info["inner_steps"]`` (1 per env step when absent)."""
    episode_return: float
    """Sum of the rewards ``env.step`` returned."""
    wall_s: float
    """Wall-clock time of the episode (s), reset included."""


def run_episode(
    env: Any,
    policy: Any,
    seed: int = 0,
    *,
    options: Mapping[str, Any] | None = None,
    max_time: float | None = None,
    deterministic: bool = True,
    on_step: Callable[[dict[str, Any]], None] | None = None,
) -> Episode:
    """Run one episode of ``policy`` on ``env`` from ``env.reset(seed=seed, options=options)``.

    Stops at the env's own episode end (terminated or truncated), or once the simulated time
    ``info["t"]`` reaches ``max_time`` (s; None: no limit). The action is reshaped to the
    env's (6,) joint vector with its dtype kept (a baseline's float64 torque reaches the
    plant unrounded). ``on_step(info)`` is called after every ``env.step``.
    """
    recorder = EpisodeRecorder(task=env.unwrapped.task)
    t0 = time.perf_counter()
    obs, info = env.reset(seed=seed, options=None if options is None else dict(options))
    if hasattr(policy, "reset"):
        policy.reset(seed=seed)
    recorder.add(info)
    episode_start = np.ones((1,), dtype=bool)
    steps = inner = 0
    total = 0.0
    while True:
        action, _ = policy.predict(obs, episode_start=episode_start, deterministic=deterministic)
        episode_start = np.zeros((1,), dtype=bool)
        obs, reward, terminated, truncated, info = env.step(np.asarray(action).reshape(6))
        recorder.add(info)
        steps += 1
        inner += int(info.get("inner_steps", 1))
        total += float(reward)
        if on_step is not None:
            on_step(info)
        if terminated or truncated:
            break
        if max_time is not None and info["t"] >= max_time - 1e-9:
            break
    return Episode(recorder, steps, inner, total, time.perf_counter() - t0)
