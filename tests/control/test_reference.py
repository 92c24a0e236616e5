"""Joint reference generator (puma_gym/control/reference.py): thesis mode (Remark 4.1) and CLIK.

The tests use a synthetic smooth task trajectory ``X_d(t) = X0 + a (1 - cos w t)`` around a
non-singular configuration (``Q_TEST``, exported for the controller tests), so they do not
depend on the reconstructed thesis trajectory.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pytest
from numpy.typing import NDArray

from puma_gym.control.base import Controller, Reference
from puma_gym.control.reference import JointReferenceGenerator, free_coordinates, ik_continuous
from puma_gym.robot.ik import branch_of, ik_nearest
from puma_gym.robot.kinematics import (
    frames,
    task_coordinates,
    task_error,
    task_jacobian,
    tool_pose,
)

DT = 1.0e-3

Q_TEST = np.array([0.3, -1.0, 0.9, 0.2, 0.8, 0.1])
"""Test configuration (rad): sin q5 = 0.72 (wrist), q3 0.72 rad from the stretched elbow
(1.62 rad), wrist centre 0.25 m from axis 1; task Jacobian condition number 17. With the
315 N payload its static torques are (0, -85, 10, 0, -11, 0) N m, like the thesis's
maximum joint-2 torque (the suggested (0.3, -0.6, 0.4, ...) needs -118 N m, beyond the
107 N m limit)."""


class SyntheticTaskTrajectory:
    """``X_d(t) = X0 + a (1 - cos(w t))`` per task coordinate, X0 = X(q0) (m, rad).

    Starts at rest at X(q0); amplitudes 3-5 cm and 0.12-0.15 rad, periods 1.8-3.1 s: peak
    tool speed 0.18 m/s and acceleration 0.6 m/s^2, the order of the thesis trajectory.
    """

    A = np.array([0.03, -0.04, -0.05, 0.15, -0.12])
    W = np.array([3.0, 2.5, 3.5, 2.0, 3.0])

    def __init__(self, q0: NDArray[np.float64] = Q_TEST, task: str = "thesis") -> None:
        self.X0 = task_coordinates(q0, task)
        m = self.X0.shape[0]
        self.a = self.A[:m].copy()
        self.w = self.W[:m].copy()

    def sample(
        self, t: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        a, w = self.a, self.w
        c, s = np.cos(w * t), np.sin(w * t)
        return self.X0 + a * (1.0 - c), a * w * s, a * w * w * c


class GammaTrajectory(SyntheticTaskTrajectory):
    """The synthetic trajectory plus a prescribed tool roll ``gamma_d(t)`` (rad)."""

    def gamma_d(self, t: float) -> float:
        return 0.3 + 0.1 * np.sin(2.0 * t)


class PoseTrajectory(SyntheticTaskTrajectory):
    """Full-pose samples (x, y, z, alpha, beta, gamma) like puma_gym's ``Trajectory``, with
    ``gamma_d(t) = gamma0 + 0.2 sin(1.5 t)`` and an ``ik_branch``."""

    def __init__(self, q0: NDArray[np.float64] = Q_TEST) -> None:
        super().__init__(q0, "thesis")
        self.gamma0 = float(free_coordinates(frames(q0), "thesis")[0])
        self.ik_branch = branch_of(q0).code

    def sample(
        self, t: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        x, xd, xdd = super().sample(t)
        g = (self.gamma0 + 0.2 * np.sin(1.5 * t), 0.3 * np.cos(1.5 * t), -0.45 * np.sin(1.5 * t))
        return np.append(x, g[0]), np.append(xd, g[1]), np.append(xdd, g[2])


def rollout(
    gen: JointReferenceGenerator, n: int, q0: NDArray[np.float64] | None = Q_TEST,
    qs_dot: NDArray[np.float64] | None = None,
) -> list[Reference]:
    """References at t = 0, DT, ..., n DT after ``reset(q0)``."""
    gen.reset(q0)
    return [gen.step(k * DT, DT, qs_dot=qs_dot) for k in range(n + 1)]


def stacked(refs: list[Reference], attr: str) -> NDArray[np.float64]:
    return np.array([getattr(r, attr) for r in refs])


TASKS_ALL = ("thesis", "vertical_free", "position")


@pytest.mark.parametrize("task", TASKS_ALL)
@pytest.mark.parametrize("mode", ["thesis", "clik"])
def test_q_d_satisfies_the_task(task: str, mode: Literal["thesis", "clik"]) -> None:
    """FK round trip: X(q_d(t)) = X_d(t). Thesis mode is an exact IK (1e-10: rounding);
    CLIK integrates, its error is set by the second-order step and K = 100 1/s: measured
    3e-8 (m or rad) over 0.6 s, bound 1e-6 (a thousandth of the thesis's 0.1 mm errors)."""
    gen = JointReferenceGenerator(SyntheticTaskTrajectory(task=task), task, mode=mode)
    refs = rollout(gen, 600)
    err = max(
        float(np.max(np.abs(task_error(r.X_d, task_coordinates(r.q_d, task), task)))) for r in refs
    )
    assert err < (1e-10 if mode == "thesis" else 1e-6)
    # J(q_d) qd_d = Xd_dot (with no self-motion), to rounding (thesis) / K e (clik).
    for r in refs[::50]:
        v = task_jacobian(r.q_d, task) @ r.qd_d
        assert np.allclose(v, r.Xd_dot, atol=1e-9 if mode == "thesis" else 1e-4)


@pytest.mark.parametrize("task", TASKS_ALL)
@pytest.mark.parametrize("mode", ["thesis", "clik"])
def test_velocity_and_acceleration_match_finite_differences(
    task: str, mode: Literal["thesis", "clik"]
) -> None:
    """qd_d = d q_d / dt and qdd_d = d qd_d / dt (central differences, qs_dot = 0).

    Central-difference truncation is dt^2/6 times the third derivative: measured 4e-6 rad/s
    on qd and 4e-4 rad/s^2 on qdd (peak qdd 4.3 rad/s^2); bounds 1e-4 and 2e-3. With the
    default free coordinate ("min_norm") q_d moves exactly at the J+ velocity.
    """
    gen = JointReferenceGenerator(SyntheticTaskTrajectory(task=task), task, mode=mode)
    refs = rollout(gen, 500)
    q, qd, qdd = stacked(refs, "q_d"), stacked(refs, "qd_d"), stacked(refs, "qdd_d")
    fd_qd = (q[2:] - q[:-2]) / (2 * DT)
    fd_qdd = (qd[2:] - qd[:-2]) / (2 * DT)
    assert np.max(np.abs(fd_qd - qd[1:-1])) < 1e-4
    assert np.max(np.abs(fd_qdd - qdd[1:-1])) < 2e-3
    assert np.max(np.abs(qdd)) > 1.0  # the check is not vacuous


def test_thesis_task_keeps_joint_6_on_the_min_norm_path() -> None:
    """For the thesis task J+ Xd_dot has no joint-6 component, and q_d6 stays at q0_6."""
    refs = rollout(JointReferenceGenerator(SyntheticTaskTrajectory()), 300)
    q = stacked(refs, "q_d")
    assert np.all(q[:, 5] == Q_TEST[5])
    assert np.max(np.abs(stacked(refs, "qd_d")[:, 5])) < 1e-12


def test_hold_gamma_is_inconsistent_with_the_velocity_reference() -> None:
    """Documented caveat of free_coordinate="hold": holding the world roll angle gamma
    while alpha, beta move turns q6, whose reference velocity J+ Xd_dot is zero. Measured
    dq6/dt up to 0.36 rad/s on this trajectory (a joint-6 error of ~0.36/75 rad for MDI)."""
    gen = JointReferenceGenerator(SyntheticTaskTrajectory(), free_coordinate="hold")
    refs = rollout(gen, 1000)
    q = stacked(refs, "q_d")
    gammas = [free_coordinates(frames(r.q_d), "thesis")[0] for r in refs]
    assert np.ptp(gammas) < 1e-9  # gamma held
    fd6 = np.abs(np.diff(q[:, 5])) / DT
    assert fd6.max() > 0.1
    assert np.max(np.abs(stacked(refs, "qd_d")[:, 5])) < 1e-12


def test_trajectory_free_coordinate_is_used() -> None:
    traj = GammaTrajectory()
    refs = rollout(JointReferenceGenerator(traj, free_coordinate="trajectory"), 200)
    for r in refs[::40]:
        gamma = free_coordinates(frames(r.q_d), "thesis")[0]
        assert abs(gamma - traj.gamma_d(r.t)) < 1e-9
    with pytest.raises(ValueError, match="free"):
        JointReferenceGenerator(SyntheticTaskTrajectory(), free_coordinate="trajectory")


def test_full_pose_trajectory() -> None:
    """A trajectory of full poses (puma_gym's Trajectory format): the thesis task takes its
    first five coordinates; reset without q0 uses its ik_branch and gamma_d(0);
    free_coordinate="trajectory" follows gamma_d(t)."""
    traj = PoseTrajectory()
    gen = JointReferenceGenerator(traj)
    ref = gen.reset()
    assert np.allclose(ref.q_d, Q_TEST, atol=1e-9)
    assert ref.X_d.shape == (5,)
    follow = JointReferenceGenerator(traj, free_coordinate="trajectory")
    refs = rollout(follow, 300, q0=None)
    for r in refs[::60]:
        gamma = free_coordinates(frames(r.q_d), "thesis")[0]
        assert abs(gamma - traj.sample(r.t)[0][5]) < 1e-9
        assert np.allclose(task_coordinates(r.q_d, "thesis"), r.X_d, atol=1e-10)
    vf = JointReferenceGenerator(traj, task="vertical_free")
    ref_vf = vf.reset()
    assert np.allclose(ref_vf.X_d, traj.sample(0.0)[0][[0, 1, 2, 4, 5]])


def reconstructed_trajectory() -> object:
    """The reconstructed thesis trajectory's knots (puma_gym/data/thesis_trajectory.json at
    the time of writing; gamma held: the default "min_norm" mode does not read it after
    reset), as a :class:`puma_gym.task.trajectory.Trajectory`."""
    from puma_gym.task.trajectory import Trajectory

    return Trajectory(
        8.0,
        [0.0, 2.996, 5.636, 8.0],
        [[-0.0213, -0.2627, 0.5321], [0.0395, -0.2944, 0.1787], [-0.171, -0.1796, 0.1205],
         [-0.2076, -0.1518, 0.1449]],
        alpha=([0.0, 8.0], [-1.0799, -1.9686]),
        beta=([0.0, 8.0], [0.6133, 0.9218]),
        gamma=([0.0], [-0.677701]),
        ik_branch="ldn",
    )


def test_puma_gym_trajectory_object() -> None:
    """The project's Trajectory (full poses, ik_branch): reset lands on its branch and pose;
    q_d satisfies the task and qd_d its finite difference over its first 0.6 s."""
    traj = reconstructed_trajectory()
    gen = JointReferenceGenerator(traj)  # type: ignore[arg-type]
    refs = rollout(gen, 600, q0=None)
    assert branch_of(refs[0].q_d).code == "ldn"
    assert abs(free_coordinates(frames(refs[0].q_d), "thesis")[0] + 0.677701) < 1e-9
    q, qd = stacked(refs, "q_d"), stacked(refs, "qd_d")
    for r in refs[::100]:
        assert np.allclose(task_coordinates(r.q_d, "thesis"), r.X_d, atol=1e-10)
    assert np.max(np.abs((q[2:] - q[:-2]) / (2 * DT) - qd[1:-1])) < 1e-4
    assert np.max(np.abs(qd)) > 0.05


def test_reset_on_the_task_starts_at_q0_and_without_q0_uses_the_branch() -> None:
    gen = JointReferenceGenerator(SyntheticTaskTrajectory())
    ref0 = gen.reset(Q_TEST)
    assert np.allclose(ref0.q_d, Q_TEST, atol=1e-10)
    assert np.allclose(ref0.qd_d, 0.0, atol=1e-12)
    code = branch_of(Q_TEST).code
    gen_b = JointReferenceGenerator(SyntheticTaskTrajectory(), branch=code, free0=0.7)
    ref_b = gen_b.reset()
    assert branch_of(ref_b.q_d).code == code
    assert abs(free_coordinates(frames(ref_b.q_d), "thesis")[0] - 0.7) < 1e-9
    assert np.allclose(task_coordinates(ref_b.q_d, "thesis"), ref0.X_d, atol=1e-10)


def test_thesis_mode_self_motion_enters_velocity_only() -> None:
    """Remark 4.1: qs_dot is added to qd_d and not integrated into q_d."""
    qs = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.4])
    plain = rollout(JointReferenceGenerator(SyntheticTaskTrajectory()), 200)
    moved = rollout(JointReferenceGenerator(SyntheticTaskTrajectory()), 200, qs_dot=qs)
    assert np.array_equal(stacked(plain, "q_d"), stacked(moved, "q_d"))
    assert np.allclose(stacked(moved, "qd_d") - stacked(plain, "qd_d"), qs, atol=1e-15)


