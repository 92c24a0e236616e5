"""Method 3: repulsive velocity by self-motion (thesis 3.89-3.110, SPEC section 6).

The thesis's own method. A scalar criterion

    h(q) = 1/2 q^T q + sum_{i=2,3} rho_i / D_i(q)                      (3.89-3.91)

with D_i the cone-sphere criterion (m^2) of :func:`puma_gym.task.obstacle.cone_sphere_gradient`,
is minimised in the null space of the task Jacobian:

    z = -grad h,   qs_dot = xi (I - J+ J) z,   J+ = J^T (J J^T)^-1     (1.10, 3.92-3.93)

and qs_dot is added to the joint reference velocity (Fig. 4.2). J qs_dot = 0: the task is
not disturbed (to the precision of J+).

Influence (SPEC **decide**, ``active_only_in_influence=True``): the thesis observes that the
repulsive velocity "acts only while the distance is critical" (ch. 4, Fig. 4.7). Here the
obstacle term of link i is multiplied by the influence gate g_i of the thesis segment
distance (D_i < D0_i = 0.4 m, smooth over the last 5 cm, as method 2), and the energy term
1/2 q^T q by max_i g_i, so qs_dot is exactly zero when both links are outside the
influence zone (otherwise the energy term alone would drive a permanent self-motion toward
q = 0). With ``active_only_in_influence=False`` the criterion is the thesis's h everywhere.

Units: rho_i in m^2 (h dimensionless, rad^2), xi in 1/s (qs_dot in rad/s), D0 in m.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.avoidance.base import (
    INFLUENCE_GATE_WIDTH,
    AvoidanceKind,
    AvoidanceMethod,
    _per_link,
    _positive,
    as_task_jacobian,
    influence_gate,
    null_space_projection,
)
from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, INFLUENCE_DISTANCE, thesis_parameters
from puma_gym.task.obstacle import (
    CONE_DISTANCE_FLOOR,
    CONE_END_RADIUS,
    ArmGeometry,
    Obstacle,
    _arm_geometry,
    _cone_sphere,
    _link_segments,
)

__all__ = [
    "THESIS_RHO",
    "SELF_MOTION_GAIN",
    "MAX_SELF_MOTION_SPEED",
    "RepulsiveVelocity",
    "speed_calibration",
]

THESIS_RHO: dict[int, float] = {
    int(k): float(v) for k, v in thesis_parameters()["repulsive_velocity"]["rho"].items()
}
"""rho_i (m^2) of (3.91): rho2 = 0.3, rho3 = 0.2 (THESIS)."""

SELF_MOTION_GAIN: float = 0.1
"""xi (1/s) of qs_dot = xi (I - J+ J) z: 0.1 s^-1.

SPEC **decide** (not given by the thesis). Calibrated so that, at the middle of the
influence zone, the obstacle term alone gives a self-motion speed of about 0.3 rad/s:
over 300 random configurations (q ~ U[-pi, pi]^6, seed 1) whose nearer link has the
thesis distance in [0.28, 0.32] m, the median |(I - J+ J) sum_i rho_i grad D_i / D_i^2| is
3.1 rad/s per unit xi with the "position" task (1.2 with "vertical_free"; exactly 0 with the
thesis task, whose null space is joint 6 alone); see :func:`speed_calibration`. The
energy term -q then contributes a median 0.3 rad/s as well.
"""

MAX_SELF_MOTION_SPEED: float = 1.0
"""Bound (rad/s) on |qs_dot|, applied by scaling (the direction, hence J qs_dot = 0, is kept).

