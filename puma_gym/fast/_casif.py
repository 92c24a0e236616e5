"""Compiled CASIF1 / CASIF2 step (thesis ch. 5): the law, the fuzzy regressor and one explicit
Euler step of the adaptive laws, the expressions of the numpy reference
:mod:`puma_gym.control.casif` (and :class:`puma_gym.control.fuzzy.FuzzySystem`) evaluated
faster: the Gaussian memberships by a vectorised exponential (:func:`exp_nonpositive`), the
normalisation by one reciprocal per input. The two agree to a few ulps per step
(tests/fast/test_casif.py holds them to 1e-9 relative, the tolerance of every kernel test).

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
    "exp_nonpositive", "row_width",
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


_LN2_HI = 6.93147180369123816490e-01  # ln 2 split in two (Cody-Waite): n ln2_hi is exact
_LN2_LO = 1.90821492927058770002e-10
_EXP_FLOOR = -708.0  # e^-708 = 3.3e-308, near the subnormals: below, taken as 0 (2^n is
# then built from exponent bits; _TOT_MIN sends such memberships to the direct formula)
_TOT_MIN = 1e-300  # membership sums below it: the reference's arithmetic (see _divided)


@njit(cache=True, fastmath={"contract"})
def exp_nonpositive(x, out, bits):
    """``out[i] = e^x[i]`` for ``x[i] <= 0``, within 1 ulp of ``math.exp`` (0 below -708,
    NaN for NaN); ``bits``: an int64 scratch of x's size. ``out`` may be ``x``, but give it
    another array: the compiler keeps an aliased loop scalar, slower than libm's ``exp``.

    Why not ``math.exp``: a loop of libm calls cannot be vectorised, and the 60 Gaussian
    memberships of a CASIF step were a third of the law's cost. This loop is arithmetic only
    (range reduction by ln 2 with a two-part constant, a degree-13 Taylor polynomial on
    |r| <= ln2 / 2 whose truncation error is below 2e-17, 2^n from its exponent bits), which
    the compiler vectorises. tests/fast/test_casif.py holds it to ``np.exp``."""
    size = x.size
    for i in range(size):
        v = x[i]
        vc = v if v > _EXP_FLOOR else _EXP_FLOOR
        n = math.floor(vc * 1.4426950408889634 + 0.5)  # 1 / ln 2
        r = (vc - n * _LN2_HI) - n * _LN2_LO
        p = 1.0 / 6227020800.0
        p = p * r + 1.0 / 479001600.0
        p = p * r + 1.0 / 39916800.0
        p = p * r + 1.0 / 3628800.0
        p = p * r + 1.0 / 362880.0
        p = p * r + 1.0 / 40320.0
        p = p * r + 1.0 / 5040.0
        p = p * r + 1.0 / 720.0
        p = p * r + 1.0 / 120.0
        p = p * r + 1.0 / 24.0
        p = p * r + 1.0 / 6.0
        p = p * r + 0.5
        p = p * r + 1.0
        p = p * r + 1.0
        out[i] = p if v >= _EXP_FLOOR else (0.0 if v < _EXP_FLOOR else v)  # v: NaN
        bits[i] = (np.int64(n) + 1023) << 52  # the float64 2^n, n >= -1021
    scale = bits[:size].view(np.float64)
    for i in range(size):
        out[i] *= scale[i]


@njit(cache=True)
def _memberships(st, ci, q, qd, mu, z2, bits):
    """Memberships, not normalised, of both inputs of every joint (FuzzySystem.regressor)
    into ``mu``: joint i's n_sets[0] sets of q_i from i (n_sets[0] + n_sets[1]), then its
    n_sets[1] sets of qd_i. The inputs are clipped to the outer centres (shoulders). All 12
    inputs at once, so that the Gaussians' exponentials run as one vectorised loop; ``z2``
    and ``bits`` are its scratch."""
    gauss = ci[CI.SHAPE] == SHAPE_GAUSSIAN
    m0 = ci[CI.N_SETS]
    per = m0 + ci[CI.N_SETS + 1]
    for i in range(6):
        for j in range(2):
            m = ci[CI.N_SETS + j]
            c0 = J.CENTRES + MAX_SETS * j
            x = q[i] if j == 0 else qd[i]
            xc = min(max(x, st[i, c0]), st[i, c0 + m - 1])
            inv = st[i, J.INV + j]
            o = i * per + j * m0
            for k in range(m):
                z = (xc - st[i, c0 + k]) * inv
                if gauss:
                    z2[o + k] = -(z * z)
                else:
                    mu[o + k] = max(1.0 - abs(z), 0.0)
    if gauss:  # out of place: aliased arrays would keep the loop scalar
        exp_nonpositive(z2[:6 * per], mu[:6 * per], bits)


@njit(cache=True)
def _divided(ci, mu, z2, o, m):
    """Normalise mu[o:o+m] by the reference's own arithmetic (libm ``exp`` of the stored -z^2
    for Gaussian sets, then one division per membership): the fallback for sets so narrow
    (``crossing`` of about 1e-150 and below) that an input's memberships all fall near or
    below the subnormals, where one reciprocal of their sum would overflow."""
    if ci[CI.SHAPE] == SHAPE_GAUSSIAN:
        for k in range(m):
            mu[o + k] = math.exp(z2[o + k])
    tot = 0.0
    for k in range(m):
        tot += mu[o + k]
    for k in range(m):
        mu[o + k] = mu[o + k] / tot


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


CASIF_WS = 36 * MAX_SETS + MAX_SETS * MAX_SETS + 12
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
    # the scratch: the memberships (up to 12 MAX_SETS, laid out as _memberships says), the
    # current joint's regressor row, the projection's steps, -z^2 of the Gaussian sets and
    # the exponent bits of their exponentials
    mu = scratch[:12 * MAX_SETS]
    per = m0 + m1
    o = 12 * MAX_SETS
    w = scratch[o:o + m_tot]
    step = scratch[o + m_tot:o + m_tot + 6]
    step_phi = scratch[o + m_tot + 6:o + m_tot + 12]
    o += m_tot + 12
    z2 = scratch[o:o + 12 * MAX_SETS]
    bits = scratch[o + 12 * MAX_SETS:o + 24 * MAX_SETS].view(np.int64)
    _memberships(st, ci, q, qd, mu, z2, bits)
    leak = st[0, J.LEAK]
    sw_kind = ci[CI.SWITCH]
    # st[i, X], not a row view r = st[i]: each view costs a reference count, ~8 % of the step
    for i in range(6):
        s = (qd_d[i] - qd[i]) + st[i, J.LAM] * (q_d[i] - q[i])
        s_out[i] = s
        o0 = i * per  # joint i's memberships of q_i, then of qd_i at o1
        o1 = i * per + m0
        tot0 = 0.0
        for a in range(m0):
            tot0 += mu[o0 + a]
        tot1 = 0.0
        for b in range(m1):
            tot1 += mu[o1 + b]
        # w_k = (mu0_a / sum mu0) (mu1_b / sum mu1), by one reciprocal per input
        if tot0 > _TOT_MIN:
            inv0 = 1.0 / tot0
        else:
            _divided(ci, mu, z2, o0, m0)
            inv0 = 1.0
        if tot1 > _TOT_MIN:
            inv1 = 1.0 / tot1
        else:
            _divided(ci, mu, z2, o1, m1)
            inv1 = 1.0
        for b in range(m1):
            mu[o1 + b] *= inv1
        for a in range(m0):
            na = mu[o0 + a] * inv0
            for b in range(m1):
                w[a * m1 + b] = na * mu[o1 + b]
        fuzzy = 0.0
        if law == LAW_CASIF1:
            for k in range(m_tot):
                fuzzy += w[k] * st[i, THETA + k]
            sw = st[i, J.SW] * _switch(sw_kind, s, st[i, J.PHI])
            u = fuzzy + (0.5 * st[i, J.F] + st[i, J.KS]) * s + sw
        else:
            for k in range(m_tot):
                fuzzy += w[k] * (st[i, THETA + k] + st[i, THETA + m_tot + k])
            u = fuzzy + st[i, J.SW] * _switch(sw_kind, s, st[i, J.PHI]) + st[i, J.KS] * s
        tau[i] = u
        # adaptation (explicit Euler), after the torque is formed
        if leak > 0.0:  # sigma-modification at the old values, rate capped at 1/dt
            c = min(dt * leak, 1.0)
            for k in range(m_tot):
                st[i, THETA + k] -= c * (st[i, THETA + k] - st[i, J.THETA0])
            if law == LAW_CASIF1:
                st[i, J.F] -= c * (st[i, J.F] - st[i, J.F0])
            else:
                for k in range(m_tot):
                    st[i, THETA + m_tot + k] -= c * (st[i, THETA + m_tot + k] - 0.0)
            st[i, J.SW] -= c * (st[i, J.SW] - st[i, J.SW0])
        if law == LAW_CASIF1:
            dtheta = (dt * st[i, J.ETA]) * s
            for k in range(m_tot):
                st[i, THETA + k] += dtheta * w[k]
            st[i, J.F] += (0.5 * dt) * st[i, J.RATE2] * (s * s)
            st[i, J.SW] += (dt * st[i, J.RATE_SW]) * abs(s)
            step[i] = abs(dtheta)
        else:
            ds = dt * s
            dtheta = st[i, J.ETA] * ds
            dtheta_phi = st[i, J.RATE2] * ds
            for k in range(m_tot):
                st[i, THETA + k] += dtheta * w[k]
                st[i, THETA + m_tot + k] += dtheta_phi * w[k]
            st[i, J.SW] += (dt * st[i, J.RATE_SW]) * abs(s)
            step[i] = abs(dtheta)
            step_phi[i] = abs(dtheta_phi)
    if ci[CI.PROJECT] != 0:
        _project(st, m_tot, THETA, J.BOUND, step)
        if law == LAW_CASIF2:
            _project(st, m_tot, THETA + m_tot, J.BOUND_PHI, step_phi)
        for i in range(6):
            st[i, J.SW] = min(st[i, J.SW], st[i, J.SW_MAX])
            if law == LAW_CASIF1:
                st[i, J.F] = min(st[i, J.F], st[i, J.F_MAX])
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
