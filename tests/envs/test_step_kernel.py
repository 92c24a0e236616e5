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
        {"action_mode": "self_motion", "controller_params": {"backend": "numpy"}},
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


def test_a_friction_change_between_steps_reaches_the_compiled_step() -> None:
    """MujocoPlant allows its friction to be switched at any time: the compiled step takes
    the change at the next env.step, as the Python loop (found by review)."""
    rows = []
    for flag in (True, False):
        env = gym.make("Puma560Avoid-v0", trajectory=SHORT, step_kernel=flag)
        policy = baselines.make("smc_mdi1", trajectory=SHORT)  # holds the arm on the path
        obs, _ = env.reset(seed=0)
        policy.reset()
        out = []
        for k in range(60):
            if k == 20:
                env.unwrapped.plant.friction = False
            if k == 40:
                env.unwrapped.plant.friction = True
            step = env.step(policy.predict(obs)[0])
            obs = step[0]
            out.append(step)
            if step[2] or step[3]:
                break
        rows.append(out)
    assert len(rows[0]) > 40  # the changes happened inside the episode
    _same(rows[0], rows[1], "friction")


def test_the_compiled_self_motion_step_refuses_a_plant_clock_changed_outside() -> None:
    """In the self-motion mode the kernel holds the stack's state: a plant stepped or reset
    by the caller between steps is refused with what to do (the Python loop's stack
    raised or silently used another clock)."""
    env = gym.make("Puma560Avoid-v0", action_mode="self_motion", trajectory=SHORT,
                   action_repeat=10)  # fmt: skip
    env.reset(seed=0)
    env.step(np.zeros(6, dtype=np.float32))
    env.unwrapped.plant.step(np.zeros(6))
    with pytest.raises(RuntimeError, match="step_kernel=False"):
        env.step(np.zeros(6, dtype=np.float32))
    env.reset(seed=0)  # a reset starts a clean episode
    env.step(np.zeros(6, dtype=np.float32))


def test_a_divergence_leaves_the_plant_as_the_python_loop_does() -> None:
    """A physical divergence (no tool, no payload, joint 6 at full torque for 20 s): the
    same termination, plant flag, step count and MuJoCo clock on both paths."""
    from tests.envs._helpers import short_trajectory

    traj = short_trajectory(duration=20.0, dx=0.0)
    kw = {"task": "position", "tool_length": 0.0, "payload": 0.0, "trajectory": traj,
          "action_repeat": 3}  # fmt: skip
    seen = []
    for flag in (True, False):
        policy = baselines.make("smc_mdi1", task="position", tool_length=0.0, trajectory=traj,
                                control_dt=3e-3)  # fmt: skip
        policy.reset()
        env = gym.make("Puma560Avoid-v0", **kw, step_kernel=flag, max_episode_steps=10**6)
        obs, _ = env.reset(seed=0)
        while True:
            a = policy.predict(obs)[0].copy()
            a[5] = 1.0
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
        plant = env.unwrapped.plant
        seen.append((info["termination"], plant.diverged, plant.steps, plant.data.time))
    assert seen[0] == seen[1] and seen[0][0] == "diverged"


def test_info_arrays_are_the_callers_to_keep_and_write() -> None:
    """The compiled step's info arrays are views of one private copy of the kernel's
    record (step_info(owned=True)): a caller who keeps them sees them unchanged by later
    steps, and one who writes into all of them changes nothing of the episode."""
    runs = []
    for scribble in (False, True):
        env = gym.make("Puma560Avoid-v0", trajectory=SHORT)
        policy = baselines.make("smc_mdi1", trajectory=SHORT)
        obs, _ = env.reset(seed=0)
        policy.reset()
        kept, rows = [], []
        for _ in range(40):
            obs, reward, term, trunc, info = env.step(policy.predict(obs)[0])
            rows.append((obs.copy(), reward, {k: np.copy(v) for k, v in info.items()
                                              if isinstance(v, np.ndarray)}))
            kept.append(info)
            if scribble:
                for v in info.values():
                    if isinstance(v, np.ndarray):
                        v[...] = 7  # every array of this step's info, written over
        if not scribble:  # what was kept is what was returned, after 40 more steps
            for info, (_, _, arrays) in zip(kept, rows, strict=True):
                for k, v in arrays.items():
                    assert np.array_equal(info[k], v), k
        runs.append(rows)
        env.close()
    for (o1, r1, a1), (o2, r2, a2) in zip(*runs, strict=True):
        assert np.array_equal(o1, o2) and r1 == r2
        for k in a1:
            assert np.array_equal(a1[k], a2[k]), k
