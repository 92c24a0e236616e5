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
from puma_gym.fast._kin import OK, TASK_IDS, TASK_M, fk, task_coordinates, task_error
from puma_gym.fast._kin import task_jacobian as _task_jacobian
from puma_gym.fast.reference import _trajectory_arrays

__all__ = ["FastMeasure", "sample_grid"]


@njit(cache=True)
def _measure(q, qd, t, task, m, l6, tb, tc, tse, dur, c, rate, out):
    """out: X 0:m, X_d 5:5+m, Xd_dot 10:10+m, e 15:15+m, e_rate 20:20+m, D2 25, D3 26."""
    fr = np.empty((8, 4, 4))
    fk(q, l6, fr)
    x = np.empty(m)
    task_coordinates(fr, task, x)
    buf = np.empty(18)
    _ref.traj_sample(tb, tc, tse, dur, t, buf)
    xd = np.empty(m)
    for k in range(m):
        p = k + 1 if (task == 1 and k >= 3) else k
        xd[k] = buf[p]
        out[k] = x[k]
        out[5 + k] = xd[k]
        out[10 + k] = buf[6 + p]
    e = np.empty(m)
    task_error(xd, x, m, e)
    for k in range(m):
        out[15 + k] = e[k]
    if rate:
        J = np.empty((m, 6))
        st = _task_jacobian(fr, task, J)
        if st != OK:
            return st
        for k in range(m):
            s = 0.0
            for j in range(6):
                s += J[k, j] * qd[j]
            out[20 + k] = out[10 + k] - s
    o = np.empty((4, 3))
    z = np.empty((3, 3))
    arm_geometry(q, o, z)
    n = np.empty(3)
    out[25], _ = segment(o, 1, 2, c, n)
    out[26], _ = segment(o, 2, 3, c, n)
    return OK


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
        "X": slice(0, 5), "X_d": slice(5, 10), "Xd_dot": slice(10, 15),
        "task_error": slice(15, 20), "task_error_rate": slice(20, 25), "D2": 25, "D3": 26,
    }

    def __init__(self, trajectory: Any, task: str, tool_length: float) -> None:
        arrays = _trajectory_arrays(trajectory)
        if arrays is None:
            raise ValueError("FastMeasure needs a puma_gym.task.trajectory.Trajectory")
        self.tb, self.tc, self.tse, self.dur = arrays
        self.task = TASK_IDS[task]
        self.m = int(TASK_M[self.task])
        self.l6 = float(tool_length)
        self._out = np.zeros(27)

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
