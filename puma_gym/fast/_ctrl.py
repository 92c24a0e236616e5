"""Compiled closed-form dynamics and control laws (sliding mode MDI/MDD 1-2, computed torque).

Ports of :func:`puma_gym.robot.dynamics._mass_and_bias`, ``_cholesky_solve``,
:class:`baselines.smc.SlidingModeController` and :class:`baselines.computed_torque.ComputedTorque`.

Packed parameters (float64 arrays, built by :mod:`puma_gym.fast.stack`):

* model ``mp`` (:data:`MP_SIZE` entries): [ks, gs, fs, friction, wrist, weight, l6, load6]
  (load6: 1.0 for the ``annex3_indexing`` payload Jacobian of :mod:`puma_gym.readings`)
* SMC ``cp``: lam (0:6), K (6:12), phi (12:18), boundary_gain c (18), eta (19:25),
  theta_bound (25:31), leakage (31), update_sign (32); ``ci`` ints: [family (0 MDI, 1 MDD),
  switching (0 sign, 1 sat, 2 tanh), has_phi, adaptive, regressor (0 local, 1 friction)]
* computed torque ``cp``: Kp (0:5), Kd (5:10), kn (10); ``ci``: [task, m]
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from puma_gym.fast._kin import (
    OK,
    fk,
    jjt_chol,
    pinv_apply,
    task_error,
    task_state,
)
from puma_gym.robot.dynamics import (
    _A2,
    _A3,
    _D4,
    _FC_NEG,
    _FC_POS,
    _FV_NEG,
    _FV_POS,
    ANNEX4,
)

FC_POS = np.array(_FC_POS, dtype=np.float64)
FV_POS = np.array(_FV_POS, dtype=np.float64)
FC_NEG = np.array(_FC_NEG, dtype=np.float64)
FV_NEG = np.array(_FV_NEG, dtype=np.float64)
A2 = float(_A2)
A3 = float(_A3)
D4 = float(_D4)
_FRICTION_REGRESSOR_VELOCITY = 0.01
MP_SIZE = 8
"""Entries of a packed closed-form model ``mp`` (see the module docstring)."""


@njit(cache=True)
def mass_and_bias(q, qd, mp, a, bias):
    """dynamics._mass_and_bias: the 11 A entries (scaled) into a, bias (6,) into bias.

    The coefficients are read from :data:`puma_gym.robot.dynamics.ANNEX4` (a global tuple:
    numba freezes it into the compiled code), the numpy model's table."""
    ks = mp[0]
    gs = mp[1]
    fs = mp[2]
    friction = mp[3] != 0.0
    wrist = mp[4] != 0.0
    w = mp[5]
    l6 = mp[6]
    load6 = mp[7] != 0.0
    q2 = q[1]
    q3 = q[2]
    s2 = math.sin(q2)
    c2 = math.cos(q2)
    s3 = math.sin(q3)
    c3 = math.cos(q3)
    s23 = math.sin(q2 + q3)
    c23 = math.cos(q2 + q3)
    s4 = math.sin(q[3])
    c4 = math.cos(q[3])
    s5 = math.sin(q[4])
    c5 = math.cos(q[4])
    k = ANNEX4
    a[0] = ks * (k.a11_1 + k.a11_c2c2 * c2 * c2 + k.a11_s23s23 * s23 * s23
                 + k.a11_c2s23 * c2 * s23)
    a[1] = ks * (k.a12_s2 * s2 + k.a12_c23 * c23 + k.a12_c2 * c2)
    a[2] = ks * (k.a13_c23 * c23 + k.a13_s23 * s23)
    a[3] = ks * (k.a22_1 + k.a22_s3 * s3)
    a[4] = ks * (k.a23_1 + k.a23_s3 * s3 + k.a23_c3 * c3)
    a[5] = ks * k.a33_1
    a[6] = ks * (k.a34_s4s5 * s4 * s5)
    a[7] = ks * (k.a35_c4c5 * c4 * c5)
    a[8] = ks * k.a44_1
    a[9] = ks * k.a55_1
    a[10] = ks * k.a66_1
    v1 = qd[0]
    v2 = qd[1]
    v3 = qd[2]
    v4 = qd[3]
    v5 = qd[4]
    t = 2.0 * k.a11_s23s23 * s23 * c23
    d11_2 = -2.0 * k.a11_c2c2 * s2 * c2 + t + k.a11_c2s23 * (c2 * c23 - s2 * s23)
    d11_3 = t + k.a11_c2s23 * c2 * c23
    d12_2 = k.a12_s2 * c2 - k.a12_c23 * s23 - k.a12_c2 * s2
    d12_3 = -k.a12_c23 * s23
    d13 = -k.a13_c23 * s23 + k.a13_s23 * c23
    d22_3 = k.a22_s3 * c3
    d23_3 = k.a23_s3 * c3 - k.a23_c3 * s3
    d34_4 = k.a34_s4s5 * c4 * s5
    d3x = k.a34_s4s5 * s4 * c5
    d35_5 = -k.a35_c4c5 * c4 * s5
    ad11 = d11_2 * v2 + d11_3 * v3
    ad12 = d12_2 * v2 + d12_3 * v3
    ad13 = d13 * (v2 + v3)
    ad22 = d22_3 * v3
    ad23 = d23_3 * v3
    ad34 = d34_4 * v4 + d3x * v5
    ad35 = d3x * v4 + d35_5 * v5
    w12 = v1 * v2
    w13 = v1 * v3
    w11 = v1 * v1
    c1 = ad11 * v1 + ad12 * v2 + ad13 * v3
    cq2 = ad12 * v1 + ad22 * v2 + ad23 * v3 - (0.5 * d11_2 * w11 + d12_2 * w12 + d13 * w13)
    cq3 = (
        ad13 * v1
        + ad23 * v2
        + ad34 * v4
        + ad35 * v5
        - (0.5 * d11_3 * w11 + d12_3 * w12 + d13 * w13 + 0.5 * d22_3 * v2 * v2 + d23_3 * v2 * v3)
    )
    cq4 = ad34 * v3 - (d34_4 * v3 * v4 + d3x * v3 * v5)
    cq5 = ad35 * v3 - (d3x * v3 * v4 + d35_5 * v3 * v5)
    g2 = gs * (k.g2_c2 * c2 + k.g2_s23 * s23 + k.g2_s2 * s2)
    g3 = gs * (k.g3_s23 * s23 + k.g3_c23 * c23)
    g4 = gs * (k.g4_s23s4s5 * s23 * s4 * s5)
    g5 = gs * (k.g5_wrist * (c23 * s5 + s23 * c4 * c5))
    g6 = 0.0
    if w != 0.0:
        wl = w * l6
        common = -A3 * c23 - D4 * s23 - l6 * (c23 * c4 * s5 + s23 * c5)
        g2 += w * (common - A2 * c2)
        g3 += w * common
        g4 += wl * s23 * s4 * s5
        load5 = wl * (c23 * s5 + s23 * c4 * c5)
        g5 -= load5
        if load6:  # Annex 3's last column z5 x (P6 - P5), read literally (readings.py)
            g6 = -load5
    bias[0] = ks * c1
    bias[1] = ks * cq2 + g2
    bias[2] = ks * cq3 + g3
    bias[3] = ks * cq4 + g4
    bias[4] = ks * cq5 + g5
    bias[5] = g6
    if friction:
        n = 6 if wrist else 3
        for i in range(n):
            v = qd[i]
            if v > 0.0:
                bias[i] += fs * (FC_POS[i] + FV_POS[i] * v)
            elif v < 0.0:
                bias[i] += fs * (FC_NEG[i] + FV_NEG[i] * v)


