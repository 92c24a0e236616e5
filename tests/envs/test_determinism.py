"""Seeded determinism (single, sync and async vector envs, SB3 vec envs) and pickling."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import puma_gym  # noqa: F401
from tests.envs._helpers import SHORT, assert_identical, make, rollout

RANDOMISED = {
    "obstacle_offset_range": (0.04, 0.04, 0.02),
    "payload_range": (150.0, 300.0),
    "mismatch": 0.2,
}


@pytest.mark.parametrize(
    ("env_id", "plant"),
    [
        ("Puma560Avoid-v0", "mujoco"),
        ("Puma560Avoid-v0", "analytic"),
        ("Puma560AvoidSelfMotion-v0", "mujoco"),
        ("Puma560AvoidRedundant-v0", "analytic"),
    ],
)
def test_same_seed_gives_bitwise_identical_rollouts(env_id: str, plant: str) -> None:
    runs = []
    for _ in range(2):
        env = make(env_id, plant=plant, **RANDOMISED)
        runs.append(rollout(env, seed=11, n=30, scale=0.3))
        env.close()
    assert_identical(runs[0], runs[1])
    other = make(env_id, plant=plant, **RANDOMISED)
    different = rollout(other, seed=12, n=30, scale=0.3)
    assert not np.array_equal(different[0][0], runs[0][0][0])  # the seed matters


def _vector_rollout(vec: gym.vector.VectorEnv, n: int) -> list:
    rng = np.random.default_rng(0)
    obs, info = vec.reset(seed=[3, 4])
    out = [obs, info]
    for _ in range(n):
        a = (0.5 + 0.2 * rng.standard_normal((vec.num_envs, 6))).astype(np.float32)  # biased: the arm leaves its path
        out.append(vec.step(a))
    vec.close()
    return out


def test_sync_and_async_vector_envs_are_identical_and_match_single_envs() -> None:
    kwargs = {"trajectory": SHORT, "plant": "mujoco", **RANDOMISED}
    sync = gym.make_vec("Puma560Avoid-v0", num_envs=2, vectorization_mode="sync", **kwargs)
    asyn = gym.make_vec("Puma560Avoid-v0", num_envs=2, vectorization_mode="async", **kwargs)
    assert isinstance(asyn, gym.vector.AsyncVectorEnv)
    n = 80  # beyond the first episode end (zero-mean random torques: the arm falls)
    r_sync = _vector_rollout(sync, n)
    r_async = _vector_rollout(asyn, n)
    for a, b in zip(r_sync, r_async, strict=True):
        if isinstance(a, tuple):  # (obs, rew, term, trunc, info)
            for x, y in zip(a[:4], b[:4], strict=True):
                np.testing.assert_array_equal(x, y)
        elif isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
    assert any(np.any(step[2]) for step in r_sync[2:])  # an autoreset happened
    # env 0 of the vector env == a single env with the same seed and actions
    single = gym.make("Puma560Avoid-v0", **kwargs)
    obs, _ = single.reset(seed=3)
    np.testing.assert_array_equal(obs, r_sync[0][0])
    rng = np.random.default_rng(0)
    for k in range(5):
        a = (0.5 + 0.2 * rng.standard_normal((2, 6))).astype(np.float32)
        obs, rew, *_ = single.step(a[0])
        np.testing.assert_array_equal(obs, r_sync[2 + k][0][0])
        assert rew == r_sync[2 + k][1][0]


def test_vector_env_self_motion_mode() -> None:
    vec = gym.make_vec(
        "Puma560AvoidSelfMotion-v0",
        num_envs=2,
        vectorization_mode="async",
        trajectory=SHORT,
        plant="analytic",
    )
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (2, 36)
    for _ in range(3):
        obs, rew, term, trunc, info = vec.step(np.zeros((2, 6), dtype=np.float32))
    np.testing.assert_array_equal(obs[0], obs[1])  # same scenario, no randomisation
    assert "reward_terms" in info and "tau" in info
    vec.close()


def test_sb3_dummy_and_subproc_vec_envs() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    def factory(rank: int):
        def _init() -> gym.Env:
            env = make(plant="analytic", **RANDOMISED)
            env.reset(seed=100 + rank)
            return env

        return _init

    results = []
    for make_vec in (DummyVecEnv, lambda fns: SubprocVecEnv(fns, start_method="fork")):
        vec = make_vec([factory(0), factory(1)])
        vec.seed(5)
        obs = [vec.reset()]
        rng = np.random.default_rng(1)
        for _ in range(70):
            obs_t, rew, done, infos = vec.step(
                (0.2 * rng.standard_normal((2, 6))).astype(np.float32)
            )
            obs.append(obs_t)
            obs.append(np.asarray(rew, dtype=np.float32))  # DummyVecEnv keeps float32 rewards
        assert len(infos) == 2 and "reward_terms" in infos[0]
        vec.close()
        results.append(obs)
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    ("env_id", "plant"),
    [
        ("Puma560Avoid-v0", "mujoco"),
        ("Puma560Avoid-v0", "analytic"),
        ("Puma560AvoidSelfMotion-v0", "mujoco"),
        ("Puma560AvoidRedundant-v0", "analytic"),
    ],
)
def test_pickled_env_continues_identically(env_id: str, plant: str) -> None:
    env = make(env_id, plant=plant, **RANDOMISED)
    env.reset(seed=21)
    rng = np.random.default_rng(2)
    actions = (0.2 * rng.standard_normal((12, 6))).astype(np.float32)
    for a in actions[:5]:
        env.step(a)
    clone = pickle.loads(pickle.dumps(env))
    for a in actions[5:]:
        assert_identical(env.step(a), clone.step(a))
    # and the clone's next episode is the original's
    assert_identical(env.reset(), clone.reset())


def test_pickled_mujoco_env_steps_its_own_state() -> None:
    env = make()
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    clone.step(np.full(6, 0.5, dtype=np.float32))
    u = clone.unwrapped
    assert u.data.qvel.any()  # the stepped state is the MjData the model exposes
    np.testing.assert_array_equal(u.data.qpos[:6], u.plant.q)
    assert not env.unwrapped.plant.qd.any()  # the original is untouched
