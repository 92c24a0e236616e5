"""The compiled CASIF1/CASIF2 kernel (puma_gym.fast._casif) equals the numpy reference
(puma_gym.control.casif) per step and over whole closed-loop rollouts.

Per step the kernel evaluates the numpy code's expressions, two of them in another way (the
Gaussians by its own vectorised exponential, within 1 ulp of ``np.exp``; the normalisation by
one reciprocal per input), so the torques, S and the whole adaptive state agree to rounding:
``close`` of ``tests/fast/test_kernels`` (rtol 1e-9 of the largest entry, atol 1e-12), the
tolerance of every SMC agreement test in ``tests/fast``. (Measured: a few ulps per step,
~1e-15 relative; the tolerance leaves room for the adaptation to carry them along.)
"""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("numba")

import baselines  # noqa: E402
from puma_gym.control.base import Reference  # noqa: E402
from puma_gym.control.casif import CASIF1, CASIF2  # noqa: E402
from puma_gym.control.fuzzy import FuzzySystem  # noqa: E402
from puma_gym.fast import _casif  # noqa: E402
from puma_gym.fast.pieces import (  # noqa: E402
    CTRL_CASIF,
    ControllerPack,
    controller_supported,
    fast_controller,
)
from tests.fast.test_kernels import close  # noqa: E402

DT = 1e-3
AVOIDANCE = ("none", "repulsive_forces", "repulsive_torques", "repulsive_velocity")
Q_D0 = np.array([0.3, -0.8, 0.4, 0.2, 0.7, -0.1])

_FUZZY = FuzzySystem(
    np.stack([Q_D0 - 1.0, -np.ones(6)], axis=1), np.stack([Q_D0 + 1.2, np.ones(6)], axis=1),
    n_sets=(3, 4), crossing=0.3,
)
CONFIGS = [
    (CASIF1, {}),
    (CASIF2, {}),
    (CASIF1, {"switching": "sign", "d0": 0.0, "theta0": 2.0}),
    (CASIF2, {"switching": "tanh", "repair": "none", "eps0": 5.0}),
    (CASIF1, {"membership": "triangular", "n_sets": 3, "leakage": 0.5}),
    (CASIF2, {"bound": "none", "leakage": 2.0, "theta0": [1, 2, 3, 4, 5, 6]}),
    (CASIF1, {"q_range": np.stack([Q_D0 - 2, Q_D0 + 1], 1), "qd_range": [[-2, 1]] * 6}),
    (CASIF2, {"fuzzy": _FUZZY, "n_sets": 7}),
    # a tight consequent bound: the projection clips on most steps
    (CASIF1, {"theta_max": 0.05, "eta": 50.0}),
    (CASIF2, {"theta_max": [0.05, 1, 1, 1, 1, 1], "eta": 50.0, "sigma": 80.0}),
]


def _ref(t: float, q_d: np.ndarray, qd_d: np.ndarray) -> Reference:
    z = np.zeros(6)
    return Reference(t, z[:5], z[:5], z[:5], q_d, qd_d, z)


def _pair(cls, kw):
    a = cls(**kw)
    b = cls(**kw)
    assert controller_supported(b) and ControllerPack(b).kind == CTRL_CASIF
    return a, b, fast_controller(b)


def _assert_same(a, b, k):
    assert close(a.kernel_state, b.kernel_state), (k, np.argwhere(
        np.abs(a.kernel_state - b.kernel_state) > 1e-12))
    for key, val in a.adaptive_state().items():
        assert close(val, b.adaptive_state()[key]), (k, key)


def test_exp_nonpositive_is_within_one_ulp_of_numpy():
    """The kernel's exponential against ``np.exp``: within 1 ulp (its range reduction and
    degree-13 polynomial are accurate to ~2e-17 relative, then one rounding of the product
    by 2^n) on every magnitude a membership can take, exact at 0, 0 where e^x is subnormal
    (below -708), NaN for NaN; in place it is slower (a scalar loop), not wrong."""
    rng = np.random.default_rng(5)
    x = np.concatenate([
        -rng.uniform(0.0, 708.0, 200_000), -rng.uniform(0.0, 2.0, 100_000),
        -np.logspace(-300, 2.85, 2000), [0.0, -0.0, -1e-300, -0.5 * np.log(2.0), -708.0],
    ])
    out = np.empty_like(x)
    _casif.exp_nonpositive(x, out, np.empty(x.size, dtype=np.int64))
    ref = np.exp(x)
    assert np.all(np.abs(out - ref) <= np.spacing(ref)), np.max(np.abs(out - ref) / np.spacing(ref))
    assert out[-5] == 1.0 and out[-4] == 1.0
    special = np.array([-708.5, -745.2, -1e5, -np.inf, np.nan])
    res = np.empty(5)
    _casif.exp_nonpositive(special, res, np.empty(5, dtype=np.int64))
    assert np.array_equal(res[:4], np.zeros(4)) and np.isnan(res[4])
    inplace = x[:100].copy()
    _casif.exp_nonpositive(inplace, inplace, np.empty(100, dtype=np.int64))
    assert np.array_equal(inplace, out[:100])


