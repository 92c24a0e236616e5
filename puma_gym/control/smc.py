"""Decentralised sliding-mode controllers of the thesis, chapter 4 (CMG-MDI1/2, CMG-MDD1/2).

All four laws act joint by joint on the joint-space tracking error of the reference
generator (:mod:`baselines.reference`, thesis Remark 4.1)::

    e = q_d - q,   e_dot = qd_d - qd                          (R4.1.2)
    S_i = e_dot_i + lambda_i e_i                              (R4.1.1), rad/s
    v_i = qdd_d,i + lambda_i e_dot_i                          (4.5), rad/s^2

so that ``S_dot_i = v_i - qdd_i`` (4.6). With the nominal closed-form model
``A0(q) qdd + H0(q, qd) = tau`` (:class:`~puma_gym.robot.dynamics.ClosedFormModel`,
``H0 = C qd + G + G_load + F``):

* **MDI1** (4.15, Remark 4.2; nominal *inverse* decentralised model, f0_i = a0_ii,
  g0_i + d0_i = H0_i)::

      u_i = a0_ii v_i + H0_i(q, qd) + K_i sw(S_i)

  Then ``a0_ii S_dot_i = Delta d_i - K_i sw(S_i)`` with ``Delta d_i`` the unmodelled part
  (the inertial coupling ``sum_{j != i} a_ij qdd_j`` and the plant/model mismatch).
* **MDI2** (4.27-4.28): MDI1 plus ``Z_i^T theta_i`` (N m), ``theta_i_dot = eta_i S_i Z_i``.
* **MDD1** (4.45, Remark 4.3; nominal *direct* decentralised model, G0_i = (A0^-1)_ii,
  F0_i + R0_i = -(A0^-1 H0)_i)::

      u_i = (v_i + (A0^-1 H0)_i + K_i sw(S_i)) / (A0^-1)_ii

  Then ``S_dot_i = -K_i sw(S_i) - Delta R_i`` with ``Delta R_i`` (rad/s^2) the coupling
  through the other joints' torques ``sum_{j != i} (A^-1)_ij tau_j`` and the mismatch.
* **MDD2** (4.55-4.56): MDD1 with ``- Z_i^T theta_i`` (rad/s^2) inside the bracket,
  ``theta_i_dot = -eta_i S_i Z_i``.

Sign check (e = q_d - q): every law above makes ``V_i = S_i^2 / 2`` decrease outside the
boundary layer whenever ``K_i`` exceeds the unknown term, and each adaptation law moves
``Z^T theta`` toward the unknown term (MDI2: ``Delta d > Z^T theta`` drives S > 0 and
``theta_dot = +eta S Z`` raises ``Z^T theta``; MDD2: ``Delta R > Z^T theta`` drives S < 0 and
``theta_dot = -eta S Z`` raises it). The thesis's printed signs are consistent with this;
they are reproduced unchanged.

Discrete time (SPEC section 7, **decide**): ``sw`` is one of ``sign``, ``sat`` or ``tanh``
(:func:`baselines.base.switch`). The default is ``sat`` with the *discrete-time* boundary
layer ``phi_i = K_i dt / (c m_i)``, recomputed at each call from the control period dt:
``m_i`` is the input gain from u_i to S_dot_i of the law (``a0_ii(q)`` kg m^2 for MDI, 1 for
MDD, whose switching term is already an acceleration) and ``c = boundary_gain`` (default
0.5). Inside the layer the switching term is ``c m_i S_i / dt``: it removes the fraction c of
S per control step (Gao's discrete reaching law), so the layer is the quasi-sliding band of
width ~ K dt / m that an ideal ``sign`` law cannot beat at this sampling rate, without its
limit cycle. c = 0.5 keeps ``c * max eig(A^-1 diag A) < 2`` (discrete stability) with a
margin for the inertial coupling (max eig about 1.3 on the PUMA). See
``docs/notes/controller_decisions_smc.md`` for the chattering measurements behind it.

Units: q rad, qd rad/s, S rad/s, torques N m, lambda 1/s, K N m (MDI) or rad/s^2 (MDD),
eta (N m)/(rad/s) per unit regressor^2 (MDI2) or (rad/s^2)/(rad/s) (MDD2).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.control.base import SWITCHING_FUNCTIONS, Controller, Reference, gain_vector, switch
from puma_gym.robot.dynamics import ClosedFormModel, DynamicsModel
from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, PAYLOAD_N, thesis_parameters

__all__ = [
    "REGRESSORS",
    "regressor",
    "nominal_model",
    "SlidingModeController",
    "SMC_MDI1",
    "SMC_MDI2",
    "SMC_MDD1",
    "SMC_MDD2",
    "CONTROLLERS",
]

Vec = NDArray[np.float64]
GainLike = float | Sequence[float] | ArrayLike

_P = thesis_parameters()

REGRESSORS = ("local", "friction")
"""Regressors Z_i for the adaptive laws (the thesis does not give one, SPEC **decide**).