@njit(cache=True)
def mass_times(a, x, out):
    """A x for the sparse A given by its 11 entries (dynamics._mass_times)."""
    out[0] = a[0] * x[0] + a[1] * x[1] + a[2] * x[2]
    out[1] = a[1] * x[0] + a[3] * x[1] + a[4] * x[2]
    out[2] = a[2] * x[0] + a[4] * x[1] + a[5] * x[2] + a[6] * x[3] + a[7] * x[4]
    out[3] = a[6] * x[2] + a[8] * x[3]
    out[4] = a[7] * x[2] + a[9] * x[4]
    out[5] = a[10] * x[5]


@njit(cache=True)
def mass_solve(a, b, x):
    """A x = b by the sparse Cholesky of dynamics._cholesky_solve; False if A is not SPD."""
    a11, a12, a13, a22, a23, a33, a34, a35, a44, a55, a66 = (
        a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9], a[10]
    )
    if not a11 > 0.0:
        return False
    l11 = math.sqrt(a11)
    l21 = a12 / l11
    l31 = a13 / l11
    p22 = a22 - l21 * l21
    if not p22 > 0.0:
        return False
    l22 = math.sqrt(p22)
    l32 = (a23 - l31 * l21) / l22
    p33 = a33 - l31 * l31 - l32 * l32
    if not p33 > 0.0:
        return False
    l33 = math.sqrt(p33)
    l43 = a34 / l33
    l53 = a35 / l33
    p44 = a44 - l43 * l43
    if not p44 > 0.0:
        return False
    l44 = math.sqrt(p44)
    l54 = -l53 * l43 / l44
    p55 = a55 - l53 * l53 - l54 * l54
    if not (p55 > 0.0 and a66 > 0.0):
        return False
    l55 = math.sqrt(p55)
    l66 = math.sqrt(a66)
    y1 = b[0] / l11
    y2 = (b[1] - l21 * y1) / l22
    y3 = (b[2] - l31 * y1 - l32 * y2) / l33
    y4 = (b[3] - l43 * y3) / l44
    y5 = (b[4] - l53 * y3 - l54 * y4) / l55
    y6 = b[5] / l66
    x[5] = y6 / l66
    x[4] = y5 / l55
    x[3] = (y4 - l54 * x[4]) / l44
    x[2] = (y3 - l43 * x[3] - l53 * x[4]) / l33
    x[1] = (y2 - l32 * x[2]) / l22
    x[0] = (y1 - l21 * x[1] - l31 * x[2]) / l11
    return True


