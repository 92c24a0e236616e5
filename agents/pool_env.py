"""Stand-in for the env field ``scenario_pool`` (helper ``moving`` adds it to puma_gym).

Same API as the coming field: ``scenario_pool`` is a sequence of reset-option mappings
(``obstacle_centre``, ``obstacle_radius``, ``payload``, ``mismatch``, ...); at every episode
start each env draws one entry uniformly with its own generator, and the options given to
``reset`` (if any) override the entry's keys. Replaced by the env field once it is merged
(``git log moving --oneline | grep POOL-READY``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from puma_gym.envs.batched import BatchedPuma560AvoidEnv

__all__ = ["PooledBatchedEnv", "check_pool_entries"]


def check_pool_entries(pool: Any) -> tuple[dict[str, Any], ...]:
    """``pool`` as a tuple of option dicts; ValueError naming ``scenario_pool`` otherwise."""
    if isinstance(pool, (str, bytes, Mapping)) or not isinstance(pool, Sequence) or not pool:
        raise ValueError(f"scenario_pool must be a non-empty sequence of mappings, got {pool!r:.80}")
    out = []
    for i, entry in enumerate(pool):
        if not isinstance(entry, Mapping):
            raise ValueError(f"scenario_pool[{i}] must be a mapping of reset options, got {entry!r:.80}")
        out.append(dict(entry))
    return tuple(out)


class PooledBatchedEnv(BatchedPuma560AvoidEnv):
    """:class:`BatchedPuma560AvoidEnv` whose episodes draw their scenario from a pool."""

    def __init__(self, num_envs: int = 64, *, scenario_pool: Sequence[Mapping[str, Any]], **kwargs: Any):
        self.scenario_pool = check_pool_entries(scenario_pool)
        super().__init__(num_envs, **kwargs)
        for i, entry in enumerate(self.scenario_pool):  # refuse unknown keys at construction
            try:
                self._scenario.check_options(entry)
            except ValueError as exc:
                raise ValueError(f"scenario_pool[{i}]: {exc}") from None

    def _draw_scenario(self, rng: np.random.Generator, options: Mapping[str, Any]) -> Any:
        entry = self.scenario_pool[int(rng.integers(len(self.scenario_pool)))]
        return super()._draw_scenario(rng, {**entry, **dict(options)})
