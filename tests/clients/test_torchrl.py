"""TorchRL: ``GymWrapper`` / ``GymEnv`` + ``check_env_specs`` (the ``clients`` extra).

What used to fail, now tested as working:

* ``GymEnv(id)`` passes ``frameskip=`` and relies on the standard ``TypeError`` for an
  unknown keyword to retry without it (the env's ``UnknownKeywordError`` is both a
  ``TypeError`` and a ``ValueError``);
* ``default_info_dict_reader`` reads ``value.dtype`` of every info value it is asked for:
  the env's scalar infos are numpy float64 (a subclass of float).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip(
    "torchrl", reason="torchrl is in the clients extra: pip install -e '.[clients]'"
)

import torch  # noqa: E402
from torchrl.data import Unbounded  # noqa: E402
from torchrl.envs import GymEnv, GymWrapper  # noqa: E402
from torchrl.envs.libs.gym import default_info_dict_reader  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import puma_gym  # noqa: E402


@pytest.mark.parametrize("env_id", puma_gym.ENV_IDS)
def test_gym_wrapper_specs(env_id: str) -> None:
    base = gym.make(env_id)
    env = GymWrapper(base)
    check_env_specs(env)
    td = env.rollout(3)
    assert td["next", "observation"].shape == (3, *base.observation_space.shape)
    assert td["action"].shape == (3, 6)


def test_gym_env_by_id() -> None:
    env = GymEnv("Puma560Avoid-v0")
    check_env_specs(env)


def test_info_dict_reader_reads_the_clearance() -> None:
    keys = ["clearance", "inner_min_clearance"]
    env = GymWrapper(gym.make("Puma560Avoid-v0"))
    spec = [Unbounded((), dtype=torch.float64) for _ in keys]
    env.set_info_dict_reader(default_info_dict_reader(keys, spec=spec))
    check_env_specs(env)
    env.set_seed(0)
    td = env.rollout(5, break_when_any_done=False)
    plain = gym.make("Puma560Avoid-v0")
    plain.reset(seed=0)
    for k in range(5):
        *_, info = plain.step(td["action"][k].numpy().astype(np.float64))
        for key in keys:
            assert td["next", key][k].item() == info[key]
