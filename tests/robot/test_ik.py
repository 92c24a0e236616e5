"""Analytic IK, branches, generalised inverse, CLIK and self-motion reach (puma_gym.robot.ik).

Tolerances: an FK round trip of an analytic IK is exact up to rounding amplified near
singularities (asin/atan2 of nearly degenerate arguments): observed <= 1e-11 m on random
poses, so 1e-9 (m and rotation-matrix entries) flags any wrong branch or formula (those
give O(0.1) errors) with margin. Recovering the original q on its own branch is checked
at 1e-6 rad, and only away from singularities (margin 1e-3 in the sign conditions), where
the angles are well conditioned.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from puma_gym.robot import ik
from puma_gym.robot import kinematics as kin

L6 = 0.05625
Q_REG = np.array([0.3, -0.4, 0.6, 0.4, 1.0, 0.2])
"""A comfortable configuration: mid-workspace, min singular value of J about 0.17."""

angles = st.floats(-math.pi, math.pi, allow_nan=False)
configs = st.lists(angles, min_size=6, max_size=6).map(np.array)
tool_lengths = st.sampled_from([0.0, L6, 0.15, 0.3])


def singular_margins(q: np.ndarray) -> tuple[float, float, float]:
    """|K| (m), |cos(q3 + psi)|, |sin q5|: distances to the three branch boundaries."""
    c2 = math.cos(q[1])
    c23, s23 = math.cos(q[1] + q[2]), math.sin(q[1] + q[2])
    reach = c2 * ik.A2 + c23 * ik.A3 + s23 * ik.D4
    return abs(reach), abs(math.cos(q[2] + ik.ELBOW_PSI)), abs(math.sin(q[4]))


def assert_pose_close(T1: np.ndarray, T2: np.ndarray) -> None:
    # 1e-9: see module docstring
    np.testing.assert_allclose(T1, T2, atol=1e-9)


# ----------------------------------------------------------------------------------------
# Round trips
# ----------------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(q=configs, l6=tool_lengths)
# found by hypothesis: q5 = 1e-12 made q4 ill conditioned (fixed by solving q6 from R36)
@example(q=np.array([0.0, 0.0, 1.0, 0.0, 1e-12, 1.0]), l6=0.0)
@example(q=np.array([0.0, 0.0, 0.0, 0.0, 0.0, -math.pi + 4e-16]), l6=0.0)  # wrap at -pi
def test_ik_all_round_trip_every_branch(q: np.ndarray, l6: float) -> None:
    T = kin.tool_pose(q, l6)
    sols = ik.ik_solutions(T, l6)
    assert list(sols) == list(ik.ALL_BRANCHES)  # reachable by construction: 8 solutions
    for branch, s in sols.items():
        assert s.shape == (6,) and np.all(s > -math.pi) and np.all(s <= math.pi)
        assert_pose_close(kin.tool_pose(s, l6), T)
        if min(singular_margins(s)) > 1e-9:
            assert ik.branch_of(s) == branch
    # the original configuration is the solution on its own branch
    if min(singular_margins(q)) > 1e-3:
        own = sols[ik.branch_of(q)]
        np.testing.assert_allclose(kin.wrap_angle(own - q), 0.0, atol=1e-6)
    # ik_all is the same list, ik_pose the same per branch
    for s_all, s in zip(ik.ik_all(T, l6), sols.values(), strict=True):
        np.testing.assert_array_equal(s_all, s)


@pytest.mark.parametrize("branch", ik.ALL_BRANCHES, ids=lambda b: b.code)
def test_ik_pose_each_branch(branch: ik.IKBranch) -> None:
    rng = np.random.default_rng(0)
    for _ in range(100):
        T = kin.tool_pose(rng.uniform(-math.pi, math.pi, 6), L6)
        s = ik.ik_pose(T, L6, branch)
        assert_pose_close(kin.tool_pose(s, L6), T)
        if min(singular_margins(s)) > 1e-9:
            assert ik.branch_of(s) == branch
        # tuple and code forms are accepted
        np.testing.assert_array_equal(
            ik.ik_pose(T, L6, (branch.shoulder, branch.elbow, branch.wrist)), s
        )
        np.testing.assert_array_equal(ik.ik_pose(T, L6, branch.code), s)


def test_eight_distinct_solutions_away_from_singularities() -> None:
    sols = ik.ik_all(kin.tool_pose(Q_REG, L6), L6)
    assert len(sols) == 8
    for i in range(8):
        for j in range(i):
            assert np.linalg.norm(kin.wrap_angle(sols[i] - sols[j])) > 0.1


def test_branch_sign_conditions_on_known_poses() -> None:
    # thesis zero pose: arm reaches along +x1 (K = a2 + a3 > 0), forearm vertical with
    # the elbow at shoulder height, below the shoulder-wrist line; q5 = 0 counts as noflip
    assert ik.branch_of(np.zeros(6)) == ik.IKBranch("left", "down", "noflip")
    # raised elbow, forearm pointing forward and down
    q = np.array([0.0, -math.pi / 4, 3 * math.pi / 4, 0.0, 0.5, 0.0])
    assert ik.branch_of(q) == ik.IKBranch("left", "up", "noflip")
    fr = kin.frames(q, L6)
    o2, o3, o4 = fr[2, :3, 3], fr[3, :3, 3], fr[4, :3, 3]
    # elbow above the O2 -> O4 line at the elbow's reach (geometric meaning of "up")
    lam = (o3[0] - o2[0]) / (o4[0] - o2[0])
    assert o3[2] > o2[2] + lam * (o4[2] - o2[2])
    q[4] = -0.5
    assert ik.branch_of(q).wrist == "flip"
    # shoulder right: the arm reaches backwards over the shoulder (K < 0)
    q = np.array([0.0, math.pi - 0.3, 0.2, 0.0, 0.5, 0.0])
    assert ik.branch_of(q).shoulder == "right"


def test_elbow_up_means_elbow_above_shoulder_wrist_line_for_both_shoulders() -> None:
    rng = np.random.default_rng(1)
    checked = 0
    for q in rng.uniform(-math.pi, math.pi, size=(400, 6)):
        if min(singular_margins(q)[:2]) < 1e-2:
            continue
        fr = kin.frames(q, L6)
        o2, o3, o4 = fr[2, :3, 3], fr[3, :3, 3], fr[4, :3, 3]
        # vertical arm-plane coordinates: horizontal reach along x1, height z
        x1 = fr[1, :3, 0]
        k3, k4 = x1 @ (o3 - o2), x1 @ (o4 - o2)
        if abs(k4) < 1e-3:
            continue
        # "up": the elbow is higher than the O2 -> O4 line at the elbow's reach
        z_line = o2[2] + (k3 / k4) * (o4[2] - o2[2])
        assert (ik.branch_of(q).elbow == "up") == (o3[2] > z_line)
        checked += 1
    assert checked > 300


def test_ik_nearest_picks_own_branch_and_unwraps() -> None:
    rng = np.random.default_rng(2)
    for q in rng.uniform(-math.pi, math.pi, size=(100, 6)):
        if min(singular_margins(q)) < 1e-2:
            continue
        T = kin.tool_pose(q, L6)
        q_ref = q + rng.normal(scale=0.01, size=6)
        got = ik.ik_nearest(T, L6, q_ref)
        np.testing.assert_allclose(got, q, atol=1e-6)
    # unwrapping: a reference beyond +pi gets a solution beyond +pi, not a 2 pi jump
    q = Q_REG.copy()
    q[5] = math.pi - 0.01
    ref = q.copy()
    ref[5] += 0.02  # = pi + 0.01
    got = ik.ik_nearest(kin.tool_pose(q, L6), L6, ref)
    assert abs(got[5] - (math.pi - 0.01)) < 1e-9


def test_wrist_singularity_round_trip_and_hint() -> None:
    for q5 in (0.0, 1e-14, 1e-12, 1e-9, 1e-6, math.pi, math.pi - 1e-11, -1e-10):
        q = Q_REG.copy()
        q[4] = q5  # (near) axes 4 and 6 aligned: only q4 +- q6 is well defined
        T = kin.tool_pose(q, L6)
        for s in ik.ik_all(T, L6):
            assert_pose_close(kin.tool_pose(s, L6), T)
    q = Q_REG.copy()
    q[4] = 0.0
    T = kin.tool_pose(q, L6)
    got = ik.ik_nearest(T, L6, q)
    np.testing.assert_allclose(got, q, atol=1e-9)  # q4 taken from the reference


def test_unreachable_poses_raise_value_error_naming_target() -> None:
    far = np.eye(4)
    far[:3, 3] = [1.5, 0.0, 0.0]
    with pytest.raises(ValueError, match="T_tool.*unreachable"):
        ik.ik_pose(far, L6, "lun")
    assert ik.ik_all(far, L6) == []
    with pytest.raises(ik.IKUnreachable, match="T_tool"):
        ik.ik_nearest(far, L6, np.zeros(6))
    # wrist centre inside the shoulder-offset cylinder (on axis 1)
    inside = np.eye(4)
    inside[:3, 3] = [0.0, 0.0, 0.3 + L6]
    with pytest.raises(ValueError, match="cylinder"):
        ik.ik_pose(inside, L6, "lun")


# ----------------------------------------------------------------------------------------
# Task-level IK
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("task", kin.TASKS)
def test_ik_task_round_trip(task: str) -> None:
    rng = np.random.default_rng(3)
    n = 0
    for q in rng.uniform(-math.pi, math.pi, size=(200, 6)):
        if min(singular_margins(q)) < 1e-3:
            continue
        a, b, g = kin.euler_zyz(kin.tool_pose(q, L6))
        if math.sin(b) < 1e-3:
            continue
        X = kin.task_coordinates(q, task, L6)
        free = {"thesis": g, "vertical_free": a, "position": (a, b, g)}[task]
        s = ik.ik_task(X, task, L6, ik.branch_of(q), free)
        np.testing.assert_allclose(kin.wrap_angle(s - q), 0.0, atol=1e-6)
        # any other free value still realises X (checked through FK)
        other = {"thesis": g + 1.0, "vertical_free": a + 0.3, "position": (a, b, g + 1.0)}[task]
        try:
            s2 = ik.ik_task(X, task, L6, ik.branch_of(q), other)
        except ik.IKUnreachable:
            continue
        np.testing.assert_allclose(
            kin.task_error(X, kin.task_coordinates(s2, task, L6), task), 0.0, atol=1e-9
        )
        n += 1
    assert n > 50


def test_ik_task_free_gamma_moves_joint_6_only() -> None:
    X = kin.task_coordinates(Q_REG, "thesis", L6)
    g0 = kin.euler_zyz(kin.tool_pose(Q_REG, L6))[2]
    for dg in (-2.0, 0.5, 3.0):
        s = ik.ik_task(X, "thesis", L6, ik.branch_of(Q_REG), g0 + dg)
        np.testing.assert_allclose(s[:5], Q_REG[:5], atol=1e-9)
        assert abs(kin.wrap_angle(s[5] - Q_REG[5] - dg)) < 1e-9


def test_vertical_free_alpha_derivative_is_null_space_direction() -> None:
    """d q / d alpha along the IK solution spans the null space of the vertical_free task."""
    X = kin.task_coordinates(Q_REG, "vertical_free", L6)
    a0 = kin.euler_zyz(kin.tool_pose(Q_REG, L6))[0]
    h = 1e-6
    br = ik.branch_of(Q_REG)
    dq = (
        ik.ik_task(X, "vertical_free", L6, br, a0 + h)
        - ik.ik_task(X, "vertical_free", L6, br, a0 - h)
    ) / (2 * h)
    J = kin.task_jacobian(Q_REG, "vertical_free", L6)
    np.testing.assert_allclose(J @ dq, 0.0, atol=1e-7)  # central-difference accuracy
    twist = kin.geometric_jacobian(Q_REG, L6) @ dq
    np.testing.assert_allclose(twist, [0, 0, 0, 0, 0, 1.0], atol=1e-7)  # unit rate about z0
    assert np.linalg.norm(dq[:3]) > 1e-3  # joints 1-3 move


# ----------------------------------------------------------------------------------------
# Generalised inverse, projector, CLIK
# ----------------------------------------------------------------------------------------


def test_pseudo_inverse_and_projector() -> None:
    for task in kin.TASKS:
        J = kin.task_jacobian(Q_REG, task, L6)
        Jp = ik.pseudo_inverse(J)
        m = J.shape[0]
        # 1e-12: a well-conditioned (cond < 30) 5x6 solve, rounding only
        np.testing.assert_allclose(J @ Jp, np.eye(m), atol=1e-12)
        np.testing.assert_allclose(Jp, np.linalg.pinv(J), atol=1e-10)
        P = ik.null_space_projector(J)
        np.testing.assert_allclose(P @ P, P, atol=1e-12)
        np.testing.assert_allclose(P, P.T, atol=1e-12)
        np.testing.assert_allclose(J @ P, 0.0, atol=1e-12)
        assert round(float(np.trace(P))) == 6 - m
    # thesis projector is e6 e6^T
    P = ik.null_space_projector(kin.task_jacobian(Q_REG, "thesis", L6))
    expected = np.zeros((6, 6))
    expected[5, 5] = 1.0
    np.testing.assert_allclose(P, expected, atol=1e-9)


def test_damped_pseudo_inverse_near_singularity() -> None:
    J = np.array([[1.0, 0.0, 0.0], [0.0, 1e-9, 0.0]])
    with pytest.raises(ValueError, match="damping"):
        ik.pseudo_inverse(np.array([[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]))
    Jd = ik.pseudo_inverse(J, damping=0.01)
    assert np.abs(Jd).max() <= 1.0 / (2 * 0.01) + 1e-12  # documented bound 1/(2 damping)
    assert np.abs(ik.pseudo_inverse(J)).max() > 1e8  # undamped blows up
    with pytest.raises(ValueError, match="damping"):
        ik.pseudo_inverse(J, damping=-1.0)


def test_clik_converges_and_self_motion_keeps_task() -> None:
    X_d = kin.task_coordinates(Q_REG, "thesis", L6)
    q = Q_REG + np.array([0.02, -0.03, 0.02, 0.05, -0.04, 0.1])
    dt, gain = 1e-3, 50.0
    for _ in range(400):  # 0.4 s = 20 time constants
        q = ik.clik_step(q, X_d, np.zeros(5), "thesis", L6, dt, gain)
    err = kin.task_error(X_d, kin.task_coordinates(q, "thesis", L6), "thesis")
    assert np.abs(err).max() < 1e-7  # exp(-20) * 0.05 ~ 1e-10, plus Euler discretisation
    # pure self-motion from a converged state: thesis null space is joint 6 only
    qs = np.array([1.0, -1.0, 0.5, 0.3, 0.2, 2.0])
    q2 = ik.clik_step(q, X_d, np.zeros(5), "thesis", L6, dt, gain, qs_dot=qs)
    np.testing.assert_allclose(q2[:5], q[:5], atol=1e-9)
    assert abs(q2[5] - q[5] - dt * 2.0) < 1e-9
    # vertical_free: self-motion moves joints 1-3 while the task error stays second order
    Xv = kin.task_coordinates(q, "vertical_free", L6)
    q3 = q.copy()
    for _ in range(100):
        q3 = ik.clik_step(q3, Xv, np.zeros(5), "vertical_free", L6, dt, gain, qs_dot=qs)
    assert np.linalg.norm(q3[:3] - q[:3]) > 1e-3
    ev = kin.task_error(Xv, kin.task_coordinates(q3, "vertical_free", L6), "vertical_free")
    assert np.abs(ev).max() < 1e-5  # O(dt^2 |qs|^2) drift, corrected by the gain


def test_clik_tracks_feedforward() -> None:
    """With Xd_dot feed-forward the error of a moving target stays tiny.

    Euler step: e_{k+1} = (1 - gain dt) e_k - dt^2/2 qd^T (d2X/dq2) qd, so the steady error
    is about dt |d2X/dt2| / (2 gain) ~ 1e-3 * 0.1 / 40 ~ 3e-6 m; without feed-forward it
    would be |v| / gain = 7e-3 m. The bound 2e-5 m separates the two.
    """
    q = Q_REG.copy()
    X0 = kin.task_coordinates(q, "position", L6)
    v = np.array([0.1, -0.05, 0.08])
    dt = 1e-3
    for k in range(200):  # reference at the start of each step, q at its end
        q = ik.clik_step(q, X0 + v * k * dt, v, "position", L6, dt, 20.0)
    err = X0 + v * 200 * dt - kin.task_coordinates(q, "position", L6)
    assert np.abs(err).max() < 2e-5


# ----------------------------------------------------------------------------------------
# Self-motion reach (SPEC section 3)
# ----------------------------------------------------------------------------------------


def test_self_motion_reach_thesis_is_zero() -> None:
    r = ik.self_motion_reach(Q_REG, "thesis", L6)
    assert r.n_reachable == r.n_samples
    # 1e-12 m: joints 1-5 are recomputed identically for every gamma (rounding only)
    assert max(r.o2, r.o3, r.o4, r.link2, r.link3) < 1e-12


def test_self_motion_reach_vertical_free_is_wrist_circle() -> None:
    r = ik.self_motion_reach(Q_REG, "vertical_free", L6, n_samples=72)
    beta = kin.euler_zyz(kin.tool_pose(Q_REG, L6))[1]
    assert abs(r.wrist_circle_radius - L6 * math.sin(beta)) < 1e-15
    assert r.n_reachable == r.n_samples == 72
    # full circle reachable and n even: the antipode is sampled, O4 moves by the diameter
    assert abs(r.o4 - 2 * L6 * math.sin(beta)) < 1e-9
    assert 0.0 < r.o2 and 0.0 < r.o3
    assert r.link3 == max(r.o3, r.o4)


def test_self_motion_reach_position_is_bounded_by_sphere() -> None:
    r = ik.self_motion_reach(Q_REG, "position", L6, n_samples=36)
    assert r.n_reachable == r.n_samples == 36 * 18
    assert r.o4 <= 2 * L6 + 1e-12  # the wrist centre stays on the sphere of radius l6
    assert r.o4 > 0.99 * 2 * L6  # a grid point lies within ~0.1 rad of the antipode
    assert r.o3 > 0.0
    longer = ik.self_motion_reach(Q_REG, "position", 0.15, n_samples=36)
    assert longer.o3 > r.o3 and longer.o4 > r.o4


def test_self_motion_reach_zero_tool_length_is_zero() -> None:
    for task in kin.TASKS:
        r = ik.self_motion_reach(Q_REG, task, 0.0, n_samples=12)
        assert max(r.o2, r.o3, r.o4) < 1e-12


def test_self_motion_reach_stops_at_workspace_boundary() -> None:
    """Near the stretched elbow part of the circle is out of reach: only the connected arc."""
    q = np.array([0.3, -0.6, 2.3, 0.4, 1.0, 0.2])
    r = ik.self_motion_reach(q, "vertical_free", L6, n_samples=72)
    assert 0 < r.n_reachable < r.n_samples
    assert r.o4 < 2 * r.wrist_circle_radius + 1e-12


# ----------------------------------------------------------------------------------------
# Bad inputs
# ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: ik.ik_pose(np.eye(3), L6, "lun"), "T_tool"),
        (lambda: ik.ik_pose(np.full((4, 4), np.nan), L6, "lun"), "T_tool"),
        (lambda: ik.ik_pose(2 * np.eye(4), L6, "lun"), "T_tool"),
        (lambda: ik.ik_pose(np.eye(4), -1.0, "lun"), "tool_length"),
        (lambda: ik.ik_pose(np.eye(4), L6, ("left", "sideways", "noflip")), "elbow"),
        (lambda: ik.ik_pose(np.eye(4), L6, ("middle", "up", "noflip")), "shoulder"),
        (lambda: ik.ik_pose(np.eye(4), L6, ("left", "up", "twist")), "wrist"),
        (lambda: ik.ik_pose(np.eye(4), L6, "lux"), "branch"),
        (lambda: ik.ik_pose(np.eye(4), L6, 42), "branch"),
        (lambda: ik.ik_nearest(np.eye(4), L6, np.zeros(3)), "q_ref"),
        (lambda: ik.ik_task(np.zeros(4), "thesis", L6, "lun", 0.0), "X"),
        (lambda: ik.ik_task(np.zeros(5), "thesis", L6, "lun", (0.0, 1.0)), "free"),
        (lambda: ik.ik_task(np.zeros(3), "position", L6, "lun", 0.0), "free"),
        (lambda: ik.ik_task(np.zeros(5), "nope", L6, "lun", 0.0), "task"),
        (lambda: ik.pseudo_inverse(np.zeros((7, 6))), "J"),
        (lambda: ik.pseudo_inverse(np.full((5, 6), np.inf)), "J"),
        (lambda: ik.clik_step(Q_REG, np.zeros(5), np.zeros(5), "thesis", L6, 0.0, 1.0), "dt"),
        (lambda: ik.clik_step(Q_REG, np.zeros(5), np.zeros(5), "thesis", L6, 1e-3, -1.0), "gain"),
        (lambda: ik.clik_step(Q_REG, np.zeros(3), np.zeros(5), "thesis", L6, 1e-3, 1.0), "X_d"),
        (lambda: ik.clik_step(Q_REG, np.zeros(5), np.zeros(2), "thesis", L6, 1e-3, 1.0), "Xd_dot"),
        (
            lambda: ik.clik_step(Q_REG, np.zeros(5), np.zeros(5), "thesis", L6, 1e-3, 1.0, [1.0]),
            "qs_dot",
        ),
        (lambda: ik.self_motion_reach(Q_REG, "thesis", L6, n_samples=2), "n_samples"),
        (lambda: ik.self_motion_reach(Q_REG, "bogus", L6), "task"),
    ],
)
def test_bad_inputs_raise_value_error_naming_parameter(call, name: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        call()


@pytest.mark.parametrize("branch", ik.ALL_BRANCHES, ids=str)
def test_batch_ik_matches_the_scalar_closed_form_on_every_branch(branch: ik.IKBranch) -> None:
    """arm_ik_batch + wrist_ik_batch (the vectorised closed form) give ik_pose's solution on
    each branch for random reachable poses, and forward kinematics of the result (an
    independent computation) reproduces the pose: rounding only (1e-9 rad / 1e-12 m, the
    closed forms' conditioning away from the wrist singularity)."""
    rng = np.random.default_rng(7)
    q = rng.uniform(-np.pi, np.pi, (40, 6))
    q[:, 4] = rng.uniform(0.3, 2.8, 40) * rng.choice([-1.0, 1.0], 40)  # away from S5 = 0
    poses = np.array([kin.tool_pose(qi, 0.056) for qi in q])
    pw = poses[:, :3, 3] - 0.056 * poses[:, :3, 2]
    arm = ik.arm_ik_batch(pw, branch.shoulder, branch.elbow)
    ok = np.all(np.isfinite(arm), axis=1)
    assert ok.sum() > 20  # most random poses are reachable on every branch
    wrist = ik.wrist_ik_batch(poses[:, :3, :3], arm, branch.wrist == "flip")
    got = np.concatenate([arm, wrist], axis=1)
    for i in np.flatnonzero(ok):
        ref = ik.ik_pose(poses[i], 0.056, branch)
        assert np.max(np.abs(ik.unwrap_to(got[i], ref) - ref)) < 1e-9
        assert np.allclose(kin.tool_pose(got[i], 0.056), poses[i], atol=1e-12)


def test_unwrap_to_shifts_by_whole_turns_to_within_pi() -> None:
    ref = np.array([0.0, 3.0, -3.0])
    q = np.array([2 * np.pi + 0.1, -3.0, 3.0])
    out = ik.unwrap_to(q, ref)
    assert np.allclose(out, [0.1, 2 * np.pi - 3.0, 3.0 - 2 * np.pi])
    assert np.allclose(np.cos(out), np.cos(q)) and np.allclose(np.sin(out), np.sin(q))


def test_axis_rotations_are_the_scalar_rotations() -> None:
    a = np.array([0.3, -1.2, 2.5])
    for i, ang in enumerate(a):
        assert np.allclose(kin.axis_rotations("z", a)[i], kin.rotation_z(ang), atol=1e-15)
        assert np.allclose(kin.axis_rotations("y", a)[i], kin.rotation_y(ang), atol=1e-15)
        rx = kin.axis_rotations("x", a)[i]
        assert np.allclose(rx @ rx.T, np.eye(3), atol=1e-15) and np.allclose(rx[:, 0], [1, 0, 0])
        assert np.allclose(rx @ [0, 1, 0], [0, np.cos(ang), np.sin(ang)], atol=1e-15)
