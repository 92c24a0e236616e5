"""The thesis's control layer: joint reference, computed torque, the SMC and CASIF laws, the
fuzzy system, and the control stack that wires them to an avoidance method.

One module per family (:mod:`~puma_gym.control.reference`,
:mod:`~puma_gym.control.computed_torque`, :mod:`~puma_gym.control.smc`,
:mod:`~puma_gym.control.casif`, :mod:`~puma_gym.control.fuzzy`,
:mod:`~puma_gym.control.stack`), pure numpy: the readable reference. The compiled kernel of
the same laws is :mod:`puma_gym.fast`, the default backend of :class:`ControlStack`.

This package owns the controller registry (:data:`CONTROLLERS`, names -> classes, and
:data:`CONTROLLER_NAMES` in thesis order) and the factories :func:`make_controller` and
:func:`make_stack`. The avoidance names are :data:`puma_gym.avoidance.AVOIDANCE_METHODS`'s
(:data:`AVOIDANCE_NAMES`), the task names :data:`puma_gym.robot.kinematics.TASKS`.
"""

from __future__ import annotations

import difflib
import inspect
from pathlib import Path
from typing import Any

import numpy as np

from puma_gym.avoidance import AVOIDANCE_METHODS, make_avoidance
from puma_gym.control.base import Controller
from puma_gym.control.casif import CONTROLLERS as _CASIF
from puma_gym.control.computed_torque import CONTROLLERS as _CT
from puma_gym.control.reference import MODES as REFERENCE_MODES
from puma_gym.control.reference import JointReferenceGenerator
from puma_gym.control.smc import CONTROLLERS as _SMC
from puma_gym.control.stack import BACKENDS, ControlStack, validate_backend
from puma_gym.plant.base import validate_dt, validate_payload
from puma_gym.readings import Reading, coerce_reading, method2_gain_scale
from puma_gym.robot.dynamics import ClosedFormModel
from puma_gym.robot.ik import IKBranch
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH
from puma_gym.task.obstacle import Obstacle
from puma_gym.task.trajectory import (
    DelayedTrajectory,
    Trajectory,
    load_trajectory,
    thesis_trajectory,
)

__all__ = [
    "AVOIDANCE_NAMES",
    "BACKENDS",
    "CONTROLLERS",
    "CONTROLLER_NAMES",
    "REFERENCE_MODES",
    "ControlStack",
    "check_name",
    "make_controller",
    "make_stack",
    "as_trajectory",
]

CONTROLLERS: dict[str, type[Controller]] = {**_CT, **_SMC, **_CASIF}
"""Controller classes by name (each family module declares its own ``CONTROLLERS``)."""

CONTROLLER_NAMES: tuple[str, ...] = (
    "computed_torque",
    "smc_mdi1",
    "smc_mdi2",
    "smc_mdd1",
    "smc_mdd2",
    "casif1",
    "casif2",
)
"""Controller names, in thesis order."""
assert set(CONTROLLER_NAMES) == set(CONTROLLERS), "controller registries and names disagree"

AVOIDANCE_NAMES: tuple[str, ...] = tuple(AVOIDANCE_METHODS)
"""Avoidance method names, in thesis order (``none`` first)."""

_MODEL_BASED = {"computed_torque", "smc_mdi1", "smc_mdi2", "smc_mdd1", "smc_mdd2"}


def check_name(name: str, allowed: tuple[str, ...], what: str) -> str:
    if not isinstance(name, str) or name not in allowed:
        close = difflib.get_close_matches(str(name), allowed, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"unknown {what} {name!r}{hint}; allowed: {', '.join(allowed)}")
    return name