@pytest.mark.parametrize("task", ["thesis", "vertical_free"])
def test_clik_accumulates_self_motion_and_keeps_the_task(task: str) -> None:
    """CLIK: the projected self-motion integrates into q_d while X(q_d) stays on X_d
    (measured 1e-7 with 0.5 rad/s of joint-6 self-motion request; bound 1e-5)."""
    qs = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.5])
    gen = JointReferenceGenerator(SyntheticTaskTrajectory(task=task), task, mode="clik")
    refs = rollout(gen, 600, qs_dot=qs)
    gen0 = JointReferenceGenerator(SyntheticTaskTrajectory(task=task), task, mode="clik")
    plain = rollout(gen0, 600)
    drift = refs[-1].q_d - plain[-1].q_d
    assert np.linalg.norm(drift) > 0.05  # self-motion accumulated (0.6 s at up to 0.5 rad/s)
    err = max(
        float(np.max(np.abs(task_error(r.X_d, task_coordinates(r.q_d, task), task)))) for r in refs
    )
    assert err < 1e-5


@pytest.mark.parametrize("moving", [False, True], ids=["held", "moving"])
def test_clik_acceleration_is_the_derivative_with_self_motion(moving: bool) -> None:
    """CLIK with a self-motion input: qdd_d = d qd_d / dt (central difference), on the
    position task (3-D null space), with qs_dot held (A) or moving (A sin(w t), whose
    derivative is given as qs_ddot).

    Measured: 2.6e-4 (held) and 2.8e-4 rad/s^2 (moving), the truncation of the central
    difference (as in the test above; peak qdd 4.4 rad/s^2); bound 2e-3. The terms matter:
    without d(N)/dt qs_dot (the null-space term fed r instead of r - J qs_dot) the held case
    is off by 0.14 rad/s^2; without qs_ddot the moving case by 1.7 rad/s^2.
    """
    amp = np.array([0.3, -0.4, 0.2, 0.5, -0.3, 0.4])
    w = 4.0
    residual = {}
    for given in (True, False):
        gen = JointReferenceGenerator(
            SyntheticTaskTrajectory(task="position"), "position", mode="clik"
        )
        gen.reset(Q_TEST)
        refs = []
        for k in range(501):
            t = k * DT
            qs = amp * np.sin(w * t) if moving else amp
            qsd = amp * w * np.cos(w * t) if moving else np.zeros(6)
            refs.append(gen.step(t, DT, qs_dot=qs, qs_ddot=qsd if given else None))
        qd, qdd = stacked(refs, "qd_d"), stacked(refs, "qdd_d")
        assert np.max(np.abs(qdd)) > 1.0
        residual[given] = np.max(np.abs((qd[2:] - qd[:-2]) / (2 * DT) - qdd[1:-1]))
    assert residual[True] < 2e-3
    if moving:  # without qs_ddot, N qs_ddot is missing
        assert residual[False] > 0.5


