"""puma_gym.stats: the one bootstrap CI (rliable), reproducible, and a clear error without it."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from puma_gym import stats


def test_missing_rliable_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(stats, "_RLIABLE", None)
    monkeypatch.setitem(sys.modules, "rliable", None)  # makes ``import rliable`` fail
    with pytest.raises(RuntimeError, match=r"rliable: pip install 'puma-gym\[stats\]'"):
        stats.stratified_bootstrap(np.ones((2, 3)), np.mean, reps=10, seed=0)


def test_bootstrap_is_seeded_and_leaves_the_global_rng_alone() -> None:
    pytest.importorskip("rliable")
    x = np.random.default_rng(1).normal(size=(4, 6))
    np.random.seed(123)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    mean = lambda m: np.array([np.mean(m)])  # noqa: E731
    p1, ci1 = stats.stratified_bootstrap(x, mean, reps=200, seed=3)
    assert np.array_equal(np.random.get_state()[1], before)  # noqa: NPY002
    p2, ci2 = stats.stratified_bootstrap(x, mean, reps=200, seed=3)
    _, ci3 = stats.stratified_bootstrap(x, mean, reps=200, seed=4)
    assert p1[0] == pytest.approx(x.mean()) and np.array_equal(ci1, ci2)
    assert not np.array_equal(ci1, ci3)  # the seed matters
    assert ci1[0, 0] < x.mean() < ci1[1, 0]
