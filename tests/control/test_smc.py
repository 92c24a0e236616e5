"""Sliding-mode controllers of chapter 4 (puma_gym/control/smc.py): laws, signs, tracking, bounds.

Closed-loop runs: 0.5 s of the synthetic trajectory of ``test_reference`` on the
AnalyticPlant (dt = 1 ms, thesis friction, 315 N payload known to the nominal model).
"""

from __future__ import annotations

import numpy as np
import pytest

from puma_gym.control.base import Reference
from puma_gym.control.smc import (
    CONTROLLERS,
    REGRESSORS,
    SMC_MDD1,
    SMC_MDD2,
    SMC_MDI1,
    SMC_MDI2,
    regressor,
)
from puma_gym.robot.dynamics import ClosedFormModel
from puma_gym.robot.params import TORQUE_LIMITS, thesis_parameters
from tests.control.test_reference import DT, Q_TEST, closed_loop, reconstructed_trajectory

QD = np.array([0.2, -0.1, 0.3, 0.1, -0.2, 0.05])
QDD = np.array([0.5, -0.4, 0.8, 1.0, -0.6, 0.2])


def reference_at(q_d: np.ndarray, qd_d: np.ndarray, qdd_d: np.ndarray) -> Reference:
    z5 = np.zeros(5)
    return Reference(0.0, z5, z5, z5, q_d, qd_d, qdd_d)


def test_registry_and_thesis_defaults() -> None:
    assert set(CONTROLLERS) == {"smc_mdi1", "smc_mdi2", "smc_mdd1", "smc_mdd2"}
    for name, cls in CONTROLLERS.items():
        assert cls.name == name
    p = thesis_parameters()
    c1, c2, d1, d2 = SMC_MDI1(), SMC_MDI2(), SMC_MDD1(), SMC_MDD2()
    assert np.array_equal(c1.lam, p["smc_mdi1"]["lambda"])
    assert np.array_equal(c1.K, p["smc_mdi1"]["K"])
    assert np.array_equal(c2.eta, np.full(6, p["smc_mdi2"]["eta"]))
    assert np.array_equal(d1.K, p["smc_mdd1"]["K"])
    assert np.array_equal(d2.K, p["smc_mdd2"]["K"])
    assert np.array_equal(d2.eta, p["smc_mdd2"]["eta"])
    assert c1.model.payload == 315.0  # type: ignore[attr-defined]


@pytest.mark.parametrize("switching", ["sign", "sat", "tanh"])
def test_laws_on_the_sliding_surface_are_the_nominal_model(switching: str) -> None:
    """With e = e_dot = 0 (S = 0, sw(0) = 0): MDI gives diag(A0) qdd_d + H0 (4.15) and MDD
    gives (qdd_d + A0^-1 H0) / diag(A0^-1) (4.45), to rounding."""
    model = ClosedFormModel(payload=315.0)
    a0, h0 = model.mass_matrix(Q_TEST), model.bias(Q_TEST, QD)
    ref = reference_at(Q_TEST, QD, QDD)
    mdi = SMC_MDI1(switching=switching)
    mdi.reset()
    assert np.allclose(mdi.compute(Q_TEST, QD, ref, DT), np.diag(a0) * QDD + h0, atol=1e-10)
    mdd = SMC_MDD1(switching=switching)
    mdd.reset()
    a_inv = np.linalg.inv(a0)
    want = (QDD + a_inv @ h0) / np.diag(a_inv)
    assert np.allclose(mdd.compute(Q_TEST, QD, ref, DT), want, atol=1e-9)


@pytest.mark.parametrize("cls", [SMC_MDI1, SMC_MDD1])
def test_switching_term_pushes_toward_the_reference(cls: type) -> None:
    """Sign check with e = q_d - q: a positive error on joint i (S_i > 0) raises tau_i by
    K_i-times-sw(S_i) (times 1/(A0^-1)_ii for MDD) on top of the lambda e_dot term; with
    "sign" the increase is exactly K_i (MDI) or K_i / (A0^-1)_ii (MDD)."""
    ctrl = cls(switching="sign")
    ctrl.reset()
    base = ctrl.compute(Q_TEST, QD, reference_at(Q_TEST, QD, QDD), DT)
    for i in range(6):
        q_d = Q_TEST.copy()
        q_d[i] += 1e-9  # S_i = lambda_i * 1e-9 > 0, v unchanged
        tau = ctrl.compute(Q_TEST, QD, reference_at(q_d, QD, QDD), DT)
        gain = ctrl.K[i]
        if cls is SMC_MDD1:
            gain /= np.linalg.inv(ctrl.model.mass_matrix(Q_TEST))[i, i]
        assert tau[i] - base[i] == pytest.approx(gain, rel=1e-6)


