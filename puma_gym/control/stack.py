"""A control stack: joint reference generation + a thesis controller + an avoidance method.

This is the thesis's block diagram (Fig. 4.1/4.2, 5.1/5.2) in one object, shared by the
reference policies (``baselines.make``) and by the environment's self-motion action mode,
so that a baseline and a learned residual run exactly the same inner loop.

Wiring (thesis): avoidance methods 1-2 return a joint torque added to the controller's
output; method 3 returns a self-motion joint velocity ``qs_dot`` added to the joint
reference velocity. A learned residual adds its own null-space velocity the same way.

``avoidance_projection`` (not in the thesis; docs/REPRODUCTION.md, issue 4 repair): with
``"dynamic"`` the avoidance torque of methods 1-2 is first projected through the
dynamically consistent null-space projector of the task (Khatib 1987),
``N^T = I - J^T Jbar^T`` with ``Jbar = A^-1 J^T (J A^-1 J^T)^-1``, so that it causes no task
acceleration (``J A^-1 N^T tau = 0``) and cannot disturb the tool. The thesis's reading is
``"none"``: the torque is added as it is.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.avoidance.base import AvoidanceMethod

# StackOutput lives in base so that the compiled path (puma_gym.fast.stack) builds one
# without importing this module back (no import cycle)
from puma_gym.control.base import Controller, StackOutput
from puma_gym.control.reference import JointReferenceGenerator
from puma_gym.robot.ik import null_space_projector
from puma_gym.robot.kinematics import as_joint_vector, task_jacobian

__all__ = [
    "AVOIDANCE_PROJECTIONS",
    "BACKENDS",
    "ControlStack",
    "StackOutput",
    "dynamic_null_space_torque",
    "validate_backend",
]

AVOIDANCE_PROJECTIONS: tuple[str, ...] = ("none", "dynamic")
"""Allowed ``avoidance_projection`` values: the thesis's (``"none"``), the repair."""


