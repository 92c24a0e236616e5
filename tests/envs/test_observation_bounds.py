"""The observation space's finite bounds (issue 17): each is an upper bound the env
guarantees, checked against an independent computation (random configurations, dense
trajectory samples, rollouts that end in every way), and Gymnasium's checker is silent."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import puma_gym
from puma_gym.envs.batched import BatchedPuma560AvoidEnv
from puma_gym.envs.observation import ANGLE_RATE_BOUND, ObservationLayout
from puma_gym.robot.kinematics import frames, geometric_jacobian, reach_bound
from puma_gym.task.trajectory import Trajectory, thesis_trajectory
from tests.envs._helpers import SHORT


@pytest.mark.parametrize("tool_length", [0.05625, 1.0])
def test_reach_bound_covers_every_frame_and_link_point(tool_length: float) -> None:
    """Joint origins, the tool point and points along the links of 20,000 random
    configurations (all joint angles over a full turn) lie within the bound; the bound is
    not loose by more than the triangle inequality's slack (< 1.5x the sampled maximum)."""
    rng = np.random.default_rng(17)
    bound = reach_bound(tool_length)
    worst = 0.0
    for _ in range(20_000):
        fr = frames(rng.uniform(-np.pi, np.pi, 6), tool_length)
        pts = fr[:, :3, 3]
        # links are segments between consecutive origins: their points are convex
        # combinations, so the ends bound them; sample the midpoints as a check anyway
        mids = 0.5 * (pts[1:] + pts[:-1])
        worst = max(worst, np.linalg.norm(pts, axis=1).max(), np.linalg.norm(mids, axis=1).max())
    assert worst <= bound
    assert bound < 1.5 * worst


def test_linear_jacobian_columns_are_shorter_than_twice_the_reach() -> None:
    """The position rows of the error-rate bound use |J_v e_j| <= 2 R (z_j x (p - o_j))."""
    rng = np.random.default_rng(3)
    bound = 2.0 * reach_bound(1.0)
    worst = max(
        np.linalg.norm(geometric_jacobian(rng.uniform(-np.pi, np.pi, 6), 1.0)[:3], axis=0).max()
        for _ in range(5_000)
    )
    assert worst <= bound


def _wavy_trajectory() -> Trajectory:
    """A path with several waypoints and angle knots (overshoot between knots is possible)."""
    x0 = thesis_trajectory().sample(0.0)[0]
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 4.0, 7)
    xyz = x0[:3] + rng.uniform(-0.08, 0.08, (7, 3))
    return Trajectory(
        4.0, t.tolist(), xyz.tolist(),
        alpha=(t.tolist(), (x0[3] + rng.uniform(-0.3, 0.3, 7)).tolist()),
        beta=(t.tolist(), (x0[4] + rng.uniform(-0.3, 0.3, 7)).tolist()),
        gamma=([0.0, 4.0], [float(x0[5]), float(x0[5]) + 1.0]),
    )  # fmt: skip


@pytest.mark.parametrize("traj", [thesis_trajectory(), _wavy_trajectory(), SHORT])
def test_trajectory_extents_bound_dense_samples(traj: Trajectory) -> None:
    """Trajectory.extents (from the polynomial coefficients) is never below |X_d| or
    |Xd_dot| sampled every 20 us, before, during and after the trajectory."""
    x_bound, v_bound = traj.extents()
    t = np.linspace(-0.5, traj.duration + 0.5, 200_001)
    x, v, _ = traj.sample_many(t)
    assert np.all(np.abs(x).max(axis=0) <= x_bound)
    assert np.all(np.abs(v).max(axis=0) <= v_bound)
    # and tight: within 5 % of the sampled extremes (+ 1e-9 for zero columns)
    assert np.all(x_bound <= 1.05 * np.abs(x).max(axis=0) + 1e-9)
    assert np.all(v_bound <= 1.05 * np.abs(v).max(axis=0) + 1e-9)