@pytest.mark.parametrize("crossing", [1e-150, 1e-165, 1e-300])
@pytest.mark.parametrize("cls", [CASIF1, CASIF2])
def test_kernel_equals_numpy_with_nearly_disjoint_sets(cls, crossing):
    """Sets so narrow that every membership of an input midway between two centres is near
    or below the subnormals (e^-z^2 with z^2 > 700): the kernel's fast normalisation (one
    reciprocal of the sum) would overflow there, so it takes the reference's arithmetic and
    stays finite and equal to numpy (a review found NaN and ZeroDivisionError before)."""
    fz = FuzzySystem(
        np.stack([Q_D0 - 1.0, -np.ones(6)], axis=1), np.stack([Q_D0 + 1.0, np.ones(6)], axis=1),
        n_sets=(5, 5), crossing=crossing,
    )
    a, b, fb = _pair(cls, {"fuzzy": fz})
    ref = _ref(0.0, Q_D0, np.zeros(6))
    q = Q_D0 - 1.0 + 0.25  # midway between the first two centres (spacing 0.5)
    qd = np.full(6, -0.75)
    with np.errstate(all="ignore"):
        for k in range(3):
            ta = a.compute(q, qd, ref, DT)
            tb = fb.compute(q, qd, ref, DT)
            assert np.all(np.isfinite(tb)) and close(ta, tb), (k, ta, tb)
            _assert_same(a, b, k)


@pytest.mark.parametrize(("cls", "kw"), CONFIGS)
def test_kernel_equals_numpy_on_random_states(cls, kw):
    """Random states around a moving reference (inputs inside and outside the fuzzy ranges:
    the shoulder sets), over 400 steps so that the adaptation and its bounds act."""
    rng = np.random.default_rng(11)
    a, b, fb = _pair(cls, kw)
    for k in range(400):
        q_d = Q_D0 + 0.3 * np.sin(0.01 * k + np.arange(6))
        qd_d = 0.3 * np.cos(0.01 * k + np.arange(6))
        q = q_d + rng.normal(size=6) * (1e-3 if k % 5 else 0.5)
        qd = qd_d + rng.normal(size=6) * (0.05 if k % 7 else 2.0)
        ref = _ref(k * DT, q_d, qd_d)
        ta = a.compute(q, qd, ref, DT)
        tb = fb.compute(q, qd, ref, DT)
        assert close(ta, tb), (k, ta, tb)
        assert close(a.last_s, b.last_s), k
        _assert_same(a, b, k)
    if kw.get("theta_max") is not None:  # the clipping branch ran
        assert np.abs(a.theta[0]).max() == pytest.approx(0.05)


@pytest.mark.parametrize(("cls", "kw"), CONFIGS[:4])
def test_kernel_equals_numpy_on_edge_states(cls, kw):
    """The law's non-smooth points: S exactly 0 (sign(0) = 0), inputs exactly on a set
    centre, on the outermost centres and far beyond them (shoulders: W constant), huge |S|
    (every gain at its bound at once), qd exactly 0."""
    a, b, fb = _pair(cls, kw)
    ref = _ref(0.0, Q_D0, np.zeros(6))
    a.compute(Q_D0, np.zeros(6), ref, DT)  # builds the anchored sets
    fb.compute(Q_D0, np.zeros(6), ref, DT)
    c_q = a.fuzzy.centres[0]  # (6, m)
    states = [
        (Q_D0, np.zeros(6)),  # S = 0
        (c_q[:, 1], np.zeros(6)),  # on a centre
        (c_q[:, -1], np.full(6, a.qd_halfwidth)),  # on the outer centres
        (c_q[:, 0] - 50.0, np.full(6, -1e3)),  # far outside: shoulders, huge S
        (Q_D0 + 1e-15, np.zeros(6)),  # S ~ -1e-12
    ]
    for k in range(3):
        for j, (q, qd) in enumerate(states):
            ta = a.compute(q, qd, ref, DT)
            tb = fb.compute(q, qd, ref, DT)
            assert close(ta, tb), (k, j, ta, tb)
            _assert_same(a, b, (k, j))


