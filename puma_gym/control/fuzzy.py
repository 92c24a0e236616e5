"""Zero-order Takagi-Sugeno-Kang (TSK) fuzzy systems for the CASIF laws (thesis ch. 5).

What the thesis fixes (eqs. 5.3-5.7, after Wang 1993 and Chekireb 2003)
-----------------------------------------------------------------------
* One fuzzy system per joint i ("sous-systeme (i)"), a function of the joint's own state
  vector ``X_i = [x_i, x_i_dot]`` = (q_i, qd_i) (rad, rad/s): relative degree r_i = 2, so
  ``X_i = [x_i ... x_i^(r_i - 1)]`` (ch. 2, 3.2) has two components.
* Each input x_ij is described by m_ij fuzzy sets A_ij^1 .. A_ij^m_ij with membership
  functions mu_A(x_ij); the rule base is the full grid, M_i = prod_j m_ij rules.
* Product inference: the firing strength of rule k is
  ``alpha_ik = prod_j mu_{A_ij^{l_j}}(x_ij)`` (5.7).
* The regressor is the vector of normalised firing strengths
  ``W_i = [alpha_i1, ..., alpha_iM] / sum_k alpha_ik`` (5.5); the output is ``W_i^T theta_i``
  with theta_i the M_i rule consequents (constants: zero order, 5.6).

What the thesis does not give (decided here, see docs/notes/controller_decisions_casif.md)
----------------------------------------------------------------------------------------
* Shape, number and placement of the membership functions. Default: 5 Gaussian sets per
  input, centres evenly spaced over the signal range, width such that neighbouring sets
  cross at membership 0.5; the two outermost sets are shoulders (the input is clipped to
  the outermost centres, so W stays well defined and constant outside the range).
  Triangular sets (a Ruspini partition: memberships sum to 1) are the alternative.

Because the rule grid is a Cartesian product and inference is a product, the
normalisation factorises: ``W_i = outer(mu_i1 / sum mu_i1, mu_i2 / sum mu_i2)`` flattened.
Evaluation is vectorised across joints (one call for all six joints).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["MEMBERSHIP_SHAPES", "FuzzySystem", "gaussian_width_factor", "centre_grid"]

MEMBERSHIP_SHAPES = ("gaussian", "triangular")
"""Available membership-function shapes."""


def gaussian_width_factor(crossing: float) -> float:
    """``spacing / sigma`` of Gaussian sets whose neighbours cross at membership ``crossing``:
    ``2 sqrt(2 ln(1/crossing))`` (dimensionless; the compiled CASIF kernel reads it too)."""
    return float(2.0 * np.sqrt(2.0 * np.log(1.0 / float(crossing))))


def centre_grid(n_sets: int) -> NDArray[np.float64]:
    """Relative positions in [0, 1] of ``n_sets`` evenly spaced centres (both ends included):
    centre k = lower + (upper - lower) * grid[k]."""
    return np.linspace(0.0, 1.0, int(n_sets))


class FuzzySystem:
    """A bank of zero-order TSK fuzzy systems, one per joint, sharing a rule structure.

    Parameters
    ----------
    lower, upper
        Input ranges, shape (n_systems, n_inputs) (units of the inputs, e.g. rad and
        rad/s). Centres are spaced evenly from ``lower`` to ``upper`` (both included);
        ``upper > lower`` strictly. A 1-D array is read as n_inputs = 1.
    n_sets
        Fuzzy sets per input (int >= 2, or one int per input). Default 5 (so 25 rules for
        two inputs).
    shape
        ``"gaussian"`` (default) or ``"triangular"``.
    crossing
        Gaussian only: membership value (in (0, 1)) at which neighbouring sets cross,
        which fixes the width: ``sigma = spacing / (2 sqrt(2 ln(1/crossing)))``.
        Default 0.5.

    Attributes
    ----------
    n_systems, n_inputs, n_rules
        Number of systems (joints), inputs per system, rules per system (prod n_sets).
    centres
        Tuple over inputs of arrays (n_systems, n_sets[j]) of set centres.
    """

    def __init__(
        self,
        lower: ArrayLike,
        upper: ArrayLike,
        n_sets: int | Sequence[int] = 5,
        shape: str = "gaussian",
        crossing: float = 0.5,
    ) -> None:
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        if lo.ndim == 1:
            lo, hi = lo[:, None], hi[:, None]
        if lo.ndim != 2 or lo.shape != hi.shape:
            raise ValueError(
                f"lower and upper must have the same shape (n_systems, n_inputs), "
                f"got {lo.shape} and {hi.shape}"
            )
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError("lower and upper must be finite")
        if np.any(hi <= lo):
            raise ValueError(f"upper must exceed lower everywhere, got lower={lo}, upper={hi}")
        if shape not in MEMBERSHIP_SHAPES:
            raise ValueError(f"shape must be one of {MEMBERSHIP_SHAPES}, got {shape!r}")
        if not 0.0 < float(crossing) < 1.0:
            raise ValueError(f"crossing must be in (0, 1), got {crossing!r}")
        n_in = lo.shape[1]
        sets = np.broadcast_to(np.asarray(n_sets, dtype=int), (n_in,)).copy()
        if np.any(sets < 2):
            raise ValueError(f"n_sets must be >= 2 for every input, got {n_sets!r}")

        self.n_systems: int = lo.shape[0]
        self.n_inputs: int = n_in
        self.n_sets: tuple[int, ...] = tuple(int(m) for m in sets)
        self.n_rules: int = int(np.prod(sets))
        self.shape: str = shape
        self.crossing: float = float(crossing)
        self.lower = lo.copy()
        self.upper = hi.copy()

        grid = [centre_grid(m) for m in self.n_sets]
        self.centres: tuple[NDArray[np.float64], ...] = tuple(
            lo[:, j, None] + (hi[:, j] - lo[:, j])[:, None] * grid[j][None, :] for j in range(n_in)
        )
        spacing = [(hi[:, j] - lo[:, j]) / (self.n_sets[j] - 1) for j in range(n_in)]
        if shape == "gaussian":
            # z = (x - c) / (sqrt(2) sigma), mu = exp(-z^2), sigma = spacing / width_factor.
            width_factor = gaussian_width_factor(self.crossing)
            self._inv_scale = tuple((width_factor / (np.sqrt(2.0) * s))[:, None] for s in spacing)
        else:
            # z = (x - c) / spacing, mu = max(0, 1 - |z|).
            self._inv_scale = tuple((1.0 / s)[:, None] for s in spacing)
        # Fast path (all inputs with the same number of sets): stacked arrays.
        self._uniform = len(set(self.n_sets)) == 1
        if self._uniform:
            self._c = np.stack(self.centres, axis=1)  # (n_systems, n_inputs, m)
            self._inv = np.stack(self._inv_scale, axis=1)  # (n_systems, n_inputs, 1)
            self._cmin = self._c[:, :, 0].copy()
            self._cmax = self._c[:, :, -1].copy()

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_samples(
        cls,
        samples: ArrayLike,
        n_sets: int | Sequence[int] = 5,
        shape: str = "gaussian",
        margin: float = 0.1,
        min_halfwidth: float | Sequence[float] = 0.05,
        crossing: float = 0.5,
    ) -> FuzzySystem:
        """Fit the input ranges to signal samples, shape (n_samples, n_systems, n_inputs).

        Range = [min, max] over the samples, widened by ``margin`` (fraction of the span)
        on each side, and to at least ``min_halfwidth`` (input units; scalar or one per
        input) around the midpoint, so a nearly constant signal still gets distinct sets.
        """
        x = np.asarray(samples, dtype=np.float64)
        if x.ndim != 3:
            raise ValueError(
                f"samples must have shape (n_samples, n_systems, n_inputs), got {x.shape}"
            )
        lo, hi = x.min(axis=0), x.max(axis=0)
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * (1.0 + 2.0 * float(margin))
        half = np.maximum(half, np.broadcast_to(np.asarray(min_halfwidth, float), (x.shape[2],)))
        return cls(mid - half, mid + half, n_sets=n_sets, shape=shape, crossing=crossing)

    # ------------------------------------------------------------------ evaluation
    def memberships(self, x: NDArray[np.float64], j: int) -> NDArray[np.float64]:
        """Membership degrees of input ``j`` for every system: (n_systems, n_sets[j]) in [0, 1].

        ``x`` has shape (n_systems, n_inputs). The input is clipped to the outermost
        centres (shoulder sets).
        """
        c = self.centres[j]
        xj = np.clip(x[:, j], c[:, 0], c[:, -1])[:, None]
        z = (xj - c) * self._inv_scale[j]
        if self.shape == "gaussian":
            return np.exp(-(z * z))
        return np.maximum(0.0, 1.0 - np.abs(z))

    def regressor(self, x: ArrayLike) -> NDArray[np.float64]:
        """Normalised firing strengths W (5.5), shape (n_systems, n_rules).

        ``x``: inputs, shape (n_systems, n_inputs). Every row is non-negative and sums to 1.
        Rule k enumerates the set indices (l_1, ..., l_n) in C order (last input fastest).
        """
        xa = np.asarray(x, dtype=np.float64)
        if xa.shape != (self.n_systems, self.n_inputs):
            raise ValueError(
                f"x must have shape ({self.n_systems}, {self.n_inputs}), got {xa.shape}"
            )
        n = self.n_systems
        if self._uniform:
            xc = np.minimum(np.maximum(xa, self._cmin), self._cmax)
            z = (xc[:, :, None] - self._c) * self._inv
            if self.shape == "gaussian":
                mu = np.exp(-(z * z))
            else:
                mu = np.maximum(1.0 - np.abs(z), 0.0)
            mu /= mu.sum(axis=2, keepdims=True)
            if self.n_inputs == 2:
                return (mu[:, 0, :, None] * mu[:, 1, None, :]).reshape(n, -1)
            w = mu[:, 0, :]
            for j in range(1, self.n_inputs):
                w = (w[:, :, None] * mu[:, j, None, :]).reshape(n, -1)
            return w
        w = self.memberships(xa, 0)
        w = w / w.sum(axis=1, keepdims=True)
        for j in range(1, self.n_inputs):
            mu_j = self.memberships(xa, j)
            mu_j = mu_j / mu_j.sum(axis=1, keepdims=True)
            w = (w[:, :, None] * mu_j[:, None, :]).reshape(n, -1)
        return w

    def output(self, x: ArrayLike, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Fuzzy outputs ``W_i(x_i)^T theta_i`` for all systems, shape (n_systems,).

        ``theta``: rule consequents, shape (n_systems, n_rules), output units.
        """
        return np.einsum("ik,ik->i", self.regressor(x), theta)

    def __repr__(self) -> str:
        return (
            f"FuzzySystem(n_systems={self.n_systems}, n_inputs={self.n_inputs}, "
            f"n_sets={self.n_sets}, shape={self.shape!r})"
        )
