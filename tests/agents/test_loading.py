"""Safe loading of residual-agent checkpoints, and every shipped checkpoint runs an episode."""

from __future__ import annotations

import base64
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from agents import CHECKPOINT_DIR  # noqa: E402
from agents.loading import CheckpointError, load_agent  # noqa: E402

SHIPPED = sorted(p for p in CHECKPOINT_DIR.glob("*/") if (p / "model.zip").is_file())
OBS = 33
"""The position task's observation size with moving_obstacle=True (the obstacle velocity
after its centre): the redundant preset's interface (agents/hyperparams)."""


class _Boom:
    """Unpickling this writes a marker file: proof that the loader executed pickled code."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):  # noqa: ANN204
        return (Path.write_text, (Path(self.marker), "executed"))


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real (untrained) SAC checkpoint written by agents.train, 1 episode-free step budget."""
    from agents.train import train

    out = tmp_path_factory.mktemp("ckpt") / "sac_tiny"
    train(
        "sac",
        "redundant",
        8,
        seed=0,
        out=out,
        progress=False,
        eval_scenarios=0,
        overrides={
            "policy_kwargs": {"net_arch": [16, 16], "log_std_init": -3.0},
            "buffer_size": 100,
        },
    )
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _rewrite_zip(path: Path, member: str, payload: bytes) -> None:
    tmp = path.with_suffix(".tmp")
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(tmp, "w") as zout:
        for item in zin.infolist():
            zout.writestr(item, payload if item.filename == member else zin.read(item.filename))
    tmp.replace(path)


def test_train_writes_model_config_and_commit(tiny_checkpoint: Path) -> None:
    cfg = json.loads((tiny_checkpoint / "config.json").read_text())
    assert (tiny_checkpoint / "model.zip").is_file()
    assert cfg["algo"] == "SAC" and cfg["env_id"] == "Puma560AvoidRedundant-v0"
    assert cfg["env_kwargs"]["task"] == "position"
    assert cfg["zero_init_checked"] is True
    assert "git_commit" in cfg and cfg["command"][:3] == ["python", "-m", "agents.train"]
    assert cfg["env_kwargs"]["moving_obstacle"] is True
    assert cfg["observation_shape"] == [OBS] and cfg["action_shape"] == [6]


