"""The plant interface shared by the MuJoCo and the closed-form (analytic) backends.

A plant is the simulated arm: joint state (q, qd), a clock, a torque input, the thesis
friction and a payload (a vertical force of ``payload`` newtons at the tool point, along
-z0). It knows nothing of tasks, controllers or rewards.

Every backend implements :class:`Plant`. Contract:

* ``reset(q, qd)`` sets the state and the clock to zero and clears ``diverged``.
* ``step(tau)`` applies joint torques ``tau`` (N m, shape (6,), finite; the caller
  saturates) for one step of ``dt`` seconds, then advances the clock. If the new state is
  not finite, the plant sets ``diverged = True``, keeps the last finite state, and raises
  :class:`PlantDiverged`. Stepping a diverged plant raises :class:`PlantDiverged` again
  until ``reset``.
* ``q``, ``qd`` return copies (rad, rad/s), ``t`` the time (s).
* The same inputs give bitwise-identical trajectories (no randomness inside a plant).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, is_real_number, validate_tool_length

__all__ = ["Plant", "PlantDiverged", "validate_dt", "validate_payload"]


class PlantDiverged(RuntimeError):
    """The simulated state became non-finite (NaN/inf) or exploded."""


def validate_dt(dt: float, name: str = "dt") -> float:
    """Return ``dt`` (s) if it is a finite step in (0, 0.1] s, else raise ValueError naming
    ``name`` (a bool or a string is not a time step)."""
    msg = f"{name} must be a time step in seconds in (0, 0.1], got {dt!r}"
    if not is_real_number(dt):
        raise ValueError(msg)
    value = float(dt)
    if not np.isfinite(value) or value <= 0.0 or value > 0.1:
        raise ValueError(msg)
    return value


def validate_payload(payload: float, name: str = "payload") -> float:
    """Return the payload weight (N) if it is a finite number in [0, 1000] N, else raise
    ValueError naming ``name`` (a bool or a string such as ``"300"`` is not a weight)."""
    msg = f"{name} must be a weight in newtons in [0, 1000], got {payload!r}"
    if not is_real_number(payload):
        raise ValueError(msg)
    value = float(payload)
    if not np.isfinite(value) or value < 0.0 or value > 1000.0:
        raise ValueError(msg)
    return value


class Plant(ABC):
    """Abstract simulated PUMA 560 (see module docstring for the contract)."""

    #: Backend name, as accepted by :func:`puma_gym.plant.make_plant`.
    backend: str = ""

    #: Joint states whose magnitude exceeds this (rad or rad/s) count as divergence.
    DIVERGENCE_BOUND: float = 1.0e4

    def __init__(
        self,
        dt: float = 1.0e-3,
        payload: float = 0.0,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        friction: bool = True,
    ) -> None:
        self.dt = validate_dt(dt)
        self.payload = validate_payload(payload)
        self.tool_length = validate_tool_length(tool_length)
        self.friction = bool(friction)
        self.diverged = False

    @abstractmethod
    def reset(self, q: ArrayLike, qd: ArrayLike | None = None) -> None:
        """Set the joint state (rad, rad/s; qd defaults to zero) and the clock to 0."""

    @abstractmethod
    def step(self, tau: ArrayLike) -> None:
        """Advance one step of ``dt`` under joint torques ``tau`` (N m, shape (6,))."""

    @property
    @abstractmethod
    def q(self) -> NDArray[np.float64]:
        """Joint angles (rad), a copy."""

    @property
    @abstractmethod
    def qd(self) -> NDArray[np.float64]:
        """Joint velocities (rad/s), a copy."""

    @property
    @abstractmethod
    def t(self) -> float:
        """Simulated time since reset (s)."""

    def set_mismatch(self, mass_scale: float = 1.0, friction_scale: float = 1.0) -> None:
        """Scale the plant's link masses and inertias (motor inertias included) and its
        friction by these factors relative to the nominal model, to simulate a plant that
        differs from the controller's model. ``1.0, 1.0`` restores the nominal plant."""
        raise NotImplementedError(f"{type(self).__name__} does not support parameter mismatch")

    @staticmethod
    def _check_scale(value: float, name: str) -> float:
        try:
            x = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a factor in [0.1, 10], got {value!r}") from None
        if not np.isfinite(x) or x < 0.1 or x > 10.0:
            raise ValueError(f"{name} must be a factor in [0.1, 10], got {value!r}")
        return x

    # shared helpers -----------------------------------------------------------------
    @staticmethod
    def _check_torque(tau: ArrayLike) -> NDArray[np.float64]:
        return as_joint_vector(tau, "tau")

    def _check_state(self, q: ArrayLike, qd: ArrayLike | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        qv = as_joint_vector(q, "q")
        qdv = np.zeros(6) if qd is None else as_joint_vector(qd, "qd")
        return qv, qdv

    def _state_is_bad(self, q: NDArray[np.float64], qd: NDArray[np.float64]) -> bool:
        return not (
            np.all(np.isfinite(q))
            and np.all(np.isfinite(qd))
            and np.max(np.abs(q)) < self.DIVERGENCE_BOUND
            and np.max(np.abs(qd)) < self.DIVERGENCE_BOUND
        )