@pytest.mark.parametrize("cls", [CASIF1, CASIF2])
def test_backends_hand_over_the_adaptive_state(cls):
    """The numpy controller's parameters are views of ``kernel_state``: a compiled step
    followed by numpy steps (the fuzzy system the kernel built is adopted, not rebuilt)
    equals numpy all along; reset and pickling keep the views bound."""
    rng = np.random.default_rng(2)
    a = cls()
    b = cls()
    fb = fast_controller(b)
    for k in range(40):
        q_d = Q_D0 + 0.01 * k
        q, qd = q_d + rng.normal(size=6) * 1e-3, rng.normal(size=6) * 0.05
        ref = _ref(k * DT, q_d, np.zeros(6))
        ta = a.compute(q, qd, ref, DT)
        tb = (fb if k < 20 else b).compute(q, qd, ref, DT)  # compiled, then numpy
        assert close(ta, tb), k
        _assert_same(a, b, k)
    assert b.fuzzy is not None and close(b.fuzzy.centres[0], a.fuzzy.centres[0])
    c = pickle.loads(pickle.dumps(b))
    assert np.shares_memory(c.theta, c.kernel_state)
    sw = c.d if cls is CASIF1 else c.eps
    assert np.shares_memory(sw, c.kernel_state)
    c.reset()  # the parameters are re-initialised when the next step builds the sets
    assert c.fuzzy is None and c.kernel_state[0, _casif.JOINT_LAYOUT.offset["BUILT"]] == 0.0
    fresh = cls()
    ref = _ref(0.0, Q_D0, np.zeros(6))
    assert close(fast_controller(c).compute(Q_D0, qd, ref, DT), fresh.compute(Q_D0, qd, ref, DT))
    _assert_same(c, fresh, "after reset")


def test_more_sets_than_the_kernel_holds_stay_numpy():
    ctrl = CASIF1(n_sets=_casif.MAX_SETS + 1)
    assert not controller_supported(ctrl)
    stack = baselines.make_stack("casif1", n_sets=_casif.MAX_SETS + 1)
    assert stack.backend == "compiled" and stack._kernel.cpack.kind == 0  # numpy around it


@pytest.mark.parametrize("controller", ["casif1", "casif2"])
def test_compiled_stack_runs_casif_in_the_kernel(controller):
    stack = baselines.make_stack(controller, "repulsive_velocity")
    assert stack._kernel.cpack.kind == CTRL_CASIF
    q0 = stack.reference.reset().q_d
    stack.reset(q0)
    out = stack.step(0.0, q0, np.zeros(6), DT)
    assert np.all(np.isfinite(out.tau_cmd))
    assert np.shares_memory(stack.controller.last_s, stack._kernel.out) is False


# ------------------------------------------------------------------ whole rollouts
def _rollout(controller: str, avoidance: str, backend: str, seconds: float):
    env = gym.make("Puma560Avoid-v0", plant="analytic", payload=250.0)
    pol = baselines.make(controller, avoidance=avoidance, backend=backend)
    obs, _ = env.reset(seed=0)
    pol.reset(seed=0)
    rows = []
    for _ in range(int(round(seconds / env.unwrapped.control_dt))):
        action, _ = pol.predict(obs)
        obs, _, term, trunc, info = env.step(action)
        rows.append(np.concatenate([action, obs, [info["clearance"]]]))
        if term or trunc:
            break
    env.close()
    return np.array(rows)


ROLLOUT_ATOL = 1e-9
"""Absolute tolerance on actions (torque / limit) and scaled observations over a rollout:
the tolerance of the SMC stack's rollout test (tests/envs/test_fast_measure.py, 1e-9). The
CASIF kernel itself gives the numpy bits; the compiled reference (IK, Jacobians, method 3)
differs from the numpy one by rounding, which the loop feeds back through the plant and the
observation scales by 1e4 (errors in units of 1e-4 m): measured over the 8 s, at most
2.2e-11 (casif1) and 3.3e-11 (casif2); 1e-9 keeps a factor 30 of margin and still
separates rounding from a modelling difference (>= 1e-6)."""


@pytest.mark.slow
@pytest.mark.parametrize("avoidance", AVOIDANCE)
@pytest.mark.parametrize("controller", ["casif1", "casif2"])
def test_whole_rollout_compiled_equals_numpy(controller, avoidance):
    """8 s thesis episodes on the analytic plant (the thesis tables' CASIF cells' setting)."""
    a = _rollout(controller, avoidance, "numpy", 8.0)
    b = _rollout(controller, avoidance, "compiled", 8.0)
    assert a.shape == b.shape and a.shape[0] >= 7999
    np.testing.assert_allclose(b, a, rtol=0, atol=ROLLOUT_ATOL)


@pytest.mark.parametrize("controller", ["casif1", "casif2"])
def test_short_rollout_compiled_equals_numpy(controller):
    """The default-suite slice of the rollout test above: 0.3 s with method 3."""
    a = _rollout(controller, "repulsive_velocity", "numpy", 0.3)
    b = _rollout(controller, "repulsive_velocity", "compiled", 0.3)
    np.testing.assert_allclose(b, a, rtol=0, atol=ROLLOUT_ATOL)
