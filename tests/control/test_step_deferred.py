"""``ControlStack.step_deferred`` (what ``BaselinePolicy.predict`` calls): the commanded
torque now and, on demand, the StackOutput that ``step`` would have returned, bit for bit,
for every controller x avoidance on both backends (and the projected avoidance, which has
no kernel and goes through ``step``); and ``decode_observation``'s one multiplication equal
to the block-wise products it replaced."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import baselines
import puma_gym  # noqa: F401  (registers the env ids)
from puma_gym.avoidance import AVOIDANCE_METHODS
from puma_gym.control import CONTROLLER_NAMES, make_stack
from puma_gym.envs.observation import (
    PAYLOAD_SCALE,
    POSITION_SCALE,
    Q_SCALE,
    QD_SCALE,
    VELOCITY_SCALE,
    ObservationLayout,
    decode_observation,
)
from puma_gym.envs.puma560_avoid import start_configuration
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, TORQUE_LIMITS


def _fields(out: object) -> dict:
    return dataclasses.asdict(out)


def _equal(a: object, b: object) -> None:
    if isinstance(a, dict):
        assert list(a) == list(b)
        for k in a:
            _equal(a[k], b[k])
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    else:
        assert a == b and type(a) is type(b)


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
@pytest.mark.parametrize("avoidance", AVOIDANCE_METHODS)
@pytest.mark.parametrize("backend", ["compiled", "numpy"])
def test_step_deferred_is_step(controller: str, avoidance: str, backend: str) -> None:
    kw = {"backend": backend}
    if avoidance in ("repulsive_forces", "repulsive_torques") and controller == "smc_mdi1":
        kw["avoidance_projection"] = "dynamic"  # no kernel for the projection: via step
    a, b = make_stack(controller, avoidance, **kw), make_stack(controller, avoidance, **kw)
    rng = np.random.default_rng(3)
    q0 = start_configuration(a.reference.trajectory, DEFAULT_TOOL_LENGTH)
    a.reset(q0)
    b.reset(q0)
    outputs = []
    for k in range(30):
        q = q0 + rng.normal(0.0, 1e-3, 6)
        qd = rng.normal(0.0, 1e-2, 6)
        want = a.step(k * 1e-3, q, qd, 1e-3)
        tau, output = b.step_deferred(k * 1e-3, q, qd, 1e-3)
        assert np.array_equal(tau, want.tau_cmd)
        outputs.append((want, output))
    for want, output in outputs:  # built late: each is still its own step's output
        _equal(_fields(output()), _fields(want))


def test_the_policy_last_output_is_its_last_step() -> None:
    env = gym.make("Puma560Avoid-v0")
    policy = baselines.make("smc_mdi1", avoidance="repulsive_velocity")
    twin = make_stack("smc_mdi1", "repulsive_velocity")
    assert policy.last_output is None
    obs, _ = env.reset(seed=0)
    policy.reset()
    for _ in range(20):
        action, _ = policy.predict(obs)
        d = decode_observation(obs, "thesis", env.unwrapped.trajectory.duration)
        if d["t"] == 0.0:
            twin.reset(d["q"])
        want = twin.step(d["t"], d["q"], d["qd"], 1e-3)
        _equal(_fields(policy.last_output), _fields(want))
        assert np.array_equal(action, np.clip(want.tau_cmd / TORQUE_LIMITS, -1.0, 1.0))
        obs, *_ = env.step(action)


@pytest.mark.parametrize("task", ["thesis", "position"])
@pytest.mark.parametrize("moving", [False, True])
def test_decode_is_the_block_wise_products(task: str, moving: bool) -> None:
    layout = ObservationLayout(5 if task == "thesis" else 3, moving)
    s = layout.slices()
    obs = np.random.default_rng(0).normal(0.0, 3.0, layout.size)
    d = decode_observation(obs, task, 8.0)
    assert np.array_equal(d["q"], obs[s["q"]] * Q_SCALE)
    assert np.array_equal(d["qd"], obs[s["qd"]] * QD_SCALE)
    assert np.array_equal(d["obstacle_centre"], obs[s["obstacle_centre"]] * POSITION_SCALE)
    v = obs[s["obstacle_velocity"]] * VELOCITY_SCALE if moving else np.zeros(3)
    assert np.array_equal(d["obstacle_velocity"], v)
    assert d["t"] == float(obs[s["phase"]][0]) * 8.0 and type(d["t"]) is float
    assert d["payload"] == float(obs[s["payload"]][0]) * PAYLOAD_SCALE
    assert type(d["payload"]) is float


def test_a_policy_pickles_and_copies_after_predict() -> None:
    """The deferred output is a plain object (found by review: a closure made the policy
    unpicklable once it had predicted, and a deep copy shared the original's output)."""
    import copy
    import pickle

    env = gym.make("Puma560Avoid-v0")
    policy = baselines.make("smc_mdi1", avoidance="repulsive_velocity")
    obs, _ = env.reset(seed=0)
    policy.reset()
    policy.predict(obs)
    for clone in (pickle.loads(pickle.dumps(policy)), copy.deepcopy(policy)):
        _equal(_fields(clone.last_output), _fields(policy.last_output))
        assert not np.shares_memory(clone.last_output.tau_cmd, policy.last_output.tau_cmd)
        a, _ = clone.predict(obs * 1.0)  # the clone steps on by itself
        assert a.shape == (6,)


def test_predict_on_a_huge_finite_observation_does_not_warn() -> None:
    """The finiteness check cannot overflow (found by review: a dot-product fast path
    warned on a finite 1e200 entry, an error under -W error)."""
    import warnings

    env = gym.make("Puma560Avoid-v0")
    policy = baselines.make("smc_mdi1")
    obs, _ = env.reset(seed=0)
    policy.reset()
    big = obs.copy()
    big[-1] = 1e200  # the payload entry: finite, absurd
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            policy.predict(big)
        except ValueError:
            pass  # refused by the stack (a payload out of range) is fine; a warning is not
