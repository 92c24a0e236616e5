"""Closed-form dynamics of the PUMA 560 ("significant terms" model), pure numpy.

Equations of motion (SPEC section 2, docs/DESIGN.md)::

    A(q) qdd + C(q, qd) qd + G(q) + G_load(q) + F(qd) = tau

* ``A(q)`` (kg m^2): the closed-form "significant terms" inertia matrix of the thesis,
  Annex 4 (Armstrong, Khatib & Burdick 1986, motor inertias included on the diagonal).
  Only q2..q5 appear; the non-zero entries are a11, a12, a13, a22, a23, a33, a34, a35,
  a44, a55, a66 (and their symmetric counterparts).
* ``C(q, qd)`` (kg m^2/s): Coriolis/centrifugal matrix from the Christoffel symbols of A,
  ``C_ij = sum_k 1/2 (dA_ij/dq_k + dA_ik/dq_j - dA_jk/dq_i) qd_k``. It is exact for this
  A and makes ``Adot - 2 C`` skew-symmetric (passivity). The thesis's printed b_ijk /
  c_ij tables are OCR-garbled and are *not* used (SPEC section 2).
* ``G(q)`` (N m): gravity terms g1..g6 of Annex 4, the torque that holds the arm still.
  It is **not** an exact gradient of a potential: the closed form keeps ``0.25 C23`` in g3
  without its partner in g2, and keeps the wrist terms in g4, g5 without their
  ``-0.028 (S23 C5 + C23 C4 S5)`` partners in g2, g3 (see ``tests/robot/test_dynamics.py``).
* ``G_load(q)`` (N m): holding torque of a weight W (N) at the tool point,
  ``-Jv^T (0, 0, -W) = W dz_T/dq`` (z_T: height of the tool point, m), added like G.
* ``F(qd)`` (N m): the thesis's asymmetric Coulomb + viscous joint friction on joints 1-3
  (``params.FRICTION_*``), exactly 0 at ``qd == 0``; optionally a small wrist friction
  (``WRIST_FRICTION_*`` below), off by default.

Everything is written with scalar ``math`` trigonometry on Python floats (one ``sin``/
``cos`` per angle per call) because the plant calls it at 1 kHz (four times per RK4 step);
``forward_dynamics`` solves ``A qdd = tau - bias`` with a Cholesky factorisation that
exploits the fixed sparsity of A (never an explicit inverse).

Units: q rad, qd rad/s, qdd rad/s^2, torques N m, lengths m, weights N.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import (
    DEFAULT_TOOL_LENGTH,
    FRICTION_COULOMB_NEG,
    FRICTION_COULOMB_POS,
    FRICTION_VISCOUS_NEG,
    FRICTION_VISCOUS_POS,
    MDH_A_PREV,
    MDH_D,
    N_JOINTS,
    validate_tool_length,
)

__all__ = [
    "ANNEX4",
    "Annex4",
    "WRIST_FRICTION_COULOMB_POS",
    "WRIST_FRICTION_COULOMB_NEG",
    "WRIST_FRICTION_VISCOUS",
    "mass_matrix",
    "mass_matrix_derivatives",
    "coriolis_matrix",
    "coriolis_torque",
    "gravity_torque",
    "friction_torque",
    "payload_torque",
    "PAYLOAD_JACOBIANS",
    "inverse_dynamics",
    "forward_dynamics",
    "DynamicsModel",
    "ClosedFormModel",
]

# --- optional wrist friction (not in the thesis; SPEC **decide**: off by default) -------
# Source: Corke's Robotics Toolbox ``mdl_puma560.m`` (Corke & Armstrong-Helouvry 1994,
# "A search for consensus among model parameters reported for the PUMA 560 robot"), motor
# side values B (N m s/rad) and Tc (N m) of joints 4-6 with gear ratios G = 76.0364,
# 71.923, 76.686, reflected to the joint side: Coulomb = Tc G, viscous = B G^2.
WRIST_FRICTION_COULOMB_POS: tuple[float, float, float] = (
    11.2e-3 * 76.0364,
    9.26e-3 * 71.923,
    3.96e-3 * 76.686,
)
"""Joint-side Coulomb friction of joints 4-6 for qd > 0 (N m), about (0.85, 0.67, 0.30)."""
WRIST_FRICTION_COULOMB_NEG: tuple[float, float, float] = (
    -16.9e-3 * 76.0364,
    -14.5e-3 * 71.923,
    -10.5e-3 * 76.686,
)
"""Joint-side Coulomb friction of joints 4-6 for qd < 0 (N m), about (-1.29, -1.04, -0.81)."""
WRIST_FRICTION_VISCOUS: tuple[float, float, float] = (
    71.2e-6 * 76.0364**2,
    82.6e-6 * 71.923**2,
    36.7e-6 * 76.686**2,
)
"""Joint-side viscous friction of joints 4-6 (N m s/rad), about (0.41, 0.43, 0.22)."""


class Annex4(NamedTuple):
    """The coefficients of the thesis's Annex 4 closed-form model (Armstrong, Khatib & Burdick
    1986), signed as they enter the sums. Field ``aij_<monomial>`` multiplies that monomial
    of sines/cosines in the inertia entry a_ij (kg m^2; ``_1`` is the constant term);
    ``gi_<monomial>`` in the gravity term g_i (N m). The partial derivatives of A (Coriolis
    terms) are formed from the same fields. The one table of these numbers: the numpy model
    below and the compiled kernels (:mod:`puma_gym.fast._ctrl`) both read :data:`ANNEX4`.
    """

    a11_1: float
    a11_c2c2: float
    a11_s23s23: float
    a11_c2s23: float
    a12_s2: float
    a12_c23: float
    a12_c2: float
    a13_c23: float
    a13_s23: float
    a22_1: float
    a22_s3: float
    a23_1: float
    a23_s3: float
    a23_c3: float
    a33_1: float
    a34_s4s5: float
    a35_c4c5: float
    a44_1: float
    a55_1: float
    a66_1: float
    g2_c2: float
    g2_s23: float
    g2_s2: float
    g3_s23: float
    g3_c23: float
    g4_s23s4s5: float
    g5_wrist: float  # multiplies (C23 S5 + S23 C4 C5)


ANNEX4 = Annex4(
    a11_1=2.57, a11_c2c2=1.38, a11_s23s23=0.30, a11_c2s23=0.744,
    a12_s2=0.69, a12_c23=-0.134, a12_c2=0.0238,
    a13_c23=-0.134, a13_s23=-0.00397,
    a22_1=6.79, a22_s3=0.744,
    a23_1=0.333, a23_s3=0.372, a23_c3=-0.011,
    a33_1=1.16, a34_s4s5=-0.00125, a35_c4c5=0.00125,
    a44_1=0.2, a55_1=0.18, a66_1=0.19,
    g2_c2=-37.2, g2_s23=-8.4, g2_s2=1.02,
    g3_s23=-8.4, g3_c23=0.25,
    g4_s23s4s5=0.028, g5_wrist=-0.028,
)
"""Annex 4 coefficients (see :class:`Annex4`)."""

_FC_POS = tuple(float(v) for v in FRICTION_COULOMB_POS[:3]) + WRIST_FRICTION_COULOMB_POS
_FV_POS = tuple(float(v) for v in FRICTION_VISCOUS_POS[:3]) + WRIST_FRICTION_VISCOUS
_FC_NEG = tuple(float(v) for v in FRICTION_COULOMB_NEG[:3]) + WRIST_FRICTION_COULOMB_NEG
_FV_NEG = tuple(float(v) for v in FRICTION_VISCOUS_NEG[:3]) + WRIST_FRICTION_VISCOUS

# Geometry used by the payload torque (m): z_T = -a2 S2 - a3 S23 + d4 C23
#   - l6 (S23 C4 S5 - C23 C5)  (height of the tool point, from the modified-DH chain).
_A2 = float(MDH_A_PREV[2])
_A3 = float(MDH_A_PREV[3])
_D4 = float(MDH_D[3])

FloatSeq = Sequence[float]
Vec = NDArray[np.float64]


# =========================================================================================
# scalar cores (Python floats in, Python floats out; no validation)
#
# The Annex 4 sums are written in three places for speed (one trig evaluation per call):
# _mass_entries, _mass_derivative_entries and the fused _mass_and_bias used by the plant;
# all read the coefficients from ANNEX4. tests/robot/test_dynamics.py cross-checks them
# (finite differences of A, Lagrangian Coriolis from A alone, fused vs separate paths).
# =========================================================================================
def _mass_entries(q: FloatSeq) -> tuple[float, ...]:
    """(a11, a12, a13, a22, a23, a33, a34, a35, a44, a55, a66), kg m^2 (Annex 4)."""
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
    # the table unpacked into locals: the sums then read fast locals, not one
    # NamedTuple attribute lookup per coefficient (the analytic plant's hot path)
    (
        k_a11_1,
        k_a11_c2c2,
        k_a11_s23s23,
        k_a11_c2s23,
        k_a12_s2,
        k_a12_c23,
        k_a12_c2,
        k_a13_c23,
        k_a13_s23,
        k_a22_1,
        k_a22_s3,
        k_a23_1,
        k_a23_s3,
        k_a23_c3,
        k_a33_1,
        k_a34_s4s5,
        k_a35_c4c5,
        k_a44_1,
        k_a55_1,
        k_a66_1,
        _,
        _,
        _,
        _,
        _,
        _,
        _,
    ) = ANNEX4
    return (
        k_a11_1 + k_a11_c2c2 * c2 * c2 + k_a11_s23s23 * s23 * s23 + k_a11_c2s23 * c2 * s23,
        k_a12_s2 * s2 + k_a12_c23 * c23 + k_a12_c2 * c2,
        k_a13_c23 * c23 + k_a13_s23 * s23,
        k_a22_1 + k_a22_s3 * s3,
        k_a23_1 + k_a23_s3 * s3 + k_a23_c3 * c3,
        k_a33_1,
        k_a34_s4s5 * s4 * s5,
        k_a35_c4c5 * c4 * c5,
        k_a44_1,
        k_a55_1,
        k_a66_1,
    )


def _mass_derivative_entries(q: FloatSeq) -> tuple[float, ...]:
    """Non-zero partial derivatives of the A entries (kg m^2/rad).

    Returns (d11_2, d11_3, d12_2, d12_3, d13, d22_3, d23_3, d34_4, d34_5, d35_4, d35_5)
    where ``dij_k = d a_ij / d q_k`` (1-based joints), ``d13 = da13/dq2 = da13/dq3``.
    """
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
    # the table unpacked into locals: the sums then read fast locals, not one
    # NamedTuple attribute lookup per coefficient (the analytic plant's hot path)
    (
        _,
        k_a11_c2c2,
        k_a11_s23s23,
        k_a11_c2s23,
        k_a12_s2,
        k_a12_c23,
        k_a12_c2,
        k_a13_c23,
        k_a13_s23,
        _,
        k_a22_s3,
        _,
        k_a23_s3,
        k_a23_c3,
        _,
        k_a34_s4s5,
        k_a35_c4c5,
        _,
        _,
        _,
        _,
        _,
        _,
        _,
        _,
        _,
        _,
    ) = ANNEX4
    t = 2.0 * k_a11_s23s23 * s23 * c23
    d13 = -k_a13_c23 * s23 + k_a13_s23 * c23
    return (
        -2.0 * k_a11_c2c2 * s2 * c2 + t + k_a11_c2s23 * (c2 * c23 - s2 * s23),
        t + k_a11_c2s23 * c2 * c23,
        k_a12_s2 * c2 - k_a12_c23 * s23 - k_a12_c2 * s2,
        -k_a12_c23 * s23,
        d13,
        k_a22_s3 * c3,
        k_a23_s3 * c3 - k_a23_c3 * s3,
        k_a34_s4s5 * c4 * s5,
        k_a34_s4s5 * s4 * c5,
        -k_a35_c4c5 * s4 * c5,
        -k_a35_c4c5 * c4 * s5,
    )


def _friction_list(qd: FloatSeq, scale: float, wrist: bool) -> list[float]:
    """Joint friction (N m): asymmetric Coulomb + viscous, exactly 0 at qd == 0."""
    out = [0.0] * N_JOINTS
    n = N_JOINTS if wrist else 3
    for i in range(n):
        v = qd[i]
        if v > 0.0:
            out[i] = scale * (_FC_POS[i] + _FV_POS[i] * v)
        elif v < 0.0:
            out[i] = scale * (_FC_NEG[i] + _FV_NEG[i] * v)
    return out


class _Params:
    """Plain parameter record read by the scalar core (attributes, no validation)."""

    __slots__ = ("ks", "gs", "fs", "friction", "wrist", "weight", "l6", "load6")

    def __init__(
        self,
        ks: float = 1.0,
        gs: float = 1.0,
        fs: float = 1.0,
        friction: bool = True,
        wrist: bool = False,
        weight: float = 0.0,
        l6: float = DEFAULT_TOOL_LENGTH,
        load6: bool = False,
    ) -> None:
        self.ks = ks
        self.gs = gs
        self.fs = fs
        self.friction = friction
        self.wrist = wrist
        self.weight = weight
        self.l6 = l6
        self.load6 = load6  # payload_jacobian="annex3_indexing": joint 6 gets joint 5's moment


def _mass_and_bias(q: FloatSeq, qd: FloatSeq, p: _Params) -> tuple[tuple[float, ...], list[float]]:
    """A entries (scaled) and bias ``C qd + G + G_load + F`` (N m), one trig evaluation."""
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
    ks = p.ks
    # the table unpacked into locals: the sums then read fast locals, not one
    # NamedTuple attribute lookup per coefficient (the analytic plant's hot path)
    (
        k_a11_1,
        k_a11_c2c2,
        k_a11_s23s23,
        k_a11_c2s23,
        k_a12_s2,
        k_a12_c23,
        k_a12_c2,
        k_a13_c23,
        k_a13_s23,
        k_a22_1,
        k_a22_s3,
        k_a23_1,
        k_a23_s3,
        k_a23_c3,
        k_a33_1,
        k_a34_s4s5,
        k_a35_c4c5,
        k_a44_1,
        k_a55_1,
        k_a66_1,
        k_g2_c2,
        k_g2_s23,
        k_g2_s2,
        k_g3_s23,
        k_g3_c23,
        k_g4_s23s4s5,
        k_g5_wrist,
    ) = ANNEX4

    # --- inertia (Annex 4) ---
    a = (
        ks * (k_a11_1 + k_a11_c2c2 * c2 * c2 + k_a11_s23s23 * s23 * s23 + k_a11_c2s23 * c2 * s23),
        ks * (k_a12_s2 * s2 + k_a12_c23 * c23 + k_a12_c2 * c2),
        ks * (k_a13_c23 * c23 + k_a13_s23 * s23),
        ks * (k_a22_1 + k_a22_s3 * s3),
        ks * (k_a23_1 + k_a23_s3 * s3 + k_a23_c3 * c3),
        ks * k_a33_1,
        ks * (k_a34_s4s5 * s4 * s5),
        ks * (k_a35_c4c5 * c4 * c5),
        ks * k_a44_1,
        ks * k_a55_1,
        ks * k_a66_1,
    )

    # --- Coriolis/centrifugal C qd = Adot qd - 1/2 [qd^T (dA/dq_i) qd]_i ---
    v1, v2, v3, v4, v5 = qd[0], qd[1], qd[2], qd[3], qd[4]
    t = 2.0 * k_a11_s23s23 * s23 * c23
    d11_2 = -2.0 * k_a11_c2c2 * s2 * c2 + t + k_a11_c2s23 * (c2 * c23 - s2 * s23)
    d11_3 = t + k_a11_c2s23 * c2 * c23
    d12_2 = k_a12_s2 * c2 - k_a12_c23 * s23 - k_a12_c2 * s2
    d12_3 = -k_a12_c23 * s23
    d13 = -k_a13_c23 * s23 + k_a13_s23 * c23
    d22_3 = k_a22_s3 * c3
    d23_3 = k_a23_s3 * c3 - k_a23_c3 * s3
    d34_4 = k_a34_s4s5 * c4 * s5
    d3x = k_a34_s4s5 * s4 * c5  # = da34/dq5 = da35/dq4
    d35_5 = -k_a35_c4c5 * c4 * s5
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

    # --- gravity (Annex 4) + payload holding torque W dz_T/dq ---
    gs = p.gs
    g2 = gs * (k_g2_c2 * c2 + k_g2_s23 * s23 + k_g2_s2 * s2)
    g3 = gs * (k_g3_s23 * s23 + k_g3_c23 * c23)
    g4 = gs * (k_g4_s23s4s5 * s23 * s4 * s5)
    g5 = gs * (k_g5_wrist * (c23 * s5 + s23 * c4 * c5))
    g6 = 0.0
    w = p.weight
    if w != 0.0:
        l6 = p.l6
        wl = w * l6
        common = -_A3 * c23 - _D4 * s23 - l6 * (c23 * c4 * s5 + s23 * c5)
        g2 += w * (common - _A2 * c2)
        g3 += w * common
        g4 += wl * s23 * s4 * s5
        load5 = wl * (c23 * s5 + s23 * c4 * c5)
        g5 -= load5
        if p.load6:  # Annex 3's last column z5 x (P6 - P5), read literally (readings.py)
            g6 = -load5
    bias = [ks * c1, ks * cq2 + g2, ks * cq3 + g3, ks * cq4 + g4, ks * cq5 + g5, g6]
    if p.friction:
        f = _friction_list(qd, p.fs, p.wrist)
        for i in range(N_JOINTS):
            bias[i] += f[i]
    return a, bias


def _cholesky_solve(a: tuple[float, ...], b: FloatSeq) -> list[float]:
    """Solve ``A x = b`` for the sparse SPD A of Annex 4 by Cholesky, ``A = L L^T``.

    Sparsity of A (1-based): rows/cols {1,2,3} dense, a34, a35, and diagonal 4, 5, 6.
    L has the same pattern plus the fill-in l54. Raises ValueError if A is not SPD.
    """
    a11, a12, a13, a22, a23, a33, a34, a35, a44, a55, a66 = a
    p11 = a11
    if not p11 > 0.0:
        raise ValueError("mass matrix is not positive definite")
    l11 = math.sqrt(p11)
    l21 = a12 / l11
    l31 = a13 / l11
    p22 = a22 - l21 * l21
    if not p22 > 0.0:
        raise ValueError("mass matrix is not positive definite")
    l22 = math.sqrt(p22)
    l32 = (a23 - l31 * l21) / l22
    p33 = a33 - l31 * l31 - l32 * l32
    if not p33 > 0.0:
        raise ValueError("mass matrix is not positive definite")
    l33 = math.sqrt(p33)
    l43 = a34 / l33
    l53 = a35 / l33
    p44 = a44 - l43 * l43
    if not p44 > 0.0:
        raise ValueError("mass matrix is not positive definite")
    l44 = math.sqrt(p44)
    l54 = -l53 * l43 / l44
    p55 = a55 - l53 * l53 - l54 * l54
    if not (p55 > 0.0 and a66 > 0.0):
        raise ValueError("mass matrix is not positive definite")
    l55 = math.sqrt(p55)
    l66 = math.sqrt(a66)
    # forward substitution L y = b
    y1 = b[0] / l11
    y2 = (b[1] - l21 * y1) / l22
    y3 = (b[2] - l31 * y1 - l32 * y2) / l33
    y4 = (b[3] - l43 * y3) / l44
    y5 = (b[4] - l53 * y3 - l54 * y4) / l55
    y6 = b[5] / l66
    # back substitution L^T x = y
    x6 = y6 / l66
    x5 = y5 / l55
    x4 = (y4 - l54 * x5) / l44
    x3 = (y3 - l43 * x4 - l53 * x5) / l33
    x2 = (y2 - l32 * x3) / l22
    x1 = (y1 - l21 * x2 - l31 * x3) / l11
    return [x1, x2, x3, x4, x5, x6]


def _mass_times(a: tuple[float, ...], x: FloatSeq) -> list[float]:
    """``A x`` for the sparse A given by its entries."""
    a11, a12, a13, a22, a23, a33, a34, a35, a44, a55, a66 = a
    x1, x2, x3, x4, x5, x6 = x[0], x[1], x[2], x[3], x[4], x[5]
    return [
        a11 * x1 + a12 * x2 + a13 * x3,
        a12 * x1 + a22 * x2 + a23 * x3,
        a13 * x1 + a23 * x2 + a33 * x3 + a34 * x4 + a35 * x5,
        a34 * x3 + a44 * x4,
        a35 * x3 + a55 * x5,
        a66 * x6,
    ]


def _fill_mass(a: tuple[float, ...]) -> Vec:
    a11, a12, a13, a22, a23, a33, a34, a35, a44, a55, a66 = a
    m = np.zeros((N_JOINTS, N_JOINTS))
    m[0, 0] = a11
    m[0, 1] = m[1, 0] = a12
    m[0, 2] = m[2, 0] = a13
    m[1, 1] = a22
    m[1, 2] = m[2, 1] = a23
    m[2, 2] = a33
    m[2, 3] = m[3, 2] = a34
    m[2, 4] = m[4, 2] = a35
    m[3, 3] = a44
    m[4, 4] = a55
    m[5, 5] = a66
    return m


# =========================================================================================
# validation helpers
# =========================================================================================
def _finite_float(value: object, name: str) -> float:
    try:
        out = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return out


def _scale(value: object, name: str, allow_zero: bool) -> float:
    out = _finite_float(value, name)
    if out < 0.0 or (out == 0.0 and not allow_zero) or out > 100.0:
        rng = "[0, 100]" if allow_zero else "(0, 100]"
        raise ValueError(f"{name} must be a scale factor in {rng}, got {value!r}")
    return out


def _as_list(x: ArrayLike, name: str) -> list[float]:
    """Validated joint vector as a list of 6 Python floats (ValueError naming ``name``).

    Fast path for a float64 ndarray of shape (6,) (``as_joint_vector`` costs about 3 us,
    more than a whole mass matrix); everything else goes through ``as_joint_vector``.
    """
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (N_JOINTS,):
        out: list[float] = x.tolist()
        # a sum of finite values is finite unless it overflows; NaN/inf always propagate
        if math.isfinite(sum(out)):
            return out
    return as_joint_vector(x, name).tolist()


# =========================================================================================
# public module functions
# =========================================================================================
def mass_matrix(q: ArrayLike) -> Vec:
    """Closed-form inertia matrix A(q) (kg m^2), symmetric positive definite, shape (6, 6)."""
    return _fill_mass(_mass_entries(_as_list(q, "q")))


def mass_matrix_derivatives(q: ArrayLike) -> Vec:
    """Analytic partial derivatives of A, shape (6, 6, 6): ``out[k] = dA/dq_k`` (kg m^2/rad).

    ``k`` is 0-based (``out[1]`` is the derivative with respect to joint 2). Only
    ``k = 1..4`` (joints 2-5) are non-zero.
    """
    d11_2, d11_3, d12_2, d12_3, d13, d22_3, d23_3, d34_4, d34_5, d35_4, d35_5 = (
        _mass_derivative_entries(_as_list(q, "q"))
    )
    out = np.zeros((N_JOINTS, N_JOINTS, N_JOINTS))
    d = out[1]  # d/dq2
    d[0, 0] = d11_2
    d[0, 1] = d[1, 0] = d12_2
    d[0, 2] = d[2, 0] = d13
    d = out[2]  # d/dq3
    d[0, 0] = d11_3
    d[0, 1] = d[1, 0] = d12_3
    d[0, 2] = d[2, 0] = d13
    d[1, 1] = d22_3
    d[1, 2] = d[2, 1] = d23_3
    d = out[3]  # d/dq4
    d[2, 3] = d[3, 2] = d34_4
    d[2, 4] = d[4, 2] = d35_4
    d = out[4]  # d/dq5
    d[2, 3] = d[3, 2] = d34_5
    d[2, 4] = d[4, 2] = d35_5
    return out


def coriolis_matrix(q: ArrayLike, qd: ArrayLike) -> Vec:
    """Coriolis/centrifugal matrix C(q, qd) from the Christoffel symbols of A (kg m^2/s).

    ``C_ij = sum_k 1/2 (dA_ij/dq_k + dA_ik/dq_j - dA_jk/dq_i) qd_k``; with
    ``Adot = sum_k dA/dq_k qd_k``, ``Adot - 2 C`` is skew-symmetric. Shape (6, 6).
    """
    qdv = as_joint_vector(qd, "qd")
    dA = mass_matrix_derivatives(q)
    adot = (qdv @ dA.reshape(N_JOINTS, N_JOINTS * N_JOINTS)).reshape(N_JOINTS, N_JOINTS)
    m = dA @ qdv  # m[i, j] = sum_k dA_jk/dq_i qd_k
    return 0.5 * (adot + m.T - m)


def coriolis_torque(q: ArrayLike, qd: ArrayLike) -> Vec:
    """Coriolis/centrifugal torque ``C(q, qd) qd`` (N m), shape (6,), closed form."""
    p = _Params(friction=False, gs=0.0)
    _, bias = _mass_and_bias(_as_list(q, "q"), _as_list(qd, "qd"), p)
    return np.array(bias)


def gravity_torque(q: ArrayLike) -> Vec:
    """Gravity holding torque G(q) = (g1..g6) of Annex 4 (N m), shape (6,).

    Enters the equations of motion as ``... + G(q) = tau`` (the torque that holds the
    arm still). Not an exact potential gradient (see module docstring).
    """
    p = _Params(friction=False)
    _, bias = _mass_and_bias(_as_list(q, "q"), [0.0] * N_JOINTS, p)
    return np.array(bias)


def friction_torque(qd: ArrayLike, wrist: bool = False) -> Vec:
    """Joint friction F(qd) (N m), shape (6,), thesis Annex 4.

    ``F_i = c+_i + k+_i qd_i`` if ``qd_i > 0``, ``c-_i + k-_i qd_i`` if ``qd_i < 0``, and
    exactly 0 at ``qd_i == 0`` (joints 1-3; ``params.FRICTION_*``). Joints 4-6 are
    frictionless unless ``wrist=True`` (``WRIST_FRICTION_*``, Corke 1994 data).
    """
    return np.array(_friction_list(_as_list(qd, "qd"), 1.0, bool(wrist)))


PAYLOAD_JACOBIANS = ("geometric", "annex3_indexing")
"""How the payload's joint torque is formed (``puma_gym.readings``, field ``payload_jacobian``)."""


