"""Tests of the CASIF1 / CASIF2 adaptive fuzzy sliding-mode controllers (thesis ch. 5).

Closed-loop tests run on the closed-form analytic plant (RK4, dt = 1 ms) with the thesis's
250 N payload, on a smooth joint reference ``q_d = q0 + a (1 - cos w t)`` (starts at rest).

The start posture is q0 = (0.3, -1.0, 0.8, 0.2, 0.8, 0.1) rad, not the brief's
(0.3, -0.6, 0.4, 0.2, 0.8, 0.1): there the 250 N payload and gravity need 100 N m on joint 2
at rest, and any motion of joint 2 adds friction beyond its 107.36 N m limit, so no law
could track. At q0 the holding torque is (0, -58.9, 20.7, -0.4, -8.0, 0) N m.

Tolerances are stated at each assert as "measured X, bound Y" (about 1.5-2x margin).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray

from puma_gym.control.base import Reference, switch
from puma_gym.control.casif import (
    CASIF1,
    CASIF2,
    CONTROLLERS,
    LAMBDA_CASIF1,
    LAMBDA_CASIF2,
    CasifBase,
    boundary_layer,
)
from puma_gym.plant.analytic_plant import AnalyticPlant
from puma_gym.robot import dynamics
from puma_gym.robot.kinematics import frames
from puma_gym.robot.params import MOTOR_INERTIA, PAYLOAD_N, TORQUE_LIMITS

DT = 1.0e-3
PAYLOAD = PAYLOAD_N["casif"]  # 250 N
Q0 = np.array([0.3, -1.0, 0.8, 0.2, 0.8, 0.1])
AMP = np.array([0.2, -0.1, 0.1, 0.3, 0.2, 0.3])  # rad
OMEGA = np.array([1.0, 0.8, 1.2, 1.5, 1.3, 1.1]) * np.pi / 4  # rad/s
HOLD = np.asarray(dynamics.gravity_torque(Q0)) + np.asarray(dynamics.payload_torque(Q0, PAYLOAD))
"""Holding torque at q0 (N m): a warm start for the rule consequents (test harness only;
the controllers never see the model)."""


def reference(t: float) -> Reference:
    c, s = np.cos(OMEGA * t), np.sin(OMEGA * t)
    z = np.zeros(5)
    return Reference(
        t=t,
        X_d=z,
        Xd_dot=z,
        Xdd_d=z,
        q_d=Q0 + AMP * (1.0 - c),
        qd_d=AMP * OMEGA * s,
        qdd_d=AMP * OMEGA**2 * c,
    )


@dataclass
class Run:
    pos_err: NDArray[np.float64]  # tool position error (m), per step
    ori_err: NDArray[np.float64]  # tool rotation error angle (rad), per step
    joint_err: NDArray[np.float64]  # (n, 6) rad
    tau: NDArray[np.float64]  # (n, 6) N m, as computed (before any clipping)
    gains: NDArray[np.float64]  # (n, 6) switching gain d (CASIF1) or eps (CASIF2), N m
    theta_max: NDArray[np.float64]  # (n,) max |consequent| (N m)


def simulate(ctrl: CasifBase, duration: float) -> Run:
    plant = AnalyticPlant(dt=DT, payload=PAYLOAD)
    plant.reset(Q0.copy(), np.zeros(6))
    ctrl.reset()
    n = int(round(duration / DT))
    pos, ori = np.zeros(n), np.zeros(n)
    ej, tau, gains, thm = np.zeros((n, 6)), np.zeros((n, 6)), np.zeros((n, 6)), np.zeros(n)
    for k in range(n):
        ref = reference(k * DT)
        q, qd = plant.q, plant.qd
        u = ctrl.compute(q, qd, ref, DT)
        tau[k] = u
        plant.step(np.clip(u, -TORQUE_LIMITS, TORQUE_LIMITS))
        ta, td = frames(q)[7], frames(ref.q_d)[7]
        pos[k] = np.linalg.norm(ta[:3, 3] - td[:3, 3])
        cos_angle = (np.trace(ta[:3, :3].T @ td[:3, :3]) - 1.0) / 2.0
        ori[k] = np.arccos(np.clip(cos_angle, -1.0, 1.0))
        ej[k] = ref.q_d - q
        state = ctrl.adaptive_state()
        gains[k] = state["d"] if "d" in state else state["eps"]
        thm[k] = max(np.abs(v).max() for key, v in state.items() if key.startswith("theta"))
    return Run(pos, ori, ej, tau, gains, thm)


@pytest.fixture(scope="module")
def casif1_default() -> Run:
    return simulate(CASIF1(), 1.0)


@pytest.fixture(scope="module")
def casif1_warm() -> Run:
    return simulate(CASIF1(theta0=HOLD, d0=0.0), 1.0)


@pytest.fixture(scope="module")
def casif1_cold() -> Run:
    return simulate(CASIF1(d0=0.0), 1.0)


@pytest.fixture(scope="module")
def casif2_default() -> Run:
    return simulate(CASIF2(), 1.0)


# ----------------------------------------------------------------------------- structure
def test_registry() -> None:
    assert CONTROLLERS == {"casif1": CASIF1, "casif2": CASIF2}
    assert CASIF1().name == "casif1" and CASIF2().name == "casif2"


def test_thesis_defaults() -> None:
    c1, c2 = CASIF1(), CASIF2()
    np.testing.assert_array_equal(c1.delta, [750, 750, 750, 100, 75, 75])
    np.testing.assert_array_equal(c1.kd, [10, 10, 10, 1, 0.5, 0.5])
    np.testing.assert_array_equal(c1.eta, 1.0)
    np.testing.assert_array_equal(c1.gamma, 1.0)
    np.testing.assert_array_equal(c2.K, [840, 840, 840, 42, 42, 42])
    np.testing.assert_array_equal(c2.eta, 0.2)
    np.testing.assert_array_equal(c2.sigma, 0.2)
    np.testing.assert_array_equal(c2.rho, 2.0)
    np.testing.assert_array_equal(c1.lam, LAMBDA_CASIF1)
    np.testing.assert_array_equal(c2.lam, LAMBDA_CASIF2)
    assert c1.switching == c2.switching == "sat" and c2.repair == "ks"


@pytest.mark.parametrize(
    ("cls", "gain", "value"),
    [
        (CASIF1, "delta", [750.0, 750.0]),
        (CASIF1, "kd", -1.0),
        (CASIF1, "eta", float("nan")),
        (CASIF1, "gamma", [1.0] * 7),
        (CASIF1, "lam", 0.0),
        (CASIF1, "d_max", [0.0] * 6),
        (CASIF1, "f_max", -1.0),
        (CASIF2, "K", [840.0] * 5),
        (CASIF2, "rho", -2.0),
        (CASIF2, "sigma", float("inf")),
        (CASIF2, "eta", [0.2, -0.2, 0.2, 0.2, 0.2, 0.2]),
        (CASIF2, "eps_max", 0.0),
        (CASIF2, "phi", [0.1, 0.1, 0.0, 0.1, 0.1, 0.1]),
        (CASIF2, "theta_max", -5.0),
        (CASIF2, "leakage", -0.1),
    ],
)
def test_bad_gain_raises_naming_it(cls: type[CasifBase], gain: str, value: object) -> None:
    with pytest.raises(ValueError, match=gain):
        cls(**{gain: value})


@pytest.mark.parametrize(
    ("cls", "kwargs", "word"),
    [
        (CASIF1, {"switching": "relay"}, "switching"),
        (CASIF1, {"bound": "clamp"}, "bound"),
        (CASIF1, {"membership": "bell"}, "membership"),
        (CASIF2, {"repair": "full"}, "repair"),
        (CASIF2, {"q_range": np.zeros((6, 2))}, "q_range"),
        (CASIF2, {"theta0": [1.0, 2.0]}, "theta0"),
    ],
)
def test_bad_option_raises(cls: type[CasifBase], kwargs: dict, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        cls(**kwargs)


def test_boundary_layer_criterion() -> None:
    """phi_i = bound_i dt / (kappa I_m,i): slope bound / phi adds kappa to k dt / I_m."""
    phi = boundary_layer(TORQUE_LIMITS, dt=1e-3, kappa=0.5)
    np.testing.assert_allclose(TORQUE_LIMITS / phi * 1e-3 / MOTOR_INERTIA, 0.5)
    np.testing.assert_allclose(CASIF1().phi, phi)
    np.testing.assert_allclose(CASIF2().phi, phi)
    # Joint 2: 107.36 N m * 1 ms / (0.5 * 4.71 kg m^2) = 0.0456 rad/s.
    assert phi[1] == pytest.approx(0.04559, rel=1e-3)


def test_sat_fast_path_matches_base_switch() -> None:
    ctrl = CASIF1()
    s = np.linspace(-1.0, 1.0, 6) * ctrl.phi * 3.0
    np.testing.assert_array_equal(ctrl._switch(s), switch(s, "sat", ctrl.phi))


@pytest.mark.parametrize("cls", [CASIF1, CASIF2])
def test_feedback_sign_is_stabilising(cls: type[CasifBase]) -> None:
    """With e = q_d - q > 0 on every joint the torque increases (pushes q towards q_d)."""
    ref = reference(0.0)
    u0 = cls().compute(ref.q_d, ref.qd_d, ref, DT)
    u1 = cls().compute(ref.q_d - 1e-3, ref.qd_d, ref, DT)
    assert np.all(u1 > u0)


@pytest.mark.parametrize("cls", [CASIF1, CASIF2])
def test_reset_restores_initial_state(cls: type[CasifBase]) -> None:
    ctrl = cls(theta0=1.5)
    ref = reference(0.0)
    first = ctrl.compute(ref.q_d - 0.01, ref.qd_d, ref, DT)
    for _ in range(20):
        ctrl.compute(ref.q_d - 0.01, ref.qd_d, ref, DT)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.compute(ref.q_d - 0.01, ref.qd_d, ref, DT), first)


# ----------------------------------------------------------------------------- adaptation
def _hold_error(ctrl: CasifBase, steps: int) -> CasifBase:
    """Constant error 0.01 rad on every joint (no plant): S = 0.01 lam, constant."""
    ref = reference(0.0)
    for _ in range(steps):
        ctrl.compute(ref.q_d - 0.01, ref.qd_d, ref, DT)
    return ctrl


def test_printed_laws_grow_without_bound() -> None:
    """bound="none": d integrates delta |S| exactly (d = delta |S| t), eps = rho |S| t."""
    c1 = _hold_error(CASIF1(bound="none", d0=0.0), 1000)
    s = 0.01 * np.asarray(LAMBDA_CASIF1)
    np.testing.assert_allclose(c1.d, c1.delta * s * 1.0, rtol=1e-9)
    assert np.all(c1.d > TORQUE_LIMITS)  # 7.5 rad/s * 750 * 1 s = 5625 N m on joints 1-3
    c2 = _hold_error(CASIF2(bound="none"), 1000)
    np.testing.assert_allclose(c2.eps, c2.rho * 0.01 * np.asarray(LAMBDA_CASIF2), rtol=1e-9)


@pytest.mark.parametrize("cls", [CASIF1, CASIF2])
def test_projection_keeps_parameters_in_their_boxes(cls: type[CasifBase]) -> None:
    ctrl = _hold_error(cls(), 3000)
    state = ctrl.adaptive_state()
    for key, val in state.items():
        if key.startswith("theta"):
            assert np.all(np.abs(val) <= TORQUE_LIMITS[:, None] * (1 + 1e-12)), key
    gain = state["d"] if cls is CASIF1 else state["eps"]
    assert np.all(gain <= TORQUE_LIMITS) and np.all(gain >= 0.0)
    if cls is CASIF1:
        assert np.all(state["f"] <= ctrl.f_max)  # type: ignore[attr-defined]


def test_leakage_bounds_the_gains() -> None:
    """sigma-modification: d -> delta |S| / leakage (fixed point), below it from d0 = 0."""
    ctrl = _hold_error(CASIF1(bound="none", leakage=50.0, d0=0.0), 2000)
    equilibrium = ctrl.delta * 0.01 * np.asarray(LAMBDA_CASIF1) / 50.0
    assert np.all(ctrl.d <= equilibrium * (1 + 1e-9))
    np.testing.assert_allclose(ctrl.d, equilibrium, rtol=1e-3)  # 100 time constants


# ----------------------------------------------------------------------------- closed loop
def test_casif1_default_tracks_from_the_start(casif1_default: Run) -> None:
    """Default d(0) = d_max (the a-priori bound): no sag at the start."""
    run = casif1_default
    # Tool position error over 1 s: measured 0.087 mm; bound 0.15 mm.
    assert run.pos_err.max() < 0.15e-3
    # Orientation: measured 0.077 deg; bound 0.15 deg.
    assert np.degrees(run.ori_err.max()) < 0.15
    # Torques inside the limits (measured max |tau| = 11.1, 73.4, 27.3, 0.7, 9.4, 0.05 N m).
    assert np.all(np.abs(run.tau).max(axis=0) <= TORQUE_LIMITS)
    np.testing.assert_array_equal(run.gains[-1], TORQUE_LIMITS)  # d stays at its bound
    assert run.theta_max.max() < 1.0  # eta = 1: consequents learn < 1 N m in 1 s


def test_casif1_tracks_from_warm_start(casif1_warm: Run) -> None:
    run = casif1_warm
    # Tool position error over 1 s: measured 0.30 mm (start of the reference
    # acceleration), 0.08 mm after 0.5 s; bounds 0.5 mm and 0.15 mm.
    assert run.pos_err.max() < 0.5e-3
    assert run.pos_err[500:].max() < 0.15e-3
    # Orientation: measured 0.12 deg (0.07 after 0.5 s); bound 0.25 deg.
    assert np.degrees(run.ori_err.max()) < 0.25
    # Computed torques inside the limits without clipping (max |tau_2| measured 78.5 N m).
    assert np.all(np.abs(run.tau).max(axis=0) <= TORQUE_LIMITS)


def test_casif1_parameters_bounded(casif1_warm: Run) -> None:
    assert np.all(np.isfinite(casif1_warm.gains))
    assert np.all(casif1_warm.gains <= TORQUE_LIMITS)
    assert np.all(np.diff(casif1_warm.gains, axis=0) >= 0.0)  # d only grows (5.12)
    assert casif1_warm.theta_max.max() <= TORQUE_LIMITS.max()


def test_casif1_cold_start_transient_then_tracks(casif1_cold: Run) -> None:
    """theta0 = 0 (literal): the arm sags until d builds up, then CASIF1 tracks."""
    run = casif1_cold
    # Peak tool error measured 6.7 mm near t = 50 ms; bound 12 mm.
    assert run.pos_err.max() < 12e-3
    # After 0.5 s: measured 0.09 mm; bound 0.2 mm.
    assert run.pos_err[500:].max() < 0.2e-3
    assert np.all(run.gains <= TORQUE_LIMITS)


def test_casif2_repaired_tracks_from_cold_start(casif2_default: Run) -> None:
    run = casif2_default
    # Tool position error, measured 0.25 mm; bound 0.4 mm.
    assert run.pos_err.max() < 0.4e-3
    # Orientation, measured 0.20 deg; bound 0.35 deg.
    assert np.degrees(run.ori_err.max()) < 0.35
    # Torques inside the limits (max |tau_2| measured 78 N m).
    assert np.all(np.abs(run.tau).max(axis=0) <= TORQUE_LIMITS)
    assert np.all(run.gains <= TORQUE_LIMITS) and np.all(np.isfinite(run.gains))


def test_casif2_literal_law_cannot_hold_the_arm() -> None:
    """(5.42) without K S: only slow integrators hold the payload; the arm collapses."""
    run = simulate(CASIF2(repair="none"), 0.5)
    # Measured about 0.3 m at 0.5 s; any working law stays below 1 mm.
    assert run.pos_err.max() > 20e-3
