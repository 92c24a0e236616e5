"""Compiled kinematics kernels: FK, task state, ZYZ angles, analytic IK, small SPD solves.

Line-by-line ports of :mod:`puma_gym.robot.kinematics` and :mod:`puma_gym.robot.ik` (same
formulas, same order of operations where it matters), on preallocated float64 arrays.
Errors are returned as status codes (see :data:`STATUS`), never raised inside a kernel.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from puma_gym.robot.ik import A2, A3, D4, ELBOW_PSI, SHOULDER_OFFSET
from puma_gym.robot.kinematics import _FIXED, EULER_SINGULARITY_TOL
from puma_gym.robot.params import MDH_D

OK = 0
ERR_EULER = 1  # sin(beta) ~ 0: the Euler-rate matrix is singular
ERR_UNREACHABLE = 2  # IK target outside the workspace
ERR_SINGULAR = 3  # J J^T not positive definite

FIXED = np.ascontiguousarray(np.asarray(_FIXED, dtype=np.float64))
MD = np.ascontiguousarray(np.asarray(MDH_D, dtype=np.float64))
ESING = float(EULER_SINGULARITY_TOL)
_A2 = float(A2)
_A3 = float(A3)
_D4 = float(D4)
_D = float(SHOULDER_OFFSET)
_PSI = float(ELBOW_PSI)
_RHO = math.hypot(_A3, _D4)
_REACH_CONST = _A2 * _A2 + _A3 * _A3 + _D4 * _D4
_REACH_TOL = 1e-10
_WRIST_SINGULAR_TOL = 1e-12
_IK_CONTINUITY_TOL = 0.2

# task ids: 0 thesis (x y z alpha beta), 1 vertical_free (x y z beta gamma), 2 position
TASK_IDS = {"thesis": 0, "vertical_free": 1, "position": 2}
TASK_M = np.array([5, 5, 3], dtype=np.int64)


@njit(cache=True)
def pymod(a, b):
    """numpy/Python float modulo (result has the sign of b)."""
    m = np.fmod(a, b)
    if m != 0.0:
        if (b < 0.0) != (m < 0.0):
            m += b
    else:
        m = math.copysign(0.0, b)
    return m


@njit(cache=True)
def wrap(x):
    """kinematics.wrap_angle on one float: (-pi, pi]."""
    out = math.pi - pymod(math.pi - x, 2.0 * math.pi)
    if out <= -math.pi:
        out += 2.0 * math.pi
    return out


@njit(cache=True)
def fk(q, l6, fr):
    """kinematics.frames(q, l6) into fr (8, 4, 4)."""
    loc = fr[7]  # the link transform's scratch: fr[7] (the tool frame) is written last
    for r in range(4):
        for c in range(4):
            fr[0, r, c] = 1.0 if r == c else 0.0
    for i in range(6):
        ct = math.cos(q[i])
        st = math.sin(q[i])
        d = MD[i]
        for r in range(4):
            f0 = FIXED[i, r, 0]
            f1 = FIXED[i, r, 1]
            f2 = FIXED[i, r, 2]
            f3 = FIXED[i, r, 3]
            loc[r, 0] = f0 * ct + f1 * st
            loc[r, 1] = f0 * -st + f1 * ct
            loc[r, 2] = f2
            loc[r, 3] = f2 * d + f3
        if i == 0:
            for r in range(4):
                for c in range(4):
                    fr[1, r, c] = loc[r, c]
        else:
            for r in range(4):
                for c in range(4):
                    fr[i + 1, r, c] = (
                        fr[i, r, 0] * loc[0, c]
                        + fr[i, r, 1] * loc[1, c]
                        + fr[i, r, 2] * loc[2, c]
                        + fr[i, r, 3] * loc[3, c]
                    )
    for r in range(4):
        for c in range(4):
            fr[7, r, c] = fr[6, r, c]
    for r in range(3):
        fr[7, r, 3] += l6 * fr[6, r, 2]


@njit(cache=True)
def _cr(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


TOOL_KIN_WS = 144
"""Scratch floats :func:`tool_kinematics_w` needs."""


@njit(cache=True)
def tool_kinematics(fr, qd, jac, twist, bias):
    """kinematics._tool_kinematics: geometric J (6, 6), twist J qd (6,), bias Jdot qd (6,)."""
    tool_kinematics_w(fr, qd, jac, twist, bias, np.empty(TOOL_KIN_WS))


@njit(cache=True)
def tool_kinematics_w(fr, qd, jac, twist, bias, scratch):
    """:func:`tool_kinematics` with its temporaries in ``scratch`` (>= TOOL_KIN_WS floats)."""
    ws = scratch[0:TOOL_KIN_WS].reshape((8, 6, 3))  # the eight (6, 3) temporaries
    z = ws[0]
    r = ws[1]
    w = ws[2]
    om = ws[3]
    zxr = ws[4]
    wxr = ws[5]
    zdot = ws[6]
    c = ws[7]
    for j in range(6):
        for k in range(3):
            z[j, k] = fr[j + 1, k, 2]
            r[j, k] = fr[7, k, 3] - fr[j + 1, k, 3]
            w[j, k] = qd[j] * z[j, k]
            om[j, k] = w[j, k] if j == 0 else om[j - 1, k] + w[j, k]
    for j in range(6):
        zxr[j, 0], zxr[j, 1], zxr[j, 2] = _cr(z[j, 0], z[j, 1], z[j, 2], r[j, 0], r[j, 1], r[j, 2])
        wxr[j, 0], wxr[j, 1], wxr[j, 2] = _cr(
            om[j, 0], om[j, 1], om[j, 2], r[j, 0], r[j, 1], r[j, 2]
        )
        zdot[j, 0], zdot[j, 1], zdot[j, 2] = _cr(
            om[j, 0], om[j, 1], om[j, 2], z[j, 0], z[j, 1], z[j, 2]
        )
        for k in range(3):
            c[j, k] = zxr[j, k] * qd[j]
    v0 = 0.0
    v1 = 0.0
    v2 = 0.0
    for j in range(6):
        v0 += c[j, 0]
        v1 += c[j, 1]
        v2 += c[j, 2]
    a0 = a1 = a2 = 0.0
    b0 = b1 = b2 = 0.0
    wd0 = wd1 = wd2 = 0.0
    cs0 = cs1 = cs2 = 0.0
    for j in range(6):
        cs0 += c[j, 0]
        cs1 += c[j, 1]
        cs2 += c[j, 2]
        rd0 = wxr[j, 0] + (v0 - cs0)
        rd1 = wxr[j, 1] + (v1 - cs1)
        rd2 = wxr[j, 2] + (v2 - cs2)
        s0, s1, s2 = _cr(zdot[j, 0], zdot[j, 1], zdot[j, 2], r[j, 0], r[j, 1], r[j, 2])
        a0 += s0 * qd[j]
        a1 += s1 * qd[j]
        a2 += s2 * qd[j]
        t0, t1, t2 = _cr(w[j, 0], w[j, 1], w[j, 2], rd0, rd1, rd2)
        b0 += t0
        b1 += t1
        b2 += t2
        wd0 += zdot[j, 0] * qd[j]
        wd1 += zdot[j, 1] * qd[j]
        wd2 += zdot[j, 2] * qd[j]
    for j in range(6):
        for k in range(3):
            jac[k, j] = zxr[j, k]
            jac[3 + k, j] = z[j, k]
    twist[0] = v0
    twist[1] = v1
    twist[2] = v2
    twist[3] = om[5, 0]
    twist[4] = om[5, 1]
    twist[5] = om[5, 2]
    bias[0] = a0 + b0
    bias[1] = a1 + b1
    bias[2] = a2 + b2
    bias[3] = wd0
    bias[4] = wd1
    bias[5] = wd2


@njit(cache=True)
def geometric_jacobian(fr, jac):
    """Geometric Jacobian (6, 6) of the tool point (kinematics._jacobian_from_frames)."""
    for j in range(6):
        z0 = fr[j + 1, 0, 2]
        z1 = fr[j + 1, 1, 2]
        z2 = fr[j + 1, 2, 2]
        r0 = fr[7, 0, 3] - fr[j + 1, 0, 3]
        r1 = fr[7, 1, 3] - fr[j + 1, 1, 3]
        r2 = fr[7, 2, 3] - fr[j + 1, 2, 3]
        jac[0, j], jac[1, j], jac[2, j] = _cr(z0, z1, z2, r0, r1, r2)
        jac[3, j] = z0
        jac[4, j] = z1
        jac[5, j] = z2


@njit(cache=True)
def euler_fr(fr, phi):
    """kinematics._euler_unchecked of the tool rotation fr[7] into phi (3,)."""
    phi[0], phi[1], phi[2] = euler_angles(fr)


@njit(cache=True)
def euler_angles(fr):
    """kinematics._euler_unchecked of the tool rotation fr[7]: (alpha, beta, gamma) (rad,
    ZYZ). The one compiled copy of the formula (returned in registers: no scratch)."""
    sb = math.hypot(fr[7, 2, 0], fr[7, 2, 1])
    beta = math.atan2(sb, fr[7, 2, 2])
    if sb > 1e-12:
        alpha = math.atan2(fr[7, 1, 2], fr[7, 0, 2])
        gamma = math.atan2(fr[7, 2, 1], -fr[7, 2, 0])
    elif fr[7, 2, 2] > 0.0:
        alpha = 0.0
        gamma = math.atan2(fr[7, 1, 0], fr[7, 0, 0])
    else:
        alpha = 0.0
        gamma = math.atan2(fr[7, 0, 1], fr[7, 1, 1])
    return alpha, beta, gamma


@njit(cache=True)
def einv_into(alpha, beta, e):
    """kinematics.euler_rate_matrix_inverse into e (3, 3); returns ERR_EULER if singular."""
    ca = math.cos(alpha)
    sa = math.sin(alpha)
    cb = math.cos(beta)
    sb = math.sin(beta)
    if abs(sb) < ESING:
        return ERR_EULER
    e[0, 0] = -ca * cb / sb
    e[0, 1] = -sa * cb / sb
    e[0, 2] = 1.0
    e[1, 0] = -sa
    e[1, 1] = ca
    e[1, 2] = 0.0
    e[2, 0] = ca / sb
    e[2, 1] = sa / sb
    e[2, 2] = 0.0
    return OK


@njit(cache=True)
def _sel(task, k):
    """Euler index of the k-th angle row of ``task`` (thesis: alpha, beta; vf: beta, gamma)."""
    return k if task == 0 else k + 1


@njit(cache=True)
def task_coordinates(fr, task, x):
    """kinematics.task_coordinates_from_frames into x (m,); returns the tool's Euler angles
    (alpha, beta) (rad; 0, 0 for the position task), which :func:`task_jacobian_at_w`
    takes, so that a caller needing both computes the angles once."""
    for k in range(3):
        x[k] = fr[7, k, 3]
    if task == 2:
        return 0.0, 0.0
    alpha, beta, gamma = euler_angles(fr)
    if task == 0:
        x[3] = alpha
        x[4] = beta
    else:
        x[3] = beta
        x[4] = gamma
    return alpha, beta


TASK_JAC_WS = 48
"""Scratch floats :func:`task_jacobian_w` needs."""


@njit(cache=True)
def task_jacobian(fr, task, J):
    """kinematics.task_jacobian_from_frames into J (m, 6); status."""
    return task_jacobian_w(fr, task, J, np.empty(TASK_JAC_WS))


@njit(cache=True)
def task_jacobian_w(fr, task, J, ws):
    """:func:`task_jacobian` with its temporaries in ``ws`` (>= TASK_JAC_WS floats)."""
    alpha = beta = 0.0
    if task != 2:
        alpha, beta, _ = euler_angles(fr)
    return task_jacobian_at_w(fr, task, alpha, beta, J, ws)


@njit(cache=True)
def task_jacobian_at_w(fr, task, alpha, beta, J, ws):
    """:func:`task_jacobian_w` given the tool's Euler angles alpha, beta (rad) of ``fr``
    (:func:`task_coordinates` returns them; unused by the position task)."""
    jg = ws[0:36].reshape((6, 6))
    geometric_jacobian(fr, jg)
    for k in range(3):
        for j in range(6):
            J[k, j] = jg[k, j]
    if task == 2:
        return OK
    e = ws[39:48].reshape((3, 3))
    st = einv_into(alpha, beta, e)
    if st != OK:
        return st
    for k in range(2):
        s = _sel(task, k)
        for j in range(6):
            J[3 + k, j] = e[s, 0] * jg[3, j] + e[s, 1] * jg[4, j] + e[s, 2] * jg[5, j]
    return OK


TASK_STATE_WS = 63 + TOOL_KIN_WS
"""Scratch floats :func:`task_state_w` needs."""


@njit(cache=True)
def task_state(fr, qd, task, X, Xdot, J, Jdq):
    """kinematics.task_state_from_frames: X, X_dot, J, Jdot qd (m rows); status."""
    return task_state_w(fr, qd, task, X, Xdot, J, Jdq, np.empty(TASK_STATE_WS))


@njit(cache=True)
def task_state_w(fr, qd, task, X, Xdot, J, Jdq, ws):
    """:func:`task_state` with its temporaries in ``ws`` (>= TASK_STATE_WS floats)."""
    jg = ws[0:36].reshape((6, 6))
    tw = ws[36:42]
    bi = ws[42:48]
    tool_kinematics_w(fr, qd, jg, tw, bi, ws[63:])
    for k in range(3):
        X[k] = fr[7, k, 3]
        Xdot[k] = tw[k]
        Jdq[k] = bi[k]
        for j in range(6):
            J[k, j] = jg[k, j]
    if task == 2:
        return OK
    phi = ws[48:51]
    euler_fr(fr, phi)
    alpha = phi[0]
    beta = phi[1]
    e = ws[51:60].reshape((3, 3))
    st = einv_into(alpha, beta, e)
    if st != OK:
        return st
    phid = ws[60:63]
    for i in range(3):
        phid[i] = e[i, 0] * tw[3] + e[i, 1] * tw[4] + e[i, 2] * tw[5]
    ca = math.cos(alpha)
    sa = math.sin(alpha)
    cb = math.cos(beta)
    sb = math.sin(beta)
    ad = phid[0]
    bd = phid[1]
    gd = phid[2]
    ed0 = -ca * ad * bd + (-sa * sb * ad + ca * cb * bd) * gd
    ed1 = -sa * ad * bd + (ca * sb * ad + sa * cb * bd) * gd
    ed2 = -sb * bd * gd
    u0 = bi[3] - ed0
    u1 = bi[4] - ed1
    u2 = bi[5] - ed2
    for k in range(2):
        s = _sel(task, k)
        X[3 + k] = phi[s]
        Xdot[3 + k] = phid[s]
        Jdq[3 + k] = e[s, 0] * u0 + e[s, 1] * u1 + e[s, 2] * u2
        for j in range(6):
            J[3 + k, j] = e[s, 0] * jg[3, j] + e[s, 1] * jg[4, j] + e[s, 2] * jg[5, j]
    return OK


@njit(cache=True)
def task_error(xd, x, m, e):
    """kinematics.task_error: X_d - X, angle rows wrapped."""
    for k in range(m):
        e[k] = xd[k] - x[k]
    for k in range(3, m):
        e[k] = wrap(e[k])


# ----------------------------------------------------------------------------- linear algebra
@njit(cache=True)
def jjt_chol(J, m, L):
    """Cholesky factor L (lower) of J J^T (m x m); status ERR_SINGULAR if not SPD."""
    for i in range(m):
        for j in range(i + 1):
            s = 0.0
            for k in range(6):
                s += J[i, k] * J[j, k]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return ERR_SINGULAR
                L[i, i] = math.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return OK


@njit(cache=True)
def chol_solve(L, m, b, x):
    """x = (L L^T)^-1 b (x may not alias b; substitutions done in place in x)."""
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, m):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@njit(cache=True)
def pinv_apply(J, L, m, b, out):
    """out (6,) = J^T (J J^T)^-1 b (J+ b with the factor L)."""
    pinv_apply_w(J, L, m, b, out, np.empty(m))


@njit(cache=True)
def pinv_apply_w(J, L, m, b, out, y):
    """:func:`pinv_apply` with its temporary in ``y`` (>= m floats)."""
    chol_solve(L, m, b, y)
    for j in range(6):
        s = 0.0
        for k in range(m):
            s += J[k, j] * y[k]
        out[j] = s


NULL_PROJECT_WS = 17
"""Scratch floats :func:`null_project_w` needs."""


@njit(cache=True)
def null_project(J, L, m, z, out):
    """out = (I - J+ J) z."""
    null_project_w(J, L, m, z, out, np.empty(NULL_PROJECT_WS))


@njit(cache=True)
def null_project_w(J, L, m, z, out, ws):
    """:func:`null_project` with its temporaries in ``ws`` (>= NULL_PROJECT_WS floats)."""
    jz = ws[0:m]
    for k in range(m):
        s = 0.0
        for j in range(6):
            s += J[k, j] * z[j]
        jz[k] = s
    tmp = ws[6:12]
    pinv_apply_w(J, L, m, jz, tmp, ws[12:17])
    for j in range(6):
        out[j] = z[j] - tmp[j]


# ----------------------------------------------------------------------------- inverse kinematics
@njit(cache=True)
def euler_to_rotation_into(a, b, g, T):
    ca = math.cos(a)
    sa = math.sin(a)
    cb = math.cos(b)
    sb = math.sin(b)
    cg = math.cos(g)
    sg = math.sin(g)
    T[0, 0] = ca * cb * cg - sa * sg
    T[0, 1] = -ca * cb * sg - sa * cg
    T[0, 2] = ca * sb
    T[1, 0] = sa * cb * cg + ca * sg
    T[1, 1] = -sa * cb * sg + ca * cg
    T[1, 2] = sa * sb
    T[2, 0] = -sb * cg
    T[2, 1] = sb * sg
    T[2, 2] = cb


@njit(cache=True)
def task_pose(x, task, free, T):
    """ik.task_pose: the tool pose (4, 4) of task vector x completed by free (1 or 3 angles)."""
    if task == 2:
        a = free[0]
        b = free[1]
        g = free[2]
    elif task == 0:
        a = x[3]
        b = x[4]
        g = free[0]
    else:
        a = free[0]
        b = x[3]
        g = x[4]
    for r in range(4):
        for c in range(4):
            T[r, c] = 1.0 if r == c else 0.0
    euler_to_rotation_into(a, b, g, T)
    T[0, 3] = x[0]
    T[1, 3] = x[1]
    T[2, 3] = x[2]


@njit(cache=True)
def branch_code(q):
    """ik.branch_of as (shoulder, elbow, wrist) ints: 0 = left/up/noflip, 1 = right/down/flip."""
    c2 = math.cos(q[1])
    c23 = math.cos(q[1] + q[2])
    s23 = math.sin(q[1] + q[2])
    reach = c2 * _A2 + c23 * _A3 + s23 * _D4
    shoulder = 0 if reach >= 0.0 else 1
    sk = 1.0 if reach >= 0.0 else -1.0
    elbow = 0 if sk * math.cos(q[2] + _PSI) < 0.0 else 1
    wrist = 0 if math.sin(q[4]) >= 0.0 else 1
    return shoulder, elbow, wrist


@njit(cache=True)
def ik_solve(T, l6, shoulder, elbow, wrist, q4_hint, q):
    """ik._solve into q (6,), angles wrapped; status ERR_UNREACHABLE."""
    px = T[0, 3] - l6 * T[0, 2]
    py = T[1, 3] - l6 * T[1, 2]
    pz = T[2, 3] - l6 * T[2, 2]
    k2 = px * px + py * py - _D * _D
    if k2 < -_REACH_TOL:
        return ERR_UNREACHABLE
    sk = 1.0 if shoulder == 0 else -1.0
    K = sk * math.sqrt(max(k2, 0.0))
    q1 = math.atan2(K * py - _D * px, K * px + _D * py)
    sin_e = (K * K + pz * pz - _REACH_CONST) / (2.0 * _A2 * _RHO)
    if abs(sin_e) > 1.0 + _REACH_TOL:
        return ERR_UNREACHABLE
    t = math.asin(min(1.0, max(-1.0, sin_e)))
    want_negative_cos = (elbow == 0) == (sk > 0.0)
    e = math.pi - t if want_negative_cos else t
    q3 = e - _PSI
    c3 = math.cos(q3)
    s3 = math.sin(q3)
    A = _A2 + _A3 * c3 + _D4 * s3
    B = _D4 * c3 - _A3 * s3
    q2 = math.atan2(B * K - A * pz, A * K + B * pz)
    # wrist (ik._wrist)
    c1 = math.cos(q1)
    s1 = math.sin(q1)
    c23 = math.cos(q2 + q3)
    s23 = math.sin(q2 + q3)
    x30 = c1 * c23
    x31 = s1 * c23
    x32 = -s23
    y30 = -c1 * s23
    y31 = -s1 * s23
    y32 = -c23
    z30 = -s1
    z31 = c1
    z32 = 0.0
    r13 = x30 * T[0, 2] + x31 * T[1, 2] + x32 * T[2, 2]
    r23 = y30 * T[0, 2] + y31 * T[1, 2] + y32 * T[2, 2]
    r33 = z30 * T[0, 2] + z31 * T[1, 2] + z32 * T[2, 2]
    n1 = x30 * T[0, 0] + x31 * T[1, 0] + x32 * T[2, 0]
    n2 = y30 * T[0, 0] + y31 * T[1, 0] + y32 * T[2, 0]
    n3 = z30 * T[0, 0] + z31 * T[1, 0] + z32 * T[2, 0]
    s5 = math.hypot(r13, r33)
    q5 = math.atan2(s5, -r23)
    q4 = math.atan2(r33, r13) if s5 > _WRIST_SINGULAR_TOL else q4_hint
    c4 = math.cos(q4)
    s4 = math.sin(q4)
    c5 = math.cos(q5)
    sn5 = math.sin(q5)
    cos6 = c4 * c5 * n1 + sn5 * n2 + s4 * c5 * n3
    sin6 = -s4 * n1 + c4 * n3
    q6 = math.atan2(sin6, cos6)
    if wrist == 1:
        q4 = q4 + math.pi
        q5 = -q5
        q6 = q6 + math.pi
    q[0] = wrap(q1)
    q[1] = wrap(q2)
    q[2] = wrap(q3)
    q[3] = wrap(q4)
    q[4] = wrap(q5)
    q[5] = wrap(q6)
    return OK


IK_WS = 54
"""Scratch floats :func:`ik_nearest_w` and :func:`ik_continuous_w` need."""


@njit(cache=True)
def ik_nearest(T, l6, q_ref, out):
    """ik.ik_nearest: the solution closest to q_ref, unwrapped about it; status."""
    return ik_nearest_w(T, l6, q_ref, out, np.empty(IK_WS))


@njit(cache=True)
def ik_nearest_w(T, l6, q_ref, out, ws):
    """:func:`ik_nearest` with its temporaries in ``ws`` (>= IK_WS floats)."""
    sols = ws[0:48].reshape((8, 6))
    n = 0
    for s in range(2):
        for e in range(2):
            for w in range(2):
                st = ik_solve(T, l6, s, e, w, q_ref[3], sols[n])
                if st != OK:
                    return st
                n += 1
    best = math.inf
    dq = ws[48:54]
    for b in range(8):
        d = 0.0
        for j in range(6):
            dq[j] = wrap(sols[b, j] - q_ref[j])
            d += dq[j] * dq[j]
        if d < best:
            best = d
            for j in range(6):
                out[j] = q_ref[j] + dq[j]
    return OK


@njit(cache=True)
def ik_continuous(T, l6, q_ref, out):
    """baselines.reference.ik_continuous: q_ref's branch, unwrapped; 8-branch fallback."""
    return ik_continuous_w(T, l6, q_ref, out, np.empty(IK_WS))


@njit(cache=True)
def ik_continuous_w(T, l6, q_ref, out, ws):
    """:func:`ik_continuous` with its temporaries in ``ws`` (>= IK_WS floats; the fallback
    reuses them: the branch solution is no longer needed then)."""
    s, e, w = branch_code(q_ref)
    q = ws[0:6]
    st = ik_solve(T, l6, s, e, w, 0.0, q)
    if st != OK:
        return st
    big = 0.0
    dq = ws[6:12]
    for j in range(6):
        dq[j] = wrap(q[j] - q_ref[j])
        big = max(big, abs(dq[j]))
    if big > _IK_CONTINUITY_TOL:
        return ik_nearest_w(T, l6, q_ref, out, ws)
    for j in range(6):
        out[j] = q_ref[j] + dq[j]
    return OK
