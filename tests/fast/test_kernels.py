"""The compiled kernels equal the numpy reference implementation to rounding (random states)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from puma_gym.control.reference import ik_continuous as np_ik_continuous  # noqa: E402
from puma_gym.fast import _kin  # noqa: E402
from puma_gym.robot import ik, kinematics  # noqa: E402
from puma_gym.task.trajectory import thesis_trajectory  # noqa: E402

RTOL = 1e-9
L6 = 0.05625
TASKS = ("thesis", "vertical_free", "position")


def close(a, b, rtol=RTOL, atol=1e-12):
    """Equal to rounding: |a - b| <= rtol * max|a| + atol (atol: results that are rounding
    noise about an exact zero, e.g. a gradient with no null-space component)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if not a.size:
        return b.size == 0
    scale = float(np.max(np.abs(a)))
    return float(np.max(np.abs(a - b))) <= rtol * scale + atol


def random_q(rng, n):
    """Configurations away from the Euler and wrist singularities."""
    out = []
    while len(out) < n:
        q = rng.uniform(-np.pi, np.pi, 6)
        if abs(np.sin(q[4])) < 0.05:
            continue
        fr = kinematics.frames(q, L6)
        if np.hypot(fr[7, 2, 0], fr[7, 2, 1]) < 0.05:
            continue
        # well-conditioned task Jacobians only: near a singularity J+ amplifies rounding by
        # cond(J J^T), and "equal to rounding" is then a statement about that amplification
        conds = [np.linalg.cond(kinematics.task_jacobian(q, t, L6)) for t in TASKS]
        if max(conds) > 100.0:
            continue
        out.append(q)
    return out


def test_frames_and_task_state():
    rng = np.random.default_rng(0)
    fr = np.empty((8, 4, 4))
    for q in random_q(rng, 40):
        qd = rng.normal(size=6)
        ref_fr = kinematics.frames(q, L6)
        _kin.fk(q, L6, fr)
        assert close(ref_fr, fr)
        for task in TASKS:
            m = kinematics.task_dim(task)
            tid = _kin.TASK_IDS[task]
            st = kinematics.task_state(q, qd, task, L6)
            X, Xd, J, Jdq = np.empty(m), np.empty(m), np.empty((m, 6)), np.empty(m)
            assert _kin.task_state(fr, qd, tid, X, Xd, J, Jdq) == 0
            for a, b in ((st.X, X), (st.X_dot, Xd), (st.J, J), (st.Jdot_qd, Jdq)):
                assert close(a, b)
            J2 = np.empty((m, 6))
            assert _kin.task_jacobian(fr, tid, J2) == 0
            assert close(kinematics.task_jacobian(q, task, L6), J2)
            x = np.empty(m)
            _kin.task_coordinates(fr, tid, x)
            assert close(kinematics.task_coordinates(q, task, L6), x)
            e = np.empty(m)
            xd = st.X + rng.normal(size=m) * 3.0
            _kin.task_error(xd, st.X, m, e)
            assert close(kinematics.task_error(xd, st.X, task), e)


def test_euler_singularity_is_reported():
    q = np.zeros(6)
    q[4] = 0.0  # approach vector vertical for the zero pose family: sin(beta) ~ 0
    fr = np.empty((8, 4, 4))
    _kin.fk(q, L6, fr)
    if np.hypot(fr[7, 2, 0], fr[7, 2, 1]) >= kinematics.EULER_SINGULARITY_TOL:
        pytest.skip("this pose is not Euler-singular")
    assert _kin.task_jacobian(fr, 0, np.empty((5, 6))) == _kin.ERR_EULER


def test_wrap_matches_numpy():
    xs = np.concatenate(
        [np.linspace(-20, 20, 401), [np.pi, -np.pi, 3 * np.pi, -3 * np.pi, 0.0, -0.0, 1e-300]]
    )
    for x in xs:
        assert _kin.wrap(float(x)) == kinematics.wrap_angle(float(x))


def test_ik_continuous_and_nearest():
    rng = np.random.default_rng(1)
    out = np.empty(6)
    for q in random_q(rng, 60):
        T = kinematics.tool_pose(q, L6)
        for q_ref in (q + rng.normal(size=6) * 0.01, q + rng.normal(size=6) * 0.5):
            expected = np_ik_continuous(T, L6, q_ref)
            assert _kin.ik_continuous(T, L6, q_ref, out) == 0
            assert close(expected, out)
            assert _kin.ik_nearest(T, L6, q_ref, out) == 0
            assert close(ik.ik_nearest(T, L6, q_ref), out)
        for b in ik.ALL_BRANCHES:
            code = (
                0 if b.shoulder == "left" else 1,
                0 if b.elbow == "up" else 1,
                0 if b.wrist == "noflip" else 1,
            )
            assert _kin.ik_solve(T, L6, *code, 0.0, out) == 0
            assert close(ik.ik_pose(T, L6, b), out)
    far = np.eye(4)
    far[:3, 3] = (3.0, 0.0, 0.0)
    assert _kin.ik_continuous(far, L6, np.zeros(6), out) == _kin.ERR_UNREACHABLE


def test_trajectory_sampler():
    from puma_gym.fast import _ref
    from puma_gym.fast.reference import _trajectory_arrays

    traj = thesis_trajectory()
    tb, tc, tse, dur = _trajectory_arrays(traj)
    buf = np.zeros(_ref.BUF)
    for t in [-1.0, 0.0, 1e-9, *np.linspace(0.0, dur, 97), dur, dur + 1.0]:
        _ref.traj_sample(tb, tc, tse, dur, float(t), buf)
        x, v, a = traj.sample(float(t))
        assert close(x, buf[0:6]) and close(v, buf[6:12]) and close(a, buf[12:18])
