"""The issue-4 repair: avoidance torques through the dynamically consistent null space.

Checked against an independent computation: the projected torque is the A^-1-weighted
closest torque to the raw one among those that cause no task acceleration, i.e. the
solution of the KKT system of  min (t - tau)^T A^-1 (t - tau)  s.t.  J A^-1 t = 0,
solved here as one dense linear system (no projector formula involved).
"""

from __future__ import annotations

import numpy as np
import pytest

import baselines
from puma_gym.control.stack import AVOIDANCE_PROJECTIONS, dynamic_null_space_torque
from puma_gym.robot.dynamics import ClosedFormModel
from puma_gym.robot.kinematics import task_jacobian
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH

RNG = np.random.default_rng(4)


def _kkt_projection(tau, jac, mass):
    """min (t - tau)^T A^-1 (t - tau) s.t. J A^-1 t = 0, by its KKT system."""
    ainv = np.linalg.inv(mass)
    m = jac.shape[0]
    kkt = np.zeros((6 + m, 6 + m))
    kkt[:6, :6] = 2.0 * ainv
    kkt[:6, 6:] = (jac @ ainv).T
    kkt[6:, :6] = jac @ ainv
    rhs = np.concatenate([2.0 * ainv @ tau, np.zeros(m)])
    return np.linalg.solve(kkt, rhs)[:6]


@pytest.mark.parametrize("task", ["thesis", "position", "vertical_free"])
def test_projection_matches_kkt_and_causes_no_task_acceleration(task):
    model = ClosedFormModel(payload=200.0)
    for _ in range(20):
        q = RNG.uniform(-2.5, 2.5, 6)
        tau = RNG.normal(0.0, 20.0, 6)
        jac = task_jacobian(q, task, DEFAULT_TOOL_LENGTH)
        if np.linalg.svd(jac, compute_uv=False)[-1] < 1e-3:
            continue  # too near a task singularity for a well-posed comparison
        mass = model.mass_matrix(q)
        out = dynamic_null_space_torque(tau, jac, mass)
        # 1e-9 relative: both are dense solves of conditioned systems (cond(A) ~ 1e3)
        np.testing.assert_allclose(out, _kkt_projection(tau, jac, mass), rtol=0, atol=1e-9 * 20)
        np.testing.assert_allclose(jac @ np.linalg.solve(mass, out), 0.0, atol=1e-9)
        # a projector: applying it twice changes nothing
        np.testing.assert_allclose(dynamic_null_space_torque(out, jac, mass), out, atol=1e-9)


def test_projection_option_is_validated():
    assert AVOIDANCE_PROJECTIONS == ("none", "dynamic")
    with pytest.raises(ValueError, match="avoidance_projection"):
        baselines.make("computed_torque", "repulsive_forces", avoidance_projection="null")
    policy = baselines.make(
        "computed_torque", "repulsive_forces", avoidance_projection="dynamic"
    )
    assert policy.stack.avoidance_projection == "dynamic"
    assert policy.stack.backend == "compiled"  # the projection runs in numpy around the kernel


@pytest.mark.parametrize("avoidance", ["repulsive_forces", "repulsive_torques"])
def test_projected_stack_compiled_equals_numpy(avoidance):
    """The projection has no kernel: on the compiled backend it projects the kernel's
    avoidance torque, and gives the numpy backend's torques to rounding."""
    from puma_gym.envs.puma560_avoid import start_configuration
    from puma_gym.robot.kinematics import joint_origins
    from puma_gym.task.obstacle import Obstacle

    q0 = start_configuration(baselines.make_stack("smc_mdi1").reference.trajectory,
                             DEFAULT_TOOL_LENGTH)
    o = joint_origins(q0, DEFAULT_TOOL_LENGTH)  # an obstacle in the links' influence zone
    # the position task: a 3-D null space, so the projected torque is not near zero
    kw = dict(avoidance_projection="dynamic", payload=200.0, task="position",
              obstacle=Obstacle(0.5 * (o[3] + o[4]) + np.array([0.0, 0.0, -0.30]), 0.1))
    a = baselines.make_stack("smc_mdi1", avoidance, backend="numpy", **kw)
    b = baselines.make_stack("smc_mdi1", avoidance, **kw)
    a.reset(q0)
    b.reset(q0)
    rng = np.random.default_rng(3)
    for k in range(20):
        q = q0 + rng.normal(size=6) * 1e-2
        qd = rng.normal(size=6) * 0.05
        oa, ob = a.step(k * 1e-3, q, qd, 1e-3), b.step(k * 1e-3, q, qd, 1e-3)
        tb = b.torque((k + 0.5) * 1e-3, q, qd, 1e-3) if k % 2 else None
        ta = a.torque((k + 0.5) * 1e-3, q, qd, 1e-3) if k % 2 else None
        # the stacks agree to 1e-12 N m without the projection (tests/fast/test_stack.py);
        # the projection's solves with A(q) (cond ~ 1e3) scale that rounding up
        for f in ("tau_cmd", "tau_task", "tau_avoid"):
            np.testing.assert_allclose(getattr(oa, f), getattr(ob, f), rtol=0, atol=1e-9)
        if ta is not None:
            np.testing.assert_allclose(ta, tb, rtol=0, atol=1e-9)
    assert np.any(np.abs(oa.tau_avoid) > 1e-3)  # the avoidance is active: a real comparison


def test_projected_torque_in_the_stack_equals_the_formula():
    policy = baselines.make(
        "smc_mdi1", "repulsive_torques", avoidance_projection="dynamic", payload=200.0
    )
    stack = policy.stack
    from puma_gym.envs.puma560_avoid import start_configuration

    q = start_configuration(policy.trajectory, DEFAULT_TOOL_LENGTH) + 0.01
    stack.reset(q)
    out = stack.step(0.0, q, np.zeros(6), 1e-3)
    raw = stack.avoidance.torque(q, np.zeros(6))
    jac = task_jacobian(q, "thesis", DEFAULT_TOOL_LENGTH)
    expected = dynamic_null_space_torque(raw, jac, stack.controller.model.mass_matrix(q))
    np.testing.assert_allclose(out.tau_avoid, expected, atol=1e-12)