* ``"local"`` (default): ``Z_i = [1, sin q_i, cos q_i, qd_i, qdd_d,i]``: a constant offset
  (payload or gravity bias), the one-joint gravity shape, viscous friction, and the
  diagonal-inertia error times the reference acceleration; all local to joint i (the laws
  are decentralised), smooth, and of order 1 in SI units along the thesis trajectory.
* ``"friction"``: ``Z_i = [1, qd_i, tanh(qd_i / 0.01), sin q_i, cos q_i]``: the SPEC's
  example ``[1, qd, sign(qd), sin q, cos q]`` with the sign smoothed over 0.01 rad/s (a
  discontinuous regressor would inject its own switching into the adaptive term).
"""

_FRICTION_REGRESSOR_VELOCITY = 0.01
"""Velocity (rad/s) over which the "friction" regressor's tanh replaces sign(qd)."""

#: Number of entries of each regressor.
REGRESSOR_SIZE: dict[str, int] = {"local": 5, "friction": 5}


def regressor(kind: str, q: Vec, qd: Vec, qdd_d: Vec) -> Vec:
    """The regressor matrix Z (shape (6, p)), row i = Z_i of joint i (see :data:`REGRESSORS`)."""
    if kind == "local":
        return np.column_stack([np.ones(6), np.sin(q), np.cos(q), qd, qdd_d])
    if kind == "friction":
        return np.column_stack(
            [np.ones(6), qd, np.tanh(qd / _FRICTION_REGRESSOR_VELOCITY), np.sin(q), np.cos(q)]
        )
    raise ValueError(f"regressor must be one of {REGRESSORS}, got {kind!r}")


def nominal_model(
    model: DynamicsModel | None,
    nominal_payload: float | None,
    default_payload: float,
    tool_length: float,
    nominal_friction: bool,
) -> DynamicsModel:
    """The controller's nominal model: ``model`` if given, else a :class:`ClosedFormModel`.

    ``nominal_payload`` (N) defaults to ``default_payload`` (the thesis test's payload: the
    controller knows the load, SPEC section 2 **decide**); it may not be combined with an
    explicit ``model`` (that model already fixes its payload).
    """
    if model is not None:
        if nominal_payload is not None:
            raise ValueError("give either model or nominal_payload, not both")
        for attr in ("mass_matrix", "bias"):
            if not callable(getattr(model, attr, None)):
                raise TypeError(f"model must provide {attr}(q, ...), got {type(model).__name__}")
        return model
    payload = default_payload if nominal_payload is None else float(nominal_payload)
    return ClosedFormModel(payload=payload, tool_length=tool_length, friction=nominal_friction)


def _mass_and_bias(model: DynamicsModel, q: Vec, qd: Vec) -> tuple[Vec, Vec]:
    both = getattr(model, "mass_matrix_and_bias", None)
    if callable(both):
        a0, h0 = both(q, qd)
        return np.asarray(a0, dtype=np.float64), np.asarray(h0, dtype=np.float64)
    return (
        np.asarray(model.mass_matrix(q), dtype=np.float64),
        np.asarray(model.bias(q, qd), dtype=np.float64),
    )


def _check_dt(dt: float) -> float:
    value = float(dt)
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"dt must be a positive finite control period in s, got {dt!r}")
    return value