def make_controller(
    name: str,
    task: str = "thesis",
    tool_length: float = DEFAULT_TOOL_LENGTH,
    payload: float | None = None,
    reading: Reading | str | None = None,
    **params: Any,
) -> Controller:
    """Build controller ``name`` with its thesis gains, overridden by ``params``.

    ``reading`` (:mod:`puma_gym.readings`, default ``"consistent"``): its
    ``payload_jacobian`` is given to the nominal model of the model-based laws.

    ``payload`` (N) is the nominal payload known to model-based laws (None: the thesis
    test's value; else in [0, 1000] N). Model-free laws (CASIF) ignore the model, and so the
    payload, by design. Unknown parameters, and a payload outside [0, 1000] N, raise
    ValueError naming them.
    """
    check_name(name, CONTROLLER_NAMES, "controller")
    if payload is not None:
        payload = validate_payload(payload)  # N, in [0, 1000]; names payload
    cls = CONTROLLERS[name]
    kwargs = dict(params)
    if name == "computed_torque":
        kwargs.update(task=task, tool_length=tool_length, nominal_payload=payload)
    elif name in _MODEL_BASED:
        kwargs.update(tool_length=tool_length, nominal_payload=payload)
    rd = coerce_reading(reading)
    try:
        ctrl = cls(**kwargs)
    except TypeError as exc:  # an unknown keyword: say which and what is allowed
        allowed = sorted(
            p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "kwargs")
        )
        raise ValueError(f"{name}: {exc}; allowed parameters: {allowed}") from None
    if rd.payload_jacobian != "geometric":
        _rebuild_model(ctrl, getattr(getattr(ctrl, "model", None), "payload", 0.0), rd)
    return ctrl


def _rebuild_model(controller: Controller, payload: float, reading: Reading | None = None) -> None:
    """Give ``controller`` a new nominal ClosedFormModel with ``payload`` (N) (and the
    reading's payload Jacobian, else the model's own)."""
    model = getattr(controller, "model", None)
    if not isinstance(model, ClosedFormModel):
        return
    jac = model.payload_jacobian if reading is None else reading.payload_jacobian
    controller.model = ClosedFormModel(  # type: ignore[attr-defined]
        payload=payload,
        tool_length=model.tool_length,
        friction=model.friction,
        wrist_friction=model.wrist_friction,
        payload_jacobian=jac,
    )


def _set_nominal_payload(controller: Controller, payload: float) -> None:
    model = getattr(controller, "model", None)
    # the payload decoded from an observation carries rounding: rebuild only on a real change
    if isinstance(model, ClosedFormModel) and abs(model.payload - payload) > 1e-6:
        _rebuild_model(controller, payload)


class _Stack(ControlStack):
    """A ControlStack that can be re-targeted to an episode's obstacle and payload."""

    def __init__(
        self,
        *args: Any,
        avoidance_name: str,
        avoidance_params: dict[str, Any],
        reading: Reading | None = None,
        **kw: Any,
    ):
        self.reading = coerce_reading(reading)
        super().__init__(*args, **kw)
        self._avoidance_name = avoidance_name
        self._avoidance_params = avoidance_params
        self._obstacle: Obstacle | None = None

    @ControlStack.backend.setter  # type: ignore[attr-defined]
    def backend(self, value: str) -> None:
        # the compiled kernel implements the readings of Reading.has_kernel only
        if value == "compiled" and not getattr(self, "reading", coerce_reading(None)).has_kernel:
            raise ValueError(
                f"backend='compiled' has no kernel for reading {self.reading.name!r} "
                f"({self.reading.differences()}); use backend='numpy'"
            )
        ControlStack.backend.fset(self, value)  # type: ignore[attr-defined]

    def set_scenario(self, obstacle: Obstacle, payload: float) -> None:
        """Use this episode's obstacle (known, as in the thesis) and nominal payload."""
        if self._obstacle is None or (
            not np.array_equal(obstacle.centre, self._obstacle.centre)
            or obstacle.radius != self._obstacle.radius
        ):
            self.avoidance = make_avoidance(
                self._avoidance_name, obstacle, self.tool_length, **self._avoidance_params
            )
            self._obstacle = obstacle
        self.set_nominal_payload(payload)

    def set_nominal_payload(self, payload: float) -> None:
        """Use this nominal payload (N) in the controller's model (rebuilt only if it
        changed by more than 1e-6 N: the payload decoded from an observation is rounded)."""
        _set_nominal_payload(self.controller, payload)


