"""Held out from the agents' training pool: the distance rules between obstacles (issue 14).

The training pool (:mod:`leaderboard.train_pool`, ``agents/pools/train_pool_v2.json``) is
drawn held out from the evaluation set: every pool obstacle centre (a moving entry: its
position at t = 0) at least :data:`MIN_DISTANCE_TO_EVAL` from every evaluation centre of the
same task, every pool moving path at least :data:`MIN_PATH_DISTANCE_TO_EVAL` from every
evaluation moving path (:func:`path_distance`). ``python -m leaderboard.train_pool --check``
compares the pool with every scenario of the set, so a tier added to the set after the pool
(``moving_blocking``) must itself be drawn held out from the pool: :func:`pool_problem`.

This module sits below both :mod:`leaderboard.tiers` and :mod:`leaderboard.train_pool`
(which imports the tiers): the two share the rules without an import cycle.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "MIN_DISTANCE_TO_EVAL",
    "MIN_PATH_DISTANCE_TO_EVAL",
    "PATH_TIME_STEP",
    "episode_times",
    "path_distance",
    "entry_centre",
    "PoolHoldOut",
]

MIN_DISTANCE_TO_EVAL = 0.005
"""m: a pool obstacle centre this close to an evaluation scenario's is refused (held out)."""
MIN_PATH_DISTANCE_TO_EVAL = 0.05
"""m: a pool moving path whose sphere centre stays within this distance of an evaluation
moving scenario's at every time of the episode (:func:`path_distance`) is refused."""
PATH_TIME_STEP = 0.04
"""s: the time grid of :func:`path_distance` (the agents' 25 Hz decision step)."""


def episode_times() -> np.ndarray:
    """The episode's instants on the :data:`PATH_TIME_STEP` grid (s)."""
    from puma_gym.task.trajectory import thesis_trajectory

    duration = float(thesis_trajectory().duration)
    return np.linspace(0.0, duration, int(round(duration / PATH_TIME_STEP)) + 1)


def path_distance(a: Any, b: Any, times: np.ndarray | None = None) -> float:
    """max over t of |p_a(t) - p_b(t)| (m): the largest distance between the centres of two
    obstacle paths (``MovingObstacle`` dicts) at the same time, ``times`` (s; default the
    episode on a :data:`PATH_TIME_STEP` grid). 0 only for the same motion."""
    from puma_gym.task.obstacle import MovingObstacle

    ts = episode_times() if times is None else np.asarray(times, dtype=float)
    pa, pb = MovingObstacle.from_dict(a), MovingObstacle.from_dict(b)
    return float(max(np.linalg.norm(pa.position(float(t)) - pb.position(float(t))) for t in ts))


def entry_centre(entry: dict[str, Any]) -> np.ndarray:
    """The obstacle centre of a pool entry at t = 0 (m)."""
    opts = entry["options"]
    if "obstacle_path" in opts:
        from puma_gym.task.obstacle import MovingObstacle

        return np.asarray(MovingObstacle.from_dict(opts["obstacle_path"]).position(0.0))
    return np.asarray(opts["obstacle_centre"], dtype=float)


class PoolHoldOut:
    """The held-out test of a new evaluation scenario against a training pool file (default
    ``agents/pools/train_pool_v2.json``): :meth:`problem` is None when the scenario's start
    centre is at least :data:`MIN_DISTANCE_TO_EVAL` from every pool entry's centre (nominal
    entries included: the check skips them only because the nominal scenario is shared) and
    its path at least :data:`MIN_PATH_DISTANCE_TO_EVAL` from every pool moving path."""

    def __init__(self, pool_file: str | Path | None = None) -> None:
        from agents.train_scenarios import DEFAULT_POOL, read_pool_file

        self.path = Path(pool_file) if pool_file is not None else DEFAULT_POOL
        doc = read_pool_file(self.path)
        entries = [e for e in doc["entries"] if e.get("tier") != "nominal"]
        self.task = str(doc["generator"]["task"])
        self.centres = np.array([entry_centre(e) for e in entries], dtype=float).reshape(-1, 3)
        self.paths = [dict(e["options"]["obstacle_path"]) for e in entries
                      if "obstacle_path" in e["options"]]
        self.times = episode_times()

    def problem(self, task: str, start: Any, path: dict[str, Any] | None) -> str | None:
        """None if held out, else the drop reason (a short key)."""
        if task != self.task:  # the pool trains (and is checked on) its own task only
            return None
        if self.centres.size and float(
            np.linalg.norm(self.centres - np.asarray(start, dtype=float), axis=1).min()
        ) < MIN_DISTANCE_TO_EVAL:
            return "pool centre"
        if path is not None and any(
            path_distance(path, q, self.times) < MIN_PATH_DISTANCE_TO_EVAL for q in self.paths
        ):
            return "pool path"
        return None