class SlidingModeController(Controller):
    """Common machinery of the four decentralised sliding-mode laws (see module docstring).

    Subclasses fix ``family`` ("MDI" or "MDD") and ``adaptive``; the constructor arguments
    below are shared.

    Args:
        model: nominal dynamics model (``mass_matrix(q)``, ``bias(q, qd)``); default a
            :class:`ClosedFormModel` with ``nominal_payload``, ``tool_length`` and
            ``nominal_friction``.
        lam: sliding-surface slopes lambda_i (1/s), > 0, scalar or 6 entries.
        K: switching gains K_i (N m for MDI, rad/s^2 for MDD), >= 0.
        switching: ``"sign"``, ``"sat"`` (default) or ``"tanh"``.
        phi: boundary-layer widths (rad/s) for sat/tanh, > 0; ``None`` (default) = the
            discrete-time layer ``K_i dt / (boundary_gain m_i)`` recomputed at each call.
        boundary_gain: c of the automatic layer, in (0, 2) (dimensionless), default 0.5.
        tool_length: l6 (m) of the default nominal model.
        nominal_payload: weight (N) known to the default nominal model; ``None`` = the
            thesis's sliding-mode test payload (``PAYLOAD_N["smc"]`` = 315 N).
        nominal_friction: include the thesis joint friction in the default nominal model.
    """

    family: ClassVar[Literal["MDI", "MDD"]] = "MDI"
    adaptive: ClassVar[bool] = False

    def __init__(
        self,
        model: DynamicsModel | None = None,
        *,
        lam: GainLike,
        K: GainLike,
        switching: str = "sat",
        phi: GainLike | None = None,
        boundary_gain: float = 0.5,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        nominal_payload: float | None = None,
        nominal_friction: bool = True,
    ) -> None:
        self.model = nominal_model(
            model, nominal_payload, PAYLOAD_N["smc"], tool_length, nominal_friction
        )
        self.lam = gain_vector(lam, "lam", allow_zero=False)
        self.K = gain_vector(K, "K")
        if switching not in SWITCHING_FUNCTIONS:
            raise ValueError(f"switching must be one of {SWITCHING_FUNCTIONS}, got {switching!r}")
        self.switching = switching
        self.phi: Vec | None = None if phi is None else gain_vector(phi, "phi", allow_zero=False)
        c = float(boundary_gain)
        if not (np.isfinite(c) and 0.0 < c < 2.0):
            raise ValueError(f"boundary_gain must be in (0, 2), got {boundary_gain!r}")
        self.boundary_gain = c
        self._ready = False
        #: Last computed sliding variable S (rad/s), for logging; None before compute.
        self.last_S: Vec | None = None

    # --- state -------------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new episode (clears the adaptive parameters of MDI2/MDD2)."""
        self._ready = True
        self.last_S = None

    def _require_reset(self) -> None:
        if not self._ready:
            raise RuntimeError(f"{type(self).__name__}.compute called before reset()")

    # --- pieces ------------------------------------------------------------------------
    def boundary_layer(self, input_gain: Vec, dt: float) -> Vec:
        """Boundary-layer widths phi (rad/s) used at this step (see module docstring)."""
        if self.phi is not None:
            return self.phi
        phi = self.K * dt / (self.boundary_gain * input_gain)
        return np.maximum(phi, 1e-12)

    def sliding(self, q: Vec, qd: Vec, ref: Reference) -> tuple[Vec, Vec, Vec]:
        """``(e, S, v)``: joint error (rad), sliding variable (rad/s), v (rad/s^2)."""
        e = np.asarray(ref.q_d, dtype=np.float64) - q
        e_dot = np.asarray(ref.qd_d, dtype=np.float64) - qd
        s = e_dot + self.lam * e
        v = np.asarray(ref.qdd_d, dtype=np.float64) + self.lam * e_dot
        return e, s, v

    def _adaptive_term(self, q: Vec, qd: Vec, ref: Reference, s: Vec, dt: float) -> Vec:
        return np.zeros(6)

    # --- law ---------------------------------------------------------------------------
    def compute(self, q: Vec, qd: Vec, ref: Reference, dt: float) -> Vec:
        """Joint torques (N m) of the law for state (q rad, qd rad/s), reference, period dt (s)."""
        self._require_reset()
        q = as_joint_vector(q, "q")
        qd = as_joint_vector(qd, "qd")
        dt = _check_dt(dt)
        _, s, v = self.sliding(q, qd, ref)
        a0, h0 = _mass_and_bias(self.model, q, qd)
        adapt = self._adaptive_term(q, qd, ref, s, dt)
        if self.family == "MDI":
            m = np.diag(a0).copy()
            sw = self.K * switch(s, self.switching, self.boundary_layer(m, dt))
            tau = m * v + h0 + adapt + sw
        else:
            a_inv = np.linalg.inv(a0)
            g0 = np.diag(a_inv).copy()
            sw = self.K * switch(s, self.switching, self.boundary_layer(np.ones(6), dt))
            tau = (v + a_inv @ h0 - adapt + sw) / g0
        self.last_S = s
        return tau


