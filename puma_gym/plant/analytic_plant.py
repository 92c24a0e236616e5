"""The closed-form (analytic) plant: the Annex 4 model integrated by fixed-step RK4.

The plant integrates ``A(q) qdd + C(q, qd) qd + G(q) + G_load(q) + F(qd) = tau``
(:mod:`puma_gym.robot.dynamics`) with the classical 4th-order Runge-Kutta method, ``tau``
held constant over the step (zero-order hold). One call to :meth:`AnalyticPlant.step`
advances ``dt`` seconds in ``substeps`` RK4 steps of ``dt / substeps``.

Parameter mismatch: pass ``model=ClosedFormModel(..., inertia_scale=1.1, ...)`` (or any
object with ``forward_dynamics(q, qd, tau) -> qdd``) to simulate a plant whose parameters
differ from the controller's nominal model.

Friction note: the thesis friction is discontinuous at ``qd == 0`` (Coulomb terms), so a
joint at rest under a small torque chatters around zero velocity with an amplitude of about
``Fc dt / a_ii`` (a few 1e-3 rad/s at dt = 1 ms); this is the usual behaviour of a
fixed-step simulation of Coulomb friction and is deterministic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.plant.base import Plant, PlantDiverged, validate_dt, validate_payload
from puma_gym.robot.dynamics import ClosedFormModel, DynamicsModel
from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, N_JOINTS, validate_tool_length

__all__ = ["AnalyticPlant"]

_FastFD = Callable[[Sequence[float], Sequence[float], Sequence[float]], Sequence[float]]

# Arithmetic failures that only non-finite or astronomically large states can cause inside
# the (validated-input) scalar dynamics: math.sin(inf), sqrt of a negative pivot, x ** 2
# overflow, a zero pivot. They are reported as divergence.
_NUMERIC_ERRORS = (ValueError, OverflowError, ZeroDivisionError, FloatingPointError)


def _fast_joint_list(x: ArrayLike, name: str) -> list[float]:
    """Validated joint vector as 6 Python floats (fast path for float64 ndarrays)."""
    if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (N_JOINTS,):
        out: list[float] = x.tolist()
        if math.isfinite(sum(out)):  # NaN/inf always propagate through the sum
            return out
    return as_joint_vector(x, name).tolist()


def _wrap_model(model: Any) -> _FastFD:
    """A list-in/list-out forward-dynamics callable for ``model``."""
    fast = getattr(model, "forward_dynamics_fast", None)
    if callable(fast):
        return fast
    fd = getattr(model, "forward_dynamics", None)
    if not callable(fd):
        raise ValueError(
            f"model must have a forward_dynamics(q, qd, tau) method, got {type(model).__name__}"
        )

    def wrapped(q: Sequence[float], qd: Sequence[float], tau: Sequence[float]) -> list[float]:
        out = np.asarray(fd(np.array(q), np.array(qd), np.array(tau)), dtype=np.float64)
        if out.shape != (N_JOINTS,):
            raise ValueError(f"model.forward_dynamics must return shape (6,), got {out.shape}")
        return out.tolist()

    return wrapped


class AnalyticPlant(Plant):
    """PUMA 560 plant from the closed-form model, fixed-step RK4 with zero-order-hold torque.

    Args:
        dt: step (s) of one :meth:`step`, in (0, 0.1].
        payload: weight at the tool point (N), in [0, 1000]. Default 0 (or the model's).
        tool_length: l6 (m), tool point on z6 from the wrist centre. Default
            ``params.DEFAULT_TOOL_LENGTH`` (or the model's).
        friction: include the thesis joint friction. Default True (or the model's).
        substeps: number of RK4 steps per ``dt`` (integer >= 1).
        model: optional dynamics to integrate instead of the nominal
            ``ClosedFormModel(payload, tool_length, friction)``: an object with
            ``forward_dynamics(q, qd, tau) -> qdd`` (and, for speed,
            ``forward_dynamics_fast`` on float lists, as :class:`ClosedFormModel`). Its
            ``payload``, ``tool_length`` and ``friction`` attributes, if present, become the
            plant's; passing a conflicting explicit value raises ValueError.
        wrist_friction: with no ``model``, also apply the (non-thesis) wrist friction.

    Contract: see :mod:`puma_gym.plant.base`. On divergence (non-finite state, a joint
    state beyond ``DIVERGENCE_BOUND``, or an arithmetic failure inside the dynamics) the
    plant keeps the last finite state and clock, sets ``diverged`` and raises
    :class:`PlantDiverged`, and raises again on every ``step`` until :meth:`reset`.
    """

    backend = "analytic"

    def __init__(
        self,
        dt: float = 1.0e-3,
        payload: float | None = None,
        tool_length: float | None = None,
        friction: bool | None = None,
        *,
        substeps: int = 1,
        model: DynamicsModel | None = None,
        wrist_friction: bool = False,
    ) -> None:
        if model is None:
            super().__init__(
                dt=dt,
                payload=0.0 if payload is None else payload,
                tool_length=DEFAULT_TOOL_LENGTH if tool_length is None else tool_length,
                friction=True if friction is None else friction,
            )
            model = ClosedFormModel(
                payload=self.payload,
                tool_length=self.tool_length,
                friction=self.friction,
                wrist_friction=wrist_friction,
            )
        else:
            if wrist_friction:
                raise ValueError("wrist_friction is set on the model, not with model=...")
            payload = self._from_model(model, "payload", payload, 0.0)
            tool_length = self._from_model(model, "tool_length", tool_length, DEFAULT_TOOL_LENGTH)
            friction = self._from_model(model, "friction", friction, True)
            super().__init__(
                dt=dt,
                payload=validate_payload(payload),
                tool_length=validate_tool_length(tool_length),
                friction=bool(friction),
            )
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer):
            raise ValueError(f"substeps must be an integer >= 1, got {substeps!r}")
        if not 1 <= int(substeps) <= 1000:
            raise ValueError(f"substeps must be an integer in [1, 1000], got {substeps!r}")
        self.substeps = int(substeps)
        self.model = model
        self.mass_scale = 1.0
        self.friction_scale = 1.0
        self._fd = _wrap_model(model)
        self._h = self.dt / self.substeps
        self._q = [0.0] * N_JOINTS
        self._qd = [0.0] * N_JOINTS
        self._steps = 0

    @staticmethod
    def _from_model(model: Any, attr: str, given: Any, default: Any) -> Any:
        has = hasattr(model, attr)
        if given is None:
            return getattr(model, attr) if has else default
        if has and getattr(model, attr) != given:
            raise ValueError(
                f"{attr}={given!r} conflicts with model.{attr}={getattr(model, attr)!r}; "
                f"set it on the model only"
            )
        return given

    def set_mismatch(self, mass_scale: float = 1.0, friction_scale: float = 1.0) -> None:
        """Run the plant on a closed-form model whose inertia and gravity are scaled by
        ``mass_scale`` and friction by ``friction_scale`` (payload and tool unchanged)."""
        ms = self._check_scale(mass_scale, "mass_scale")
        fs = self._check_scale(friction_scale, "friction_scale")
        base = self.model
        if not isinstance(base, ClosedFormModel):
            raise NotImplementedError("set_mismatch needs the plant's own ClosedFormModel")
        self.model = ClosedFormModel(
            payload=base.payload,
            tool_length=base.tool_length,
            friction=base.friction,
            inertia_scale=ms,
            gravity_scale=ms,
            friction_scale=fs,
            wrist_friction=base.wrist_friction,
            payload_jacobian=base.payload_jacobian,
        )
        self._fd = _wrap_model(self.model)
        self.mass_scale, self.friction_scale = ms, fs

    @property
    def dt(self) -> float:
        """Step (s) of one :meth:`step`, in (0, 0.1]; setting it validates it (as
        ``MujocoPlant.dt``) and sets the RK4 step to ``dt / substeps``. Between episodes:
        ``t`` is ``n_steps * dt``."""
        return self._dt

    @dt.setter
    def dt(self, value: float) -> None:
        self._dt = validate_dt(value)
        if "substeps" in self.__dict__:  # not yet during Plant.__init__ (set below)
            self._h = self._dt / self.substeps

    def __setstate__(self, state: dict[str, Any]) -> None:
        if "dt" in state:  # pickled before dt became a property
            state["_dt"] = state.pop("dt")
        self.__dict__.update(state)

    @property
    def payload(self) -> float:
        """Weight (N) at the tool point; setting it rebuilds the plant's own closed-form model."""
        return self._payload

    @payload.setter
    def payload(self, value: float) -> None:
        self._payload = validate_payload(value)
        m = self.__dict__.get("model")
        if isinstance(m, ClosedFormModel) and m.payload != self._payload:
            self.model = ClosedFormModel(
                payload=self._payload,
                tool_length=m.tool_length,
                friction=m.friction,
                inertia_scale=m.inertia_scale,
                gravity_scale=m.gravity_scale,
                friction_scale=m.friction_scale,
                wrist_friction=m.wrist_friction,
                payload_jacobian=m.payload_jacobian,
            )
            self._fd = _wrap_model(self.model)

    # --- Plant API -----------------------------------------------------------------------
    def reset(self, q: ArrayLike, qd: ArrayLike | None = None) -> None:
        """Set the joint state (rad, rad/s; qd defaults to zero), the clock to 0, clear
        ``diverged``."""
        qv, qdv = self._check_state(q, qd)
        self._q = qv.tolist()
        self._qd = qdv.tolist()
        self._steps = 0
        self.diverged = False

    def step(self, tau: ArrayLike) -> None:
        """Advance ``dt`` s under joint torques ``tau`` (N m, shape (6,), finite), held
        constant over the step. Raises :class:`PlantDiverged` on divergence."""
        if self.diverged:
            raise PlantDiverged(f"plant diverged at t = {self.t:.6g} s; call reset() first")
        u = _fast_joint_list(tau, "tau")
        q = self._q
        v = self._qd
        try:
            for _ in range(self.substeps):
                q, v = self._rk4(q, v, u)
            ok = self._finite(q) and self._finite(v)
        except _NUMERIC_ERRORS:
            ok = False
        if not ok:
            self.diverged = True
            raise PlantDiverged(
                f"analytic plant state became non-finite or exceeded "
                f"{self.DIVERGENCE_BOUND:g} during the step from t = {self.t:.6g} s "
                f"(max |tau| = {max(abs(x) for x in u):.3g} N m)"
            )
        self._q = q
        self._qd = v
        self._steps += 1

    @property
    def q(self) -> NDArray[np.float64]:
        """Joint angles (rad), a copy."""
        return np.array(self._q)

    @property
    def qd(self) -> NDArray[np.float64]:
        """Joint velocities (rad/s), a copy."""
        return np.array(self._qd)

    @property
    def t(self) -> float:
        """Simulated time since reset (s), ``n_steps * dt`` (no accumulated rounding)."""
        return self._steps * self.dt

    # --- internals -----------------------------------------------------------------------
    def _finite(self, x: Sequence[float]) -> bool:
        bound = self.DIVERGENCE_BOUND
        return all(math.isfinite(xi) and abs(xi) < bound for xi in x)

    def _rk4(
        self, q: list[float], v: list[float], u: list[float]
    ) -> tuple[list[float], list[float]]:
        """One classical RK4 step of size ``self._h`` for (q, qd), torque ``u`` held."""
        fd = self._fd
        h = self._h
        hh = 0.5 * h
        r = range(N_JOINTS)
        a1 = fd(q, v, u)
        q2 = [q[i] + hh * v[i] for i in r]
        v2 = [v[i] + hh * a1[i] for i in r]
        a2 = fd(q2, v2, u)
        q3 = [q[i] + hh * v2[i] for i in r]
        v3 = [v[i] + hh * a2[i] for i in r]
        a3 = fd(q3, v3, u)
        q4 = [q[i] + h * v3[i] for i in r]
        v4 = [v[i] + h * a3[i] for i in r]
        a4 = fd(q4, v4, u)
        h6 = h / 6.0
        qn = [q[i] + h6 * (v[i] + 2.0 * (v2[i] + v3[i]) + v4[i]) for i in r]
        vn = [v[i] + h6 * (a1[i] + 2.0 * (a2[i] + a3[i]) + a4[i]) for i in r]
        return qn, vn