SPEC **decide**: the cone-sphere criterion is unclipped (the link *line*), so it can be
small or negative near the extensions of a link even when the segment distance is 0.3 m
(12 % of the calibration set has a negative D_i); its penalty rho / D_i then has a heavy tail
(90 % quantile of the speed above 100 rad/s at xi = 0.1). 1 rad/s bounds the self-motion
to the order of the arm's own joint speeds along the reconstructed thesis trajectory (peak
0.64 rad/s on joint 1).
"""


class RepulsiveVelocity(AvoidanceMethod):
    """Method 3, repulsive velocity in the null space. ``kind == "velocity"``.

    Parameters: ``rho`` (m^2; scalar or ``{2: .., 3: ..}``, default thesis 0.3, 0.2), ``xi``
    (1/s, default :data:`SELF_MOTION_GAIN`), ``end_radius`` (m, cone end radii r_i, default
    :data:`~puma_gym.task.obstacle.CONE_END_RADIUS`), ``sphere_radius`` (m, r_b, default the
    obstacle radius), ``d0`` (m, default 0.4), ``gate_width`` (m, default 0.05),
    ``active_only_in_influence`` (bool, default True), ``energy_term`` (bool, keep
    1/2 q^T q in h, default True), ``distance_floor`` (m^2, default
    :data:`~puma_gym.task.obstacle.CONE_DISTANCE_FLOOR`), ``max_speed`` (rad/s, bound on
    |qs_dot|, default :data:`MAX_SELF_MOTION_SPEED`; the direction is kept, so the bounded
    qs_dot stays in the null space), ``clip_to_segment`` (bool, default False = the thesis's
    unclipped cone line; True uses the link end points beyond the ends, see
    :func:`~puma_gym.task.obstacle.cone_sphere_distance`).
    """

    name: ClassVar[str] = "repulsive_velocity"
    kind: ClassVar[AvoidanceKind] = "velocity"

    def __init__(
        self,
        obstacle: Obstacle | None = None,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        *,
        rho: float | dict[int, float] | None = None,
        xi: float = SELF_MOTION_GAIN,
        end_radius: float | dict[int, float] | None = None,
        sphere_radius: float | None = None,
        d0: float | dict[int, float] | None = None,
        gate_width: float = INFLUENCE_GATE_WIDTH,
        active_only_in_influence: bool = True,
        energy_term: bool = True,
        distance_floor: float = CONE_DISTANCE_FLOOR,
        max_speed: float = MAX_SELF_MOTION_SPEED,
        clip_to_segment: bool = False,
    ):
        super().__init__(obstacle, tool_length)
        self.rho = _per_link(THESIS_RHO if rho is None else rho, "rho", allow_zero=True)
        self.xi = _positive(xi, "xi", allow_zero=True)
        self.end_radius = _per_link(
            CONE_END_RADIUS if end_radius is None else end_radius, "end_radius", allow_zero=True
        )
        self.sphere_radius = (
            self.obstacle.radius
            if sphere_radius is None
            else _positive(sphere_radius, "sphere_radius", allow_zero=True)
        )
        self.d0 = _per_link(INFLUENCE_DISTANCE if d0 is None else d0, "d0")
        self.gate_width = _positive(gate_width, "gate_width", allow_zero=True)
        for flag, value in (
            ("active_only_in_influence", active_only_in_influence),
            ("energy_term", energy_term),
            ("clip_to_segment", clip_to_segment),
        ):
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"{flag} must be True or False, got {value!r}")
        self.active_only_in_influence = bool(active_only_in_influence)
        self.energy_term = bool(energy_term)
        self.clip_to_segment = bool(clip_to_segment)
        self.distance_floor = _positive(distance_floor, "distance_floor")
        self.max_speed = _positive(max_speed, "max_speed")
        self._rho = (self.rho[2], self.rho[3])
        self._radii = (self.end_radius[2], self.end_radius[3])
        self._d0 = (self.d0[2], self.d0[3])

    def params(self) -> dict[str, Any]:
        """All parameters (plain values) for provenance."""
        return {
            "obstacle": self.obstacle,
            "tool_length": self.tool_length,
            "rho": dict(self.rho),
            "xi": self.xi,
            "end_radius": dict(self.end_radius),
            "sphere_radius": self.sphere_radius,
            "d0": dict(self.d0),
            "gate_width": self.gate_width,
            "active_only_in_influence": self.active_only_in_influence,
            "energy_term": self.energy_term,
            "distance_floor": self.distance_floor,
            "max_speed": self.max_speed,
            "clip_to_segment": self.clip_to_segment,
        }

    def _weights(self, geo: ArmGeometry) -> tuple[tuple[float, float], float]:
        """Per-link obstacle-term weights and the energy-term weight."""
        energy = 1.0 if self.energy_term else 0.0
        if not self.active_only_in_influence:
            return (1.0, 1.0), energy
        s2, s3 = _link_segments(geo, self.obstacle._c)
        g2 = influence_gate(s2[0], self._d0[0], self.gate_width)
        g3 = influence_gate(s3[0], self._d0[1], self.gate_width)
        return (g2, g3), energy * max(g2, g3)

    def _criterion_terms(
        self,
        qv: NDArray[np.float64],
        geo: ArmGeometry,
        weights: tuple[float, float],
        energy: float,
    ) -> tuple[float, NDArray[np.float64]]:
        dc, gc = _cone_sphere(
            geo, self.obstacle._c, self._radii, self.sphere_radius, clip=self.clip_to_segment
        )
        h = 0.5 * energy * float(qv @ qv)
        grad = [energy * x for x in qv.tolist()]
        for k in range(2):
            if weights[k] == 0.0:
                continue
            de = max(dc[k], self.distance_floor)
            h += weights[k] * self._rho[k] / de
            # d(rho/D)/dq = -rho grad D / D^2 (the floor keeps it finite, along grad D)
            scale = weights[k] * self._rho[k] / (de * de)
            for j in range(6):
                grad[j] -= scale * gc[k][j]
        return h, np.array(grad)

    def criterion(self, q: ArrayLike) -> float:
        """h(q) (dimensionless) as used by this method (gated if active_only_in_influence)."""
        qv = as_joint_vector(q, "q")
        geo = _arm_geometry(qv.tolist())
        w, e = self._weights(geo)
        return self._criterion_terms(qv, geo, w, e)[0]

    def gradient(self, q: ArrayLike) -> NDArray[np.float64]:
        """grad h (1/rad... per joint, (6,)) with the gates held fixed at q (analytic, 3.105)."""
        qv = as_joint_vector(q, "q")
        geo = _arm_geometry(qv.tolist())
        w, e = self._weights(geo)
        return self._criterion_terms(qv, geo, w, e)[1]

    def velocity(self, q: ArrayLike, J_task: ArrayLike) -> NDArray[np.float64]:
        """qs_dot = xi (I - J+ J)(-grad h) (rad/s, (6,)), bounded by ``max_speed``.

        Exactly zero when ``active_only_in_influence`` and D2 >= D02 and D3 >= D03.
        ``J_task``: the (m, 6) task Jacobian at ``q`` (full row rank).
        """
        qv = as_joint_vector(q, "q")
        jac = as_task_jacobian(J_task)
        geo = _arm_geometry(qv.tolist())
        w, e = self._weights(geo)
        if e == 0.0 and w == (0.0, 0.0):
            return np.zeros(6)
        _, grad = self._criterion_terms(qv, geo, w, e)
        qs = self.xi * null_space_projection(jac, -grad)
        speed = float(np.sqrt(qs @ qs))
        if speed > self.max_speed:
            qs *= self.max_speed / speed
        return qs


def speed_calibration(
    task: str = "position",
    band: tuple[float, float] = (0.28, 0.32),
    samples: int = 300,
    seed: int = 1,
    obstacle: Obstacle | None = None,
) -> dict[str, float]:
    """Self-motion speed per unit xi (rad/s) of the obstacle term at a given depth.

    Configurations q ~ U[-pi, pi]^6 (``seed``) are kept while the smaller thesis distance
    min(D2, D3) is within ``band`` (m), until ``samples`` are found; for each, the speed
    |(I - J+ J)(-grad sum_i rho_i / D_i)| with the ``task`` Jacobian (xi = 1, no energy
    term, no speed bound). Returns the median and quartiles. Used to set
    :data:`SELF_MOTION_GAIN`.
    """
    from puma_gym.robot.kinematics import task_jacobian

    m = RepulsiveVelocity(obstacle, xi=1.0, energy_term=False, max_speed=1e12)
    rng = np.random.default_rng(seed)
    speeds: list[float] = []
    while len(speeds) < samples:
        q = rng.uniform(-np.pi, np.pi, 6)
        s2, s3 = _link_segments(_arm_geometry(q.tolist()), m.obstacle._c)
        if not band[0] <= min(s2[0], s3[0]) <= band[1]:
            continue
        try:
            jac = task_jacobian(q, task)
        except ValueError:  # Euler singularity of the task angles
            continue
        speeds.append(float(np.linalg.norm(m.velocity(q, jac))))
    q25, med, q75 = np.quantile(speeds, [0.25, 0.5, 0.75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75), "n": len(speeds)}
