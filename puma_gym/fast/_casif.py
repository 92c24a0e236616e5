"""Compiled CASIF1 / CASIF2 step (thesis ch. 5): the law, the fuzzy regressor and one explicit
Euler step of the adaptive laws, the same expressions in the same order as the numpy
reference :mod:`puma_gym.control.casif` (and :class:`puma_gym.control.fuzzy.FuzzySystem`).

State and parameters live in one float64 array ``st`` of shape (6, W), one row per joint
(the laws are decentralised: joint i reads only row i, except the theta projection's test,
which the reference makes over all six joints at once). Row layout :data:`JOINT_LAYOUT`
(fixed fields), then two variable regions of M = n_sets[0] * n_sets[1] entries each: the
rule consequents theta at ``THETA = JOINT_LAYOUT.size`` and theta_phi (CASIF2) after them,
so W = :func:`row_width` (M). The numpy controller keeps its adaptive parameters in views of
the same array (``CasifBase.kernel_state``), so the two backends share one state and can
hand over mid-episode.

The integer parameters (``ci``, 8 int64, the stack's controller ints) follow
:data:`CI_LAYOUT`.

Fuzzy system: when the row's ``BUILT`` flag is 0 (after ``reset`` with the default, anchored
fuzzy system) the first step builds the membership centres from that step's q_d (or the
given ranges) and initialises the adaptive parameters, as ``CasifBase._ensure_fuzzy`` does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from puma_gym.fast._kin import OK
from puma_gym.fast.layout import Layout

__all__ = [
    "CASIF_WS", "CI_LAYOUT", "JOINT_LAYOUT", "MAX_SETS", "casif_compute", "casif_compute_w",
    "row_width",
]

MAX_SETS = 16
"""Largest number of fuzzy sets per input the compiled kernel holds (more: numpy path)."""

LAW_CASIF1 = 1
LAW_CASIF2 = 2
SHAPE_GAUSSIAN = 0
SHAPE_TRIANGULAR = 1
SWITCH_SIGN, SWITCH_SAT, SWITCH_TANH = 0, 1, 2  # as pieces._SWITCH

CI_LAYOUT = Layout("CasifInts", [
    ("LAW", 1),  # LAW_CASIF1 or LAW_CASIF2
    ("SWITCH", 1),  # SWITCH_*
    ("PROJECT", 1),  # 1: bound="projection", 0: "none"
    ("SHAPE", 1),  # SHAPE_* of the membership functions
    ("N_SETS", 2),  # sets per input (q_i, qd_i)
    ("HAS_RANGE", 2),  # 1: q_range / qd_range given, 0: anchored half-widths
])
CI = CI_LAYOUT.at

JOINT_LAYOUT = Layout("CasifJoint", [
    # ---- parameters (written once by CasifBase from its arguments)
    ("LAM", 1),  # surface slope lambda_i (1/s)
    ("PHI", 1),  # boundary layer (rad/s)
    ("KS", 1),  # linear gain on S (N m s/rad): CASIF1 kd_i, CASIF2 K_i ("ks") or 0
    ("ETA", 1),  # consequent adaptation rate eta_i
    ("RATE2", 1),  # CASIF1 gamma_i (f), CASIF2 sigma_i (theta_phi)
    ("RATE_SW", 1),  # switching-gain rate: CASIF1 delta_i (d), CASIF2 rho_i (eps)
    ("SW_MAX", 1),  # switching-gain bound (N m): d_max_i / eps_max_i
    ("F_MAX", 1),  # CASIF1 bound on f_i (N m s/rad)
    ("THETA_MAX", 1),  # consequent bound (N m)
    ("THETA0", 1),  # initial consequents (N m)
    ("SW0", 1),  # initial switching gain d_i(0) / eps_i(0) (N m)
    ("F0", 1),  # CASIF1 initial f_i
    ("LEAK", 1),  # sigma-modification rate (1/s), the same on every row
    ("Q_RANGE", 2), ("QD_RANGE", 2),  # given input ranges [low, high] (rad, rad/s)
    ("Q_HALF", 1), ("QD_HALF", 1),  # anchored half-widths (rad, rad/s)
    ("WIDTH", 1),  # gaussian width factor 2 sqrt(2 ln(1/crossing)) (FuzzySystem)
    ("GRID", 2 * MAX_SETS),  # linspace(0, 1, n_sets[j]) of input j at GRID + MAX_SETS j
    # ---- state
    ("BUILT", 1),  # 1 once the fuzzy system of this episode exists
    ("ANCHOR", 1),  # q_d_i (rad) the anchored sets were centred on
    ("CENTRES", 2 * MAX_SETS),  # set centres of input j at CENTRES + MAX_SETS j
    ("INV", 2),  # inverse scale of input j (1/spacing, or width / (sqrt 2 spacing))
    ("SW", 1),  # switching gain d_i / eps_i (N m)
    ("F", 1),  # CASIF1 f_i (N m s/rad)
    ("BOUND", 1), ("BOUND_PHI", 1),  # running bounds of max_k |theta_ik|, |theta_phi_ik|
])
J = JOINT_LAYOUT.at
THETA = JOINT_LAYOUT.size
"""Row offset of the M rule consequents theta_i; theta_phi_i follow at THETA + M."""


def row_width(n_rules: int) -> int:
    """W, the row width of the state array for ``n_rules`` rules per joint."""
    return THETA + 2 * int(n_rules)


@njit(cache=True)
def _build(st, ci, q_d):
    """The anchored fuzzy system of ``CasifBase._build_fuzzy`` and the initial parameters of
    ``_init_params`` (theta = theta0, theta_phi = 0, the gains at their initial values)."""
    m_tot = ci[CI.N_SETS] * ci[CI.N_SETS + 1]
    for i in range(6):
        r = st[i]
        for j in range(2):
            if ci[CI.HAS_RANGE + j] != 0:
                lo = r[J.Q_RANGE + 2 * j]
                hi = r[J.Q_RANGE + 2 * j + 1]
            elif j == 0:
                lo = q_d[i] - r[J.Q_HALF]
                hi = q_d[i] + r[J.Q_HALF]
            else:
                lo = -r[J.QD_HALF]
                hi = r[J.QD_HALF]
            m = ci[CI.N_SETS + j]
            span = hi - lo
            for k in range(m):
                r[J.CENTRES + MAX_SETS * j + k] = lo + span * r[J.GRID + MAX_SETS * j + k]
            spacing = span / (m - 1)
            if ci[CI.SHAPE] == SHAPE_GAUSSIAN:
                r[J.INV + j] = r[J.WIDTH] / (math.sqrt(2.0) * spacing)
            else:
                r[J.INV + j] = 1.0 / spacing
        r[J.ANCHOR] = q_d[i]
        r[J.BUILT] = 1.0
        for k in range(m_tot):
            r[THETA + k] = r[J.THETA0]
            r[THETA + m_tot + k] = 0.0
        r[J.BOUND] = abs(r[J.THETA0])
        r[J.BOUND_PHI] = 0.0
        r[J.SW] = r[J.SW0]
        r[J.F] = r[J.F0]


@njit(cache=True)
def _memberships(r, ci, j, x, mu):
    """Normalised memberships of input j at x (FuzzySystem.regressor, one joint)."""
    m = ci[CI.N_SETS + j]
    c0 = J.CENTRES + MAX_SETS * j
    xc = min(max(x, r[c0]), r[c0 + m - 1])  # shoulders: clipped to the outer centres
    inv = r[J.INV + j]
    tot = 0.0
    for k in range(m):
        z = (xc - r[c0 + k]) * inv
        if ci[CI.SHAPE] == SHAPE_GAUSSIAN:
            v = math.exp(-(z * z))
        else:
            v = max(1.0 - abs(z), 0.0)
        mu[k] = v
        tot += v
    for k in range(m):
        mu[k] = mu[k] / tot


@njit(cache=True)
def _switch(kind, s, phi):
    if kind == SWITCH_SAT:
        return min(max(s / phi, -1.0), 1.0)
    if kind == SWITCH_TANH:
        return math.tanh(s / phi)
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0 * s  # np.sign: 0 for 0, NaN for NaN


CASIF_WS = 2 * MAX_SETS + MAX_SETS * MAX_SETS + 12
"""Scratch floats :func:`casif_compute_w` needs (any number of sets the kernel holds)."""


@njit(cache=True)
def casif_compute(q, qd, q_d, qd_d, dt, ci, st, tau, s_out):
    """:func:`casif_compute_w` with a scratch of its own."""
    return casif_compute_w(q, qd, q_d, qd_d, dt, ci, st, tau, s_out, np.empty(CASIF_WS))


@njit(cache=True)
def casif_compute_w(q, qd, q_d, qd_d, dt, ci, st, tau, s_out, scratch):
    """Joint torques (N m) into ``tau`` and S (rad/s) into ``s_out`` of CASIF1 (5.10) or
    CASIF2 (5.42) [+ K S], then one explicit Euler step of the adaptive laws into ``st``
    (see the module docstring); q, qd (rad, rad/s) measured, q_d, qd_d the joint reference,
    dt (s) the control period. Status OK."""
    law = ci[CI.LAW]
    m0 = ci[CI.N_SETS]
    m1 = ci[CI.N_SETS + 1]
    m_tot = m0 * m1
    if st[0, J.BUILT] == 0.0:
        _build(st, ci, q_d)
    # the scratch (>= 2 MAX_SETS + M + 12 floats): the two membership rows, the current
    # joint's regressor row, the projection's steps
    mu0 = scratch[:MAX_SETS]
    mu1 = scratch[MAX_SETS:2 * MAX_SETS]
    w = scratch[2 * MAX_SETS:2 * MAX_SETS + m_tot]
    step = scratch[2 * MAX_SETS + m_tot:2 * MAX_SETS + m_tot + 6]
    step_phi = scratch[2 * MAX_SETS + m_tot + 6:]
    leak = st[0, J.LEAK]
    sw_kind = ci[CI.SWITCH]
    for i in range(6):
        r = st[i]
        s = (qd_d[i] - qd[i]) + r[J.LAM] * (q_d[i] - q[i])
        s_out[i] = s
        _memberships(r, ci, 0, q[i], mu0)
        _memberships(r, ci, 1, qd[i], mu1)
        for a in range(m0):
            for b in range(m1):
                w[a * m1 + b] = mu0[a] * mu1[b]
        fuzzy = 0.0
        if law == LAW_CASIF1:
            for k in range(m_tot):
                fuzzy += w[k] * r[THETA + k]
            u = fuzzy + (0.5 * r[J.F] + r[J.KS]) * s + r[J.SW] * _switch(sw_kind, s, r[J.PHI])
        else:
            for k in range(m_tot):
                fuzzy += w[k] * (r[THETA + k] + r[THETA + m_tot + k])
            u = fuzzy + r[J.SW] * _switch(sw_kind, s, r[J.PHI]) + r[J.KS] * s
        tau[i] = u
        # adaptation (explicit Euler), after the torque is formed
        if leak > 0.0:  # sigma-modification at the old values, rate capped at 1/dt
            c = min(dt * leak, 1.0)
            for k in range(m_tot):
                r[THETA + k] -= c * (r[THETA + k] - r[J.THETA0])
            if law == LAW_CASIF1:
                r[J.F] -= c * (r[J.F] - r[J.F0])
            else:
                for k in range(m_tot):
                    r[THETA + m_tot + k] -= c * (r[THETA + m_tot + k] - 0.0)
            r[J.SW] -= c * (r[J.SW] - r[J.SW0])
        if law == LAW_CASIF1:
            st_i = (dt * r[J.ETA]) * s
            for k in range(m_tot):
                r[THETA + k] += st_i * w[k]
            r[J.F] += (0.5 * dt) * r[J.RATE2] * (s * s)
            r[J.SW] += (dt * r[J.RATE_SW]) * abs(s)
            step[i] = abs(st_i)
        else:
            ds = dt * s
            st_i = r[J.ETA] * ds
            sp_i = r[J.RATE2] * ds
            for k in range(m_tot):
                r[THETA + k] += st_i * w[k]
                r[THETA + m_tot + k] += sp_i * w[k]
            r[J.SW] += (dt * r[J.RATE_SW]) * abs(s)
            step[i] = abs(st_i)
            step_phi[i] = abs(sp_i)
    if ci[CI.PROJECT] != 0:
        _project(st, m_tot, THETA, J.BOUND, step)
        if law == LAW_CASIF2:
            _project(st, m_tot, THETA + m_tot, J.BOUND_PHI, step_phi)
        for i in range(6):
            r = st[i]
            r[J.SW] = min(r[J.SW], r[J.SW_MAX])
            if law == LAW_CASIF1:
                r[J.F] = min(r[J.F], r[J.F_MAX])
    return OK


@njit(cache=True)
def _project(st, m_tot, off, bound_at, step):
    """``CasifBase._project_theta``: the running bounds grow by the step; when one exceeds
    theta_max (on any joint) every row is clipped and the bounds recomputed."""
    over = False
    for i in range(6):
        st[i, bound_at] += step[i]
        if st[i, bound_at] > st[i, J.THETA_MAX]:
            over = True
    if not over:
        return
    for i in range(6):
        r = st[i]
        lim = r[J.THETA_MAX]
        top = 0.0
        for k in range(m_tot):
            v = min(max(r[off + k], -lim), lim)
            r[off + k] = v
            top = max(top, abs(v))
        r[bound_at] = top
