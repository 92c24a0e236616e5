"""Method 1: Khatib repulsive forces on links 2 and 3 (thesis 3.1-3.31, SPEC section 6).

For link i in (2, 3), with D_i the thesis distance from the obstacle centre Oob to the link
axis segment and N_i its closest point (:func:`puma_gym.task.obstacle.segment_distance`):

    F_i = nu_i (1/D_i - 1/D0_i) / D_i^2 * u_i     if D_i < D0_i, else 0     (3.10-3.11)
    u_i = (N_i - Oob) / D_i                         (unit, from the obstacle to the link)
    tau_s = sum_i J_N,i^T F_i                                              (3.14-3.15, 3.31)

J_N,i (3 x 6) is the Jacobian of N_i taken as a point rigidly attached to link i, i.e.
lambda held fixed (the thesis's case-by-case J_N for lambda < 0, 0..1, > 1 is exactly
this). Units: nu_i in N m^2 (so F is in N for D in m), D0 in m, tau in N m.
The force, and hence the torque, is continuous and exactly zero for D_i >= D0_i.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.avoidance.base import AvoidanceKind, AvoidanceMethod, _per_link, _positive
from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, INFLUENCE_DISTANCE, thesis_parameters
from puma_gym.task.obstacle import (
    AVOIDANCE_LINKS,
    ArmGeometry,
    Obstacle,
    Vec3,
    _arm_geometry,
    _cross3,
    _dot,
    _mul,
    _segment,
    _sub,
)

__all__ = ["THESIS_NU", "FORCE_DISTANCE_FLOOR", "RepulsiveForces", "repulsive_force"]

THESIS_NU: dict[int, float] = {
    int(k): float(v) for k, v in thesis_parameters()["repulsive_forces"]["nu"].items()
}
"""nu_i (N m^2) of (3.10): nu2 = 20, nu3 = 8 (THESIS)."""

FORCE_DISTANCE_FLOOR: float = 1e-3
"""Smallest D_i (m) used in the force law.

SPEC **decide**: the law diverges as D_i -> 0 (the obstacle centre on the link axis, a
collision 0.1 m deep). D_i is floored at 1 mm only so the torque stays finite (the plant
saturates it anyway); it never acts in a run that does not collide.
"""


def repulsive_force(distance: float, nu: float, d0: float) -> float:
    """Magnitude (N) of the Khatib force nu (1/D - 1/D0) / D^2 for D < D0, else 0 (3.10).

    ``distance`` D and ``d0`` in m, ``nu`` in N m^2.
    """
    if distance >= d0:
        return 0.0
    d = max(distance, FORCE_DISTANCE_FLOOR)
    return nu * (1.0 / d - 1.0 / d0) / (d * d)


class RepulsiveForces(AvoidanceMethod):
    """Method 1, repulsive forces (Khatib). ``kind == "torque"``.

    Parameters: ``nu`` (N m^2; scalar or ``{2: .., 3: ..}``, default thesis 20 and 8),
    ``d0`` (m; influence distance D0_i, default thesis 0.4 m for both links),
    ``distance_floor`` (m, default :data:`FORCE_DISTANCE_FLOOR`).
    """

    name: ClassVar[str] = "repulsive_forces"
    kind: ClassVar[AvoidanceKind] = "torque"

    def __init__(
        self,
        obstacle: Obstacle | None = None,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        *,
        nu: float | dict[int, float] | None = None,
        d0: float | dict[int, float] | None = None,
        distance_floor: float = FORCE_DISTANCE_FLOOR,
    ):
        super().__init__(obstacle, tool_length)
        self.nu = _per_link(THESIS_NU if nu is None else nu, "nu", allow_zero=True)
        self.d0 = _per_link(INFLUENCE_DISTANCE if d0 is None else d0, "d0")
        self.distance_floor = _positive(distance_floor, "distance_floor")
        self._nu = tuple(self.nu[i] for i in AVOIDANCE_LINKS)
        self._d0 = tuple(self.d0[i] for i in AVOIDANCE_LINKS)

    def params(self) -> dict[str, Any]:
        """nu (N m^2), d0 (m), distance_floor (m), obstacle, tool_length (m)."""
        return {
            "obstacle": self.obstacle,
            "tool_length": self.tool_length,
            "nu": dict(self.nu),
            "d0": dict(self.d0),
            "distance_floor": self.distance_floor,
        }

    def forces(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Repulsive forces F_i (N, (2, 3), rows links 2, 3) and their points N_i (m, (2, 3))."""
        geo = _arm_geometry(as_joint_vector(q, "q").tolist())
        forces, points = self._forces(geo)
        return np.array(forces), np.array(points)

    def _forces(self, geo: ArmGeometry) -> tuple[list[Vec3], list[Vec3]]:
        c = self.obstacle._c
        o = geo.origins
        forces: list[Vec3] = []
        points: list[Vec3] = []
        for k, i in enumerate(AVOIDANCE_LINKS):
            d, _, n = _segment(o[i - 1], o[i], c)
            points.append(n)
            d0 = self._d0[k]
            if d >= d0 or d == 0.0:
                forces.append((0.0, 0.0, 0.0))
                continue
            de = max(d, self.distance_floor)
            mag = self._nu[k] * (1.0 / de - 1.0 / d0) / (de * de)
            forces.append(_mul(mag / d, _sub(n, c)))  # along u_i = (N_i - Oob) / D_i
        return forces, points

    def torque(self, q: ArrayLike, qd: ArrayLike | None = None) -> NDArray[np.float64]:
        """tau_s = sum_i J_N,i^T F_i (N m, (6,)); exactly zero when D2 >= D02 and D3 >= D03."""
        geo = _arm_geometry(as_joint_vector(q, "q").tolist())
        forces, points = self._forces(geo)
        tau = [0.0] * 6
        o, z = geo.origins, geo.axes
        for i, f, n in zip(AVOIDANCE_LINKS, forces, points, strict=True):
            if f == (0.0, 0.0, 0.0):
                continue
            # Column j of J_N,i is z_j x (N_i - O_j), j = 1..i; (J^T F)_j = (z_j x r_j) . F.
            for j in range(i):
                tau[j] += _dot(_cross3(z[j], _sub(n, o[j])), f)
        return np.array(tau)
