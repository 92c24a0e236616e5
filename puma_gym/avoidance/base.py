"""Avoidance-method interface (docs/DESIGN.md, "Avoidance") and shared helpers.

An avoidance method maps the configuration to either an extra joint torque added to the
controller's output (methods 1 and 2, ``kind == "torque"``, Fig. 4.1 / 5.1 of the thesis)
or a self-motion joint velocity added to the joint reference velocity (method 3,
``kind == "velocity"``, Fig. 4.2 / 5.2). Both calls exist on every method; the one that
does not apply to a method's kind returns zeros, so the env can call both blindly.

Pure numpy. Joint vectors (6,) in thesis angles (rad), torques N m, velocities rad/s,
positions m in the base frame 0.
"""

from __future__ import annotations

import numbers
from abc import ABC, abstractmethod
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.ik import null_space_projector
from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, N_JOINTS, validate_tool_length
from puma_gym.task.obstacle import Obstacle

__all__ = [
    "AvoidanceKind",
    "AvoidanceMethod",
    "NoAvoidance",
    "INFLUENCE_GATE_WIDTH",
    "influence_gate",
    "as_task_jacobian",
    "null_space_projection",
]

AvoidanceKind = Literal["none", "torque", "velocity"]

INFLUENCE_GATE_WIDTH: float = 0.05
"""Width w (m) of the smooth switch-on of methods 2 and 3 inside the influence distance D0.

SPEC **decide**: the thesis says the repulsion acts only while the distance is critical,
but its laws for methods 2 (k / dphi) and 3 (rho / D) are not zero at the influence
distance. The methods are gated by the thesis segment distance D_i < D0_i (0.4 m, the
same influence zone as method 1) through a C1 smoothstep that rises from 0 at D_i = D0_i
to 1 at D_i = D0_i - w, so the commanded torque / velocity is continuous (no jump the
controller would turn into a spike). 0.05 m is an eighth of D0 (the gate is full for
D_i < 0.35 m). ``gate_width=0`` gives the plain step (SPEC literal).
"""


def influence_gate(distance: float, d0: float, width: float) -> float:
    """Smoothstep gate (dimensionless, in [0, 1]): 0 for D >= D0, 1 for D <= D0 - width.

    ``distance`` D and ``d0`` in metres; ``width`` = 0 is the step ``D < D0``. The gate is
    C1 in D and exactly 0 outside the influence zone.
    """
    if distance >= d0:
        return 0.0
    if width <= 0.0:
        return 1.0
    t = (d0 - distance) / width
    if t >= 1.0:
        return 1.0
    return t * t * (3.0 - 2.0 * t)


def as_task_jacobian(J: ArrayLike, name: str = "J_task") -> NDArray[np.float64]:
    """``J`` as a finite float (m, 6) matrix with 1 <= m <= 6, or ValueError naming it."""
    try:
        arr = np.asarray(J, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an (m, 6) matrix, got {J!r}") from None
    if arr.ndim != 2 or arr.shape[1] != N_JOINTS or not 1 <= arr.shape[0] <= N_JOINTS:
        raise ValueError(f"{name} must have shape (m, 6) with 1 <= m <= 6, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def null_space_projection(J: NDArray[np.float64], z: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(I - J+ J) z`` with ``J+ = J^T (J J^T)^-1`` (thesis 1.9-1.10).

    The project's :func:`puma_gym.robot.ik.null_space_projector` (exact, no damping).
    Raises ValueError if J J^T is singular (the task Jacobian is rank deficient).
    """
    try:
        return null_space_projector(J) @ z
    except ValueError:
        raise ValueError("J_task is rank deficient (J J^T singular)") from None


def _positive(value: Any, name: str, allow_zero: bool = False) -> float:
    """``value`` as a finite float > 0 (or >= 0), else ValueError naming ``name``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    if not np.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be finite and {bound}, got {value!r}")
    return v


def _per_link(value: Any, name: str, allow_zero: bool = False) -> dict[int, float]:
    """A per-link parameter as ``{2: v2, 3: v3}``: a scalar (both links) or a mapping."""
    if isinstance(value, dict):
        if set(value) != {2, 3}:
            raise ValueError(f"{name} must have keys 2 and 3 (links), got keys {sorted(value)}")
        return {k: _positive(value[k], f"{name}[{k}]", allow_zero) for k in (2, 3)}
    v = _positive(value, name, allow_zero)
    return {2: v, 3: v}


class AvoidanceMethod(ABC):
    """One obstacle-avoidance method (docs/DESIGN.md).

    Attributes: ``name`` (the :func:`puma_gym.avoidance.make_avoidance` name), ``kind``
    ("none", "torque" or "velocity"), ``obstacle`` (:class:`Obstacle`), ``tool_length`` (m).
    """

    name: ClassVar[str]
    kind: ClassVar[AvoidanceKind]

    def __init__(self, obstacle: Obstacle | None = None, tool_length: float = DEFAULT_TOOL_LENGTH):
        if obstacle is None:
            obstacle = Obstacle()
        if not isinstance(obstacle, Obstacle):
            raise ValueError(f"obstacle must be an Obstacle or None, got {type(obstacle).__name__}")
        self.obstacle: Obstacle = obstacle
        self.tool_length: float = validate_tool_length(tool_length)

    def move_obstacle(self, centre: ArrayLike) -> None:
        """Move the obstacle sphere to ``centre`` (m, base frame), radius kept: a moving
        obstacle's current position. Every method reads ``self.obstacle`` at each call, so
        the next ``torque`` / ``velocity`` uses it (nothing else depends on the centre)."""
        self.obstacle = Obstacle(centre, self.obstacle.radius)

    @abstractmethod
    def params(self) -> dict[str, Any]:
        """The method's parameters (for provenance): plain Python values."""

    def torque(self, q: ArrayLike, qd: ArrayLike | None = None) -> NDArray[np.float64]:
        """Avoidance joint torque tau_s (N m, (6,)), added to the controller torque.

        ``qd`` (rad/s) is accepted for the interface; the thesis methods use only ``q``.
        Zero for methods whose kind is not "torque".
        """
        as_joint_vector(q, "q")
        return np.zeros(N_JOINTS)

    def velocity(self, q: ArrayLike, J_task: ArrayLike) -> NDArray[np.float64]:
        """Self-motion joint velocity qs_dot (rad/s, (6,)), added to the joint reference.

        ``J_task`` is the (m, 6) task Jacobian at ``q``. Zero for methods whose kind is not
        "velocity".
        """
        as_joint_vector(q, "q")
        as_task_jacobian(J_task)
        return np.zeros(N_JOINTS)

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.params().items())
        return f"{type(self).__name__}({args})"


class NoAvoidance(AvoidanceMethod):
    """No avoidance: zero torque and zero self-motion (the thesis's "sans evitement")."""

    name: ClassVar[str] = "none"
    kind: ClassVar[AvoidanceKind] = "none"

    def params(self) -> dict[str, Any]:
        """No parameters besides the obstacle and tool length."""
        return {"obstacle": self.obstacle, "tool_length": self.tool_length}