def make_stack(
    controller: str,
    avoidance: str = "none",
    *,
    task: str = "thesis",
    tool_length: float = DEFAULT_TOOL_LENGTH,
    trajectory: Trajectory | str | Path | None = None,
    payload: float | None = None,
    obstacle: Obstacle | None = None,
    reference_mode: str = "thesis",
    ik_branch: Any = None,
    avoidance_params: dict[str, Any] | None = None,
    reference_params: dict[str, Any] | None = None,
    avoidance_projection: str = "none",
    backend: str | None = None,
    reading: Reading | str | None = None,
    control_dt: float | None = None,
    **controller_params: Any,
) -> _Stack:
    """Reference generator + controller + avoidance for one scenario (see ControlStack).

    ``backend``: ``"compiled"`` (the numba kernel of :mod:`puma_gym.fast.stack`) or
    ``"numpy"`` (the readable reference); the same torques to rounding (``tests/fast``).
    None (default): ``"compiled"``, except for a ``reading`` that has no kernel, which runs
    on ``"numpy"``; asking for ``"compiled"`` with such a reading is a ValueError.

    ``reading`` (:mod:`puma_gym.readings`, default ``"consistent"``): the thesis reading's
    switches that concern the control stack (nominal payload Jacobian, method-2 gain,
    reference Jacobian, reference timing).

    ``control_dt`` (s, in (0, 0.1], checked whenever given): the period at which the stack
    will be stepped; used only by ``reading.reference_timing="one_period_late"`` (the
    reference generator then sees the trajectory ``control_dt`` late), a ValueError if that
    reading is given without it.
    """
    rd = coerce_reading(reading).check_runtime("make_stack")
    if backend is None:
        backend = "compiled" if rd.has_kernel else "numpy"
    validate_backend(backend)
    check_name(avoidance, AVOIDANCE_NAMES, "avoidance method")
    if not isinstance(reference_mode, str) or reference_mode not in REFERENCE_MODES:
        raise ValueError(
            f"reference_mode must be one of {list(REFERENCE_MODES)}, got {reference_mode!r}"
        )
    if ik_branch is not None:
        try:
            ik_branch = IKBranch.coerce(ik_branch)
        except ValueError as exc:
            raise ValueError(f"ik_branch: {exc}") from None
    traj = as_trajectory(trajectory)
    period = None if control_dt is None else validate_dt(control_dt, "control_dt")
    if rd.reference_timing == "one_period_late":
        if period is None:
            raise ValueError(
                "make_stack: reading.reference_timing='one_period_late' needs control_dt, "
                "the period (s) at which the stack is stepped"
            )
        if not isinstance(traj, Trajectory):
            raise ValueError(
                "make_stack: reading.reference_timing='one_period_late' delays a "
                f"puma_gym Trajectory, got a {type(traj).__name__} as trajectory"
            )
        traj = DelayedTrajectory(traj, period)
    ctrl = make_controller(
        controller,
        task=task,
        tool_length=tool_length,
        payload=payload,
        reading=rd,
        **controller_params,
    )
    obstacle = obstacle if obstacle is not None else Obstacle()
    av_params = dict(avoidance_params or {})
    if rd.method2_gain != "method1_scale" and avoidance == "repulsive_torques":
        if "gain" in av_params:
            raise ValueError(
                f"avoidance_params['gain'] conflicts with reading.method2_gain={rd.method2_gain!r}"
            )
        av_params["gain"] = method2_gain_scale(rd)
    av = make_avoidance(avoidance, obstacle, tool_length, **av_params)
    ref_reading: dict[str, Any] = (
        {"velocity_jacobian": rd.reference_jacobian}
        if rd.reference_jacobian != "euler_task"
        else {}
    )
    ref = JointReferenceGenerator(
        traj,
        task=task,
        tool_length=tool_length,
        mode=reference_mode,  # type: ignore[arg-type]  # checked above (REFERENCE_MODES)
        branch=ik_branch,
        **dict(reference_params or {}),
        **ref_reading,
    )
    stack = _Stack(
        ctrl,
        av,
        ref,
        task,
        tool_length,
        avoidance_projection=avoidance_projection,
        backend=backend,
        avoidance_name=avoidance,
        avoidance_params=av_params,
        reading=rd,
    )
    stack._obstacle = obstacle
    return stack


def as_trajectory(trajectory: Trajectory | str | Path | None) -> Trajectory:
    """``trajectory`` as a Trajectory: None is the thesis's, a path is loaded (and checked)."""
    if trajectory is None:
        return thesis_trajectory()
    if isinstance(trajectory, (str, Path)):
        return load_trajectory(trajectory)
    return trajectory


