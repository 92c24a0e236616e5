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


def test_resample_indices_are_rliables() -> None:
    """The compiled draw gives np.random.choice's indices in rliable's order (one stratum
    of one unit draws nothing; a short first batch of words is refilled)."""
    shapes = [(5, 1, 3), (1, 1, 3), (20, 1, 3), (64, 1, 2)]
    arrays = [np.arange(np.prod(sh), dtype=float).reshape(sh) for sh in shapes]
    reps, seed = 7, 11
    np.random.seed(seed)  # noqa: NPY002
    want = [
        [a[(np.random.choice(a.shape[0], a.shape), *np.ogrid[tuple(slice(x) for x in a.shape[1:])])]  # noqa: NPY002
         for a in arrays]
        for _ in range(reps)
    ]
    got = stats._independent_resamples(arrays, reps, seed)
    for s in range(len(arrays)):
        assert np.array_equal(got[s], np.stack([w[s] for w in want]))


@pytest.mark.parametrize("nan", [False, True])
def test_vectorized_tier_bootstrap_equals_rliables(nan: bool) -> None:
    """With a ``vectorized`` statistic the interval is rliable's, to the bit."""
    pytest.importorskip("rliable")
    rng = np.random.default_rng(5)
    strata = [rng.normal(size=(n, 2)) for n in (1, 4, 13, 30)]
    if nan:
        strata[2][3, 1] = np.nan

    def stat(*xs: np.ndarray) -> np.ndarray:
        x = np.concatenate(xs, axis=0).reshape(-1, 2)
        return np.array([np.mean(x[:, 0]), np.nanmax(x[:, 1])])

    def vec(*xs: np.ndarray) -> np.ndarray:
        x = np.concatenate(xs, axis=1)
        x = x.reshape(x.shape[0], -1, 2)
        return np.stack([x[:, :, 0].mean(axis=1), np.nanmax(x[:, :, 1], axis=1)], axis=1)

    p1, ci1 = stats.tier_bootstrap(strata, stat, reps=300, seed=2)
    p2, ci2 = stats.tier_bootstrap(strata, stat, reps=300, seed=2, vectorized=vec)
    assert np.array_equal(p1, p2) and np.array_equal(ci1, ci2)
    _, ci3 = stats.tier_bootstrap(strata, stat, reps=300, seed=3, vectorized=vec)
    assert not np.array_equal(ci2, ci3)


@pytest.mark.parametrize("confidence", [0.0, 1.0, 1.5])
def test_vectorized_tier_bootstrap_refuses_a_bad_confidence(confidence: float) -> None:
    """As rliable's path (arch): the interval's size must be strictly between 0 and 1."""
    x = [np.arange(5.0)[:, None]]

    def vec(*xs: np.ndarray) -> np.ndarray:
        return np.concatenate(xs, axis=1).reshape(xs[0].shape[0], -1).mean(axis=1)[:, None]

    with pytest.raises(ValueError, match="strictly between 0 and 1"):
        stats.tier_bootstrap(x, lambda a: np.array([a.mean()]), reps=10, seed=0,
                             confidence=confidence, vectorized=vec)