def test_thesis_task_null_space_term_vanishes() -> None:
    """The skipped term N Jdot^T (J J^T)^-1 Xd_dot is zero for the thesis task (J's 6th
    column is identically zero): checked with the general finite-difference path."""
    gen = JointReferenceGenerator(SyntheticTaskTrajectory())
    q = Q_TEST
    jac = task_jacobian(q, "thesis")
    jjt = jac @ jac.T
    qdot = np.array([0.3, -0.2, 0.4, 0.5, -0.3, 0.0])
    y = np.linalg.solve(jjt, np.array([0.1, -0.05, 0.08, 0.2, -0.1]))
    z = gen._jdot_t_y(q, qdot, y)
    null = z - jac.T @ np.linalg.solve(jjt, jac @ z)
    assert np.max(np.abs(null)) < 1e-8
    assert np.max(np.abs(z)) > 1e-3  # Jdot^T y itself is not zero


def test_ik_continuous_matches_ik_nearest() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = Q_TEST + rng.uniform(-0.3, 0.3, 6)
        target = tool_pose(q + rng.uniform(-0.02, 0.02, 6))
        assert np.allclose(ik_continuous(target, 0.05625, q), ik_nearest(target, 0.05625, q))


def test_errors() -> None:
    traj = SyntheticTaskTrajectory()
    gen = JointReferenceGenerator(traj)
    with pytest.raises(RuntimeError, match="reset"):
        gen.step(0.0, DT)
    gen.reset(Q_TEST)
    gen.step(0.01, DT)
    with pytest.raises(ValueError, match="backwards"):
        gen.step(0.005, DT)
    with pytest.raises(ValueError, match="dt"):
        gen.step(0.02, 0.0)
    with pytest.raises(ValueError, match="mode"):
        JointReferenceGenerator(traj, mode="ik")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="clik_gain"):
        JointReferenceGenerator(traj, clik_gain=-1.0)
    with pytest.raises(ValueError, match="clik_gain"):
        JointReferenceGenerator(traj, clik_gain=[1.0, 2.0])
    with pytest.raises(ValueError, match="free_coordinate"):
        JointReferenceGenerator(traj, free_coordinate="gamma")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="free0"):
        JointReferenceGenerator(traj, free0=[0.1, 0.2])
    with pytest.raises(ValueError, match="task"):
        JointReferenceGenerator(traj, task="pose")
    with pytest.raises(TypeError, match="sample"):
        JointReferenceGenerator(object())  # type: ignore[arg-type]
    bad = JointReferenceGenerator(SyntheticTaskTrajectory(task="position"), task="thesis")
    with pytest.raises(ValueError, match="X_d"):
        bad.reset(Q_TEST)
    with pytest.raises(ValueError, match="qs_ddot"):
        gen.step(0.02, DT, qs_ddot=np.zeros(6))  # thesis mode: no derivative input
    clik = JointReferenceGenerator(traj, mode="clik")
    clik.reset(Q_TEST)
    with pytest.raises(ValueError, match="qs_ddot"):
        clik.step(0.0, DT, qs_ddot=np.zeros(5))
    with pytest.raises(ValueError, match="qs_ddot"):
        clik.step(0.0, DT, qs_ddot=np.full(6, np.nan))
    # repeating a time recomputes without advancing
    ref_a = gen.step(0.02, DT)
    ref_b = gen.step(0.02, DT, qs_dot=np.full(6, 0.1))
    assert np.array_equal(ref_a.q_d, ref_b.q_d)


