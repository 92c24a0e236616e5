"""``gym.make_vec(id, num_envs=N, **kw)`` gives ``gym.make(id, **kw)``'s episodes.

The registered vector entry point (``puma_gym.envs.batched.make_vector_env``) returns a
``SyncVectorEnv`` of ``gym.make`` envs (the same code path: compared bit for bit) unless
the compiled batch implements the configuration; then it returns
``BatchedPuma560AvoidEnv``: bit for bit on MuJoCo, and on the analytic plant to rounding with the tolerance of
``tests/envs/test_batched.py`` (``RTOL = 1e-9``, ``ATOL = 1e-10``): the batch evaluates the
same closed forms with other associations of the floating-point sums (~1e-16 relative per
operation), the observation's scaling by 1e-3 m turns that into ~1e-13, and 50 steps do
not amplify it much; a wrong term, a missed reset or a draw out of order shows at 1e-6.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import puma_gym
from puma_gym.envs.batched import BatchedPuma560AvoidEnv, make_batched_env
from puma_gym.envs.config import EnvConfig, UnknownKeywordError
from tests.envs._helpers import SHORT, assert_identical, short_trajectory

RTOL = 1e-9
ATOL = 1e-10
SM = "Puma560AvoidSelfMotion-v0"
TORQUE = "Puma560Avoid-v0"


def single_rollouts(env_id: str, seeds: list[int], actions: np.ndarray, **kw: Any) -> list:
    """Per env i: ``gym.make(env_id, **kw)`` reset with ``seeds[i]`` and stepped with
    ``actions[:, i]``, reset as ``SyncVectorEnv``'s NEXT_STEP autoreset does (the step after
    an episode end resets, ignores the action, reward 0)."""
    out = []
    for i, seed in enumerate(seeds):
        env = gym.make(env_id, **kw)
        obs, _ = env.reset(seed=seed)
        rows: list[tuple[Any, ...]] = [(obs,)]
        done = False
        for a in actions[:, i]:
            if done:
                obs, _ = env.reset()
                rows.append((obs, 0.0, False, False))
                done = False
                continue
            obs, r, term, trunc, _ = env.step(a)
            rows.append((obs, float(r), bool(term), bool(trunc)))
            done = term or trunc
        env.close()
        out.append(rows)
    return out


def vector_rollout(venv: Any, seeds: list[int], actions: np.ndarray) -> list:
    """The same rows per env from a vector env (reset with the list of seeds)."""
    obs, _ = venv.reset(seed=seeds)
    rows: list[list[tuple[Any, ...]]] = [[(obs[i],)] for i in range(len(seeds))]
    for a in actions:
        obs, r, term, trunc, _ = venv.step(a)
        for i in range(len(seeds)):
            rows[i].append((obs[i], float(r[i]), bool(term[i]), bool(trunc[i])))
    venv.close()
    return rows


def compare(env_id: str, n_steps: int, exact: bool, mode: str | None = None, **kw: Any) -> Any:
    """make_vec(env_id, num_envs=2, **kw) (``mode``: its ``vectorization_mode``) vs
    gym.make(env_id, **kw) on seeds 3, 4 with seeded random actions; returns the vector
    env's type."""
    rng = np.random.default_rng(0)
    actions = (0.05 * rng.standard_normal((n_steps, 2, 6))).astype(np.float32)
    extra = {} if mode is None else {"vectorization_mode": mode}
    venv = gym.make_vec(env_id, num_envs=2, **extra, **kw)
    kind = type(venv)
    got = vector_rollout(venv, [3, 4], actions)
    want = single_rollouts(env_id, [3, 4], actions, **kw)
    if exact:
        assert_identical(got, want)
    else:
        for g_env, w_env in zip(got, want, strict=True):
            for g, w in zip(g_env, w_env, strict=True):
                np.testing.assert_allclose(g[0], w[0], rtol=RTOL, atol=ATOL)
                if len(w) > 1:
                    np.testing.assert_allclose(g[1], w[1], rtol=RTOL, atol=ATOL)
                    assert g[2:] == w[2:]
    return kind


# ------------------------------------------------------------------ both plants
@pytest.mark.parametrize("env_id", [TORQUE, SM])
def test_default_plant_is_mujoco_and_bitwise_equal_to_make(env_id: str) -> None:
    """No plant keyword: MuJoCo, as gym.make (the old entry point ran the analytic plant),
    in the compiled batch (mj_step from the kernel): the same episodes bit for bit."""
    kind = compare(env_id, 50, exact=True, trajectory=SHORT, mismatch=0.1)
    assert kind is BatchedPuma560AvoidEnv
    kind = compare(env_id, 50, exact=True, mode="sync", trajectory=SHORT, mismatch=0.1)
    assert kind is gym.vector.SyncVectorEnv


