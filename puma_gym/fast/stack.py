"""Compiled path of :class:`puma_gym.control.stack.ControlStack` (``backend="compiled"``, the
default): one kernel call per control step for the avoidance velocity, the joint reference,
the controller and the avoidance torque (CASIF included: :mod:`puma_gym.fast._casif`). Pieces
without a compiled kernel (a custom model or avoidance subclass) run their numpy code around
the kernel; any error a kernel reports is re-run on
the numpy path, which raises it (or, if it succeeds, is used).
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np

from puma_gym.control.base import Reference, StackOutput
from puma_gym.fast import _stack
from puma_gym.fast._kin import TASK_IDS, TASK_M
from puma_gym.fast.pieces import (
    CTRL_CASIF,
    CTRL_NONE,
    CTRL_SMC,
    AvoidancePack,
    ControllerPack,
    controller_theta,
)

__all__ = ["StackKernel"]

_NO_EXTRA = np.zeros(12)


class StackKernel:
    """Packed pieces of one ControlStack; rebuilt when one of its objects is replaced."""

    def __init__(self, stack: Any) -> None:
        self.stack = stack
        self.controller = stack.controller
        self.avoidance = stack.avoidance
        self.reference = stack.reference
        self.reference.fast = True
        self.rk = self.reference._fast
        self.cpack = ControllerPack(stack.controller)
        self.apack = AvoidancePack(stack.avoidance)
        self.stask = TASK_IDS[stack.task]
        self.sm = int(TASK_M[self.stask])
        self.ct_l6 = float(getattr(self.cpack, "tool_length", 0.0))
        self.out = np.zeros(_stack.OUT)
        self._ws = np.empty(_stack.STACK_WS)  # the kernel's scratch (no allocation per step)
        self.rm = int(self.reference.m)
        self.started = False
        # packed small arrays (see _stack.stack_step_packed); the writable ones are views
        rk, cp, ap = self.rk, self.cpack, self.apack
        ii, ff = pack_stack(stack, rk, cp, ap, self.stask, self.sm, self.ct_l6)
        rk.fl = _stack.II_LAYOUT.view(ii, "FL")  # prepare() and the kernel write the flags here
        self.ii, self.ff = ii, ff
        self.sflags = _stack.II_LAYOUT.view(ii, "SFLAGS")
        self._extra = np.zeros(12)  # the kernel's extra input (velocity 0:6, rate 6:12)

    def __setstate__(self, state: dict[str, Any]) -> None:
        # pickle copies views as separate arrays: re-point the flag views at ``ii`` (the
        # kernel reads the flags there; step() and the reference's prepare() write them)
        self.__dict__.update(state)
        self.sflags = _stack.II_LAYOUT.view(self.ii, "SFLAGS")
        self.rk.fl = _stack.II_LAYOUT.view(self.ii, "FL")

    def current(self) -> bool:
        s = self.stack
        return (
            s.controller is self.controller
            and s.avoidance is self.avoidance
            and s.reference is self.reference
            and self.reference._fast is self.rk
            and self.cpack.current()
        )

    def set_obstacle_centre(self, centre: Any) -> None:
        """The avoidance's obstacle centre (m, base frame) in the packed parameters (the
        first 3 of ``AP``, as :class:`~puma_gym.fast.pieces.AvoidancePack` packs it)."""
        c = np.asarray(centre, dtype=np.float64)
        self.apack.ap[0:3] = c
        _stack.FF_LAYOUT.view(self.ff, "AP")[0:3] = c

    def null_space_velocity(self, q: Any, z: Any) -> np.ndarray | None:
        """(I - J+ J) z at q (the stack's task), or None to ask for the numpy path."""
        qv = _joint(q, "q")
        zv = np.ascontiguousarray(z, dtype=np.float64)
        if zv.shape != (6,):
            return None
        out = np.empty(6)
        st = _stack.null_space_velocity(qv, float(self.stack.tool_length), self.stask, self.sm,
                                        zv, out)
        return out if st == 0 else None

    def step(
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        dt: float,
        extra: np.ndarray | None,
        lean: bool | Literal["raw"] = False,
        extra_rate: np.ndarray | None = None,
    ) -> Any:
        """One control step; returns a StackOutput (``lean``: only tau_cmd; ``lean="raw"``:
        a private copy of the kernel's output vector, whose StackOutput :meth:`output_of`
        makes, or a StackOutput where the step needed numpy pieces), or None to ask for the
        numpy path. ``extra`` (rad/s) and ``extra_rate`` (rad/s^2): the extra self-motion
        velocity and its derivative (ControlStack.step)."""
        gen = self.reference
        ctrl = self.controller
        ck = self.cpack.kind
        if (ck != CTRL_NONE and not ctrl._ready) or not gen._ready:
            return None  # the numpy path raises its own "before reset" error
        t = float(t)
        step_dt = float(dt)
        if not (math.isfinite(t) and math.isfinite(step_dt) and step_dt > 0.0):
            return None
        t_prev = gen._t
        if t_prev is None:
            if abs(t) > 1e-12:
                return None
            h = 0.0
        else:
            h = t - t_prev
            if h < -1e-12:
                return None
            if h < 0.0:
                h = 0.0
        qv = _joint(q, "q")
        qdv = _joint(qd, "qd")
        sf = self.sflags
        sf[0] = 1 if self.started else 0
        ex = _NO_EXTRA
        ak = self.apack.kind
        py_velocity = ak < 0 and self.avoidance.kind == "velocity"
        if extra is not None or extra_rate is not None:
            ex = self._extra
            ex[:] = 0.0
            if extra is not None:  # (6,) finite, else a ValueError naming it
                ex[0:6] = _joint(extra, "extra_self_motion")
            if extra_rate is not None:
                ex[6:12] = _joint(extra_rate, "extra_self_motion_rate")
        if py_velocity:
            from puma_gym.robot.kinematics import task_jacobian

            q_ref = gen.q_d if self.started else qv
            st_ = self.stack
            v = np.asarray(
                self.avoidance.velocity(q_ref, task_jacobian(q_ref, st_.task, st_.tool_length))
            )
            if ex is _NO_EXTRA:
                ex = self._extra
                ex[6:12] = 0.0
                ex[0:6] = v
            else:
                ex[0:6] += v
        sf[1] = 0 if ex is _NO_EXTRA else 1
        rk = self.rk
        if not rk.owned:
            rk.pack()
        if not rk.use_sampler:
            rk.prepare(t, None)
        out = self.out
        st = _stack.stack_step_packed_w(
            t, h, step_dt, qv, qdv, ex, self.ii, self.ff, rk.rs, rk.buf,
            _adaptive_state(ctrl, ck),
            rk.tb, rk.tc, rk.tse, out, self._ws,
        )
        if 0 < st < 30:
            return None
        gen._t = t
        self.started = True
        O = _stack.O  # noqa: N806 (the output layout's offsets)
        if lean and st == 0 and ck != CTRL_NONE and ak >= 0:
            r = out.copy() if lean == "raw" else out[0 : O.X_D].copy()
            if ck == CTRL_SMC:
                ctrl.last_S = r[O.S : O.S + 6]
            elif ck == CTRL_CASIF:
                ctrl.last_s = r[O.S : O.S + 6]
            return r if lean == "raw" else r[O.TAU_CMD : O.TAU_CMD + 6]
        r = out.copy()  # one copy; every result below is a view of it
        ref = self._reference_of(r, t)
        if st != 0 or ck == CTRL_NONE or ak < 0:
            if st != 0 or ck == CTRL_NONE:
                tau_task = np.asarray(ctrl.compute(qv, qdv, ref, dt), dtype=np.float64)
            else:
                tau_task = r[O.TAU_TASK : O.TAU_TASK + 6]
            if ak < 0:
                av = self.avoidance
                tau_avoid = (
                    np.asarray(av.torque(qv, qdv), dtype=np.float64)
                    if av.kind == "torque" else np.zeros(6)
                )
            else:
                tau_avoid = r[O.TAU_AVOID : O.TAU_AVOID + 6]
            tau_cmd = tau_task + tau_avoid
        else:
            tau_cmd = r[O.TAU_CMD : O.TAU_CMD + 6]
            tau_task = r[O.TAU_TASK : O.TAU_TASK + 6]
            tau_avoid = r[O.TAU_AVOID : O.TAU_AVOID + 6]
        if ck == CTRL_SMC and st == 0:
            ctrl.last_S = r[O.S : O.S + 6]
        elif ck == CTRL_CASIF and st == 0:
            ctrl.last_s = r[O.S : O.S + 6]
        if lean is True:
            return tau_cmd
        return StackOutput(tau_cmd, tau_task, tau_avoid, r[O.QS_DOT : O.QS_DOT + 6], ref)

    def _reference_of(self, r: np.ndarray, t: float) -> Reference:
        """The Reference at time ``t`` (s) in output vector ``r`` (views of it)."""
        O, m = _stack.O, self.rm  # noqa: N806
        return Reference(
            t,
            r[O.X_D : O.X_D + m],
            r[O.XD_DOT : O.XD_DOT + m],
            r[O.XDD_D : O.XDD_D + m],
            r[O.Q_D : O.Q_D + 6],
            r[O.QD_D : O.QD_D + 6],
            r[O.QDD_D : O.QDD_D + 6],
        )

    @staticmethod
    def tau_cmd_of(r: np.ndarray) -> np.ndarray:
        """The commanded torque (N m) in output vector ``r`` (a view of it)."""
        O = _stack.O  # noqa: N806
        return r[O.TAU_CMD : O.TAU_CMD + 6]

    def output_of(self, r: np.ndarray, t: float) -> StackOutput:
        """The StackOutput of a step that returned ``r`` (``step(.., lean="raw")`` at time
        ``t``, s) when that step ran entirely in the kernel: the same arrays (views of r)
        that the step would have returned."""
        O = _stack.O  # noqa: N806
        return StackOutput(
            r[O.TAU_CMD : O.TAU_CMD + 6],
            r[O.TAU_TASK : O.TAU_TASK + 6],
            r[O.TAU_AVOID : O.TAU_AVOID + 6],
            r[O.QS_DOT : O.QS_DOT + 6],
            self._reference_of(r, t),
        )


def pack_stack(
    stack: Any, rk: Any, cp: ControllerPack, ap: AvoidancePack, stask: int, sm: int, ct_l6: float
) -> tuple[np.ndarray, np.ndarray]:
    """The int64 (``_stack.II_LAYOUT``) and float64 (``_stack.FF_LAYOUT``) parameter packs
    of one stack: its reference kernel ``rk``, controller and avoidance packs."""
    il, fl = _stack.II_LAYOUT, _stack.FF_LAYOUT
    ii = il.zeros(np.int64)
    same_l6 = float(stack.tool_length) == float(stack.reference.tool_length)
    il.view(ii, "SFLAGS")[2] = 1 if same_l6 else 0
    ii[il.at.STASK], ii[il.at.SM], ii[il.at.CK], ii[il.at.AK] = stask, sm, cp.kind, ap.kind
    for name, value in (("RI", rk.ri), ("FL", rk.fl), ("CI", cp.ci)):
        il.view(ii, name)[:] = value  # a wrong-sized piece raises here (broadcast error)
    ff = fl.zeros()
    ff[fl.at.CT_L6] = ct_l6
    for name, value in (("RF", rk.rf), ("CP", cp.cp), ("MP", cp.mp), ("AP", ap.ap)):
        fl.view(ff, name)[:] = value
    return ii, ff


_F64 = np.dtype(np.float64)


def _joint(x: Any, name: str) -> np.ndarray:
    """as_joint_vector with a fast path for a finite float64 (6,) array (no copy; a
    strided one is made contiguous). Its tests are ordered cheapest first (the dtype by
    identity: any other float64 dtype object takes the exact test below); a finite sum
    of the Python floats proves every entry finite (no numpy call, no overflow warning;
    a non-finite sum, also of huge finite entries, goes to the exact test)."""
    if type(x) is np.ndarray and x.shape == (6,) and (x.dtype is _F64 or x.dtype == _F64):
        if math.isfinite(sum(x.tolist())):
            return x if x.flags.c_contiguous else np.ascontiguousarray(x)
    from puma_gym.robot.kinematics import as_joint_vector

    return as_joint_vector(x, name)


_stack_theta = np.zeros((6, 5))


def _adaptive_state(ctrl: Any, ck: int) -> np.ndarray:
    """The array the kernel updates in place as the controller's adaptive state."""
    if ck == CTRL_SMC:
        return controller_theta(ctrl)
    if ck == CTRL_CASIF:
        return ctrl.kernel_state  # (6, W), shared with the numpy CASIF (its views)
    return _stack_theta
