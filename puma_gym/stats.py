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
    """
    arrays = [np.asarray(s, dtype=np.float64)[:, None] for s in strata]
    if not arrays or any(a.shape[0] == 0 for a in arrays):
        raise ValueError("tier_bootstrap needs at least one non-empty stratum")
    return _seeded_estimates(arrays, statistic, reps, seed, confidence)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> float:
    """rliable's probability of improvement of X over Y on one task: P(X > Y) + P(X = Y)/2
    over every pair of runs (``x``, ``y``: the runs' scores, 1-D)."""
    from rliable import metrics

    load_rliable()
    xa = np.asarray(x, dtype=np.float64).reshape(-1, 1)
    ya = np.asarray(y, dtype=np.float64).reshape(-1, 1)
    return float(metrics.probability_of_improvement(xa, ya))
