"""Tests of the zero-order TSK fuzzy regressor (thesis 5.5-5.7)."""

from __future__ import annotations

import numpy as np
import pytest

from puma_gym.control.fuzzy import MEMBERSHIP_SHAPES, FuzzySystem

LOWER = np.array([[q - 0.5, -0.5] for q in (0.3, -1.0, 0.8, 0.2, 0.8, 0.1)])
UPPER = np.array([[q + 0.5, 0.5] for q in (0.3, -1.0, 0.8, 0.2, 0.8, 0.1)])


@pytest.fixture(params=MEMBERSHIP_SHAPES)
def fuzzy(request: pytest.FixtureRequest) -> FuzzySystem:
    return FuzzySystem(LOWER, UPPER, n_sets=5, shape=request.param)


def test_shapes_and_rule_count(fuzzy: FuzzySystem) -> None:
    assert (fuzzy.n_systems, fuzzy.n_inputs, fuzzy.n_rules) == (6, 2, 25)
    w = fuzzy.regressor(0.5 * (LOWER + UPPER))
    assert w.shape == (6, 25)


def test_regressor_is_a_partition_of_unity(fuzzy: FuzzySystem) -> None:
    rng = np.random.default_rng(0)
    # Inputs inside and far outside the ranges (shoulder sets keep W defined).
    for scale in (0.3, 1.0, 50.0):
        x = 0.5 * (LOWER + UPPER) + scale * rng.standard_normal((6, 2))
        w = fuzzy.regressor(x)
        assert np.all(w >= 0.0)
        np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-12)  # float rounding
        assert np.all(np.isfinite(w))


def test_product_inference_matches_definition(fuzzy: FuzzySystem) -> None:
    """W_k = prod_j mu_j,l_j / sum over rules of the same products (5.5, 5.7)."""
    x = LOWER + np.array([0.37, 0.81]) * (UPPER - LOWER)
    mu0, mu1 = fuzzy.memberships(x, 0), fuzzy.memberships(x, 1)
    alpha = np.einsum("ia,ib->iab", mu0, mu1).reshape(6, -1)  # rule k = (l1, l2), C order
    expected = alpha / alpha.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(fuzzy.regressor(x), expected, rtol=1e-12, atol=1e-15)


def test_membership_placement() -> None:
    fz = FuzzySystem(LOWER, UPPER, n_sets=5, shape="gaussian", crossing=0.5)
    c = fz.centres[0][0]
    np.testing.assert_allclose(c, np.linspace(LOWER[0, 0], UPPER[0, 0], 5))
    x = np.tile(np.array([[0.0, 0.0]]), (6, 1))
    x[0, 0] = 0.5 * (c[1] + c[2])  # midway between two centres: both memberships 0.5
    mu = fz.memberships(x, 0)[0]
    np.testing.assert_allclose(mu[1:3], 0.5, rtol=1e-12)
    tri = FuzzySystem(LOWER, UPPER, shape="triangular")
    np.testing.assert_allclose(tri.memberships(x, 0).sum(axis=1), 1.0, atol=1e-12)  # Ruspini


def test_fast_and_generic_paths_agree() -> None:
    fz = FuzzySystem(LOWER, UPPER, n_sets=(5, 4))  # unequal sets: generic path
    assert fz.n_rules == 20
    x = 0.5 * (LOWER + UPPER) + 0.1
    w = fz.regressor(x)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-12)
    fz5 = FuzzySystem(LOWER, UPPER, n_sets=5)
    w_fast = fz5.regressor(x)
    fz5._uniform = False
    np.testing.assert_allclose(fz5.regressor(x), w_fast, rtol=1e-12, atol=1e-15)


def test_output_is_convex_combination(fuzzy: FuzzySystem) -> None:
    theta = np.random.default_rng(1).uniform(-3.0, 7.0, (6, 25))
    y = fuzzy.output(0.5 * (LOWER + UPPER), theta)
    assert np.all(y <= theta.max(axis=1) + 1e-12) and np.all(y >= theta.min(axis=1) - 1e-12)


def test_from_samples_covers_signal() -> None:
    t = np.linspace(0.0, 8.0, 801)
    q = 0.3 + 0.2 * np.sin(t)[:, None] * np.ones(6)
    samples = np.stack([q, np.gradient(q, t, axis=0)], axis=2)
    fz = FuzzySystem.from_samples(samples, margin=0.1, min_halfwidth=(0.05, 0.05))
    assert np.all(fz.lower <= samples.min(axis=0)) and np.all(fz.upper >= samples.max(axis=0))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"lower": UPPER, "upper": LOWER},
        {"lower": LOWER, "upper": UPPER, "n_sets": 1},
        {"lower": LOWER, "upper": UPPER, "shape": "bell"},
        {"lower": LOWER, "upper": UPPER, "crossing": 1.0},
        {"lower": LOWER, "upper": UPPER[:5]},
    ],
)
def test_bad_construction_raises(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        FuzzySystem(**kwargs)


def test_bad_input_shape_raises(fuzzy: FuzzySystem) -> None:
    with pytest.raises(ValueError, match="shape"):
        fuzzy.regressor(np.zeros((6, 3)))