class _AdaptiveSlidingMode(SlidingModeController):
    """Adaptive term ``Z_i^T theta_i`` with a projected (box) and optionally leaky update.

    ``theta_dot_i = sigma_sign * eta_i S_i Z_i - leakage * theta_i`` (explicit Euler over
    the control period), then each entry is clipped to ``[-theta_bound_i, theta_bound_i]``
    (projection: keeps theta bounded whatever S does, and leaves the thesis's update
    untouched inside the box). The adaptive term is computed with theta before the update.
    """

    adaptive: ClassVar[bool] = True
    _update_sign: ClassVar[float] = 1.0

    def _init_adaptive(
        self, eta: GainLike, regressor_kind: str, theta_bound: GainLike, leakage: float
    ) -> None:
        if regressor_kind not in REGRESSORS:
            raise ValueError(f"regressor must be one of {REGRESSORS}, got {regressor_kind!r}")
        self.regressor = regressor_kind
        self.eta = gain_vector(eta, "eta")
        self.theta_bound = gain_vector(theta_bound, "theta_bound", allow_zero=False)
        lk = float(leakage)
        if not (np.isfinite(lk) and lk >= 0.0):
            raise ValueError(f"leakage must be a finite rate >= 0 in 1/s, got {leakage!r}")
        self.leakage = lk
        self.theta = np.zeros((6, REGRESSOR_SIZE[regressor_kind]))

    def reset(self) -> None:
        """Start a new episode: theta = 0."""
        super().reset()
        self.theta = np.zeros_like(self.theta)

    def _adaptive_term(self, q: Vec, qd: Vec, ref: Reference, s: Vec, dt: float) -> Vec:
        z = regressor(self.regressor, q, qd, np.asarray(ref.qdd_d, dtype=np.float64))
        term = np.einsum("ij,ij->i", z, self.theta)
        theta_dot = self._update_sign * (self.eta * s)[:, None] * z - self.leakage * self.theta
        bound = self.theta_bound[:, None]
        self.theta = np.clip(self.theta + dt * theta_dot, -bound, bound)
        return term


_MDI = _P["smc_mdi1"]
_MDI2 = _P["smc_mdi2"]
_MDD = _P["smc_mdd1"]
_MDD2 = _P["smc_mdd2"]


class SMC_MDI1(SlidingModeController):
    """CMG-MDI1 (thesis 4.15): ``u_i = a0_ii v_i + H0_i + K_i sw(S_i)``.

    Defaults (thesis 4.1.4.1): lambda = (750, 750, 750, 75, 75, 75) 1/s,
    K = (4, 4, 4, 0.2, 0.2, 0.2) N m, payload 315 N known to the nominal model.
    Other arguments: see :class:`SlidingModeController`.
    """

    name = "smc_mdi1"
    family = "MDI"

    def __init__(
        self,
        model: DynamicsModel | None = None,
        *,
        lam: GainLike = tuple(_MDI["lambda"]),
        K: GainLike = tuple(_MDI["K"]),
        switching: str = "sat",
        phi: GainLike | None = None,
        boundary_gain: float = 0.5,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        nominal_payload: float | None = None,
        nominal_friction: bool = True,
    ) -> None:
        super().__init__(
            model, lam=lam, K=K, switching=switching, phi=phi, boundary_gain=boundary_gain,
            tool_length=tool_length, nominal_payload=nominal_payload,
            nominal_friction=nominal_friction,
        )


class SMC_MDD1(SlidingModeController):
    """CMG-MDD1 (thesis 4.45): ``u_i = (v_i + (A0^-1 H0)_i + K_i sw(S_i)) / (A0^-1)_ii``.

    Defaults (thesis 4.2.4.1): lambda = (75, 75, 75, 7.5, 7.5, 7.5) 1/s,
    K = (400, 400, 400, 20, 20, 20) rad/s^2, payload 315 N known to the nominal model.
    """

    name = "smc_mdd1"
    family = "MDD"

    def __init__(
        self,
        model: DynamicsModel | None = None,
        *,
        lam: GainLike = tuple(_MDD["lambda"]),
        K: GainLike = tuple(_MDD["K"]),
        switching: str = "sat",
        phi: GainLike | None = None,
        boundary_gain: float = 0.5,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        nominal_payload: float | None = None,
        nominal_friction: bool = True,
    ) -> None:
        super().__init__(
            model, lam=lam, K=K, switching=switching, phi=phi, boundary_gain=boundary_gain,
            tool_length=tool_length, nominal_payload=nominal_payload,
            nominal_friction=nominal_friction,
        )


