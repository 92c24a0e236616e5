"""What every thesis controller is: a small typed object, pure numpy, no simulator.

A controller maps the measured joint state and a :class:`Reference` to joint torques
(N m). It owns its internal state (adaptive parameters, integrators), which
:meth:`Controller.reset` clears. It reads the nominal closed-form model
(:class:`puma_gym.robot.dynamics.ClosedFormModel`), never the plant.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.params import is_real_number

__all__ = [
    "Reference",
    "StackOutput",
    "Controller",
    "gain_vector",
    "SWITCHING_FUNCTIONS",
    "switch",
]


@dataclass
class Reference:
    """Everything a controller may read at time ``t`` (s).

    Task quantities have the task's dimension m (m, rad; see kinematics.TASKS); joint
    quantities have shape (6,) (rad, rad/s, rad/s^2) and come from
    :class:`puma_gym.control.reference.JointReferenceGenerator`.
    """

    t: float
    X_d: NDArray[np.float64]
    Xd_dot: NDArray[np.float64]
    Xdd_d: NDArray[np.float64]
    q_d: NDArray[np.float64]
    qd_d: NDArray[np.float64]
    qdd_d: NDArray[np.float64]


@dataclass
class StackOutput:
    """One control step's result: commanded torque and its parts (N m), the reference."""

    tau_cmd: NDArray[np.float64]
    tau_task: NDArray[np.float64]
    tau_avoid: NDArray[np.float64]
    qs_dot: NDArray[np.float64]
    reference: Reference


class Controller(ABC):
    """A joint-torque control law. Subclasses set ``name`` and implement ``compute``."""

    name: str = ""

    def reset(self) -> None:  # noqa: B027 - optional hook, stateless laws need nothing
        """Clear internal state (adaptive parameters, integrators) for a new episode."""

    @abstractmethod
    def compute(
        self, q: NDArray[np.float64], qd: NDArray[np.float64], ref: Reference, dt: float
    ) -> NDArray[np.float64]:
        """Joint torques (N m, shape (6,)) for state (q, qd) and reference ``ref``.

        ``dt`` is the control period (s), used by adaptive laws to integrate their
        parameters (explicit Euler, as a discrete implementation of the thesis's ODEs).
        """


def _all_real(value: Any) -> bool:
    """True if ``value`` is a real number or a (nested) list/tuple/array of real numbers
    (bools and strings are not numbers, though numpy would convert them)."""
    if isinstance(value, (list, tuple)):
        return all(_all_real(v) for v in value)
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    return is_real_number(value)


def gain_vector(
    value: float | Sequence[float] | ArrayLike,
    name: str,
    size: int = 6,
    allow_zero: bool = True,
) -> NDArray[np.float64]:
    """Validate a gain: a non-negative finite scalar (broadcast) or a vector of ``size``.

    Raises ValueError naming ``name`` for a wrong length, a negative, NaN or inf entry, or a
    value that is not made of numbers (a string, even ``"5"``, a bool, a dict, None).
    """
    if not _all_real(value):
        raise ValueError(
            f"{name} must be a number or a sequence of {size} numbers, got {value!r}"
        )
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.shape != (size,):
        raise ValueError(f"{name} must be a scalar or have {size} entries, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    if np.any(arr < 0) or (not allow_zero and np.any(arr == 0)):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} entries must be {bound}, got {arr.tolist()}")
    return arr


SWITCHING_FUNCTIONS = ("sign", "sat", "tanh")
"""Discrete implementations of sign(S): the ideal sign, a saturation with a boundary
layer of width ``phi``, and tanh(S / phi)."""


def switch(s: NDArray[np.float64], kind: str, phi: NDArray[np.float64]) -> NDArray[np.float64]:
    """The switching function applied to the sliding variable ``s`` (elementwise).

    ``phi`` (same unit as s, > 0) is the boundary-layer width for "sat" and "tanh".
    """
    if kind == "sign":
        return np.sign(s)
    if kind == "sat":
        return np.clip(s / phi, -1.0, 1.0)
    if kind == "tanh":
        return np.tanh(s / phi)
    raise ValueError(f"switching must be one of {SWITCHING_FUNCTIONS}, got {kind!r}")