def test_automatic_boundary_layer() -> None:
    """phi_i = K_i dt / (c m_i): inside it the switching torque is c m_i S_i / dt."""
    ctrl = SMC_MDI1()
    ctrl.reset()
    a0 = ctrl.model.mass_matrix(Q_TEST)
    s_small = 1e-5
    q_d = Q_TEST.copy()
    q_d[1] += s_small / ctrl.lam[1]
    base = ctrl.compute(Q_TEST, QD, reference_at(Q_TEST, QD, QDD), DT)
    tau = ctrl.compute(Q_TEST, QD, reference_at(q_d, QD, QDD), DT)
    assert tau[1] - base[1] == pytest.approx(0.5 * a0[1, 1] * s_small / DT, rel=1e-6)
    phi = ctrl.boundary_layer(np.diag(a0), DT)
    assert phi[1] == pytest.approx(4.0 * DT / (0.5 * a0[1, 1]))
    fixed = SMC_MDI1(phi=0.01)
    assert np.array_equal(fixed.boundary_layer(np.diag(a0), DT), np.full(6, 0.01))


# Bounds on 0.5 s of the synthetic trajectory (measured: MDI 0.003 mm / 0.0003 deg,
# MDD 0.044 mm / 0.005 deg): about 3x margin, and 0.1-0.2 mm is the thesis's own order.
BOUNDS = {
    "smc_mdi1": (0.01, 0.002),
    "smc_mdi2": (0.01, 0.002),
    "smc_mdd1": (0.15, 0.02),
    "smc_mdd2": (0.15, 0.02),
}


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_each_law_tracks_a_short_segment(name: str) -> None:
    res = closed_loop(CONTROLLERS[name]())
    pos_bound, ang_bound = BOUNDS[name]
    assert res.pos_mm.max() < pos_bound, res.pos_mm
    assert res.ang_deg.max() < ang_bound, res.ang_deg
    # joint-space errors are small too (joint 6 is in the reference, not the task)
    assert res.joint.max() < 1e-3
    # torques stay in the thesis's range for this load (static -85 N m on joint 2)
    assert res.tau_max[1] < 107.36
    # smooth: the default "sat" layer removes the switching limit cycle (measured < 0.15)
    assert res.chatter.max() < 0.5, res.chatter


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_each_law_tracks_the_reconstructed_trajectory_start(name: str) -> None:
    """First 0.5 s of the reconstructed thesis trajectory from rest (static joint-2 torque
    92 N m with 315 N). Measured: MDI 0.005 mm / 0.001 deg, MDD 0.042 mm / 0.007 deg; the
    start-up transient (Coulomb friction switching on; MDD's decentralised coupling before
    S builds up) peaks at 100 N m (MDI) and 115 N m (MDD) on joint 2 in the first 2 ms."""
    res = closed_loop(CONTROLLERS[name](), trajectory=reconstructed_trajectory())
    pos_bound, ang_bound = (0.02, 0.005) if "mdi" in name else (0.15, 0.03)
    assert res.pos_mm.max() < pos_bound, res.pos_mm
    assert res.ang_deg.max() < ang_bound, res.ang_deg
    assert np.all(res.tau_max < 1.1 * TORQUE_LIMITS), res.tau_max
    assert res.chatter.max() < 0.5


def test_sign_switching_chatters_and_the_layer_removes_it() -> None:
    """MDD1's K = 400 rad/s^2 with sign(): about K / (A0^-1)_ii ~ 1000-3000 N m of switching
    per step in discrete time (SPEC 7); the default boundary layer brings it to < 0.5 N m."""
    sign = closed_loop(SMC_MDD1(switching="sign"), duration=0.1)
    sat = closed_loop(SMC_MDD1(), duration=0.1)
    assert sign.chatter[:3].min() > 100.0
    assert sign.tau_max.max() > 500.0
    assert sat.chatter.max() < 0.5


def test_adaptation_compensates_an_unknown_load_and_theta_stays_bounded() -> None:
    """Plant payload 330 N, nominal 315 N: the 15 N excess (about 5 N m on joint 2) exceeds
    MDI1's K = 4 N m, so MDI1 leaves the boundary layer (measured 0.94 mm over 1 s, 0.5 mm
    over 0.5 s). MDI2 with a fast adaptation (eta = 100) absorbs it (measured 0.024 mm); the
    thesis's eta = 0.13579 helps only slightly (0.67 mm / 1 s). theta never leaves its box."""
    mdi1 = closed_loop(SMC_MDI1(), plant_payload=330.0)
    mdi2 = closed_loop(SMC_MDI2(eta=100.0), plant_payload=330.0)
    assert mdi1.pos_mm.max() > 0.2
    assert mdi2.pos_mm.max() < 0.25 * mdi1.pos_mm.max()
    bound = SMC_MDI2().theta_bound[:, None]
    assert all(np.all(np.abs(th) <= bound + 1e-15) for th in mdi2.thetas)
    assert max(float(np.abs(th).max()) for th in mdi2.thetas) > 0.05  # it did adapt


