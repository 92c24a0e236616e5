"""Compiled measurement of one env step (for ``Puma560AvoidEnv._measure``; proposal).

One call gives what the env computes with six numpy calls: task coordinates X(q), the
desired X_d and Xd_dot at t (trajectory sample), the task error (angles wrapped), its rate
``Xd_dot - J(q) qd``, and the thesis distances D2, D3 (link axes to the obstacle centre).
Same numbers to rounding (``tests/fast/test_measure.py``).

Usage::

    fm = FastMeasure(trajectory, task, tool_length)
    out = fm(q, qd, t, obstacle_centre)      # float64 view: see FastMeasure.layout
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from puma_gym.fast import _ref
from puma_gym.fast._avoid import arm_geometry, segment
from puma_gym.fast._kin import (
    OK,
    TASK_IDS,
    TASK_JAC_WS,
    TASK_M,
    fk,
    task_coordinates,
    task_error,
    task_jacobian_at_w,
)
from puma_gym.fast.layout import Layout
from puma_gym.fast.reference import _trajectory_arrays

__all__ = [
    "MEASURE_LAYOUT", "MEASURE_WS", "FastMeasure", "measure_core", "measure_core_w", "sample_grid",
]


MEASURE_LAYOUT = Layout("Meas", [
    ("X", 5), ("X_D", 5), ("XD_DOT", 5),  # task coordinates, desired, desired rate (m used)
    ("E", 5), ("E_RATE", 5),  # task error (angles wrapped) and its rate Xd_dot - J qd
    ("D2", 1), ("D3", 1),  # thesis distances of links 2, 3 to the obstacle centre (m)
])
"""Output of :func:`measure_core` (and of :class:`FastMeasure`)."""
M = MEASURE_LAYOUT.at


MEASURE_WS = 128 + 5 + 5 + 30 + 12 + 9 + 3 + TASK_JAC_WS
"""Scratch floats :func:`measure_core_w` needs."""


@njit(cache=True)
def measure_core(q, qd, xd, xd_dot, task, m, l6, c, rate, out):
    """The measurement of one state for the desired ``xd``, ``xd_dot`` (task coordinates,
    m entries) into ``out`` (:data:`MEASURE_LAYOUT`); the rate only with ``rate``; status."""
    return measure_core_w(q, qd, xd, xd_dot, task, m, l6, c, rate, out, np.empty(MEASURE_WS))


@njit(cache=True)
def measure_core_w(q, qd, xd, xd_dot, task, m, l6, c, rate, out, ws):
    """:func:`measure_core` with its temporaries in ``ws`` (>= MEASURE_WS floats)."""
    fr = ws[0:128].reshape((8, 4, 4))
    fk(q, l6, fr)
    x = ws[128 : 128 + m]
    alpha, beta = task_coordinates(fr, task, x)  # (the rate's Jacobian reuses the angles)
    for k in range(m):
        out[M.X + k] = x[k]
        out[M.X_D + k] = xd[k]
        out[M.XD_DOT + k] = xd_dot[k]
    e = ws[133 : 133 + m]
    task_error(xd, x, m, e)
    for k in range(m):
        out[M.E + k] = e[k]
    if rate:
        J = ws[138 : 138 + 6 * m].reshape((m, 6))
        st = task_jacobian_at_w(fr, task, alpha, beta, J, ws[192:])
        if st != OK:
            return st
        for k in range(m):
            s = 0.0
            for j in range(6):
                s += J[k, j] * qd[j]
            out[M.E_RATE + k] = xd_dot[k] - s
    o = ws[168:180].reshape((4, 3))
    z = ws[180:189].reshape((3, 3))
    arm_geometry(q, o, z)
    n = ws[189:192]
    out[M.D2], _ = segment(o, 1, 2, c, n)
    out[M.D3], _ = segment(o, 2, 3, c, n)
    return OK


@njit(cache=True)
def _measure(q, qd, t, task, m, l6, tb, tc, tse, dur, c, rate, out):
    """:func:`measure_core` with the desired pose sampled from the trajectory at t."""
    buf = np.empty(18)
    _ref.traj_sample(tb, tc, tse, dur, t, buf)
    xd = np.empty(m)
    xd_dot = np.empty(m)
    for k in range(m):
        p = k + 1 if (task == 1 and k >= 3) else k
        xd[k] = buf[p]
        xd_dot[k] = buf[6 + p]
    return measure_core(q, qd, xd, xd_dot, task, m, l6, c, rate, out)


@njit(cache=True)
def _sample_grid(tb, tc, tse, dur, dt, n, out):
    buf = np.empty(18)
    for k in range(n):
        _ref.traj_sample(tb, tc, tse, dur, k * dt, buf)
        for c in range(18):
            out[k, c] = buf[c]


def sample_grid(trajectory: Any, dt: float, n: int) -> np.ndarray | None:
    """(n, 18) samples (x, v, a of the full pose) of ``trajectory`` at t = k dt, k < n,
    with the same compiled sampler (same bits) as :class:`FastMeasure`; None if the
    trajectory is not a plain :class:`~puma_gym.task.trajectory.Trajectory`."""
    arrays = _trajectory_arrays(trajectory)
    if arrays is None:
        return None
    out = np.empty((int(n), 18))
    _sample_grid(*arrays, float(dt), int(n), out)
    return out


class FastMeasure:
    """Compiled ``_measure`` for one (trajectory, task, tool length); see the module docstring.

    ``layout``: slices of the returned array (a fresh copy per call).
    """

    layout = {
        "X": MEASURE_LAYOUT.slice("X"), "X_d": MEASURE_LAYOUT.slice("X_D"),
        "Xd_dot": MEASURE_LAYOUT.slice("XD_DOT"), "task_error": MEASURE_LAYOUT.slice("E"),
        "task_error_rate": MEASURE_LAYOUT.slice("E_RATE"), "D2": int(M.D2), "D3": int(M.D3),
    }

    def __init__(self, trajectory: Any, task: str, tool_length: float) -> None:
        arrays = _trajectory_arrays(trajectory)
        if arrays is None:
            raise ValueError("FastMeasure needs a puma_gym.task.trajectory.Trajectory")
        self.tb, self.tc, self.tse, self.dur = arrays
        self.task = TASK_IDS[task]
        self.m = int(TASK_M[self.task])
        self.l6 = float(tool_length)
        self._out = MEASURE_LAYOUT.zeros()
        # (X_d, Xd_dot, task error, its rate, D2, D3) of this task in the returned array:
        # each task block is 5 wide and the task uses its first m entries
        o, m = MEASURE_LAYOUT.offset, self.m
        self.task_views: tuple[slice, slice, slice, slice, int, int] = (
            slice(o["X_D"], o["X_D"] + m), slice(o["XD_DOT"], o["XD_DOT"] + m),
            slice(o["E"], o["E"] + m), slice(o["E_RATE"], o["E_RATE"] + m),
            int(M.D2), int(M.D3),
        )

    def __call__(self, q: np.ndarray, qd: np.ndarray, t: float, centre: np.ndarray,
                 rate: bool = True) -> np.ndarray:
        st = _measure(
            q, qd, float(t), self.task, self.m, self.l6, self.tb, self.tc, self.tse, self.dur,
            centre, rate, self._out,
        )
        if st != 0:
            from puma_gym.robot.kinematics import EulerSingularityError

            raise EulerSingularityError("sin(beta) = 0: the task Jacobian is undefined")
        return self._out.copy()
