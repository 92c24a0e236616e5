"""agents.train's reading of the rl_zoo3-format hyperparameter files (no training)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import pytest
import yaml

from agents.residual import TASK_PRESETS, TRAIN_RANDOMISATION, agent_env_kwargs
from agents.train import HYPERPARAMS_DIR, ConfigError, load_hyperparams
from agents.train_scenarios import DEFAULT_POOL, load_pool, pool_has_moving, pool_sha256
from puma_gym import SELF_MOTION_CLEARANCE_MARGIN, SELF_MOTION_INTERFACE


def _write(tmp_path: Path, doc: dict) -> Path:
    p = tmp_path / "hp.yml"
    p.write_text(yaml.safe_dump(doc))
    return p


def _shipped(algo: str = "sac") -> dict:
    return yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())


@pytest.mark.parametrize("algo", ["sac", "ppo"])
@pytest.mark.parametrize("task", sorted(TASK_PRESETS))
def test_shipped_files_are_keyed_by_env_id(algo: str, task: str) -> None:
    doc = _shipped(algo)
    entry = doc[TASK_PRESETS[task].env_id]
    hp = load_hyperparams(algo, task)
    # the reward is the rl_zoo3 env_wrapper's config; the randomisation is agents.train's own
    assert hp["reward"] == entry["env_wrapper"][0]["agents.residual.ResidualReward"]["config"]
    # the training distribution is agents.train's own (a scenario pool or the randomisation)
    assert not set(TRAIN_RANDOMISATION) & set(entry["env_kwargs"])
    assert not set(TRAIN_RANDOMISATION) & set(hp["env_kwargs"])
    # the file's interface kwargs are the registered self-motion ids' defaults (rl_zoo3
    # reads the file, agents.train the registration: both give the same env)
    # the position task's agents also observe a moving obstacle (its pool has moving
    # entries; the flag is recorded in config.json, so the leaderboard evaluates with it)
    moving = {"moving_obstacle": True} if task == "redundant" else {}
    assert agent_env_kwargs(task, **hp["env_kwargs"]) == {**agent_env_kwargs(task), **moving}
    interface = {k: v for k, v in entry["env_kwargs"].items() if k != "moving_obstacle"}
    assert interface == {
        k: v for k, v in SELF_MOTION_INTERFACE.items() if k in entry["env_kwargs"]
    }
    assert entry["env_kwargs"].get("moving_obstacle", False) == bool(moving)
    assert gym.spec(TASK_PRESETS[task].env_id).kwargs["action_repeat"] == 40
    # the env's default reward and the training reward penalise the same clearances
    assert hp["reward"]["clearance_margin"] == SELF_MOTION_CLEARANCE_MARGIN
    assert "env_wrapper" not in hp
    if task == "redundant":  # the tiers' training pool; model selection: the last weights
        assert hp["eval_scenarios"] == 0
        pool = hp["scenario_pool"]
        assert pool["sha256"] == pool_sha256(DEFAULT_POOL)
        assert (HYPERPARAMS_DIR.parent / pool["file"]).resolve() == DEFAULT_POOL.resolve()
        assert pool_has_moving(load_pool(DEFAULT_POOL))
    else:
        assert hp["eval_freq"] > 0 and hp["eval_scenarios"] > 0


def test_a_preset_keyed_file_names_the_env_id(tmp_path: Path) -> None:
    path = _write(tmp_path, {"redundant": {"n_timesteps": 10}})
    with pytest.raises(ConfigError, match="Puma560AvoidRedundant-v0"):
        load_hyperparams("sac", "redundant", path)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"env_wrapper": ["gymnasium.wrappers.ClipAction"]}, "env_wrapper must be"),
        ({"env_wrapper": [{"agents.residual.ResidualReward": {"cfg": {}}}]}, "only 'config'"),
        ({"reward": {"w_clearance": 1.0}}, "goes in env_wrapper"),
        ({"env_kwargs": {"payload_range": [100.0, 200.0]}}, "TRAIN_RANDOMISATION"),
    ],
)
def test_bad_entries_are_refused(tmp_path: Path, change: dict, match: str) -> None:
    doc = _shipped()
    doc["Puma560AvoidRedundant-v0"].update(change)
    with pytest.raises(ConfigError, match=match):
        load_hyperparams("sac", "redundant", _write(tmp_path, doc))


def test_unknown_agents_train_setting_is_refused(tmp_path: Path) -> None:
    doc = _shipped()
    doc["agents.train"]["Puma560AvoidRedundant-v0"] = {"eval_every": 5}
    with pytest.raises(ConfigError, match="eval_every"):
        load_hyperparams("sac", "redundant", _write(tmp_path, doc))


def test_oversized_file_is_refused_before_reading(tmp_path: Path) -> None:
    p = tmp_path / "big.yml"
    p.write_text("#" * (2 << 20))
    with pytest.raises(ConfigError, match="at most 1 MiB"):
        load_hyperparams("sac", "redundant", p)
