"""Packing of controllers and avoidance methods for the compiled kernels, and drop-in wrappers.

A piece is *supported* when the compiled kernel implements exactly its law: the sliding-mode
laws and computed torque with a :class:`~puma_gym.robot.dynamics.ClosedFormModel` nominal
model, and the four avoidance methods of :mod:`puma_gym.avoidance` (exact classes, not
subclasses, whose behaviour the kernel cannot know). Anything else keeps its numpy path.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.fast import _avoid, _ctrl
from puma_gym.fast._ctrl import MP_SIZE
from puma_gym.fast._kin import TASK_IDS

__all__ = [
    "ControllerPack",
    "AvoidancePack",
    "pack_controller",
    "pack_avoidance",
    "controller_supported",
    "avoidance_supported",
    "FastController",
    "FastAvoidance",
    "fast_controller",
    "fast_avoidance",
]

Vec = NDArray[np.float64]

CTRL_NONE = 0  # not compiled: the numpy controller runs
CTRL_SMC = 1
CTRL_CT = 2
CTRL_CASIF = 3  # CASIF1 / CASIF2 (puma_gym.fast._casif); state: the controller's kernel_state
_SWITCH = {"sign": 0, "sat": 1, "tanh": 2}
_REGRESSOR = {"local": 0, "friction": 1}


def _model_params(model: Any) -> Vec | None:
    from puma_gym.robot.dynamics import ClosedFormModel

    if type(model) is not ClosedFormModel:
        return None
    p = model._p
    return np.array(
        [p.ks, p.gs, p.fs, 1.0 if p.friction else 0.0, 1.0 if p.wrist else 0.0, p.weight, p.l6,
         1.0 if p.load6 else 0.0],
        dtype=np.float64,
    )


class ControllerPack:
    """Kernel id and packed parameters of one controller (``kind == CTRL_NONE``: numpy)."""

    def __init__(self, ctrl: Any) -> None:
        from puma_gym.control.computed_torque import ComputedTorque
        from puma_gym.control.smc import SlidingModeController, _AdaptiveSlidingMode

        self.ctrl = ctrl
        self.model = getattr(ctrl, "model", None)
        self.kind = CTRL_NONE
        self.cp = np.zeros(40)
        self.ci = np.zeros(8, dtype=np.int64)
        self.mp = np.zeros(MP_SIZE)
        if _pack_casif(ctrl, self.ci):
            self.kind = CTRL_CASIF
            return
        mp = _model_params(self.model)
        if mp is None:
            return
        self.mp = mp
        if isinstance(ctrl, SlidingModeController) and type(ctrl).compute is (
            SlidingModeController.compute
        ):
            adaptive = isinstance(ctrl, _AdaptiveSlidingMode)
            if adaptive and type(ctrl)._adaptive_term is not _AdaptiveSlidingMode._adaptive_term:
                return
            if not adaptive and type(ctrl)._adaptive_term is not (
                SlidingModeController._adaptive_term
            ):
                return
            cp = self.cp
            cp[0:6] = ctrl.lam
            cp[6:12] = ctrl.K
            if ctrl.phi is not None:
                cp[12:18] = ctrl.phi
            cp[18] = ctrl.boundary_gain
            ad: Any = ctrl  # the adaptive subclass's attributes
            if adaptive:
                cp[19:25] = ad.eta
                cp[25:31] = ad.theta_bound
                cp[31] = ad.leakage
                cp[32] = ad._update_sign
            self.ci[:5] = (
                0 if ctrl.family == "MDI" else 1,
                _SWITCH[ctrl.switching],
                0 if ctrl.phi is None else 1,
                1 if adaptive else 0,
                _REGRESSOR[ad.regressor] if adaptive else 0,
            )
            self.kind = CTRL_SMC
        elif type(ctrl) is ComputedTorque:
            m = ctrl.m
            self.cp[0:m] = ctrl.Kp
            self.cp[5 : 5 + m] = ctrl.Kd
            self.cp[10] = ctrl.null_space_damping
            self.ci[0] = TASK_IDS[ctrl.task]
            self.ci[1] = m
            self.tool_length = float(ctrl.tool_length)
            self.kind = CTRL_CT

    def current(self) -> bool:
        """The controller still has the model the pack was built with."""
        return getattr(self.ctrl, "model", None) is self.model


def _pack_casif(ctrl: Any, ci: NDArray[np.int64]) -> bool:
    """CASIF1/CASIF2 (exact classes) into ``ci`` (``_casif.CI_LAYOUT``); False if not one or
    its fuzzy system has no kernel (more than ``_casif.MAX_SETS`` sets per input)."""
    from puma_gym.control.casif import CASIF1, CASIF2
    from puma_gym.fast import _casif

    t = type(ctrl)
    if t not in (CASIF1, CASIF2) or max(ctrl.n_sets_per_input) > _casif.MAX_SETS:
        return False
    lay = _casif.CI_LAYOUT
    ci[:] = 0
    ci[lay.offset["LAW"]] = _casif.LAW_CASIF1 if t is CASIF1 else _casif.LAW_CASIF2
    ci[lay.offset["SWITCH"]] = _SWITCH[ctrl.switching]
    ci[lay.offset["PROJECT"]] = 1 if ctrl.bound == "projection" else 0
    fz = ctrl._fuzzy_arg  # a given fuzzy system (its centres are in kernel_state), or None
    shape = fz.shape if fz is not None else ctrl.membership
    ci[lay.offset["SHAPE"]] = (
        _casif.SHAPE_GAUSSIAN if shape == "gaussian" else _casif.SHAPE_TRIANGULAR
    )
    lay.view(ci, "N_SETS")[:] = ctrl.n_sets_per_input
    lay.view(ci, "HAS_RANGE")[:] = (ctrl.q_range is not None, ctrl.qd_range is not None)
    return True


def controller_supported(ctrl: Any) -> bool:
    """True when ``ctrl`` has a compiled kernel (see the module docstring)."""
    return ControllerPack(ctrl).kind != CTRL_NONE


class AvoidancePack:
    """Kernel id and packed parameters of one avoidance method (``kind < 0``: numpy)."""

    def __init__(self, av: Any) -> None:
        from puma_gym.avoidance import (
            NoAvoidance,
            RepulsiveForces,
            RepulsiveTorques,
            RepulsiveVelocity,
        )

        self.av = av
        self.kind = -1
        ap = np.zeros(20)
        self.ap = ap
        t = type(av)
        if t not in (NoAvoidance, RepulsiveForces, RepulsiveTorques, RepulsiveVelocity):
            return
        ob = av.obstacle
        ap[0:3] = ob.centre
        ap[3] = ob.radius
        if t is NoAvoidance:
            self.kind = _avoid.KIND_NONE
            return
        ap[4:6] = av.d0[2], av.d0[3]
        if t is RepulsiveForces:
            ap[7:9] = av.nu[2], av.nu[3]
            ap[9] = av.distance_floor
            self.kind = _avoid.KIND_FORCES
        elif t is RepulsiveVelocity:
            ap[6] = av.gate_width
            ap[7:9] = av.rho[2], av.rho[3]
            ap[9] = av.xi
            ap[10:12] = av.end_radius[2], av.end_radius[3]
            ap[12] = av.sphere_radius
            ap[13] = 1.0 if av.active_only_in_influence else 0.0
            ap[14] = 1.0 if av.energy_term else 0.0
            ap[15] = av.distance_floor
            ap[16] = av.max_speed
            self.kind = _avoid.KIND_VELOCITY
        else:
            ap[6] = av.gate_width
            ap[7:9] = av.gain[2], av.gain[3]
            ap[9] = av.min_angle
            ap[10:13] = av.link_axes[2]
            ap[13:16] = av.link_axes[3]
            ap[16] = 0.0 if av.reading == "consistent" else 1.0
            self.kind = _avoid.KIND_TORQUES


def avoidance_supported(av: Any) -> bool:
    """True when ``av`` has a compiled kernel."""
    return AvoidancePack(av).kind >= 0


def pack_controller(ctrl: Any) -> ControllerPack:
    return ControllerPack(ctrl)


def pack_avoidance(av: Any) -> AvoidancePack:
    return AvoidancePack(av)


_DUMMY_THETA = np.zeros((6, 5))


def controller_theta(ctrl: Any) -> Vec:
    """The adaptive parameters the kernel updates in place (a C-contiguous float64 (6, 5))."""
    th = getattr(ctrl, "theta", None)
    if th is None:
        return _DUMMY_THETA
    if not (th.flags.c_contiguous and th.dtype == np.float64 and th.flags.writeable):
        th = np.ascontiguousarray(th, dtype=np.float64).copy()
        ctrl.theta = th
    return th


class FastController:
    """A controller whose ``compute`` runs the compiled kernel; state shared with ``ctrl``.

    ``reset``, ``theta``, ``last_S`` are the wrapped controller's. Unsupported controllers
    (see :func:`controller_supported`) raise ValueError.
    """

    def __init__(self, ctrl: Any) -> None:
        self.ctrl = ctrl
        self.name = ctrl.name
        self._pack = ControllerPack(ctrl)
        if self._pack.kind == CTRL_NONE:
            raise ValueError(f"no compiled kernel for controller {type(ctrl).__name__}")
        self._tau = np.empty(6)
        self._s = np.empty(6)

    def reset(self) -> None:
        self.ctrl.reset()

    def compute(self, q: ArrayLike, qd: ArrayLike, ref: Any, dt: float) -> Vec:
        from puma_gym.control.smc import _check_dt
        from puma_gym.robot.kinematics import as_joint_vector

        c = self.ctrl
        if self._pack.kind == CTRL_CASIF:
            return self._casif(c, q, qd, ref, dt)
        if not c._ready:
            raise RuntimeError(f"{type(c).__name__}.compute called before reset()")
        if not self._pack.current():
            self._pack = ControllerPack(c)
        qv = as_joint_vector(q, "q")
        qdv = as_joint_vector(qd, "qd")
        p = self._pack
        tau = np.empty(6)
        if p.kind == CTRL_SMC:
            dtv = _check_dt(dt)
            st = _ctrl.smc_compute(
                qv, qdv, _f(ref.q_d), _f(ref.qd_d), _f(ref.qdd_d), dtv, p.cp, p.ci, p.mp,
                controller_theta(c), tau, self._s,
            )
            if st != 0:
                return np.asarray(c.compute(qv, qdv, ref, dt))
            c.last_S = self._s.copy()
        else:
            st = _ctrl.ct_compute(
                qv, qdv, _f(ref.X_d), _f(ref.Xd_dot), _f(ref.Xdd_d), _f(ref.qd_d),
                p.tool_length, p.cp, p.ci, p.mp, tau,
            )
            if st != 0:
                return np.asarray(c.compute(qv, qdv, ref, dt))
        return tau


    def _casif(self, c: Any, q: ArrayLike, qd: ArrayLike, ref: Any, dt: float) -> Vec:
        from puma_gym.fast._casif import casif_compute
        from puma_gym.robot.kinematics import as_joint_vector

        tau = np.empty(6)
        s = np.empty(6)
        casif_compute(
            as_joint_vector(q, "q"), as_joint_vector(qd, "qd"), _f(ref.q_d), _f(ref.qd_d),
            float(dt), self._pack.ci, c.kernel_state, tau, s,
        )
        c.last_s = s
        return tau


def _f(x: Any) -> Vec:
    return np.ascontiguousarray(x, dtype=np.float64)


class FastAvoidance:
    """An avoidance method whose ``torque`` / ``velocity`` run the compiled kernel."""

    def __init__(self, av: Any) -> None:
        self.av = av
        self.name = av.name
        self.kind = av.kind
        self.obstacle = av.obstacle
        self._pack = AvoidancePack(av)
        if self._pack.kind < 0:
            raise ValueError(f"no compiled kernel for avoidance {type(av).__name__}")

    def torque(self, q: ArrayLike, qd: ArrayLike | None = None) -> Vec:
        from puma_gym.robot.kinematics import as_joint_vector

        qv = as_joint_vector(q, "q")
        tau = np.zeros(6)
        k = self._pack.kind
        if k == _avoid.KIND_FORCES:
            _avoid.forces_torque(qv, self._pack.ap, tau)
        elif k == _avoid.KIND_TORQUES:
            _avoid.torques_torque(qv, self._pack.ap, tau)
        return tau

    def velocity(self, q: ArrayLike, J_task: ArrayLike) -> Vec:
        from puma_gym.avoidance.base import as_task_jacobian
        from puma_gym.robot.kinematics import as_joint_vector

        qv = as_joint_vector(q, "q")
        jac = np.ascontiguousarray(as_task_jacobian(J_task))
        qs = np.zeros(6)
        if self._pack.kind == _avoid.KIND_VELOCITY:
            st = _avoid.velocity(qv, jac, jac.shape[0], self._pack.ap, qs)
            if st != 0:
                return np.asarray(self.av.velocity(qv, jac))
        return qs


def fast_controller(ctrl: Any) -> FastController:
    return FastController(ctrl)


def fast_avoidance(av: Any) -> FastAvoidance:
    return FastAvoidance(av)
