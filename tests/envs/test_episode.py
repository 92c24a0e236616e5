"""Episode end (truncation, collision, tracking, divergence) and the one-loop guarantee."""

from __future__ import annotations

import numpy as np
import pytest

import baselines
from puma_gym.plant.base import PlantDiverged
from puma_gym.robot.kinematics import joint_origins
from puma_gym.robot.params import LINK_CAPSULE_RADIUS, OBSTACLE_RADIUS
from tests.envs._helpers import SHORT, make

ZERO = np.zeros(6, dtype=np.float32)


def test_truncated_exactly_at_the_trajectory_end() -> None:
    env = make("Puma560AvoidSelfMotion-v0", plant="analytic", action_repeat=7)
    env.reset(seed=0)
    n, trunc, term = 0, False, False
    while not (trunc or term):
        _, _, term, trunc, info = env.step(ZERO)
        n += 1
    assert trunc and not term and info["termination"] is None
    assert n == 29  # ceil(200 / 7): the last env.step runs the 4 remaining inner steps
    assert info["inner_steps"] == 200 - 28 * 7
    assert info["t"] == pytest.approx(SHORT.duration, abs=1e-12)
    assert np.max(np.abs(info["task_error"][:3])) < 1e-4  # the thesis SMC tracked it
    assert info["cost"] == 0.0


def test_terminated_on_tracking_error() -> None:
    env = make(plant="analytic")
    env.reset(seed=0)
    term = False
    while not term:  # no torque: the arm falls under gravity and the payload
        _, r, term, trunc, info = env.step(ZERO)
        assert not trunc
    assert info["termination"] == "tracking" and not info["diverged"]
    assert np.linalg.norm(info["task_error"][:3]) > 0.05
    assert r == sum(info["reward_terms"].values())


def _beside_the_wrist(clearance: float) -> tuple[np.ndarray, np.ndarray]:
    """An obstacle centre beside O4 (outward and along +joint-1 motion) at ``clearance`` (m)
    from link 3's capsule, and the joint-1 torque action that drives link 3 into it. The
    start posture's elbow hangs beside the base column, so the wrist is the reachable side."""
    q0 = make(plant="analytic").unwrapped._q0
    o4 = joint_origins(q0)[4]
    radial = np.array([o4[0], o4[1], 0.0]) / np.hypot(o4[0], o4[1])
    tangential = np.cross([0.0, 0.0, 1.0], radial)  # where joint 1 moves O4 for tau_1 > 0
    d = (radial + tangential) / np.linalg.norm(radial + tangential)
    centre = o4 + d * (OBSTACLE_RADIUS + LINK_CAPSULE_RADIUS[3] + clearance)
    action = np.zeros(6, dtype=np.float32)
    action[0] = 0.3
    return centre, action


def test_terminated_on_collision_with_cost() -> None:
    centre, push = _beside_the_wrist(0.005)
    env = make(plant="analytic", obstacle_centre=centre)
    _, info = env.reset(seed=0)
    assert 0.0 < info["clearance"] < 0.01
    assert info["cost"] == 1.0  # already within the cost margin
    term = False
    while not term:  # joint 1 swings link 3 onto the obstacle before the tool is 5 cm off
        _, _, term, _, info = env.step(push)
    assert info["termination"] == "collision"
    assert info["clearance"] < 0.0 and info["inner_min_clearance"] < 0.0
    assert info["cost"] == 1.0
    assert info["reward_terms"]["clearance"] < -1.0


def test_divergence_of_the_mujoco_plant_terminates_and_reset_recovers() -> None:
    env = make()
    u = env.unwrapped
    obs0, _ = env.reset(seed=0)
    gravity = u.model.opt.gravity.copy()
    u.model.opt.gravity[:] = (0.0, 0.0, -1.0e12)  # a hacked plant: the state explodes
    try:
        obs, r, term, trunc, info = env.step(ZERO)
    finally:
        u.model.opt.gravity[:] = gravity
    assert term and not trunc
    assert info["diverged"] is True and info["termination"] == "diverged"
    assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
    np.testing.assert_array_equal(obs, obs0)  # the last finite state (the start)
    assert r == -100.0 == sum(info["reward_terms"].values())
    assert info["mujoco_warnings"]  # MuJoCo's own warning is surfaced
    with pytest.raises(RuntimeError, match="reset"):
        env.step(ZERO)
    obs, info = env.reset()
    np.testing.assert_array_equal(obs, obs0)
    assert not info["diverged"] and not info["mujoco_warnings"]
    _, _, term, _, info = env.step(ZERO)
    assert not term and info["t"] == pytest.approx(1e-3)


def test_divergence_mid_step_keeps_the_last_finite_measure(monkeypatch) -> None:
    env = make(plant="analytic", action_repeat=5)
    env.reset(seed=0)
    plant = env.unwrapped.plant
    real_step, calls = plant.step, {"n": 0}

    def exploding_step(tau):
        calls["n"] += 1
        if calls["n"] == 3:
            raise PlantDiverged("test: exploded")
        real_step(tau)

    monkeypatch.setattr(plant, "step", exploding_step)
    _, _, term, _, info = env.step(ZERO)
    assert term and info["diverged"]
    assert info["t"] == pytest.approx(2e-3)  # two good inner steps
    assert info["inner_steps"] == 2


def test_non_finite_controller_torque_is_divergence(monkeypatch) -> None:
    env = make("Puma560AvoidSelfMotion-v0", plant="analytic", action_repeat=1)
    env.reset(seed=0)
    stack = env.unwrapped.stack
    real = stack.torque  # the env's inner loop reads only the commanded torque

    def nan_torque(*args, **kwargs):
        real(*args, **kwargs)
        return np.full(6, np.nan)

    monkeypatch.setattr(stack, "torque", nan_torque)
    obs, _, term, _, info = env.step(ZERO)
    assert term and info["diverged"]
    assert np.all(np.isfinite(obs))
    np.testing.assert_array_equal(info["tau"], np.zeros(6))  # nothing was applied
    monkeypatch.undo()
    env.reset()
    assert not env.step(ZERO)[2]


@pytest.mark.parametrize("reference_mode", ["clik", "thesis"])
def test_baseline_policy_matches_self_motion_env_with_zero_action(reference_mode: str) -> None:
    """One loop for all agents: ``baselines.make`` through torque-mode ``env.step`` is the
    self-motion env's own stack with a zero action (same torques, to float32 rounding of the
    normalised action)."""
    policy = baselines.make("smc_mdi1", reference_mode=reference_mode, trajectory=SHORT)
    torque_env = make()
    motion_env = make("Puma560AvoidSelfMotion-v0", action_repeat=1, reference_mode=reference_mode)
    obs, _ = torque_env.reset(seed=0)
    motion_env.reset(seed=0)
    policy.reset()
    for _ in range(120):
        action, _ = policy.predict(obs)
        obs, _, t1, tr1, info_t = torque_env.step(action)
        _, _, t2, tr2, info_m = motion_env.step(ZERO)
        np.testing.assert_allclose(info_t["tau"], info_m["tau"], rtol=1e-5, atol=1e-4)
        np.testing.assert_allclose(info_t["q"], info_m["q"], rtol=0, atol=1e-9)
        assert (t1, tr1) == (t2, tr2) == (False, False)
    assert np.max(np.abs(info_m["tau"])) > 1.0  # the comparison is not trivially zero
