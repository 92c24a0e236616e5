"""The compiled ControlStack gives the numpy stack's torques to rounding, every combination."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

pytest.importorskip("numba")

from baselines import CONTROLLER_NAMES, make_stack  # noqa: E402
from puma_gym.robot import kinematics  # noqa: E402
from puma_gym.task.obstacle import Obstacle  # noqa: E402
from tests.fast.test_kernels import L6, close  # noqa: E402

DT = 1e-3
AVOIDANCE = ("none", "repulsive_forces", "repulsive_torques", "repulsive_velocity")


def _obstacle_near_arm(q):
    o = kinematics.joint_origins(q, L6)
    # inside the influence zone (D < 0.4 m) but not in contact: the methods are active and
    # well conditioned (deep inside, the floored distances make method 3 rounding-dominated)
    return Obstacle(0.5 * (o[3] + o[4]) + np.array([0.0, 0.0, -0.30]), 0.1)


def _compare(a, b, steps, rng, extra=False, t0=0.0, rate=False):
    for k in range(steps):
        t = t0 + k * DT
        q = b.reference.q_d + rng.normal(size=6) * 2e-3
        qd = rng.normal(size=6) * 0.05
        z = rng.normal(size=6) * 0.1 if extra and k % 2 else None
        zr = rng.normal(size=6) * 2.0 if rate and k % 3 else None
        oa = a.step(t, q, qd, DT, extra_self_motion=z, extra_self_motion_rate=zr)
        ob = b.step(t, q, qd, DT, extra_self_motion=z, extra_self_motion_rate=zr)
        for f in ("tau_cmd", "tau_task", "tau_avoid", "qs_dot"):
            # qs_dot: a null-space projection of xi grad h (|grad h| up to ~1e2 here), whose
            # row-space residue is rounding noise of that size (1e-13 rad/s)
            atol = 1e-10 if f == "qs_dot" else 1e-12
            assert close(getattr(oa, f), getattr(ob, f), atol=atol), (k, f, getattr(oa, f),
                                                                      getattr(ob, f))
        for f in ("q_d", "qd_d", "qdd_d", "X_d"):
            # CLIK's qdd_d carries K^2 times the rounding of the task error (test_pieces)
            atol = 1e-10 if a.reference.mode == "clik" or f == "qd_d" else 1e-12
            assert close(getattr(oa.reference, f), getattr(ob.reference, f), atol=atol), (k, f)


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
@pytest.mark.parametrize("avoidance", AVOIDANCE)
@pytest.mark.parametrize("reading", ["consistent", "thesis"])
def test_stack_equals_numpy(controller, avoidance, reading):
    """Every law x method, under the default reading and under the thesis reading (its
    nominal model's Annex 3 joint-6 payload moment and its method-2 gain are compiled
    too), with the default payload so that the joint-6 term is active."""
    rng = np.random.default_rng(5)
    a = make_stack(controller, avoidance)
    q0 = a.reference.reset().q_d
    ob = _obstacle_near_arm(q0)
    a = make_stack(
        controller, avoidance, obstacle=ob, backend="numpy", reading=reading, control_dt=DT
    )
    b = make_stack(controller, avoidance, obstacle=ob, reading=reading, control_dt=DT)  # compiled
    assert a.backend == "numpy" and not a.reference.fast
    assert b.backend == "compiled" and b.fast and b.reference.fast
    a.reset(q0)
    b.reset(q0)
    _compare(a, b, 25, rng, extra=True)
    if hasattr(a.controller, "theta"):
        assert close(a.controller.theta, b.controller.theta)


@pytest.mark.parametrize("mode", ["thesis", "clik"])
def test_thesis_stack_active_avoidance_and_switching(mode):
    rng = np.random.default_rng(9)
    a = make_stack("smc_mdi1", "repulsive_velocity", reference_mode=mode)
    q0 = a.reference.reset().q_d
    ob = _obstacle_near_arm(q0)
    a = make_stack(
        "smc_mdi1", "repulsive_velocity", reference_mode=mode, obstacle=ob, backend="numpy"
    )
    b = make_stack("smc_mdi1", "repulsive_velocity", reference_mode=mode, obstacle=ob)
    b.fast = True
    a.reset(q0)
    b.reset(q0)
    out = b.step(0.0, q0, np.zeros(6), DT)
    a.step(0.0, q0, np.zeros(6), DT)
    assert np.any(out.qs_dot != 0.0)  # avoidance is active in this comparison
    _compare(a, b, 30, rng, t0=DT)
    b.fast = False  # hand over to numpy mid-episode
    _compare(a, b, 5, rng, t0=31 * DT)
    b.fast = True  # and back
    _compare(a, b, 5, rng, t0=36 * DT)
    # a new episode, a new obstacle and payload (the env's set_scenario): picked up
    ob2 = Obstacle(ob.centre + 0.05, 0.12)
    for s in (a, b):
        s.set_scenario(obstacle=ob2, payload=200.0)
        s.reset(q0)
    _compare(a, b, 20, rng)


def test_stack_errors_match_numpy():
    b = make_stack("smc_mdi1", "none")
    b.fast = True
    with pytest.raises(RuntimeError):
        b.step(0.0, np.zeros(6), np.zeros(6), DT)  # before reset
    b.reset()
    with pytest.raises(ValueError):
        b.step(0.0, np.full(6, np.nan), np.zeros(6), DT)
    b.step(0.0, b.reference.q_d, np.zeros(6), DT)
    with pytest.raises(ValueError):
        b.step(-1.0, b.reference.q_d, np.zeros(6), DT)


@pytest.mark.parametrize("mode", ["thesis", "clik"])
def test_torque_and_null_space_velocity(mode):
    """stack.torque() == stack.step().tau_cmd; the compiled null-space projection == numpy."""
    rng = np.random.default_rng(4)
    a = make_stack("smc_mdi2", "repulsive_velocity", reference_mode=mode)
    q0 = a.reference.reset().q_d
    ob = _obstacle_near_arm(q0)
    a = make_stack(
        "smc_mdi2", "repulsive_velocity", reference_mode=mode, obstacle=ob, backend="numpy"
    )
    b = make_stack("smc_mdi2", "repulsive_velocity", reference_mode=mode, obstacle=ob)
    b.fast = True
    a.reset(q0)
    b.reset(q0)
    for k in range(30):
        q = b.reference.q_d + rng.normal(size=6) * 2e-3
        qd = rng.normal(size=6) * 0.05
        z = rng.normal(size=6) * 0.1
        za, zb = a.null_space_velocity(q, z), b.null_space_velocity(q, z)
        assert close(za, zb)
        ta = a.step(k * DT, q, qd, DT, extra_self_motion=za).tau_cmd
        tb = b.torque(k * DT, q, qd, DT, extra_self_motion=zb)
        assert close(ta, tb)
        assert close(a.controller.last_S, b.controller.last_S)
    assert close(a.controller.theta, b.controller.theta)
    assert close(a.torque(30 * DT, q, qd, DT), b.step(30 * DT, q, qd, DT).tau_cmd)


@pytest.mark.parametrize("controller", ["smc_mdi1", "computed_torque"])
@pytest.mark.parametrize("avoidance", ["none", "repulsive_velocity"])
def test_clik_stack_with_self_motion_rate_equals_numpy(controller, avoidance):
    """The extra self-motion's rate (a clik reference's N qs_ddot) on the compiled path."""
    rng = np.random.default_rng(8)
    kw = dict(reference_mode="clik", task="position")
    q0 = make_stack(controller, avoidance, **kw).reference.reset().q_d
    ob = _obstacle_near_arm(q0)
    a = make_stack(controller, avoidance, obstacle=ob, **kw, backend="numpy")
    b = make_stack(controller, avoidance, obstacle=ob, **kw)
    b.fast = True
    a.reset(q0)
    b.reset(q0)
    _compare(a, b, 30, rng, extra=True, rate=True)
    z, zr = rng.normal(size=6) * 0.1, rng.normal(size=6)
    ta = a.step(30 * DT, q0, np.zeros(6), DT, extra_self_motion=z, extra_self_motion_rate=zr)
    tb = b.torque(30 * DT, q0, np.zeros(6), DT, extra_self_motion=z, extra_self_motion_rate=zr)
    assert close(ta.tau_cmd, tb, atol=1e-10)


@pytest.mark.parametrize("fast", [False, True])
def test_self_motion_rate_needs_a_clik_reference(fast):
    stack = make_stack("smc_mdi1", "none")  # thesis reference mode
    stack.fast = fast
    q0 = stack.reference.reset().q_d
    stack.reset(q0)
    with pytest.raises(ValueError, match="extra_self_motion_rate.*clik"):
        stack.torque(0.0, q0, np.zeros(6), DT, np.zeros(6), extra_self_motion_rate=np.ones(6))
    with pytest.raises(ValueError, match="extra_self_motion_rate.*clik"):
        stack.step(0.0, q0, np.zeros(6), DT, extra_self_motion_rate=np.ones(6))


def _started_fast_stack(avoidance, **kw):
    """A compiled clik stack after its first step, and its start configuration."""
    stack = make_stack("smc_mdi1", avoidance, reference_mode="clik", **kw)
    stack.fast = True
    q0 = stack.reference.reset().q_d
    stack.reset(q0)
    stack.torque(0.0, q0, np.zeros(6), DT)
    return stack, q0


def _last_torque(stack, q0, steps):
    """The torque after ``steps`` more steps with a fixed extra self-motion and rate."""
    for i in range(1, steps + 1):
        tau = stack.torque(i * DT, q0, np.zeros(6), DT, np.full(6, 0.05), np.full(6, 0.5))
    return tau


def test_pickled_kernel_keeps_its_flag_views():
    """The kernel reads its flags from the packed ``ii`` array, which step() and the
    reference's prepare() write through views; a pickled stack must keep those views."""
    stack, q0 = _started_fast_stack("repulsive_velocity")
    clone = pickle.loads(pickle.dumps(stack))
    k = clone._kernel
    assert np.shares_memory(k.sflags, k.ii) and np.shares_memory(k.rk.fl, k.ii)
    assert np.array_equal(_last_torque(stack, q0, 19), _last_torque(clone, q0, 19))
