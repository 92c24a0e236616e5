"""A control stack: joint reference generation + a thesis controller + an avoidance method.

This is the thesis's block diagram (Fig. 4.1/4.2, 5.1/5.2) in one object, shared by the
reference policies (``baselines.make``) and by the environment's self-motion action mode,
so that a baseline and a learned residual run exactly the same inner loop.

Wiring (thesis): avoidance methods 1-2 return a joint torque added to the controller's
output; method 3 returns a self-motion joint velocity ``qs_dot`` added to the joint
reference velocity. A learned residual adds its own null-space velocity the same way.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.base import Controller, Reference
from baselines.reference import JointReferenceGenerator
from puma_gym.avoidance.base import AvoidanceMethod
from puma_gym.robot.ik import null_space_projector
from puma_gym.robot.kinematics import task_jacobian

__all__ = ["ControlStack", "StackOutput"]


@dataclass
class StackOutput:
    """One control step's result: commanded torque and its parts (N m), the reference."""

    tau_cmd: NDArray[np.float64]
    tau_task: NDArray[np.float64]
    tau_avoid: NDArray[np.float64]
    qs_dot: NDArray[np.float64]
    reference: Reference


class ControlStack:
    """Reference generator + controller + avoidance, stepped at the control rate."""

    def __init__(
        self,
        controller: Controller,
        avoidance: AvoidanceMethod,
        reference: JointReferenceGenerator,
        task: str,
        tool_length: float,
        fast: bool = False,
    ) -> None:
        self.controller = controller
        self.avoidance = avoidance
        self.reference = reference
        self.task = task
        self.tool_length = tool_length
        self._q_ref: NDArray[np.float64] | None = None
        self._kernel: Any = None
        self.fast = fast

    @property
    def fast(self) -> bool:
        """Run :meth:`step` on the compiled path (:mod:`puma_gym.fast.stack`, numba).

        One compiled call per control step for reference + controller + avoidance, with
        the same torques to rounding as the numpy path (the tested ground truth,
        ``tests/fast``). Pieces without a kernel keep their numpy code; a replaced
        controller, model, avoidance or reference object is picked up at the next step;
        parameters changed in place on those objects are not (toggle ``fast`` to rebuild).
        Setting it also sets ``reference.fast``.
        """
        return self._kernel is not None

    @fast.setter
    def fast(self, value: bool) -> None:
        if value and self._kernel is None:
            from puma_gym.fast.stack import StackKernel

            self._kernel = StackKernel(self)
            self._kernel.started = self._q_ref is not None  # mid-episode: q_ref is the last q_d
        elif not value and self._kernel is not None:
            if self._kernel.started:
                self._q_ref = self.reference.q_d
            self._kernel = None
            self.reference.fast = False

    def reset(self, q0: NDArray[np.float64] | None = None) -> None:
        """Start a new episode: the reference at the trajectory start (q0 picks the IK branch)."""
        self.controller.reset()
        self.reference.reset(q0)
        self._q_ref = None
        if self._kernel is not None:
            self._kernel.started = False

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
    ) -> NDArray[np.float64]:
        """``step(...).tau_cmd`` (N m): the same control step, returning only the commanded
        torque. On the fast path it skips building the StackOutput and Reference objects
        (the hot path of an env's inner loop, which reads nothing else)."""
        kernel = self._kernel
        if kernel is not None and kernel.current():
            tau = kernel.step(t, q, qd, dt, extra_self_motion, lean=True)
            if tau is not None:
                return tau
        return self.step(t, q, qd, dt, extra_self_motion).tau_cmd

    def step(
        self,
        t: float,
        q: NDArray[np.float64],
        qd: NDArray[np.float64],
        dt: float,
        extra_self_motion: NDArray[np.float64] | None = None,
    ) -> StackOutput:
        """One control step at time ``t`` (s) for the measured state (q, qd).

        ``extra_self_motion`` (rad/s, shape (6,), already in the null space) is added to the
        avoidance's self-motion velocity: the learned residual's channel.
        """
        kernel = self._kernel
        if kernel is not None:
            if not kernel.current():
                from puma_gym.fast.stack import StackKernel

                started = kernel.started
                kernel = self._kernel = StackKernel(self)
                kernel.started = started
            out = kernel.step(t, q, qd, dt, extra_self_motion)
            if out is not None:
                return out
            if kernel.started:  # the numpy path takes over this step
                self._q_ref = self.reference.q_d
        q_ref = q if self._q_ref is None else self._q_ref
        qs = np.zeros(6)
        if self.avoidance.kind == "velocity":
            qs = qs + self.avoidance.velocity(
                q_ref, task_jacobian(q_ref, self.task, self.tool_length)
            )
        if extra_self_motion is not None:
            qs = qs + extra_self_motion
        ref = self.reference.step(t, dt, qs_dot=qs if np.any(qs) else None)
        self._q_ref = ref.q_d
        if kernel is not None:
            kernel.started = True
        tau_task = self.controller.compute(q, qd, ref, dt)
        tau_avoid = self.avoidance.torque(q, qd) if self.avoidance.kind == "torque" else np.zeros(6)
        return StackOutput(
            tau_cmd=tau_task + tau_avoid,
            tau_task=tau_task,
            tau_avoid=tau_avoid,
            qs_dot=qs,
            reference=ref,
        )
