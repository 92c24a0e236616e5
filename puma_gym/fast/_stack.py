"""The fused compiled control step: avoidance velocity + reference + controller + avoidance torque.

``out`` (float64, 63): tau_cmd 0:6, tau_task 6:12, tau_avoid 12:18, qs_dot 18:24, S 24:30,
and the reference outputs (buf[27:60]) at 30:63: X_d 30:35, Xd_dot 35:40, Xdd_d 40:45,
q_d 45:51, qd_d 51:57, qdd_d 57:63.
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
    forces_torque,
    torques_torque,
    velocity,
)
from puma_gym.fast._ctrl import ct_compute, smc_compute
from puma_gym.fast._kin import OK, fk, jjt_chol, null_project, task_jacobian
from puma_gym.fast._ref import (
    O_JC,
    O_Q,
    O_QD,
    O_QDD,
    O_QS,
    O_QSD,
    O_XD,
    O_XDD,
    O_XDDD,
    ref_core,
)

OUT = 63


@njit(cache=True)
def stack_step(
    t, h, q, qd, dt, sflags, extra, stask, sm,
    ri, rf, rs, tb, tc, tse, fl, buf,
    ck, cp, ci, mp, theta, ct_l6,
    ak, ap, out,
):
    """sflags: [has_qref (use the reference's q as q_ref), has_extra, same_l6 (the stack's
    tool length is the reference's: the cached J(q_d) may be used)]; ``extra`` (12,): the
    extra self-motion velocity 0:6 (rad/s) and its time derivative 6:12 (rad/s^2, read
    only by a clik reference), used when has_extra."""
    for j in range(OUT):
        out[j] = 0.0
    qs = out[18:24]
    if ak == KIND_VELOCITY:
        qref = rs[0:6] if sflags[0] != 0 else q
        J = np.empty((sm, 6))
        if sflags[0] != 0 and rs[66] == 1.0 and stask == ri[0] and sflags[2] != 0:
            # J(q_d) of the previous reference step: the same numbers task_jacobian gives
            for k in range(sm):
                for j in range(6):
                    J[k, j] = rs[O_JC + 6 * k + j]
        else:
            fr = np.empty((8, 4, 4))
            fk(qref, rf[0], fr)
            st = task_jacobian(fr, stask, J)
            if st != OK:
                return 10 + st
        st = velocity(qref, J, sm, ap, qs)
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
    st = ref_core(t, h, ri, rf, rs, tb, tc, tse, fl, buf)
    if st != OK:
        return 20 + st
    for j in range(33):
        out[30 + j] = buf[27 + j]
    tau = out[6:12]
    m = ri[3]
    if ck == 1:
        st = smc_compute(
            q, qd, buf[O_Q:O_Q + 6], buf[O_QD:O_QD + 6], buf[O_QDD:O_QDD + 6], dt,
            cp, ci, mp, theta, tau, out[24:30],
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
    tav = out[12:18]
    if ak == KIND_FORCES:
        forces_torque(q, ap, tav)
    elif ak == KIND_TORQUES:
        torques_torque(q, ap, tav)
    for j in range(6):
        out[j] = tau[j] + tav[j]
    return OK


@njit(cache=True)
def stack_step_packed(t, h, dt, q, qd, extra, ii, ff, rs, buf, theta, tb, tc, tse, out):
    """:func:`stack_step` with its small parameter arrays packed (fewer arguments to box).

    ii (int64): sflags 0:3, stask 3, sm 4, ck 5, ak 6, ri 7:12, fl 12:15, ci 15:23;
    ff (float64): ct_l6 0, rf 1:8, cp 8:48, mp 48:55, ap 55:75.
    """
    return stack_step(
        t, h, q, qd, dt, ii[0:3], extra, ii[3], ii[4],
        ii[7:12], ff[1:8], rs, tb, tc, tse, ii[12:15], buf,
        ii[5], ff[8:48], ii[15:23], ff[48:55], theta, ff[0],
        ii[6], ff[55:75], out,
    )


@njit(cache=True)
def null_space_velocity(q, l6, task, m, z, out):
    """ControlStack.null_space_velocity: (I - J+ J) z with J the task Jacobian at q; status."""
    fr = np.empty((8, 4, 4))
    fk(q, l6, fr)
    J = np.empty((m, 6))
    st = task_jacobian(fr, task, J)
    if st != OK:
        return st
    L = np.empty((m, m))
    st = jjt_chol(J, m, L)
    if st != OK:
        return st
    null_project(J, L, m, z, out)
    return OK
