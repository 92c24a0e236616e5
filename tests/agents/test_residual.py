"""Residual policy helpers: zero initialisation, the training reward, the null-space channel."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from agents.residual import (  # noqa: E402
    ResidualReward,
    RewardConfig,
    agent_env_kwargs,
    make_env,
    residual_is_zero,
    zero_init_residual,
)


@pytest.fixture(scope="module")
def env():
    e = make_env("redundant", "analytic", randomise=True)
    yield e
    e.close()


@pytest.mark.parametrize("algo", ["sac", "ppo"])
@pytest.mark.parametrize("use_sde", [False, True])
def test_zero_init_gives_exactly_zero_action(env, algo: str, use_sde: bool) -> None:
    import torch

    torch.set_num_threads(1)
    from stable_baselines3 import PPO, SAC

    cls = {"sac": SAC, "ppo": PPO}[algo]
    extra = {"buffer_size": 10} if algo == "sac" else {"n_steps": 8, "batch_size": 8}
    model = cls(
        "MlpPolicy",
        env,
        policy_kwargs={"net_arch": [16, 16]},
        use_sde=use_sde,
        seed=0,
        device="cpu",
        **extra,
    )
    obs = np.stack([env.reset(seed=k)[0] for k in range(3)])
    assert not residual_is_zero(model, obs)
    zero_init_residual(model)
    assert residual_is_zero(model, obs)


def test_zero_action_is_the_base_controller() -> None:
    """The zero-initialised agent's env and the base controller's env step identically."""
    a = make_env("redundant", "analytic", randomise=False, training_reward=False)
    b = make_env("redundant", "analytic", randomise=False, training_reward=False)
    oa, _ = a.reset(seed=3)
    ob, _ = b.reset(seed=3)
    for _ in range(5):
        oa, *_ = a.step(np.zeros(6, dtype=np.float32))
        ob, *_ = b.step(np.zeros(6))
    np.testing.assert_array_equal(oa, ob)


def test_training_reward_is_the_sum_of_its_terms(env) -> None:
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.full(6, 0.2, dtype=np.float32))
    terms = info["train_reward_terms"]
    assert set(terms) == {"clearance", "tracking", "tracking_bound", "torque", "joint_range",
                          "action", "termination"}
    assert r == pytest.approx(sum(terms.values()))
    assert all(v <= 0.0 for v in terms.values())


def test_reward_terms_values() -> None:
    cfg = RewardConfig()
    wrapper = ResidualReward.__new__(ResidualReward)
    wrapper.config = cfg
    wrapper._a_prev = np.zeros(6)
    info = {
        "clearance": 0.3,
        "inner_min_clearance": 0.125,
        "inner_max_abs_task_error": np.array([3e-6, 4e-6, 0.0]),
        "inner_max_abs_tau": np.zeros(6),
        "task_error": np.zeros(3),
        "tau": np.zeros(6),
        "q": np.zeros(6),
    }
    t = wrapper.terms(np.zeros(6), info)
    assert t["clearance"] == pytest.approx(-0.25)  # (1 - 0.125 / 0.25)^2
    assert t["tracking"] == pytest.approx(-0.1 * np.log1p(0.5))  # |e| = 5 um, ref 10 um
    assert t["torque"] == 0.0 and t["action"] == 0.0 and t["joint_range"] == 0.0
    info["q"] = np.array([0.0, 0.0, 0.0, 0.0, np.radians(100.0) + 0.05, 0.0])
    assert wrapper.terms(np.zeros(6), info)["joint_range"] == pytest.approx(-0.5)
    from puma_gym.robot.params import TORQUE_LIMITS

    info["inner_max_abs_tau"] = np.asarray(TORQUE_LIMITS, dtype=float).copy()
    assert wrapper.terms(np.zeros(6), info)["torque"] == pytest.approx(-6.0)


@pytest.mark.parametrize(("e_pos", "want"), [(4.9e-3, 0.0), (5e-3, 0.0), (7.5e-3, -5.0),
                                             (1e-2, -10.0), (0.3, -10.0)])
def test_tracking_bound_term(e_pos: float, want: float) -> None:
    """0 within the 5 mm success bound, linear to the full weight at twice it, capped."""
    wrapper = ResidualReward.__new__(ResidualReward)
    wrapper.config = RewardConfig(w_tracking_bound=10.0)
    wrapper._a_prev = np.zeros(6)
    info = {"clearance": 0.3, "inner_max_abs_task_error": np.array([0.6 * e_pos, 0.8 * e_pos, 0.0]),
            "inner_max_abs_tau": np.zeros(6), "q": np.zeros(6), "task_error": np.zeros(3),
            "tau": np.zeros(6)}
    assert wrapper.terms(np.zeros(6), info)["tracking_bound"] == pytest.approx(want, abs=1e-12)
    assert RewardConfig().w_tracking_bound == 0.0  # off unless asked (the shipped agents)
    with pytest.raises(ValueError, match="tracking_bound must be > 0"):
        RewardConfig(tracking_bound=0.0)


def test_reward_config_rejects_bad_values() -> None:
    with pytest.raises(ValueError, match="unknown keys"):
        RewardConfig.from_dict({"w_clear": 1.0})
    with pytest.raises(ValueError, match=">= 0"):
        RewardConfig(w_tracking=-1.0)
    with pytest.raises(ValueError, match="torque_threshold"):
        RewardConfig(torque_threshold=1.5)


def test_agent_env_kwargs_are_interface_only() -> None:
    kw = agent_env_kwargs("redundant")
    assert kw["task"] == "position" and kw["action_mode"] == "self_motion"
    assert not {"payload_range", "obstacle_offset_range", "plant"} & set(kw)
    with pytest.raises(ValueError, match="task must be one of"):
        agent_env_kwargs("nope")


def test_self_motion_moves_links_not_the_task() -> None:
    """A smooth self-motion input moves link 3 by centimetres while the tool point stays
    within 0.01 mm of the base controller's tracking (the null-space channel)."""
    from puma_gym.robot.kinematics import joint_origins

    e = make_env("redundant", "analytic", randomise=False, training_reward=False)
    obs, info = e.reset(seed=0)
    q_start = info["q"]
    base = make_env("redundant", "analytic", randomise=False, training_reward=False)
    base.reset(seed=0)
    worst = 0.0
    for k in range(200):  # 2 s, a half sine of the null-space input
        a = np.sin(np.pi * k / 200.0) * np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
        obs, _, _, _, info = e.step(a.astype(np.float32))
        _, _, _, _, info_b = base.step(np.zeros(6, dtype=np.float32))
        err = np.linalg.norm(info["inner_max_abs_task_error"][:3])
        err_b = np.linalg.norm(info_b["inner_max_abs_task_error"][:3])
        worst = max(worst, err - err_b)
    moved = np.linalg.norm(joint_origins(info["q"])[3] - joint_origins(info_b["q"])[3])
    assert moved > 0.01, f"O3 moved only {moved * 100:.2f} cm"
    assert worst < 1e-5, f"self-motion added {worst * 1e3:.4f} mm of tracking error"
    assert not np.allclose(info["q"], q_start)


def test_normalize_setting_is_reward_only() -> None:
    """agents.train's ``normalize`` (rl-baselines3-zoo's key): reward normalisation only;
    observation normalisation, other shapes and the single env are refused, naming it."""
    from agents.train import ConfigError, _normalize_setting

    want = {"norm_obs": False, "norm_reward": True}
    assert _normalize_setting(None, 32) is None and _normalize_setting(False, 32) is None
    assert _normalize_setting(dict(want), 32) == want
    for bad in (True, {"norm_obs": True, "norm_reward": True}, {"norm_reward": True}, "yes",
                {"norm_obs": False, "norm_reward": True, "clip_obs": 5}):
        with pytest.raises(ConfigError, match="normalize"):
            _normalize_setting(bad, 32)
    with pytest.raises(ConfigError, match="normalize needs the batched env"):
        _normalize_setting(dict(want), 1)