def check_payload_jacobian(payload_jacobian: str) -> bool:
    """True for ``"annex3_indexing"``, False for ``"geometric"``; ValueError naming the parameter otherwise."""
    if payload_jacobian not in PAYLOAD_JACOBIANS:
        raise ValueError(
            f"payload_jacobian must be one of {list(PAYLOAD_JACOBIANS)}, got {payload_jacobian!r}"
        )
    return payload_jacobian == "annex3_indexing"


def payload_torque(
    q: ArrayLike,
    weight: float,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    payload_jacobian: str = "geometric",
) -> Vec:
    """Holding torque of a weight at the tool point (N m), shape (6,).

    ``-Jv^T (0, 0, -weight) = weight * dz_T/dq`` with ``z_T`` the tool-point height (m)
    and ``Jv`` the tool-point linear Jacobian (``tool_length`` m along z6 from the wrist
    centre). It enters the equations of motion like G (``... + G + G_load = tau``).
    ``weight`` in N (any finite value; negative values are allowed for estimators).

    ``payload_jacobian="annex3_indexing"`` (the thesis reading, :mod:`puma_gym.readings`):
    the last column of ``Jv`` is Annex 3's printed ``z5 x (P6 - P5)`` (joint 5's axis and
    lever) instead of ``z6 x (P_T - P6)`` (zero: the tool point is on z6), so joint 6 carries
    joint 5's payload moment; columns 1-5 are unchanged.
    """
    w = _finite_float(weight, "weight")
    l6 = validate_tool_length(tool_length)
    p = _Params(gs=0.0, friction=False, weight=w, l6=l6, load6=check_payload_jacobian(payload_jacobian))
    _, bias = _mass_and_bias(_as_list(q, "q"), [0.0] * N_JOINTS, p)
    return np.array(bias)