@njit(cache=True)
def _switch(s, kind, phi):
    if kind == 0:
        return 0.0 if s == 0.0 else (1.0 if s > 0.0 else -1.0)
    if kind == 1:
        return min(1.0, max(-1.0, s / phi))
    return math.tanh(s / phi)


SMC_WS = 29 + 30 + 24
"""Scratch floats :func:`smc_compute_w` needs."""


@njit(cache=True)
def smc_compute(q, qd, q_d, qd_d, qdd_d, dt, cp, ci, mp, theta, tau, s_out):
    """SlidingModeController.compute (MDI1/2, MDD1/2); updates theta in place (adaptive)."""
    return smc_compute_w(q, qd, q_d, qd_d, qdd_d, dt, cp, ci, mp, theta, tau, s_out,
                         np.empty(SMC_WS))


@njit(cache=True)
def smc_compute_w(q, qd, q_d, qd_d, qdd_d, dt, cp, ci, mp, theta, tau, s_out, scratch):
    """:func:`smc_compute` with its temporaries in ``scratch`` (>= SMC_WS floats)."""
    family = ci[0]
    kind = ci[1]
    has_phi = ci[2] != 0
    adaptive = ci[3] != 0
    reg = ci[4]
    c = cp[18]
    ws = scratch[0:29]  # v, a, h0, adapt (views)
    v = ws[0:6]
    for i in range(6):
        e = q_d[i] - q[i]
        ed = qd_d[i] - qd[i]
        lam = cp[i]
        s_out[i] = ed + lam * e
        v[i] = qdd_d[i] + lam * ed
    a = ws[6:17]
    h0 = ws[17:23]
    mass_and_bias(q, qd, mp, a, h0)
    adapt = ws[23:29]
    adapt[:] = 0.0
    if adaptive:
        z = scratch[29:59].reshape((6, 5))
        for i in range(6):
            if reg == 0:
                z[i, 0] = 1.0
                z[i, 1] = math.sin(q[i])
                z[i, 2] = math.cos(q[i])
                z[i, 3] = qd[i]
                z[i, 4] = qdd_d[i]
            else:
                z[i, 0] = 1.0
                z[i, 1] = qd[i]
                z[i, 2] = math.tanh(qd[i] / _FRICTION_REGRESSOR_VELOCITY)
                z[i, 3] = math.sin(q[i])
                z[i, 4] = math.cos(q[i])
        sign = cp[32]
        leak = cp[31]
        for i in range(6):
            acc = 0.0
            for j in range(5):
                acc += z[i, j] * theta[i, j]
            adapt[i] = acc
            es = cp[19 + i] * s_out[i]
            bound = cp[25 + i]
            for j in range(5):
                nt = theta[i, j] + dt * (sign * es * z[i, j] - leak * theta[i, j])
                theta[i, j] = min(bound, max(-bound, nt))
    diag = (a[0], a[3], a[5], a[8], a[9], a[10])
    if family == 0:
        for i in range(6):
            m = diag[i]
            if has_phi:
                phi = cp[12 + i]
            else:
                phi = max(cp[6 + i] * dt / (c * m), 1e-12)
            tau[i] = m * v[i] + h0[i] + adapt[i] + cp[6 + i] * _switch(s_out[i], kind, phi)
    else:
        ainv_h = scratch[59:65]
        if not mass_solve(a, h0, ainv_h):
            return 4
        unit = scratch[65:71]
        unit[:] = 0.0
        col = scratch[71:77]
        g0 = scratch[77:83]
        for i in range(6):
            unit[i] = 1.0
            mass_solve(a, unit, col)
            g0[i] = col[i]
            unit[i] = 0.0
        for i in range(6):
            if has_phi:
                phi = cp[12 + i]
            else:
                phi = max(cp[6 + i] * dt / (c * 1.0), 1e-12)
            sw = cp[6 + i] * _switch(s_out[i], kind, phi)
            tau[i] = (v[i] + ainv_h[i] - adapt[i] + sw) / g0[i]
    return OK


