"""Gymnasium / SB3 API conformance of every registered id, spaces, info and rewards."""

from __future__ import annotations

import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env

import puma_gym
from puma_gym.envs.puma560_avoid import (
    DEFAULT_REWARD_WEIGHTS,
    Puma560AvoidEnv,
    decode_observation,
    puma_env,
)
from puma_gym.robot.params import TORQUE_LIMITS
from tests.envs._helpers import SHORT, make, rollout

INFO_KEYS = {
    "q",
    "qd",
    "tau",
    "tau_cmd",
    "task_error",
    "D2",
    "D3",
    "clearance",
    "cost",
    "t",
    "reward_terms",
    "termination",
    "diverged",
    "action_clipped",
}
"""The info keys the requirements name (after reset and every step)."""

CASES = [
    *((env_id, {}) for env_id in puma_gym.ENV_IDS),
    ("Puma560Avoid-v0", {"plant": "analytic", "task": "position"}),
    (
        "Puma560Avoid-v0",
        {
            "action_mode": "self_motion",
            "plant": "analytic",
            "avoidance": "repulsive_velocity",
            "reference_mode": "thesis",
        },
    ),
]
IDS = [f"{env_id}-{'-'.join(f'{v}' for v in kw.values()) or 'default'}" for env_id, kw in CASES]


def test_registered_ids() -> None:
    assert len(puma_gym.ENV_IDS) >= 3
    modes = set()
    for env_id in puma_gym.ENV_IDS:
        assert env_id in gym.registry
        env = make(env_id)
        assert isinstance(env.unwrapped, Puma560AvoidEnv)
        modes.add(env.unwrapped.action_mode)
        env.close()
    assert modes == {"torque", "self_motion"}


@pytest.mark.parametrize(("env_id", "kwargs"), CASES, ids=IDS)
def test_gymnasium_check_env(env_id: str, kwargs: dict) -> None:
    env = make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env.unwrapped, skip_render_check=True)
    # the observation Box is unbounded by design (joint angles are not wrapped, velocities
    # are bounded only by the divergence test): the checker's infinity notes are expected
    unexpected = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert not unexpected
    env.close()


@pytest.mark.parametrize(("env_id", "kwargs"), CASES, ids=IDS)
def test_sb3_check_env(env_id: str, kwargs: dict) -> None:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)
    messages = [str(w.message) for w in caught if "puma_gym" not in str(w.filename)]
    assert not [m for m in messages if "observation" in m.lower() and "inf" not in m.lower()]
    env.close()


def test_rgb_array_passes_render_check() -> None:
    env = make(render_mode="rgb_array", width=160, height=120)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity")
        gym_check_env(env.unwrapped)  # includes the render checks
    env.close()


@pytest.mark.parametrize("env_id", puma_gym.ENV_IDS)
def test_reward_is_exact_sum_of_terms_and_info_keys(env_id: str) -> None:
    env = make(env_id, plant="analytic")
    steps = rollout(env, seed=3, n=40, scale=0.3)
    obs, info = steps[0]
    assert INFO_KEYS <= set(info)
    n_steps = 0
    for item in steps[1:]:
        if len(item) == 2:
            continue
        obs, r, term, trunc, info = item
        n_steps += 1
        assert INFO_KEYS <= set(info)
        assert set(info["reward_terms"]) == set(DEFAULT_REWARD_WEIGHTS)
        assert isinstance(r, float)
        assert r == sum(info["reward_terms"].values())  # exact, same summation order
        assert info["cost"] in (0.0, 1.0)
        assert info["tau"].shape == info["tau_cmd"].shape == (6,)
        assert np.all(np.abs(info["tau"]) <= TORQUE_LIMITS)
        assert info["t"] > 0.0
    assert n_steps == 40
    env.close()


def test_reward_weights_scale_the_terms() -> None:
    base = make(plant="analytic")
    heavy = make(plant="analytic", reward_weights={"effort": 2.0, "tracking": 0.0})
    a = np.full(6, 0.4, dtype=np.float32)
    base.reset(seed=0)
    heavy.reset(seed=0)
    _, _, _, _, i1 = base.step(a)
    _, r2, _, _, i2 = heavy.step(a)
    assert i2["reward_terms"]["effort"] == pytest.approx(20.0 * i1["reward_terms"]["effort"])
    assert i2["reward_terms"]["tracking"] == 0.0
    assert i1["reward_terms"]["effort"] == pytest.approx(-0.1 * 0.16)
    assert r2 == sum(i2["reward_terms"].values())


@pytest.mark.parametrize("env_id", puma_gym.ENV_IDS)
def test_observations_stay_in_space(env_id: str) -> None:
    env = make(env_id, plant="analytic")
    space = env.observation_space
    for item in rollout(env, seed=5, n=60, scale=0.5):
        obs = item[0]
        assert obs.dtype == space.dtype and obs.shape == space.shape
        assert np.all(np.isfinite(obs))
        assert space.contains(obs)
    env.close()


def test_observation_layout_and_decode() -> None:
    env = make(plant="analytic")
    obs, info = env.reset(seed=0)
    u = env.unwrapped
    s = u.observation_layout.slices()
    assert u.observation_layout.size == env.observation_space.shape[0] == 21 + 3 * 5
    np.testing.assert_allclose(obs[s["q"]] * np.pi, info["q"], rtol=1e-15)
    np.testing.assert_allclose(obs[s["distances"]] * 0.4, [info["D2"], info["D3"]])
    np.testing.assert_allclose(obs[s["task_error"]], 0.0, atol=1e-6)
    assert obs[s["phase"]][0] == 0.0
    d = decode_observation(obs, "thesis", SHORT.duration)
    np.testing.assert_allclose(d["q"], info["q"], rtol=1e-15)
    np.testing.assert_allclose(d["obstacle_centre"], info["obstacle_centre"])
    assert d["payload"] == pytest.approx(info["payload"])
    pos = make(plant="analytic", task="position")
    assert pos.observation_space.shape == (21 + 9,)


