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
