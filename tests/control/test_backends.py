"""The control stack's two backends: compiled (the default) and numpy (the readable reference).

``ControlStack``, ``make_stack`` and ``baselines.make`` run the compiled kernel
(:mod:`puma_gym.fast.stack`) unless ``backend="numpy"`` is asked for; a bad value is an
error naming ``backend``. On whole closed-loop rollouts through ``env.step`` the two give the
same episode: per-step agreement of the kernels is tested in ``tests/fast/test_stack.py``
(1e-12 N m on random states), here the feedback of a whole episode is included.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import baselines
import puma_gym  # noqa: F401  (registers the env ids)
from puma_gym.control import BACKENDS, make_stack
from puma_gym.robot.params import TORQUE_LIMITS


def test_compiled_is_the_default_and_numpy_is_explicit() -> None:
    assert BACKENDS == ("compiled", "numpy")
    policy = baselines.make("smc_mdi1", "repulsive_velocity")
    assert policy.stack.backend == "compiled" and policy.stack.reference.fast
    numpy_policy = baselines.make("smc_mdi1", "repulsive_velocity", backend="numpy")
    assert numpy_policy.stack.backend == "numpy" and not numpy_policy.stack.reference.fast
    stack = make_stack("casif1")
    assert stack.backend == "compiled"
    stack.backend = "numpy"
    assert not stack.fast and stack._kernel is None
    stack.fast = True  # the boolean view of the same switch
    assert stack.backend == "compiled"


@pytest.mark.parametrize("bad", ["numba", "fast", "", True, 1])  # None: the default
def test_a_bad_backend_is_an_error_naming_it(bad: object) -> None:
    with pytest.raises(ValueError, match=r"backend must be one of \['compiled', 'numpy'\]"):
        baselines.make("smc_mdi1", backend=bad)
    stack = make_stack("smc_mdi1")
    with pytest.raises(ValueError, match="backend must be one of"):
        stack.backend = bad  # type: ignore[assignment]
    assert stack.backend == "compiled"  # unchanged by the refused value


@pytest.mark.parametrize(
    ("controller", "avoidance"),
    [
        ("smc_mdi1", "repulsive_velocity"),  # compiled reference + law + method 3
        ("smc_mdi2", "none"),  # adaptive law (its theta state) compiled
        ("casif1", "repulsive_forces"),  # the CASIF kernel (fast/_casif.py) in the stack
    ],
)
def test_torque_mode_rollout_compiled_equals_numpy(controller: str, avoidance: str) -> None:
    """The README loop (``policy.predict`` + ``env.step``) with each backend.

    Position task, analytic plant: from the thesis task's rest start a joint sits at
    qd = 0 to rounding and the Coulomb friction sign(qd) of the nominal models (computed
    torque: 23 N m after one step, measured) follows that rounding: a discontinuity of the
    physics, not of a backend (tests/envs/test_fast_measure.py says the same of the
    self-motion env); computed torque is held to its numpy law per step in tests/fast.
    Measured here over 100 steps: observations within 3e-11, torques within 4e-9 N m (the
    SMC boundary-layer gain amplifies the reference's rounding, fed back by the plant).
    """
    envs = [gym.make("Puma560Avoid-v0", plant="analytic", task="position") for _ in range(2)]
    traj = envs[0].unwrapped.trajectory
    policies = [
        baselines.make(controller, avoidance, task="position", trajectory=traj, backend=b)
        for b in ("numpy", "compiled")
    ]
    obs = [env.reset(seed=2)[0] for env in envs]
    for p in policies:
        p.reset()
    for k in range(100):
        actions = [p.predict(o)[0] for p, o in zip(policies, obs, strict=True)]
        np.testing.assert_allclose(
            actions[0] * TORQUE_LIMITS, actions[1] * TORQUE_LIMITS, rtol=0, atol=1e-7,
            err_msg=f"torque, step {k}",
        )
        out = [env.step(a) for env, a in zip(envs, actions, strict=True)]
        obs = [o[0] for o in out]
        np.testing.assert_allclose(obs[0], obs[1], rtol=0, atol=1e-9, err_msg=f"obs, step {k}")
        assert out[0][2:4] == out[1][2:4]
    assert np.any(np.abs(policies[1].last_output.tau_task) > 1.0)  # a real closed loop
    for env in envs:
        env.close()


def test_the_training_env_runs_the_compiled_stack() -> None:
    """Training builds its env with ``agents.residual.make_env`` (gym.make, self-motion
    mode): its control stack comes from ``make_stack`` and so runs compiled."""
    from agents.residual import make_env

    env = make_env("redundant", plant="analytic")
    try:
        assert env.unwrapped._stack.backend == "compiled"
    finally:
        env.close()
