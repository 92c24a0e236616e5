"""The self-motion mode's ``self_motion_hold``: held (zero order) or ramped (first order)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import puma_gym  # noqa: F401  (registers the env ids)
from puma_gym.robot.params import TORQUE_LIMITS


def _first_step(hold: str, action: np.ndarray):
    env = gym.make(
        "Puma560AvoidRedundant-v0",
        self_motion_scale=1.0,
        action_repeat=40,
        self_motion_hold=hold,
        plant="analytic",
    )
    env.reset(seed=0)
    _, _, _, _, info = env.step(action)
    return env, info


def test_bad_hold_is_refused_naming_it():
    with pytest.raises(ValueError, match="self_motion_hold"):
        gym.make("Puma560AvoidRedundant-v0", self_motion_hold="linear")


def test_first_order_hold_ends_on_the_action_and_asks_less_torque():
    """A step of the action from rest (0 -> 1 rad/s on every joint input) asks the largest
    joint accelerations; ramped over the 40 ms of the action they are bounded by 1 rad/s
    per 40 ms, held they are a velocity jump the controller must absorb in a few steps.
    At the end of the step both report the same null-space input (the projection of the
    full action at the final reference)."""
    a = np.ones(6)
    env0, held = _first_step("zero_order", a)
    env1, ramped = _first_step("first_order", a)
    ratio_held = float(np.max(held["inner_max_abs_tau"] / TORQUE_LIMITS))
    ratio_ramped = float(np.max(ramped["inner_max_abs_tau"] / TORQUE_LIMITS))
    assert ratio_ramped < ratio_held
    ref1 = env1.unwrapped._stack.reference.q_d
    expected = env1.unwrapped._stack.null_space_velocity(ref1, a * 1.0)
    np.testing.assert_allclose(ramped["self_motion"], expected, atol=1e-12)
    # a repeated action is no longer ramped: the second step holds it (same as zero order)
    assert np.array_equal(env1.unwrapped._z_prev, a)


def test_zero_action_after_a_move_ramps_down():
    env, _ = _first_step("first_order", np.ones(6))
    _, _, _, _, info = env.step(np.zeros(6))
    assert np.array_equal(env.unwrapped._z_prev, np.zeros(6))
    # the ramp to zero ends at zero input: no self-motion reported at the end of the step
    np.testing.assert_allclose(info["self_motion"], 0.0, atol=0.0)


def _max_position_error_mm(hold: str, moving: bool, n_actions: int = 50) -> float:
    """Largest inner-step tool position error (mm) over the first 2 s (MuJoCo plant) with
    a smooth self-motion input: each joint's action a 1 Hz sine, amplitude 1 (0.5 rad/s)."""
    env = gym.make(
        "Puma560AvoidRedundant-v0",
        plant="mujoco",
        reference_mode="clik",
        self_motion_scale=0.5,
        action_repeat=40,
        self_motion_hold=hold,
    )
    env.reset(seed=0)
    worst = 0.0
    for k in range(n_actions):
        a = np.sin(2.0 * np.pi * k / 25.0 + np.arange(6)) if moving else np.zeros(6)
        *_, info = env.step(a)
        worst = max(worst, float(np.max(np.abs(info["inner_max_abs_task_error"][:3]))))
    return 1e3 * worst


def test_ramped_self_motion_leaves_the_tracking_to_the_base_controller():
    """With the ramp's slope fed to the reference (N z_dot in qdd_d) the joint-space
    controller is given the self-motion's exact acceleration, so the self-motion barely
    shows in the tool position error.

    Measured (MuJoCo, first 2 s): base controller without self-motion 0.00021 mm; the sine
    input ramped 0.0009 mm (what is left: SMC-MDI1's diagonal inertia model does not cancel
    the coupling torques of the self-motion's accelerations); held (zero order, a velocity
    step every 40 ms) 0.20 mm; ramped without the slope fed forward (before this feed) 0.18
    mm. Bounds: ramped < 0.005 mm (5x margin, 40x below the held input), held > 0.05 mm.
    """
    base = _max_position_error_mm("first_order", moving=False)
    ramped = _max_position_error_mm("first_order", moving=True)
    held = _max_position_error_mm("zero_order", moving=True)
    assert base < 0.001
    assert ramped < 0.005
    assert held > 0.05
