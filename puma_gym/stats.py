"""The one bootstrap confidence interval of the project: rliable's stratified bootstrap.

Used by the leaderboard's per-agent aggregates (``leaderboard.aggregate``) and by the
agents' acceptance statistics (``agents.evaluate.acceptance_stats``). rliable is the
``stats`` extra (``pip install 'puma-gym[stats]'``); without it :func:`load_rliable` raises
a RuntimeError saying so (there is no fallback to another bootstrap).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["load_rliable", "stratified_bootstrap", "tier_bootstrap", "probability_of_improvement"]

_RLIABLE: Any = None


def load_rliable() -> Any:
    """Import ``rliable.library`` (lazily; once), or raise a RuntimeError naming the extra.

    rliable imports ``arch``; arch 7.x does not import under pandas 3, which is why the
    project pins ``pandas<3`` (pyproject.toml, constraints.txt).
    """
    global _RLIABLE
    if _RLIABLE is not None:
        return _RLIABLE
    try:
        from rliable import library
    except ImportError as exc:
        raise RuntimeError(
            f"bootstrap confidence intervals need rliable: pip install 'puma-gym[stats]' ({exc})"
        ) from None
    _RLIABLE = library
    return library


def stratified_bootstrap(
    scores: np.ndarray,
    statistic: Callable[[np.ndarray], np.ndarray],
    *,
    reps: int,
    seed: int,
    confidence: float = 0.95,
) -> tuple[np.ndarray, np.ndarray]:
    """Point estimate and ``confidence`` interval of ``statistic(scores)``.

    ``scores`` is (runs, tasks[, ...]) as rliable's ``get_interval_estimates`` takes it:
    runs are resampled within each task and, with more than one task, the tasks themselves
    are resampled (``task_bootstrap``). Returns ``(point, interval)``, ``interval[0]`` the
    lower and ``interval[1]`` the upper bound of each statistic entry. Reproducible for a
    given ``seed``: rliable 1.2's StratifiedBootstrap draws its indices from numpy's global
    RNG (it ignores ``random_state``), so that is seeded here and restored afterwards.
    """
    x = np.asarray(scores, dtype=np.float64)
    return _seeded_estimates(x, statistic, reps, seed, confidence, task_bootstrap=x.shape[1] > 1)


def _seeded_estimates(
    data: Any,
    statistic: Callable[..., np.ndarray],
    reps: int,
    seed: int,
    confidence: float,
    **options: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """rliable's ``get_interval_estimates`` on ``{"x": data}`` with numpy's global RNG seeded
    by ``seed`` and restored afterwards (rliable 1.2 draws its indices from it and ignores
    ``random_state``); its warnings are silenced. Returns (point, interval) of ``"x"``."""
    library = load_rliable()
    global_state = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            point, interval = library.get_interval_estimates(
                {"x": data},
                statistic,
                reps=int(reps),
                confidence_interval_size=confidence,
                random_state=np.random.RandomState(seed),
                **options,
            )
    finally:
        np.random.set_state(global_state)  # noqa: NPY002
    return np.asarray(point["x"]), np.asarray(interval["x"])


def tier_bootstrap(
    strata: list[np.ndarray],
    statistic: Callable[..., np.ndarray],
    *,
    reps: int,
    seed: int,
    confidence: float = 0.95,
    vectorized: Callable[..., np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Point estimate and ``confidence`` interval of ``statistic(*strata)``, resampling
    the rows of each stratum independently (a stratified bootstrap with strata of
    different sizes, e.g. the leaderboard's tiers).

    ``strata``: one array per stratum, ``(n_s, ...)`` (rows = the stratum's units, e.g.
    scenarios). rliable's ``StratifiedIndependentBootstrap`` (``get_interval_estimates``
    with a list of arrays) does the resampling: each array is passed as ``(n_s, 1, ...)``
    (runs = units, one task), so its rows are drawn with replacement within the stratum,
    n_s of them, independently of the other strata (and independently per trailing entry:
    the interval of each output entry is its own marginal one). ``statistic`` receives the
    resampled arrays in the ``(n_s, 1, ...)`` layout. Seeded as :func:`stratified_bootstrap`.

    ``vectorized``: the same statistic on all resamples at once (the arrays with a leading
    resample axis, ``(reps, n_s, 1, ...)``, returning ``(reps, k)``). Given, the resamples
    are drawn here instead of in rliable's Python loop (:func:`_independent_resamples`:
    the same indices from the same global-RNG stream) and the percentile interval is arch's
    (rliable's ``method="percentile"``); the result equals rliable's to the bit when
    ``vectorized`` equals ``statistic`` on each resample (tests/test_stats.py), ~50x
    faster (2000 resamples of the leaderboard's tiers: 2 ms instead of 120 ms).
    """
    arrays = [np.asarray(s, dtype=np.float64)[:, None] for s in strata]
    if not arrays or any(a.shape[0] == 0 for a in arrays):
        raise ValueError("tier_bootstrap needs at least one non-empty stratum")
    if vectorized is None:
        return _seeded_estimates(arrays, statistic, reps, seed, confidence)
    if not 0.0 < confidence < 1.0:  # arch's check on rliable's path, the same message
        raise ValueError(f"size must be strictly between 0 and 1 (confidence {confidence!r})")
    point = np.asarray(statistic(*arrays))
    resampled = _independent_resamples(arrays, int(reps), int(seed))
    values = np.asarray(vectorized(*resampled), dtype=np.float64).reshape(int(reps), -1)
    return point, _percentile_interval(values, confidence)


