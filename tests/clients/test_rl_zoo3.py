"""rl-baselines3-zoo with the shipped hyperparameter files as they are (the ``clients`` extra).

The files (``agents/hyperparams/{sac,ppo}.yml``) are keyed by env id in rl_zoo3's format;
rl_zoo3 builds the env as ``gym.make(env_id, **env_kwargs)`` wrapped in the entry's
``env_wrapper``. The first test checks that this env is the one ``agents.train`` trains on
without its training distribution (same interface, observations, rewards and info for the
same actions; the distribution, a scenario pool or a randomisation, is ``agents.train``'s
own and not in the file's ``env_kwargs``); the second runs the real
``python -m rl_zoo3.train`` for a few hundred steps (budget and rollout size overridden on
its command line, the rest from the file).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml

pytest.importorskip(
    "rl_zoo3", reason="rl_zoo3 is in the clients extra: pip install -e '.[clients]'"
)

from agents.residual import TASK_PRESETS, make_env  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
HP = REPO / "agents" / "hyperparams"


@pytest.mark.parametrize("algo", ["sac", "ppo"])
@pytest.mark.parametrize("task", sorted(TASK_PRESETS))
def test_zoo_env_is_the_agents_training_env(algo: str, task: str) -> None:
    from rl_zoo3.utils import get_wrapper_class

    import puma_gym  # noqa: F401 - registers the ids (rl_zoo3: --gym-packages puma_gym)

    env_id = TASK_PRESETS[task].env_id
    entry = yaml.safe_load((HP / f"{algo}.yml").read_text())[env_id]
    wrapper = get_wrapper_class(dict(entry))
    zoo_env = wrapper(gym.make(env_id, **entry["env_kwargs"]))
    from agents.train import load_hyperparams

    hp = load_hyperparams(algo, task)
    ours = make_env(task, "mujoco", randomise=False, reward=hp["reward"],
                    env_overrides=hp["env_kwargs"])
    rng = np.random.default_rng(0)
    o1, _ = zoo_env.reset(seed=3)
    o2, _ = ours.reset(seed=3)
    np.testing.assert_array_equal(o1, o2)  # the same (thesis) scenario, same interface
    for _ in range(5):
        a = rng.uniform(-1.0, 1.0, 6)
        o1, r1, te1, tr1, i1 = zoo_env.step(a)
        o2, r2, te2, tr2, i2 = ours.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2 and (te1, tr1) == (te2, tr2)
        assert i1["train_reward_terms"] == i2["train_reward_terms"]
    assert zoo_env.unwrapped.action_repeat == 40  # the shipped agents' 25 Hz interface


def _zoo_train(tmp_path: Path, algo: str, overrides: list[str]) -> tuple[int, str]:
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    cmd = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", algo,
        "--env", "Puma560AvoidRedundant-v0", "--gym-packages", "puma_gym",
        "--conf-file", str(HP / f"{algo}.yml"), "-n", "200", "--seed", "0",
        "--eval-freq", "-1", "--device", "cpu", "-f", str(tmp_path / "logs"),
        "--hyperparams", "n_envs:1", *overrides,
    ]  # fmt: skip
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    return res.returncode, res.stdout + res.stderr


@pytest.mark.parametrize(
    ("algo", "overrides"),
    [
        ("ppo", ["n_steps:100", "batch_size:100", "n_epochs:1"]),
        ("sac", ["gradient_steps:2"]),
    ],
)
def test_rl_zoo3_trains_with_the_shipped_file(
    tmp_path: Path, algo: str, overrides: list[str]
) -> None:
    rc, out = _zoo_train(tmp_path, algo, overrides)
    assert rc == 0, out[-3000:]
    assert "agents.residual.ResidualReward" in out and "'action_repeat': 40" in out
    model = tmp_path / "logs" / algo / "Puma560AvoidRedundant-v0_1" / "Puma560AvoidRedundant-v0.zip"
    assert model.is_file(), out[-2000:]
    import stable_baselines3 as sb3

    m = {"ppo": sb3.PPO, "sac": sb3.SAC}[algo].load(model, device="cpu")
    import puma_gym  # noqa: F401

    assert m.num_timesteps == 200
    kw = yaml.safe_load((HP / f"{algo}.yml").read_text())["Puma560AvoidRedundant-v0"]["env_kwargs"]
    assert kw["moving_obstacle"] is True  # the position agents observe the obstacle velocity
    space = gym.make("Puma560AvoidRedundant-v0", moving_obstacle=True).observation_space
    assert m.observation_space == space
