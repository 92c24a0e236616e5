"""Compiled avoidance methods: repulsive forces (1), repulsive torques (2), repulsive velocity (3).

Ports of :mod:`puma_gym.avoidance` and the scalar kernels of :mod:`puma_gym.task.obstacle`.
Packed parameters ``ap`` (float64), built by :mod:`puma_gym.fast.stack`:

* common: centre (0:3), radius (3), d0 links 2, 3 (4:6), gate_width (6)
* forces: nu (7:9), distance_floor (9)
* velocity: rho (7:9), xi (9), end_radius (10:12), sphere_radius (12), active_only (13),
  energy (14), distance_floor (15), max_speed (16)
* torques: gain (7:9), min_angle (9), axes link 2 (10:13), link 3 (13:16), reading (16:
  0 consistent, 1 literal)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from puma_gym.fast._kin import OK, jjt_chol, null_project_w
from puma_gym.task.obstacle import _A2, _A3, _D2, _D3, _D4

A2 = float(_A2)
A3 = float(_A3)
D2 = float(_D2)
D3 = float(_D3)
D4 = float(_D4)

KIND_NONE = 0
KIND_FORCES = 1
KIND_TORQUES = 2
KIND_VELOCITY = 3


@njit(cache=True)
def arm_geometry(q, o, z):
    """obstacle._arm_geometry: o (4, 3) = O_1..O_4, z (3, 3) = z_1..z_3."""
    c1 = math.cos(q[0])
    s1 = math.sin(q[0])
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c23 = math.cos(q[1] + q[2])
    s23 = math.sin(q[1] + q[2])
    off = D2 + D3
    o[0, 0] = 0.0
    o[0, 1] = 0.0
    o[0, 2] = 0.0
    o[1, 0] = -s1 * D2
    o[1, 1] = c1 * D2
    o[1, 2] = 0.0
    o[2, 0] = c1 * c2 * A2 - s1 * off
    o[2, 1] = s1 * c2 * A2 + c1 * off
    o[2, 2] = -s2 * A2
    r4 = c23 * A3 + s23 * D4 + c2 * A2
    o[3, 0] = c1 * r4 - s1 * off
    o[3, 1] = s1 * r4 + c1 * off
    o[3, 2] = c23 * D4 - s23 * A3 - s2 * A2
    z[0, 0] = 0.0
    z[0, 1] = 0.0
    z[0, 2] = 1.0
    z[1, 0] = -s1
    z[1, 1] = c1
    z[1, 2] = 0.0
    z[2, 0] = -s1
    z[2, 1] = c1
    z[2, 2] = 0.0


@njit(cache=True)
def segment(o, ia, ib, c, n):
    """obstacle._segment from o[ia] to o[ib]: returns (D, lambda); closest point into n."""
    s0 = o[ib, 0] - o[ia, 0]
    s1 = o[ib, 1] - o[ia, 1]
    s2 = o[ib, 2] - o[ia, 2]
    v0 = o[ia, 0] - c[0]
    v1 = o[ia, 1] - c[1]
    v2 = o[ia, 2] - c[2]
    den = s0 * s0 + s1 * s1 + s2 * s2
    lam = -(v0 * s0 + v1 * s1 + v2 * s2) / den if den > 0.0 else 0.0
    lam = 0.0 if lam < 0.0 else (1.0 if lam > 1.0 else lam)
    n[0] = o[ia, 0] + lam * s0
    n[1] = o[ia, 1] + lam * s1
    n[2] = o[ia, 2] + lam * s2
    d0 = n[0] - c[0]
    d1 = n[1] - c[1]
    d2 = n[2] - c[2]
    return math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), lam


@njit(cache=True)
def gate(distance, d0, width):
    """avoidance.base.influence_gate."""
    if distance >= d0:
        return 0.0
    if width <= 0.0:
        return 1.0
    t = (d0 - distance) / width
    if t >= 1.0:
        return 1.0
    return t * t * (3.0 - 2.0 * t)


@njit(cache=True)
def _cr(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def forces_torque(q, ap, tau):
    """RepulsiveForces.torque (method 1) into tau (6,)."""
    o = np.empty((4, 3))
    z = np.empty((3, 3))
    arm_geometry(q, o, z)
    c = ap[0:3]
    n = np.empty(3)
    for j in range(6):
        tau[j] = 0.0
    for k in range(2):
        i = k + 2
        d, _ = segment(o, i - 1, i, c, n)
        d0 = ap[4 + k]
        if d >= d0 or d == 0.0:
            continue
        de = max(d, ap[9])
        mag = ap[7 + k] * (1.0 / de - 1.0 / d0) / (de * de)
        s = mag / d
        f0 = s * (n[0] - c[0])
        f1 = s * (n[1] - c[1])
        f2 = s * (n[2] - c[2])
        if f0 == 0.0 and f1 == 0.0 and f2 == 0.0:
            continue
        for j in range(i):
            w0, w1, w2 = _cr(
                z[j, 0], z[j, 1], z[j, 2], n[0] - o[j, 0], n[1] - o[j, 1], n[2] - o[j, 2]
            )
            tau[j] += w0 * f0 + w1 * f1 + w2 * f2


VELOCITY_WS = 72 + 17
"""Scratch floats :func:`velocity_w` needs (its own, then null_project_w's)."""


@njit(cache=True)
def velocity(q, J, m, ap, qs):
    """RepulsiveVelocity.velocity (method 3) into qs (6,); status (J J^T singular)."""
    return velocity_w(q, J, m, ap, qs, np.empty(VELOCITY_WS))


@njit(cache=True)
def velocity_w(q, J, m, ap, qs, scratch):
    """:func:`velocity` with its temporaries in ``scratch`` (>= VELOCITY_WS floats)."""
    ws = scratch[0:72]  # the temporaries (views below)
    o = ws[0:12].reshape((4, 3))
    z = ws[12:21].reshape((3, 3))
    arm_geometry(q, o, z)
    c = ap[0:3]
    energy = 1.0 if ap[14] != 0.0 else 0.0
    if ap[13] != 0.0:
        n = ws[21:24]
        d2, _ = segment(o, 1, 2, c, n)
        d3, _ = segment(o, 2, 3, c, n)
        g2 = gate(d2, ap[4], ap[6])
        g3 = gate(d3, ap[5], ap[6])
        energy = energy * max(g2, g3)
    else:
        g2 = 1.0
        g3 = 1.0
    for j in range(6):
        qs[j] = 0.0
    if energy == 0.0 and g2 == 0.0 and g3 == 0.0:
        return OK
    grad = ws[24:30]
    for j in range(6):
        grad[j] = energy * q[j]
    rb = ap[12]
    for k in range(2):
        wk = g2 if k == 0 else g3
        if wk == 0.0:
            continue
        i = k + 2
        # cone-sphere D and its gradient (obstacle._cone_sphere)
        p0 = o[i, 0] - o[i - 1, 0]
        p1 = o[i, 1] - o[i - 1, 1]
        p2 = o[i, 2] - o[i - 1, 2]
        v0 = c[0] - o[i - 1, 0]
        v1 = c[1] - o[i - 1, 1]
        v2 = c[2] - o[i - 1, 2]
        len2 = p0 * p0 + p1 * p1 + p2 * p2
        er = ap[10 + k]
        c0 = 1.0 / len2 + er**2 / (len2 * len2)
        s = p0 * v0 + p1 * v1 + p2 * v2
        dc = (v0 * v0 + v1 * v1 + v2 * v2) - c0 * s * s - rb * rb
        de = max(dc, ap[15])
        scale = wk * ap[7 + k] / (de * de)
        for j in range(i):
            a0, a1, a2 = _cr(
                z[j, 0], z[j, 1], z[j, 2],
                o[i - 1, 0] - o[j, 0], o[i - 1, 1] - o[j, 1], o[i - 1, 2] - o[j, 2],
            )
            dv0 = -1.0 * a0
            dv1 = -1.0 * a1
            dv2 = -1.0 * a2
            dp0, dp1, dp2 = _cr(z[j, 0], z[j, 1], z[j, 2], p0, p1, p2)
            gj = 2.0 * (v0 * dv0 + v1 * dv1 + v2 * dv2) - 2.0 * c0 * s * (
                (dp0 * v0 + dp1 * v1 + dp2 * v2) + (p0 * dv0 + p1 * dv1 + p2 * dv2)
            )
            grad[j] -= scale * gj
    L = ws[30 : 30 + m * m].reshape((m, m))
    st = jjt_chol(J, m, L)
    if st != OK:
        return st
    zz = ws[66:72]
    for j in range(6):
        zz[j] = -grad[j]
    null_project_w(J, L, m, zz, qs, scratch[72:])
    xi = ap[9]
    sp = 0.0
    for j in range(6):
        qs[j] = xi * qs[j]
        sp += qs[j] * qs[j]
    speed = math.sqrt(sp)
    if speed > ap[16]:
        f = ap[16] / speed
        for j in range(6):
            qs[j] *= f
    return OK


# ------------------------------------------------------------------------------ method 2
@njit(cache=True)
def _secular_root(v2, at):
    """obstacle._secular_root: smallest root of sum v2_k / (at_k - lam)^2 = 1."""
    amin = min(at[0], min(at[1], at[2]))
    lo = amin - math.sqrt(v2[0] + v2[1] + v2[2])
    lam = lo
    for _ in range(60):
        s = 0.0
        ds = 0.0
        for k in range(3):
            r = at[k] - lam
            t = v2[k] / (r * r)
            s += t
            ds += 2.0 * t / r
        if s == 0.0:
            return lam
        psi = s**-0.5 - 1.0
        dpsi = -0.5 * s**-1.5 * ds
        new = lam - psi / dpsi if dpsi != 0.0 else lam
        if new >= amin:
            new = 0.5 * (lam + amin)
        if new < lo:
            new = lo
        if abs(new - lam) <= 1e-15 * (1.0 + abs(amin)):
            return new
        lam = new
    return lam


@njit(cache=True)
def _norm3(a0, a1, a2):
    return math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)