# ----------------------------------------------------------------------------------------
# Closed-loop helper shared by the controller tests (test_computed_torque, test_smc)
# ----------------------------------------------------------------------------------------


class ClosedLoopResult:
    """Maxima over a closed-loop run: task errors (mm, deg), joint errors (rad), torques."""

    def __init__(
        self, task_err: NDArray[np.float64], joint_err: NDArray[np.float64],
        taus: NDArray[np.float64], thetas: list[NDArray[np.float64]],
    ) -> None:
        self.pos_mm = task_err[:, :3].max(axis=0) * 1e3
        self.ang_deg = np.degrees(task_err[:, 3:].max(axis=0))
        self.joint = joint_err.max(axis=0)
        self.tau_max = np.abs(taus).max(axis=0)
        self.chatter = np.abs(np.diff(taus, axis=0)).mean(axis=0)
        """Mean |tau_k - tau_(k-1)| per control step (N m), per joint."""
        self.thetas = thetas


def closed_loop(
    controller: Controller, duration: float = 0.5, payload: float = 315.0,
    plant_payload: float | None = None, qs_dot: NDArray[np.float64] | None = None,
    task: str = "thesis", mode: Literal["thesis", "clik"] = "thesis",
    trajectory: object | None = None,
) -> ClosedLoopResult:
    """Run ``controller`` on the AnalyticPlant (dt = 1 ms, RK4, thesis friction) along the
    synthetic trajectory (or ``trajectory``, started on its own branch) from rest at
    q_d(0); the plant carries ``plant_payload`` (N), default ``payload``."""
    from puma_gym.plant.analytic_plant import AnalyticPlant

    if trajectory is None:
        gen = JointReferenceGenerator(SyntheticTaskTrajectory(task=task), task, mode=mode)
        ref = gen.reset(Q_TEST)
    else:
        gen = JointReferenceGenerator(trajectory, task, mode=mode)  # type: ignore[arg-type]
        ref = gen.reset()
    plant = AnalyticPlant(dt=DT, payload=payload if plant_payload is None else plant_payload)
    plant.reset(ref.q_d, ref.qd_d)
    controller.reset()
    n = int(round(duration / DT))
    task_err, joint_err, taus, thetas = [], [], [], []
    for k in range(n + 1):
        ref = gen.step(k * DT, DT, qs_dot=qs_dot)
        q, qd = plant.q, plant.qd
        task_err.append(np.abs(task_error(ref.X_d, task_coordinates(q, task), task)))
        joint_err.append(np.abs(ref.q_d - q))
        if k == n:
            break
        tau = controller.compute(q, qd, ref, DT)
        theta = getattr(controller, "theta", None)
        if theta is not None:
            thetas.append(theta.copy())
        taus.append(tau)
        plant.step(tau)
    return ClosedLoopResult(np.array(task_err), np.array(joint_err), np.array(taus), thetas)
