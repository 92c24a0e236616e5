"""Closed-form PUMA 560 dynamics and kinematics vectorised over N environments (numpy).

The batched twins of :mod:`puma_gym.robot.dynamics` (A(q), bias ``C qd + G + G_load + F``,
forward dynamics, the analytic plant's RK4), :mod:`puma_gym.robot.kinematics` (FK, ZYZ
angles, tool twist, task Jacobian, ``Jdot qd``), the segment distances of
:mod:`puma_gym.task.obstacle`, and the self-motion mode's control stack (CLIK reference,
null-space projection, SMC-MDI1), used by :class:`puma_gym.envs.batched.BatchedPuma560AvoidEnv`.

Layout: quantities are stored *component-major*, ``(k, N)``: row i holds component i of
all N environments (a joint vector is ``(6, N)``, a 3-vector ``(3, N)``, six axes
``(6, 3, N)``). A numpy call on a small array costs about a microsecond whatever its size
up to a few hundred elements, so the code minimises the *number* of calls:

* dynamics: a table of trigonometric monomials (sin/cos of q2, q3, q4, q5, q2+q3 in two
  calls, products by five outer products of row slices), then one matrix product with a
  constant coefficient matrix gives every closed-form entry of Annex 4 (A, one copy of
  dA_ij/dq_k per Coriolis term, G, G_load, and the wrist elimination terms a34/a44,
  a35/a55, a33 - a34^2/a44 - a35^2/a55); a second matrix product gives
  ``tau - C qd - G - G_load - F``; ``A qdd = b`` is solved by eliminating the two wrist rows
  (A44, A55 diagonal) and an adjugate 3x3 solve;
* kinematics: the arm (joints 1-3: z axes and origins O1..O4) is one matrix product over
  monomials of (s1, c1) x (s2, c2, s23, c23); the wrist rotations are a few row operations.

Agreement with the scalar modules: the same equations, but other associations of the
floating-point sums and other exact solvers, so results agree to a few units in the last
place (relative ~1e-15), not bitwise (tested in ``tests/envs/test_batched.py``).

Units: rad, rad/s, rad/s^2, N m, m, N (as the scalar modules).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.robot.dynamics import _FC_NEG, _FC_POS, _FV_NEG, _FV_POS
from puma_gym.robot.kinematics import EULER_SINGULARITY_TOL, EulerSingularityError
from puma_gym.robot.params import MDH_A_PREV, MDH_D

__all__ = [
    "BatchedDynamics",
    "BatchedKinematics",
    "BatchedStack",
    "wrap_angle",
    "DIVERGENCE_BOUND",
]

Arr = NDArray[np.float64]

DIVERGENCE_BOUND = 1.0e4
"""Joint states (rad, rad/s) at or beyond this magnitude count as divergence (as the plants)."""

_A2 = float(MDH_A_PREV[2])
_A3 = float(MDH_A_PREV[3])
_D2 = float(MDH_D[1])
_D3 = float(MDH_D[2])
_D4 = float(MDH_D[3])


# =========================================================================================
# Monomial bases
# =========================================================================================
def _split(name: str) -> list[str]:
    """Factors of a monomial written as concatenated factors: "c23c4s5" -> [c23, c4, s5]."""
    if name == "1":
        return []
    out, i = [], 0
    while i < len(name):
        j = i + 1
        while j < len(name) and name[j].isdigit():
            j += 1
        out.append(name[i:j])
        i = j
    return out


def _row_of(basis: list[tuple[str, ...]], name: str) -> int:
    factors = sorted(_split(name))
    for i, b in enumerate(basis):
        if sorted(b) == factors:
            return i
    raise KeyError(name)


def _matrix(rows: list[dict[str, float]], basis: list[tuple[str, ...]]) -> Arr:
    k = np.zeros((len(rows), len(basis)))
    for r, terms in enumerate(rows):
        for name, coef in terms.items():
            k[r, _row_of(basis, name)] += coef
    return k


# Dynamics basis (47 rows): 1 | sin (q2, q3, q4, q5, q23) | cos (same) |
# (s2, s23, c2, c23)^2 (16) | W45 = (s4, c4) x (s5, c5) | (s23, c23) x (s5, c5) |
# (s23, c23) x W45 | W45 * W45
_DYN_ANGLES = ("2", "3", "4", "5", "23")


def _dyn_basis() -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = [()]
    rows += [(f"s{a}",) for a in _DYN_ANGLES] + [(f"c{a}",) for a in _DYN_ANGLES]
    q = [("s2",), ("s23",), ("c2",), ("c23",)]
    rows += [a + b for a in q for b in q]
    w45 = [(a, b) for a in ("s4", "c4") for b in ("s5", "c5")]
    rows += w45
    rows += [(a, b) for a in ("s23", "c23") for b in ("s5", "c5")]
    rows += [(a, *w) for a in ("s23", "c23") for w in w45]
    rows += [w + w for w in w45]
    return rows


_DYN_BASIS = _dyn_basis()

_K44 = 0.00125**2 / 0.2
_K55 = 0.00125**2 / 0.18

# Rows of the dynamics coefficient matrix (see puma_gym.robot.dynamics._mass_and_bias).
_MASS_ROWS: list[tuple[str, dict[str, float], str]] = [
    # (name, monomials, scale group: "k" inertia, "1" none)
    ("a11", {"1": 2.57, "c2c2": 1.38, "s23s23": 0.30, "c2s23": 0.744}, "k"),
    ("a12", {"s2": 0.69, "c23": -0.134, "c2": 0.0238}, "k"),
    ("a13", {"c23": -0.134, "s23": -0.00397}, "k"),
    ("a22", {"1": 6.79, "s3": 0.744}, "k"),
    ("a23", {"1": 0.333, "s3": 0.372, "c3": -0.011}, "k"),
    # a33 - a34^2 / a44 - a35^2 / a55 (the wrist rows eliminated)
    ("a33p", {"1": 1.16, "s4s4s5s5": -_K44, "c4c4c5c5": -_K55}, "k"),
    ("a34", {"s4s5": -0.00125}, "k"),
    ("a35", {"c4c5": 0.00125}, "k"),
    ("zero", {}, "k"),
    ("a44", {"1": 0.2}, "k"),
    ("a55", {"1": 0.18}, "k"),
    ("a66", {"1": 0.19}, "k"),
    ("r4", {"s4s5": -0.00125 / 0.2}, "1"),  # a34 / a44
    ("r5", {"c4c5": 0.00125 / 0.18}, "1"),  # a35 / a55
    ("a33", {"1": 1.16}, "k"),
]
_ROW = {name: i for i, (name, _, _) in enumerate(_MASS_ROWS)}
_N_MASS = len(_MASS_ROWS)
_DIAG_ROWS = np.array([_ROW[k] for k in ("a11", "a22", "a33", "a44", "a55", "a66")], dtype=np.intp)

# partial derivatives of the inertia entries, dA_ij/dq_k (kg m^2/rad)
_D_ROWS: list[tuple[str, dict[str, float]]] = [
    ("d11_2", {"s2c2": -2.76, "s23c23": 0.60, "c2c23": 0.744, "s2s23": -0.744}),
    ("d11_3", {"s23c23": 0.60, "c2c23": 0.744}),
    ("d12_2", {"c2": 0.69, "s23": 0.134, "s2": -0.0238}),
    ("d12_3", {"s23": 0.134}),
    ("d13", {"s23": 0.134, "c23": -0.00397}),
    ("d22_3", {"c3": 0.744}),
    ("d23_3", {"c3": 0.372, "s3": 0.011}),
    ("d34_4", {"c4s5": -0.00125}),  # = da35/dq5
    ("d3x", {"s4c5": -0.00125}),  # = da34/dq5 = da35/dq4
]


def _gravity_rows(l6: float) -> tuple[list[dict[str, float]], list[dict[str, float]]]:
    """g2..g5 (Annex 4) and the payload holding torque per newton W dz_T/dq, joints 2..5."""
    g = [
        {"c2": -37.2, "s23": -8.4, "s2": 1.02},
        {"s23": -8.4, "c23": 0.25},
        {"s23s4s5": 0.028},
        {"c23s5": -0.028, "s23c4c5": -0.028},
    ]
    common = {"c23": -_A3, "s23": -_D4, "c23c4s5": -l6, "s23c5": -l6}
    gl = [
        {**common, "c2": -_A2},
        dict(common),
        {"s23s4s5": l6},
        {"c23s5": -l6, "s23c4c5": -l6},
    ]
    return g, gl


def _coriolis_terms() -> tuple[list[int], list[tuple[int, int]], Arr]:
    """Christoffel form ``(C qd)_i = sum_jk (dA_ij/dq_k - dA_jk/dq_i / 2) qd_j qd_k``.

    Returns (derivative row of each term, velocity pair (j, k) of each term, W (6, terms)).
    """
    d = {name: i for i, (name, _) in enumerate(_D_ROWS)}
    da: dict[tuple[int, int, int], int] = {}  # (k, i, j) -> derivative row of dA_ij/dq_k

    def put(k: int, i: int, j: int, name: str) -> None:
        da[(k, i, j)] = da[(k, j, i)] = d[name]

    put(1, 0, 0, "d11_2")
    put(1, 0, 1, "d12_2")
    put(1, 0, 2, "d13")
    put(2, 0, 0, "d11_3")
    put(2, 0, 1, "d12_3")
    put(2, 0, 2, "d13")
    put(2, 1, 1, "d22_3")
    put(2, 1, 2, "d23_3")
    put(3, 2, 3, "d34_4")
    put(3, 2, 4, "d3x")
    put(4, 2, 3, "d3x")
    put(4, 2, 4, "d34_4")
    coef: dict[tuple[int, int, int, int], float] = {}
    for i in range(6):
        for j in range(6):
            for k in range(6):
                for key, w in (((k, i, j), 1.0), ((i, j, k), -0.5)):
                    if key in da:
                        t = (i, da[key], min(j, k), max(j, k))
                        coef[t] = coef.get(t, 0.0) + w
    terms = sorted({(l_, j, k) for (_, l_, j, k), w in coef.items() if w != 0.0})
    w_mat = np.zeros((6, len(terms)))
    for (i, l_, j, k), w in coef.items():
        if w != 0.0:
            w_mat[i, terms.index((l_, j, k))] += w
    return [t[0] for t in terms], [(t[1], t[2]) for t in terms], w_mat


# cofactors of the symmetric 3x3 [[m0, m1, m2], [m1, m3, m4], [m2, m4, m5]]:
# C00 C01 C02 C11 C12 C22 = m[i1] m[i2] - m[i3] m[i4]
_COF_INDEX = np.array(
    [3, 2, 1, 0, 1, 0] + [5, 4, 4, 5, 2, 3] + [4, 1, 2, 2, 0, 1] + [4, 5, 3, 2, 4, 1],
    dtype=np.intp,
)
_ADJ_INDEX = np.array([0, 1, 2, 1, 3, 4, 2, 4, 5], dtype=np.intp)


# =========================================================================================
# Dynamics
# =========================================================================================
class BatchedDynamics:
    """``A(q) qdd + C(q, qd) qd + G(q) + G_load(q) + F(qd) = tau`` for N joint states.

    The batched :class:`~puma_gym.robot.dynamics.ClosedFormModel` (thesis friction on joints
    1-3, no wrist friction) with per-environment ``inertia_scale``, ``gravity_scale``,
    ``friction_scale`` and ``payload`` (N), set by :meth:`set_params`. Joint arrays are
    ``(6, N)``; see the module docstring for the method.
    """

    def __init__(self, n: int, tool_length: float, friction: bool = True) -> None:
        self.n = n = int(n)
        self.tool_length = l6 = float(tool_length)
        self.friction = bool(friction)
        basis = _DYN_BASIS
        d_rows, pairs, w_cor = _coriolis_terms()
        nt = len(d_rows)
        g_rows, gl_rows = _gravity_rows(l6)
        rows = [r for _, r, _ in _MASS_ROWS]
        rows += [_D_ROWS[i][1] for i in d_rows]
        rows += g_rows + gl_rows
        self._k = _matrix(rows, basis)
        self._n_mm = n_mm = len(rows)
        self._r_terms = slice(_N_MASS, _N_MASS + nt)
        self._r_g = slice(_N_MASS + nt, _N_MASS + nt + 4)
        self._r_l = slice(_N_MASS + nt + 4, n_mm)
        self._r_fr = slice(n_mm, n_mm + 3)
        self._r_tau = slice(n_mm + 3, n_mm + 9)
        # bias input F = y[terms | G | G_load | friction]; rhs input adds tau
        nf = nt + 11
        w_bias = np.zeros((6, nf))
        w_bias[:, :nt] = w_cor
        for r in range(4):
            w_bias[1 + r, nt + r] = 1.0
            w_bias[1 + r, nt + 4 + r] = 1.0
        if self.friction:
            for r in range(3):
                w_bias[r, nt + 8 + r] = 1.0
        self._w_bias = w_bias
        self._w_rhs = np.concatenate([-w_bias, np.eye(6)], axis=1)  # tau - bias
        self._pair = np.array([5 * j + k for j, k in pairs], dtype=np.intp)  # in qd[:5]^2
        self._scale = np.ones((n_mm, n))
        self._scale[self._r_l] = 0.0
        self._k_rows = np.array([g == "k" for _, _, g in _MASS_ROWS] + [True] * nt)
        fc_pos = np.array(_FC_POS[:3])[:, None]
        fc_neg = np.array(_FC_NEG[:3])[:, None]
        fv_pos = np.array(_FV_POS[:3])[:, None]
        fv_neg = np.array(_FV_NEG[:3])[:, None]
        self._fr_base_pos = np.stack([fv_pos, fc_pos])  # (2, 3, 1)
        self._fr_base_neg = np.stack([fv_neg, -fc_neg])
        self._fr_pos = np.repeat(self._fr_base_pos, n, axis=2)  # (2, 3, N), times fs
        self._fr_neg = np.repeat(self._fr_base_neg, n, axis=2)
        # buffers and their views
        b = self._b = np.empty((len(basis), n))
        b[0] = 1.0
        t = b[1:11].reshape(2, 5, n)  # t[0] sin, t[1] cos of (q2, q3, q4, q5, q23)
        tq = t[:, 0:5:4]  # [[s2, s23], [c2, c23]]
        w45 = b[27:31].reshape(2, 2, n)
        self._prod = (  # (left, right, out) of the basis outer products
            (tq[:, :, None, None], tq[None, None], b[11:27].reshape(2, 2, 2, 2, n)),
            (t[:, 2, None], t[None, :, 3], w45),
            (t[:, 4, None], t[None, :, 3], b[31:35].reshape(2, 2, n)),
            (t[:, 4, None, None], w45[None], b[35:43].reshape(2, 2, 2, n)),
            (b[27:31], b[27:31], b[43:47]),
        )
        self._b_sin, self._b_cos = b[1:6], b[6:11]
        self._y = np.zeros((n_mm + 9, n))  # + friction and tau rows
        self._ymm = self._y[:n_mm]
        self._y_terms = self._y[self._r_terms]
        self._y_f = self._y[self._r_terms.start :]
        self._y_fr = self._y[self._r_fr]
        self._y_tau = self._y[self._r_tau]
        self._vv = np.empty((5, 5, n))
        self._vv25 = self._vv.reshape(25, n)
        self._vvt = np.empty((nt, n))
        self._kbuf = np.empty((4, 12, n))  # RK4 stage derivatives [qd; qdd]
        self._ytmp = np.empty((12, n))
        self._rhs = np.empty((6, n))
        self._acc = np.empty((12, n))
        self._g = np.empty((24, n))
        self._g4 = self._g.reshape(4, 6, n)
        self._cof = np.empty((6, n))
        self._cof_t = np.empty((6, n))
        self._adj = np.empty((9, n))
        self._adj3 = self._adj.reshape(3, 3, n)
        self._det = np.empty((3, n))
        self._t2 = np.empty((2, n))

    def set_params(
        self,
        idx: slice | NDArray[np.intp] | NDArray[np.bool_],
        inertia_scale: Arr | float = 1.0,
        gravity_scale: Arr | float = 1.0,
        friction_scale: Arr | float = 1.0,
        payload: Arr | float = 0.0,
    ) -> None:
        """Set the model parameters of the environments ``idx`` (scales, payload in N)."""
        s = self._scale
        ks = np.asarray(inertia_scale, dtype=np.float64)
        kr = np.flatnonzero(self._k_rows)
        s[np.ix_(kr, np.arange(self.n)[idx])] = ks  # A, dA/dq (hence C) scale together
        s[self._r_g, idx] = gravity_scale
        s[self._r_l, idx] = payload
        fs = np.asarray(friction_scale, dtype=np.float64)
        self._fr_pos[:, :, idx] = self._fr_base_pos * fs
        self._fr_neg[:, :, idx] = self._fr_base_neg * fs

    # --- model terms ----------------------------------------------------------------
    def _entries(self, q: Arr, trig: tuple[Arr, Arr] | None = None) -> Arr:
        """Fill the basis and the scaled closed-form entries ``y`` (see ``_MASS_ROWS``).

        ``trig``: optional (sin, cos) (5, N) of (q2, q3, q4, q5, q2+q3) at ``q``."""
        bs, bc = self._b_sin, self._b_cos
        if trig is None:
            ang = bc  # scratch: overwritten by the cosines below
            ang[:4] = q[1:5]
            np.add(q[1], q[2], out=ang[4])
            np.sin(ang, out=bs)
            np.cos(ang, out=bc)
        else:
            bs[:] = trig[0]
            bc[:] = trig[1]
        for left, right, out in self._prod:
            np.multiply(left, right, out=out)
        ymm = self._ymm
        np.matmul(self._k, self._b, out=ymm)
        ymm *= self._scale
        return self._y

    def _coriolis_friction(self, y: Arr, qd: Arr) -> None:
        """Turn the Coriolis rows of ``y`` into terms (times qd_j qd_k); add friction rows."""
        v5 = qd[:5]
        np.multiply(v5[:, None], v5[None], out=self._vv)
        self._vv25.take(self._pair, axis=0, out=self._vvt)
        self._y_terms *= self._vvt
        if self.friction:
            v = qd[:3]
            sel = np.where(v > 0.0, self._fr_pos, self._fr_neg)  # (Fv, +-Fc) * fs
            fr = self._y_fr
            np.multiply(sel[0], v, out=fr)
            sel[1] *= np.sign(v)
            fr += sel[1]

    def _solve(self, y: Arr, b: Arr, out: Arr) -> Arr:
        """Solve ``A x = b`` for the sparse Annex-4 A (entries in ``y``) into ``out``.

        Rows 4, 5 (a44, a55 diagonal, coupled to row 3 only) are eliminated with the
        precomputed ratios r4 = a34/a44, r5 = a35/a55 and a33' = a33 - a34 r4 - a35 r5; the
        symmetric 3x3 system left is solved with its adjugate. ``b`` is overwritten.
        """
        t = np.multiply(y[12:14], b[3:5], out=self._t2)
        b[2] -= t[0]
        b[2] -= t[1]
        y.take(_COF_INDEX, axis=0, out=self._g)
        g = self._g4
        cof = np.multiply(g[0], g[1], out=self._cof)
        cof -= np.multiply(g[2], g[3], out=self._cof_t)
        d = np.multiply(y[0:3], cof[0:3], out=self._det)
        det = d[0]
        det += d[1]
        det += d[2]
        cof.take(_ADJ_INDEX, axis=0, out=self._adj)
        prod = self._adj3
        prod *= b[:3]
        x = out[:3]
        np.add(prod[:, 0], prod[:, 1], out=x)
        x += prod[:, 2]
        x /= det
        w = out[3:6]
        np.multiply(y[6:9], x[2], out=w)  # (a34, a35, 0) x3
        np.subtract(b[3:6], w, out=w)
        w /= y[9:12]
        return out

    def forward_dynamics(self, q: Arr, qd: Arr, tau: Arr, out: Arr | None = None) -> Arr:
        """``qdd = A^-1 (tau - bias)`` (6, N) (rad/s^2)."""
        if out is None:
            out = np.empty((6, self.n))
        y = self._entries(q)
        self._y_tau[:] = tau
        self._coriolis_friction(y, qd)
        rhs = np.matmul(self._w_rhs, self._y_f, out=self._rhs)
        return self._solve(y, rhs, out)

    def rk4(
        self, state: Arr, tau: Arr, h: float, out: Arr, trig: tuple[Arr, Arr] | None = None
    ) -> Arr:
        """One classical RK4 step of size ``h`` (s) of ``state = [q; qd]`` (12, N), torque
        ``tau`` (6, N) held over the step (the analytic plant's update formulas).
        ``trig``: optional (sin, cos) of (q2, q3, q4, q5, q2+q3) at ``state``."""
        kb = self._kbuf
        yt = self._ytmp
        rhs = self._rhs
        y = self._y
        y_f = self._y_f
        w_rhs = self._w_rhs
        self._y_tau[:] = tau
        hh = 0.5 * h
        for stage, step in enumerate((0.0, hh, hh, h)):
            if stage:
                np.multiply(kb[stage - 1], step, out=yt)
                yt += state
                src = yt
            else:
                src = state
            k = kb[stage]
            v = src[6:]
            k[:6] = v
            self._entries(src[:6], trig if stage == 0 else None)
            self._coriolis_friction(y, v)
            np.matmul(w_rhs, y_f, out=rhs)
            self._solve(y, rhs, k[6:])
        acc = np.add(kb[1], kb[2], out=self._acc)
        acc *= 2.0
        acc += kb[0]
        acc += kb[3]
        acc *= h / 6.0
        np.add(state, acc, out=out)
        return out

    # --- terms for controllers and tests --------------------------------------------
    def diag_and_bias(
        self, q: Arr, qd: Arr, trig: tuple[Arr, Arr] | None = None
    ) -> tuple[Arr, Arr]:
        """(diag A (6, N), bias ``C qd + G + G_load + F`` (6, N)): what MDI controllers use."""
        y = self._entries(q, trig)
        diag = y.take(_DIAG_ROWS, axis=0)
        self._coriolis_friction(y, qd)
        bias = self._w_bias @ y[self._r_terms.start : self._r_fr.stop]
        return diag, bias

    def bias(self, q: Arr, qd: Arr) -> Arr:
        """``C qd + G + G_load + F`` (6, N) (N m)."""
        return self.diag_and_bias(q, qd)[1]

    def mass_matrix(self, q: Arr) -> Arr:
        """A(q) (6, 6, N) (kg m^2), for tests and diagnostics."""
        y = self._entries(q)
        m = np.zeros((6, 6, self.n))
        for (i, j), name in (
            ((0, 0), "a11"), ((0, 1), "a12"), ((0, 2), "a13"), ((1, 1), "a22"),
            ((1, 2), "a23"), ((2, 2), "a33"), ((2, 3), "a34"), ((2, 4), "a35"),
            ((3, 3), "a44"), ((4, 4), "a55"), ((5, 5), "a66"),
        ):  # fmt: skip
            m[i, j] = m[j, i] = y[_ROW[name]]
        return m


# =========================================================================================
# Kinematics
# =========================================================================================
def wrap_angle(x: Arr) -> Arr:
    """Wrap angles to (-pi, pi] (as :func:`puma_gym.robot.kinematics.wrap_angle`)."""
    out = np.pi - np.mod(np.pi - x, 2.0 * np.pi)
    low = out <= -np.pi
    if low.any():
        out[low] += 2.0 * np.pi
    return out


def _cross(a: Arr, b: Arr, out: Arr | None = None) -> Arr:
    """Cross product over axis -2 of (..., 3, N) arrays (broadcast)."""
    a0, a1, a2 = a[..., 0, :], a[..., 1, :], a[..., 2, :]
    b0, b1, b2 = b[..., 0, :], b[..., 1, :], b[..., 2, :]
    if out is None:
        out = np.empty(a.shape if a.shape == b.shape else np.broadcast_shapes(a.shape, b.shape))
    t = a1 * b2
    np.multiply(a2, b1, out=out[..., 0, :])
    np.subtract(t, out[..., 0, :], out=out[..., 0, :])
    t = a2 * b0
    np.multiply(a0, b2, out=out[..., 1, :])
    np.subtract(t, out[..., 1, :], out=out[..., 1, :])
    t = a0 * b1
    np.multiply(a1, b0, out=out[..., 2, :])
    np.subtract(t, out[..., 2, :], out=out[..., 2, :])
    return out


# Kinematics basis (23 rows): 1 | sin (q2, q3, q4, q5, q23, q1, q6) | cos (same) |
# (s1, c1) x (s2, s23, c2, c23)
_KIN_ANGLES = ("2", "3", "4", "5", "23", "1", "6")


def _kin_basis() -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = [()]
    rows += [(f"s{a}",) for a in _KIN_ANGLES] + [(f"c{a}",) for a in _KIN_ANGLES]
    rows += [(a, f"{sc}{q}") for a in ("s1", "c1") for sc in ("s", "c") for q in ("2", "23")]
    return rows


_KIN_BASIS = _kin_basis()


def _arm_rows() -> list[dict[str, float]]:
    """z1..z6 (6 x 3), O1..O6 (6 x 3) and x3 (3) of the modified-DH chain: closed forms of
    joints 1-3 (z5, z6 rows are zero, filled by the wrist); O5 = O6 = O4."""
    off = _D2 + _D3
    z2 = [{"s1": -1.0}, {"c1": 1.0}, {}]
    z4 = [{"c1s23": 1.0}, {"s1s23": 1.0}, {"c23": 1.0}]  # -y3
    o2 = [{"s1": -_D2}, {"c1": _D2}, {}]
    o3 = [
        {"c1c2": _A2, "s1": -off},
        {"s1c2": _A2, "c1": off},
        {"s2": -_A2},
    ]
    o4 = [
        {"c1c2": _A2, "s1": -off, "c1c23": _A3, "c1s23": _D4},
        {"s1c2": _A2, "c1": off, "s1c23": _A3, "s1s23": _D4},
        {"s2": -_A2, "s23": -_A3, "c23": _D4},
    ]
    x3 = [{"c1c23": 1.0}, {"s1c23": 1.0}, {"s23": -1.0}]
    zero3: list[dict[str, float]] = [{}, {}, {}]
    z = [[{}, {}, {"1": 1.0}], z2, z2, z4, zero3, zero3]
    o = [zero3, o2, o3, o4, o4, o4]
    return [r for v in z for r in v] + [r for v in o for r in v] + x3


class BatchedKinematics:
    """Forward kinematics of N configurations and the task quantities the envs need.

    :meth:`forward` fills ``z`` (6, 3, N: joint axes z_1..z_6), ``o`` (6, 3, N: origins
    O_1..O_6, O_5 = O_6 = O_4), ``p`` (3, N: tool point), the ZYZ inputs ``x6z``, ``y6z``
    (third row of the tool rotation) and ``sin``/``cos`` (7, N) of
    (q2, q3, q4, q5, q2+q3, q1, q6), rows 0..4 reusable by :class:`BatchedDynamics`.
    """

    def __init__(self, n: int, tool_length: float) -> None:
        self.n = n = int(n)
        self.l6 = float(tool_length)
        self._k = _matrix(_arm_rows(), _KIN_BASIS)
        self._b = np.empty((len(_KIN_BASIS), n))
        self._b[0] = 1.0
        self._out = np.empty((39, n))
        self.z = self._out[0:18].reshape(6, 3, n)
        self.o = self._out[18:36].reshape(6, 3, n)
        self._x3 = self._out[36:39]
        self.sin = self._b[1:8]
        self.cos = self._b[8:15]
        self.p = np.empty((3, n))
        self._x4 = np.empty((3, n))
        self.x6z = np.empty(n)
        self.y6z = np.empty(n)
        self._x5z = np.empty(n)
        self._tmp3 = np.empty((3, n))
        self._tmp1 = np.empty(n)
        self._ang = np.empty((7, n))
        t = self._b[1:15].reshape(2, 7, n)
        self._prod = (t[:, 5, None, None], t[None, :, 0:5:4], self._b[15:23].reshape(2, 2, 2, n))

    def forward(self, q: Arr) -> None:
        """FK of ``q`` (6, N) (the chain of :func:`puma_gym.robot.kinematics.frames`)."""
        b = self._b
        ang = self._ang
        ang[:4] = q[1:5]
        np.add(q[1], q[2], out=ang[4])
        ang[5] = q[0]
        ang[6] = q[5]
        np.sin(ang, out=self.sin)
        np.cos(ang, out=self.cos)
        left, right, out = self._prod
        np.multiply(left, right, out=out)
        np.matmul(self._k, b, out=self._out)
        s, c = self.sin, self.cos
        x3, z3, z4 = self._x3, self.z[2], self.z[3]
        z5, z6 = self.z[4], self.z[5]
        x4, t3, t1 = self._x4, self._tmp3, self._tmp1
        # frame 4 (alpha_3 = +pi/2): x4 = x3 c4 + z3 s4, y4 = z3 c4 - x3 s4; z5 = y4
        np.multiply(x3, c[2], out=x4)
        x4 += np.multiply(z3, s[2], out=t3)
        np.multiply(z3, c[2], out=z5)
        z5 -= np.multiply(x3, s[2], out=t3)
        # frame 5 (alpha_4 = -pi/2): x5 = x4 c5 - z4 s5, y5 = -x4 s5 - z4 c5; z6 = -y5
        np.multiply(x4, s[3], out=z6)
        z6 += np.multiply(z4, c[3], out=t3)
        x5z = np.multiply(x4[2], c[3], out=self._x5z)
        x5z -= np.multiply(z4[2], s[3], out=t1)
        # frame 6 (alpha_5 = +pi/2): x6 = x5 c6 + z5 s6, y6 = z5 c6 - x5 s6 (z rows only)
        np.multiply(x5z, c[6], out=self.x6z)
        self.x6z += np.multiply(z5[2], s[6], out=t1)
        np.multiply(z5[2], c[6], out=self.y6z)
        self.y6z -= np.multiply(x5z, s[6], out=t1)
        np.multiply(z6, self.l6, out=self.p)
        self.p += self.o[3]

    def dyn_trig(self) -> tuple[Arr, Arr]:
        """(sin, cos) of (q2, q3, q4, q5, q2+q3), the angles of :class:`BatchedDynamics`."""
        return self.sin[:5], self.cos[:5]

    def euler(self) -> tuple[Arr, Arr, Arr]:
        """(alpha, beta, gamma) of the tool rotation (ZYZ, thesis Annex 1, as ``euler_zyz``).

        Raises :class:`EulerSingularityError` at the representation singularity, where
        the scalar env's task Jacobian raises too."""
        z6 = self.z[5]
        sb = np.hypot(self.x6z, self.y6z)
        if float(sb.min()) <= 1e-12:
            raise EulerSingularityError(
                "tool orientation at the ZYZ Euler singularity (sin(beta) = 0) in some env"
            )
        beta = np.arctan2(sb, z6[2])
        alpha = np.arctan2(z6[1], z6[0])
        gamma = np.arctan2(self.y6z, -self.x6z)
        return alpha, beta, gamma

    def tool_twist(self, qd: Arr) -> tuple[Arr, Arr]:
        """(v_T (3, N), omega (3, N)): tool-point velocity and angular velocity, ``J qd``."""
        w = self.z * qd[:, None, :]
        omega = w.sum(axis=0)
        r = self.p - self.o
        v = _cross(w, r).sum(axis=0)
        return v, omega


# =========================================================================================
# Self-motion mode: CLIK reference + null-space projection + SMC-MDI1
# =========================================================================================
def _spd_inverse(m: Arr) -> Arr:
    """Inverse of N symmetric positive-definite (k, k, N) matrices by Gauss-Jordan
    elimination without pivoting (stable for SPD), one grouped update per pivot."""
    k, _, n = m.shape
    aug = np.zeros((k, 2 * k, n))
    aug[:, :k] = m
    for i in range(k):
        aug[i, k + i] = 1.0
    for i in range(k):
        aug[i] /= aug[i, i]
        f = aug[:, i].copy()
        f[i] = 0.0
        aug -= f[:, None] * aug[i][None]
    return aug[:, k:]


class BatchedStack:
    """The self-motion mode's control stack for N envs: ``baselines.make_stack("smc_mdi1",
    avoidance="none", reference_mode="clik", task=...)`` for the "thesis" and "position"
    tasks, plus the env's null-space projection of the action, vectorised over envs.

    Per control step (as ``Puma560AvoidEnv.step`` with ``ControlStack.step``):

    1. CLIK reference (``JointReferenceGenerator._step_clik``): q_d advanced by the
       2nd-order Taylor step over ``h = t - t_prev``, ``qd_d = J+ (Xd_dot + K e) +
       (I - J+ J) z`` (the action z enters unprojected, as in the single env's clik mode),
       ``qdd_d = J+ (r_dot - Jdot qd_d) + N Jdot^T (J J^T)^-1 (r - J z) + N z_dot`` (the
       second term is zero for the thesis task; the single env takes ``Jdot^T y`` by a
       central difference of J, this class from the exact twist recursion, which agrees to
       ~1e-10 relative; ``z_dot``: the ramp's slope with ``self_motion_hold="first_order"``);
    2. SMC-MDI1 (``SlidingModeController.compute``): ``u = a0_ii v + H0 + K sw(S)`` on the
       nominal closed-form model with this episode's nominal payload.

    Parameters (gains, boundary layer, CLIK gain, initial reference) are read from the
    single env's stack (``template.stack``), which validated them.
    """

    def __init__(self, n: int, template: object, trajectory_table: Any) -> None:
        from puma_gym.control.smc import SMC_MDI1
        from puma_gym.robot.dynamics import ClosedFormModel

        stack = template.stack  # type: ignore[attr-defined]
        ctrl = stack.controller
        if type(ctrl) is not SMC_MDI1:
            raise NotImplementedError("the batched self-motion mode runs smc_mdi1 only")
        model = ctrl.model
        if not (
            type(model) is ClosedFormModel
            and model.inertia_scale == 1.0
            and model.gravity_scale == 1.0
            and model.friction_scale == 1.0
            and not model.wrist_friction
        ):
            raise NotImplementedError("smc_mdi1 with a custom nominal model is not batched")
        ref = stack.reference
        if ref.task not in ("thesis", "position") or ref.mode != "clik":
            raise NotImplementedError(
                "the batched reference is CLIK on the thesis or position task only"
            )
        self.task = ref.task
        self.m = 5 if self.task == "thesis" else 3
        self.n = n = int(n)
        self.l6 = float(template.tool_length)  # type: ignore[attr-defined]
        self.lam = ctrl.lam[:, None].copy()
        self.k_sw = ctrl.K[:, None].copy()
        self.switching = ctrl.switching
        self.phi = None if ctrl.phi is None else ctrl.phi[:, None].copy()
        self.boundary_gain = float(ctrl.boundary_gain)
        self.clik_gain = np.asarray(ref.clik_gain, dtype=np.float64)[:, None].copy()
        self.nominal = BatchedDynamics(n, self.l6, friction=model.friction)
        self.kin = BatchedKinematics(n, self.l6)
        # the episode-start reference (identical for every episode: q0 is fixed)
        stack.reset(template._q0)  # type: ignore[attr-defined]
        ref._sync()
        self._q_init = np.array(ref._q, dtype=np.float64)
        self._qd_init = np.array(ref._qd, dtype=np.float64)
        self._qdd_init = np.array(ref._qdd, dtype=np.float64)
        traj = template.trajectory  # type: ignore[attr-defined]
        dt = template.control_dt  # type: ignore[attr-defined]
        # batched._trajectory_table, passed in (this module does not import batched back)
        self._xd, self._xdd, self._xddd, _ = trajectory_table(traj, dt, self.task)
        self.q = np.tile(self._q_init[:, None], (1, n))
        self.qd = np.tile(self._qd_init[:, None], (1, n))
        self.qdd = np.tile(self._qdd_init[:, None], (1, n))
        self.t_prev = np.zeros(n)
        # J and J^T (J J^T)^-1 at the current q_d (those of the last control step)
        self._kin1 = BatchedKinematics(1, self.l6)
        self._kin1.forward(self._q_init[:, None])
        jac0, _, _, _, _ = self._jacobian(self._kin1)
        self._jac_init = jac0[:, :, 0].copy()
        self._pinv_init = self._pseudo_inverse(jac0)[0][:, :, 0].copy()
        self.jac = np.repeat(jac0, n, axis=2)
        self.pinv = np.repeat(self._pinv_init[:, :, None], n, axis=2)
        self._lhs = np.empty((2, 6, 3, n))
        self._rhs2 = np.empty((2, 6, 3, n))
        self._first = np.empty((2, 6, 3, n))
        self._second = np.empty((2, 6, 3, n))
        self._om = np.empty((3, n))

    def reset(self, idx: NDArray[np.intp], payload: Arr) -> None:
        """Start the episodes of envs ``idx`` with nominal payloads ``payload`` (N)."""
        self.q[:, idx] = self._q_init[:, None]
        self.qd[:, idx] = self._qd_init[:, None]
        self.qdd[:, idx] = self._qdd_init[:, None]
        self.t_prev[idx] = 0.0
        self.jac[:, :, idx] = self._jac_init[:, :, None]
        self.pinv[:, :, idx] = self._pinv_init[:, :, None]
        self.nominal.set_params(idx, 1.0, 1.0, 1.0, payload)

    # --- task kinematics at the reference ---------------------------------------------
    def _jacobian(self, kin: BatchedKinematics) -> tuple[Arr, Arr, Arr | None, Arr, Arr]:
        """At the FK stored in ``kin``: (J (5, 6, N), X (5, N), E^-1 (3, 3, N),
        r_j = p - O_j (6, 3, N), zxr = z_j x r_j (6, 3, N)).

        Also keeps cos/sin of (alpha, beta) for :meth:`_jdot_qd`. Position task: J = Jv,
        X = p, no E^-1 (None)."""
        n = kin.n
        if self.m == 3:
            r = kin.p - kin.o
            zxr = _cross(kin.z, r)
            return zxr.transpose(1, 0, 2).copy(), kin.p.copy(), None, r, zxr
        alpha, beta, _ = kin.euler()
        ab = np.empty((2, n))
        ab[0] = alpha
        ab[1] = beta
        cs, sn = np.cos(ab), np.sin(ab)
        ca, cb, sa, sb = cs[0], cs[1], sn[0], sn[1]
        if float(np.abs(sb).min()) < EULER_SINGULARITY_TOL:
            raise EulerSingularityError("sin(beta) = 0: the ZYZ Euler-rate matrix is singular")
        # E^-1 (kinematics.euler_rate_matrix_inverse)
        einv = np.zeros((3, 3, n))
        cot = cb / sb
        np.multiply(ca, cot, out=einv[0, 0])
        np.negative(einv[0, 0], out=einv[0, 0])
        np.multiply(sa, cot, out=einv[0, 1])
        np.negative(einv[0, 1], out=einv[0, 1])
        einv[0, 2] = 1.0
        np.negative(sa, out=einv[1, 0])
        einv[1, 1] = ca
        np.divide(ca, sb, out=einv[2, 0])
        np.divide(sa, sb, out=einv[2, 1])
        self._trig_ab = (ca, cb, sa, sb)
        r = kin.p - kin.o
        zxr = _cross(kin.z, r)  # (6, 3, N): columns of Jv
        jac = np.empty((5, 6, n))
        jac[:3] = zxr.transpose(1, 0, 2)
        # angle rows: E^-1[alpha, beta] @ z_j
        np.einsum("kcn,jcn->kjn", einv[:2], kin.z, out=jac[3:])
        x = np.empty((5, n))
        x[:3] = kin.p
        x[3:] = ab
        return jac, x, einv, r, zxr

    @staticmethod
    def _pseudo_inverse(jac: Arr) -> tuple[Arr, Arr]:
        """(``J+ = J^T (J J^T)^-1`` (6, m, N), ``(J J^T)^-1`` (m, m, N))."""
        jjt = np.einsum("ajn,bjn->abn", jac, jac)
        minv = _spd_inverse(jjt)
        return np.einsum("ajn,abn->jbn", jac, minv), minv

    def _jdot_qd(self, qd: Arr, r: Arr, zxr: Arr, einv: Arr | None) -> tuple[Arr, Arr]:
        """(``Jdot qd`` (m, N), the columns ``dJv_j/dt`` (6, 3, N)) at the stored FK, as
        ``kinematics.task_state`` (exact: no finite difference)."""
        z = self.kin.z
        n = self.n
        qdc = qd[:, None, :]
        # first-level crosses: omega_j x r_j and zdot_j = omega_j x z_j (one grouped call)
        lhs = self._lhs
        rhs = self._rhs2
        np.multiply(z, qdc, out=lhs[1])  # w_j = qd_j z_j
        np.cumsum(lhs[1], axis=0, out=lhs[0])  # omega_j, angular velocity of frame j
        rhs[0] = r
        rhs[1] = z
        first = _cross(lhs[0][None], rhs, out=self._first)
        # rdot_j = v_T - v_{O_j} = omega_j x r_j + sum_{k > j} qd_k z_k x r_k
        c = zxr * qdc
        csum = np.cumsum(c, axis=0)
        rdot = rhs[1]
        np.subtract(csum[-1], csum, out=rdot)
        rdot += first[0]
        # dJv_j/dt = zdot_j x r_j + z_j x rdot_j
        lhs[0] = first[1]
        lhs[1] = z
        second = _cross(lhs, rhs, out=self._second)
        jdcol = second[0]
        jdcol += second[1]
        out = np.empty((self.m, n))
        np.sum(jdcol * qdc, axis=0, out=out[:3])
        if einv is None:
            return out, jdcol
        wdot = (first[1] * qdc).sum(axis=0)
        om = np.einsum("jcn,jn->cn", z, qd)  # omega_6
        phid = np.einsum("kcn,cn->kn", einv, om)
        ca, cb, sa, sb = self._trig_ab
        ad, bd, gd = phid
        adbd = ad * bd
        edot = np.empty((3, n))
        edot[0] = -ca * adbd + (-sa * sb * ad + ca * cb * bd) * gd
        edot[1] = -sa * adbd + (ca * sb * ad + sa * cb * bd) * gd
        edot[2] = -sb * bd * gd
        wdot -= edot
        np.einsum("kcn,cn->kn", einv[:2], wdot, out=out[3:])
        return out, jdcol

    # --- one control step -------------------------------------------------------------
    def step(
        self,
        k: NDArray[np.int64],
        t: Arr,
        state: Arr,
        z: Arr,
        active: NDArray[np.bool_],
        dt: float,
        trig: tuple[Arr, Arr] | None = None,
        z_rate: Arr | None = None,
    ) -> Arr:
        """tau_cmd (6, N) at steps ``k`` / times ``t`` (N,) for the measured ``state``
        (12, N) and actions ``z`` (6, N, rad/s, passed to the reference unprojected: it
        projects them on the null space at its q_d); ``z_rate`` (6, N, rad/s^2, optional):
        the time derivative of ``z`` (a ramped input), whose projection is added to qdd_d;
        the reference advances for ``active``."""
        kin = self.kin
        qs = z  # the CLIK reference projects it at its own q_d
        with np.errstate(all="ignore"):
            # 1. CLIK reference: advance q_d over h, then qd_d, qdd_d
            h = t - self.t_prev
            q_new = self.q + h * self.qd
            q_new += (0.5 * h * h) * self.qdd
            kin.forward(q_new)
            jac, x, einv, r, zxr = self._jacobian(kin)
            pinv, minv = self._pseudo_inverse(jac)
            x_d = self._xd.take(k, axis=0).T
            xd_dot = self._xdd.take(k, axis=0).T
            xdd_d = self._xddd.take(k, axis=0).T
            e = x_d - x
            if self.m > 3:
                e[3:] = wrap_angle(e[3:])
            rr = xd_dot + self.clik_gain * e
            qd_new = np.einsum("jan,an->jn", pinv, rr)
            jq = np.einsum("ajn,jn->an", jac, qs)
            qd_new += qs
            qd_new -= np.einsum("jan,an->jn", pinv, jq)
            jdq, jdcol = self._jdot_qd(qd_new, r, zxr, einv)
            r_dot = xd_dot - np.einsum("ajn,jn->an", jac, qd_new)
            r_dot *= self.clik_gain
            r_dot += xdd_d
            r_dot -= jdq
            qdd_new = np.einsum("jan,an->jn", pinv, r_dot)
            if self.task != "thesis":
                # N Jdot^T (J J^T)^-1 (r - J qs) (JointReferenceGenerator._null_term)
                y = np.einsum("abn,bn->an", minv, rr - jq)
                zt = np.einsum("jcn,cn->jn", jdcol, y)  # Jdot^T y (position rows)
                qdd_new += zt
                qdd_new -= np.einsum("jan,an->jn", pinv, np.einsum("ajn,jn->an", jac, zt))
            if z_rate is not None:  # N z_dot
                qdd_new += z_rate
                qdd_new -= np.einsum("jan,an->jn", pinv, np.einsum("ajn,jn->an", jac, z_rate))
            # 2. SMC-MDI1 on the measured state
            q, qd = state[:6], state[6:]
            e_dot = qd_new - qd
            s = q_new - q
            s *= self.lam
            s += e_dot
            v = e_dot * self.lam
            v += qdd_new
            m, h0 = self.nominal.diag_and_bias(q, qd, trig)
            if self.switching == "sign":
                sw = np.sign(s)
            else:
                phi = self.phi
                if phi is None:
                    phi = np.maximum(self.k_sw * dt / (self.boundary_gain * m), 1e-12)
                sw = np.clip(s / phi, -1.0, 1.0) if self.switching == "sat" else np.tanh(s / phi)
            tau = m * v + h0
            tau += self.k_sw * sw
        # commit the reference state of the envs that stepped
        if active.all():
            self.q, self.qd, self.qdd = q_new, qd_new, qdd_new
            self.jac, self.pinv = jac, pinv
            self.t_prev = t.copy()
        else:
            np.copyto(self.q, q_new, where=active)
            np.copyto(self.qd, qd_new, where=active)
            np.copyto(self.qdd, qdd_new, where=active)
            np.copyto(self.jac, jac, where=active)
            np.copyto(self.pinv, pinv, where=active)
            np.copyto(self.t_prev, t, where=active)
        return tau

    def null_space_velocity(self, z: Arr) -> Arr:
        """``(I - J+ J) z`` (6, N) at the current q_d (``ControlStack.null_space_velocity``)."""
        jz = np.einsum("ajn,jn->an", self.jac, z)
        return z - np.einsum("jan,an->jn", self.pinv, jz)
