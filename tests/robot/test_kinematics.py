"""Forward kinematics, Jacobians, Euler angles and task definitions (puma_gym.robot.kinematics).

Tolerances: FK values are sums of a few products of O(1) m quantities, exact to ~1e-15;
1e-12 leaves room for accumulation over six 4x4 products. Finite-difference checks use
central differences with step h: truncation error ~ h^2 |f'''| and rounding ~ eps |f| / h,
so for h = 1e-6 and |f''' | <~ 10 the error is ~ 1e-11 + 1e-10; tolerances of 1e-7 leave
three orders of margin while still catching any sign or factor error (those are O(0.1)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from puma_gym.robot import ik
from puma_gym.robot import kinematics as kin
from puma_gym.robot.params import MDH_A_PREV, MDH_ALPHA_PREV, MDH_D

L6 = 0.05625
D2, D3, D4 = float(MDH_D[1]), float(MDH_D[2]), float(MDH_D[3])
A2, A3 = float(MDH_A_PREV[2]), float(MDH_A_PREV[3])
H = 1e-6  # central-difference step (rad), see module docstring


def random_configs(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, size=(n, 6))


def regular_configs(n: int, seed: int, min_sin_beta: float = 0.2) -> list[np.ndarray]:
    """Random q away from the Euler singularity and from arm singularities."""
    out = []
    for q in random_configs(20 * n, seed):
        beta = kin.euler_zyz(kin.tool_pose(q, L6))[1]
        sv = np.linalg.svd(kin.geometric_jacobian(q, L6), compute_uv=False)
        if math.sin(beta) > min_sin_beta and sv.min() > 0.02:
            out.append(q)
        if len(out) == n:
            return out
    raise AssertionError("not enough regular configurations")


def skew_to_vec(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1] - S[1, 2], S[0, 2] - S[2, 0], S[1, 0] - S[0, 1]]) / 2.0


# ----------------------------------------------------------------------------------------
# FK
# ----------------------------------------------------------------------------------------


def test_fk_matches_thesis_closed_forms_3_16_to_3_18() -> None:
    for q in random_configs(200, 0):
        o = kin.joint_origins(q, L6)
        c1, s1 = math.cos(q[0]), math.sin(q[0])
        c2, s2 = math.cos(q[1]), math.sin(q[1])
        c23, s23 = math.cos(q[1] + q[2]), math.sin(q[1] + q[2])
        p2 = np.array([-s1 * D2, c1 * D2, 0.0])
        p3 = np.array([c1 * c2 * A2 - s1 * (D2 + D3), s1 * c2 * A2 + c1 * (D2 + D3), -s2 * A2])
        k = c23 * A3 + s23 * D4 + c2 * A2
        p4 = np.array(
            [c1 * k - s1 * (D2 + D3), s1 * k + c1 * (D2 + D3), c23 * D4 - s23 * A3 - s2 * A2]
        )
        # 1e-12 m: rounding of a few products of O(1) m terms (module docstring)
        np.testing.assert_allclose(o[2], p2, atol=1e-12)
        np.testing.assert_allclose(o[3], p3, atol=1e-12)
        np.testing.assert_allclose(o[4], p4, atol=1e-12)
        # frames 4, 5, 6 share the wrist centre; O0 = O1 = base origin
        np.testing.assert_allclose(o[5], p4, atol=1e-12)
        np.testing.assert_allclose(o[6], p4, atol=1e-12)
        np.testing.assert_allclose(o[0], 0.0, atol=0)
        np.testing.assert_allclose(o[1], 0.0, atol=1e-15)


def test_frames_equal_composition_of_mdh_transforms() -> None:
    for q in random_configs(50, 1):
        expected = [np.eye(4)]
        for i in range(6):
            expected.append(
                expected[-1] @ kin.mdh_transform(MDH_ALPHA_PREV[i], MDH_A_PREV[i], q[i], MDH_D[i])
            )
        tool = np.eye(4)
        tool[2, 3] = L6
        expected.append(expected[-1] @ tool)
        # 1e-14: the fast path rounds cos(+-pi/2) = 6e-17 to 0; errors stay at rounding level
        np.testing.assert_allclose(kin.frames(q, L6), np.array(expected), atol=1e-14)


def test_frames_are_rigid_transforms_and_tool_is_on_z6() -> None:
    for q in random_configs(20, 2):
        fr = kin.frames(q, 0.2)
        for T in fr:
            R = T[:3, :3]
            # 1e-13: orthonormality error of a product of 7 exact rotations (rounding)
            np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-13)
            np.testing.assert_allclose(T[3], [0, 0, 0, 1], atol=0)
        np.testing.assert_allclose(fr[7, :3, :3], fr[6, :3, :3], atol=0)
        np.testing.assert_allclose(fr[7, :3, 3], fr[6, :3, 3] + 0.2 * fr[6, :3, 2], atol=1e-15)
        np.testing.assert_allclose(kin.tool_pose(q, 0.2), fr[7], atol=0)


def test_zero_pose() -> None:
    """Thesis zero pose: upper arm along x0, forearm vertical, offset D along y0."""
    T = kin.tool_pose(np.zeros(6), L6)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-15)
    np.testing.assert_allclose(T[:3, 3], [A2 + A3, D2 + D3, D4 + L6], atol=1e-15)


# ----------------------------------------------------------------------------------------
# Jacobians vs finite differences
# ----------------------------------------------------------------------------------------


def test_geometric_jacobian_matches_finite_differences() -> None:
    for q in random_configs(30, 3):
        J = kin.geometric_jacobian(q, L6)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = H
            Tp, Tm = kin.tool_pose(q + dq, L6), kin.tool_pose(q - dq, L6)
            v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * H)
            # dR/dq R^T = skew(omega) (central difference, R taken at q)
            w = skew_to_vec((Tp[:3, :3] - Tm[:3, :3]) / (2 * H) @ kin.tool_pose(q, L6)[:3, :3].T)
            # 1e-7: central-difference error (module docstring)
            np.testing.assert_allclose(J[:3, j], v, atol=1e-7)
            np.testing.assert_allclose(J[3:, j], w, atol=1e-7)


def test_point_jacobian_of_link_points_matches_finite_differences() -> None:
    for q in random_configs(20, 4):
        fr = kin.frames(q, L6)
        for link, local in ((2, np.array([0.2, 0.01, -0.03])), (3, np.array([0.0, 0.3, 0.02]))):
            point = fr[link, :3, :3] @ local + fr[link, :3, 3]
            J = kin.point_jacobian(q, link, point, L6)
            for j in range(6):
                dq = np.zeros(6)
                dq[j] = H
                fp, fm = kin.frames(q + dq, L6), kin.frames(q - dq, L6)
                pp = fp[link, :3, :3] @ local + fp[link, :3, 3]
                pm = fm[link, :3, :3] @ local + fm[link, :3, 3]
                np.testing.assert_allclose(J[:, j], (pp - pm) / (2 * H), atol=1e-7)


@pytest.mark.parametrize("task", kin.TASKS)
def test_task_jacobian_matches_finite_differences(task: str) -> None:
    for q in regular_configs(25, 5):
        J = kin.task_jacobian(q, task, L6)
        assert J.shape == (kin.task_dim(task), 6)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = H
            xp = kin.task_coordinates(q + dq, task, L6)
            xm = kin.task_coordinates(q - dq, task, L6)
            fd = kin.task_error(xp, xm, task) / (2 * H)  # wrapped angle difference
            # 1e-7 with sin(beta) > 0.2: angle rows carry 1/sin(beta) <= 5 (docstring)
            np.testing.assert_allclose(J[:, j], fd, atol=1e-7)


@pytest.mark.parametrize("task", kin.TASKS)
def test_task_jacobian_dot_qd_matches_finite_differences(task: str) -> None:
    rng = np.random.default_rng(6)
    for q in regular_configs(25, 6):
        qd = rng.normal(scale=1.5, size=6)
        got = kin.task_jacobian_dot_qd(q, qd, task, L6)
        Jp = kin.task_jacobian(q + H * qd, task, L6)
        Jm = kin.task_jacobian(q - H * qd, task, L6)
        fd = (Jp - Jm) / (2 * H) @ qd
        # 1e-6: FD of J (itself O(1)) along |qd| ~ 4 rad/s, times qd again: error ~ 1e-9
        # * |qd|^3 plus 1/sin(beta)^2 <= 25 amplification on angle rows
        np.testing.assert_allclose(got, fd, atol=1e-6)


@pytest.mark.parametrize("task", kin.TASKS)
def test_task_state_is_consistent_with_separate_calls(task: str) -> None:
    rng = np.random.default_rng(7)
    for q in regular_configs(10, 7):
        qd = rng.normal(size=6)
        st = kin.task_state(q, qd, task, L6)
        fr = kin.frames(q, L6)
        # 1e-14: same arithmetic on the same frames (only the evaluation path differs)
        np.testing.assert_allclose(st.X, kin.task_coordinates(q, task, L6), atol=1e-14)
        np.testing.assert_allclose(st.J, kin.task_jacobian(q, task, L6), atol=1e-14)
        np.testing.assert_allclose(st.X_dot, st.J @ qd, atol=1e-13)
        np.testing.assert_allclose(
            st.Jdot_qd, kin.task_jacobian_dot_qd_from_frames(fr, qd, task), atol=1e-14
        )
        np.testing.assert_allclose(st.J, kin.task_jacobian_from_frames(fr, task), atol=1e-14)
        np.testing.assert_allclose(st.X, kin.task_coordinates_from_frames(fr, task), atol=1e-14)
        # X_dot against a finite difference of X along qd
        fd = kin.task_error(
            kin.task_coordinates(q + H * qd, task, L6),
            kin.task_coordinates(q - H * qd, task, L6),
            task,
        ) / (2 * H)
        np.testing.assert_allclose(st.X_dot, fd, atol=1e-7)


def test_tool_bias_acceleration_matches_second_difference_of_position() -> None:
    """Jv_dot qd = d^2/dt^2 P_T(q + t qd) at t = 0 (qdd = 0): second central difference."""
    rng = np.random.default_rng(8)
    h = 1e-4  # second difference: truncation h^2 |f''''| ~ 1e-8, rounding eps/h^2 ~ 2e-8
    for q in random_configs(20, 8):
        qd = rng.normal(size=6)
        _, bias = kin.tool_twist_and_bias_from_frames(kin.frames(q, L6), qd)
        p = [kin.tool_pose(q + s * h * qd, L6)[:3, 3] for s in (-1, 0, 1)]
        fd = (p[0] - 2 * p[1] + p[2]) / h**2
        np.testing.assert_allclose(bias[:3], fd, atol=1e-6)


# ----------------------------------------------------------------------------------------
# Null spaces (SPEC section 3)
# ----------------------------------------------------------------------------------------


def test_thesis_task_null_space_is_joint_6_only() -> None:
    for q in regular_configs(30, 9):
        J = kin.task_jacobian(q, "thesis", L6)
        _, s, vt = np.linalg.svd(J)
        assert s.min() > 1e-3  # rank 5 away from singularities
        n = vt[-1] * np.sign(vt[-1, 5])
        # 1e-9: exact in exact arithmetic (column 6 of J is z6 x l6 z6 = 0 and alpha, beta
        # rates are orthogonal to the approach vector); rounding leaves ~1e-16 / s.min()
        np.testing.assert_allclose(n, [0, 0, 0, 0, 0, 1], atol=1e-9)
        np.testing.assert_allclose(J[:, 5], 0.0, atol=1e-12)


def test_vertical_free_null_space_is_rotation_about_world_vertical_through_tool() -> None:
    for q in regular_configs(30, 10):
        J = kin.task_jacobian(q, "vertical_free", L6)
        _, s, vt = np.linalg.svd(J)
        assert s.min() > 1e-3
        n = vt[-1]
        twist = kin.geometric_jacobian(q, L6) @ n
        # tool point fixed, angular velocity along z0 (1e-9: exact up to rounding / s.min())
        np.testing.assert_allclose(twist[:5], 0.0, atol=1e-9)
        assert abs(twist[5]) > 1e-3
        # joints 1-3 move a little (wrist centre on a circle of radius l6 sin(beta))
        assert np.linalg.norm(n[:3]) > 1e-4
        # wrist-centre velocity = omega x (P_w - P_T) = twist_z * z0 x (-l6 a)
        fr = kin.frames(q, L6)
        a = fr[7, :3, 2]
        v_w = kin.point_jacobian(q, 6, fr[6, :3, 3], L6) @ n
        np.testing.assert_allclose(v_w, np.cross([0, 0, twist[5]], -L6 * a), atol=1e-9)


def test_vertical_free_null_space_equals_geometric_rows_constraint() -> None:
    """Rows (vx, vy, vz, wx, wy) of the geometric Jacobian have the same null space."""
    for q in regular_configs(10, 11):
        J = kin.task_jacobian(q, "vertical_free", L6)
        G = kin.geometric_jacobian(q, L6)[:5]
        n_task = np.linalg.svd(J)[2][-1]
        n_geo = np.linalg.svd(G)[2][-1]
        assert abs(abs(n_task @ n_geo) - 1.0) < 1e-9


def test_position_task_has_three_dimensional_null_space() -> None:
    for q in regular_configs(20, 12):
        J = kin.task_jacobian(q, "position", L6)
        s = np.linalg.svd(J, compute_uv=False)
        assert J.shape == (3, 6) and s.min() > 1e-3
        null = np.linalg.svd(J)[2][3:]
        np.testing.assert_allclose(J @ null.T, 0.0, atol=1e-12)
        assert np.linalg.matrix_rank(null) == 3


def test_wrist_singularity_makes_geometric_jacobian_rank_deficient() -> None:
    q = np.array([0.3, -0.4, 0.6, 0.4, 0.0, 0.2])  # q5 = 0: axes 4 and 6 aligned
    s = np.linalg.svd(kin.geometric_jacobian(q, L6), compute_uv=False)
    assert s.min() < 1e-12


# ----------------------------------------------------------------------------------------
# Euler angles
# ----------------------------------------------------------------------------------------


def random_rotations(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        qw, qx, qy, qz = rng.normal(size=4) / 1.0
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
        out.append(
            np.array(
                [
                    [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                    [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                    [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)],
                ]
            )
        )
    return out


def test_euler_zyz_uses_thesis_formulas() -> None:
    for R in random_rotations(50, 13):
        a, b, g = kin.euler_zyz(R)
        assert a == math.atan2(R[1, 2], R[0, 2])
        assert b == math.atan2(math.hypot(R[2, 0], R[2, 1]), R[2, 2])
        assert g == math.atan2(R[2, 1], -R[2, 0])


def test_euler_round_trip_rotation_to_angles_to_rotation() -> None:
    for R in random_rotations(200, 14):
        a, b, g = kin.euler_zyz(R)
        assert 0.0 <= b <= math.pi
        # 1e-12: rounding of trig functions of O(1) angles (plus 1/sin(beta) for near-poles)
        np.testing.assert_allclose(kin.euler_to_rotation(a, b, g), R, atol=1e-12)


def test_euler_round_trip_angles_to_rotation_to_angles() -> None:
    rng = np.random.default_rng(15)
    for _ in range(200):
        a, g = rng.uniform(-math.pi, math.pi, size=2)
        b = rng.uniform(0.01, math.pi - 0.01)
        got = kin.euler_zyz(kin.euler_to_rotation(a, b, g))
        # 1e-10: atan2 of entries scaled by sin(beta) >= 0.01 (error eps / sin(beta))
        np.testing.assert_allclose(kin.wrap_angle(got - [a, b, g]), 0.0, atol=1e-10)


def test_euler_at_representation_singularity() -> None:
    for b in (0.0, math.pi):
        R = kin.euler_to_rotation(0.7, b, -0.4)
        a, bb, g = kin.euler_zyz(R)
        assert a == 0.0 and abs(bb - b) < 1e-12
        np.testing.assert_allclose(kin.euler_to_rotation(a, bb, g), R, atol=1e-12)


def test_euler_accepts_homogeneous_transform() -> None:
    T = np.eye(4)
    T[:3, :3] = kin.euler_to_rotation(0.1, 0.2, 0.3)
    np.testing.assert_allclose(kin.euler_zyz(T), [0.1, 0.2, 0.3], atol=1e-14)


def test_euler_rate_matrix_maps_angle_rates_to_angular_velocity() -> None:
    rng = np.random.default_rng(16)
    for _ in range(50):
        phi = np.array([rng.uniform(-3, 3), rng.uniform(0.2, 2.9), rng.uniform(-3, 3)])
        phid = rng.normal(size=3)
        Rp = kin.euler_to_rotation(*(phi + H * phid))
        Rm = kin.euler_to_rotation(*(phi - H * phid))
        R0 = kin.euler_to_rotation(*phi)
        omega = skew_to_vec((Rp - Rm) / (2 * H) @ R0.T)
        E = kin.euler_rate_matrix(phi[0], phi[1])
        np.testing.assert_allclose(E @ phid, omega, atol=1e-8)
        np.testing.assert_allclose(
            kin.euler_rate_matrix_inverse(phi[0], phi[1]), np.linalg.inv(E), atol=1e-12
        )
        assert abs(np.linalg.det(E) + math.sin(phi[1])) < 1e-12


def test_euler_rate_inverse_raises_at_singularity() -> None:
    with pytest.raises(kin.EulerSingularityError, match="beta"):
        kin.euler_rate_matrix_inverse(0.3, 0.0)


def test_task_jacobian_raises_at_vertical_approach() -> None:
    T = np.eye(4)
    T[:3, 3] = [0.4, 0.2, 0.3]  # approach vector = z0: beta = 0
    q = ik.ik_pose(T, L6, ("left", "down", "noflip"))
    with pytest.raises(ValueError, match="beta"):
        kin.task_jacobian(q, "thesis", L6)
    kin.task_jacobian(q, "position", L6)  # no angles, no singularity


# ----------------------------------------------------------------------------------------
# Angles, tasks, errors
# ----------------------------------------------------------------------------------------


def test_wrap_angle_range_and_types() -> None:
    assert kin.wrap_angle(math.pi) == math.pi
    assert kin.wrap_angle(-math.pi) == math.pi
    assert abs(kin.wrap_angle(3 * math.pi) - math.pi) < 1e-15
    assert kin.wrap_angle(0.5) == 0.5
    # pi + tiny: np.mod rounding must not produce -pi (the interval is open at -pi)
    assert kin.wrap_angle(math.pi + 1e-17) == math.pi
    assert kin.wrap_angle(-math.pi + 1e-16) > -math.pi
    assert isinstance(kin.wrap_angle(1.0), float)
    x = np.linspace(-20, 20, 1001)
    w = kin.wrap_angle(x)
    assert isinstance(w, np.ndarray) and w.shape == x.shape
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    # w - x is a multiple of 2 pi (1e-12: rounding of |x| <= 20)
    k = (w - x) / (2 * math.pi)
    np.testing.assert_allclose(k, np.round(k), atol=1e-12)


def test_tasks_and_dimensions() -> None:
    assert kin.TASKS == ("thesis", "vertical_free", "position")
    assert [kin.task_dim(t) for t in kin.TASKS] == [5, 5, 3]
    assert kin.task_angle_indices("thesis") == (3, 4)
    assert kin.task_angle_indices("position") == ()


def test_task_coordinates_definitions() -> None:
    q = np.array([0.3, -0.4, 0.6, 0.4, 1.0, 0.2])
    T = kin.tool_pose(q, L6)
    a, b, g = kin.euler_zyz(T)
    p = T[:3, 3]
    np.testing.assert_allclose(kin.task_coordinates(q, "thesis", L6), [*p, a, b], atol=0)
    np.testing.assert_allclose(kin.task_coordinates(q, "vertical_free", L6), [*p, b, g], atol=0)
    np.testing.assert_allclose(kin.task_coordinates(q, "position", L6), p, atol=0)


def test_vertical_rotation_changes_alpha_only() -> None:
    """Rz(theta) R has Euler angles (alpha + theta, beta, gamma): vertical_free's free motion."""
    for R in random_rotations(50, 17):
        a, b, g = kin.euler_zyz(R)
        a2, b2, g2 = kin.euler_zyz(kin.rotation_z(0.8) @ R)
        assert abs(kin.wrap_angle(a2 - a - 0.8)) < 1e-10
        assert abs(b2 - b) < 1e-12 and abs(kin.wrap_angle(g2 - g)) < 1e-10