def dynamic_null_space_torque(
    tau: NDArray[np.float64], jac: NDArray[np.float64], mass: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Project a joint torque (N m, (6,)) on the dynamically consistent task null space.

    ``N^T tau = tau - J^T Jbar^T tau`` with ``Jbar = A^-1 J^T (J A^-1 J^T)^-1`` (Khatib 1987):
    the unique torque ``tau - J^T f`` that produces no task acceleration, ``J A^-1 N^T tau =
    0``. ``jac`` is the (m, 6) task Jacobian, ``mass`` the (6, 6) inertia matrix A(q)
    (kg m^2). Near a task singularity ``J A^-1 J^T`` is solved in the least-squares sense.
    """
    ainv_jt = np.linalg.solve(mass, jac.T)  # (6, m)
    lam_inv = jac @ ainv_jt  # (m, m), the inverse task-space inertia
    try:
        f = np.linalg.solve(lam_inv, ainv_jt.T @ tau)
    except np.linalg.LinAlgError:
        f = np.linalg.lstsq(lam_inv, ainv_jt.T @ tau, rcond=None)[0]
    return tau - jac.T @ f


BACKENDS: tuple[str, ...] = ("compiled", "numpy")
"""Allowed ``backend`` values: the compiled kernel (:mod:`puma_gym.fast.stack`, numba, the
default) and the readable numpy reference (this module and the laws it calls)."""


def validate_backend(value: Any) -> str:
    """``value`` if it is one of :data:`BACKENDS`, else a ValueError naming ``backend``."""
    if not isinstance(value, str) or value not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {value!r}")
    return value


class DeferredOutput:
    """One control step's StackOutput, made when called (:meth:`ControlStack.step_deferred`):
    either the output itself, or the compiled kernel and its raw output vector at time ``t``
    (s). A plain object, so that a policy holding one pickles and deep-copies."""

    __slots__ = ("_out", "_kernel", "_raw", "_t")

    def __init__(
        self, out: StackOutput | None, kernel: Any = None, raw: Any = None, t: float = 0.0
    ) -> None:
        self._out, self._kernel, self._raw, self._t = out, kernel, raw, t

    def __getstate__(self) -> tuple[Any, ...]:
        return (self._out, self._kernel, self._raw, self._t)

    def __setstate__(self, state: tuple[Any, ...]) -> None:
        self._out, self._kernel, self._raw, self._t = state

    def __call__(self) -> StackOutput:
        if self._out is not None:
            return self._out
        return self._kernel.output_of(self._raw, self._t)


class ControlStack:
    """Reference generator + controller + avoidance, stepped at the control rate.

    ``backend="compiled"`` (the default) runs each step as one compiled call
    (:mod:`puma_gym.fast.stack`); ``backend="numpy"`` runs the readable numpy reference. The
    two give the same torques to rounding (``tests/fast/test_stack.py``, and whole rollouts in
    ``tests/envs/test_fast_measure.py``).
    """

    def __init__(
        self,
        controller: Controller,
        avoidance: AvoidanceMethod,
        reference: JointReferenceGenerator,
        task: str,
        tool_length: float,
        *,
        backend: str = "compiled",
        avoidance_projection: str = "none",
    ) -> None:
        self._kernel: Any = None
        self.avoidance_projection = avoidance_projection  # validated by the property
        self.controller = controller
        self.avoidance = avoidance
        self.reference = reference
        self.task = task
        self.tool_length = tool_length
        self._q_ref: NDArray[np.float64] | None = None
        self.backend = backend

    @property
    def backend(self) -> str:
        """``"compiled"``: :meth:`step` runs on the compiled path (:mod:`puma_gym.fast.stack`,
        numba); ``"numpy"``: on the readable numpy reference.

        The compiled path makes one kernel call per control step for reference + controller
        + avoidance, with the numpy path's torques to rounding (the tested ground truth,
        ``tests/fast``). Pieces without a kernel (a custom model or avoidance, the
        ``"dynamic"`` avoidance projection) run their numpy code around the kernel; a
        replaced controller, model, avoidance or reference object is picked up at the next
        step; parameters changed in place on those objects are not (set ``backend`` again
        to rebuild). Setting it also sets ``reference.fast``. Switching mid-episode hands
        the reference state over.
        """
        return "compiled" if self._kernel is not None else "numpy"

    @backend.setter
    def backend(self, value: str) -> None:
        value = validate_backend(value)
        if value == "compiled" and self._kernel is None:
            from puma_gym.fast.stack import StackKernel

            self._kernel = StackKernel(self)
            self._kernel.started = self._q_ref is not None  # mid-episode: q_ref is the last q_d
        elif value == "numpy" and self._kernel is not None:
            if self._kernel.started:
                self._q_ref = self.reference.q_d
            self._kernel = None
            self.reference.fast = False

    @property
    def fast(self) -> bool:
        """``backend == "compiled"`` (setting True/False selects "compiled"/"numpy")."""
        return self._kernel is not None

    @fast.setter
    def fast(self, value: bool) -> None:
        self.backend = "compiled" if value else "numpy"

    def reset(self, q0: NDArray[np.float64] | None = None) -> None:
        """Start a new episode: the reference at the trajectory start (q0 picks the IK branch)."""
        self.controller.reset()
        self.reference.reset(q0)
        self._q_ref = None
        if self._kernel is not None:
            self._kernel.started = False

    @property
    def avoidance_projection(self) -> str:
        """How method 1-2 torques are added: ``"none"`` (thesis: as they are) or
        ``"dynamic"`` (through the dynamically consistent null-space projector, the issue-4
        repair). The projection has no kernel: on the compiled backend it runs in numpy on
        the kernel's avoidance torque."""
        return self._avoidance_projection

    @avoidance_projection.setter
    def avoidance_projection(self, value: str) -> None:
        if not isinstance(value, str) or value not in AVOIDANCE_PROJECTIONS:
            raise ValueError(
                f"avoidance_projection must be one of {AVOIDANCE_PROJECTIONS}, got {value!r}"
            )
        self._avoidance_projection = value

    def _projects(self) -> bool:
        return self._avoidance_projection == "dynamic" and self.avoidance.kind == "torque"

    def _project(self, q: NDArray[np.float64], tau_avoid: NDArray[np.float64]) -> Any:
        """The avoidance torque through the dynamically consistent null-space projector."""
        return dynamic_null_space_torque(
            tau_avoid,
            task_jacobian(q, self.task, self.tool_length),
            self._projection_model().mass_matrix(q),
        )

    def _projection_model(self) -> Any:
        """The nominal model whose A(q) weights the projection: the controller's, if it has
        one (computed torque, SMC), else the closed-form model without payload (CASIF)."""
        model = getattr(self.controller, "model", None)
        if model is None or not hasattr(model, "mass_matrix"):
            from puma_gym.robot.dynamics import ClosedFormModel

            model = self.__dict__.get("_fallback_model")
            if model is None:
                model = self._fallback_model = ClosedFormModel(tool_length=self.tool_length)
        return model

    def move_obstacle(self, centre: NDArray[np.float64]) -> None:
        """Move the avoidance's obstacle to ``centre`` (m, base frame; a moving obstacle's
        position now), in place: the avoidance object and the compiled kernel's packed
        copy of the centre (no rebuild), so the next control step, on either backend,
        computes its avoidance from this centre."""
        self.avoidance.move_obstacle(centre)
        if "_obstacle" in self.__dict__:  # the env stack's record of its episode obstacle
            self.__dict__["_obstacle"] = self.avoidance.obstacle
        if self._kernel is not None:
            self._kernel.set_obstacle_centre(self.avoidance.obstacle.centre)

    def null_space_velocity(
        self, q: NDArray[np.float64], z: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Project a joint velocity ``z`` (rad/s) on the task null space at ``q``."""
        if self._kernel is not None:
            out = self._kernel.null_space_velocity(q, z)
            if out is not None:
                return out
        jac = task_jacobian(q, self.task, self.tool_length)
        return null_space_projector(jac) @ z

    def torque(
        self,
        t: float,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        dt: float,
        extra_self_motion: NDArray[np.float64] | None = None,
        extra_self_motion_rate: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        """``step(...).tau_cmd`` (N m): the same control step, returning only the commanded
        torque. On the compiled path it skips building the StackOutput and Reference objects
        (the hot path of an env's inner loop, which reads nothing else)."""
        kernel = self._kernel
        if kernel is not None and kernel.current() and not self._projects():
            if extra_self_motion_rate is not None:
                self._check_rate_mode()
            tau = kernel.step(
                t, q, qd, dt, extra_self_motion, lean=True, extra_rate=extra_self_motion_rate
            )
            if tau is not None:
                return tau
        return self.step(t, q, qd, dt, extra_self_motion, extra_self_motion_rate).tau_cmd

    def _check_rate_mode(self) -> None:
        if self.reference.mode != "clik":
            raise ValueError(
                "extra_self_motion_rate needs a reference with mode='clik' (this stack's "
                f"reference has mode={self.reference.mode!r}: the thesis mode adds the "
                "self-motion to qd_d without its derivative)"
            )

    def step(
        self,
        t: float,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        dt: float,
        extra_self_motion: NDArray[np.float64] | None = None,
        extra_self_motion_rate: NDArray[np.float64] | None = None,
    ) -> StackOutput:
        """One control step at time ``t`` (s) for the measured state (q, qd).

        ``extra_self_motion`` (rad/s, shape (6,), already in the null space) is added to the
        avoidance's self-motion velocity: the learned residual's channel.
        ``extra_self_motion_rate`` (rad/s^2, shape (6,), clik reference only): its time
        derivative when the caller knows it (a ramped input); the reference adds its
        null-space projection to qdd_d (``JointReferenceGenerator.step``'s ``qs_ddot``).
        """
        if extra_self_motion is not None:
            extra_self_motion = as_joint_vector(extra_self_motion, "extra_self_motion")
        if extra_self_motion_rate is not None:
            self._check_rate_mode()
            extra_self_motion_rate = as_joint_vector(
                extra_self_motion_rate, "extra_self_motion_rate"
            )
        out = self._step(t, q, qd, dt, extra_self_motion, extra_self_motion_rate)
        assert isinstance(out, StackOutput)  # (raw=False)
        return out

    def step_deferred(
        self, t: float, q: NDArray[np.float64], qd: NDArray[np.float64], dt: float
    ) -> tuple[NDArray[np.float64], DeferredOutput]:
        """:meth:`step` (no extra self-motion) for a caller that needs the commanded torque
        (N m) now and the rest of the output only sometimes: ``(tau_cmd, output)``, where
        ``output()`` returns the StackOutput :meth:`step` would have (the same arrays). On
        the compiled path the output's objects are built only when ``output`` is called
        (a policy's ``predict``, which returns only the torque)."""
        out = self._step(t, q, qd, dt, None, None, raw=not self._projects())
        if isinstance(out, StackOutput):
            return out.tau_cmd, DeferredOutput(out)
        kernel = self._kernel
        assert kernel is not None  # (only the kernel returns its raw vector)
        return kernel.tau_cmd_of(out), DeferredOutput(None, kernel, out, float(t))

    def _step(
        self,
        t: float,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        dt: float,
        extra_self_motion: NDArray[np.float64] | None,
        extra_self_motion_rate: NDArray[np.float64] | None,
        raw: bool = False,
    ) -> StackOutput | NDArray[np.float64]:
        """:meth:`step` on validated inputs; ``raw``: the kernel's output vector where the
        step ran entirely in the kernel (:meth:`StackKernel.output_of` makes its output)."""
        kernel = self._kernel
        if kernel is not None:
            if not kernel.current():
                from puma_gym.fast.stack import StackKernel

                started = kernel.started
                kernel = self._kernel = StackKernel(self)
                kernel.started = started
            out = kernel.step(
                t, q, qd, dt, extra_self_motion, extra_rate=extra_self_motion_rate,
                lean="raw" if raw else False,
            )  # fmt: skip
            if isinstance(out, np.ndarray):
                return out
            if out is not None:
                if self._projects():  # no kernel for the projection: numpy around it
                    tau_avoid = self._project(q, out.tau_avoid)
                    out = StackOutput(
                        out.tau_task + tau_avoid, out.tau_task, tau_avoid, out.qs_dot, out.reference
                    )
                return out
            if kernel.started:  # the numpy path takes over this step
                self._q_ref = self.reference.q_d
        q_ref = q if self._q_ref is None else self._q_ref
        qs = np.zeros(6)
        if self.avoidance.kind == "velocity":
            jac_of = getattr(self.reference, "jacobian", None)  # the reference's J (readings)
            qs = qs + self.avoidance.velocity(
                q_ref,
                jac_of(q_ref) if jac_of is not None
                else task_jacobian(q_ref, self.task, self.tool_length),
            )
        if extra_self_motion is not None:
            qs = qs + extra_self_motion
        ref = self.reference.step(
            t, dt, qs_dot=qs if np.any(qs) else None, qs_ddot=extra_self_motion_rate
        )
        self._q_ref = ref.q_d
        if kernel is not None:
            kernel.started = True
        tau_task = self.controller.compute(q, qd, ref, dt)
        tau_avoid = self.avoidance.torque(q, qd) if self.avoidance.kind == "torque" else np.zeros(6)
        if self._projects():
            tau_avoid = self._project(q, tau_avoid)
        return StackOutput(
            tau_cmd=tau_task + tau_avoid,
            tau_task=tau_task,
            tau_avoid=tau_avoid,
            qs_dot=qs,
            reference=ref,
        )
