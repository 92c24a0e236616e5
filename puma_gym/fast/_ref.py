"""Compiled joint-reference generation (baselines.reference, thesis and CLIK modes).

Packed arrays (built by :mod:`puma_gym.fast.reference`):

* ``ri`` int64: [task, mode (0 thesis, 1 clik), free_mode (0 min_norm, 1 hold,
  2 trajectory), m, n_free]
* ``rf`` float64: [l6, duration, K_0 .. K_{m-1}]
* ``rs`` float64 state, :data:`STATE_LAYOUT` (67): q, qd0, qdd0 (the thesis mode's
  integrator state), qd, qdd (CLIK mode), free_hold, free_prev, and a cache of the task
  Jacobian at q (``JC``, valid when ``rs[RS.JC_VALID] == 1``; the stack's avoidance
  velocity reads it at q_ref = q_d)
* trajectory: ``tb`` breaks (nb,), ``tc`` coefficients (nb, 6, 6), ``tse`` (2, 3, 6) the
  start and end (x, v, a) held outside [0, duration]
* ``fl`` int64 flags: [use_sampler, has_free_in, has_qs]
* ``buf`` float64 (70): in 0:6 x, 6:12 v, 12:18 a (samples, when not use_sampler), 18:21
  free_in, 21:27 qs; out 27:32 X_d, 32:37 Xd_dot, 37:42 Xdd_d, 42:48 q_d, 48:54 qd_d,
  54:60 qdd_d; in 64:70 qs_ddot (clik mode: N qs_ddot is added to qdd_d; the caller writes
  it before every step, zeros when it has none)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from puma_gym.fast._kin import (
    OK,
    TASK_JAC_WS,
    chol_solve,
    euler_fr,
    fk,
    ik_continuous_w,
    jjt_chol,
    null_project_w,
    pinv_apply_w,
    task_coordinates,
    task_error,
    task_jacobian_at_w,
    task_jacobian_w,
    task_pose,
    task_state_w,
)
from puma_gym.fast.layout import Layout

_JDOT_FD_STEP = 1e-6
BUF = 70
O_X, O_V, O_A, O_FREE, O_QS = 0, 6, 12, 18, 21
O_XD, O_XDD, O_XDDD, O_Q, O_QD, O_QDD = 27, 32, 37, 42, 48, 54
O_QSD = 64
STATE_LAYOUT = Layout("RefState", [
    ("Q", 6), ("QD0", 6), ("QDD0", 6),  # thesis mode: q_d and the rates it was integrated with
    ("QD", 6), ("QDD", 6),  # CLIK mode: qd_d, qdd_d of the last step
    ("FREE_HOLD", 3), ("FREE_PREV", 3),  # the free task coordinates held / last seen
    ("JC", 30),  # task Jacobian at Q (m x 6, row-major, m <= 5)
    ("JC_VALID", 1),  # 1.0 if JC belongs to Q
])  # fmt: skip
RS = STATE_LAYOUT.at
STATE = STATE_LAYOUT.size
WS = 341  # ref_core's own temporaries
_JDOT_WS = 200 + TASK_JAC_WS  # _jdot_t_y_w: qp, qm, fr, jp, jm, then task_jacobian_w's
_NULL_WS = 27 + _JDOT_WS  # _null_term_w: y, z, jz, tmp, pinv's y, then _jdot_t_y_w's
REF_WS = WS + _NULL_WS
"""Scratch floats :func:`ref_core_w` needs (its own, then the largest of its callees':
they run one after the other, each from ``ws[WS:]``)."""
O_JC = int(RS.JC)  # the stack reads the cached Jacobian at this offset


@njit(cache=True)
def traj_sample(tb, tc, tse, dur, t, buf):
    """Trajectory.sample(t) into buf[0:18] (full pose x, v, a)."""
    if not t < dur:
        for r in range(3):
            for c in range(6):
                buf[6 * r + c] = tse[1, r, c]
        return
    if t <= 0.0:
        for r in range(3):
            for c in range(6):
                buf[6 * r + c] = tse[0, r, c]
        return
    k = np.searchsorted(tb, t, side="right") - 1
    s = t - tb[k]
    s2 = s * s
    s3 = s2 * s
    b0 = (1.0, s, s2, s3, s3 * s, s3 * s2)
    b1 = (0.0, 1.0, 2.0 * s, 3.0 * s2, 4.0 * s3, 5.0 * s3 * s)
    b2 = (0.0, 0.0, 2.0, 6.0 * s, 12.0 * s2, 20.0 * s3)
    for c in range(6):
        x = 0.0
        v = 0.0
        a = 0.0
        for p in range(6):
            cc = tc[k, p, c]
            x += b0[p] * cc
            v += b1[p] * cc
            a += b2[p] * cc
        buf[c] = x
        buf[6 + c] = v
        buf[12 + c] = a


@njit(cache=True)
def _pose_index(task, k):
    """_POSE_INDEX: task coordinate k within a full pose (x, y, z, alpha, beta, gamma)."""
    if task == 1 and k >= 3:
        return k + 1
    return k


@njit(cache=True)
def _free_euler(task, k):
    """_FREE_EULER: thesis gamma, vertical_free alpha, position (alpha, beta, gamma)."""
    if task == 0:
        return 2
    if task == 1:
        return 0
    return k


@njit(cache=True)
def _jdot_t_y_w(q, qdot, y, task, m, l6, out, ws):
    """``Jdot(q, qdot)^T y`` by a central difference of J along qdot (temporaries in
    ``ws``, >= _JDOT_WS floats)."""
    sp = 0.0
    for j in range(6):
        sp += qdot[j] * qdot[j]
    speed = math.sqrt(sp)
    for j in range(6):
        out[j] = 0.0
    if speed == 0.0:
        return OK
    h = _JDOT_FD_STEP / speed
    qp = ws[0:6]
    qm = ws[6:12]
    for j in range(6):
        qp[j] = q[j] + h * qdot[j]
        qm[j] = q[j] - h * qdot[j]
    fr = ws[12:140].reshape((8, 4, 4))
    jp = ws[140 : 140 + 6 * m].reshape((m, 6))
    jm = ws[170 : 170 + 6 * m].reshape((m, 6))
    sub = ws[200:]
    fk(qp, l6, fr)
    st = task_jacobian_w(fr, task, jp, sub)
    if st != OK:
        return st
    fk(qm, l6, fr)
    st = task_jacobian_w(fr, task, jm, sub)
    if st != OK:
        return st
    for j in range(6):
        s = 0.0
        for k in range(m):
            s += (jp[k, j] - jm[k, j]) / (2.0 * h) * y[k]
        out[j] = s
    return OK


@njit(cache=True)
def _null_term_w(q, qdot, J, L, m, r, task, l6, out, ws):
    """``N Jdot^T (J J^T)^-1 r`` (zero for the thesis task); temporaries in ``ws`` (>=
    _NULL_WS floats)."""
    for j in range(6):
        out[j] = 0.0
    if task == 0:
        return OK
    y = ws[0:m]
    chol_solve(L, m, r, y)
    z = ws[5:11]
    st = _jdot_t_y_w(q, qdot, y, task, m, l6, z, ws[27:])
    if st != OK:
        return st
    jz = ws[11 : 11 + m]
    for k in range(m):
        s = 0.0
        for j in range(6):
            s += J[k, j] * z[j]
        jz[k] = s
    tmp = ws[16:22]
    pinv_apply_w(J, L, m, jz, tmp, ws[22:27])
    for j in range(6):
        out[j] = z[j] - tmp[j]
    return OK


@njit(cache=True)
def _cache_jacobian(rs, J, m):
    for k in range(m):
        for j in range(6):
            rs[RS.JC + 6 * k + j] = J[k, j]
    rs[RS.JC_VALID] = 1.0


@njit(cache=True)
def ref_core(t, h, ri, rf, rs, tb, tc, tse, fl, buf):
    """One JointReferenceGenerator step (state committed only on success); status."""
    return ref_core_w(t, h, ri, rf, rs, tb, tc, tse, fl, buf, np.empty(REF_WS))


@njit(cache=True)
def ref_core_w(t, h, ri, rf, rs, tb, tc, tse, fl, buf, scratch):
    """:func:`ref_core` with every temporary in ``scratch`` (>= REF_WS floats)."""
    task = ri[0]
    mode = ri[1]
    fmode = ri[2]
    m = ri[3]
    nf = ri[4]
    l6 = rf[0]
    if fl[0] != 0:
        traj_sample(tb, tc, tse, rf[1], t, buf)
    ws = scratch[0:WS]  # every temporary of the step (views below)
    sub = scratch[WS:]  # the callees' (one after the other)
    x_d = ws[0:m]
    xd_dot = ws[5 : 5 + m]
    xdd_d = ws[10 : 10 + m]
    traj_free = ws[15:18]
    if fl[0] != 0:
        for k in range(m):
            p = _pose_index(task, k)
            x_d[k] = buf[O_X + p]
            xd_dot[k] = buf[O_V + p]
            xdd_d[k] = buf[O_A + p]
        for k in range(nf):
            traj_free[k] = buf[O_X + 3 + _free_euler(task, k)]
    else:
        for k in range(m):
            x_d[k] = buf[O_X + k]
            xd_dot[k] = buf[O_V + k]
            xdd_d[k] = buf[O_A + k]
        for k in range(nf):
            traj_free[k] = buf[O_FREE + k]
    has_qs = fl[2] != 0
    qs = buf[O_QS : O_QS + 6]
    q = ws[18:24]
    fr = ws[24:152].reshape((8, 4, 4))
    J = ws[152 : 152 + 6 * m].reshape((m, 6))
    L = ws[182 : 182 + m * m].reshape((m, m))
    X = ws[207 : 207 + m]
    Xdot = ws[212 : 212 + m]
    Jt = ws[217 : 217 + 6 * m].reshape((m, 6))
    Jdq = ws[247 : 247 + m]
    rhs = ws[252 : 252 + m]
    nt = ws[257:263]
    qd_out = ws[263:269]
    qdd_out = ws[269:275]
    q_pred = ws[275:281]
    free = ws[281:284]
    phi = ws[284:287]
    T = ws[287:303].reshape((4, 4))
    qd0 = ws[303:309]
    e = ws[309:314]
    r = ws[314 : 314 + m]
    jq = ws[319 : 319 + m]
    tmp = ws[324:330]
    rn = ws[330 : 330 + m]
    nqsd = ws[335:341]
    if mode == 0:
        free_prev = rs[RS.FREE_PREV]
        if h > 0.0:
            if fmode == 0:
                c2 = 0.5 * h * h
                for j in range(6):
                    q_pred[j] = rs[RS.Q + j] + h * rs[RS.QD0 + j] + c2 * rs[RS.QDD0 + j]
                if task == 0:
                    free[0] = rs[RS.FREE_PREV]
                else:
                    fk(q_pred, l6, fr)
                    euler_fr(fr, phi)
                    for k in range(nf):
                        free[k] = phi[_free_euler(task, k)]
            elif fmode == 1:
                for j in range(6):
                    q_pred[j] = rs[RS.Q + j]
                for k in range(nf):
                    free[k] = rs[RS.FREE_HOLD + k]
            else:
                if fl[0] == 0 and fl[1] == 0:
                    return 5
                for j in range(6):
                    q_pred[j] = rs[RS.Q + j]
                for k in range(nf):
                    free[k] = traj_free[k]
            task_pose(x_d, task, free, T)
            st = ik_continuous_w(T, l6, q_pred, q, sub)
            if st != OK:
                return st
            if task == 0 and fmode == 0:
                q[5] = q_pred[5]
        else:
            for j in range(6):
                q[j] = rs[RS.Q + j]
        fk(q, l6, fr)
        if task == 0:
            euler_fr(fr, phi)
            free_prev = phi[2]
            st = task_jacobian_at_w(fr, task, phi[0], phi[1], J, sub)
        else:
            st = task_jacobian_w(fr, task, J, sub)
        if st != OK:
            return st
        st = jjt_chol(J, m, L)
        if st != OK:
            return st
        pinv_apply_w(J, L, m, xd_dot, qd0, sub)
        st = task_state_w(fr, qd0, task, X, Xdot, Jt, Jdq, sub)
        if st != OK:
            return st
        for k in range(m):
            rhs[k] = xdd_d[k] - Jdq[k]
        pinv_apply_w(J, L, m, rhs, qdd_out, sub)
        st = _null_term_w(q, qd0, J, L, m, xd_dot, task, l6, nt, sub)
        if st != OK:
            return st
        for j in range(6):
            qdd_out[j] = qdd_out[j] + nt[j]
            qd_out[j] = qd0[j] + qs[j] if has_qs else qd0[j]
        # commit
        for j in range(6):
            rs[RS.Q + j] = q[j]
            rs[RS.QD0 + j] = qd0[j]
            rs[RS.QDD0 + j] = qdd_out[j]
        if task == 0:
            rs[RS.FREE_PREV] = free_prev
        _cache_jacobian(rs, J, m)
    else:
        if h > 0.0:
            c2 = 0.5 * h * h
            for j in range(6):
                q[j] = rs[RS.Q + j] + h * rs[RS.QD + j] + c2 * rs[RS.QDD + j]
        else:
            for j in range(6):
                q[j] = rs[RS.Q + j]
        fk(q, l6, fr)
        alpha, beta = task_coordinates(fr, task, X)  # (its angles serve the Jacobian)
        st = task_jacobian_at_w(fr, task, alpha, beta, J, sub)
        if st != OK:
            return st
        st = jjt_chol(J, m, L)
        if st != OK:
            return st
        task_error(x_d, X, m, e)
        for k in range(m):
            r[k] = xd_dot[k] + rf[2 + k] * e[k]
        pinv_apply_w(J, L, m, r, qd_out, sub)
        if has_qs:
            for k in range(m):
                s = 0.0
                for j in range(6):
                    s += J[k, j] * qs[j]
                jq[k] = s
            pinv_apply_w(J, L, m, jq, tmp, sub)
            for j in range(6):
                qd_out[j] = qd_out[j] + qs[j] - tmp[j]
            for k in range(m):
                rn[k] = r[k] - jq[k]  # d(N)/dt qs: the null-space term sees r - J qs
        else:
            for k in range(m):
                rn[k] = r[k]
        st = task_state_w(fr, qd_out, task, X, Xdot, Jt, Jdq, sub)
        if st != OK:
            return st
        for k in range(m):
            s = 0.0
            for j in range(6):
                s += J[k, j] * qd_out[j]
            rhs[k] = xdd_d[k] + rf[2 + k] * (xd_dot[k] - s) - Jdq[k]
        pinv_apply_w(J, L, m, rhs, qdd_out, sub)
        st = _null_term_w(q, qd_out, J, L, m, rn, task, l6, nt, sub)
        if st != OK:
            return st
        for j in range(6):
            qdd_out[j] = qdd_out[j] + nt[j]
        has_qsd = False
        for j in range(6):
            if buf[O_QSD + j] != 0.0:
                has_qsd = True
        if has_qsd:  # N qs_ddot
            null_project_w(J, L, m, buf[O_QSD : O_QSD + 6], nqsd, sub)
            for j in range(6):
                qdd_out[j] = qdd_out[j] + nqsd[j]
        for j in range(6):
            rs[RS.Q + j] = q[j]
            rs[RS.QD + j] = qd_out[j]
            rs[RS.QDD + j] = qdd_out[j]
        _cache_jacobian(rs, J, m)
    for k in range(m):
        buf[O_XD + k] = x_d[k]
        buf[O_XDD + k] = xd_dot[k]
        buf[O_XDDD + k] = xdd_d[k]
    for j in range(6):
        buf[O_Q + j] = q[j]
        buf[O_QD + j] = qd_out[j]
        buf[O_QDD + j] = qdd_out[j]
    return OK


@njit(cache=True)
def ref_step(t, h, ri, rf, rs, tb, tc, tse, fl, buf):
    return ref_core(t, h, ri, rf, rs, tb, tc, tse, fl, buf)
