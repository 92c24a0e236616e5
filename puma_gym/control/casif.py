"""Adaptive fuzzy sliding-mode controllers CASIF1 and CASIF2 (thesis chapter 5).

Both laws are decentralised (joint i sees only its own state and reference) and
model-free: chapter 5 assumes the dynamics f_i, g_i (inverse model 2.4) or F_i, G_i
(direct model 2.5) unknown, and the controllers never read the nominal model, the payload
or the plant. Everything that holds the arm up (gravity, the 250 N payload, friction) is
learned on line by the adaptive terms.

Notation (SI; i = joint): ``e = q_d - q`` (rad), ``e_dot = qd_d - qd`` (rad/s), sliding
variable ``S = e_dot + lam e`` (rad/s) (4.1, Remark 4.1), fuzzy regressor
``W_i = W_i(q_i, qd_i)`` (5.5-5.7, :mod:`puma_gym.control.fuzzy`), torques in N m.

CASIF1 (Proposition 5.1, eqs. 5.10-5.12), built on the inverse model (2.4)::

    u_i = W_i^T theta_i + (1/2) f_i S_i + kd_i S_i + d_i sign(S_i)
    theta_i_dot = eta_i W_i S_i,   f_i_dot = (gamma_i / 2) S_i^2,   d_i_dot = delta_i |S_i|

CASIF2 (Proposition 5.2, eqs. 5.42-5.46), built on the direct model (2.5)::

    u_i = W_i^T theta_i + W_i^T theta_phi_i + eps_i sign(S_i)
    theta_i_dot = eta_i W_i S_i,   theta_phi_i_dot = sigma_i W_i S_i,   eps_i_dot = rho_i |S_i|

K_i = (840, 840, 840, 42, 42, 42) belongs to the ideal law (5.25)
``u_i* = G_i^-1 (v_i - F_i + K_i S_i)`` that the fuzzy term approximates; it does not
appear in (5.42). ``repair="ks"`` (the default, see below) keeps the ideal law's K_i S_i
feedback explicitly.

Discrete-time implementation (decisions, numbers in docs/notes/controller_decisions_casif.md):

* ``sign`` is implemented by :func:`puma_gym.control.base.switch` (``"sign"``, ``"sat"`` or
  ``"tanh"``), default ``"sat"`` with a boundary layer ``phi_i`` (rad/s) calibrated by one
  stated criterion, never per table cell: at its bound ``d_max_i`` the switching term's
  slope ``d_max_i / phi_i`` adds ``kappa`` (default 0.5) to the discrete loop gain
  ``k dt / I_m,i`` of the S dynamics, with ``I_m,i`` the rotor inertia reflected at joint i
  (actuator data, a lower bound of the joint's inertia, not the arm model):
  ``phi_i = d_max_i dt / (kappa I_m,i)``.
* The adaptive laws are integrated by explicit Euler after the torque is computed.
  Under the printed laws d, f, eps only grow. ``bound="projection"`` (default) projects
  each adaptive parameter onto a box: switching gains in [0, torque limit], rule
  consequents in [-torque limit, +torque limit] (the fuzzy output is a convex combination
  of the consequents, so this bounds it by the actuator range), f_i in [0, f_max_i].
  ``bound="none"`` is the literal law. ``leakage`` (1/s) adds a sigma-modification
  ``-leakage (p - p0)`` to every adaptive law (default 0).
* Initial values (not in the thesis): rule consequents ``theta0`` (default 0 N m), CASIF2
  eps(0) = 0, CASIF1 d(0) = d_max (its a-priori bound; ``d0=0.0`` is the literal cold
  start, which lets the arm sag by several mm while d builds up).

Storage: the parameters and the adaptive state live in one float64 array
``kernel_state`` (6, W), one row per joint, laid out by
:data:`puma_gym.fast._casif.JOINT_LAYOUT`; ``theta``, ``theta_phi``, ``d``/``eps``, ``f`` are
views of it. The compiled kernel (:func:`puma_gym.fast._casif.casif_compute`, the
``backend="compiled"`` default of a ControlStack) steps the same array, so both backends
share one state. This module stays the readable reference the kernel is tested against.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.control.base import SWITCHING_FUNCTIONS, Controller, Reference, gain_vector, switch
from puma_gym.control.fuzzy import (
    MEMBERSHIP_SHAPES,
    FuzzySystem,
    centre_grid,
    gaussian_width_factor,
)
from puma_gym.robot.params import MOTOR_INERTIA, N_JOINTS, TORQUE_LIMITS, thesis_parameters

__all__ = [
    "LAMBDA_CASIF1",
    "LAMBDA_CASIF2",
    "BOUNDS",
    "CASIF2_REPAIRS",
    "boundary_layer",
    "CasifBase",
    "CASIF1",
    "CASIF2",
    "CONTROLLERS",
]

_P = thesis_parameters()

LAMBDA_CASIF1: tuple[float, ...] = tuple(float(v) for v in _P["smc_mdi1"]["lambda"])
"""Sliding-surface slopes (1/s) for CASIF1: (750, 750, 750, 75, 75, 75).