@pytest.mark.parametrize("env_id", [TORQUE, SM])
def test_analytic_plant_is_the_batch_and_equal_to_make_to_rounding(env_id: str) -> None:
    """50 steps cross the self-motion episode end (20 env steps): autoreset included."""
    kind = compare(env_id, 50, exact=False, trajectory=SHORT, plant="analytic", mismatch=0.1)
    assert kind is BatchedPuma560AvoidEnv


def test_analytic_configurations_the_batch_lacks_run_single_envs_bitwise() -> None:
    kind = compare(SM, 25, exact=True, trajectory=SHORT, plant="analytic",
                   avoidance="repulsive_forces")
    assert kind is gym.vector.SyncVectorEnv


def test_shorter_episode_limit_and_autoreset_modes() -> None:
    """A max_episode_steps below the horizon is gym.make's TimeLimit (the batch refuses it
    itself, as before); autoreset_mode reaches either vector env."""
    with pytest.raises(NotImplementedError, match="max_episode_steps"):
        make_batched_env(2, max_episode_steps=3, trajectory=SHORT)
    for plant in ("analytic", "mujoco"):
        venv = gym.make_vec(TORQUE, num_envs=2, trajectory=SHORT, plant=plant,
                            max_episode_steps=3)
        assert type(venv) is gym.vector.SyncVectorEnv
        venv.reset(seed=0)
        truncs = [venv.step(np.zeros((2, 6)))[3].tolist() for _ in range(3)]
        assert truncs == [[False, False], [False, False], [True, True]]
    same = AutoresetMode.SAME_STEP
    for plant, kind in (("analytic", BatchedPuma560AvoidEnv), ("mujoco", BatchedPuma560AvoidEnv)):
        venv = gym.make_vec(SM, num_envs=2, trajectory=SHORT, plant=plant, autoreset_mode=same)
        assert type(venv) is kind and venv.metadata["autoreset_mode"] is same
    venv = gym.make_vec(TORQUE, num_envs=2, trajectory=SHORT, plant="analytic",
                        autoreset_mode=AutoresetMode.DISABLED)
    assert type(venv) is gym.vector.SyncVectorEnv
    with pytest.raises(ValueError, match="full_info"):  # single envs always give the info
        gym.make_vec(TORQUE, num_envs=2, trajectory=SHORT, full_info=False,
                     render_mode="rgb_array")
    assert gym.make_vec(TORQUE, num_envs=2, trajectory=SHORT, full_info=False).full_info is False
    assert gym.make_vec(TORQUE, num_envs=2, trajectory=SHORT, plant="analytic",
                        full_info=False).full_info is False


def test_sync_and_async_modes_still_work() -> None:
    for mode in ("sync", "async"):
        venv = gym.make_vec(TORQUE, num_envs=2, vectorization_mode=mode, trajectory=SHORT)
        obs, _ = venv.reset(seed=0)
        assert obs.shape == (2, 36)
        venv.step(np.zeros((2, 6)))
        venv.close()


