"""The batched episode recorder gives, env by env, the numbers of the single recorder.

``BatchEpisodeRecorder`` records the batched env's (N, ...) info arrays once per step;
``EpisodeRecorder`` is fed env i's row of the same infos. Both summarise with the one
:func:`puma_gym.metrics.summarize_columns`, so the summaries and traces must be *equal*
(no tolerance): any difference means a sample went to the wrong env or step.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from puma_gym.envs.batched import BatchedPuma560AvoidEnv
from puma_gym.metrics import BatchEpisodeRecorder, EpisodeRecorder


def _row(info: dict, i: int) -> dict:
    return {
        k: v[i]
        for k, v in info.items()
        if not k.startswith("_") and isinstance(v, np.ndarray) and v.ndim >= 1
    }


def _equal(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.mark.parametrize("task", ["position", "thesis"])
def test_batch_recorder_equals_single_recorders(task: str) -> None:
    n, steps, stop = 3, 12, {1: 5}  # env 1's episode "ends" after step 5
    env = BatchedPuma560AvoidEnv(n, plant="analytic", task=task)
    rng = np.random.default_rng(0)
    singles = [EpisodeRecorder(task=task) for _ in range(n)]
    batch = BatchEpisodeRecorder(n, task=task)
    infos = []
    for i in range(n):  # one reset per env, as the leaderboard's batches do
        mask = np.zeros(n, dtype=bool)
        mask[i] = True
        _, info = env.reset(seed=[10, 11, 12], options=None if i == 0 else {"reset_mask": mask})
        infos.append(info)
        singles[i].add(_row(info, i))
    batch.add_per_env(infos)
    for k in range(steps):
        _, _, _, _, info = env.step(rng.uniform(-1.0, 1.0, size=(n, env.single_action_space.shape[0])))
        active = np.array([k < stop.get(i, steps) for i in range(n)])
        batch.add(info, active=active)
        for i in np.flatnonzero(active):
            singles[i].add(_row(info, int(i)))
    env.close()
    for i in range(n):
        a, b = batch.summary(i), singles[i].summary()
        assert a.keys() == b.keys()
        assert all(_equal(a[k], b[k]) for k in a), {k: (a[k], b[k]) for k in a if not _equal(a[k], b[k])}
        assert batch.traces(i).equals(singles[i].traces())
    assert len(singles[1]) == 1 + stop[1]
    assert len(batch.traces(1)) == 1 + stop[1]


def test_batch_recorder_refuses_bad_use() -> None:
    env = BatchedPuma560AvoidEnv(2, plant="analytic", task="position")
    _, info = env.reset(seed=0)
    rec = BatchEpisodeRecorder(2, task="position")
    with pytest.raises(ValueError, match="add_per_env needs 2 infos"):
        rec.add_per_env([info])
    with pytest.raises(ValueError, match="active must be a bool array of shape"):
        rec.add(info, active=np.ones(3, dtype=bool))
    rec.add(info, active=np.array([True, False]))
    with pytest.raises(ValueError, match="cannot be recorded again"):
        rec.add(info)
    with pytest.raises(ValueError, match="at least one recorded step"):
        rec.summary(1)
    with pytest.raises(ValueError, match=r"env index must be in \[0, 2\)"):
        rec.summary(2)
    with pytest.raises(ValueError, match="n \\(number of envs\\) must be >= 1"):
        BatchEpisodeRecorder(0)
    with pytest.raises(ValueError, match="task must be one of"):
        BatchEpisodeRecorder(2, task="nope")
    env.close()
