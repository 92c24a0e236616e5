"""Shared helpers of the environment tests (short trajectories, rollouts, comparisons)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import puma_gym  # noqa: F401  (registers the ids)
from puma_gym.task.trajectory import Trajectory, thesis_trajectory


def short_trajectory(duration: float = 0.2, dx: float = 0.005) -> Trajectory:
    """The thesis start pose, moved by ``dx`` m along x in ``duration`` s (minimum jerk).

    Short and gentle: the reachability check and an episode cost milliseconds.
    """
    thesis = thesis_trajectory()
    x0 = np.asarray(thesis.sample(0.0)[0], dtype=np.float64)
    x1 = x0[:3] + np.array([dx, 0.0, 0.0])
    return Trajectory(
        duration,
        [0.0, duration],
        [x0[:3].tolist(), x1.tolist()],
        alpha=([0.0], [float(x0[3])]),
        beta=([0.0], [float(x0[4])]),
        gamma=([0.0], [float(x0[5])]),
        description="test: thesis start pose, 5 mm move",
        ik_branch=thesis.ik_branch,
    )


SHORT = short_trajectory()


SHORT_ACTION_REPEAT = 10
"""Inner steps per action of a self-motion env on :data:`SHORT` (unless a test gives its
own): the ids' default, 40 (puma_gym.SELF_MOTION_INTERFACE), leaves 5 actions in 0.2 s,
fewer than the tests that step a short episode need."""


def make(env_id: str = "Puma560Avoid-v0", **kwargs: Any) -> gym.Env:
    """``gym.make`` with the short trajectory unless one is given (and, for the self-motion
    ids on it, :data:`SHORT_ACTION_REPEAT` unless the test gives ``action_repeat``)."""
    kwargs.setdefault("trajectory", SHORT)
    if env_id != "Puma560Avoid-v0" and kwargs["trajectory"] is SHORT:
        kwargs.setdefault("action_repeat", SHORT_ACTION_REPEAT)
    return gym.make(env_id, **kwargs)


def rollout(
    env: gym.Env, seed: int, n: int, action_seed: int = 1, scale: float = 0.05
) -> list[tuple[Any, ...]]:
    """Reset with ``seed`` then ``n`` steps of seeded random actions (reset on episode end)."""
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out: list[tuple[Any, ...]] = [(obs, info)]
    for _ in range(n):
        a = (scale * rng.standard_normal(6)).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info))
        if term or trunc:
            obs, info = env.reset()
            out.append((obs, info))
    return out


def assert_identical(a: Any, b: Any, path: str = "") -> None:
    """Bitwise equality of nested tuples / lists / dicts / arrays / floats (NaN == NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {set(a) ^ set(b)}"
        for k in a:
            assert_identical(a[k], b[k], f"{path}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert isinstance(b, (list, tuple)) and len(a) == len(b), f"{path}: lengths"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_identical(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        xa, xb = np.asarray(a), np.asarray(b)
        assert xa.shape == xb.shape and xa.dtype == xb.dtype, f"{path}: {xa.dtype}{xa.shape}"
        assert xa.tobytes() == xb.tobytes(), f"{path}: {xa} != {xb}"
    elif isinstance(a, float) and isinstance(b, float):
        assert np.float64(a).tobytes() == np.float64(b).tobytes(), f"{path}: {a!r} != {b!r}"
    else:
        assert a == b, f"{path}: {a!r} != {b!r}"