Chapter 5 gives no lambda; it says CASIF1 uses "the same surface S_i defined in (4.2)"
on the inverse model (2.4), i.e. the surface of the inverse-model sliding-mode tests
(CMG-MDI, Remark 4.1 and section 1.4.1)."""

LAMBDA_CASIF2: tuple[float, ...] = tuple(float(v) for v in _P["smc_mdi1"]["lambda"])
"""Sliding-surface slopes (1/s) for CASIF2: (750, 750, 750, 75, 75, 75).

Chapter 5 gives no lambda for CASIF2 either ("la surface S_i explicitee en (4.1)").
Decision: the same slopes as CASIF1 (one surface for the chapter); the direct-model
slopes of CMG-MDD (75, 75, 75, 7.5, 7.5, 7.5) are a parameter away, and give about ten
times the tracking error (docs/notes/controller_decisions_casif.md)."""

BOUNDS = ("projection", "none")
"""Bounding of the adaptive parameters: box projection (default) or none (literal law)."""

CASIF2_REPAIRS = ("ks", "none")
"""CASIF2 variants: ``"ks"`` adds the ideal law's K_i S_i feedback, ``"none"`` is (5.42)."""

DEFAULT_DT: float = 1.0e-3
"""Control period (s) for which the default boundary layers are calibrated."""

DEFAULT_KAPPA: float = 0.5
"""Discrete loop gain the switching term may add at its bound (dimensionless)."""

DEFAULT_Q_HALFWIDTH: float = 1.5
"""Half-width (rad) of the joint-angle range of the fuzzy sets, around q_d(0).

Scaled to the reconstructed thesis trajectory, whose joints move at most
(0.96, 1.38, 0.95, 0.39, 0.14, 0) rad away from q_d(0) (thesis mode): 1.5 rad covers the
largest excursion in either direction with a 10% margin; 5 sets are then 0.75 rad apart."""

DEFAULT_QD_HALFWIDTH: float = 0.75
"""Half-width (rad/s) of the joint-velocity range of the fuzzy sets, around 0.

The reconstructed thesis trajectory's joint speeds stay below
(0.64, 0.57, 0.35, 0.34, 0.18, 0) rad/s: 0.75 rad/s covers them with a 15% margin."""


def boundary_layer(
    gain_bound: ArrayLike, dt: float = DEFAULT_DT, kappa: float = DEFAULT_KAPPA
) -> NDArray[np.float64]:
    """Boundary-layer widths phi_i (rad/s) from the stated calibration criterion.

    ``phi_i = gain_bound_i dt / (kappa I_m,i)``: at its bound ``gain_bound_i`` (N m) the
    slope of ``gain sat(S / phi)`` adds ``kappa`` to the discrete S-loop gain
    ``k dt / I_m,i``, I_m,i the reflected rotor inertia (kg m^2, params.MOTOR_INERTIA, a
    lower bound of joint i's inertia). kappa = 0.5 keeps the loop well inside the
    stability limit 2 (monotone below 1).
    """
    k = gain_vector(gain_bound, "gain_bound", allow_zero=False)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive time step (s), got {dt!r}")
    if not (np.isfinite(kappa) and kappa > 0):
        raise ValueError(f"kappa must be > 0, got {kappa!r}")
    return k * float(dt) / (float(kappa) * MOTOR_INERTIA)


if hasattr(np, "vecdot"):  # numpy >= 2.0: fastest row-wise dot product

    def _rowdot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.vecdot(a, b)

