"""Compiled controllers, avoidance methods and reference generator == the numpy ground truth."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from baselines import make_controller  # noqa: E402
from puma_gym.avoidance import make_avoidance  # noqa: E402
from puma_gym.control.base import Reference  # noqa: E402
from puma_gym.control.reference import JointReferenceGenerator  # noqa: E402
from puma_gym.control.smc import SMC_MDD2, SMC_MDI1, SMC_MDI2  # noqa: E402
from puma_gym.fast import controller_supported, fast_avoidance, fast_controller  # noqa: E402
from puma_gym.robot import kinematics  # noqa: E402
from puma_gym.robot.dynamics import ClosedFormModel  # noqa: E402
from puma_gym.task.obstacle import Obstacle, link_distances  # noqa: E402
from puma_gym.task.trajectory import thesis_trajectory  # noqa: E402
from tests.fast.test_kernels import L6, close, random_q  # noqa: E402

DT = 1e-3
CLIK_ATOL = 100.0**2 * 1e-14  # K^2 eps |X|: see test_reference_generator_equals_numpy


def _references(rng, n, m=5):
    out = []
    for q in random_q(rng, n):
        st = kinematics.task_state(q, rng.normal(size=6) * 0.3, "thesis", L6)
        ref = Reference(
            0.1,
            st.X[:m] + rng.normal(size=m) * 1e-3,
            st.X_dot[:m] + rng.normal(size=m) * 1e-2,
            rng.normal(size=m),
            q + rng.normal(size=6) * 1e-3,
            rng.normal(size=6) * 0.3,
            rng.normal(size=6),
        )
        out.append((q, rng.normal(size=6) * 0.3, ref))
    return out


CONTROLLER_CASES = [
    ("computed_torque", {}),
    ("computed_torque", {"null_space_damping": 5.0}),
    ("smc_mdi1", {}),
    ("smc_mdi1", {"switching": "sign"}),
    ("smc_mdi1", {"switching": "tanh", "phi": 0.02}),
    ("smc_mdi2", {}),
    ("smc_mdi2", {"regressor": "friction", "leakage": 0.5, "eta": 50.0}),
    ("smc_mdd1", {}),
    ("smc_mdd1", {"switching": "tanh"}),
    ("smc_mdd2", {}),
    ("smc_mdd2", {"eta": 5.0, "regressor": "friction"}),
]


@pytest.mark.parametrize(("name", "params"), CONTROLLER_CASES)
def test_controller_torques_equal_numpy(name, params):
    rng = np.random.default_rng(hash(name) % 2**32)
    a = make_controller(name, **params)
    b = make_controller(name, **params)
    assert controller_supported(b)
    fb = fast_controller(b)
    a.reset()
    fb.reset()
    for q, qd, ref in _references(rng, 40):
        ta = a.compute(q, qd, ref, DT)
        tb = fb.compute(q, qd, ref, DT)
        assert close(ta, tb)
        if hasattr(a, "theta"):
            assert close(a.theta, b.theta)  # adaptive state integrated identically
        if getattr(a, "last_S", None) is not None:
            assert close(a.last_S, b.last_S)


def test_controller_other_tasks_and_models():
    rng = np.random.default_rng(7)
    for task in ("vertical_free", "position"):
        m = kinematics.task_dim(task)
        a = make_controller("computed_torque", task=task)
        fb = fast_controller(make_controller("computed_torque", task=task))
        a.reset()
        fb.reset()
        for q, qd, ref in _references(rng, 20, m):
            ref.X_d = kinematics.task_coordinates(q, task, L6) + rng.normal(size=m) * 1e-3
            assert close(a.compute(q, qd, ref, DT), fb.compute(q, qd, ref, DT))
    model = ClosedFormModel(payload=100.0, inertia_scale=1.2, gravity_scale=0.9,
                            friction_scale=1.1, wrist_friction=True)
    for cls in (SMC_MDI1, SMC_MDI2, SMC_MDD2):
        a, b = cls(model), cls(model)
        fb = fast_controller(b)
        a.reset()
        fb.reset()
        for q, qd, ref in _references(rng, 15):
            assert close(a.compute(q, qd, ref, DT), fb.compute(q, qd, ref, DT))


def test_unsupported_controllers_are_refused():
    # CASIF has a kernel (tests/fast/test_casif.py) unless its fuzzy grid exceeds MAX_SETS
    assert controller_supported(make_controller("casif1"))
    with pytest.raises(ValueError):
        fast_controller(make_controller("casif2", n_sets=17))


def _near_obstacles(rng, q):
    """Obstacles around links 2-3 of q: inside the influence zone, some in contact."""
    o = kinematics.joint_origins(q, L6)
    out = []
    for a, b in ((2, 3), (3, 4)):
        for _ in range(2):
            p = o[a] + rng.uniform(0.1, 0.9) * (o[b] - o[a])
            out.append(Obstacle(p + rng.normal(size=3) * 0.12, rng.uniform(0.05, 0.15)))
    return out


AVOIDANCE_CASES = [
    ("repulsive_forces", {}),
    ("repulsive_torques", {}),
    ("repulsive_torques", {"solver": "secular"}),
    ("repulsive_torques", {"reading": "literal"}),
    ("repulsive_torques", {"gate_width": 0.0}),
    ("repulsive_velocity", {}),
    ("repulsive_velocity", {"active_only_in_influence": False}),
    ("repulsive_velocity", {"energy_term": False, "max_speed": 0.05}),
    ("none", {}),
]


@pytest.mark.parametrize(("name", "params"), AVOIDANCE_CASES)
def test_avoidance_equals_numpy(name, params):
    rng = np.random.default_rng(11)
    active = 0
    # eigen (numpy default) and the compiled secular root agree to ~1e-12; keep 1e-9
    for q in random_q(rng, 25):
        for ob in _near_obstacles(rng, q):
            av = make_avoidance(name, ob, L6, **params)
            fa = fast_avoidance(av)
            if av.kind == "velocity":
                for task in ("thesis", "position"):
                    J = kinematics.task_jacobian(q, task, L6)
                    a, b = av.velocity(q, J), fa.velocity(q, J)
                    # rounding of the projection scales with its input xi |grad h|
                    z = av.xi * float(np.max(np.abs(av.gradient(q))))
                    assert close(a, b, atol=1e-12 + 1e-12 * z), (a, b)
                    active += bool(np.any(a))
            else:
                a, b = av.torque(q, None), fa.torque(q, None)
                assert close(a, b), (a, b, link_distances(q, ob))
                active += bool(np.any(a))
    if name != "none":
        assert active > 20  # the comparison covered active avoidance


@pytest.mark.parametrize("mode", ["thesis", "clik"])
@pytest.mark.parametrize("task", ["thesis", "vertical_free", "position"])
def test_reference_generator_equals_numpy(mode, task):
    traj = thesis_trajectory()
    rng = np.random.default_rng(3)
    a = JointReferenceGenerator(traj, task=task, mode=mode)
    b = JointReferenceGenerator(traj, task=task, mode=mode, fast=True)
    # position task: the central-difference null-space term amplifies rounding by ~1/h_fd
    rtol = 1e-9 if task == "thesis" else 1e-7
    for r in (a.reset(), b.reset()):
        assert r.t == 0.0
    times = np.concatenate([np.arange(1, 150) * DT, 3.0 + np.arange(150) * DT])
    for k, t in enumerate(times):
        qs = rng.normal(size=6) * 0.2 if k % 3 == 0 else None
        qsd = rng.normal(size=6) * 2.0 if mode == "clik" and k % 2 == 0 else None
        ra, rb = a.step(t, DT, qs, qsd), b.step(t, DT, qs, qsd)
        # CLIK: qdd_d contains K (Xd_dot - J qd_d) with J qd_d containing K e: the rounding
        # of the task error (eps |X| ~ 1e-16 m) reaches qdd_d times K^2 = 1e4 (1/s^2)
        atol = 1e-12 + (100.0**2 * 1e-14 + 1e-10 * float(np.max(np.abs(ra.qd_d)))
                        if mode == "clik" else 0.0)
        for f in ("X_d", "Xd_dot", "Xdd_d", "q_d", "qd_d", "qdd_d"):
            assert close(getattr(ra, f), getattr(rb, f), rtol, atol), (k, f)
    assert close(a.q_d, b.q_d)
    b.fast = False  # the numpy path continues from the compiled path's state
    ra, rb = a.step(times[-1] + DT, DT), b.step(times[-1] + DT, DT)
    assert close(ra.qdd_d, rb.qdd_d, rtol, 1e-8)


@pytest.mark.parametrize("free_coordinate", ["hold", "trajectory"])
def test_reference_free_coordinate_modes(free_coordinate):
    traj = thesis_trajectory()
    a = JointReferenceGenerator(traj, free_coordinate=free_coordinate)
    b = JointReferenceGenerator(traj, free_coordinate=free_coordinate, fast=True)
    a.reset()
    b.reset()
    for k in range(1, 200):
        ra, rb = a.step(k * 2 * DT, DT), b.step(k * 2 * DT, DT)
        assert close(ra.q_d, rb.q_d) and close(ra.qdd_d, rb.qdd_d)


def test_reference_generic_trajectory_and_errors():
    """A non-Trajectory object is sampled in Python; errors come from the numpy path."""
    traj = thesis_trajectory()

    class Wrapped:
        def sample(self, t):
            return traj.sample(t)

    a = JointReferenceGenerator(Wrapped(), mode="clik")
    b = JointReferenceGenerator(Wrapped(), mode="clik", fast=True)
    a.reset()
    b.reset()
    for k in range(1, 50):
        assert close(a.step(k * DT, DT).qdd_d, b.step(k * DT, DT).qdd_d, atol=CLIK_ATOL)
    with pytest.raises(ValueError, match="time went backwards"):
        b.step(0.0, DT)

    class Far:
        def __init__(self):
            self.k = 0

        def sample(self, t):
            x, v, acc = traj.sample(t)
            if t > 0.01:
                x = x.copy()
                x[0] += 5.0  # unreachable
            return x, v, acc

    from puma_gym.robot.ik import IKUnreachable

    g = JointReferenceGenerator(Far(), fast=True)
    g.reset()
    with pytest.raises(IKUnreachable):
        g.step(0.02, DT)