@pytest.mark.parametrize("env_id", puma_gym.ENV_IDS)
def test_gymnasium_check_env_prints_no_warning(env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    box = env.observation_space
    assert np.all(np.isfinite(box.low)) and np.all(np.isfinite(box.high))
    assert np.all(box.low < box.high)


_ROLLOUTS = [
    pytest.param({"task": "thesis"}, "torque", id="thesis-torque"),
    pytest.param({"task": "position"}, "torque", id="position-torque"),
    pytest.param({"task": "vertical_free"}, "torque", id="vertical-torque"),
    pytest.param(
        {"action_mode": "self_motion", "task": "position", "action_repeat": 10,
         "trajectory": SHORT},
        "self_motion", id="position-self-motion",
    ),
    pytest.param(
        {"moving_obstacle": True, "task": "position", "action_mode": "self_motion",
         "action_repeat": 10, "trajectory": SHORT}, "self_motion", id="moving",
    ),
]  # fmt: skip


@pytest.mark.parametrize(("kwargs", "mode"), _ROLLOUTS)
def test_every_observation_of_random_rollouts_is_inside_the_space(
    kwargs: dict, mode: str
) -> None:
    """Random full-range actions end episodes by tracking loss, collision or the horizon
    (the self-motion cases on the 0.2 s path); every observation, the terminal one
    included, is inside the declared box."""
    env = gym.make("Puma560Avoid-v0", plant="analytic", **kwargs)
    box = env.observation_space
    rng = np.random.default_rng(11)
    endings = set()
    for ep in range(4):
        obs, _ = env.reset(seed=ep)
        assert box.contains(obs)
        for _ in range(400):
            obs, _, term, trunc, info = env.step(rng.uniform(-1.0, 1.0, 6).astype(np.float32))
            assert box.contains(obs), np.flatnonzero((obs < box.low) | (obs > box.high))
            if term or trunc:
                endings.add(info.get("termination") or "truncated")
                break
    assert endings  # the rollouts reached an episode end


def _near_singular_state(env: gym.Env) -> tuple[np.ndarray, np.ndarray]:
    """q with the tool's z axis 1e-7 rad from the base's (ZYZ beta = 1e-7: q4 = 0 and q5 =
    -(q2 + q3) make z6 vertical, found numerically) and 3 rad/s on every joint: alpha's
    error rate is then ~1e7 rad/s, beyond ANGLE_RATE_BOUND."""
    q = np.array(env.unwrapped._q0, dtype=np.float64)
    q[3] = 0.0
    q[4] = -(q[1] + q[2]) + 1e-7
    return q, np.full(6, 3.0)


def test_euler_rate_entries_saturate_at_their_bound_single_and_batched() -> None:
    """Near the ZYZ singularity the observed Euler-angle error rates are saturated at
    ANGLE_RATE_BOUND (scaled), in the single and the batched env alike; other entries are
    untouched and the observation stays in the box."""
    env = gym.make("Puma560Avoid-v0", plant="analytic", task="thesis", trajectory=SHORT)
    u = env.unwrapped
    env.reset(seed=0)
    q, qd = _near_singular_state(env)
    u._plant.reset(q, qd)
    obs = u._observation(u._measure(q, qd, 0.0, rate=True))
    s = ObservationLayout(5).slices()["task_error_rate"]
    bound = ANGLE_RATE_BOUND / 0.1
    # alpha's rate is the singular one (1 / sin(beta)); beta's stays a few rad/s
    assert abs(obs[s][3]) == bound
    assert np.all(np.abs(obs[s][[0, 1, 2, 4]]) < bound / 1e4)
    assert env.observation_space.contains(obs)

    benv = BatchedPuma560AvoidEnv(1, task="thesis", trajectory=SHORT)
    benv.reset(seed=0)
    bobs = benv.set_state(q[None], qd[None])
    assert abs(bobs[0][s][3]) == bound
    np.testing.assert_allclose(bobs[0], obs, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("env_id", puma_gym.ENV_IDS)
def test_float32_observations_on_request(env_id: str) -> None:
    """observation_dtype="float32": the space and every observation are float32 (the
    float64 values rounded), check_env stays silent, and make_vec (the compiled batch)
    gives the same float32 observations as gym.make."""
    env = gym.make(env_id, observation_dtype="float32", trajectory=SHORT)
    assert env.observation_space.dtype == np.float32
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
    assert [str(w.message) for w in caught] == []
    ref = gym.make(env_id, trajectory=SHORT)
    venv = gym.make_vec(env_id, num_envs=1, observation_dtype="float32", trajectory=SHORT)
    obs, _ = env.reset(seed=1)
    obs64, _ = ref.reset(seed=1)
    vobs, _ = venv.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(5):
        assert obs.dtype == np.float32 and env.observation_space.contains(obs)
        assert np.array_equal(obs, obs64.astype(np.float32)) and np.array_equal(vobs[0], obs)
        a = rng.uniform(-0.2, 0.2, 6).astype(np.float32)
        obs, *_ = env.step(a)
        obs64, *_ = ref.step(a)
        vobs, *_ = venv.step(a[None])


def test_observation_dtype_is_checked() -> None:
    with pytest.raises(ValueError, match="observation_dtype"):
        gym.make("Puma560Avoid-v0", observation_dtype="float16")


def test_a_path_at_the_speed_limit_stays_inside_the_velocity_bound() -> None:
    """A periodic path whose peak speed is MAX_OBSTACLE_SPEED exactly: its velocity can be
    0.30000000000000004 m/s by rounding, still inside the box (found by review)."""
    from puma_gym.task.obstacle import MAX_OBSTACLE_SPEED, MovingObstacle

    env = gym.make("Puma560Avoid-v0", moving_obstacle=True, trajectory=SHORT)
    amp = 0.06344381865479004  # (the review's case: its velocity at t = 0 rounds up)
    path = MovingObstacle("periodic", (0.3, 0.25, 0.3), 0.08, amplitude=(amp, 0.0, 0.0),
                          period=2.0 * np.pi * amp / MAX_OBSTACLE_SPEED)  # fmt: skip
    assert path.max_speed == MAX_OBSTACLE_SPEED
    obs, info = env.reset(seed=0, options={"obstacle_path": path.to_dict()})
    assert info["obstacle_velocity"][0] > MAX_OBSTACLE_SPEED  # the case this test is for
    assert env.observation_space.contains(obs)
    for _ in range(50):
        obs, *_ = env.step(np.zeros(6, dtype=np.float32))
        assert env.observation_space.contains(obs)