@pytest.mark.parametrize("cls", [SMC_MDI2, SMC_MDD2])
def test_projection_and_leakage_bound_theta(cls: type) -> None:
    """A huge adaptation gain with a wrong load: every entry stays in [-bound, bound] (the
    projection is active); with leakage the parameters also decay when S = 0."""
    bound = 0.5
    ctrl = cls(eta=1e6, theta_bound=bound)
    res = closed_loop(ctrl, duration=0.1, plant_payload=345.0)
    peak = max(float(np.abs(th).max()) for th in res.thetas)
    assert peak == pytest.approx(bound)
    leaky = cls(eta=0.0, leakage=10.0)
    leaky.reset()
    leaky.theta[:] = 0.1
    ref = reference_at(Q_TEST, QD, QDD)
    for _ in range(100):
        leaky.compute(Q_TEST, QD, ref, DT)
    assert np.allclose(leaky.theta, 0.1 * (1.0 - 10.0 * DT) ** 100)
    leaky.reset()
    assert not leaky.theta.any()


def test_regressors() -> None:
    for kind in REGRESSORS:
        z = regressor(kind, Q_TEST, QD, QDD)
        assert z.shape == (6, 5)
        assert np.all(np.isfinite(z))
    z = regressor("local", Q_TEST, QD, QDD)
    assert np.array_equal(z[:, 4], QDD)
    with pytest.raises(ValueError, match="regressor"):
        SMC_MDI2(regressor="fuzzy")


def test_bad_gains_and_misuse_raise() -> None:
    with pytest.raises(ValueError, match="lam"):
        SMC_MDI1(lam=[750, 750, 750])
    with pytest.raises(ValueError, match="lam"):
        SMC_MDD1(lam=0.0)
    with pytest.raises(ValueError, match="K"):
        SMC_MDD1(K=[400, 400, -400, 20, 20, 20])
    with pytest.raises(ValueError, match="eta"):
        SMC_MDD2(eta=-0.1)
    with pytest.raises(ValueError, match="theta_bound"):
        SMC_MDI2(theta_bound=0.0)
    with pytest.raises(ValueError, match="phi"):
        SMC_MDI1(phi=[0.1, 0.1])
    with pytest.raises(ValueError, match="switching"):
        SMC_MDI1(switching="relay")
    with pytest.raises(ValueError, match="boundary_gain"):
        SMC_MDI1(boundary_gain=2.5)
    with pytest.raises(ValueError, match="leakage"):
        SMC_MDD2(leakage=-1.0)
    with pytest.raises(ValueError, match="nominal_payload"):
        SMC_MDI1(ClosedFormModel(), nominal_payload=300.0)
    ctrl = SMC_MDI1()
    ref = reference_at(Q_TEST, QD, QDD)
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.compute(Q_TEST, QD, ref, DT)
    ctrl.reset()
    with pytest.raises(ValueError, match="dt"):
        ctrl.compute(Q_TEST, QD, ref, 0.0)
    with pytest.raises(ValueError, match="qd"):
        ctrl.compute(Q_TEST, QD[:5], ref, DT)


def test_thesis_mode_self_motion_is_pulled_back_only_if_K_dominates() -> None:
    """Remark 4.1 (thesis mode): qs_dot enters qd_d only; S_i = (qs_i - qd_i) + lambda_i e_i.
    If K_i >= m_i lambda_i |qs_i| (m = a0_ii for MDI, 1 for MDD) the sliding mode holds and
    the joint settles at the offset e = -qs / lambda (SPEC 7). Otherwise the saturated
    switching term balances the velocity term and the joint drifts at
    qs - K / (m lambda): MDI1's K6 = 0.2 N m < a66 lambda6 qs = 0.19 * 75 * 0.3 = 4.3 N m,
    so joint 6 keeps moving at 0.286 rad/s; MDD1's K6 = 20 > 7.5 * 0.3 rad/s^2, so it stops
    at 0.3 / 7.5 = 0.04 rad (measured 0.0405 rad after 0.8 s)."""
    qs = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    mdd = closed_loop(SMC_MDD1(), duration=0.8, qs_dot=qs)
    assert mdd.joint[5] == pytest.approx(0.3 / 7.5, rel=0.03)
    mdi = closed_loop(SMC_MDI1(), duration=0.8, qs_dot=qs)
    drift_rate = 0.3 - 0.2 / (0.19 * 75.0)
    assert mdi.joint[5] == pytest.approx(drift_rate * 0.8, rel=0.05)
    assert mdi.pos_mm.max() < 0.01  # the task is not affected (joint 6 is its null space)
