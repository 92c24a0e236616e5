"""Compiled fast path of the inner loop (numba): kinematics, IK, reference, controllers, avoidance.

The pure-numpy modules (:mod:`puma_gym.robot`, :mod:`puma_gym.control`, :mod:`puma_gym.avoidance`)
stay the reference implementation and the tested ground truth: ``tests/fast`` checks that
every compiled piece gives the same numbers to rounding on random states. Entry points:

* ``JointReferenceGenerator(..., fast=True)`` (or ``gen.fast = True``);
* ``ControlStack(..., backend="compiled")``, the default (``backend="numpy"`` selects the
  numpy reference): one compiled call per control step for reference + controller +
  avoidance;
* :func:`fast_controller`, :func:`fast_avoidance`: drop-in wrappers of one controller or
  avoidance method (used by the benchmark and the tests).

Kernels are compiled on first use and cached on disk (numba ``cache=True``).
"""

from __future__ import annotations

from puma_gym.fast.pieces import (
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
