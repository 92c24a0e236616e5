"""The thesis controllers x avoidance methods as reference policies.

``baselines.make(name, avoidance="none", **params)`` returns a :class:`BaselinePolicy`
with ``reset(seed=None)`` and an SB3-compatible ``predict(observation, state=None,
episode_start=None, deterministic=True)`` that drives ``Puma560Avoid-v0`` in its
``"torque"`` action mode through the same ``env.step`` loop as a learned agent.

Controllers: ``computed_torque``, ``smc_mdi1``, ``smc_mdi2``, ``smc_mdd1``, ``smc_mdd2``,
``casif1``, ``casif2``. Avoidance: ``none``, ``repulsive_forces``, ``repulsive_torques``,
``repulsive_velocity``. The same :class:`~baselines.stack.ControlStack` serves as the env's
``base_controller`` in its ``"self_motion"`` action mode (:func:`make_stack`).
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.base import Controller
from baselines.casif import CONTROLLERS as _CASIF
from baselines.computed_torque import CONTROLLERS as _CT
from baselines.reference import MODES as REFERENCE_MODES
from baselines.reference import JointReferenceGenerator
from baselines.smc import CONTROLLERS as _SMC
from baselines.stack import ControlStack
from puma_gym.avoidance import AVOIDANCE_METHODS, make_avoidance
from puma_gym.plant.base import validate_dt, validate_payload
from puma_gym.readings import Reading, coerce_reading, method2_gain_scale
from puma_gym.robot.dynamics import ClosedFormModel
from puma_gym.robot.ik import IKBranch
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, TORQUE_LIMITS
from puma_gym.task.obstacle import Obstacle
from puma_gym.task.trajectory import Trajectory, load_trajectory, thesis_trajectory

__all__ = [
    "CONTROLLER_NAMES",
    "AVOIDANCE_NAMES",
    "BaselinePolicy",
    "make",
    "make_controller",
    "make_stack",
]

_REGISTRY: dict[str, type[Controller]] = {**_CT, **_SMC, **_CASIF}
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
assert set(CONTROLLER_NAMES) == set(_REGISTRY), "controller registries and names disagree"

AVOIDANCE_NAMES: tuple[str, ...] = tuple(AVOIDANCE_METHODS)
"""Avoidance method names, in thesis order (``none`` first)."""

_MODEL_BASED = {"computed_torque", "smc_mdi1", "smc_mdi2", "smc_mdd1", "smc_mdd2"}


def _check_name(name: str, allowed: tuple[str, ...], what: str) -> str:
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
    _check_name(name, CONTROLLER_NAMES, "controller")
    if payload is not None:
        payload = validate_payload(payload)  # N, in [0, 1000]; names payload
    cls = _REGISTRY[name]
    kwargs = dict(params)
    if name == "computed_torque":
        kwargs.update(task=task, tool_length=tool_length, nominal_payload=payload)
    elif name in _MODEL_BASED:
        kwargs.update(tool_length=tool_length, nominal_payload=payload)
    rd = coerce_reading(reading)
    try:
        ctrl = cls(**kwargs)
    except TypeError as exc:  # an unknown keyword: say which and what is allowed
        import inspect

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

    def _set_fast(self, value: bool) -> None:
        if value and not self.reading.is_consistent:
            raise ValueError(
                f"fast=True has no compiled path for reading {self.reading.name!r} "
                f"({self.reading.differences()}); use fast=False"
            )
        ControlStack.fast.fset(self, value)  # type: ignore[attr-defined]

    fast = property(ControlStack.fast.fget, _set_fast, doc=ControlStack.fast.__doc__)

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
    reading: Reading | str | None = None,
    **controller_params: Any,
) -> _Stack:
    """Reference generator + controller + avoidance for one scenario (see ControlStack).

    ``reading`` (:mod:`puma_gym.readings`, default ``"consistent"``): the thesis reading's
    switches that concern the control stack (nominal payload Jacobian, method-2 gain); a
    non-consistent reading runs on the numpy path only.
    """
    rd = coerce_reading(reading).check_runtime("make_stack")
    _check_name(avoidance, AVOIDANCE_NAMES, "avoidance method")
    if not isinstance(reference_mode, str) or reference_mode not in REFERENCE_MODES:
        raise ValueError(
            f"reference_mode must be one of {list(REFERENCE_MODES)}, got {reference_mode!r}"
        )
    if ik_branch is not None:
        try:
            ik_branch = IKBranch.coerce(ik_branch)
        except ValueError as exc:
            raise ValueError(f"ik_branch: {exc}") from None
    traj = _trajectory(trajectory)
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
    ref = JointReferenceGenerator(
        traj,
        task=task,
        tool_length=tool_length,
        mode=reference_mode,  # type: ignore[arg-type]  # checked above (REFERENCE_MODES)
        branch=ik_branch,
        **dict(reference_params or {}),
        **(
            {"velocity_jacobian": rd.reference_jacobian}
            if rd.reference_jacobian != "euler_task"
            else {}
        ),
    )
    stack = _Stack(
        ctrl,
        av,
        ref,
        task,
        tool_length,
        avoidance_projection=avoidance_projection,
        avoidance_name=avoidance,
        avoidance_params=av_params,
        reading=rd,
    )
    stack._obstacle = obstacle
    return stack


def _trajectory(trajectory: Trajectory | str | Path | None) -> Trajectory:
    if trajectory is None:
        return thesis_trajectory()
    if isinstance(trajectory, (str, Path)):
        return load_trajectory(trajectory)
    return trajectory


class BaselinePolicy:
    """A thesis controller + avoidance method as an SB3-style policy for the torque mode.

    It decodes the env's observation (joint state, time, obstacle centre, nominal payload:
    see ``Puma560AvoidEnv``'s observation table), runs its :class:`ControlStack` and returns
    the torque normalised by the torque limits (saturated to [-1, 1], as the env would).
    Construct it with the same task, tool length, trajectory and control period as the env.
    """

    def __init__(
        self,
        controller: str,
        avoidance: str = "none",
        *,
        task: str = "thesis",
        tool_length: float = DEFAULT_TOOL_LENGTH,
        trajectory: Trajectory | str | Path | None = None,
        control_dt: float = 1.0e-3,
        reference_mode: str = "thesis",
        ik_branch: Any = None,
        **params: Any,
    ) -> None:
        self.controller_name = controller
        self.avoidance_name = avoidance
        self.name = f"{controller}/{avoidance}"
        self.task = task
        self.control_dt = validate_dt(control_dt, "control_dt")  # s, in (0, 0.1]
        self.trajectory = _trajectory(trajectory)
        self.stack = make_stack(
            controller,
            avoidance,
            task=task,
            tool_length=tool_length,
            trajectory=self.trajectory,
            reference_mode=reference_mode,
            ik_branch=ik_branch,
            **params,
        )
        from puma_gym.envs.puma560_avoid import decode_observation

        self._decode = decode_observation
        self._ready = False
        self._started = False
        self.last_output: Any = None

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (the controllers are deterministic: ``seed`` is unused)."""
        self._ready = True
        self._started = False

    def predict(
        self,
        observation: NDArray[np.float64],
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[np.float64], Any]:
        """Normalised joint torques (6,) for one observation (SB3's predict signature).

        The action is float64 (the env accepts it) so that the torque the env applies is
        exactly the controller's, with no float32 rounding.
        """
        if not self._ready:
            raise RuntimeError(f"{self.name}: call reset() before predict()")
        obs = np.asarray(observation, dtype=np.float64)
        if obs.ndim == 2:
            if obs.shape[0] != 1:
                raise ValueError("BaselinePolicy drives one env; got a batch of observations")
            obs = obs[0]
        if not np.all(np.isfinite(obs)):
            bad = np.flatnonzero(~np.isfinite(obs)).tolist()
            raise ValueError(
                f"{self.name}: observation must be finite, got NaN/inf at indices {bad[:10]}"
                + (" ..." if len(bad) > 10 else "")
            )
        if episode_start is not None and bool(np.any(episode_start)):
            self._started = False
        d = self._decode(obs, self.task, self.trajectory.duration)
        if not self._started:
            self.stack.reset(d["q"])
            self._started = True
        current = self.stack._obstacle
        assert current is not None  # make_stack always sets the scenario's obstacle
        self.stack.set_scenario(Obstacle(d["obstacle_centre"], current.radius), d["payload"])
        out = self.stack.step(d["t"], d["q"], d["qd"], self.control_dt)
        self.last_output = out
        action = np.clip(out.tau_cmd / TORQUE_LIMITS, -1.0, 1.0)
        return action, state


def make(name: str, avoidance: str = "none", **params: Any) -> BaselinePolicy:
    """The reference policy ``name`` x ``avoidance`` (see the module docstring)."""
    _check_name(name, CONTROLLER_NAMES, "controller")
    _check_name(avoidance, AVOIDANCE_NAMES, "avoidance method")
    return BaselinePolicy(name, avoidance, **params)
