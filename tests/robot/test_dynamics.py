"""Tests of the closed-form dynamics (puma_gym.robot.dynamics).

Every check compares the closed form with something computed independently: finite
differences of A, a Lagrangian computation of the Coriolis torque, the kinematic chain
(payload virtual work), the Armstrong link data (rigid-body A and potential gradient) and
the few legible coefficients of the thesis's printed Coriolis tables.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from puma_gym.robot import dynamics as dyn
from puma_gym.robot import kinematics as kin
from puma_gym.robot import params

Vec = NDArray[np.float64]
N_RANDOM = 40
"""Random configurations per property test (cheap: a few ms each)."""


def _random_states(seed: int, n: int = N_RANDOM) -> list[tuple[Vec, Vec]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, 6), rng.normal(0.0, 2.0, 6)) for _ in range(n)]


def _fd_mass_derivatives(q: Vec, h: float = 1e-6) -> Vec:
    """Central finite differences of mass_matrix: out[k] = dA/dq_k."""
    out = np.empty((6, 6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        out[k] = (dyn.mass_matrix(q + e) - dyn.mass_matrix(q - e)) / (2.0 * h)
    return out


# ----------------------------------------------------------------------------- A(q)
def test_mass_matrix_matches_annex4_at_zero() -> None:
    # At q = 0: a11 = 2.57 + 1.38, a12 = -0.134 + 0.0238, a13 = -0.134, a23 = 0.333 - 0.011,
    # a35 = 0.00125; exact arithmetic on the printed coefficients (tolerance = rounding).
    a = dyn.mass_matrix(np.zeros(6))
    expected = np.zeros((6, 6))
    expected[0, 0] = 3.95
    expected[0, 1] = expected[1, 0] = -0.1102
    expected[0, 2] = expected[2, 0] = -0.134
    expected[1, 1] = 6.79
    expected[1, 2] = expected[2, 1] = 0.322
    expected[2, 2] = 1.16
    expected[2, 4] = expected[4, 2] = 0.00125
    expected[3, 3], expected[4, 4], expected[5, 5] = 0.2, 0.18, 0.19
    np.testing.assert_allclose(a, expected, rtol=0, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-10.0, 10.0, allow_nan=False), min_size=6, max_size=6))
def test_mass_matrix_symmetric_positive_definite(qs: list[float]) -> None:
    a = dyn.mass_matrix(np.array(qs))
    assert np.array_equal(a, a.T)  # filled symmetrically: exact
    # Lowest eigenvalue: the wrist entries (0.18, 0.19) barely coupled to joint 3 (|a35| <=
    # 1.25e-3), so lambda_min is about 0.18 everywhere; 0.17 leaves margin for coupling.
    assert np.linalg.eigvalsh(a).min() > 0.17


def test_mass_matrix_derivatives_match_finite_differences() -> None:
    for q, _ in _random_states(1):
        # h = 1e-6 central differences of O(1) trig terms: truncation ~h^2 = 1e-12,
        # rounding ~eps/h * |A| ~ 1e-9; 1e-8 absolute covers both.
        np.testing.assert_allclose(
            dyn.mass_matrix_derivatives(q), _fd_mass_derivatives(q), rtol=0, atol=1e-8
        )


def test_mass_matrix_matches_armstrong_link_data() -> None:
    """The closed form vs A from the link data (rigid bodies + motor inertia).

    Tolerances from the SPEC's measured agreement (section 2), per entry, kg m^2: a11 is
    about 8% off (the closed form drops terms): 0.5 of a11 ~ 2.6..4.3; a22 1% of 6.8
    -> 0.08; a23 ~5% of 0.7 -> 0.04; a33 2% -> 0.04; a12, a13 -> 0.015 (measured < 0.006);
    every other entry (wrist diagonal 5% of 0.2, and the couplings the closed form sets to
    zero, measured <= 3.2e-3) -> 0.006. A sign or decimal typo in a coefficient exceeds these.
    """
    tol = np.full((6, 6), 0.006)
    tol[0, 0] = 0.5
    tol[1, 1] = 0.08
    tol[1, 2] = tol[2, 1] = tol[2, 2] = 0.04
    tol[0, 1] = tol[1, 0] = tol[0, 2] = tol[2, 0] = 0.015
    for q, _ in _random_states(2, 30):
        diff = np.abs(dyn.mass_matrix(q) - _link_data_mass_matrix(q))
        assert np.all(diff <= tol), f"q={q}\n{diff}"


def _link_data_mass_matrix(q: Vec) -> Vec:
    fr = kin.frames(q)
    a = np.diag(params.MOTOR_INERTIA).astype(np.float64)
    for i in range(6):
        rot = fr[i + 1, :3, :3]
        com = (fr[i + 1] @ np.r_[params.LINK_COM[i], 1.0])[:3]
        jv = kin.point_jacobian(q, i + 1, com)
        jw = np.zeros((3, 6))
        for j in range(i + 1):
            jw[:, j] = fr[j + 1, :3, 2]
        inertia = rot @ np.diag(params.LINK_INERTIA_DIAG[i]) @ rot.T
        a += params.LINK_MASS[i] * jv.T @ jv + jw.T @ inertia @ jw
    return a


# ----------------------------------------------------------------------------- C(q, qd)
def test_coriolis_matrix_times_qd_equals_fast_coriolis_torque() -> None:
    for q, qd in _random_states(3):
        # Same quantity by the matrix (numpy) and the scalar path: rounding only.
        np.testing.assert_allclose(
            dyn.coriolis_matrix(q, qd) @ qd, dyn.coriolis_torque(q, qd), rtol=0, atol=1e-12
        )


def test_adot_minus_2c_is_skew_symmetric() -> None:
    for q, qd in _random_states(4):
        adot = np.tensordot(qd, dyn.mass_matrix_derivatives(q), axes=1)
        n = adot - 2.0 * dyn.coriolis_matrix(q, qd)
        np.testing.assert_allclose(n, -n.T, rtol=0, atol=1e-12)  # exact up to rounding
        assert abs(qd @ n @ qd) < 1e-11  # passivity: qd^T (Adot - 2C) qd = 0


def test_coriolis_matrix_is_christoffel_of_finite_difference_a() -> None:
    """C from Christoffel symbols of a finite-difference dA (never the analytic dA)."""
    for q, qd in _random_states(5, 10):
        d = _fd_mass_derivatives(q)  # d[k, i, j] = dA_ij/dq_k
        gamma = 0.5 * (
            np.einsum("kij->ijk", d) + np.einsum("jik->ijk", d) - np.einsum("ijk->ijk", d)
        )
        c = np.einsum("ijk,k->ij", gamma, qd)
        # FD error of dA (1e-8, above) times |qd| ~ 2 summed over 6 k: 1e-7.
        np.testing.assert_allclose(dyn.coriolis_matrix(q, qd), c, rtol=0, atol=1e-7)


def test_coriolis_torque_matches_lagrangian_finite_differences() -> None:
    """Euler-Lagrange with T = 1/2 qd^T A qd: d/dt(dT/dqd) - dT/dq at qdd = 0 equals C qd.

    d/dt(A qd) = Adot qd = [A(q + h qd) - A(q - h qd)] / 2h @ qd (directional derivative),
    dT/dq_i by central differences of T; only mass_matrix is used.
    """
    h = 1e-6
    for q, qd in _random_states(6):

        def kinetic(qq: Vec, qd: Vec = qd) -> float:
            return 0.5 * float(qd @ dyn.mass_matrix(qq) @ qd)

        adot_qd = (dyn.mass_matrix(q + h * qd) - dyn.mass_matrix(q - h * qd)) @ qd / (2 * h)
        grad_t = np.array([(kinetic(q + h * e) - kinetic(q - h * e)) / (2 * h) for e in np.eye(6)])
        # FD rounding ~ eps * |T| / h with |T| ~ 1/2 * 7 * 4^2 = 60 -> 1e-8; |qd|^2 ~ 16
        # scales the A-derivative error: 1e-6 absolute is a safe, still tight, bound.
        np.testing.assert_allclose(dyn.coriolis_torque(q, qd), adot_qd - grad_t, rtol=0, atol=1e-6)


def test_coriolis_torque_is_quadratic_in_qd() -> None:
    q, qd = _random_states(7, 1)[0]
    # C(q, s qd) s qd = s^2 C(q, qd) qd exactly in real arithmetic: rounding only.
    np.testing.assert_allclose(
        dyn.coriolis_torque(q, 3.0 * qd), 9.0 * dyn.coriolis_torque(q, qd), rtol=1e-12, atol=1e-12
    )
    assert np.array_equal(dyn.coriolis_torque(q, np.zeros(6)), np.zeros(6))


def _coefficients(q: Vec, i: int, j: int, k: int) -> float:
    """Coefficient of qd_j qd_k (j != k) or qd_j^2 (j == k) in torque i, 0-based."""
    ej, ek = np.eye(6)[j], np.eye(6)[k]
    if j == k:
        return float(dyn.coriolis_torque(q, ej)[i])
    both = dyn.coriolis_torque(q, ej + ek)
    return float(both[i] - dyn.coriolis_torque(q, ej)[i] - dyn.coriolis_torque(q, ek)[i])


def test_christoffel_terms_match_legible_thesis_coefficients() -> None:
    """The few Annex 4 b_ijk / c_ij entries that survived OCR, against ours.

    Tolerances = size of the terms the thesis keeps but the truncated A cannot produce:
    b112 has a wrist term -0.0213(1 - 2 S5^2)-like (|.| <= 0.0213 -> 0.022); b123 prints
    0.267 S23 - 0.00758 C23 vs our 0.268 S23 - 0.00397 C23 (-> 0.005); b223 prints an
    extra 0.022 S3 (-> 0.023). c12, c23, c34, c35 agree exactly (rounding: 1e-12).
    """
    for q, _ in _random_states(8, 20):
        s2, c2 = math.sin(q[1]), math.cos(q[1])
        s3, c3 = math.sin(q[2]), math.cos(q[2])
        s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        c4, s5 = math.cos(q[3]), math.sin(q[4])
        b112 = -2.76 * s2 * c2 + 0.744 * math.cos(2 * q[1] + q[2]) + 0.60 * s23 * c23
        assert abs(_coefficients(q, 0, 0, 1) - b112) < 0.022
        assert abs(_coefficients(q, 0, 1, 2) - (0.267 * s23 - 0.00758 * c23)) < 0.005
        b223 = 0.022 * s3 + 0.744 * c3
        assert abs(_coefficients(q, 1, 1, 2) - b223) < 0.023
        assert abs(_coefficients(q, 1, 0, 0) - (-0.5 * b112)) < 0.011  # c21 = -b112/2
        assert abs(_coefficients(q, 0, 1, 1) - (0.69 * c2 + 0.134 * s23 - 0.0238 * s2)) < 1e-12
        assert abs(_coefficients(q, 1, 2, 2) - (0.372 * c3 + 0.011 * s3)) < 1e-12
        assert abs(_coefficients(q, 2, 3, 3) - (-0.00125 * c4 * s5)) < 1e-12
        assert abs(_coefficients(q, 2, 4, 4) - (-0.00125 * c4 * s5)) < 1e-12


# ----------------------------------------------------------------------------- G(q)
def _link_data_potential(q: Vec) -> float:
    fr = kin.frames(q)
    return float(
        sum(
            params.LINK_MASS[i] * params.GRAVITY * (fr[i + 1] @ np.r_[params.LINK_COM[i], 1.0])[2]
            for i in range(6)
        )
    )


def test_gravity_matches_link_data_potential_gradient() -> None:
    """G vs the gradient of the link data's potential sum m_i g z_i (signs and magnitudes).

    SPEC: g2, g3 within 1%. Measured max |diff| over random q: 0.31 N m on g2 (|g2| up to
    46.6 N m: 0.7%), 0.08 on g3, 3e-4 on g4, g5 -> tolerances 0.5, 0.15, 1e-3, 1e-3 N m.
    """
    tol = np.array([1e-9, 0.5, 0.15, 1e-3, 1e-3, 1e-9])
    h = 1e-6
    for q, _ in _random_states(9, 30):
        grad = np.array(
            [
                (_link_data_potential(q + h * e) - _link_data_potential(q - h * e)) / (2 * h)
                for e in np.eye(6)
            ]
        )
        assert np.all(np.abs(dyn.gravity_torque(q) - grad) <= tol), q


def _fd_jacobian_of_gravity(q: Vec, h: float = 1e-6) -> Vec:
    jac = np.empty((6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        jac[:, k] = (dyn.gravity_torque(q + e) - dyn.gravity_torque(q - e)) / (2 * h)
    return jac


def test_gravity_is_not_an_exact_gradient_and_its_curl_is_the_truncation() -> None:
    """Finding: dG/dq is NOT symmetric, so G is not the gradient of any potential.

    The curl comes from terms the "significant terms" model keeps on one joint only:
    0.25 C23 in g3 (none in g2) and the wrist terms of g4, g5 (their partners in g2, g3,
    -0.028 (S23 C5 + C23 C4 S5), are dropped). Predicted antisymmetric part, (i, j) =
    dg_i/dq_j - dg_j/dq_i: (3,2) = -0.25 S23, (4,2) = (4,3) = 0.028 C23 S4 S5,
    (5,2) = (5,3) = -0.028 (C23 C4 C5 - S23 S5) (1-based).
    """
    max_curl = 0.0
    for q, _ in _random_states(10, 20):
        jac = _fd_jacobian_of_gravity(q)
        curl = jac - jac.T
        s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        s4, c4, s5, c5 = math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
        pred = np.zeros((6, 6))
        pred[2, 1] = -0.25 * s23
        pred[3, 1] = pred[3, 2] = 0.028 * c23 * s4 * s5
        pred[4, 1] = pred[4, 2] = -0.028 * (c23 * c4 * c5 - s23 * s5)
        pred = pred - pred.T
        # FD of O(40 N m) trig terms with h = 1e-6: ~1e-8 rounding.
        np.testing.assert_allclose(curl, pred, rtol=0, atol=1e-7)
        max_curl = max(max_curl, float(np.abs(curl).max()))
    assert max_curl > 0.1  # non-zero curl: not a gradient (the finding)


def test_gravity_minus_residual_is_gradient_of_explicit_potential() -> None:
    """G = grad P + r with P the potential "completing" the closed form and a small
    non-conservative residual r = (0, -0.25 C23 + w, w, 0, 0, 0), w = 0.028 (S23 C5 +
    C23 C4 S5); |r| <= 0.28 N m (< 0.7% of max |g2|). Checks the documented split."""
    h = 1e-6
    for q, _ in _random_states(11, 10):
        grad = np.array(
            [
                (_closed_form_potential(q + h * e) - _closed_form_potential(q - h * e)) / (2 * h)
                for e in np.eye(6)
            ]
        )
        s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        w = 0.028 * (s23 * math.cos(q[4]) + c23 * math.cos(q[3]) * math.sin(q[4]))
        residual = np.array([0.0, -0.25 * c23 + w, w, 0.0, 0.0, 0.0])
        # FD of a ~40 J potential, h = 1e-6: ~1e-8 error.
        np.testing.assert_allclose(dyn.gravity_torque(q), grad + residual, rtol=0, atol=1e-7)


def _closed_form_potential(q: Vec) -> float:
    """P (J) whose gradient is G up to the residual above (used by the plant energy test)."""
    s2, c2 = math.sin(q[1]), math.cos(q[1])
    s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
    c4, s5, c5 = math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
    return -37.2 * s2 + 8.4 * c23 - 1.02 * c2 + 0.25 * s23 + 0.028 * (c23 * c5 - s23 * c4 * s5)


def test_gravity_known_values() -> None:
    # q = 0: arm horizontal, g2 = -37.2 + 0 + 0, g3 = 0.25 (printed coefficients; exact).
    np.testing.assert_allclose(
        dyn.gravity_torque(np.zeros(6)), [0, -37.2, 0.25, 0, 0, 0], rtol=0, atol=1e-12
    )


# ----------------------------------------------------------------------------- friction
def test_friction_thesis_values_and_zero_at_rest() -> None:
    assert np.array_equal(dyn.friction_torque(np.zeros(6)), np.zeros(6))  # exactly 0
    assert np.array_equal(dyn.friction_torque(np.zeros(6), wrist=True), np.zeros(6))
    # Annex 4 at qd = +-1 rad/s (tolerance: float rounding of c + k).
    np.testing.assert_allclose(
        dyn.friction_torque(np.ones(6)), [13.37, 20.44, 9.20, 0, 0, 0], rtol=0, atol=1e-12
    )
    np.testing.assert_allclose(
        dyn.friction_torque(-np.ones(6)), [-11.71, -19.87, -8.59, 0, 0, 0], rtol=0, atol=1e-12
    )


def test_friction_dissipates_and_wrist_option() -> None:
    rng = np.random.default_rng(12)
    for _ in range(50):
        qd = rng.normal(0.0, 1.0, 6)
        f = dyn.friction_torque(qd, wrist=True)
        assert np.all(f * qd > 0.0)  # each joint: friction opposes motion
        assert np.array_equal(dyn.friction_torque(qd)[3:], np.zeros(3))  # default off
    f = dyn.friction_torque(np.array([0, 0, 0, 1.0, -1.0, 1.0]), wrist=True)
    # Corke 1994 data reflected to the joint side: about 1.26, -1.47, 0.52 N m.
    np.testing.assert_allclose(f[3:], [1.26, -1.47, 0.52], atol=0.01)


# ----------------------------------------------------------------------------- payload
def _tool_height(q: Vec, tool_length: float) -> float:
    return float(kin.frames(q, tool_length)[kin.TOOL_FRAME, 2, 3])


@pytest.mark.parametrize("tool_length", [0.0, params.DEFAULT_TOOL_LENGTH, 0.2])
def test_payload_torque_is_virtual_work_of_the_weight(tool_length: float) -> None:
    weight = 310.0
    h = 1e-6
    for q, _ in _random_states(13, 15):
        fd = np.array(
            [
                weight
                * (_tool_height(q + h * e, tool_length) - _tool_height(q - h * e, tool_length))
                / (2 * h)
                for e in np.eye(6)
            ]
        )
        tau = dyn.payload_torque(q, weight, tool_length)
        # W = 310 N times FD of a ~0.5 m height at h = 1e-6 (~1e-10 m rounding): 1e-6 N m.
        np.testing.assert_allclose(tau, fd, rtol=0, atol=1e-6)
        jv = kin.geometric_jacobian(q, tool_length)[:3]
        # Same quantity via the kinematic Jacobian: rounding only.
        np.testing.assert_allclose(tau, -jv.T @ np.array([0.0, 0.0, -weight]), atol=1e-9)


def test_payload_is_linear_and_zero_without_weight() -> None:
    q = _random_states(14, 1)[0][0]
    assert np.array_equal(dyn.payload_torque(q, 0.0), np.zeros(6))
    np.testing.assert_allclose(
        dyn.payload_torque(q, 200.0), 2.0 * dyn.payload_torque(q, 100.0), rtol=1e-14, atol=1e-13
    )


# ----------------------------------------------------------------------------- inverse/forward
def test_inverse_forward_round_trip() -> None:
    rng = np.random.default_rng(15)
    for q, qd in _random_states(16, 30):
        qdd = rng.normal(0.0, 5.0, 6)
        tau = dyn.inverse_dynamics(q, qd, qdd, payload=310.0)
        # Cholesky solve of an SPD matrix with condition ~40: relative error ~1e-14.
        np.testing.assert_allclose(
            dyn.forward_dynamics(q, qd, tau, payload=310.0), qdd, rtol=0, atol=1e-10
        )


def test_forward_dynamics_equals_dense_solve() -> None:
    rng = np.random.default_rng(17)
    for q, qd in _random_states(18, 20):
        tau = rng.normal(0.0, 30.0, 6)
        bias = (
            dyn.coriolis_torque(q, qd)
            + dyn.gravity_torque(q)
            + dyn.payload_torque(q, 250.0)
            + dyn.friction_torque(qd)
        )
        expected = np.linalg.solve(dyn.mass_matrix(q), tau - bias)
        # Two different factorisations of the same well-conditioned system: ~1e-13.
        np.testing.assert_allclose(
            dyn.forward_dynamics(q, qd, tau, payload=250.0), expected, rtol=0, atol=1e-10
        )


def test_model_matches_module_functions_and_scales() -> None:
    model = dyn.ClosedFormModel(payload=315.0, tool_length=0.1, friction=True)
    scaled = dyn.ClosedFormModel(
        payload=315.0, tool_length=0.1, inertia_scale=1.3, gravity_scale=0.7, friction_scale=2.0
    )
    for q, qd in _random_states(19, 10):
        qdd = np.linspace(-1.0, 1.0, 6)
        cqd = dyn.coriolis_torque(q, qd)
        g = dyn.gravity_torque(q)
        gl = dyn.payload_torque(q, 315.0, 0.1)
        f = dyn.friction_torque(qd)
        a = dyn.mass_matrix(q)
        # Same arithmetic regrouped: rounding only (1e-12 on O(100) N m).
        np.testing.assert_allclose(model.bias(q, qd), cqd + g + gl + f, atol=1e-11)
        np.testing.assert_allclose(
            model.inverse_dynamics(q, qd, qdd),
            dyn.inverse_dynamics(q, qd, qdd, payload=315.0, tool_length=0.1),
            atol=1e-11,
        )
        np.testing.assert_allclose(model.gravity(q), g + gl, atol=1e-11)
        mm, bb = model.mass_matrix_and_bias(q, qd)
        np.testing.assert_allclose(mm, a, atol=1e-15)
        np.testing.assert_allclose(bb, model.bias(q, qd), atol=1e-15)
        np.testing.assert_allclose(scaled.mass_matrix(q), 1.3 * a, atol=1e-12)
        np.testing.assert_allclose(
            scaled.bias(q, qd), 1.3 * cqd + 0.7 * g + gl + 2.0 * f, atol=1e-11
        )
        tau = scaled.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(scaled.forward_dynamics(q, qd, tau), qdd, atol=1e-10)
    no_fric = dyn.ClosedFormModel(friction=False)
    q0, qd1 = np.zeros(6), np.ones(6)
    # friction=False removes F (13.4 N m on joint 1 here) and nothing else: rounding only.
    np.testing.assert_allclose(
        no_fric.bias(q0, qd1), dyn.gravity_torque(q0) + dyn.coriolis_torque(q0, qd1), atol=1e-12
    )


# ----------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: dyn.mass_matrix(np.zeros(5)), "q"),
        (lambda: dyn.mass_matrix([0, 0, np.nan, 0, 0, 0]), "q"),
        (lambda: dyn.mass_matrix_derivatives(np.full(6, np.inf)), "q"),
        (lambda: dyn.coriolis_matrix(np.zeros(6), np.zeros(7)), "qd"),
        (lambda: dyn.coriolis_torque(np.zeros(6), [np.nan] * 6), "qd"),
        (lambda: dyn.gravity_torque(np.zeros((6, 1))), "q"),
        (lambda: dyn.friction_torque("abc"), "qd"),
        (lambda: dyn.payload_torque(np.zeros(6), np.nan), "weight"),
        (lambda: dyn.payload_torque(np.zeros(6), 10.0, tool_length=-1.0), "tool_length"),
        (lambda: dyn.inverse_dynamics(np.zeros(6), np.zeros(6), np.zeros(3)), "qdd"),
        (lambda: dyn.forward_dynamics(np.zeros(6), np.zeros(6), [1e400] * 6), "tau"),
        (
            lambda: dyn.forward_dynamics(np.zeros(6), np.zeros(6), np.zeros(6), payload="x"),  # type: ignore[arg-type]
            "payload",
        ),
        (lambda: dyn.ClosedFormModel(inertia_scale=0.0), "inertia_scale"),
        (lambda: dyn.ClosedFormModel(gravity_scale=-1.0), "gravity_scale"),
        (lambda: dyn.ClosedFormModel(friction_scale=np.inf), "friction_scale"),
        (
            lambda: dyn.ClosedFormModel().forward_dynamics(np.zeros(6), np.zeros(2), np.zeros(6)),
            "qd",
        ),
        (lambda: dyn.ClosedFormModel().bias(np.zeros(6, dtype=np.int64) + 1, [0] * 5), "qd"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_parameter(
    call: Callable[[], object], name: str
) -> None:
    with pytest.raises(ValueError, match=name):
        call()


def test_inputs_accept_lists_and_integer_arrays() -> None:
    q = [0, 1, 2, 0, 1, 0]
    np.testing.assert_array_equal(dyn.mass_matrix(q), dyn.mass_matrix(np.array(q, dtype=float)))
    np.testing.assert_array_equal(
        dyn.gravity_torque(np.array(q)), dyn.gravity_torque(np.array(q, dtype=float))
    )
    # a huge but finite vector whose sum overflows must not be rejected
    big = np.array([1e308, 1e308, 0, 0, 0, 0])
    assert np.all(np.isfinite(dyn.friction_torque(big * 1e-300)))
    dyn.mass_matrix(big)
