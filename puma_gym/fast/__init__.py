"""Compiled fast path of the inner loop (numba): kinematics, IK, reference, controllers, avoidance.

The pure-numpy modules (:mod:`puma_gym.robot`, :mod:`puma_gym.control`, :mod:`puma_gym.avoidance`)
stay the reference implementation and the tested ground truth: ``tests/fast`` checks that
every compiled piece gives the same numbers to rounding on random states. Entry points:

* ``JointReferenceGenerator(..., fast=True)`` (or ``gen.fast = True``);
* ``ControlStack(..., backend="compiled")``, the default (``backend="numpy"`` selects the
  numpy reference): one compiled call per control step for reference + controller +
  avoidance;
* :func:`fast_controller`, :func:`fast_avoidance`: drop-in wrappers of one controller or
  avoidance method (used by the benchmark and the tests);
* :class:`puma_gym.fast.batch.BatchKernel`: N analytic-plant envs (command or control
  stack, RK4, measurement, reward, observation) in one compiled call, ``prange`` over the
  envs (the batched env runs on it).

Packed buffers are declared once as named layouts (:class:`puma_gym.fast.layout.Layout`):
the numpy packing code and the kernels index them by the same names.

Kernels are compiled on first use and cached on disk (numba ``cache=True``); the cache is
stamped with the digest of every source the kernels read and cleared when it is stale
(:mod:`puma_gym.fast._cache`: numba itself only watches each function's own file).
"""

from __future__ import annotations

from puma_gym.fast._cache import refresh_stale_cache

refresh_stale_cache()  # before any kernel loads: a cache older than its sources is removed

from puma_gym.fast.pieces import (  # noqa: E402 - after the cache check
    FastAvoidance,
    FastController,
    avoidance_supported,
    controller_supported,
    fast_avoidance,
    fast_controller,
)

__all__ = [
    "FastAvoidance",
    "FastController",
    "avoidance_supported",
    "controller_supported",
    "fast_avoidance",
    "fast_controller",
]
