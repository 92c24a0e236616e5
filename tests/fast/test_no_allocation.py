"""The batched kernel's inner step makes no heap allocation (issue 16 goal 4's lever).

Every piece of an env step takes its temporaries from the caller's scratch (the ``*_w``
kernels); an allocation costs ~30 ns and they capped the two threads' scaling. Counted with
numba's NRT statistics (``NUMBA_NRT_STATS=1``, which must be set before numba starts: a
subprocess). What remains per ``step`` call is constant (the boxing of the call's array
arguments), so per env and inner step it is below one over N.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

_PROBE = r"""
import json, numpy as np
from numba.core.runtime import rtsys
from puma_gym.envs.batched import BatchedPuma560AvoidEnv
out = {}
for name, kw in [("self_motion", dict(task="position", action_mode="self_motion")),
                 ("torque", dict(task="thesis"))]:
    env = BatchedPuma560AvoidEnv(32, plant="analytic", **kw)
    env.reset(seed=0)
    k = env._kernel
    a = np.zeros((32, 6))
    step = k.stepper(a, checked=False)
    step()
    s0 = rtsys.get_allocation_stats()
    for _ in range(5):
        step()
    s1 = rtsys.get_allocation_stats()
    out[name] = (s1.alloc - s0.alloc) / (5 * 32 * env.action_repeat)
    env.close()
print(json.dumps(out))
"""


@pytest.mark.parametrize("mode", ["self_motion", "torque"])
def test_inner_step_allocates_nothing(mode: str) -> None:
    env = dict(os.environ, NUMBA_NRT_STATS="1")
    res = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                         text=True, timeout=600, check=True)
    per_step = json.loads(res.stdout.strip().splitlines()[-1])[mode]
    # < 1: the 31 (self-motion) and 19 (torque) allocations per env inner step are gone;
    # what is left is the call's constant argument boxing (~25 per call / (32 envs x repeat))
    assert per_step < 1.0, per_step
