"""Compiled closed form of :class:`puma_gym.task.obstacle.MovingObstacle` (the batched
kernel evaluates the obstacle centre and velocity at every inner step).

A path is packed into one float64 buffer of :data:`PATH_LAYOUT` by :func:`pack_path`; the
kernels :func:`path_position` and :func:`path_velocity` repeat the numpy expressions of
``MovingObstacle.position`` / ``velocity`` (tested against them in
``tests/fast/test_path.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from puma_gym.fast.layout import Layout

__all__ = ["PATH_LAYOUT", "KIND_LINEAR", "KIND_PERIODIC", "pack_path", "path_position",
           "path_velocity"]

KIND_LINEAR = 0.0
KIND_PERIODIC = 1.0
PATH_LAYOUT = Layout("Path", [
    ("KIND", 1),  # KIND_LINEAR or KIND_PERIODIC
    ("START", 3),  # m, base frame: the linear start or the periodic centre line
    ("END", 3), ("T0", 1), ("T1", 1),  # linear: end (m) and its time window (s)
    ("AMP", 3), ("PERIOD", 1), ("PHASE", 1),  # periodic: amplitude (m), period (s), phase (rad)
])
P = PATH_LAYOUT.at


def pack_path(path: object) -> np.ndarray:
    """The :data:`PATH_LAYOUT` buffer of a ``MovingObstacle``."""
    buf = PATH_LAYOUT.zeros()
    kind = path.kind  # type: ignore[attr-defined]
    PATH_LAYOUT.view(buf, "START")[:] = path.start  # type: ignore[attr-defined]
    if kind == "linear":
        buf[P.KIND] = KIND_LINEAR
        PATH_LAYOUT.view(buf, "END")[:] = path.end  # type: ignore[attr-defined]
        buf[P.T0] = path.t0  # type: ignore[attr-defined]
        buf[P.T1] = path.t1  # type: ignore[attr-defined]
    elif kind == "periodic":
        buf[P.KIND] = KIND_PERIODIC
        PATH_LAYOUT.view(buf, "AMP")[:] = path.amplitude  # type: ignore[attr-defined]
        buf[P.PERIOD] = path.period  # type: ignore[attr-defined]
        buf[P.PHASE] = path.phase  # type: ignore[attr-defined]
    else:
        raise ValueError(f"unknown obstacle path kind {kind!r}")
    return buf


@njit(cache=True)
def path_position(pp, t, out):
    """Centre (m, base frame) of path ``pp`` at time t (s) into out[0:3]."""
    if pp[P.KIND] == KIND_LINEAR:
        u = min(max((t - pp[P.T0]) / (pp[P.T1] - pp[P.T0]), 0.0), 1.0)
        s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
        for j in range(3):
            a = pp[P.START + j]
            out[j] = a + s * (pp[P.END + j] - a)
    else:
        w = 2.0 * math.pi / pp[P.PERIOD]
        sn = math.sin(w * t + pp[P.PHASE])
        for j in range(3):
            out[j] = pp[P.START + j] + pp[P.AMP + j] * sn


@njit(cache=True)
def path_velocity(pp, t, out):
    """Centre velocity (m/s, base frame) of path ``pp`` at time t (s) into out[0:3]."""
    if pp[P.KIND] == KIND_LINEAR:
        h = pp[P.T1] - pp[P.T0]
        u = (t - pp[P.T0]) / h
        if u <= 0.0 or u >= 1.0:
            for j in range(3):
                out[j] = 0.0
            return
        w = 1.0 - u  # (the expressions of MovingObstacle.velocity, bit for bit)
        ds = 30.0 * u * u * (w * w) / h
        for j in range(3):
            out[j] = ds * (pp[P.END + j] - pp[P.START + j])
    else:
        w = 2.0 * math.pi / pp[P.PERIOD]
        c = w * math.cos(w * t + pp[P.PHASE])
        for j in range(3):
            out[j] = pp[P.AMP + j] * c