def test_task_error_wraps_angles_only() -> None:
    e = kin.task_error([1.0, 0, 0, math.pi - 0.1, 0.5], [0.5, 0, 0, -math.pi + 0.1, 0.4], "thesis")
    np.testing.assert_allclose(e, [0.5, 0, 0, -0.2, 0.1], atol=1e-12)
    e = kin.task_error([10.0, 0, 0], [0.0, 0, 0], "position")
    np.testing.assert_allclose(e, [10.0, 0, 0], atol=0)  # positions are not wrapped


# ----------------------------------------------------------------------------------------
# Bad inputs
# ----------------------------------------------------------------------------------------


def test_unknown_task_names_task_and_lists_allowed_values() -> None:
    for fn in (
        lambda: kin.task_dim("xyz"),
        lambda: kin.task_coordinates(np.zeros(6), "xyz"),
        lambda: kin.task_jacobian(np.zeros(6), "xyz"),
        lambda: kin.task_jacobian_dot_qd(np.zeros(6), np.zeros(6), "xyz"),
        lambda: kin.task_error(np.zeros(5), np.zeros(5), "xyz"),
    ):
        with pytest.raises(
            ValueError, match=r"task must be one of .*thesis.*vertical_free.*position"
        ):
            fn()


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: kin.frames(np.zeros(5)), "q"),
        (lambda: kin.frames([0, 0, 0, 0, 0, np.nan]), "q"),
        (lambda: kin.frames("abc"), "q"),
        (lambda: kin.frames(np.zeros(6), -0.1), "tool_length"),
        (lambda: kin.frames(np.zeros(6), np.inf), "tool_length"),
        (lambda: kin.task_jacobian(np.zeros(6), "thesis", 2.0), "tool_length"),
        (lambda: kin.task_jacobian_dot_qd(np.zeros(6), np.zeros(3), "thesis"), "qd"),
        (lambda: kin.task_jacobian_dot_qd(np.zeros(6), [np.inf] * 6, "position"), "qd"),
        (lambda: kin.task_error(np.zeros(4), np.zeros(5), "thesis"), "X_d"),
        (lambda: kin.task_error(np.zeros(5), np.zeros(3), "thesis"), "X"),
        (lambda: kin.euler_zyz(np.eye(2)), "R"),
        (lambda: kin.euler_zyz(np.full((3, 3), np.nan)), "R"),
        (lambda: kin.task_jacobian_from_frames(np.zeros((7, 4, 4)), "thesis"), "fr"),
    ],
)
def test_bad_inputs_raise_value_error_naming_parameter(call, name: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        call()