# ------------------------------------------------------------------ every keyword
NON_DEFAULT: dict[str, tuple[str, dict[str, Any]]] = {
    # keyword: (id, keywords); one non-default value per EnvConfig field
    "plant": (TORQUE, {"plant": "analytic"}),
    "task": (TORQUE, {"task": "position"}),
    "tool_length": (TORQUE, {"tool_length": 0.06}),
    "action_mode": (TORQUE, {"action_mode": "self_motion"}),
    "base_controller": (SM, {"base_controller": "smc_mdi2"}),
    "avoidance": (SM, {"avoidance": "repulsive_forces"}),
    "reference_mode": (SM, {"reference_mode": "thesis"}),
    "controller_params": (SM, {"controller_params": {"boundary_gain": 0.6}}),
    "avoidance_params": (SM, {"avoidance": "repulsive_forces", "avoidance_params": {"d0": 0.2}}),
    "self_motion_scale": (SM, {"self_motion_scale": 0.25}),
    "self_motion_hold": (SM, {"self_motion_hold": "first_order"}),
    "payload": (TORQUE, {"payload": 300.0}),
    "payload_range": (TORQUE, {"payload_range": (250.0, 300.0)}),
    "obstacle_centre": (TORQUE, {"obstacle_centre": (-0.25, -0.5, -0.45)}),
    "obstacle_radius": (TORQUE, {"obstacle_radius": 0.09}),
    "obstacle_offset_range": (TORQUE, {"obstacle_offset_range": (0.01, 0.01, 0.01)}),
    "obstacle_radius_range": (TORQUE, {"obstacle_radius_range": (0.09, 0.11)}),
    "mismatch": (TORQUE, {"mismatch": 0.1}),
    "moving_obstacle": (TORQUE, {"moving_obstacle": True}),
    "scenario_pool": (TORQUE, {"scenario_pool": [{"payload": 250.0}, {"mismatch": 0.1}]}),
    "control_dt": (TORQUE, {"control_dt": 0.002}),
    "action_repeat": (TORQUE, {"action_repeat": 2}),
    "trajectory": (TORQUE, {"trajectory": short_trajectory(0.3)}),
    "ik_branch": (TORQUE, {"ik_branch": SHORT.ik_branch}),
    "reward_weights": (TORQUE, {"reward_weights": {"effort": 0.2}}),
    "clearance_margin": (TORQUE, {"clearance_margin": 0.3}),
    "render_mode": (TORQUE, {"render_mode": "rgb_array", "width": 64, "height": 48}),
    "width": (TORQUE, {"width": 64}),
    "height": (TORQUE, {"height": 48}),
    "render_quality": (TORQUE, {"render_quality": "pretty"}),
    "render_every": (TORQUE, {"render_every": 5}),
    "reading": (TORQUE, {"reading": "thesis"}),
    "step_kernel": (TORQUE, {"step_kernel": False}),
    "observation_dtype": (TORQUE, {"observation_dtype": "float32"}),
    # gym.make's own keywords and render-mode wrapper
    "rgb_array_list": (TORQUE, {"render_mode": "rgb_array_list", "width": 64, "height": 48}),
    "max_episode_steps": (TORQUE, {"max_episode_steps": 2}),
    "disable_env_checker": (TORQUE, {"disable_env_checker": False}),
}


def test_the_keyword_table_covers_every_env_keyword() -> None:
    assert set(EnvConfig.keywords()) <= set(NON_DEFAULT)


@pytest.mark.parametrize("key", list(NON_DEFAULT))
def test_every_keyword_is_accepted_with_make_s_episodes(key: str) -> None:
    env_id, kw = NON_DEFAULT[key]
    kw = {"trajectory": SHORT, **kw}
    venv = gym.make_vec(env_id, num_envs=1, **kw)
    env = gym.make(env_id, **kw)
    obs_v, _ = venv.reset(seed=5)
    obs_s, _ = env.reset(seed=5)
    rows_v, rows_s = [obs_v[0]], [obs_s]
    for _ in range(3):
        out_v = venv.step(np.full((1, 6), 0.01, dtype=np.float32))
        out_s = env.step(np.full(6, 0.01, dtype=np.float32))
        rows_v += [out_v[0][0], float(out_v[1][0]), bool(out_v[2][0]), bool(out_v[3][0])]
        rows_s += [out_s[0], float(out_s[1]), bool(out_s[2]), bool(out_s[3])]
        if out_s[2] or out_s[3]:
            break
    if isinstance(venv, BatchedPuma560AvoidEnv):
        for a, b in zip(rows_v, rows_s, strict=True):
            np.testing.assert_allclose(a, b, rtol=RTOL, atol=ATOL)
    else:
        assert_identical(rows_v, rows_s)
    if kw.get("render_mode") == "rgb_array_list":
        frames = venv.render()[0]  # RenderCollection, as gym.make's
        assert isinstance(frames, list) and frames[0].shape == (48, 64, 3)
    venv.close()
    env.close()


@pytest.mark.parametrize("plant", ["mujoco", "analytic"])
@pytest.mark.parametrize("env_id", puma_gym.ENV_IDS)
def test_bad_keywords_raise_the_env_s_error_naming_keyword_and_id(env_id: str, plant: str) -> None:
    with pytest.raises(UnknownKeywordError) as vec_err:
        gym.make_vec(env_id, num_envs=2, plant=plant, frameskip=4)
    with pytest.raises(UnknownKeywordError) as make_err:
        gym.make(env_id, plant=plant, frameskip=4)
    assert "'frameskip'" in str(vec_err.value) and env_id in str(vec_err.value)
    assert str(vec_err.value) == str(make_err.value)
    with pytest.raises(ValueError, match="plant must be one of"):
        gym.make_vec(env_id, num_envs=2, plant="bullet")


def test_the_spec_stays_serialisable() -> None:
    """The vector entry point is registered by name (a callable spec breaks to_json)."""
    for env_id in puma_gym.ENV_IDS:
        assert env_id in gym.spec(env_id).to_json()
