"""EnvConfig (the env's keywords, validated once), ScenarioSampler (the per-episode draws of
the single and the batched env) and the registration (ids, unknown keywords, horizons)."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding

import puma_gym
from puma_gym.envs.batched import BatchedPuma560AvoidEnv
from puma_gym.envs.config import EnvConfig, UnknownKeywordError
from puma_gym.envs.puma560_avoid import Puma560AvoidEnv, make_env
from puma_gym.envs.scenario import MISMATCH_KEYS, ScenarioSampler
from tests.envs._helpers import SHORT

ENVS = Path(puma_gym.__file__).parent / "envs"
RANDOMISED = {
    "obstacle_offset_range": (0.04, 0.05, 0.02),
    "payload_range": (150.0, 300.0),
    "mismatch": 0.2,
    "obstacle_radius_range": (0.05, 0.12),
}


def cfg(**kw: object) -> EnvConfig:
    return EnvConfig(**{"plant": "analytic", "trajectory": SHORT, **kw})


# ------------------------------------------------------------------ the config
def test_the_docstring_keyword_table_is_generated_from_the_fields() -> None:
    doc = Puma560AvoidEnv.__doc__ or ""
    table = EnvConfig.keyword_table()
    assert "{KEYWORD_TABLE}" not in doc and "{OBSERVATION_TABLE}" not in doc
    for line in table.splitlines():
        assert line in doc
    rows = table.splitlines()[2:]
    assert [r.split(" | ")[0].strip("| ") for r in rows] == list(EnvConfig.keywords())
    for f in dataclasses.fields(EnvConfig):
        if f.init:
            assert f.metadata["doc"], f.name  # every keyword says what it is


def test_the_keywords_are_the_env_s_and_the_batched_env_s() -> None:
    # every keyword reaches the config from both envs (no second list to keep in step)
    for key in EnvConfig.keywords():
        with pytest.raises(UnknownKeywordError):
            make_env(**{key + "x": 1})
    with pytest.raises(UnknownKeywordError, match="BatchedPuma560AvoidEnv"):
        BatchedPuma560AvoidEnv(2, not_a_kwarg=1)


OUTSIDE = {  # one value just outside each numeric range the metadata declares
    "tool_length": 1.01,
    "self_motion_scale": 10.5,
    "payload": 1000.5,
    "payload_range": (0.0, 1000.5),
    "obstacle_radius": 0.0009,
    "obstacle_offset_range": (1.01, 0.0, 0.0),
    "obstacle_radius_range": (0.0009, 0.1),
    "mismatch": 0.51,
    "action_repeat": 1001,
    "width": 4097,
    "height": 15,
    "render_every": 10001,
    "clearance_margin": 1.01,
}


def test_every_declared_range_is_enforced() -> None:
    ranged = [
        f.name
        for f in dataclasses.fields(EnvConfig)
        if f.init
        and isinstance(f.metadata["allowed"], tuple)
        and not isinstance(f.metadata["allowed"][0], str)
    ]
    assert sorted(ranged) == sorted(OUTSIDE)
    for name in ranged:
        with pytest.raises(ValueError, match=re.escape(name)):
            cfg(**{name: OUTSIDE[name]})
    # the ends are allowed (where the physics allows them: a 1 m sphere touches the arm)
    cfg(mismatch=0.5, self_motion_scale=10.0, payload=0.0, obstacle_radius=1e-3, action_repeat=1000)


def test_each_range_is_typed_once() -> None:
    sources = "".join(p.read_text() for p in ENVS.glob("*.py"))
    assert sources.count("(1e-3, 1.0)") == 1  # the obstacle radius (scenario.py)
    assert sources.count("(0.0, 0.5)") == 1  # the mismatch
    assert sources.count("(0.1, 10.0)") == 1  # an explicit mismatch factor


def test_the_config_is_frozen_normalised_and_shared() -> None:
    c = cfg(action_mode="self_motion", payload_range=[200, 250])
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.mismatch = 0.3  # type: ignore[misc]
    assert c.payload == 315.0 and c.action_repeat == 10 and c.payload_range == (200.0, 250.0)
    assert c.ik_branch.code == SHORT.ik_branch and c.q0.shape == (6,)
    env = Puma560AvoidEnv(c)
    assert env.config is c and env.nominal_payload == 315.0 and env.action_repeat == 10
    venv = BatchedPuma560AvoidEnv(2, config=c)
    assert venv.config is c
    with pytest.raises(ValueError, match="not both"):
        Puma560AvoidEnv(c, mismatch=0.1)


def test_the_batched_env_builds_no_single_env(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_a: object, **_k: object) -> None:
        raise AssertionError("the batched env built a single env")

    monkeypatch.setattr(Puma560AvoidEnv, "__init__", refuse)
    venv = BatchedPuma560AvoidEnv(2, trajectory=SHORT, **RANDOMISED)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (2, 36) and np.all(np.isfinite(obs))


# ------------------------------------------------------------------ the sampler
def documented_draws(seed: int, c: EnvConfig) -> tuple[np.ndarray, float, dict[str, float], float]:
    """The draws the env docstring states, in its order: offset (3), payload (1), mismatch
    (3: mass, friction, payload), radius (1), each a uniform of the seeded generator."""
    rng, _ = seeding.np_random(seed)
    h = np.asarray(c.obstacle_offset_range)
    centre = np.asarray(c.obstacle_centre) + rng.uniform(-h, h)
    payload = float(rng.uniform(*c.payload_range))
    r = c.mismatch
    mismatch = {k: float(rng.uniform(1.0 - r, 1.0 + r)) for k in MISMATCH_KEYS}
    radius = float(rng.uniform(*c.obstacle_radius_range))
    return centre, payload, mismatch, radius


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_the_sampler_draws_the_documented_streams_in_both_envs(seed: int) -> None:
    c = cfg(**RANDOMISED)
    centre, payload, mismatch, radius = documented_draws(seed, c)
    sc = ScenarioSampler(c).draw(seeding.np_random(seed)[0], {})
    np.testing.assert_array_equal(sc.centre, centre)
    assert (sc.payload, sc.mismatch, sc.radius) == (payload, mismatch, radius)
    # the single env (its np_random) and env i of the batched env (seed + i): the same bits
    _, info = Puma560AvoidEnv(c).reset(seed=seed)
    np.testing.assert_array_equal(info["obstacle_centre"], centre)
    assert (info["payload"], info["mismatch"], info["obstacle_radius"]) == (
        payload,
        mismatch,
        radius,
    )
    _, vinfo = BatchedPuma560AvoidEnv(3, config=c).reset(seed=[seed + 1, seed + 2, seed])
    np.testing.assert_array_equal(vinfo["obstacle_centre"][2], centre)
    assert vinfo["payload"][2] == payload and vinfo["obstacle_radius"][2] == radius
    assert [vinfo["mismatch"][k][2] for k in MISMATCH_KEYS] == list(mismatch.values())


def test_the_batched_env_checks_the_payload_option_is_holdable() -> None:
    venv = BatchedPuma560AvoidEnv(2, trajectory=SHORT)
    for options, name in (
        ({"payload": 900.0}, "options['payload']"),
        ({"payload_range": (100.0, 950.0)}, "options['payload_range']"),
    ):
        with pytest.raises(ValueError, match=re.escape(name) + ": holding"):
            venv.reset(seed=0, options=options)
        single = Puma560AvoidEnv(plant="analytic", trajectory=SHORT)
        with pytest.raises(ValueError, match=re.escape(name) + ": holding"):
            single.reset(seed=0, options=options)


# ------------------------------------------------------------------ registration
def test_an_unknown_keyword_is_a_type_error_and_a_value_error_naming_the_id() -> None:
    assert issubclass(UnknownKeywordError, TypeError) and issubclass(
        UnknownKeywordError, ValueError
    )
    for env_id in puma_gym.ENV_IDS:
        with pytest.raises(UnknownKeywordError) as err:
            gym.make(env_id, frameskip=4)
        msg = str(err.value)
        assert "unexpected keyword argument 'frameskip'" in msg and env_id in msg, msg
        assert "Puma560Avoid-v0 got" not in msg


def test_torchrl_style_retry_without_frameskip() -> None:
    """TorchRL's GymEnv passes frameskip= and retries without it on the standard TypeError."""
    try:
        env = gym.make("Puma560AvoidSelfMotion-v0", plant="analytic", frameskip=2)
    except TypeError as err:
        assert "unexpected keyword argument 'frameskip'" in str(err)
        env = gym.make("Puma560AvoidSelfMotion-v0", plant="analytic")
    assert env.unwrapped.action_mode == "self_motion"


