"""The thesis controllers x avoidance methods as reference policies.

``baselines.make(name, avoidance="none", **params)`` returns a :class:`BaselinePolicy`
with ``reset(seed=None)`` and an SB3-compatible ``predict(observation, state=None,
episode_start=None, deterministic=True)`` that drives ``Puma560Avoid-v0`` in its
``"torque"`` action mode through the same ``env.step`` loop as a learned agent.

Controllers: :data:`CONTROLLER_NAMES` (``computed_torque``, ``smc_mdi1``, ``smc_mdi2``,
``smc_mdd1``, ``smc_mdd2``, ``casif1``, ``casif2``); avoidance: :data:`AVOIDANCE_NAMES`
(``none``, ``repulsive_forces``, ``repulsive_torques``, ``repulsive_velocity``). Both lists
are the core registries' (:mod:`puma_gym.control`), re-exported here with the factories
:func:`make_controller` and :func:`make_stack`. The policy runs a
:class:`~puma_gym.control.stack.ControlStack` on its compiled backend by default
(``backend="numpy"`` selects the readable numpy reference); the same stack serves as the
env's ``base_controller`` in its ``"self_motion"`` action mode.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.control import (
    AVOIDANCE_NAMES,
    CONTROLLER_NAMES,
    as_trajectory,
    check_name,
    make_controller,
    make_stack,
)
from puma_gym.control.base import StackOutput
from puma_gym.control.stack import DeferredOutput
from puma_gym.envs.observation import StateDecoder
from puma_gym.plant.base import validate_dt
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, TORQUE_LIMITS
from puma_gym.task.obstacle import Obstacle
from puma_gym.task.trajectory import Trajectory

__all__ = [
    "CONTROLLER_NAMES",
    "AVOIDANCE_NAMES",
    "BaselinePolicy",
    "make",
    "make_controller",
    "make_stack",
]


class BaselinePolicy:
    """A thesis controller + avoidance method as an SB3-style policy for the torque mode.

    It decodes the env's observation (joint state, time, obstacle centre, nominal payload:
    see ``Puma560AvoidEnv``'s observation table), runs its :class:`ControlStack` and returns
    the torque normalised by the torque limits (saturated to [-1, 1], as the env would).
    Construct it with the same task, tool length, trajectory and control period as the env.
    ``params`` go to :func:`~puma_gym.control.make_stack` (controller gains,
    ``avoidance_params``, ``avoidance_projection``, ``backend="compiled"`` (default) or
    ``"numpy"``, ...).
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
        self.trajectory = as_trajectory(trajectory)
        self.stack = make_stack(
            controller,
            avoidance,
            task=task,
            tool_length=tool_length,
            trajectory=self.trajectory,
            reference_mode=reference_mode,
            ik_branch=ik_branch,
            control_dt=self.control_dt,
            **params,
        )
        # decode_observation's q, qd, t, centre and payload, with its layouts looked up once
        self._decode_state = StateDecoder(task)
        self._ready = False
        self._started = False
        self._last_output: DeferredOutput | None = None

    @property
    def last_output(self) -> StackOutput | None:
        """The control stack's full output of the last :meth:`predict` (torques and their
        parts, N m; the reference), None before the first; built when read."""
        return None if self._last_output is None else self._last_output()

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
        # a finite sum (Python floats: no overflow warning) proves every entry finite; a
        # non-finite one (inf, NaN, or huge finite entries) or another shape: the exact test
        if (obs.ndim != 1 or not math.isfinite(sum(obs.tolist()))) and not np.isfinite(obs).all():
            bad = np.flatnonzero(~np.isfinite(obs)).tolist()
            raise ValueError(
                f"{self.name}: observation must be finite, got NaN/inf at indices {bad[:10]}"
                + (" ..." if len(bad) > 10 else "")
            )
        if episode_start is not None and bool(np.any(episode_start)):
            self._started = False
        decode = self._decode_state
        if decode.task != self.task:
            decode = self._decode_state = StateDecoder(self.task)
        q, qd, t, centre, payload = decode(obs, self.trajectory.duration)
        if not self._started:
            self.stack.reset(q)
            self._started = True
        current = self.stack._obstacle
        assert current is not None  # make_stack always sets the scenario's obstacle
        if centre.tolist() == list(current._c):  # the same obstacle (its centre's floats):
            self.stack.set_nominal_payload(payload)  # no Obstacle to build (6 us)
        else:
            self.stack.set_scenario(Obstacle(centre, current.radius), payload)
        tau_cmd, self._last_output = self.stack.step_deferred(t, q, qd, self.control_dt)
        action = tau_cmd / TORQUE_LIMITS
        a0, a1, a2, a3, a4, a5 = action.tolist()
        if not (
            -1.0 <= a0 <= 1.0 and -1.0 <= a1 <= 1.0 and -1.0 <= a2 <= 1.0
            and -1.0 <= a3 <= 1.0 and -1.0 <= a4 <= 1.0 and -1.0 <= a5 <= 1.0
        ):  # fmt: skip
            # saturate (NaN fails the tests above and stays NaN): np.clip's result, at
            # half its Python cost; within [-1, 1] it would return the same bits
            np.maximum(action, -1.0, out=action)
            np.minimum(action, 1.0, out=action)
        return action, state


def make(name: str, avoidance: str = "none", **params: Any) -> BaselinePolicy:
    """The reference policy ``name`` x ``avoidance`` (see the module docstring)."""
    check_name(name, CONTROLLER_NAMES, "controller")
    check_name(avoidance, AVOIDANCE_NAMES, "avoidance method")
    return BaselinePolicy(name, avoidance, **params)