def _module_params(payload: float, tool_length: float, friction: bool) -> _Params:
    return _Params(
        friction=bool(friction),
        weight=_finite_float(payload, "payload"),
        l6=validate_tool_length(tool_length),
    )


def inverse_dynamics(
    q: ArrayLike,
    qd: ArrayLike,
    qdd: ArrayLike,
    payload: float = 0.0,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    friction: bool = True,
) -> Vec:
    """Joint torques ``tau = A qdd + C qd + G + G_load + F`` (N m), shape (6,).

    ``payload``: weight at the tool point (N); ``friction``: include F(qd).
    """
    p = _module_params(payload, tool_length, friction)
    a, bias = _mass_and_bias(_as_list(q, "q"), _as_list(qd, "qd"), p)
    aq = _mass_times(a, _as_list(qdd, "qdd"))
    return np.array([aq[i] + bias[i] for i in range(N_JOINTS)])


def forward_dynamics(
    q: ArrayLike,
    qd: ArrayLike,
    tau: ArrayLike,
    payload: float = 0.0,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    friction: bool = True,
) -> Vec:
    """Joint accelerations ``qdd = A^-1 (tau - C qd - G - G_load - F)`` (rad/s^2), shape (6,).

    Solved by a Cholesky factorisation of A (no explicit inverse).
    """
    p = _module_params(payload, tool_length, friction)
    a, bias = _mass_and_bias(_as_list(q, "q"), _as_list(qd, "qd"), p)
    t = _as_list(tau, "tau")
    return np.array(_cholesky_solve(a, [t[i] - bias[i] for i in range(N_JOINTS)]))