@njit(cache=True)
def _angle(a0, a1, a2, b0, b1, b2):
    x0, x1, x2 = _cr(a0, a1, a2, b0, b1, b2)
    return math.atan2(_norm3(x0, x1, x2), a0 * b0 + a1 * b1 + a2 * b2)


@njit(cache=True)
def torques_torque(q, ap, tau):
    """RepulsiveTorques.torque (method 2), closest points by the secular-equation root.

    The numpy method's default solver ("eigen") takes the same root as the smallest real
    eigenvalue of the 6x6 H0 (3.54); both converge to it to rounding (tests compare them)."""
    o = np.empty((4, 3))
    z = np.empty((3, 3))
    arm_geometry(q, o, z)
    c = ap[0:3]
    rad = ap[3]
    n = np.empty(3)
    for j in range(6):
        tau[j] = 0.0
    g = np.empty(2)
    for k in range(2):
        d, _ = segment(o, k + 1, k + 2, c, n)
        g[k] = gate(d, ap[4 + k], ap[6])
    if g[0] == 0.0 and g[1] == 0.0:
        return OK
    literal = ap[16] != 0.0
    ex = np.empty(3)
    ey = np.empty(3)
    ez = np.empty(3)
    cen = np.empty(3)
    x0 = np.empty(3)
    v2 = np.empty(3)
    at = np.empty(3)
    ax = np.empty(3)
    il = np.empty(3)
    ib = np.empty(3)
    for k in range(2):
        if g[k] <= 0.0:
            continue
        i = k + 2
        # ellipsoid frame (obstacle._link_ellipsoid_frames)
        s0 = o[i, 0] - o[i - 1, 0]
        s1 = o[i, 1] - o[i - 1, 1]
        s2 = o[i, 2] - o[i - 1, 2]
        ns = 1.0 / _norm3(s0, s1, s2)
        ex[0] = ns * s0
        ex[1] = ns * s1
        ex[2] = ns * s2
        zi0 = z[i - 1, 0]
        zi1 = z[i - 1, 1]
        zi2 = z[i - 1, 2]
        dz = zi0 * ex[0] + zi1 * ex[1] + zi2 * ex[2]
        t0 = zi0 - dz * ex[0]
        t1 = zi1 - dz * ex[1]
        t2 = zi2 - dz * ex[2]
        nz = 1.0 / _norm3(t0, t1, t2)
        ez[0] = nz * t0
        ez[1] = nz * t1
        ez[2] = nz * t2
        ey[0], ey[1], ey[2] = _cr(ez[0], ez[1], ez[2], ex[0], ex[1], ex[2])
        for r in range(3):
            cen[r] = 0.5 * (o[i - 1, r] + o[i, r])
            ax[r] = ap[10 + 3 * k + r]
        # step 1: closest point of the link ellipsoid to the obstacle centre (3.55)
        w0 = cen[0] - c[0]
        w1 = cen[1] - c[1]
        w2 = cen[2] - c[2]
        x0[0] = ex[0] * w0 + ex[1] * w1 + ex[2] * w2
        x0[1] = ey[0] * w0 + ey[1] * w1 + ey[2] * w2
        x0[2] = ez[0] * w0 + ez[1] * w1 + ez[2] * w2
        for r in range(3):
            vr = x0[r] / math.sqrt(ax[r])
            v2[r] = vr * vr
            at[r] = 1.0 / ax[r]
        lam = _secular_root(v2, at)
        xc0 = lam * ax[0] * x0[0] / (lam * ax[0] - 1.0)
        xc1 = lam * ax[1] * x0[1] / (lam * ax[1] - 1.0)
        xc2 = lam * ax[2] * x0[2] / (lam * ax[2] - 1.0)
        d1 = _norm3(xc0, xc1, xc2)
        if ax[0] * x0[0] ** 2 + ax[1] * x0[1] ** 2 + ax[2] * x0[2] ** 2 < 1.0:
            d1 = -d1
        for r in range(3):
            il[r] = c[r] + ex[r] * xc0 + ey[r] * xc1 + ez[r] * xc2
        # step 2: closest point of the sphere to I^i (closed form)
        u0 = il[0] - c[0]
        u1 = il[1] - c[1]
        u2 = il[2] - c[2]
        nu = _norm3(u0, u1, u2)
        if nu > 0.0:
            f = rad / nu
            ib[0] = c[0] + f * u0
            ib[1] = c[1] + f * u1
            ib[2] = c[2] + f * u2
        else:
            ib[0] = c[0]
            ib[1] = c[1]
            ib[2] = c[2]
        gap = _norm3(ib[0] - il[0], ib[1] - il[1], ib[2] - il[2])
        delta = -gap if (nu < rad or d1 < 0.0) else gap
        if not literal:
            oi0 = o[i - 1, 0]
            oi1 = o[i - 1, 1]
            oi2 = o[i - 1, 2]
            if delta > 0.0:
                gg0 = ib[0] - il[0]
                gg1 = ib[1] - il[1]
                gg2 = ib[2] - il[2]
                f = 1.0 / _norm3(gg0, gg1, gg2)
                n0 = f * gg0
                n1 = f * gg1
                n2 = f * gg2
                margin = _angle(
                    il[0] - oi0, il[1] - oi1, il[2] - oi2, ib[0] - oi0, ib[1] - oi1, ib[2] - oi2
                )
            else:
                w0 = il[0] - cen[0]
                w1 = il[1] - cen[1]
                w2 = il[2] - cen[2]
                p0 = ax[0] * (ex[0] * w0 + ex[1] * w1 + ex[2] * w2)
                p1 = ax[1] * (ey[0] * w0 + ey[1] * w1 + ey[2] * w2)
                p2 = ax[2] * (ez[0] * w0 + ez[1] * w1 + ez[2] * w2)
                n0 = (p0 * ex[0] + p1 * ey[0]) + p2 * ez[0]
                n1 = (p0 * ex[1] + p1 * ey[1]) + p2 * ez[1]
                n2 = (p0 * ex[2] + p1 * ey[2]) + p2 * ez[2]
                f = 1.0 / _norm3(n0, n1, n2)
                n0 *= f
                n1 *= f
                n2 *= f
                margin = 0.0
            scale = -ap[7 + k] * g[k] / max(margin, ap[9])
            for j in range(i):
                a0, a1, a2 = _cr(
                    z[j, 0], z[j, 1], z[j, 2],
                    il[0] - o[j, 0], il[1] - o[j, 1], il[2] - o[j, 2],
                )
                wn = _norm3(a0, a1, a2)
                if wn > 1e-12:
                    tau[j] += scale * (a0 * n0 + a1 * n1 + a2 * n2) / wn
        else:
            margin = _angle(il[0], il[1], il[2], ib[0], ib[1], ib[2]) if delta > 0.0 else 0.0
            gg0 = ib[0] - il[0]
            gg1 = ib[1] - il[1]
            gg2 = ib[2] - il[2]
            gn = _norm3(gg0, gg1, gg2)
            if gn > 0.0:
                f = 1.0 / gn
                n0 = f * gg0
                n1 = f * gg1
                n2 = f * gg2
            else:
                n0 = 0.0
                n1 = 0.0
                n2 = 0.0
            if abs(il[0]) > 1e-12:
                r0 = -(il[1] + il[2]) / il[0]
                r1 = 1.0
                r2 = 1.0
            else:
                r0 = 1.0
                r1 = 0.0
                r2 = 0.0
            f = 1.0 / _norm3(r0, r1, r2)
            r0 *= f
            r1 *= f
            r2 *= f
            tau[i - 1] += ap[7 + k] * g[k] * (n0 * r0 + n1 * r1 + n2 * r2) / max(margin, ap[9])
    return OK