_MDI_THETA_BOUND = tuple(_MDI["K"])
_MDD_THETA_BOUND = tuple(_MDD["K"])


class SMC_MDI2(_AdaptiveSlidingMode):
    """CMG-MDI2 (thesis 4.27-4.28): MDI1 + ``Z_i^T theta_i``, ``theta_i_dot = eta_i S_i Z_i``.

    Defaults: lambda and K of MDI1 (not restated by the thesis for MDI2), eta = 0.13579,
    regressor ``"local"`` (:data:`REGRESSORS`), ``theta_bound`` = MDI1's K (N m per unit
    regressor entry: the bound on the unknown term that the thesis's own non-adaptive
    design assumes, K_i >= bound by 4.16), no leakage.

    Args (beyond :class:`SlidingModeController`):
        eta: adaptation gains eta_i, >= 0.
        regressor: ``"local"`` or ``"friction"``.
        theta_bound: box bound of every theta entry (N m), > 0.
        leakage: sigma-modification rate (1/s), >= 0 (0 = the thesis's pure integrator).
    """

    name = "smc_mdi2"
    family = "MDI"
    _update_sign = 1.0

    def __init__(
        self,
        model: DynamicsModel | None = None,
        *,
        lam: GainLike = tuple(_MDI2["lambda"]),
        K: GainLike = tuple(_MDI2["K"]),
        eta: GainLike = float(_MDI2["eta"]),
        regressor: str = "local",
        theta_bound: GainLike = _MDI_THETA_BOUND,
        leakage: float = 0.0,
        switching: str = "sat",
        phi: GainLike | None = None,
        boundary_gain: float = 0.5,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        nominal_payload: float | None = None,
        nominal_friction: bool = True,
    ) -> None:
        super().__init__(
            model, lam=lam, K=K, switching=switching, phi=phi, boundary_gain=boundary_gain,
            tool_length=tool_length, nominal_payload=nominal_payload,
            nominal_friction=nominal_friction,
        )
        self._init_adaptive(eta, regressor, theta_bound, leakage)


class SMC_MDD2(_AdaptiveSlidingMode):
    """CMG-MDD2 (thesis 4.55-4.56): MDD1 with ``- Z_i^T theta_i``, ``theta_dot = -eta S Z``.

    Defaults: lambda of MDD1 (not restated for MDD2), K = (10, 8, 7, 5, 5, 0.5) rad/s^2,
    eta = (0.013, 0.015, 0.0019, 0.0014, 0.13, 0.13), regressor ``"local"``,
    ``theta_bound`` = MDD1's K (rad/s^2, the bound the non-adaptive design assumes, 4.46),
    no leakage. Arguments as :class:`SMC_MDI2`.
    """

    name = "smc_mdd2"
    family = "MDD"
    _update_sign = -1.0

    def __init__(
        self,
        model: DynamicsModel | None = None,
        *,
        lam: GainLike = tuple(_MDD2["lambda"]),
        K: GainLike = tuple(_MDD2["K"]),
        eta: GainLike = tuple(_MDD2["eta"]),
        regressor: str = "local",
        theta_bound: GainLike = _MDD_THETA_BOUND,
        leakage: float = 0.0,
        switching: str = "sat",
        phi: GainLike | None = None,
        boundary_gain: float = 0.5,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        nominal_payload: float | None = None,
        nominal_friction: bool = True,
    ) -> None:
        super().__init__(
            model, lam=lam, K=K, switching=switching, phi=phi, boundary_gain=boundary_gain,
            tool_length=tool_length, nominal_payload=nominal_payload,
            nominal_friction=nominal_friction,
        )
        self._init_adaptive(eta, regressor, theta_bound, leakage)


CONTROLLERS: dict[str, type[SlidingModeController]] = {
    "smc_mdi1": SMC_MDI1,
    "smc_mdi2": SMC_MDI2,
    "smc_mdd1": SMC_MDD1,
    "smc_mdd2": SMC_MDD2,
}
"""Registry name -> class of this module's controllers."""