def test_max_episode_steps_is_the_default_horizon() -> None:
    for env_id in puma_gym.ENV_IDS:
        spec = gym.spec(env_id)
        env = gym.make(env_id, plant="analytic")
        assert spec.max_episode_steps == env.unwrapped.horizon, env_id
        assert env.spec is not None and env.spec.max_episode_steps == spec.max_episode_steps


@pytest.mark.parametrize("repeat", [1, 3, 7, 10])
def test_the_horizon_is_where_the_env_truncates(repeat: int) -> None:
    env = Puma560AvoidEnv(plant="analytic", trajectory=SHORT, action_mode="self_motion",
                          action_repeat=repeat)  # fmt: skip
    env.reset(seed=0)
    zero = np.zeros(6, np.float32)
    steps, trunc = 0, False
    while not trunc:
        _, _, term, trunc, _ = env.step(zero)
        assert not term
        steps += 1
    assert steps == env.horizon


@pytest.mark.slow  # 8000 inner steps (a few seconds; the SHORT cases above are the default)
def test_the_time_limit_does_not_change_a_default_episode() -> None:
    """gym.make's TimeLimit (max_episode_steps) ends the episode where the env does."""
    env = gym.make("Puma560AvoidSelfMotion-v0", plant="analytic")
    env.reset(seed=0)
    zero = np.zeros(6, np.float32)
    truncs = []
    for _ in range(env.spec.max_episode_steps):
        _, _, term, trunc, _ = env.step(zero)
        assert not term
        truncs.append(trunc)
        if trunc:
            break
    assert len(truncs) == env.spec.max_episode_steps and truncs[-1] and not any(truncs[:-1])
    assert env.unwrapped._needs_reset  # the env itself truncated at that step


def test_make_vec_passes_the_spec_limit_to_the_batched_env() -> None:
    """gym.make_vec hands the vector entry point spec.max_episode_steps: accepted at the
    horizon (where every env truncates anyway), refused below it by make_batched_env
    (gym.make_vec then runs single envs: tests/envs/test_make_vec.py)."""
    from puma_gym.envs.batched import BatchedPuma560AvoidEnv, make_batched_env

    venv = gym.make_vec("Puma560AvoidSelfMotion-v0", num_envs=2, trajectory=SHORT, plant="analytic")
    assert isinstance(venv, BatchedPuma560AvoidEnv)
    assert venv.unwrapped.spec.kwargs["max_episode_steps"] == gym.spec(
        "Puma560AvoidSelfMotion-v0"
    ).max_episode_steps
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (2, 36)
    with pytest.raises(NotImplementedError, match="max_episode_steps"):
        make_batched_env(2, max_episode_steps=1, trajectory=SHORT)
