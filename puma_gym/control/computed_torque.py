"""Task-space computed torque, the thesis's baseline (chapter 2, section 2.3, Fig. 2.3).

Law (thesis, unnumbered, after Fig. 2.3)::

    tau = A(q) J+ (w - Jdot qd) + H(q, qd)
    w   = Xdd_d + Kd (Xd_dot - X_dot) + Kp (X_d - X)

with X the task coordinates (:data:`puma_gym.robot.kinematics.TASKS`; "thesis" =
(x, y, z, alpha, beta)), J the analytic task Jacobian dX/dq (m x 6), ``X_dot = J qd``,
``J+ = J^T (J J^T)^-1`` (minimum-norm right inverse), A and H = C qd + G + G_load + F from
the nominal model (payload known: 310 N in the thesis's test). Angle errors are wrapped to
(-pi, pi]. On an exact model the closed loop is ``e_ddot + Kd e_dot + Kp e = 0`` per task
coordinate (Kp = 20000 1/s^2, Kd = 2 sqrt(Kp) = 283 1/s: critically damped, 141 rad/s).

Null space (**decide**): J+ only commands accelerations in the row space of J, so the
commanded null-space acceleration is zero and the free motion is open loop: on an exact
model the null-space velocity stays at its initial value (zero); on a mismatched plant
(MuJoCo) it drifts with the model error. For the "thesis" task the null space is joint 6,
which moves neither the tool point nor the approach vector, so the drift never shows in
the task errors, but joint 6 is then uncontrolled. ``null_space_damping`` (kn, 1/s) adds
``N kn (qd_d - qd)`` (N = I - J+ J) to the joint acceleration: a damping of the free
motion toward the reference's null-space velocity (zero, or the self-motion ``qs_dot``).
Default 0, as the thesis. Note that the law as printed reads only the task reference, so
self-motion (avoidance method 3, a learned residual) has no effect on it unless kn > 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.control.base import Controller, Reference, gain_vector
from puma_gym.control.smc import nominal_model
from puma_gym.robot.dynamics import DynamicsModel
from puma_gym.robot.kinematics import (
    as_joint_vector,
    check_task,
    task_dim,
    task_error,
    task_state,
)
from puma_gym.robot.params import (
    DEFAULT_TOOL_LENGTH,
    PAYLOAD_N,
    thesis_parameters,
    validate_tool_length,
)

__all__ = ["ComputedTorque", "CONTROLLERS"]

Vec = NDArray[np.float64]
GainLike = float | Sequence[float] | ArrayLike

_KP_THESIS = float(thesis_parameters()["computed_torque"]["Kp"])


class ComputedTorque(Controller):
    """Task-space computed-torque law (thesis 2.3), see the module docstring.

    Args:
        model: nominal dynamics model (``mass_matrix``, ``bias``); default a
            :class:`~puma_gym.robot.dynamics.ClosedFormModel` with ``nominal_payload``,
            ``tool_length`` and ``nominal_friction``.
        task: task name (``kinematics.TASKS``), default "thesis" (m = 5).
        tool_length: l6 (m) of the tool point (task kinematics and default model).
        Kp: task stiffness (1/s^2), > 0, scalar or m entries; thesis 20000.
        Kd: task damping (1/s), >= 0, scalar or m entries; default ``2 sqrt(Kp)``.
        null_space_damping: kn (1/s) >= 0 on the free motion; 0 = thesis (J+ only).
        nominal_payload: weight (N) known to the default model; None = 310 N (thesis test).
        nominal_friction: include the thesis friction in the default model.
    """

    name = "computed_torque"

    def __init__(
        self,
        model: DynamicsModel | None = None,
        task: str = "thesis",
        tool_length: float = DEFAULT_TOOL_LENGTH,
        Kp: GainLike = _KP_THESIS,
        Kd: GainLike | None = None,
        *,
        null_space_damping: float = 0.0,
        nominal_payload: float | None = None,
        nominal_friction: bool = True,
    ) -> None:
        self.task = check_task(task)
        self.m = task_dim(task)
        self.tool_length = validate_tool_length(tool_length)
        self.model = nominal_model(
            model, nominal_payload, PAYLOAD_N["computed_torque"], tool_length, nominal_friction
        )
        self.Kp = gain_vector(Kp, "Kp", size=self.m, allow_zero=False)
        self.Kd = (
            2.0 * np.sqrt(self.Kp) if Kd is None else gain_vector(Kd, "Kd", size=self.m)
        )
        kn = float(null_space_damping)
        if not (np.isfinite(kn) and kn >= 0.0):
            raise ValueError(f"null_space_damping must be a finite rate >= 0 in 1/s, got {kn!r}")
        self.null_space_damping = kn
        self._ready = False

    def reset(self) -> None:
        """Start a new episode (the law is stateless; reset arms :meth:`compute`)."""
        self._ready = True

    def compute(self, q: Vec, qd: Vec, ref: Reference, dt: float) -> Vec:
        """Joint torques (N m) for state (q rad, qd rad/s) and the task reference of ``ref``."""
        if not self._ready:
            raise RuntimeError("ComputedTorque.compute called before reset()")
        q = as_joint_vector(q, "q")
        qd = as_joint_vector(qd, "qd")
        st = task_state(q, qd, self.task, self.tool_length)
        e = task_error(ref.X_d, st.X, self.task)
        w = (
            np.asarray(ref.Xdd_d, dtype=np.float64)
            + self.Kd * (np.asarray(ref.Xd_dot, dtype=np.float64) - st.X_dot)
            + self.Kp * e
        )
        jac = st.J
        y = np.linalg.solve(jac @ jac.T, w - st.Jdot_qd)
        qdd = jac.T @ y
        if self.null_space_damping > 0.0:
            z = self.null_space_damping * (np.asarray(ref.qd_d, dtype=np.float64) - qd)
            qdd = qdd + z - jac.T @ np.linalg.solve(jac @ jac.T, jac @ z)
        both = getattr(self.model, "mass_matrix_and_bias", None)
        if callable(both):
            a, h = both(q, qd)
        else:
            a, h = self.model.mass_matrix(q), self.model.bias(q, qd)
        return np.asarray(a) @ qdd + np.asarray(h)


CONTROLLERS: dict[str, type[Controller]] = {"computed_torque": ComputedTorque}
"""Registry name -> class of this module's controllers."""
