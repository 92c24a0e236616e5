"""Tests of the analytic (closed-form, RK4) plant: contract of plant/base.py, integration
accuracy, energy behaviour, determinism, divergence handling and the mismatch hook."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from puma_gym.plant.analytic_plant import AnalyticPlant
from puma_gym.plant.base import Plant, PlantDiverged
from puma_gym.robot import dynamics as dyn
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH

Vec = NDArray[np.float64]
Q0 = np.array([0.1, 0.5, -0.3, 0.2, 0.4, 0.1])
QD0 = np.array([0.8, -0.6, 1.0, 2.0, -1.5, 3.0])


def _kinetic(q: Vec, qd: Vec) -> float:
    return 0.5 * float(qd @ dyn.mass_matrix(q) @ qd)


def test_is_a_plant_with_contract_attributes() -> None:
    plant = AnalyticPlant(dt=2e-3, payload=310.0, tool_length=0.1, friction=False)
    assert isinstance(plant, Plant)
    assert plant.backend == "analytic"
    assert (plant.dt, plant.payload, plant.tool_length, plant.friction) == (2e-3, 310.0, 0.1, False)
    assert plant.diverged is False
    assert isinstance(plant.model, dyn.ClosedFormModel)
    assert plant.model.payload == 310.0 and plant.model.friction is False
    plant.reset(Q0)
    assert plant.t == 0.0
    np.testing.assert_array_equal(plant.q, Q0)
    np.testing.assert_array_equal(plant.qd, np.zeros(6))  # qd defaults to zero
    q = plant.q
    q[0] = 99.0  # properties are copies
    assert plant.q[0] == Q0[0]
    for _ in range(5):
        plant.step(np.zeros(6))
    assert plant.t == pytest.approx(5 * 2e-3, abs=1e-15)  # n * dt, no accumulated rounding


def test_default_plant_matches_make_plant_defaults() -> None:
    plant = AnalyticPlant()
    assert (plant.dt, plant.payload, plant.tool_length, plant.friction) == (
        1e-3,
        0.0,
        DEFAULT_TOOL_LENGTH,
        True,
    )


def test_holding_torque_keeps_the_arm_still() -> None:
    """tau = G + G_load at rest: qdd = 0, so the state must not move (friction is 0 at rest)."""
    model = dyn.ClosedFormModel(payload=310.0)
    plant = AnalyticPlant(payload=310.0)
    plant.reset(Q0)
    tau = model.gravity(Q0)
    for _ in range(200):
        plant.step(tau)
    # Residual acceleration = rounding of A^-1 (tau - G) ~ 1e-15 rad/s^2 over 0.2 s.
    np.testing.assert_allclose(plant.q, Q0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.qd, 0.0, rtol=0, atol=1e-12)


def test_one_step_matches_taylor_expansion() -> None:
    """q(dt) = q + dt qd + dt^2/2 qdd + O(dt^3): a check of the wiring of RK4 to the model."""
    plant = AnalyticPlant(dt=1e-3, payload=250.0, friction=False)
    plant.reset(Q0, QD0)
    tau = np.array([5.0, -20.0, 10.0, 1.0, -1.0, 0.5])
    qdd = dyn.forward_dynamics(Q0, QD0, tau, payload=250.0, friction=False)
    plant.step(tau)
    # Third-order term dt^3/6 * dddq with |dddq| ~ 1e2 rad/s^3 here: ~2e-8 rad.
    np.testing.assert_allclose(plant.q, Q0 + 1e-3 * QD0 + 0.5e-6 * qdd, rtol=0, atol=1e-7)
    # Second-order term of qd: dt^2/2 * dddq ~ 5e-5 rad/s.
    np.testing.assert_allclose(plant.qd, QD0 + 1e-3 * qdd, rtol=0, atol=2e-4)


def _run(plant: AnalyticPlant, n: int, tau: Vec, q0: Vec = Q0, qd0: Vec = QD0) -> Vec:
    plant.reset(q0, qd0)
    for _ in range(n):
        plant.step(tau)
    return np.concatenate([plant.q, plant.qd])


def test_rk4_is_fourth_order() -> None:
    """Error of dt = 0.02 vs dt = 0.01 (substeps 1 vs 2) against a fine reference: ratio
    ~2^4 = 16 for a 4th-order method; accept 10..24 (higher-order terms at this coarse
    step), which rejects 2nd order (ratio 4) and a mis-weighted RK (ratio 2-8)."""
    tau = np.array([3.0, -10.0, 5.0, 0.5, -0.2, 0.1])
    model = dyn.ClosedFormModel(friction=False)  # friction's kink at qd = 0 breaks smoothness
    ref = _run(AnalyticPlant(dt=0.02, model=model, substeps=64), 25, tau)
    e1 = np.abs(_run(AnalyticPlant(dt=0.02, model=model, substeps=1), 25, tau) - ref).max()
    e2 = np.abs(_run(AnalyticPlant(dt=0.02, model=model, substeps=2), 25, tau) - ref).max()
    assert 10.0 < e1 / e2 < 24.0, (e1, e2)


def test_kinetic_energy_conserved_without_gravity_friction_torque() -> None:
    """Energy conservation over 8 s at dt = 1 ms, gravity OFF.

    G of the closed form is not an exact gradient (tests/robot/test_dynamics.py), so
    "kinetic + potential" is not conserved by the true dynamics with gravity on; with
    gravity off (gravity_scale = 0), no friction, no torque, no payload, the kinetic
    energy 1/2 qd^T A qd is an exact invariant (Adot - 2C skew). Measured RK4 drift:
    ~1e-14 relative; bound 1e-9 relative (any O(dt^4) bug or a non-Christoffel C shows
    at >= 1e-6).
    """
    model = dyn.ClosedFormModel(friction=False, gravity_scale=0.0)
    plant = AnalyticPlant(dt=1e-3, model=model)
    plant.reset(Q0, QD0)
    e0 = _kinetic(plant.q, plant.qd)
    worst = 0.0
    for i in range(8000):
        plant.step(np.zeros(6))
        if i % 100 == 99:
            worst = max(worst, abs(_kinetic(plant.q, plant.qd) - e0) / e0)
    assert worst < 1e-9, worst
    assert np.abs(plant.qd).max() > 0.1  # it really moved


def test_work_energy_balance_with_gravity_on() -> None:
    """With gravity on, the exact statement is the work-energy theorem for a force field
    that need not be conservative: T(t) - T(0) = -int_0^t qd . G(q) ds.

    Integral by the trapezoid rule on the 1 ms samples (its error O(dt^2) ~ 1e-4 J over 8 s
    at energies ~ 20-40 J; measured 1e-4): bound 1e-3 J. The drift of T + P for the
    best "completing" potential P is also computed: it is the work of the non-conservative
    residual of G (measured ~0.5-1.8 J over 8 s), and it must exceed the integration error
    by far (> 0.05 J), which documents that gravity-on energy drift is physics of the
    closed form, not integrator error.
    """
    model = dyn.ClosedFormModel(friction=False)
    plant = AnalyticPlant(dt=1e-3, model=model)
    plant.reset(Q0, np.array([0.5, 0.0, 0.0, 1.0, 0.0, 0.0]))
    t0 = _kinetic(plant.q, plant.qd)
    e0 = t0 + _closed_form_potential(plant.q)
    power_prev = float(plant.qd @ dyn.gravity_torque(plant.q))
    work = 0.0
    worst = 0.0
    drift = 0.0
    for _ in range(8000):
        plant.step(np.zeros(6))
        q, qd = plant.q, plant.qd
        power = float(qd @ dyn.gravity_torque(q))
        work += 0.5e-3 * (power_prev + power)
        power_prev = power
        kin_e = _kinetic(q, qd)
        worst = max(worst, abs(kin_e - t0 + work))
        drift = max(drift, abs(kin_e + _closed_form_potential(q) - e0))
    assert worst < 1e-3, worst
    assert drift > 0.05, drift


def _closed_form_potential(q: Vec) -> float:
    """Potential (J) whose gradient is G up to its small non-conservative residual."""
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
    c4, s5, c5 = math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
    return -37.2 * s2 + 8.4 * c23 - 1.02 * c2 + 0.25 * s23 + 0.028 * (c23 * c5 - s23 * c4 * s5)


def test_friction_dissipates_and_stops_a_joint() -> None:
    """Gravity off, joint 1 spun at 2 rad/s: friction (8.4 N m + 4.9 qd on a11 >= 2.57) stops
    it in < 1 s; afterwards |qd1| stays within the Coulomb chatter band Fc dt / a11
    (8.43e-3 / 2.57 ~ 3.3e-3 rad/s)."""
    model = dyn.ClosedFormModel(gravity_scale=0.0)
    plant = AnalyticPlant(model=model)
    plant.reset(Q0, np.array([2.0, 0, 0, 0, 0, 0]))
    e_prev = _kinetic(plant.q, plant.qd)
    for _ in range(1500):
        plant.step(np.zeros(6))
        e = _kinetic(plant.q, plant.qd)
        # Strictly dissipative away from qd = 0; at a zero crossing the chatter can add
        # at most 1/2 a11 (3.3e-3)^2 ~ 2e-5 J.
        assert e <= e_prev + 2e-5
        e_prev = e
    assert abs(plant.qd[0]) < 3.5e-3


def test_bitwise_deterministic() -> None:
    rng = np.random.default_rng(3)
    taus = rng.normal(0.0, 20.0, (300, 6))
    out = []
    for _ in range(2):
        plant = AnalyticPlant(payload=315.0, substeps=2)
        plant.reset(Q0, QD0)
        traj = []
        for tau in taus:
            plant.step(tau)
            traj.append(np.concatenate([plant.q, plant.qd, [plant.t]]))
        out.append(np.array(traj))
    assert out[0].tobytes() == out[1].tobytes()


@pytest.mark.parametrize(
    ("dt", "tau"),
    [(1e-3, np.full(6, 1e12)), (0.1, np.full(6, 1e6)), (1e-3, np.full(6, 1e300))],
)
def test_divergence_raises_keeps_last_finite_state_and_reset_recovers(dt: float, tau: Vec) -> None:
    plant = AnalyticPlant(dt=dt)
    plant.reset(Q0, QD0)
    plant.step(np.zeros(6))
    q_ok, qd_ok, t_ok = plant.q, plant.qd, plant.t
    with pytest.raises(PlantDiverged):
        for _ in range(10):
            plant.step(tau)
    assert plant.diverged is True
    assert np.all(np.isfinite(plant.q)) and np.all(np.isfinite(plant.qd))
    assert np.abs(plant.qd).max() < plant.DIVERGENCE_BOUND
    if dt == 1e-3 and tau[0] >= 1e12:  # diverges on the first step: state untouched
        np.testing.assert_array_equal(plant.q, q_ok)
        np.testing.assert_array_equal(plant.qd, qd_ok)
        assert plant.t == t_ok
    with pytest.raises(PlantDiverged):  # stays diverged until reset
        plant.step(np.zeros(6))
    plant.reset(Q0)
    assert plant.diverged is False and plant.t == 0.0
    plant.step(np.zeros(6))
    assert np.all(np.isfinite(plant.q))


def test_mismatch_hook_scaled_inertia() -> None:
    """Gravity and friction off, torque from rest: qd(dt) = dt A^-1 tau / inertia_scale."""
    tau = np.array([10.0, -5.0, 3.0, 1.0, 2.0, -1.0])
    dt = 1e-4
    qd = {}
    for scale in (1.0, 2.0):
        model = dyn.ClosedFormModel(friction=False, gravity_scale=0.0, inertia_scale=scale)
        plant = AnalyticPlant(dt=dt, model=model)
        plant.reset(Q0)
        plant.step(tau)
        qd[scale] = plant.qd
    # Same arithmetic up to the scale: A changes by O(dt^2) within the step only.
    np.testing.assert_allclose(qd[2.0], 0.5 * qd[1.0], rtol=1e-6)
    np.testing.assert_allclose(qd[1.0], dt * np.linalg.solve(dyn.mass_matrix(Q0), tau), rtol=1e-5)


class _FreeParticles:
    """A minimal model without the fast path: qdd = tau (unit inertia, no bias)."""

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> Vec:
        return np.asarray(tau, dtype=np.float64).copy()


def test_generic_model_without_fast_path() -> None:
    plant = AnalyticPlant(dt=0.01, model=_FreeParticles())  # type: ignore[arg-type]
    assert plant.payload == 0.0 and plant.friction is True  # no attributes: defaults
    plant.reset(np.zeros(6), np.ones(6))
    tau = np.arange(6.0)
    for _ in range(100):
        plant.step(tau)
    # Constant acceleration: RK4 is exact for the quadratic q(t) = t + tau t^2 / 2 (t = 1 s).
    np.testing.assert_allclose(plant.q, 1.0 + 0.5 * tau, rtol=0, atol=1e-12)
    np.testing.assert_allclose(plant.qd, 1.0 + tau, rtol=0, atol=1e-12)


def test_model_attributes_become_plant_attributes_and_conflicts_raise() -> None:
    model = dyn.ClosedFormModel(payload=310.0, tool_length=0.1, friction=False)
    plant = AnalyticPlant(model=model)
    assert (plant.payload, plant.tool_length, plant.friction) == (310.0, 0.1, False)
    AnalyticPlant(model=model, payload=310.0, friction=False)  # consistent: fine
    with pytest.raises(ValueError, match="payload"):
        AnalyticPlant(model=model, payload=100.0)
    with pytest.raises(ValueError, match="friction"):
        AnalyticPlant(model=model, friction=True)
    with pytest.raises(ValueError, match="wrist_friction"):
        AnalyticPlant(model=model, wrist_friction=True)


def test_wrist_friction_option() -> None:
    plant = AnalyticPlant(wrist_friction=True, model=None)
    assert plant.model.wrist_friction is True  # type: ignore[attr-defined]
    plant.reset(Q0, np.array([0, 0, 0, 0, 0, 3.0]))
    plant.step(np.zeros(6))
    assert plant.qd[5] < 3.0  # joint 6 has no gravity/coupling: only friction slows it


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: AnalyticPlant(dt=0.0), "dt"),
        (lambda: AnalyticPlant(dt=0.5), "dt"),
        (lambda: AnalyticPlant(payload=-1.0), "payload"),
        (lambda: AnalyticPlant(tool_length=np.nan), "tool_length"),
        (lambda: AnalyticPlant(substeps=0), "substeps"),
        (lambda: AnalyticPlant(substeps=1.5), "substeps"),  # type: ignore[arg-type]
        (lambda: AnalyticPlant(substeps=True), "substeps"),
        (lambda: AnalyticPlant(model=object()), "forward_dynamics"),  # type: ignore[arg-type]
    ],
)
def test_bad_constructor_arguments(make: Callable[[], object], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        make()


def test_bad_state_and_torque_inputs() -> None:
    plant = AnalyticPlant()
    with pytest.raises(ValueError, match="q"):
        plant.reset(np.zeros(5))
    with pytest.raises(ValueError, match="qd"):
        plant.reset(np.zeros(6), [0, 0, np.nan, 0, 0, 0])
    plant.reset(Q0)
    for bad in (np.zeros(7), np.full(6, np.inf), [np.nan] * 6, np.zeros((6, 1))):
        with pytest.raises(ValueError, match="tau"):
            plant.step(bad)
    assert plant.diverged is False and plant.t == 0.0  # bad input is not divergence
    plant.step([0, 0, 0, 0, 0, 0])  # lists and integer input accepted
    assert plant.t == pytest.approx(1e-3)
