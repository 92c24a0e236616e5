"""The batched env runs a CASIF base controller with the single env's episodes.

Same comparison and tolerances as ``tests/envs/test_batched.py``'s self-motion rollouts
(``RTOL`` 1e-9, ``ATOL`` 1e-10, torques ``ATOL_TORQUE_SELF_MOTION`` 1e-7 N m: the CLIK
reference's J J^T solves carry ~1e-13 rad/s of rounding into S, which the CASIF switching
term's slope d_max / phi (up to ~1.7e5 N m s/rad on joints 1-3: the boundary layer of
``casif.boundary_layer``) turns into <= ~1e-8 N m). The batched env holds one adaptive
state row per env (``BatchKernel._theta``), reset with the env: an autoreset must give the
fresh controller of a new single env, which the truncating 0.12 s trajectory checks.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("numba")

from puma_gym.envs.batched import BatchedPuma560AvoidEnv  # noqa: E402
from tests.envs._helpers import short_trajectory  # noqa: E402
from tests.envs.test_batched import (  # noqa: E402
    ATOL_TORQUE_SELF_MOTION,
    RANDOMISED,
    assert_same,
    assert_step,
    reference,
)


@pytest.mark.parametrize("controller", ["casif1", "casif2"])
def test_casif_self_motion_rollouts_match_single_envs(controller: str) -> None:
    n, steps = 3, 30
    kw = {
        "action_mode": "self_motion", "task": "position", "base_controller": controller,
        "trajectory": short_trajectory(0.12), "self_motion_hold": "first_order",
    }
    kw.update(RANDOMISED)
    ref = reference(n, **kw)
    env = BatchedPuma560AvoidEnv(n, **kw)
    assert type(env._kernel.config.stack.controller).__name__ == controller.upper()
    assert_same(env.reset(seed=7), ref.reset(seed=7))
    rng = np.random.default_rng(3)
    truncations = 0
    for t in range(steps):
        actions = rng.uniform(-1.0, 1.0, (n, 6))
        actions[0] = 0.0
        out_r = ref.step(actions)
        out_b = env.step(actions)
        assert_step(out_b, out_r, t, ATOL_TORQUE_SELF_MOTION)
        truncations += int(out_r[3].sum())
    assert truncations >= n  # every env autoreset at least once (a fresh adaptive state)
    # the adaptation is live (else the comparison would not test it): the rows moved
    state = env._kernel._theta
    assert state.shape[0] == n and np.any(state != env._kernel._theta0)


def test_make_vec_batches_casif_base_controllers() -> None:
    """``gym.make_vec(..., plant="analytic")`` returns the batched env for a CASIF base
    controller (the capability check ``BATCHED_SELF_MOTION``) and single envs for a base
    controller the batch does not implement."""
    kw = {"plant": "analytic", "trajectory": short_trajectory(0.12)}
    venv = gym.make_vec("Puma560AvoidSelfMotion-v0", num_envs=2, base_controller="casif2", **kw)
    assert isinstance(venv, BatchedPuma560AvoidEnv)
    venv.close()
    venv = gym.make_vec("Puma560AvoidSelfMotion-v0", num_envs=2, base_controller="smc_mdi2", **kw)
    assert isinstance(venv, gym.vector.SyncVectorEnv)
    venv.close()
