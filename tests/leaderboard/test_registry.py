"""The agent registry and the validation of user models."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from leaderboard import registry
from leaderboard.cells import AVOIDANCE_METHODS, CONTROLLERS
from leaderboard.registry import AgentError


def _fake_sb3_zip(path: Path, obs: int, act: int = 6) -> Path:
    """A zip with the metadata layout of an SB3 save (no weights)."""
    data = {
        "policy_class": {"__module__": "stable_baselines3.sac.policies"},
        "observation_space": {"_shape": f"[{obs}]", "dtype": "float64"},
        "action_space": {"_shape": f"[{act}]", "dtype": "float32"},
    }
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", json.dumps(data))
    return path


def test_builtin_agents() -> None:
    names = [a.name for a in registry.builtin_agents()]
    expected = [f"{c}/{a}" for c in CONTROLLERS for a in AVOIDANCE_METHODS]
    assert names[:28] == expected
    assert "trivial/zero_self_motion" in names and "trivial/random_self_motion" in names
    zero = next(a for a in registry.builtin_agents() if a.name == "trivial/zero_self_motion")
    assert zero.controller == registry.BEST_BASE_CONTROLLER and zero.action_mode == "self_motion"
    assert not zero.stochastic
    rand = next(a for a in registry.builtin_agents() if a.name == "trivial/random_self_motion")
    assert rand.stochastic


def test_resolve_names_patterns_and_errors() -> None:
    assert [a.name for a in registry.resolve_agents(["smc_mdi1/*"])] == [
        f"smc_mdi1/{a}" for a in AVOIDANCE_METHODS
    ]
    got = registry.resolve_agents(["casif2/none,computed_torque/none", "casif2/none"])
    assert [a.name for a in got] == ["casif2/none", "computed_torque/none"]
    with pytest.raises(
        AgentError, match="unknown agent 'smc_mdi1/nonee'.*did you mean smc_mdi1/none"
    ):
        registry.resolve_agents(["smc_mdi1/nonee"])
    with pytest.raises(AgentError, match="matches no agent"):
        registry.resolve_agents(["pid/*"])


def test_bad_model_files_are_named(tmp_path: Path) -> None:
    missing = tmp_path / "nope" / "model.zip"
    with pytest.raises(AgentError, match=f"{missing}.*not found"):
        registry.resolve_agents([str(missing)])
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"this is not a zip file")
    spec = registry.resolve_agents([str(corrupt)])[0]
    with pytest.raises(AgentError, match="corrupt.zip.*corrupt"):
        registry.validate_agent(spec)
    wrong = _fake_sb3_zip(tmp_path / "wrong_obs.zip", obs=17)
    with pytest.raises(
        AgentError, match=r"wrong_obs.zip was trained for observation shape \(17,\)"
    ):
        registry.validate_agent(registry.resolve_agents([str(wrong)])[0])
    # a configured task whose observation size differs
    folder = tmp_path / "pos"
    folder.mkdir()
    _fake_sb3_zip(folder / "model.zip", obs=registry.expected_observation_size("thesis"))
    (folder / "config.json").write_text(json.dumps({"env_kwargs": {"task": "position"}}))
    with pytest.raises(AgentError, match="'position' task's observation"):
        registry.validate_agent(registry.resolve_agents([str(folder)])[0])
    act = _fake_sb3_zip(
        tmp_path / "act.zip", obs=registry.expected_observation_size("thesis"), act=3
    )
    with pytest.raises(AgentError, match="action shape"):
        registry.validate_agent(registry.resolve_agents([str(act)])[0])


def test_metadata_check_infers_task_and_algo(tmp_path: Path) -> None:
    n_pos = registry.expected_observation_size("position")
    model = str(_fake_sb3_zip(tmp_path / "p.zip", obs=n_pos))
    spec = registry.resolve_agents([model], agent_env="Puma560AvoidRedundant-v0")[0]
    assert spec.kind == "sb3" and spec.action_mode == "self_motion"  # from the env, not the size
    checked = registry.validate_agent(spec, full_load=False)
    assert checked.task == "position" and checked.algo == "SAC"


def test_shipped_checkpoints_are_discovered_lazily(tmp_path: Path) -> None:
    folder = tmp_path / "sac_residual"
    folder.mkdir()
    (folder / "model.zip").write_bytes(b"not loaded at discovery")
    (folder / "config.json").write_text(
        json.dumps(
            {
                "algo": "SAC",
                "env_id": "Puma560AvoidSelfMotion-v0",
                "env_kwargs": {
                    "base_controller": "smc_mdi2",
                    "avoidance": "repulsive_velocity",
                    "task": "vertical_free",
                    "self_motion_scale": 0.4,
                    "payload": 1.0,
                },
                "stochastic": True,
            }
        )
    )
    (tmp_path / "empty").mkdir()
    agents = registry.shipped_agents(tmp_path)
    assert [a.name for a in agents] == ["learned/sac_residual"]
    a = agents[0]
    assert (a.controller, a.avoidance, a.task, a.algo) == (
        "smc_mdi2",
        "repulsive_velocity",
        "vertical_free",
        "SAC",
    )
    assert a.stochastic and a.env_kwargs == {"self_motion_scale": 0.4}  # scenario keys dropped
    assert registry.shipped_agents(tmp_path / "absent") == []


def test_trivial_policies() -> None:
    spec = next(a for a in registry.builtin_agents() if a.name == "trivial/random_self_motion")
    p1, p2 = registry.load_policy(spec, seed=5), registry.load_policy(spec, seed=5)
    a1, _ = p1.predict(np.zeros(39))
    a2, _ = p2.predict(np.zeros(39))
    assert a1.shape == (6,) and np.array_equal(a1, a2) and np.all(np.abs(a1) <= 1)
    zero = next(a for a in registry.builtin_agents() if a.name == "trivial/zero_self_motion")
    assert not registry.load_policy(zero).predict(np.zeros(39))[0].any()


class _Policy:
    action_mode = "torque"

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.zeros(6), state


class _NoMode:
    def predict(self, obs):
        return np.zeros(6), None


def test_policy_object_agents() -> None:
    spec = registry.resolve_agents([f"{__name__}:_Policy"])[0]
    assert spec.kind == "object" and spec.action_mode == "torque"
    registry.validate_agent(spec)
    assert isinstance(registry.load_policy(spec), _Policy)
    with pytest.raises(AgentError, match="action_mode"):
        registry.resolve_agents([f"{__name__}:_NoMode"])
    with pytest.raises(AgentError, match="cannot import module"):
        registry.resolve_agents(["no_such_module_xyz:Policy"])


def test_real_sb3_model_round_trip(tmp_path: Path) -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    from gymnasium import spaces

    n = registry.expected_observation_size("thesis")

    class Env(gym.Env):
        observation_space = spaces.Box(-np.inf, np.inf, (n,), np.float64)
        action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)

        def reset(self, seed=None, options=None):
            return np.zeros(n), {}

        def step(self, action):
            return np.zeros(n), 0.0, False, False, {}

    model = sb3.PPO("MlpPolicy", Env(), n_steps=16, batch_size=16, policy_kwargs={"net_arch": [8]})
    path = tmp_path / "tiny.zip"
    model.save(path)
    agents = registry.resolve_agents([str(path)], agent_env="Puma560AvoidSelfMotion-v0")
    spec = registry.validate_agent(agents[0])
    assert spec.algo == "PPO" and spec.task == "thesis"
    action, _ = registry.load_policy(spec).predict(np.zeros(n), deterministic=True)
    assert np.shape(action) == (6,)
    # truncated file: readable zip directory gone -> a clear error
    broken = tmp_path / "broken.zip"
    broken.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(AgentError, match="broken.zip"):
        registry.validate_agent(registry.resolve_agents([str(broken)])[0])


def test_planned_reference_replays_proofs_and_is_zero_elsewhere() -> None:
    """``reference/planned_self_motion``: on a blocking scenario with a proof its actions are
    the planner's replay (:class:`leaderboard.planned.PlannedSelfMotionPolicy`, an
    independent object), elsewhere the zero self-motion action."""
    import gymnasium as gym

    from leaderboard.planned import PlannedSelfMotionPolicy
    from leaderboard.tiers import load_tier_set

    spec = next(a for a in registry.builtin_agents() if a.name == registry.PLANNED_REFERENCE)
    assert spec.task == "position" and spec.action_mode == "self_motion"
    ts = load_tier_set()
    blocking = next(s for s in ts.tier("blocking") if s.task == "position")
    near = next(s for s in ts.tier("near") if s.task == "position")
    for scen, replays in ((blocking, True), (near, False)):
        env = gym.make(spec.env_id, **dict(scen.env_kwargs(spec.controller), plant="analytic"))
        obs, _ = env.reset(seed=0)
        policy = registry.load_policy(spec, seed=0)
        policy.reset(seed=0)
        ref = PlannedSelfMotionPolicy()
        start = np.ones(1, dtype=bool)
        for _ in range(5):
            a, _ = policy.predict(obs, episode_start=start)
            if replays:
                b, _ = ref.predict(obs, episode_start=start)
                assert np.array_equal(a, b)
            else:
                assert not np.any(a)
            start = np.zeros(1, dtype=bool)
            obs, *_ = env.step(a)
        assert policy.replaying is replays
        env.close()