def test_load_predicts_in_bounds(tiny_checkpoint: Path) -> None:
    agent = load_agent(tiny_checkpoint, task="position")
    a, state = agent.predict(np.zeros(OBS))
    assert a.shape == (6,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
    assert state is None
    assert agent.action_mode == "self_motion" and agent.task == "position"


def test_wrong_observation_space_is_a_clear_error(tiny_checkpoint: Path) -> None:
    import gymnasium as gym

    with pytest.raises(CheckpointError, match=r"observation shape \(33,\).*\(39,\)"):
        load_agent(tiny_checkpoint, task="thesis")
    agent = load_agent(tiny_checkpoint)
    env = gym.make("Puma560AvoidSelfMotion-v0", plant="analytic")
    with pytest.raises(CheckpointError, match="observation shape"):
        agent.check_env(env)
    with pytest.raises(ValueError, match=r"trained for observations of shape \(33,\)"):
        agent.predict(np.zeros(30))


def test_the_expected_observation_follows_the_moving_obstacle_flag(
    tiny_checkpoint: Path, tmp_path: Path
) -> None:
    """task=... expects the velocity block only for an interface with moving_obstacle=True:
    the same model under a config without the flag is refused, naming both shapes."""
    assert load_agent(tiny_checkpoint, task="position").observation_shape == (OBS,)
    ck = _copy(tiny_checkpoint, tmp_path / "static")
    cfg = json.loads((ck / "config.json").read_text())
    del cfg["env_kwargs"]["moving_obstacle"]
    (ck / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match=r"observation shape \(33,\).*\(30,\)"):
        load_agent(ck, task="position")


def test_wrong_action_space_is_a_clear_error(tiny_checkpoint: Path) -> None:
    import gymnasium as gym
    from gymnasium import spaces

    class Other(gym.Env):
        observation_space = spaces.Box(-np.inf, np.inf, (OBS,), np.float64)
        action_space = spaces.Box(-1, 1, (7,), np.float32)

    with pytest.raises(CheckpointError, match=r"action shape \(6,\).*\(7,\)"):
        load_agent(tiny_checkpoint, env=Other())


def test_config_disagreeing_with_model_is_refused(tiny_checkpoint: Path, tmp_path: Path) -> None:
    ck = _copy(tiny_checkpoint, tmp_path / "c")
    cfg = json.loads((ck / "config.json").read_text())
    cfg["observation_shape"] = [36]
    (ck / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="disagrees"):
        load_agent(ck)
    cfg["observation_shape"] = [OBS]
    cfg["algo"] = "DQN"
    (ck / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="algo"):
        load_agent(ck)
    cfg["algo"] = "SAC"
    cfg["policy_kwargs"]["net_arch"] = [32, 32]
    (ck / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match="do not fit"):
        load_agent(ck)


def test_missing_or_corrupt_files(tiny_checkpoint: Path, tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="not found"):
        load_agent(tmp_path / "nothing")
    ck = _copy(tiny_checkpoint, tmp_path / "c")
    (ck / "config.json").unlink()
    with pytest.raises(CheckpointError, match="config"):
        load_agent(ck)
    ck2 = _copy(tiny_checkpoint, tmp_path / "c2")
    (ck2 / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(CheckpointError, match="not a zip"):
        load_agent(ck2)


def test_serialized_entries_are_never_unpickled(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """A hostile pickle in the zip's data (where SB3.load would unpickle it) stays inert."""
    ck = _copy(tiny_checkpoint, tmp_path / "c")
    marker = tmp_path / "pwned_data"
    with zipfile.ZipFile(ck / "model.zip") as zf:
        data = json.loads(zf.read("data"))
    evil = base64.b64encode(pickle.dumps(_Boom(str(marker)))).decode()
    for value in data.values():
        if isinstance(value, dict) and ":serialized:" in value:
            value[":serialized:"] = evil
    _rewrite_zip(ck / "model.zip", "data", json.dumps(data).encode())
    agent = load_agent(ck)
    agent.predict(np.zeros(OBS))
    assert not marker.exists()


def test_pickled_weights_are_refused(tiny_checkpoint: Path, tmp_path: Path) -> None:
    """policy.pth holding a pickled object (not tensors): torch's weights_only load refuses."""
    import io

    import torch

    ck = _copy(tiny_checkpoint, tmp_path / "c")
    marker = tmp_path / "pwned_weights"
    buf = io.BytesIO()
    torch.save({"actor.log_std": _Boom(str(marker))}, buf)
    _rewrite_zip(ck / "model.zip", "policy.pth", buf.getvalue())
    with pytest.raises(CheckpointError, match="not a plain tensor state dict"):
        load_agent(ck)
    assert not marker.exists()


def test_leaderboard_registry_lists_checkpoint_format(
    tiny_checkpoint: Path, tmp_path: Path
) -> None:
    """The checkpoint layout is what leaderboard.registry discovers (metadata only), with the
    agent's interface (moving_obstacle=True included) in its env kwargs."""
    from leaderboard.registry import shipped_agents

    root = tmp_path / "checkpoints"
    _copy(tiny_checkpoint, root / "tiny")
    (spec,) = shipped_agents(root)
    assert spec.name == "learned/tiny" and spec.kind == "sb3"
    assert spec.task == "position" and spec.action_mode == "self_motion"
    assert spec.env_id == "Puma560AvoidRedundant-v0"
    assert "obstacle_offset_range" not in spec.env_kwargs and "payload_range" not in spec.env_kwargs
    assert spec.env_kwargs["moving_obstacle"] is True  # the leaderboard gets the interface
    assert load_agent(Path(str(spec.path)).parent, task="position").observation_shape == (OBS,)


def test_leaderboard_registry_validates_a_moving_obstacle_checkpoint(
    tiny_checkpoint: Path, tmp_path: Path
) -> None:
    from leaderboard.registry import shipped_agents, validate_agent

    root = tmp_path / "checkpoints"
    _copy(tiny_checkpoint, root / "tiny")
    (spec,) = shipped_agents(root)
    done = validate_agent(spec, full_load=False)
    assert done.algo == "SAC"


def test_importing_agents_does_not_import_torch() -> None:
    import subprocess
    import sys

    code = (
        "import sys, agents, agents.residual; assert 'torch' not in sys.modules, 'torch imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("folder", SHIPPED, ids=[p.name for p in SHIPPED])
def test_shipped_checkpoint_runs_one_episode(folder: Path) -> None:
    import gymnasium as gym

    import puma_gym  # noqa: F401
    from agents.evaluate import episode_row

    agent = load_agent(folder)
    kw = dict(agent.env_kwargs)
    env = gym.make(agent.env_id, plant="mujoco", **kw)
    agent.check_env(env)
    row = episode_row(env, agent, seed=0)
    env.close()
    assert row["env_steps"] > 0
    assert row["diverged"] == 0.0
    assert np.isfinite(row["min_clearance_m"]) and np.isfinite(row["max_pos_err_mm"])
    size = (folder / "model.zip").stat().st_size
    assert size < 5e6, f"{folder.name}/model.zip is {size / 1e6:.1f} MB"
    cfg = json.loads((folder / "config.json").read_text())
    assert cfg["command"][:3] == ["python", "-m", "agents.train"]


@pytest.mark.parametrize(
    ("algo", "policy_kwargs"),
    [
        ("SAC", {"net_arch": [16, 8]}),
        ("SAC", {"net_arch": {"pi": [12], "qf": [20, 4]}, "n_critics": 3}),
        ("SAC", {"net_arch": []}),
        ("PPO", {"net_arch": [16, 8]}),
        ("PPO", {"net_arch": {"pi": [12], "vf": [20, 4]}}),
        ("PPO", {"net_arch": [16], "use_sde": True}),
    ],
)
def test_parameter_count_matches_the_built_network(algo: str, policy_kwargs: dict) -> None:
    """The count the loader bounds before building a network is the built network's own
    (SB3 builds it; its parameters() counted, SAC's target critics included)."""
    import importlib

    from gymnasium import spaces

    from agents.loading import POLICY_CLASSES, policy_parameter_count

    n_obs, n_act = 30, 6
    module, cls = POLICY_CLASSES[algo]
    policy = getattr(importlib.import_module(module), cls)(
        spaces.Box(-np.inf, np.inf, (n_obs,), np.float64),
        spaces.Box(-1.0, 1.0, (n_act,), np.float32),
        lambda _: 0.0,
        **policy_kwargs,
    )
    built = sum(p.numel() for p in policy.state_dict().values())
    assert policy_parameter_count(algo, policy_kwargs, n_obs, n_act) == built


def test_a_network_above_the_cap_is_refused_before_it_is_built(
    tiny_checkpoint: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """net_arch [40000, 40000] would be 1.6e9 parameters (6 GB): refused, never built."""
    import stable_baselines3.sac.policies as sac_policies

    ck = _copy(tiny_checkpoint, tmp_path / "c")
    cfg = json.loads((ck / "config.json").read_text())
    cfg["policy_kwargs"]["net_arch"] = [40000, 40000]
    (ck / "config.json").write_text(json.dumps(cfg))

    def never(*a: object, **k: object) -> None:
        raise AssertionError("the policy was built")

    monkeypatch.setattr(sac_policies.SACPolicy, "__init__", never)
    with pytest.raises(CheckpointError, match="MAX_POLICY_PARAMETERS"):
        load_agent(ck)


def test_a_config_given_in_memory_is_checked_like_a_file(tiny_checkpoint: Path) -> None:
    cfg = json.loads((tiny_checkpoint / "config.json").read_text())
    agent = load_agent(tiny_checkpoint / "model.zip", config=cfg, task="position")
    assert agent.observation_shape == (OBS,)
    with pytest.raises(CheckpointError, match="stochastic must be a JSON boolean"):
        load_agent(tiny_checkpoint / "model.zip", config={**cfg, "stochastic": "false"})
