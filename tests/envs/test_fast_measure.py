"""The env's compiled measurement (FastMeasure) against its numpy path, on whole rollouts.

Both envs start from the same seed and take the same actions; the one with
``_fast_measure = None`` measures with the numpy functions (the ground truth). The
observations and rewards agree to 1e-11: the two paths compute the same formulas in
another operation order (rounding ~1e-16 relative), amplified by the error scaling of the
observation (task errors in units of 1e-4 m and 1e-3 rad: x1e4) and, in self-motion mode,
by the controller's feedback over the episode (measured: below 1e-12).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import puma_gym  # noqa: F401  (registers the env ids)

ATOL = 1e-11


def _pair(env_id: str, plant: str):
    kw = {"plant": plant}
    fast = gym.make(env_id, **kw)
    ref = gym.make(env_id, **kw)
    assert fast.unwrapped._fast_measure is not None
    ref.unwrapped._fast_measure = None
    return fast, ref


@pytest.mark.parametrize("plant", ["mujoco", "analytic"])
@pytest.mark.parametrize("env_id", ["Puma560Avoid-v0", "Puma560AvoidSelfMotion-v0",
                                    "Puma560AvoidRedundant-v0"])
def test_fast_measure_rollout_equals_numpy(env_id: str, plant: str) -> None:
    fast, ref = _pair(env_id, plant)
    o1, i1 = fast.reset(seed=3)
    o2, i2 = ref.reset(seed=3)
    np.testing.assert_allclose(o1, o2, rtol=0, atol=ATOL)
    rng = np.random.default_rng(0)
    steps = 60 if "Avoid-v0" in env_id else 12
    for k in range(steps):
        a = rng.uniform(-0.3, 0.3, 6)
        if env_id == "Puma560Avoid-v0":
            a[1] += 0.5  # roughly hold the arm up under gravity
        r1 = fast.step(a)
        r2 = ref.step(a)
        np.testing.assert_allclose(r1[0], r2[0], rtol=0, atol=ATOL, err_msg=f"obs, step {k}")
        assert abs(r1[1] - r2[1]) <= ATOL, k
        assert r1[2:4] == r2[2:4], k
        for key in ("D2", "D3", "clearance"):
            assert abs(r1[4][key] - r2[4][key]) <= ATOL, (k, key)
        if r1[2] or r1[3]:
            break


@pytest.mark.parametrize("env_id", ["Puma560AvoidRedundant-v0"])
def test_self_motion_env_fast_stack_equals_numpy_stack(env_id: str) -> None:
    """The self-motion mode runs its control stack on the compiled path; against the numpy
    stack (the ground truth) the rollouts agree to 1e-9 on the observation: the SMC's
    boundary-layer gain amplifies rounding of the reference (tests/envs/test_batched.py
    measures <= 2e-9 N m on torques), which feeds back through the plant.

    Not the thesis-task env from its rest start: there the joint-1 torque is 0 to rounding
    (+-3e-10 N m between the two paths) while qd = 0, and the Coulomb friction sign(qd) of
    the next step follows that rounding: a physical discontinuity (measured: 19 N m after
    one step), not a fast-path error. The stacks themselves agree to 4e-10 N m there
    (tests/fast/test_stack.py on random states)."""
    fast = gym.make(env_id, plant="analytic", self_motion_hold="first_order")
    ref = gym.make(env_id, plant="analytic", self_motion_hold="first_order")
    assert fast.unwrapped._stack.fast
    ref.unwrapped._stack.fast = False
    o1, _ = fast.reset(seed=5)
    o2, _ = ref.reset(seed=5)
    rng = np.random.default_rng(1)
    for k in range(15):
        a = rng.uniform(-1.0, 1.0, 6)
        r1, r2 = fast.step(a), ref.step(a)
        np.testing.assert_allclose(r1[0], r2[0], rtol=0, atol=1e-9, err_msg=f"step {k}")
        assert r1[2:4] == r2[2:4]
        if r1[2] or r1[3]:
            break
