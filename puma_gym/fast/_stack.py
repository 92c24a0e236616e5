"""The fused compiled control step: avoidance velocity + reference + controller + avoidance torque.

``out`` (float64, layout :data:`OUT_LAYOUT`): tau_cmd, tau_task, tau_avoid, qs_dot, S, and
the reference outputs (``buf[27:60]``): X_d, Xd_dot, Xdd_d (5 slots each, m used), q_d,
qd_d, qdd_d. The packed parameters of :func:`stack_step_packed` follow :data:`II_LAYOUT`
(int64) and :data:`FF_LAYOUT` (float64); :mod:`puma_gym.fast.stack` and
:mod:`puma_gym.fast.batch` fill them by the same names.
Status: 0 ok; 10 + code: the avoidance velocity failed (nothing committed); 20 + code: the
reference failed (nothing committed); 30 + code: the controller failed (the reference
step *is* committed, its outputs are in ``buf``). ``ck`` 0 (or ``ak`` < 0) means that piece
is left to numpy by the caller.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from puma_gym.fast._avoid import (
    KIND_FORCES,
    KIND_TORQUES,
    KIND_VELOCITY,
    VELOCITY_WS,
    forces_torque,
    torques_torque,
    velocity_w,
)
from puma_gym.fast._casif import CASIF_WS, casif_compute_w
from puma_gym.fast._ctrl import MP_SIZE, SMC_WS, ct_compute, smc_compute_w
from puma_gym.fast._kin import OK, TASK_JAC_WS, fk, jjt_chol, null_project_w, task_jacobian_w
from puma_gym.fast._ref import (
    O_Q,
    O_QD,
    O_QDD,
    O_QS,
    O_QSD,
    O_XD,
    O_XDD,
    O_XDDD,
    REF_WS,
    RS,
    ref_core_w,
)
from puma_gym.fast.layout import Layout

OUT_LAYOUT = Layout("Out", [
    ("TAU_CMD", 6), ("TAU_TASK", 6), ("TAU_AVOID", 6), ("QS_DOT", 6), ("S", 6),
    ("X_D", 5), ("XD_DOT", 5), ("XDD_D", 5), ("Q_D", 6), ("QD_D", 6), ("QDD_D", 6),
])
O = OUT_LAYOUT.at
OUT = OUT_LAYOUT.size
II_LAYOUT = Layout("II", [
    ("SFLAGS", 3),  # has_qref (started), has_extra, same_l6
    ("STASK", 1), ("SM", 1),  # the stack's task id and its dimension m
    ("CK", 1), ("AK", 1),  # controller kind (pieces.CTRL_*), avoidance kind (_avoid.KIND_*)
    ("RI", 5), ("FL", 3),  # the reference's ints and flags (_ref)
    ("CI", 8),  # the controller's ints (_ctrl)
])
II = II_LAYOUT.at
FF_LAYOUT = Layout("FF", [
    ("CT_L6", 1),  # computed torque's tool length (m)
    ("RF", 7),  # the reference's floats (_ref)
    ("CP", 40), ("MP", MP_SIZE),  # the controller's gains and nominal model (_ctrl)
    ("AP", 20),  # the avoidance's parameters (_avoid)
])
FF = FF_LAYOUT.at


STACK_WS = max(30 + 128 + max(TASK_JAC_WS, VELOCITY_WS), REF_WS, SMC_WS, CASIF_WS)
"""Scratch floats :func:`stack_step_w` needs: the pieces run one after the other, each from
the scratch's start (the avoidance velocity's J and frames, the reference's, the law's)."""
NULL_VELOCITY_WS = 128 + 30 + 25 + max(TASK_JAC_WS, 17)
"""Scratch floats :func:`null_space_velocity_w` needs."""


@njit(cache=True)
def stack_step(
    t, h, q, qd, dt, sflags, extra, stask, sm,
    ri, rf, rs, tb, tc, tse, fl, buf,
    ck, cp, ci, mp, theta, ct_l6,
    ak, ap, out,
):
    """:func:`stack_step_w` with a scratch of its own."""
    return stack_step_w(
        t, h, q, qd, dt, sflags, extra, stask, sm, ri, rf, rs, tb, tc, tse, fl, buf,
        ck, cp, ci, mp, theta, ct_l6, ak, ap, out, np.empty(STACK_WS),
    )


@njit(cache=True)
def stack_step_w(
    t, h, q, qd, dt, sflags, extra, stask, sm,
    ri, rf, rs, tb, tc, tse, fl, buf,
    ck, cp, ci, mp, theta, ct_l6,
    ak, ap, out, ws,
):
    """sflags: [has_qref (use the reference's q as q_ref), has_extra, same_l6 (the stack's
    tool length is the reference's: the cached J(q_d) may be used)]; ``extra`` (12,): the
    extra self-motion velocity 0:6 (rad/s) and its time derivative 6:12 (rad/s^2, read
    only by a clik reference), used when has_extra. ``ws``: scratch, >= STACK_WS floats."""
    for j in range(OUT):
        out[j] = 0.0
    qs = out[O.QS_DOT:O.QS_DOT + 6]
    if ak == KIND_VELOCITY:
        qref = rs[RS.Q:RS.Q + 6] if sflags[0] != 0 else q
        J = ws[0 : 6 * sm].reshape((sm, 6))
        if sflags[0] != 0 and rs[RS.JC_VALID] == 1.0 and stask == ri[0] and sflags[2] != 0:
            # J(q_d) of the previous reference step: the same numbers task_jacobian gives
            for k in range(sm):
                for j in range(6):
                    J[k, j] = rs[RS.JC + 6 * k + j]
        else:
            fr = ws[30:158].reshape((8, 4, 4))
            fk(qref, rf[0], fr)
            st = task_jacobian_w(fr, stask, J, ws[158:])
            if st != OK:
                return 10 + st
        st = velocity_w(qref, J, sm, ap, qs, ws[158:])
        if st != OK:
            return 10 + st
    if sflags[1] != 0:
        for j in range(6):
            qs[j] = qs[j] + extra[j]
            buf[O_QSD + j] = extra[6 + j]
    else:
        for j in range(6):
            buf[O_QSD + j] = 0.0
    any_qs = False
    for j in range(6):
        buf[O_QS + j] = qs[j]
        if qs[j] != 0.0:
            any_qs = True
    fl[2] = 1 if any_qs else 0
    st = ref_core_w(t, h, ri, rf, rs, tb, tc, tse, fl, buf, ws)
    if st != OK:
        return 20 + st
    for j in range(O.SIZE - O.X_D):
        out[O.X_D + j] = buf[O_XD + j]
    tau = out[O.TAU_TASK:O.TAU_TASK + 6]
    m = ri[3]
    if ck == 1:
        st = smc_compute_w(
            q, qd, buf[O_Q:O_Q + 6], buf[O_QD:O_QD + 6], buf[O_QDD:O_QDD + 6], dt,
            cp, ci, mp, theta, tau, out[O.S:O.S + 6], ws,
        )
        if st != OK:
            return 30 + st
    elif ck == 2:
        st = ct_compute(
            q, qd, buf[O_XD:O_XD + m], buf[O_XDD:O_XDD + m], buf[O_XDDD:O_XDDD + m],
            buf[O_QD:O_QD + 6], ct_l6, cp, ci, mp, tau,
        )
        if st != OK:
            return 30 + st
    elif ck == 3:  # CASIF (pieces.CTRL_CASIF): ``theta`` is its (6, W) kernel_state
        st = casif_compute_w(
            q, qd, buf[O_Q:O_Q + 6], buf[O_QD:O_QD + 6], dt, ci, theta, tau, out[O.S:O.S + 6],
            ws,
        )
        if st != OK:
            return 30 + st
    tav = out[O.TAU_AVOID:O.TAU_AVOID + 6]
    if ak == KIND_FORCES:
        forces_torque(q, ap, tav)
    elif ak == KIND_TORQUES:
        torques_torque(q, ap, tav)
    for j in range(6):
        out[O.TAU_CMD + j] = tau[j] + tav[j]
    return OK


@njit(cache=True)
def stack_step_packed(t, h, dt, q, qd, extra, ii, ff, rs, buf, theta, tb, tc, tse, out):
    """:func:`stack_step_packed_w` with a scratch of its own."""
    return stack_step_packed_w(t, h, dt, q, qd, extra, ii, ff, rs, buf, theta, tb, tc, tse,
                               out, np.empty(STACK_WS))


@njit(cache=True)
def stack_step_packed_w(t, h, dt, q, qd, extra, ii, ff, rs, buf, theta, tb, tc, tse, out, ws):
    """:func:`stack_step_w` with its small parameter arrays packed (fewer arguments to box):
    ``ii`` int64 of :data:`II_LAYOUT`, ``ff`` float64 of :data:`FF_LAYOUT`; ``ws`` the
    scratch (>= STACK_WS floats)."""
    return stack_step_w(
        t, h, q, qd, dt, ii[II.SFLAGS:II.SFLAGS + 3], extra, ii[II.STASK], ii[II.SM],
        ii[II.RI:II.RI + 5], ff[FF.RF:FF.RF + 7], rs, tb, tc, tse, ii[II.FL:II.FL + 3], buf,
        ii[II.CK], ff[FF.CP:FF.CP + 40], ii[II.CI:II.CI + 8], ff[FF.MP:FF.MP + MP_SIZE], theta,
        ff[FF.CT_L6], ii[II.AK], ff[FF.AP:FF.AP + 20], out, ws,
    )


@njit(cache=True)
def null_space_velocity(q, l6, task, m, z, out):
    """ControlStack.null_space_velocity: (I - J+ J) z with J the task Jacobian at q; status."""
    return null_space_velocity_w(q, l6, task, m, z, out, np.empty(NULL_VELOCITY_WS))


@njit(cache=True)
def null_space_velocity_w(q, l6, task, m, z, out, ws):
    """:func:`null_space_velocity` with its temporaries in ``ws`` (>= NULL_VELOCITY_WS)."""
    fr = ws[0:128].reshape((8, 4, 4))
    fk(q, l6, fr)
    J = ws[128 : 128 + 6 * m].reshape((m, 6))
    sub = ws[183:]
    st = task_jacobian_w(fr, task, J, sub)
    if st != OK:
        return st
    L = ws[158 : 158 + m * m].reshape((m, m))
    st = jjt_chol(J, m, L)
    if st != OK:
        return st
    null_project_w(J, L, m, z, out, sub)
    return OK
