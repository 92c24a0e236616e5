"""Obstacle-avoidance methods of the thesis (chapter 3), pure numpy.

``make_avoidance(name, obstacle=None, tool_length=..., **params)`` builds one of:

=====================  ========  ==========================================================
name                   kind      what it returns
=====================  ========  ==========================================================
``"none"``             none      zeros
``"repulsive_forces"`` torque    method 1, Khatib forces on links 2-3 -> J_N^T F (3.10-3.31)
``"repulsive_torques"`` torque   method 2, ellipsoid angular-margin torques (3.32-3.88)
``"repulsive_velocity"`` velocity method 3, null-space self-motion xi (I - J+ J)(-grad h)
=====================  ========  ==========================================================

Every method has ``torque(q, qd) -> (6,)`` (N m, added to the controller torque) and
``velocity(q, J_task) -> (6,)`` (rad/s, added to the joint reference velocity); the one
that does not match its ``kind`` returns zeros. Parameters and their SPEC **decide**
values are documented in each module and in docs/notes/avoidance_decisions.md.
"""

from __future__ import annotations

import inspect
from typing import Any

from puma_gym.avoidance.base import AvoidanceMethod, NoAvoidance
from puma_gym.avoidance.repulsive_forces import RepulsiveForces
from puma_gym.avoidance.repulsive_torques import RepulsiveTorques
from puma_gym.avoidance.repulsive_velocity import RepulsiveVelocity
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH
from puma_gym.task.obstacle import Obstacle

__all__ = [
    "AVOIDANCE_METHODS",
    "AvoidanceMethod",
    "NoAvoidance",
    "RepulsiveForces",
    "RepulsiveTorques",
    "RepulsiveVelocity",
    "make_avoidance",
    "avoidance_parameters",
]

AVOIDANCE_METHODS: dict[str, type[AvoidanceMethod]] = {
    cls.name: cls for cls in (NoAvoidance, RepulsiveForces, RepulsiveTorques, RepulsiveVelocity)
}
"""Registered methods by name, in thesis order."""


def avoidance_parameters(name: str) -> tuple[str, ...]:
    """Keyword parameters ``make_avoidance(name, ...)`` accepts besides obstacle, tool_length."""
    cls = _lookup(name)
    sig = inspect.signature(cls.__init__)
    return tuple(
        p.name
        for p in sig.parameters.values()
        if p.kind is inspect.Parameter.KEYWORD_ONLY
    )


def _lookup(name: str) -> type[AvoidanceMethod]:
    if not isinstance(name, str) or name not in AVOIDANCE_METHODS:
        raise ValueError(
            f"unknown avoidance method {name!r}; allowed: {', '.join(AVOIDANCE_METHODS)}"
        )
    return AVOIDANCE_METHODS[name]


def make_avoidance(
    name: str,
    obstacle: Obstacle | None = None,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    **params: Any,
) -> AvoidanceMethod:
    """Build the avoidance method ``name`` for ``obstacle`` (default: the thesis obstacle).

    ``params`` are the method's keyword parameters (see each class). An unknown name or an
    unknown (e.g. misspelled) parameter raises ValueError naming it and listing the allowed
    ones; bad values raise ValueError naming the parameter.
    """
    cls = _lookup(name)
    allowed = avoidance_parameters(name)
    unknown = sorted(set(params) - set(allowed))
    if unknown:
        listing = ", ".join(allowed) if allowed else "(none)"
        raise ValueError(
            f"unknown parameter(s) {', '.join(map(repr, unknown))} for avoidance method "
            f"{name!r}; allowed: {listing}"
        )
    return cls(obstacle, tool_length, **params)
