"""The compiled N-env step's own pieces: the plant RK4 against the numpy plant, the buffer
layouts numpy and numba share. (Whole rollouts of the batched env against N single envs:
``tests/envs/test_batched.py``.)"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from numba import njit  # noqa: E402

from puma_gym.fast import _batch, _stack  # noqa: E402
from puma_gym.fast.layout import Layout  # noqa: E402
from puma_gym.plant.analytic_plant import AnalyticPlant  # noqa: E402
from puma_gym.robot.dynamics import ClosedFormModel  # noqa: E402


def _mp(model: ClosedFormModel) -> np.ndarray:
    from puma_gym.fast.pieces import _model_params

    mp = _model_params(model)
    assert mp is not None
    return mp


@pytest.mark.parametrize("substeps", [1, 3])
def test_rk4_equals_the_analytic_plant(substeps):
    """Random states, torques and plant parameters (mismatch scales, payload): the compiled
    RK4 gives the numpy plant's next state. Tolerance 1e-14 relative: the same expressions
    in the same order (measured: bitwise equal on this machine), margin for a compiler
    that contracts a multiply-add."""
    rng = np.random.default_rng(0)
    out = np.empty(12)
    for _ in range(40):
        q = rng.uniform(-3, 3, 6)
        qd = rng.uniform(-2, 2, 6)
        qd[rng.integers(0, 3)] = 0.0  # friction is exactly 0 at qd == 0
        tau = rng.uniform(-50, 50, 6)
        ks, fs, w = rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5), rng.uniform(0, 400)
        plant = AnalyticPlant(payload=w, substeps=substeps)
        plant.set_mismatch(ks, fs)
        plant.reset(q, qd)
        plant.step(tau)
        x = np.concatenate([q, qd])
        assert _batch.rk4(x, tau, 1e-3 / substeps, substeps, _mp(plant.model), out)
        np.testing.assert_allclose(out[:6], plant.q, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(out[6:], plant.qd, rtol=1e-14, atol=1e-13)


def test_rk4_reports_a_non_positive_definite_mass_matrix():
    """A NaN (or non-positive) inertia scale: mass_solve fails, rk4 returns False (the
    batched env's divergence), and the state buffer is not written."""
    mp = _mp(ClosedFormModel())
    out = np.full(12, 7.0)
    for bad in (np.nan, -1.0):
        mp[0] = bad
        assert not _batch.rk4(np.zeros(12), np.zeros(6), 1e-3, 1, mp, out)
        assert np.all(out == 7.0)


def test_layout_offsets_are_consecutive_and_shared_with_numba():
    lay = Layout("T", [("A", 3), ("B", 1), ("C", 5)])
    assert (lay.at.A, lay.at.B, lay.at.C, lay.at.SIZE) == (0, 3, 4, 9)
    assert lay.slice("C") == slice(4, 9) and lay.offset["B"] == 3
    buf = lay.zeros()
    lay.view(buf, "C")[:] = 1.0
    assert buf.tolist() == [0.0] * 4 + [1.0] * 5
    at = lay.at

    @njit
    def write_b(x):
        x[at.B] = 2.0
        return at.SIZE

    assert write_b(buf) == 9 and buf[3] == 2.0
    with pytest.raises(ValueError, match="duplicate"):
        Layout("T", [("A", 1), ("A", 2)])
    with pytest.raises(ValueError, match="width"):
        Layout("T", [("A", 0)])


def test_stack_layouts_match_the_pieces_they_pack():
    """The int/float packs of the control stack have room for exactly the pieces'
    arrays (a change of a piece's size must change the layout, not overflow it)."""
    from puma_gym.fast import _ref
    from puma_gym.fast.pieces import AvoidancePack, ControllerPack

    il, fl = _stack.II_LAYOUT, _stack.FF_LAYOUT
    from puma_gym.avoidance import NoAvoidance
    from puma_gym.task.obstacle import Obstacle

    cp = ControllerPack(None)
    ap = AvoidancePack(NoAvoidance(Obstacle(np.zeros(3), 0.1)))
    assert (il.widths["CI"], fl.widths["CP"], fl.widths["MP"]) == (
        cp.ci.size, cp.cp.size, cp.mp.size
    )
    assert fl.widths["AP"] == ap.ap.size
    assert _stack.OUT_LAYOUT.size == _stack.OUT
    assert _stack.OUT_LAYOUT.widths["X_D"] + 2 * 5 + 3 * 6 == _ref.O_QDD + 6 - _ref.O_XD


def test_action_status_agrees_with_numpy():
    """The env's one-pass action check against numpy's: in [-1, 1] (the bounds and -0.0
    included), finite beyond it, not finite (NaN, +-inf, wherever it sits)."""
    rng = np.random.default_rng(1)
    cases = [np.zeros((4, 6)), np.full((4, 6), -0.0), np.full((4, 6), 1.0), -np.ones((4, 6))]
    for _ in range(200):
        a = rng.uniform(-1.0, 1.0, (rng.integers(1, 70), 6))
        r = rng.random()
        if r < 0.3:
            a.flat[rng.integers(a.size)] = rng.choice([1.0 + 1e-15, -1.0 - 1e-15, 5.0, -1e300])
        elif r < 0.6:
            a.flat[rng.integers(a.size)] = rng.choice([np.nan, np.inf, -np.inf])
            if rng.random() < 0.5:
                a.flat[rng.integers(a.size)] = 2.0  # beyond, before or after the NaN
        cases.append(a)
    for a in cases:
        if not np.isfinite(a).all():
            want = _batch.ACTIONS_NOT_FINITE
        elif (np.abs(a) > 1.0).any():
            want = _batch.ACTIONS_BEYOND
        else:
            want = _batch.ACTIONS_IN_RANGE
        assert _batch.action_status(a) == want, a
