"""``python -m puma_gym.fast``: compile every kernel once and fill numba's on-disk cache.

A fresh checkout compiles the kernels on first use (about 25 s of CPU); run this once
after installing (e.g. in the install step) so tests, benchmarks and episodes start warm.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np


def main() -> int:
    t0 = time.perf_counter()
    from puma_gym.control import make_stack
    from puma_gym.fast import fast_avoidance, fast_controller
    from puma_gym.fast.measure import FastMeasure
    from puma_gym.task.trajectory import thesis_trajectory

    for ctrl, av in (("smc_mdi2", "repulsive_velocity"), ("computed_torque", "repulsive_torques"),
                     ("smc_mdd1", "repulsive_forces")):
        st = make_stack(ctrl, av)  # compiled backend (the default)
        st.reset()
        q = st.reference.q_d
        for k in range(3):
            st.step(k * 1e-3, q, np.zeros(6), 1e-3, extra_self_motion=np.zeros(6))
        fast_controller(st.controller).compute(q, np.zeros(6), st.step(3e-3, q, q, 1e-3).reference,
                                               1e-3)
        fa = fast_avoidance(st.avoidance)
        fa.torque(q)
    from puma_gym.control.reference import JointReferenceGenerator

    for mode in ("thesis", "clik"):
        for task in ("thesis", "position"):
            g = JointReferenceGenerator(thesis_trajectory(), task=task, mode=mode, fast=True)
            g.reset()
            g.step(1e-3, 1e-3, np.ones(6) * 1e-3)
    FastMeasure(thesis_trajectory(), "thesis", 0.05625)(q, q, 0.1, np.zeros(3))
    from puma_gym.envs.batched import make_batched_env  # the N-env kernel (both modes)

    for n in (1, 16):  # the serial and the parallel driver
        kws: tuple[dict[str, Any], ...] = ({}, {"action_mode": "self_motion"})
        for kw in kws:
            venv = make_batched_env(num_envs=n, **kw)
            venv.reset(seed=0)
            venv.step(np.zeros((n, 6)))
    print(f"puma_gym.fast: kernels compiled and cached in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