def test_initial_state_on_the_trajectory() -> None:
    env = make(plant="analytic")
    _, info = env.reset(seed=0)
    assert np.max(np.abs(info["task_error"])) < 1e-9
    np.testing.assert_array_equal(info["qd"], np.zeros(6))
    assert info["t"] == 0.0 and info["termination"] is None
    assert info["mismatch"] == {"mass": 1.0, "friction": 1.0, "payload": 1.0}
    assert info["payload"] == 315.0  # thesis SMC payload (default base_controller smc_mdi1)


def test_torque_action_semantics_and_clipping() -> None:
    env = make(plant="analytic")
    env.reset(seed=0)
    a = np.array([0.5, -0.25, 2.0, -3.0, 0.0, 1.0], dtype=np.float32)
    _, _, _, _, info = env.step(a)
    assert info["action_clipped"] is True
    expected = np.clip(a.astype(np.float64), -1, 1) * TORQUE_LIMITS
    np.testing.assert_array_equal(info["tau_cmd"], expected)
    np.testing.assert_array_equal(info["tau"], expected)
    assert info["saturated"].tolist() == [False, False, True, True, False, True]
    _, _, _, _, info = env.step(np.zeros(6))  # float64 and int actions are accepted
    assert info["action_clipped"] is False
    _, _, _, _, info = env.step(np.zeros(6, dtype=np.int64))
    np.testing.assert_array_equal(info["tau_cmd"], np.zeros(6))


def test_self_motion_action_is_in_the_null_space() -> None:
    env = make(
        "Puma560AvoidRedundant-v0", plant="analytic", reference_mode="thesis", action_repeat=1
    )
    env.reset(seed=0)
    u = env.unwrapped
    from puma_gym.robot.kinematics import task_jacobian

    a = np.array([1.0, -1.0, 0.5, 0.2, -0.3, 0.7], dtype=np.float32)
    q_d = u.stack.reference.q_d
    _, _, _, _, info = env.step(a)
    z = info["self_motion"]
    assert np.linalg.norm(z) > 0.1
    jac = task_jacobian(q_d, "position", u.tool_length)
    np.testing.assert_allclose(jac @ z, 0.0, atol=1e-12)
    # thesis task: the null space is joint 6 alone
    env = make("Puma560AvoidSelfMotion-v0", plant="analytic")
    env.reset(seed=0)
    _, _, _, _, info = env.step(a)
    np.testing.assert_allclose(info["self_motion"][:5], 0.0, atol=1e-12)
    assert info["self_motion"][5] == pytest.approx(0.7 * 0.5)


def test_model_and_data_are_mujoco_objects() -> None:
    env = make()
    env.reset(seed=0)
    u = env.unwrapped
    assert isinstance(u.model, mujoco.MjModel)
    assert isinstance(u.data, mujoco.MjData)
    env.step(np.zeros(6, dtype=np.float32))
    data = u.data
    np.testing.assert_array_equal(data.qpos[:6], u.plant.q)
    tool = data.site_xpos[u.model.site("tool").id]  # derived quantities at the current state
    from puma_gym.robot.kinematics import tool_pose

    np.testing.assert_allclose(tool, tool_pose(u.plant.q, u.tool_length)[:3, 3], atol=1e-9)
    with pytest.raises(AttributeError, match="mujoco"):
        _ = make(plant="analytic").unwrapped.model


def test_self_motion_moves_the_joints_not_the_task() -> None:
    """clik reference (default): the action accumulates as self-motion of links 2-3 while
    the joint reference stays on the task (position task: 3 redundant DOF); the measured
    tool error is the base controller's lag behind the moving reference (~v / lambda)."""
    from puma_gym.robot.kinematics import task_coordinates

    env = make("Puma560AvoidRedundant-v0", plant="analytic")
    still = make("Puma560AvoidRedundant-v0", plant="analytic")
    env.reset(seed=0)
    still.reset(seed=0)
    u = env.unwrapped
    a = np.full(6, 0.3, dtype=np.float32)
    for _ in range(10):  # 0.1 s
        _, _, term, trunc, info = env.step(a)
        _, _, _, _, ref = still.step(np.zeros(6, dtype=np.float32))
        assert not (term or trunc)
        x_ref = task_coordinates(u.stack.reference.q_d, "position", u.tool_length)
        x_des = u.trajectory.sample(info["t"] - u.control_dt)[0][:3]  # q_d of the last inner step
        assert np.linalg.norm(x_des - x_ref) < 1e-6  # the reference does not leave the task
    assert np.max(np.abs(info["q"] - ref["q"])) > 0.005  # the arm moved in the null space
    assert np.linalg.norm(info["task_error"]) < 1e-3  # the tool stayed within 1 mm
    assert np.linalg.norm(info["self_motion"]) > 0.1


def test_puma_env_finds_the_env_under_wrappers_and_names_anything_else():
    env = gym.wrappers.TimeLimit(make(), max_episode_steps=5)
    assert puma_env(env) is env.unwrapped
    assert isinstance(puma_env(env), Puma560AvoidEnv)
    other = gym.make("CartPole-v1")
    with pytest.raises(TypeError, match="expected a Puma560Avoid env.*CartPoleEnv"):
        puma_env(other)
