"""The observation adapter of learned agents on moving-obstacle cells.

An env made with ``moving_obstacle=True`` has 3 more observation entries than one without:
the obstacle velocity block (m/s, divided by 0.3 m/s) right after the obstacle centre
(:class:`puma_gym.envs.observation.ObservationLayout`). A learned agent trained without
``moving_obstacle`` (the 36 / 30-entry observation of the thesis / position task) is
evaluated on a moving-obstacle scenario through :data:`DROP_OBSTACLE_VELOCITY`: the
velocity block is removed and every other block passed on unchanged, in its order. The
agent then sees the obstacle's *current* centre (the env writes it at every step), the
distances and clearances to it, but not its velocity. It is the one adapter, used by the
single-env evaluator (:func:`leaderboard.evaluate.run_cell`) and the batched one
(:func:`leaderboard.batched.run_batch`), and chosen by
:attr:`leaderboard.cells.Cell.observation_adapter` (recorded in the CSV row's
``observation_adapter`` column). An agent trained with ``moving_obstacle=True`` needs no
adapter: its cells are made with ``moving_obstacle=True`` on every tier.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.envs.observation import ObservationLayout
from puma_gym.robot.kinematics import task_dim

__all__ = [
    "DROP_OBSTACLE_VELOCITY",
    "static_observation_indices",
    "DropObstacleVelocity",
    "adapt_policy",
]

DROP_OBSTACLE_VELOCITY = "drop_obstacle_velocity"
"""Name of the adapter (the CSV row's ``observation_adapter`` value)."""


def static_observation_indices(task: str) -> NDArray[np.intp]:
    """The indices into a ``moving_obstacle=True`` observation of ``task`` that give the
    observation of the layout without the obstacle velocity: for each block of
    ``ObservationLayout(m, moving=False)``, in its order, the entries of the same block of
    ``ObservationLayout(m, moving=True)``. ``obs_moving[..., idx]`` has the static
    layout's size (24 + 3 m) and every entry's scale."""
    m = task_dim(task)
    full = ObservationLayout(m, moving=True).slices()
    parts = [np.arange(full[name].start, full[name].stop) for name, _ in ObservationLayout(m).blocks]
    return np.concatenate(parts).astype(np.intp)


class _Spaces:
    """The spaces a wrapped agent is checked against (the env's, without the velocity)."""

    def __init__(self, observation_space: Any, action_space: Any) -> None:
        self.observation_space = observation_space
        self.action_space = action_space


class DropObstacleVelocity:
    """A policy that feeds ``policy`` (trained on the observation without the obstacle
    velocity) the observation of a ``moving_obstacle=True`` env of ``task`` without that
    block (:func:`static_observation_indices`); one observation (size 27 + 3 m) or a batch
    (n, 27 + 3 m). ``predict``, ``reset`` and ``check_env`` as the wrapped agent's."""

    def __init__(self, policy: Any, task: str) -> None:
        self.policy = policy
        self.task = task
        self.index = static_observation_indices(task)
        self.full_size = ObservationLayout(task_dim(task), moving=True).size

    @property
    def observation_shape(self) -> tuple[int, ...]:
        return (self.full_size,)

    def adapt(self, obs: Any) -> NDArray[np.float64]:
        """``obs`` (..., 27 + 3 m) without its obstacle-velocity block (..., 24 + 3 m)."""
        o = np.asarray(obs, dtype=np.float64)
        if o.ndim not in (1, 2) or o.shape[-1] != self.full_size:
            raise ValueError(
                f"observation adapter {DROP_OBSTACLE_VELOCITY}: the {self.task!r} task's "
                f"moving-obstacle observation has {self.full_size} entries (or a batch of "
                f"them), got shape {o.shape}"
            )
        return o[..., self.index]

    def reset(self, seed: int | None = None) -> None:
        if hasattr(self.policy, "reset"):
            self.policy.reset(seed=seed)

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[Any, Any]:
        return self.policy.predict(
            self.adapt(obs), state=state, episode_start=episode_start, deterministic=deterministic
        )

    def check_env(self, env: Any) -> None:
        """The env must have the moving-obstacle observation of the task; the wrapped
        agent's own ``check_env`` then checks the adapted space and the action space."""
        from gymnasium import spaces

        shape = tuple(getattr(env.observation_space, "shape", ()) or ())
        if shape != (self.full_size,):
            raise ValueError(
                f"observation adapter {DROP_OBSTACLE_VELOCITY}: the env's observation shape is "
                f"{shape}, not the {self.task!r} task's moving-obstacle shape ({self.full_size},)"
            )
        if hasattr(self.policy, "check_env"):
            n = int(self.index.size)
            adapted = spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)
            self.policy.check_env(_Spaces(adapted, env.action_space))


def adapt_policy(policy: Any, adapter: str | None, task: str) -> Any:
    """``policy`` seen through ``adapter`` (None: unchanged) on a ``task`` env."""
    if adapter is None:
        return policy
    if adapter == DROP_OBSTACLE_VELOCITY:
        return DropObstacleVelocity(policy, task)
    raise ValueError(f"unknown observation adapter {adapter!r}; known: [{DROP_OBSTACLE_VELOCITY!r}]")