else:  # pragma: no cover - numpy 1.x

    def _rowdot(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.einsum("ik,ik->i", a, b)


def _positive_vector(value: float | Sequence[float] | ArrayLike, name: str) -> NDArray[np.float64]:
    return gain_vector(value, name, allow_zero=False)


class CasifBase(Controller):
    """Shared machinery of CASIF1/CASIF2: surface, fuzzy regressor, switching, bounds.

    Parameters (common to both laws)
    --------------------------------
    lam
        Sliding-surface slopes lambda_i (1/s), S = e_dot + lam e.
    switching
        ``"sign"``, ``"sat"`` (default) or ``"tanh"``: discrete sign(S).
    phi
        Boundary-layer widths (rad/s, > 0); None (default) applies
        :func:`boundary_layer` to the switching-gain bound with ``dt_design``, ``kappa``.
    dt_design, kappa
        Control period (s) and loop-gain share used by the boundary-layer criterion.
    bound
        ``"projection"`` (default) or ``"none"`` (literal, unbounded laws).
    leakage
        sigma-modification rate (1/s, >= 0) pulling every adaptive parameter back to its
        initial value; default 0 (the printed laws).
    theta_max
        Bound (N m) on each rule consequent under projection; default the torque limits.
    fuzzy
        A :class:`FuzzySystem` for the six joints with inputs (q_i, qd_i). None (default):
        built at the first ``compute`` after ``reset`` from ``q_range``/``qd_range`` or,
        if those are None, centred on that step's q_d with the half-widths below.
    n_sets, membership
        Sets per input (default 5, i.e. 25 rules per joint) and shape (``"gaussian"``
        default, or ``"triangular"``) of the default fuzzy system.
    q_range, qd_range
        Optional (6, 2) arrays of [low, high] input ranges (rad, rad/s).
    q_halfwidth, qd_halfwidth
        Half-widths (rad, rad/s) of the anchored default ranges.
    theta0
        Initial rule consequents (N m), scalar or (6,) broadcast over the rules; default 0.
    """

    name = ""
    _ready = True  # reset() runs in __init__: compute is valid at once (the stack asks)

    def __init__(
        self,
        lam: float | Sequence[float] | ArrayLike,
        switching: str = "sat",
        phi: float | Sequence[float] | ArrayLike | None = None,
        dt_design: float = DEFAULT_DT,
        kappa: float = DEFAULT_KAPPA,
        bound: str = "projection",
        leakage: float = 0.0,
        theta_max: float | Sequence[float] | ArrayLike | None = None,
        fuzzy: FuzzySystem | None = None,
        n_sets: int = 5,
        membership: str = "gaussian",
        q_range: ArrayLike | None = None,
        qd_range: ArrayLike | None = None,
        q_halfwidth: float = DEFAULT_Q_HALFWIDTH,
        qd_halfwidth: float = DEFAULT_QD_HALFWIDTH,
        theta0: float | Sequence[float] | ArrayLike = 0.0,
    ) -> None:
        self.lam = _positive_vector(lam, "lam")
        if switching not in SWITCHING_FUNCTIONS:
            raise ValueError(f"switching must be one of {SWITCHING_FUNCTIONS}, got {switching!r}")
        self.switching = switching
        if bound not in BOUNDS:
            raise ValueError(f"bound must be one of {BOUNDS}, got {bound!r}")
        self.bound = bound
        self.leakage = float(gain_vector(leakage, "leakage", size=1)[0])
        self.theta_max = (
            TORQUE_LIMITS.copy() if theta_max is None else _positive_vector(theta_max, "theta_max")
        )
        self._theta_max_col = self.theta_max[:, None]
        self.dt_design = float(dt_design)
        self.kappa = float(kappa)
        self._phi_arg = phi
        if membership not in MEMBERSHIP_SHAPES:
            raise ValueError(f"membership must be one of {MEMBERSHIP_SHAPES}, got {membership!r}")
        if fuzzy is not None and (fuzzy.n_systems != N_JOINTS or fuzzy.n_inputs != 2):
            raise ValueError(f"fuzzy must have 6 systems with 2 inputs (q_i, qd_i), got {fuzzy!r}")
        self._fuzzy_arg = fuzzy
        self.n_sets = int(n_sets)
        self.membership = membership
        self.q_range = None if q_range is None else self._range(q_range, "q_range")
        self.qd_range = None if qd_range is None else self._range(qd_range, "qd_range")
        self.q_halfwidth = float(_positive_vector(q_halfwidth, "q_halfwidth")[0])
        self.qd_halfwidth = float(_positive_vector(qd_halfwidth, "qd_halfwidth")[0])
        theta0_arr = np.asarray(theta0, dtype=np.float64)
        if theta0_arr.ndim == 0:
            theta0_arr = np.full(N_JOINTS, float(theta0_arr))
        if theta0_arr.shape != (N_JOINTS,) or not np.all(np.isfinite(theta0_arr)):
            raise ValueError(f"theta0 must be a finite scalar or have 6 entries, got {theta0!r}")
        self.theta0 = theta0_arr
        self.fuzzy: FuzzySystem | None = fuzzy
        self._x = np.empty((N_JOINTS, 2))
        self.last_s = np.zeros(N_JOINTS)
        self.phi = np.ones(N_JOINTS)  # set by subclasses via _set_phi
        self.n_sets_per_input: tuple[int, int] = (
            (int(fuzzy.n_sets[0]), int(fuzzy.n_sets[1])) if fuzzy is not None
            else (self.n_sets, self.n_sets)
        )
        if min(self.n_sets_per_input) < 2:
            raise ValueError(f"n_sets must be >= 2, got {n_sets!r}")
        self.n_rules = self.n_sets_per_input[0] * self.n_sets_per_input[1]
        # initial switching gain (d0 / eps0) and f0, N m and N m s/rad: set by the subclass
        self._sw0: NDArray[np.float64] = np.zeros(N_JOINTS)
        self._f0: NDArray[np.float64] = np.zeros(N_JOINTS)
        self._alloc_state()

    # ------------------------------------------------------------------ shared state
    def _alloc_state(self) -> None:
        """The (6, W) parameter and state array (:data:`puma_gym.fast._casif.JOINT_LAYOUT`)
        with the common parameters written; the subclass writes its own and the views."""
        from puma_gym.fast import _casif

        lay = _casif.JOINT_LAYOUT
        ks = np.zeros((N_JOINTS, _casif.row_width(self.n_rules)))
        self.kernel_state = ks
        col = lay.offset
        ks[:, col["THETA_MAX"]] = self.theta_max
        ks[:, col["THETA0"]] = self.theta0
        ks[:, col["LEAK"]] = self.leakage
        ks[:, col["LAM"]] = self.lam
        if self.q_range is not None:
            lay.view(ks, "Q_RANGE")[:] = self.q_range
        if self.qd_range is not None:
            lay.view(ks, "QD_RANGE")[:] = self.qd_range
        ks[:, col["Q_HALF"]] = self.q_halfwidth
        ks[:, col["QD_HALF"]] = self.qd_halfwidth
        ks[:, col["WIDTH"]] = gaussian_width_factor(0.5)  # _build_fuzzy's crossing
        if max(self.n_sets_per_input) <= _casif.MAX_SETS:
            for j, m in enumerate(self.n_sets_per_input):
                g = col["GRID"] + _casif.MAX_SETS * j
                ks[:, g : g + m] = centre_grid(m)
        self._bind_views()

    def _bind_views(self) -> None:
        """Point theta, theta_phi, the gains and the bounds at ``kernel_state``."""
        from puma_gym.fast import _casif

        ks, col, m = self.kernel_state, _casif.JOINT_LAYOUT.offset, self.n_rules
        self.theta = ks[:, _casif.THETA : _casif.THETA + m]
        self.theta_phi = ks[:, _casif.THETA + m : _casif.THETA + 2 * m]
        self._theta_bound = ks[:, col["BOUND"]]
        self._theta_phi_bound = ks[:, col["BOUND_PHI"]]
        self._sw = ks[:, col["SW"]]  # switching gain: CASIF1 d, CASIF2 eps
        self._f = ks[:, col["F"]]

    def _write_fuzzy(self, fz: FuzzySystem, anchor: NDArray[np.float64]) -> None:
        """This episode's fuzzy system into ``kernel_state`` (centres, scales; BUILT = 1)."""
        from puma_gym.fast import _casif

        ks, col = self.kernel_state, _casif.JOINT_LAYOUT.offset
        ks[:, col["BUILT"]] = 1.0
        ks[:, col["ANCHOR"]] = anchor
        if max(fz.n_sets) > _casif.MAX_SETS:
            return  # no kernel for it (pieces.ControllerPack): numpy only
        for j in range(2):
            c0 = col["CENTRES"] + _casif.MAX_SETS * j
            ks[:, c0 : c0 + fz.n_sets[j]] = fz.centres[j]
            ks[:, col["INV"] + j] = fz._inv_scale[j][:, 0]

    def __getstate__(self) -> dict[str, Any]:
        # views would be pickled as separate arrays: keep kernel_state, re-bind on load
        state = self.__dict__.copy()
        for key in ("theta", "theta_phi", "_theta_bound", "_theta_phi_bound", "_sw", "_f"):
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_views()

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _range(value: ArrayLike, name: str) -> NDArray[np.float64]:
        arr = np.asarray(value, dtype=np.float64)
        if (
            arr.shape != (N_JOINTS, 2)
            or not np.all(np.isfinite(arr))
            or np.any(arr[:, 1] <= arr[:, 0])
        ):
            raise ValueError(f"{name} must be a finite (6, 2) array of [low, high] with high > low")
        return arr

    def _set_phi(self, gain_bound: NDArray[np.float64]) -> None:
        if self._phi_arg is None:
            self.phi = boundary_layer(gain_bound, self.dt_design, self.kappa)
        else:
            self.phi = _positive_vector(self._phi_arg, "phi")
        from puma_gym.fast._casif import JOINT_LAYOUT

        self.kernel_state[:, JOINT_LAYOUT.offset["PHI"]] = self.phi

    def _write_law(self, **columns: NDArray[np.float64]) -> None:
        """The subclass's per-joint parameters into ``kernel_state`` (JOINT_LAYOUT names)."""
        from puma_gym.fast._casif import JOINT_LAYOUT

        for name, value in columns.items():
            self.kernel_state[:, JOINT_LAYOUT.offset[name]] = value

    def _build_fuzzy(self, q_d: NDArray[np.float64]) -> FuzzySystem:
        if self.q_range is not None:
            q_lo, q_hi = self.q_range[:, 0], self.q_range[:, 1]
        else:
            q_lo, q_hi = q_d - self.q_halfwidth, q_d + self.q_halfwidth
        if self.qd_range is not None:
            v_lo, v_hi = self.qd_range[:, 0], self.qd_range[:, 1]
        else:
            v_lo, v_hi = np.full(N_JOINTS, -self.qd_halfwidth), np.full(N_JOINTS, self.qd_halfwidth)
        return FuzzySystem(
            np.stack([q_lo, v_lo], axis=1),
            np.stack([q_hi, v_hi], axis=1),
            n_sets=self.n_sets,
            shape=self.membership,
        )

    def _ensure_fuzzy(self, q_d: NDArray[np.float64]) -> FuzzySystem:
        if self.fuzzy is None:
            from puma_gym.fast._casif import JOINT_LAYOUT

            col = JOINT_LAYOUT.offset
            if self.kernel_state[0, col["BUILT"]] != 0.0:
                # the compiled kernel built this episode's system (and initialised the
                # parameters) at an earlier step: adopt it, keep the adaptation
                self.fuzzy = self._build_fuzzy(self.kernel_state[:, col["ANCHOR"]].copy())
            else:
                self.fuzzy = self._build_fuzzy(q_d)
                self._init_params(self.fuzzy.n_rules)
                self._write_fuzzy(self.fuzzy, q_d)
        return self.fuzzy

    def _surface(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], ref: Reference
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """S (rad/s) and the fuzzy regressor W (6, M) at this step."""
        fz = self._ensure_fuzzy(ref.q_d)
        s = (ref.qd_d - qd) + self.lam * (ref.q_d - q)
        self._x[:, 0] = q
        self._x[:, 1] = qd
        self.last_s = s
        return s, fz.regressor(self._x)

    def _switch(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """The discrete sign(S): :func:`puma_gym.control.base.switch` (inlined for "sat")."""
        if self.switching == "sat":
            # Same as switch(s, "sat", phi) = clip(s / phi, -1, 1), without np.clip's overhead.
            return np.minimum(np.maximum(s / self.phi, -1.0), 1.0)
        return switch(s, self.switching, self.phi)

    def _leak(self, p: NDArray[np.float64], p0: NDArray[np.float64] | float, dt: float) -> None:
        """One Euler step of ``p_dot = -leakage (p - p0)`` (rate capped at 1/dt: no overshoot)."""
        p -= min(dt * self.leakage, 1.0) * (p - p0)

    def _project_theta(
        self, theta: NDArray[np.float64], bound: NDArray[np.float64], step: NDArray[np.float64]
    ) -> None:
        """Box projection of theta onto [-theta_max, theta_max], done only when needed.

        ``bound`` (6,) is a running upper bound of max_k |theta_ik| (updated in place by
        ``step`` = the largest change of any consequent this step, |dt rate S|, since
        every W_ik <= 1); the array is clipped only when that bound exceeds theta_max.
        """
        bound += step
        if (bound > self.theta_max).any():
            np.clip(theta, -self._theta_max_col, self._theta_max_col, out=theta)
            bound[:] = np.abs(theta).max(axis=1)

    def _init_params(self, n_rules: int) -> None:
        """Adaptive parameters at their initial values (in place: they are views)."""
        if n_rules != self.n_rules:
            raise ValueError(f"the fuzzy system has {n_rules} rules, expected {self.n_rules}")
        self.theta[:] = self.theta0[:, None]
        self._theta_init = np.repeat(self.theta0[:, None], n_rules, axis=1)
        self._theta_bound[:] = np.abs(self.theta0)
        self.theta_phi[:] = 0.0
        self._theta_phi_bound[:] = 0.0
        self._sw[:] = self._sw0
        self._f[:] = self._f0

    def reset(self) -> None:
        """Forget the adaptation (parameters back to their initial values).

        The default (anchored) fuzzy system is rebuilt at the next ``compute``.
        """
        from puma_gym.fast._casif import JOINT_LAYOUT

        self.fuzzy = self._fuzzy_arg
        self.kernel_state[:, JOINT_LAYOUT.offset["BUILT"]] = 0.0
        if self.fuzzy is not None:
            self._init_params(self.fuzzy.n_rules)
            self._write_fuzzy(self.fuzzy, np.zeros(N_JOINTS))
        self.last_s = np.zeros(N_JOINTS)

    def adaptive_state(self) -> dict[str, NDArray[np.float64]]:  # pragma: no cover - abstract
        """Copies of the adaptive parameters (for logging and tests)."""
        raise NotImplementedError

    def diagnostics(self) -> dict[str, Any]:
        """Scalar summaries per joint: max |theta| (N m) and the adaptive gains."""
        state = self.adaptive_state()
        out: dict[str, Any] = {}
        for key, val in state.items():
            out[key] = np.abs(val).max(axis=1) if val.ndim == 2 else val.copy()
        return out


class CASIF1(CasifBase):
    """CASIF1, Proposition 5.1 (5.10-5.12): inverse-model adaptive fuzzy sliding mode.

    ``u_i = W_i^T theta_i + (f_i / 2 + kd_i) S_i + d_i sign(S_i)`` with
    ``theta_dot = eta W S``, ``f_dot = gamma / 2 S^2``, ``d_dot = delta |S|``.

    Parameters (thesis values as defaults; see :class:`CasifBase` for the others)
    ----------
    eta
        Adaptation rate of the rule consequents (N m per (rad/s) per s), thesis 1.
    gamma
        Adaptation rate of f (N m s^2 / rad^2 per s), thesis 1.
    delta
        Adaptation rate of the switching gain d (N m per rad), thesis (750, 750, 750, 100,
        75, 75).
    kd
        Proportional gain on S (N m s/rad), thesis (10, 10, 10, 1, 0.5, 0.5).
    lam
        Surface slopes (1/s), default :data:`LAMBDA_CASIF1`.
    d_max
        Bound on d (N m) under projection, default the torque limits.
    f_max
        Bound on f (N m s/rad) under projection, default ``0.5 I_m / dt_design`` (f/2 then
        adds at most 0.25 to the discrete loop gain).
    d0
        Initial switching gain d(0) (N m). The thesis gives none. Default None: ``d_max``,
        the a-priori bound (actuator data only, model-free). Reason: the only fixed
        feedback of (5.10) is kd S with kd = 10 N m s/rad, which cannot hold the 250 N
        payload while d builds up from 0 (measured: 7.8 mm tool sag at t = 50 ms and a
        147 N m request on joint 2, docs/notes/controller_decisions_casif.md), and under
        the printed law d only grows and reaches that bound within 1-8 s on joints 1-3
        and 5 anyway. ``d0=0.0`` is the literal cold start.
    f0
        Initial f (N m s/rad), default 0.
    """

    name = "casif1"

    def __init__(
        self,
        eta: float | Sequence[float] | ArrayLike = float(_P["casif1"]["eta"]),
        gamma: float | Sequence[float] | ArrayLike = float(_P["casif1"]["gamma"]),
        delta: float | Sequence[float] | ArrayLike = tuple(_P["casif1"]["delta"]),
        kd: float | Sequence[float] | ArrayLike = tuple(_P["casif1"]["kd"]),
        lam: float | Sequence[float] | ArrayLike = LAMBDA_CASIF1,
        d_max: float | Sequence[float] | ArrayLike | None = None,
        f_max: float | Sequence[float] | ArrayLike | None = None,
        d0: float | Sequence[float] | ArrayLike | None = None,
        f0: float | Sequence[float] | ArrayLike = 0.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(lam=lam, **kwargs)
        self.eta = gain_vector(eta, "eta")
        self.gamma = gain_vector(gamma, "gamma")
        self.delta = gain_vector(delta, "delta")
        self.kd = gain_vector(kd, "kd")
        self.d_max = TORQUE_LIMITS.copy() if d_max is None else _positive_vector(d_max, "d_max")
        self.f_max = (
            0.5 * MOTOR_INERTIA / self.dt_design
            if f_max is None
            else _positive_vector(f_max, "f_max")
        )
        self.d0 = self.d_max.copy() if d0 is None else gain_vector(d0, "d0")
        self.f0 = gain_vector(f0, "f0")
        self._set_phi(self.d_max)
        self._sw0, self._f0 = self.d0, self.f0
        self._write_law(
            KS=self.kd, ETA=self.eta, RATE2=self.gamma, RATE_SW=self.delta, SW_MAX=self.d_max,
            F_MAX=self.f_max, SW0=self.d0, F0=self.f0,
        )
        self.d = self._sw  # views of kernel_state (N m; N m s/rad)
        self.f = self._f
        self.reset()

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self.d, self.f = self._sw, self._f

    def compute(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], ref: Reference, dt: float
    ) -> NDArray[np.float64]:
        """Joint torques (N m) of (5.10), then one Euler step of (5.11)-(5.12)."""
        s, w = self._surface(q, qd, ref)
        theta = self.theta
        u = _rowdot(w, theta) + (0.5 * self.f + self.kd) * s + self.d * self._switch(s)
        # Adaptation (explicit Euler), after the torque is formed.
        if self.leakage > 0.0:  # sigma-modification, evaluated at the old values
            self._leak(theta, self._theta_init, dt)
            self._leak(self.f, self.f0, dt)
            self._leak(self.d, self.d0, dt)
        step = (dt * self.eta) * s
        theta += step[:, None] * w
        self.f += (0.5 * dt) * self.gamma * (s * s)
        self.d += (dt * self.delta) * np.abs(s)
        if self.bound == "projection":
            self._project_theta(theta, self._theta_bound, np.abs(step))
            # d, f >= 0 already (non-negative increments, leakage towards d0, f0 >= 0).
            np.minimum(self.d, self.d_max, out=self.d)
            np.minimum(self.f, self.f_max, out=self.f)
        return u

    def adaptive_state(self) -> dict[str, NDArray[np.float64]]:
        """Copies of theta (6, M) (N m), f (6,) (N m s/rad) and d (6,) (N m)."""
        return {"theta": self.theta.copy(), "f": self.f.copy(), "d": self.d.copy()}


class CASIF2(CasifBase):
    """CASIF2, Proposition 5.2 (5.42-5.46): direct-model adaptive fuzzy sliding mode.

    ``u_i = W_i^T theta_i + W_i^T theta_phi_i + eps_i sign(S_i) [+ K_i S_i]`` with
    ``theta_dot = eta W S``, ``theta_phi_dot = sigma W S``, ``eps_dot = rho |S|``.

    Parameters (thesis values as defaults; see :class:`CasifBase` for the others)
    ----------
    eta, sigma
        Adaptation rates of the two consequent vectors (N m per (rad/s) per s), thesis 0.2.
    rho
        Adaptation rate of eps (N m per rad), thesis 2.
    K
        Gain of the ideal law (5.25), thesis (840, 840, 840, 42, 42, 42). With
        ``repair="ks"`` it is applied as a torque gain (N m s/rad) on S, i.e. with the
        unknown G_i^-1 of (5.25) taken as 1 kg m^2 (the controller stays model-free).
    repair
        ``"ks"`` (default): add ``K_i S_i``; ``"none"``: the law (5.42) as printed, which
        cannot hold the arm (docs/notes/controller_decisions_casif.md).
    lam
        Surface slopes (1/s), default :data:`LAMBDA_CASIF2`.
    eps_max
        Bound on eps (N m) under projection, default the torque limits.
    eps0
        Initial eps (N m), default 0.
    """

    name = "casif2"

    def __init__(
        self,
        eta: float | Sequence[float] | ArrayLike = float(_P["casif2"]["eta"]),
        sigma: float | Sequence[float] | ArrayLike = float(_P["casif2"]["sigma"]),
        rho: float | Sequence[float] | ArrayLike = float(_P["casif2"]["rho"]),
        K: float | Sequence[float] | ArrayLike = tuple(_P["casif2"]["K"]),
        repair: str = "ks",
        lam: float | Sequence[float] | ArrayLike = LAMBDA_CASIF2,
        eps_max: float | Sequence[float] | ArrayLike | None = None,
        eps0: float | Sequence[float] | ArrayLike = 0.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(lam=lam, **kwargs)
        self.eta = gain_vector(eta, "eta")
        self.sigma = gain_vector(sigma, "sigma")
        self.rho = gain_vector(rho, "rho")
        self.K = gain_vector(K, "K")
        if repair not in CASIF2_REPAIRS:
            raise ValueError(f"repair must be one of {CASIF2_REPAIRS}, got {repair!r}")
        self.repair = repair
        self._k_fb = self.K.copy() if repair == "ks" else np.zeros(N_JOINTS)
        self.eps_max = (
            TORQUE_LIMITS.copy() if eps_max is None else _positive_vector(eps_max, "eps_max")
        )
        self.eps0 = gain_vector(eps0, "eps0")
        self._set_phi(self.eps_max)
        self._sw0, self._f0 = self.eps0, np.zeros(N_JOINTS)
        self._write_law(
            KS=self._k_fb, ETA=self.eta, RATE2=self.sigma, RATE_SW=self.rho, SW_MAX=self.eps_max,
            F_MAX=np.zeros(N_JOINTS), SW0=self.eps0, F0=np.zeros(N_JOINTS),
        )
        self.eps = self._sw  # a view of kernel_state (N m)
        self.reset()

    def __setstate__(self, state: dict[str, Any]) -> None:
        super().__setstate__(state)
        self.eps = self._sw

    def compute(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], ref: Reference, dt: float
    ) -> NDArray[np.float64]:
        """Joint torques (N m) of (5.42)-(5.43) [+ K S], then one Euler step of (5.44)-(5.46)."""
        s, w = self._surface(q, qd, ref)
        theta, theta_phi = self.theta, self.theta_phi
        u = _rowdot(w, theta + theta_phi) + self.eps * self._switch(s) + self._k_fb * s
        # Adaptation (explicit Euler), after the torque is formed.
        if self.leakage > 0.0:  # sigma-modification, evaluated at the old values
            self._leak(theta, self._theta_init, dt)
            self._leak(theta_phi, 0.0, dt)
            self._leak(self.eps, self.eps0, dt)
        ds = dt * s
        step, step_phi = self.eta * ds, self.sigma * ds
        theta += step[:, None] * w
        theta_phi += step_phi[:, None] * w
        self.eps += (dt * self.rho) * np.abs(s)
        if self.bound == "projection":
            self._project_theta(theta, self._theta_bound, np.abs(step))
            self._project_theta(theta_phi, self._theta_phi_bound, np.abs(step_phi))
            np.minimum(self.eps, self.eps_max, out=self.eps)  # eps >= 0 already
        return u

    def adaptive_state(self) -> dict[str, NDArray[np.float64]]:
        """Copies of theta, theta_phi (6, M) (N m) and eps (6,) (N m)."""
        return {
            "theta": self.theta.copy(),
            "theta_phi": self.theta_phi.copy(),
            "eps": self.eps.copy(),
        }


CONTROLLERS: dict[str, type[CasifBase]] = {"casif1": CASIF1, "casif2": CASIF2}
"""Registry of the chapter-5 controllers by name."""
