"""Task-space computed torque (puma_gym/control/computed_torque.py), the thesis chapter-2 law."""

from __future__ import annotations

import numpy as np
import pytest

from puma_gym.control.base import Reference
from puma_gym.control.computed_torque import CONTROLLERS, ComputedTorque
from puma_gym.robot.dynamics import ClosedFormModel
from puma_gym.robot.kinematics import task_state
from tests.control.test_reference import DT, Q_TEST, closed_loop, reconstructed_trajectory

QD = np.array([0.2, -0.1, 0.3, 0.1, -0.2, 0.05])


def test_registry_and_defaults() -> None:
    assert CONTROLLERS == {"computed_torque": ComputedTorque}
    ct = ComputedTorque()
    assert np.array_equal(ct.Kp, np.full(5, 20000.0))
    assert np.allclose(ct.Kd, 2.0 * np.sqrt(20000.0))
    assert ct.model.payload == 310.0  # type: ignore[attr-defined]
    assert ComputedTorque(task="position").Kp.shape == (3,)


def test_zero_error_law_is_the_inverse_model() -> None:
    """With X = X_d and X_dot = Xd_dot, tau = A J+ (Xdd_d - Jdot qd) + H (to rounding)."""
    st = task_state(Q_TEST, QD, "thesis")
    xdd = np.array([0.2, -0.1, 0.3, 0.5, -0.4])
    ref = Reference(0.0, st.X, st.X_dot, xdd, Q_TEST, QD, np.zeros(6))
    ct = ComputedTorque()
    ct.reset()
    model = ClosedFormModel(payload=310.0)
    qdd = np.linalg.pinv(st.J) @ (xdd - st.Jdot_qd)
    want = model.mass_matrix(Q_TEST) @ qdd + model.bias(Q_TEST, QD)
    assert np.allclose(ct.compute(Q_TEST, QD, ref, DT), want, atol=1e-9)


def test_tracks_a_short_segment() -> None:
    """0.5 s on the AnalyticPlant with the thesis's 310 N payload (known to the model).
    Measured 0.025 mm / 0.005 deg (ZOH at 1 kHz and the friction sign flips inside a step
    are the only errors on an exact model); bounds 0.1 mm and 0.02 deg."""
    res = closed_loop(ComputedTorque(), payload=310.0)
    assert res.pos_mm.max() < 0.1, res.pos_mm
    assert res.ang_deg.max() < 0.02, res.ang_deg
    assert res.tau_max[1] < 107.36
    # J+ only: joint 6 (the null space of the thesis task) is never commanded to move
    assert res.joint[5] < 1e-9


def test_tracks_the_reconstructed_trajectory_start() -> None:
    """First 0.5 s of the reconstructed thesis trajectory, 310 N: measured 0.020 mm /
    0.001 deg, joint-2 peak 102 N m at the start (static 92 N m; thesis 85 N m max)."""
    res = closed_loop(ComputedTorque(), payload=310.0, trajectory=reconstructed_trajectory())
    assert res.pos_mm.max() < 0.1, res.pos_mm
    assert res.ang_deg.max() < 0.01, res.ang_deg
    assert res.tau_max[1] < 107.36


def test_null_space_damping_follows_self_motion() -> None:
    """The printed law ignores the joint reference: a self-motion request qs_dot (method 3,
    a residual) has no effect. With null_space_damping kn = 50 1/s the free joint follows
    it (time constant 20 ms) and the task errors are unchanged."""
    qs = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.3])
    plain = closed_loop(ComputedTorque(), payload=310.0, duration=0.3, qs_dot=qs)
    damped = closed_loop(
        ComputedTorque(null_space_damping=50.0), payload=310.0, duration=0.3, qs_dot=qs
    )
    # thesis mode: q_d6 stays fixed, so |q6 - q_d6| is the integrated self-motion
    assert plain.joint[5] < 1e-9
    assert damped.joint[5] > 0.3 * 0.25  # moved ~0.3 rad/s x (0.3 s - 20 ms lag)
    assert damped.pos_mm.max() < 1.5 * plain.pos_mm.max() + 1e-3


def test_bad_gains_and_misuse_raise() -> None:
    with pytest.raises(ValueError, match="Kp"):
        ComputedTorque(Kp=[1.0, 2.0])
    with pytest.raises(ValueError, match="Kp"):
        ComputedTorque(Kp=0.0)
    with pytest.raises(ValueError, match="Kd"):
        ComputedTorque(Kd=-1.0)
    with pytest.raises(ValueError, match="null_space_damping"):
        ComputedTorque(null_space_damping=-1.0)
    with pytest.raises(ValueError, match="task"):
        ComputedTorque(task="joint")
    ct = ComputedTorque()
    st = task_state(Q_TEST, QD, "thesis")
    ref = Reference(0.0, st.X, st.X_dot, np.zeros(5), Q_TEST, QD, np.zeros(6))
    with pytest.raises(RuntimeError, match="reset"):
        ct.compute(Q_TEST, QD, ref, DT)