def _independent_resamples(arrays: list[np.ndarray], reps: int, seed: int) -> list[np.ndarray]:
    """The ``reps`` resamples of rliable 1.2's ``StratifiedIndependentBootstrap`` of
    ``arrays`` (each ``(n_s, 1, ...)``), stacked: ``(reps, n_s, 1, ...)`` per array.

    rliable draws, for each resample and each array in turn, ``np.random.choice(n_s,
    shape)`` from numpy's global RNG seeded with ``seed``: legacy ``randint``'s masked
    rejection sampling, one 32-bit Mersenne-Twister word per try (a stratum of one unit
    draws nothing). The words come here from ``RandomState(seed)`` (the same stream) and
    the rejection runs in a compiled loop; the indices are the same numbers in the same
    order (tested against ``np.random.choice``)."""
    shapes = [a.shape for a in arrays]
    sizes = np.array([int(np.prod(sh)) for sh in shapes], dtype=np.int64)
    bounds = np.array([sh[0] - 1 for sh in shapes], dtype=np.int64)
    idx = np.empty(reps * int(sizes.sum()), dtype=np.int64)
    rs = np.random.RandomState(seed)
    # expected words per index <= 2 (the mask is below twice the bound); refill if short
    words = rs.randint(0, 2**32, size=2 * idx.size + 1024, dtype=np.uint64)
    done, used = 0, 0
    while True:
        done, used = _masked_indices(words, used, bounds, sizes, reps, idx, done)
        if done == idx.size:
            break
        words = np.concatenate(
            [words[used:], rs.randint(0, 2**32, size=idx.size + 1024, dtype=np.uint64)]
        )
        used = 0
    per_rep = idx.reshape(reps, int(sizes.sum()))
    out = []
    start = 0
    for a, sh, n in zip(arrays, shapes, sizes.tolist(), strict=True):
        ind = per_rep[:, start : start + n].reshape((reps, *sh))
        start += n
        rest = np.ogrid[tuple(slice(x) for x in sh[1:])]  # rliable's strata indices
        out.append(a[(ind, *[r[None] for r in rest])])
    return out


_MASKED: Any = None


def _masked_indices(
    words: np.ndarray, used: int, bounds: np.ndarray, sizes: np.ndarray, reps: int,
    out: np.ndarray, done: int,
) -> tuple[int, int]:
    """Fill ``out[done:]`` (resample-major, then array, then the array's entries in C order)
    by masked rejection from ``words[used:]``; returns (entries filled, words used). Stops
    early, resumable, when the words run out."""
    global _MASKED
    if _MASKED is None:
        from numba import njit

        @njit(cache=True)
        def masked(words, used, bounds, sizes, reps, out, done):  # pragma: no cover - compiled
            total = 0
            for s in range(sizes.size):
                total += sizes[s]
            nw = words.size
            pos = done
            while pos < out.size:
                r_off = pos % total
                s = 0
                acc = 0
                while acc + sizes[s] <= r_off:
                    acc += sizes[s]
                    s += 1
                rng = bounds[s]
                if rng == 0:  # legacy randint with one value draws no word
                    out[pos] = 0
                    pos += 1
                    continue
                mask = rng
                mask |= mask >> 1
                mask |= mask >> 2
                mask |= mask >> 4
                mask |= mask >> 8
                mask |= mask >> 16
                if used >= nw:
                    return pos, used
                v = np.int64(words[used]) & mask
                used += 1
                if v <= rng:
                    out[pos] = v
                    pos += 1
            return pos, used

        _MASKED = masked
    done, used = _MASKED(words, used, bounds, sizes, reps, out, done)
    return int(done), int(used)


def _percentile_interval(values: np.ndarray, confidence: float) -> np.ndarray:
    """arch's two-tailed ``method="percentile"`` interval of each column of ``values``
    (resamples x statistics): ``np.percentile`` at 100 alpha and 100 (1 - alpha), alpha =
    (1 - confidence) / 2, computed as arch computes them."""
    alpha = (1.0 - confidence) / 2
    pct = 100 * np.array([alpha, 1.0 - alpha])
    k = values.shape[1]
    lower = np.zeros(k)
    upper = np.zeros(k)
    for i in range(k):
        lower[i], upper[i] = np.percentile(values[:, i], list(pct))
    return np.vstack((lower, upper))


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's probability of improvement of X over Y on one task: P(X > Y) + P(X = Y)/2
    over every pair of runs (``x``, ``y``: the runs' scores, 1-D)."""
    from rliable import metrics

    load_rliable()
    xa = np.asarray(x, dtype=np.float64).reshape(-1, 1)
    ya = np.asarray(y, dtype=np.float64).reshape(-1, 1)
    return float(metrics.probability_of_improvement(xa, ya))