@njit(cache=True)
def ct_compute(q, qd, X_d, Xd_dot, Xdd_d, qd_d, l6, cp, ci, mp, tau):
    """ComputedTorque.compute; status (kinematics)."""
    task = ci[0]
    m = ci[1]
    fr = np.empty((8, 4, 4))
    fk(q, l6, fr)
    X = np.empty(m)
    Xdot = np.empty(m)
    J = np.empty((m, 6))
    Jdq = np.empty(m)
    st = task_state(fr, qd, task, X, Xdot, J, Jdq)
    if st != OK:
        return st
    e = np.empty(m)
    task_error(X_d, X, m, e)
    rhs = np.empty(m)
    for k in range(m):
        w = Xdd_d[k] + cp[5 + k] * (Xd_dot[k] - Xdot[k]) + cp[k] * e[k]
        rhs[k] = w - Jdq[k]
    L = np.empty((m, m))
    st = jjt_chol(J, m, L)
    if st != OK:
        return st
    qdd = np.empty(6)
    pinv_apply(J, L, m, rhs, qdd)
    kn = cp[10]
    if kn > 0.0:
        z = np.empty(6)
        for j in range(6):
            z[j] = kn * (qd_d[j] - qd[j])
        jz = np.empty(m)
        for k in range(m):
            s = 0.0
            for j in range(6):
                s += J[k, j] * z[j]
            jz[k] = s
        tmp = np.empty(6)
        pinv_apply(J, L, m, jz, tmp)
        for j in range(6):
            qdd[j] = qdd[j] + z[j] - tmp[j]
    a = np.empty(11)
    h = np.empty(6)
    mass_and_bias(q, qd, mp, a, h)
    aq = np.empty(6)
    mass_times(a, qdd, aq)
    for j in range(6):
        tau[j] = aq[j] + h[j]
    return OK
