"""Compiled path of :class:`puma_gym.control.reference.JointReferenceGenerator` (``fast=True``).

The generator keeps its numpy state (``_q``, ``_qd0``, ...) as the ground truth between
modes; in fast mode the state lives in one packed array (:data:`puma_gym.fast._ref.STATE`
entries) and is copied back to the attributes only when the numpy path needs them
(switching ``fast`` off, a numpy fallback, reading ``q_d``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from puma_gym.fast import _ref
from puma_gym.fast._kin import TASK_IDS

__all__ = ["ReferenceKernel"]

_MODES = {"thesis": 0, "clik": 1}
_FREE_MODES = {"min_norm": 0, "hold": 1, "trajectory": 2}


def _trajectory_arrays(traj: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """Breaks, coefficients, start/end of a :class:`puma_gym.task.trajectory.Trajectory`
    (full-pose piecewise quintic), or None for any other trajectory object."""
    from puma_gym.task.trajectory import Trajectory

    if type(traj) is not Trajectory:
        return None
    try:
        tb = np.ascontiguousarray(np.asarray(traj._breaks, dtype=np.float64))
        tc = np.ascontiguousarray(np.asarray(traj._coef, dtype=np.float64))
        tse = np.ascontiguousarray(
            np.array(
                [
                    [np.asarray(v, dtype=np.float64) for v in traj._start],
                    [np.asarray(v, dtype=np.float64) for v in traj._end],
                ]
            )
        )
        dur = float(traj._duration)
    except (AttributeError, ValueError, TypeError):
        return None
    if tc.ndim != 3 or tc.shape[1:] != (6, 6) or tse.shape != (2, 3, 6):
        return None
    return tb, tc, tse, dur


class ReferenceKernel:
    """Packed parameters and state of one generator, and its compiled step."""

    def __init__(self, gen: Any) -> None:
        self.gen = gen
        task = TASK_IDS[gen.task]
        m = int(gen.m)
        n_free = {0: 1, 1: 1, 2: 3}[task]
        self.ri = np.array(
            [task, _MODES[gen.mode], _FREE_MODES[gen.free_coordinate], m, n_free], dtype=np.int64
        )
        arrays = _trajectory_arrays(gen.trajectory)
        self.use_sampler = arrays is not None
        if arrays is None:
            arrays = (np.zeros(1), np.zeros((1, 6, 6)), np.zeros((2, 3, 6)), 0.0)
        self.tb: np.ndarray = arrays[0]
        self.tc: np.ndarray = arrays[1]
        self.tse: np.ndarray = arrays[2]
        dur = arrays[3]
        self.rf = np.zeros(2 + 5)
        self.rf[0] = gen.tool_length
        self.rf[1] = dur
        self.rf[2 : 2 + m] = gen.clik_gain
        self.rs = np.zeros(_ref.STATE)
        self.fl = np.array([1 if self.use_sampler else 0, 0, 0], dtype=np.int64)
        self.buf = np.zeros(_ref.BUF)
        self.m = m
        self.n_free = n_free
        self.owned = False  # True when rs holds the generator's latest state

    # --- state transfer -------------------------------------------------------------
    def pack(self) -> None:
        g, L = self.gen, _ref.STATE_LAYOUT
        view = lambda f: L.view(self.rs, f)  # noqa: E731 - a writable view of one field
        view("Q")[:] = g._q
        view("QD0")[:] = g._qd0
        view("QDD0")[:] = g._qdd0
        view("QD")[:] = g._qd
        view("QDD")[:] = g._qdd
        view("FREE_HOLD")[: self.n_free] = g._free_hold
        view("FREE_PREV")[: self.n_free] = g._free_prev
        view("JC_VALID")[:] = 0.0  # no cached Jacobian for a state from the numpy path
        self.owned = True

    def q_copy(self) -> np.ndarray:
        """A copy of the packed state's joint reference q_d (rad)."""
        return _ref.STATE_LAYOUT.view(self.rs, "Q").copy()

    def unpack(self) -> None:
        if not self.owned:
            return
        g, L = self.gen, _ref.STATE_LAYOUT
        view = lambda f: L.view(self.rs, f).copy()  # noqa: E731 - a copy of one field
        g._q = view("Q")
        g._qd0 = view("QD0")
        g._qdd0 = view("QDD0")
        g._qd = view("QD")
        g._qdd = view("QDD")
        g._free_hold = view("FREE_HOLD")[: self.n_free]
        g._free_prev = view("FREE_PREV")[: self.n_free]
        self.owned = False

    # --- step -----------------------------------------------------------------------
    def prepare(self, t: float, qs: np.ndarray | None, qs_ddot: np.ndarray | None = None) -> None:
        """Fill the inputs of one step (samples when the trajectory is not compiled, qs,
        qs_ddot)."""
        if not self.owned:
            self.pack()
        buf, fl = self.buf, self.fl
        if not self.use_sampler:
            x, xd, xdd, free = self.gen._sample_full(t)
            m = self.m
            buf[0:m] = x
            buf[6 : 6 + m] = xd
            buf[12 : 12 + m] = xdd
            if free is not None:
                buf[18 : 18 + len(free)] = free
            fl[1] = 0 if free is None else 1
        if qs is None:
            fl[2] = 0
        else:
            fl[2] = 1
            buf[21:27] = qs
        if qs_ddot is None:
            buf[_ref.O_QSD : _ref.O_QSD + 6] = 0.0
        else:
            buf[_ref.O_QSD : _ref.O_QSD + 6] = qs_ddot

    def step(self, t: float, h: float) -> int:
        return int(
            _ref.ref_step(
                t, h, self.ri, self.rf, self.rs, self.tb, self.tc, self.tse, self.fl, self.buf
            )
        )

    def outputs(self) -> tuple[np.ndarray, ...]:
        """(X_d, Xd_dot, Xdd_d, q_d, qd_d, qdd_d), fresh arrays."""
        b, m = self.buf[27:60].copy(), self.m  # one copy; the six results are views of it
        return (b[0:m], b[5 : 5 + m], b[10 : 10 + m], b[15:21], b[21:27], b[27:33])
