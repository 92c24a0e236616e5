"""The single env's compiled step (``step_kernel=True``, the default on MuJoCo: N = 1 of the
batched env's kernel) against its Python step loop (``step_kernel=False``): the same
episodes bit for bit, every ``info`` value included (type and dtype too)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import baselines
import puma_gym  # noqa: F401  (registers the ids)
from puma_gym.avoidance import AVOIDANCE_METHODS
from puma_gym.control import CONTROLLER_NAMES
from tests.envs._helpers import SHORT


def _same(a: Any, b: Any, where: str) -> None:
    """Recursive bitwise equality with types (a float is not a numpy float64 here)."""
    assert type(a) is type(b), f"{where}: {type(a)} != {type(b)}"
    if isinstance(a, dict):
        assert list(a) == list(b), f"{where}: keys {list(a)} != {list(b)}"
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert np.array_equal(a, b, equal_nan=True), f"{where}: {a} != {b}"
    else:
        assert a == b or (a != a and b != b), f"{where}: {a!r} != {b!r}"


def _episode(kw: dict, policy: Any, steps: int, seed: int = 0, poke: int | None = None) -> list:
    env = gym.make("Puma560Avoid-v0", **kw)
    rng = np.random.default_rng(5)
    out: list = []
    obs, info = env.reset(seed=seed)
    out.append((obs, info))
    if hasattr(policy, "reset"):
        policy.reset()
    for k in range(steps):
        if k == poke:  # a caller moves the plant between steps: both paths follow it
            plant = env.unwrapped.plant
            plant.reset(plant.q + 1e-3, plant.qd + 0.01)
        a = policy(obs, rng) if callable(policy) else policy.predict(obs)[0]
        step = env.step(a)
        out.append(step)
        if step[2] or step[3]:
            obs, info = env.reset()
            out.append((obs, info))
            if hasattr(policy, "reset"):
                policy.reset()
        else:
            obs = step[0]
    env.close()
    return out


def _random(scale: float):
    return lambda obs, rng: rng.uniform(-scale, scale, 6)


CASES = [
    pytest.param({}, "readme", 400, None, id="readme-loop"),
    pytest.param({"trajectory": SHORT}, _random(1.2), 300, None, id="clipped-random-torques"),
    pytest.param({"action_repeat": 5, "mismatch": 0.2, "payload_range": (50.0, 300.0)},
                 _random(0.3), 120, None, id="repeat5-mismatch"),
    pytest.param({"action_mode": "self_motion", "task": "position", "trajectory": SHORT,
                  "action_repeat": 10}, _random(1.0), 60, None, id="redundant"),
    pytest.param({"action_mode": "self_motion", "trajectory": SHORT, "action_repeat": 7,
                  "base_controller": "casif1"}, _random(1.0), 60, None, id="casif-self-motion"),
    pytest.param({"action_mode": "self_motion", "task": "position", "trajectory": SHORT,
                  "action_repeat": 10, "moving_obstacle": True}, _random(1.0), 60, None,
                 id="moving-obstacle"),
    pytest.param({"trajectory": SHORT}, _random(0.2), 50, 20, id="plant-moved-between-steps"),
]  # fmt: skip


@pytest.mark.parametrize(("kw", "policy", "steps", "poke"), CASES)
def test_compiled_step_is_the_python_step_bit_for_bit(kw, policy, steps, poke) -> None:
    if policy == "readme":
        policy = baselines.make("smc_mdi1", avoidance="repulsive_velocity")
    compiled = gym.make("Puma560Avoid-v0", **kw).unwrapped
    assert compiled._kernel is not None  # the configuration runs the compiled step
    got = _episode(kw, policy, steps, poke=poke)
    if hasattr(policy, "reset"):
        policy = baselines.make("smc_mdi1", avoidance="repulsive_velocity")
    want = _episode({**kw, "step_kernel": False}, policy, steps, poke=poke)
    assert len(got) == len(want)
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        _same(g, w, f"row {k}")


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
@pytest.mark.parametrize("avoidance", AVOIDANCE_METHODS)
def test_every_thesis_stack_in_the_compiled_self_motion_step(controller, avoidance) -> None:
    """All 7 controllers x 4 avoidance methods: the compiled step is the Python loop's."""
    kw = {"action_mode": "self_motion", "trajectory": SHORT, "action_repeat": 10,
          "base_controller": controller, "avoidance": avoidance}  # fmt: skip
    assert gym.make("Puma560Avoid-v0", **kw).unwrapped._kernel is not None
    got = _episode(kw, _random(1.0), 25)
    want = _episode({**kw, "step_kernel": False}, _random(1.0), 25)
    for k, (g, w) in enumerate(zip(got, want, strict=True)):
        _same(g, w, f"row {k}")


@pytest.mark.parametrize(
    "kw",
    [
        {"plant": "analytic"},
        {"step_kernel": False},
        {"reading": "thesis"},
        {"action_mode": "self_motion", "reference_mode": "thesis"},
        {"action_mode": "self_motion", "task": "vertical_free"},
    ],
)
def test_configurations_the_kernel_lacks_run_the_python_step(kw: dict) -> None:
    assert gym.make("Puma560Avoid-v0", **kw).unwrapped._kernel is None


def test_step_kernel_must_be_a_bool() -> None:
    with pytest.raises(ValueError, match="step_kernel must be True or False"):
        gym.make("Puma560Avoid-v0", step_kernel="yes")


def test_the_compiled_step_renders_the_state_it_stepped() -> None:
    """rgb_array frames of the two paths are the same pictures (the kernel steps the
    plant's mjData in place) and plant.t follows the kernel's clock."""
    frames = []
    for flag in (True, False):
        env = gym.make("Puma560Avoid-v0", trajectory=SHORT, render_mode="rgb_array",
                       width=96, height=72, step_kernel=flag)  # fmt: skip
        env.reset(seed=0)
        for _ in range(30):
            env.step(np.full(6, 0.1, dtype=np.float32))
        assert env.unwrapped.plant.t == pytest.approx(0.03, abs=1e-12)
        frames.append(env.render())
        env.close()
    assert np.array_equal(frames[0], frames[1])