# =========================================================================================
# model object
# =========================================================================================
class DynamicsModel(Protocol):
    """What a plant or a controller needs from a dynamics model."""

    def mass_matrix(self, q: ArrayLike) -> Vec: ...

    def bias(self, q: ArrayLike, qd: ArrayLike) -> Vec: ...

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> Vec: ...

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> Vec: ...


class ClosedFormModel:
    """The closed-form PUMA 560 model with a payload, friction and parameter scale factors.

    Controllers use it as their nominal model; :class:`~puma_gym.plant.analytic_plant.
    AnalyticPlant` integrates it. The scale factors model a parameter mismatch between a
    plant and a controller's nominal model:

    * ``inertia_scale`` multiplies A (hence C, which is linear in A), in (0, 100];
    * ``gravity_scale`` multiplies G (not the payload, which has its own ``payload``),
      in [0, 100] (0 switches gravity off);
    * ``friction_scale`` multiplies F, in [0, 100].

    Args:
        payload: weight at the tool point (N), finite (negative allowed for estimators).
        tool_length: l6 (m), tool point on z6 from the wrist centre, in [0, 1].
        friction: include the thesis friction F(qd).
        wrist_friction: also include the (non-thesis) wrist friction ``WRIST_FRICTION_*``.
        payload_jacobian: ``"geometric"`` (default) or ``"annex3_indexing"`` (the thesis
            reading of the payload's joint-6 torque, see :func:`payload_torque`).
    """

    def __init__(
        self,
        payload: float = 0.0,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        friction: bool = True,
        *,
        inertia_scale: float = 1.0,
        gravity_scale: float = 1.0,
        friction_scale: float = 1.0,
        wrist_friction: bool = False,
        payload_jacobian: str = "geometric",
    ) -> None:
        load6 = check_payload_jacobian(payload_jacobian)
        self.payload_jacobian = payload_jacobian
        self.payload = _finite_float(payload, "payload")
        self.tool_length = validate_tool_length(tool_length)
        self.friction = bool(friction)
        self.inertia_scale = _scale(inertia_scale, "inertia_scale", allow_zero=False)
        self.gravity_scale = _scale(gravity_scale, "gravity_scale", allow_zero=True)
        self.friction_scale = _scale(friction_scale, "friction_scale", allow_zero=True)
        self.wrist_friction = bool(wrist_friction)
        self._p = _Params(
            ks=self.inertia_scale,
            gs=self.gravity_scale,
            fs=self.friction_scale,
            friction=self.friction,
            wrist=self.wrist_friction,
            weight=self.payload,
            l6=self.tool_length,
            load6=load6,
        )

    def __repr__(self) -> str:
        extra = (
            f", payload_jacobian={self.payload_jacobian!r}"
            if self.payload_jacobian != "geometric"
            else ""
        )
        return (
            f"ClosedFormModel(payload={self.payload!r}, tool_length={self.tool_length!r}, "
            f"friction={self.friction!r}, inertia_scale={self.inertia_scale!r}, "
            f"gravity_scale={self.gravity_scale!r}, friction_scale={self.friction_scale!r}, "
            f"wrist_friction={self.wrist_friction!r}{extra})"
        )

    # --- validated public API (numpy in, numpy out) ---
    def mass_matrix(self, q: ArrayLike) -> Vec:
        """Inertia matrix ``inertia_scale * A(q)`` (kg m^2), shape (6, 6)."""
        a = _mass_entries(_as_list(q, "q"))
        ks = self.inertia_scale
        return _fill_mass(a) if ks == 1.0 else ks * _fill_mass(a)

    def bias(self, q: ArrayLike, qd: ArrayLike) -> Vec:
        """Bias torque ``C qd + G + G_load + F`` (N m), shape (6,)."""
        _, b = _mass_and_bias(_as_list(q, "q"), _as_list(qd, "qd"), self._p)
        return np.array(b)

    def mass_matrix_and_bias(self, q: ArrayLike, qd: ArrayLike) -> tuple[Vec, Vec]:
        """``(mass_matrix(q), bias(q, qd))`` with one trigonometric evaluation."""
        a, b = _mass_and_bias(_as_list(q, "q"), _as_list(qd, "qd"), self._p)
        return _fill_mass(a), np.array(b)

    def gravity(self, q: ArrayLike) -> Vec:
        """Static holding torque ``G + G_load`` (N m), shape (6,)."""
        _, b = _mass_and_bias(_as_list(q, "q"), [0.0] * N_JOINTS, self._p)
        return np.array(b)

    def inverse_dynamics(self, q: ArrayLike, qd: ArrayLike, qdd: ArrayLike) -> Vec:
        """``tau = A qdd + C qd + G + G_load + F`` (N m), shape (6,)."""
        a, b = _mass_and_bias(_as_list(q, "q"), _as_list(qd, "qd"), self._p)
        aq = _mass_times(a, _as_list(qdd, "qdd"))
        return np.array([aq[i] + b[i] for i in range(N_JOINTS)])

    def forward_dynamics(self, q: ArrayLike, qd: ArrayLike, tau: ArrayLike) -> Vec:
        """``qdd`` (rad/s^2) solving ``A qdd = tau - bias`` by Cholesky, shape (6,)."""
        return np.array(
            self.forward_dynamics_fast(_as_list(q, "q"), _as_list(qd, "qd"), _as_list(tau, "tau"))
        )

    # --- unvalidated fast path (plain float sequences, used by the analytic plant) ---
    def forward_dynamics_fast(self, q: FloatSeq, qd: FloatSeq, tau: FloatSeq) -> list[float]:
        """Like :meth:`forward_dynamics` on sequences of 6 Python floats, no validation.

        May raise ValueError/OverflowError on non-finite or astronomically large inputs.
        """
        a, b = _mass_and_bias(q, qd, self._p)
        return _cholesky_solve(
            a,
            [
                tau[0] - b[0],
                tau[1] - b[1],
                tau[2] - b[2],
                tau[3] - b[3],
                tau[4] - b[4],
                tau[5] - b[5],
            ],
        )
