"""The fixed spherical obstacle and every link-obstacle distance the benchmark uses.

Pure numpy (no simulator). Positions in metres in the base frame 0 of
:mod:`puma_gym.robot.kinematics` unless stated otherwise; angles in radians.

Thesis links (SPEC section 5, docs/DESIGN.md): "link 2" is the segment O2 -> O3 and
"link 3" the segment O3 -> O4, with ``joint_origins(q)[i] = O_i``. Link 1 and the wrist
are never close to the obstacle (SPEC section 4) and are not modelled here.

Four distance models, one per use:

* :func:`segment_distance`, :func:`link_distances`, :func:`link_closest_points`: the
  thesis distance D_i (3.1-3.8, 3.29-3.30) from the obstacle centre to the link *axis*
  segment, with its clipped closest-point parameter lambda and closest point N_i (used by
  method 1, and reported as D2(t), D3(t) as in the thesis's figures).
* :func:`capsule_clearance`: the physical clearance between each link's collision capsule
  and the obstacle sphere (segment distance minus both radii); the pure-numpy twin of
  MuJoCo's ``mj_geomDistance`` between the MJCF capsules and the sphere.
* :func:`cone_sphere_distance`, :func:`cone_sphere_gradient`: the cone-sphere criterion of
  method 3 (3.94-3.110), a squared-distance-like quantity (m^2) with its analytic gradient.
* :class:`Ellipsoid`, :func:`point_ellipsoid_closest`, :func:`link_ellipsoid`,
  :func:`ellipsoid_pair_critical_points`: the ellipsoid machinery of method 2 (3.33-3.84).

Findings about the thesis's printed equations are in docs/notes/avoidance_decisions.md.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import (
    DEFAULT_TOOL_LENGTH,
    LINK_CAPSULE_RADIUS,
    MDH_A_PREV,
    MDH_D,
    OBSTACLE_CENTRE,
    OBSTACLE_RADIUS,
    thesis_parameters,
    validate_tool_length,
)

__all__ = [
    "AVOIDANCE_LINKS",
    "LINK_SEGMENT_ORIGINS",
    "THESIS_LINK_ELLIPSOID_AXES",
    "OBSTACLE_ELLIPSOID_SEMI_AXIS",
    "CONE_END_RADIUS",
    "CONE_DISTANCE_FLOOR",
    "Obstacle",
    "SegmentDistance",
    "segment_distance",
    "link_closest_points",
    "link_distances",
    "capsule_clearance",
    "link_points",
    "segment_distances",
    "link_clearances",
    "cone_sphere_coefficient",
    "cone_sphere_distance",
    "cone_sphere_gradient",
    "Ellipsoid",
    "EllipsoidPoint",
    "EllipsoidPair",
    "ellipsoid_h0_matrix",
    "point_ellipsoid_closest",
    "link_ellipsoid",
    "ellipsoid_pair_critical_points",
    "thesis_ellipsoid_semi_axes",
    "MAX_OBSTACLE_SPEED",
    "OBSTACLE_PATH_KINDS",
    "MovingObstacle",
]

AVOIDANCE_LINKS: tuple[int, int] = (2, 3)
"""The links the thesis protects (SPEC section 5): link 2 (upper arm), link 3 (forearm)."""

LINK_SEGMENT_ORIGINS: dict[int, tuple[int, int]] = {2: (2, 3), 3: (3, 4)}
"""Link i's axis segment as indices into ``joint_origins(q)``: O2 -> O3 and O3 -> O4."""

_PRINTED = thesis_parameters()["repulsive_torques"]

THESIS_LINK_ELLIPSOID_AXES: dict[int, tuple[float, float, float]] = {
    2: tuple(float(v) for v in _PRINTED["Ae2"]),  # type: ignore[dict-item]
    3: tuple(float(v) for v in _PRINTED["Ae3"]),  # type: ignore[dict-item]
}
"""Diagonal of the link ellipsoid matrices A_e,i = diag(1/ra^2, 1/rb^2, 1/rc^2) (m^-2), as
printed in the thesis (section 3.2.2): Ae2 = diag(7.3199, 11.1110, 241.5450),
Ae3 = diag(23.4, 23.84, 1660.2).

SPEC **decide** (axes): in the ellipsoid's own frame (see :func:`link_ellipsoid`) x is the
link axis (the major axis ra, as the thesis states), y is perpendicular to the link *in
the link's plane of rotation* (the thesis's "coupe verticale" x-y: joints 2 and 3 are
always horizontal, so the plane of rotation is the vertical plane through the link) and z
is the joint axis (the "coupe transversale" y-z). Semi-axes 1/sqrt(a): link 2
(0.3696, 0.3000, 0.0643) m, link 3 (0.2067, 0.2048, 0.0245) m. Check against the links:
for link 2, sqrt(ra^2 - rb^2) = 0.2159 m = a2/2 exactly, so the link ends (0.4318 m apart)
are the foci of the x-y ellipse (3.70) and rb^2 = r ra gives r = 0.2435 m = d2 (3.71). For
link 3, sqrt(ra^2 - rb^2) = 0.0281 m: the foci are 0.056 m apart, not the 0.4336 m of
O3 -> O4, and ra = 0.2067 m is *shorter* than half the link (0.2168 m): the printed Ae3
does not envelope link 3 (it matches 3.70-3.73 with l = 0.056 m, r = 0.203 m). Both are
kept as printed (the benchmark reproduces the thesis); see docs/notes/avoidance_decisions.md.
"""

OBSTACLE_ELLIPSOID_SEMI_AXIS: float = float(_PRINTED["Ab_printed"][0])
"""Semi-axis (m) of the obstacle ellipsoid: the printed Ab = diag(0.1, 0.1, 0.1).

SPEC **decide**: the printed numbers are read as the *semi-axes* r_b of a sphere, i.e. the
obstacle matrix is A_b = I / r_b^2 = diag(100, 100, 100) m^-2. This is the reading
consistent with ``params.OBSTACLE_RADIUS`` = 0.1 m and with the thesis's own closed form
(3.82-3.84), where the obstacle is "the sphere of radius r_b" and the factor
lambda / (lambda - r_b^2) appears (that factor is what A_b = I / r_b^2 gives in 3.55).
Reading the print as A_b itself would make r_b = 3.16 m (larger than the robot); as
A_b^-1 = r_b^2 I, r_b = 0.316 m. :class:`Obstacle` builds its ellipsoid from its radius.
"""
assert abs(OBSTACLE_ELLIPSOID_SEMI_AXIS - OBSTACLE_RADIUS) < 1e-12

CONE_END_RADIUS: dict[int, float] = {2: LINK_CAPSULE_RADIUS[2], 3: LINK_CAPSULE_RADIUS[3]}
"""End radius r_i (m) of the cone enveloping link i in method 3 (3.94-3.95).

SPEC **decide**: not given by the thesis. The cone has its apex at O_i and radius r_i at
O_{i+1}; r_i is taken equal to the link's collision-capsule radius
(``params.LINK_CAPSULE_RADIUS``: 0.075 m for link 2, 0.05 m for link 3), so the cone and
the capsule agree at the far end of the link, where a rotation of joint i sweeps fastest.
Its effect on D_i is small: C0_i = 1/l_i^2 + r_i^2/l_i^4 changes by r_i^2/l_i^2 (2.9 % for
link 2, 1.3 % for link 3).
"""

CONE_DISTANCE_FLOOR: float = 1e-3
"""Floor (m^2) applied to the cone-sphere criterion D_i in the penalty rho_i / D_i.

SPEC **decide**: D_i = d^2 - r_d^2 - r_b^2 is not a distance. At contact of the sphere and
the cone (d = r_b + r_d) it is still 2 r_b r_d > 0 (0.0075 m^2 at mid-length of link 2), it
vanishes only after about 3-5 cm of penetration, then turns negative (and it does not clip
to the segment, so it is also small near the extension of the link line), where rho / D_i
would flip sign. Method 3 uses max(D_i, 1e-3 m^2), reached 2.6 cm (link-2 mid-length) to
4.6 cm (link-2 end) inside contact, so the repulsion stays finite and keeps its direction.
The criterion functions below return the raw D_i.
"""


# --------------------------------------------------------------------------------------
# Scalar 3-vector helpers and arm geometry (Python floats: the avoidance methods run at
# the control rate, and for 3-vectors float arithmetic is ~10x cheaper than numpy calls)
# --------------------------------------------------------------------------------------

Vec3 = tuple[float, float, float]

_A2 = float(MDH_A_PREV[2])  # a2 = 0.4318 m
_A3 = float(MDH_A_PREV[3])  # thesis a3 = -0.0203 m
_D2 = float(MDH_D[1])  # d2 = 0.2435 m
_D3 = float(MDH_D[2])  # thesis d3 = -0.0934 m
_D4 = float(MDH_D[3])  # d4 = 0.4331 m


def _sub(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a: Vec3, b: Vec3) -> Vec3:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _mul(s: float, a: Vec3) -> Vec3:
    return (s * a[0], s * a[1], s * a[2])


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross3(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a: Vec3) -> float:
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


class ArmGeometry(NamedTuple):
    """Origins O_1..O_4 (m) and joint axes z_1..z_3 (unit) in the base frame, as tuples.

    ``origins[k]`` is O_{k+1}, ``axes[k]`` is z_{k+1}. These are all that links 2 and 3
    depend on (closed forms 3.16-3.18; z_1 = (0, 0, 1), z_2 = z_3 = (-S1, C1, 0)); tested
    against :func:`puma_gym.robot.kinematics.frames`.
    """

    origins: tuple[Vec3, Vec3, Vec3, Vec3]
    axes: tuple[Vec3, Vec3, Vec3]


def _arm_geometry(q: Sequence[float]) -> ArmGeometry:
    """:class:`ArmGeometry` of thesis joint angles ``q`` (rad; only q1..q3 matter)."""
    c1, s1 = math.cos(q[0]), math.sin(q[0])
    c2, s2 = math.cos(q[1]), math.sin(q[1])
    c23, s23 = math.cos(q[1] + q[2]), math.sin(q[1] + q[2])
    off = _D2 + _D3
    o2 = (-s1 * _D2, c1 * _D2, 0.0)
    o3 = (c1 * c2 * _A2 - s1 * off, s1 * c2 * _A2 + c1 * off, -s2 * _A2)
    r4 = c23 * _A3 + s23 * _D4 + c2 * _A2
    o4 = (c1 * r4 - s1 * off, s1 * r4 + c1 * off, c23 * _D4 - s23 * _A3 - s2 * _A2)
    z2 = (-s1, c1, 0.0)
    return ArmGeometry(((0.0, 0.0, 0.0), o2, o3, o4), ((0.0, 0.0, 1.0), z2, z2))


def _geometry(q: ArrayLike, tool_length: float) -> ArmGeometry:
    """Validate ``q`` (and ``tool_length``) and return the arm geometry."""
    validate_tool_length(tool_length)
    return _arm_geometry(as_joint_vector(q).tolist())


def _as_vec3(x: NDArray[np.float64]) -> Vec3:
    return (float(x[0]), float(x[1]), float(x[2]))


# --------------------------------------------------------------------------------------
# Obstacle
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A fixed sphere: ``centre`` (m, base frame, shape (3,)) and ``radius`` (m, > 0).

    ``Obstacle()`` is the thesis obstacle: centre (-0.25, -0.50, -0.40) m
    (``params.OBSTACLE_CENTRE``), radius 0.1 m (``params.OBSTACLE_RADIUS``).
    """

    centre: NDArray[np.float64]
    radius: float
    _c: Vec3 = field(init=False, repr=False)  # centre as floats, for the scalar kernels

    def __init__(self, centre: ArrayLike = OBSTACLE_CENTRE, radius: float = OBSTACLE_RADIUS):
        msg = "centre must be 3 finite coordinates in metres (shape (3,))"
        try:
            c = np.array(centre, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{msg}, got {centre!r}") from None
        if c.shape != (3,) or not np.all(np.isfinite(c)):
            raise ValueError(f"{msg}, got {centre!r}")
        msg = "radius must be a positive finite length in metres"
        if isinstance(radius, bool):
            raise ValueError(f"{msg}, got {radius!r}")
        try:
            r = float(radius)
        except (TypeError, ValueError):
            raise ValueError(f"{msg}, got {radius!r}") from None
        if not np.isfinite(r) or r <= 0.0:
            raise ValueError(f"{msg}, got {radius!r}")
        c.setflags(write=False)
        object.__setattr__(self, "centre", c)
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "_c", _as_vec3(c))

    def __repr__(self) -> str:
        c = ", ".join(f"{v:.6g}" for v in self.centre)
        return f"Obstacle(centre=({c}), radius={self.radius:.6g})"

    @property
    def ellipsoid(self) -> Ellipsoid:
        """The obstacle as an ellipsoid: A_b = I / radius^2 (see OBSTACLE_ELLIPSOID_SEMI_AXIS)."""
        a = 1.0 / self.radius**2
        return Ellipsoid(self.centre, (a, a, a), np.eye(3))


_THESIS_OBSTACLE = Obstacle()


def _obstacle(obstacle: Obstacle | None) -> Obstacle:
    if obstacle is None:
        return _THESIS_OBSTACLE
    if not isinstance(obstacle, Obstacle):
        raise ValueError(f"obstacle must be an Obstacle or None, got {type(obstacle).__name__}")
    return obstacle


def _vec3(x: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite 3-vector (m), got {x!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite 3-vector (m), got {x!r}")
    return arr


# --------------------------------------------------------------------------------------
# Thesis segment distance (3.1-3.8)
# --------------------------------------------------------------------------------------


class SegmentDistance(NamedTuple):
    """Distance from a point to a segment O_i -> O_{i+1} (thesis 3.4-3.8).

    ``distance`` D_i (m); ``lam`` the closest-point parameter clipped to [0, 1]
    (``N = O_i + lam (O_{i+1} - O_i)``); ``point`` the closest point N_i (m, base frame).
    """

    distance: float
    lam: float
    point: NDArray[np.float64]


def _segment(a: Vec3, b: Vec3, c: Vec3) -> tuple[float, float, Vec3]:
    """Thesis segment distance on tuples: (D, lambda clipped, N)."""
    seg = _sub(b, a)
    v = _sub(a, c)  # thesis V_i = O_i - Oob
    den = _dot(seg, seg)
    lam = -_dot(v, seg) / den if den > 0.0 else 0.0
    lam = 0.0 if lam < 0.0 else (1.0 if lam > 1.0 else lam)
    n = _add(a, _mul(lam, seg))
    return _norm(_sub(n, c)), lam, n


def _link_segments(geo: ArmGeometry, c: Vec3) -> tuple[tuple[float, float, Vec3], ...]:
    """Thesis (D, lambda, N) of links 2 and 3."""
    o = geo.origins
    return (_segment(o[1], o[2], c), _segment(o[2], o[3], c))


def segment_distance(start: ArrayLike, end: ArrayLike, centre: ArrayLike) -> SegmentDistance:
    """Thesis distance (3.4-3.8) from ``centre`` to the segment ``start`` -> ``end`` (m).

    ``lambda = -V . O_iO_{i+1} / |O_iO_{i+1}|^2`` with ``V = start - centre``, clipped to
    [0, 1]; a zero-length segment gives lambda = 0. Returns (D, lambda_clipped, N).
    """
    a = _as_vec3(_vec3(start, "start"))
    b = _as_vec3(_vec3(end, "end"))
    c = _as_vec3(_vec3(centre, "centre"))
    d, lam, n = _segment(a, b, c)
    return SegmentDistance(d, lam, np.array(n))


def link_closest_points(
    q: ArrayLike, obstacle: Obstacle | None = None, tool_length: float = DEFAULT_TOOL_LENGTH
) -> dict[int, SegmentDistance]:
    """Thesis distances of links 2 and 3 with their closest points: ``{2: ..., 3: ...}``.

    ``q`` thesis joint angles (rad, (6,)); ``obstacle`` defaults to the thesis obstacle.
    ``tool_length`` (m) does not change O2..O4; it is accepted for a uniform signature.
    """
    obs = _obstacle(obstacle)
    segs = _link_segments(_geometry(q, tool_length), obs._c)
    return {
        link: SegmentDistance(d, lam, np.array(n))
        for link, (d, lam, n) in zip(AVOIDANCE_LINKS, segs, strict=True)
    }


def link_distances(
    q: ArrayLike, obstacle: Obstacle | None = None, tool_length: float = DEFAULT_TOOL_LENGTH
) -> tuple[float, float]:
    """Thesis distances (D2, D3) (m) from the obstacle centre to the link-2 and link-3 axes."""
    obs = _obstacle(obstacle)
    s2, s3 = _link_segments(_geometry(q, tool_length), obs._c)
    return s2[0], s3[0]


def capsule_clearance(
    q: ArrayLike,
    obstacle: Obstacle | None = None,
    capsule_radius: dict[int, float] | None = None,
    tool_length: float = DEFAULT_TOOL_LENGTH,
) -> dict[int, float]:
    """Clearance (m) between each link's collision capsule and the obstacle sphere.

    ``clearance_i = D_i - capsule_radius_i - obstacle.radius`` with D_i the segment distance;
    negative values are penetration depths. Capsule radii default to
    ``params.LINK_CAPSULE_RADIUS`` (0.075 m, 0.05 m). This is the exact signed distance
    between a capsule and a sphere, the quantity MuJoCo's ``mj_geomDistance`` returns for
    those geoms (for penetration, MuJoCo reports the same depth for sphere-capsule pairs).
    """
    obs = _obstacle(obstacle)
    radii = LINK_CAPSULE_RADIUS if capsule_radius is None else capsule_radius
    if not isinstance(radii, dict):
        raise ValueError(f"capsule_radius must map links 2 and 3 to radii (m), got {radii!r}")
    for link in AVOIDANCE_LINKS:
        r = radii.get(link)
        if r is None or isinstance(r, bool) or not np.isfinite(r) or r < 0.0:
            raise ValueError(
                f"capsule_radius must map links 2 and 3 to radii >= 0 (m), got {capsule_radius!r}"
            )
    d2, d3 = link_distances(q, obs, tool_length)
    return {2: d2 - float(radii[2]) - obs.radius, 3: d3 - float(radii[3]) - obs.radius}


# --------------------------------------------------------------------------------------
# Vectorised capsule clearance (the twin of capsule_clearance, for many configurations)
# --------------------------------------------------------------------------------------


def link_points(q: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """O2, O3, O4 (m, base frame), each (..., 3), of joint angles ``q`` (..., 6) (rad): the
    closed forms of :func:`_arm_geometry`, vectorised (the planner's and the agents' gate's
    geometry; tested against :func:`capsule_clearance`)."""
    c1, s1 = np.cos(q[..., 0]), np.sin(q[..., 0])
    c2, s2 = np.cos(q[..., 1]), np.sin(q[..., 1])
    c23, s23 = np.cos(q[..., 1] + q[..., 2]), np.sin(q[..., 1] + q[..., 2])
    off = _D2 + _D3
    o2 = np.stack([-s1 * _D2, c1 * _D2, np.zeros_like(c1)], axis=-1)
    o3 = np.stack([c1 * c2 * _A2 - s1 * off, s1 * c2 * _A2 + c1 * off, -s2 * _A2], axis=-1)
    r4 = c23 * _A3 + s23 * _D4 + c2 * _A2
    o4 = np.stack([c1 * r4 - s1 * off, s1 * r4 + c1 * off, c23 * _D4 - s23 * _A3 - s2 * _A2], axis=-1)
    return o2, o3, o4


def segment_distances(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distance (m) from points ``c`` to segments ``a``-``b``, all (..., 3) (the thesis's
    3.4-3.8, vectorised; the segments have nonzero length: links 2-3 do)."""
    seg = b - a
    lam = np.clip(-np.einsum("...i,...i->...", a - c, seg) / np.einsum("...i,...i->...", seg, seg),
                  0.0, 1.0)
    return np.linalg.norm(a + lam[..., None] * seg - c, axis=-1)


def link_clearances(q: ArrayLike, centre: ArrayLike, radius: ArrayLike) -> NDArray[np.float64]:
    """Capsule clearance (m) of links 2 and 3, shape (n, 2), for joint angles ``q`` (n, 6)
    (rad) and obstacle spheres: ``centre`` (m, base frame) (3,) or one per row (n, 3),
    ``radius`` (m) a scalar or (n,). Row by row equal to :func:`capsule_clearance` (tested)."""
    qa = np.atleast_2d(np.asarray(q, dtype=np.float64))
    c = np.broadcast_to(np.asarray(centre, dtype=np.float64), (len(qa), 3))
    r = np.asarray(radius, dtype=np.float64)
    o2, o3, o4 = link_points(qa)
    r2, r3 = LINK_CAPSULE_RADIUS[2], LINK_CAPSULE_RADIUS[3]
    return np.stack(
        [segment_distances(o2, o3, c) - r2 - r, segment_distances(o3, o4, c) - r3 - r], axis=1
    )


# --------------------------------------------------------------------------------------
# Method 3: cone-sphere criterion (3.94-3.110)
# --------------------------------------------------------------------------------------


def cone_sphere_coefficient(length: float, end_radius: float) -> float:
    """C0_i = 1/l_i^2 + r_i^2/l_i^4 (m^-2) of the cone of length l_i and end radius r_i (3.95)."""
    return 1.0 / length**2 + end_radius**2 / length**4


def _cone_params(
    end_radius: dict[int, float] | None, sphere_radius: float | None, obs: Obstacle
) -> tuple[tuple[float, float], float]:
    radii = CONE_END_RADIUS if end_radius is None else end_radius
    out = []
    for link in AVOIDANCE_LINKS:
        r = radii.get(link) if isinstance(radii, dict) else None
        if r is None or isinstance(r, bool) or not np.isfinite(r) or r < 0.0:
            raise ValueError(
                f"end_radius must map links 2 and 3 to cone end radii >= 0 (m), got {end_radius!r}"
            )
        out.append(float(r))
    rb = obs.radius if sphere_radius is None else sphere_radius
    if isinstance(rb, bool) or not np.isfinite(rb) or rb < 0.0:
        raise ValueError(f"sphere_radius must be a finite radius >= 0 (m), got {sphere_radius!r}")
    return (out[0], out[1]), float(rb)


def _cone_sphere(
    geo: ArmGeometry,
    c: Vec3,
    end_radius: tuple[float, float],
    sphere_radius: float,
    with_gradient: bool = True,
    clip: bool = False,
) -> tuple[tuple[float, float], tuple[list[float], list[float]]]:
    """Cone-sphere D (m^2) of links 2, 3 and gradients dD/dq (m^2/rad, lists of 6).

    Works in the base frame: V_i = Oob - O_i and P_{i+1} = O_{i+1} - O_i have the same
    norms and dot products in every frame, so D_i equals the thesis's frame-i expression.
    dO_i/dq_j = z_j x (O_i - O_j) (zero for j >= i), dP_{i+1}/dq_j = z_j x P_{i+1} (j <= i).
    ``clip``: beyond the ends (lambda = P.V / l^2 outside [0, 1]) use the end points, i.e.
    D = |V|^2 - r_b^2 before O_i (cone radius 0) and |V - P|^2 - r_i^2 - r_b^2 beyond
    O_{i+1}; continuous with the thesis form at lambda = 0 and 1.
    """
    o, z = geo.origins, geo.axes
    rb2 = sphere_radius * sphere_radius
    values = []
    grads: list[list[float]] = []
    for k, i in enumerate(AVOIDANCE_LINKS):
        oi = o[i - 1]
        p = _sub(o[i], oi)  # P_{i+1}
        v = _sub(c, oi)  # V_i (sign irrelevant: D is even in V)
        len2 = _dot(p, p)
        c0 = 1.0 / len2 + end_radius[k] ** 2 / (len2 * len2)
        s = _dot(p, v)
        region = 0 if not clip else (-1 if s <= 0.0 else (1 if s >= len2 else 0))
        if region == 0:
            values.append(_dot(v, v) - c0 * s * s - rb2)
        elif region < 0:
            values.append(_dot(v, v) - rb2)
        else:
            w = _sub(v, p)
            values.append(_dot(w, w) - end_radius[k] ** 2 - rb2)
        g = [0.0] * 6
        if with_gradient:
            for j in range(i):
                d_v = _mul(-1.0, _cross3(z[j], _sub(oi, o[j])))  # dV/dq_j = -dO_i/dq_j
                d_p = _cross3(z[j], p)
                if region == 0:
                    g[j] = 2.0 * _dot(v, d_v) - 2.0 * c0 * s * (_dot(d_p, v) + _dot(p, d_v))
                elif region < 0:
                    g[j] = 2.0 * _dot(v, d_v)
                else:
                    g[j] = 2.0 * _dot(_sub(v, p), _sub(d_v, d_p))
        grads.append(g)
    return (values[0], values[1]), (grads[0], grads[1])


def cone_sphere_distance(
    q: ArrayLike,
    obstacle: Obstacle | None = None,
    end_radius: dict[int, float] | None = None,
    sphere_radius: float | None = None,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    clip_to_segment: bool = False,
) -> dict[int, float]:
    """Cone-sphere criterion D_i (m^2) of method 3 for links 2 and 3 (3.104).

    ``D_i = |V_i|^2 - C0_i (P_{i+1} . V_i)^2 - r_b^2``, C0_i = 1/l_i^2 + r_i^2/l_i^4, where in
    frame i V_i joins O_i and the obstacle centre, P_{i+1} is the position of O_{i+1} and
    l_i = |P_{i+1}| (0.4418 m for link 2, 0.4336 m for link 3). Geometrically
    D_i = d_i^2 - r_d,i^2 - r_b^2 with d_i the distance from the centre to the link *line*
    (not clipped to the segment) and r_d,i the cone radius at the foot of that perpendicular.
    ``end_radius`` defaults to :data:`CONE_END_RADIUS`, ``sphere_radius`` r_b to the
    obstacle radius (0.1 m for the thesis obstacle).

    Finding: because the line is not clipped, D_i is small (even negative) when the
    obstacle is near the *extension* of a link: on the reconstructed thesis trajectory D2
    reaches -0.018 m^2 at t = 2.84 s while the link-2 capsule is 0.12 m from the sphere
    (the elbow is the closest point). ``clip_to_segment=True`` (not the thesis's) uses the
    end points beyond the ends (see :func:`cone_sphere_gradient`).
    """
    obs = _obstacle(obstacle)
    radii, rb = _cone_params(end_radius, sphere_radius, obs)
    geo = _geometry(q, tool_length)
    d, _ = _cone_sphere(
        geo, obs._c, radii, rb, with_gradient=False, clip=_flag(clip_to_segment)
    )
    return {2: d[0], 3: d[1]}


def _flag(value: object, name: str = "clip_to_segment") -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def cone_sphere_gradient(
    q: ArrayLike,
    obstacle: Obstacle | None = None,
    end_radius: dict[int, float] | None = None,
    sphere_radius: float | None = None,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    clip_to_segment: bool = False,
) -> tuple[dict[int, float], dict[int, NDArray[np.float64]]]:
    """D_i (m^2) and its analytic gradient dD_i/dq (m^2/rad, shape (6,)) for links 2, 3.

    ``dD_i/dq_j = 2 V_i . dV_i/dq_j - 2 C0_i (P_{i+1} . V_i) d(P_{i+1} . V_i)/dq_j`` (3.105),
    with dO_i/dq_j = z_j x (O_i - O_j) and dP_{i+1}/dq_j = z_j x P_{i+1} for j <= i; only
    joints 1-2 enter dD2 and joints 1-3 enter dD3. (The thesis's 3.110 prints
    ``d_j(V) - C0 d_j(PV)``, dropping the factor 2 (P.V) of 3.105; 3.105 is the right one.)
    With ``clip_to_segment``: dD = 2 V . dV before O_i, 2 (V - P) . (dV - dP) beyond O_{i+1}.
    """
    obs = _obstacle(obstacle)
    radii, rb = _cone_params(end_radius, sphere_radius, obs)
    geo = _geometry(q, tool_length)
    d, g = _cone_sphere(geo, obs._c, radii, rb, clip=_flag(clip_to_segment))
    return {2: d[0], 3: d[1]}, {2: np.array(g[0]), 3: np.array(g[1])}


# --------------------------------------------------------------------------------------
# Method 2: ellipsoids (3.33-3.84)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Ellipsoid:
    """Ellipsoid ``(x - centre)^T R diag(axes) R^T (x - centre) = 1``.

    ``centre`` (m, base frame, (3,)); ``axes`` the diagonal a_k = 1/semi_axis_k^2 (m^-2) of
    the characteristic matrix in the ellipsoid's own frame; ``rotation`` (3, 3) whose
    columns are the ellipsoid's axes in the base frame.
    """

    centre: NDArray[np.float64]
    axes: NDArray[np.float64]
    rotation: NDArray[np.float64]

    def __init__(self, centre: ArrayLike, axes: ArrayLike, rotation: ArrayLike | None = None):
        c = _vec3(centre, "centre")
        a = np.array(axes, dtype=np.float64)
        if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(a <= 0.0):
            raise ValueError(
                f"axes must be 3 positive finite values 1/semi_axis^2 (m^-2), got {axes!r}"
            )
        r = np.eye(3) if rotation is None else np.array(rotation, dtype=np.float64)
        if (
            r.shape != (3, 3)
            or not np.all(np.isfinite(r))
            or not np.allclose(r.T @ r, np.eye(3), atol=1e-9)
        ):
            raise ValueError(f"rotation must be a 3x3 orthonormal matrix, got {rotation!r}")
        for name, arr in (("centre", c), ("axes", a), ("rotation", r)):
            arr = arr.copy()
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @property
    def semi_axes(self) -> NDArray[np.float64]:
        """Semi-axes 1/sqrt(a_k) (m) along the ellipsoid's own x, y, z."""
        return 1.0 / np.sqrt(self.axes)

    @property
    def matrix(self) -> NDArray[np.float64]:
        """Characteristic matrix in the base frame, R diag(axes) R^T (m^-2)."""
        return (self.rotation * self.axes) @ self.rotation.T

    def level(self, x: ArrayLike) -> float:
        """(x - c)^T A (x - c): < 1 inside, 1 on the surface, > 1 outside."""
        d = self.rotation.T @ (np.asarray(x, dtype=np.float64) - self.centre)
        return float(np.sum(self.axes * d * d))

    def surface_point(self, u: ArrayLike) -> NDArray[np.float64]:
        """Surface point along direction ``u`` (ellipsoid frame) from the centre (m)."""
        uu = np.asarray(u, dtype=np.float64)
        return self.centre + self.rotation @ (self.semi_axes * uu / np.linalg.norm(uu))


class EllipsoidPoint(NamedTuple):
    """Closest point of an ellipsoid to a point M (3.33-3.55).

    ``point`` the critical point X_cr (m, base frame); ``distance`` |X_cr - M| (m), negative
    when M is inside the ellipsoid; ``multiplier`` the Lagrange multiplier lambda_min (m^2).
    """

    point: NDArray[np.float64]
    distance: float
    multiplier: float


def ellipsoid_h0_matrix(x0: ArrayLike, axes: ArrayLike) -> NDArray[np.float64]:
    """The 6x6 matrix H0 of (3.54) for an ellipsoid centred at ``x0`` seen from the origin.

    ``x0`` is the ellipsoid centre minus the point M, in the ellipsoid's own axes (m);
    ``axes`` the diagonal a_k of A_e (m^-2). With Ã = A_e^-1 and x~0 = A_e^(-1/2) x0
    (= diag(ra, rb, rc) x0, as the thesis's 3.81 writes it),
    ``H0 = [[Ã, -I], [-x~0 x~0^T, Ã]]``. Its real eigenvalues are the roots of
    det((Ã - lambda I)^2 - x~0 x~0^T) = 0, i.e. of the secular equation
    sum_k x~0_k^2 / (ã_k - lambda)^2 = 1 (3.45) (plus ã_k when x~0_k = 0); the smallest
    real one is the Lagrange multiplier of the closest point (3.55).
    """
    a = np.asarray(axes, dtype=np.float64)
    v = np.asarray(x0, dtype=np.float64) / np.sqrt(a)
    h = np.zeros((6, 6))
    h[:3, :3] = np.diag(1.0 / a)
    h[:3, 3:] = -np.eye(3)
    h[3:, :3] = -np.outer(v, v)
    h[3:, 3:] = np.diag(1.0 / a)
    return h


def _secular_root(v2: Sequence[float], at: Sequence[float]) -> float:
    """Smallest root lambda < min(ã) of S(lambda) = sum_k v2_k / (ã_k - lambda)^2 = 1.

    Newton on psi(lambda) = S^(-1/2) - 1, which is exactly linear for one term, started at
    the lower bound min(ã) - |v| (where psi >= 0) and kept inside [lower, min(ã)).
    S is convex increasing on (-inf, min ã), so psi is decreasing there.
    """
    amin = min(at)
    lo = amin - math.sqrt(v2[0] + v2[1] + v2[2])
    lam = lo
    for _ in range(60):
        s = ds = 0.0
        for k in range(3):
            r = at[k] - lam
            t = v2[k] / (r * r)
            s += t
            ds += 2.0 * t / r
        if s == 0.0:
            return lam
        psi = s**-0.5 - 1.0
        dpsi = -0.5 * s**-1.5 * ds
        new = lam - psi / dpsi if dpsi != 0.0 else lam
        if new >= amin:
            new = 0.5 * (lam + amin)
        if new < lo:
            new = lo
        if abs(new - lam) <= 1e-15 * (1.0 + abs(amin)):
            return new
        lam = new
    return lam


def _eigen_roots(vs: Sequence[Vec3], ats: Sequence[Vec3]) -> list[float]:
    """Smallest real eigenvalue of H0 (3.54) for each (x~0, ã) pair, one LAPACK call."""
    k = len(vs)
    h = np.zeros((k, 6, 6))
    idx = np.arange(3)
    at = np.array(ats)
    v = np.array(vs)
    h[:, idx, idx] = at
    h[:, idx + 3, idx + 3] = at
    h[:, idx, idx + 3] = -1.0
    h[:, 3:, :3] = -v[:, :, None] * v[:, None, :]
    ev = np.linalg.eigvals(h)
    out = []
    for row in ev.tolist():
        real = [e.real for e in row if abs(e.imag) <= 1e-7 * (1.0 + abs(e.real))]
        out.append(min(real) if real else math.inf)
    return out


def _closest_points(
    points: Sequence[Vec3],
    centres: Sequence[Vec3],
    axes: Sequence[Vec3],
    rotations: Sequence[tuple[Vec3, Vec3, Vec3]],
    method: str,
) -> list[tuple[Vec3, float, float]]:
    """Closest points of k ellipsoids to k points: (X_cr (m), signed distance (m), lambda).

    ``rotations[k]`` are the ellipsoid's axes (ex, ey, ez) in the base frame.
    """
    x0s: list[Vec3] = []
    vs: list[Vec3] = []
    ats: list[Vec3] = []
    for m, c, a, (ex, ey, ez) in zip(points, centres, axes, rotations, strict=True):
        w = _sub(c, m)  # centre - M
        x0 = (_dot(ex, w), _dot(ey, w), _dot(ez, w))
        x0s.append(x0)
        vs.append((x0[0] / math.sqrt(a[0]), x0[1] / math.sqrt(a[1]), x0[2] / math.sqrt(a[2])))
        ats.append((1.0 / a[0], 1.0 / a[1], 1.0 / a[2]))
    if method == "eigen":
        lams = _eigen_roots(vs, ats)
    elif method == "secular":
        lams = [math.inf] * len(vs)
    else:
        raise ValueError(f"method must be 'eigen' or 'secular', got {method!r}")
    out = []
    for k, (m, a, rot) in enumerate(zip(points, axes, rotations, strict=True)):
        x0, v, at = x0s[k], vs[k], ats[k]
        lam = lams[k]
        if not lam < min(at):
            # "secular", or the degenerate case x~0_k = 0 for a point inside the ellipsoid,
            # where a repeated ã_k can undercut the secular root.
            lam = _secular_root((v[0] * v[0], v[1] * v[1], v[2] * v[2]), at)
        # (3.55): X_cr = lambda (lambda A - I)^-1 A x0, componentwise in the ellipsoid axes.
        xc = tuple(lam * a[j] * x0[j] / (lam * a[j] - 1.0) for j in range(3))
        dist = math.sqrt(xc[0] * xc[0] + xc[1] * xc[1] + xc[2] * xc[2])
        if a[0] * x0[0] ** 2 + a[1] * x0[1] ** 2 + a[2] * x0[2] ** 2 < 1.0:
            dist = -dist
        ex, ey, ez = rot
        world = (
            m[0] + ex[0] * xc[0] + ey[0] * xc[1] + ez[0] * xc[2],
            m[1] + ex[1] * xc[0] + ey[1] * xc[1] + ez[1] * xc[2],
            m[2] + ex[2] * xc[0] + ey[2] * xc[1] + ez[2] * xc[2],
        )
        out.append((world, dist, lam))
    return out


def _ellipsoid_axes_tuple(e: Ellipsoid) -> tuple[Vec3, Vec3, Vec3]:
    r = e.rotation
    return (_as_vec3(r[:, 0]), _as_vec3(r[:, 1]), _as_vec3(r[:, 2]))


def point_ellipsoid_closest(
    point: ArrayLike, ellipsoid: Ellipsoid, method: Literal["eigen", "secular"] = "eigen"
) -> EllipsoidPoint:
    """Closest point of ``ellipsoid`` to ``point`` (m, base frame) (3.33-3.55).

    ``method="eigen"`` (the thesis's): lambda_min = the smallest real eigenvalue of the 6x6
    :func:`ellipsoid_h0_matrix`; ``"secular"``: the same root found by Newton iterations on
    the secular equation (3.45). Then X_cr = lambda (lambda A - I)^-1 A x0 (3.55). Exact for
    points outside the ellipsoid; for points inside, the nearest surface point (signed
    distance < 0).
    """
    p = _as_vec3(_vec3(point, "point"))
    if not isinstance(ellipsoid, Ellipsoid):
        raise ValueError(f"ellipsoid must be an Ellipsoid, got {type(ellipsoid).__name__}")
    ((x, d, lam),) = _closest_points(
        [p],
        [_as_vec3(ellipsoid.centre)],
        [_as_vec3(ellipsoid.axes)],
        [_ellipsoid_axes_tuple(ellipsoid)],
        method,
    )
    return EllipsoidPoint(np.array(x), d, lam)


def _link_ellipsoid_frames(
    geo: ArmGeometry,
) -> tuple[tuple[Vec3, Vec3], tuple[tuple[Vec3, Vec3, Vec3], tuple[Vec3, Vec3, Vec3]]]:
    """Centres and axes (ex, ey, ez) of the link-2 and link-3 ellipsoids (base frame)."""
    o, z = geo.origins, geo.axes
    centres = []
    rots = []
    for i in AVOIDANCE_LINKS:
        a, b = o[i - 1], o[i]
        seg = _sub(b, a)
        ex = _mul(1.0 / _norm(seg), seg)
        zi = z[i - 1]
        ez = _sub(zi, _mul(_dot(zi, ex), ex))
        ez = _mul(1.0 / _norm(ez), ez)
        centres.append(_mul(0.5, _add(a, b)))
        rots.append((ex, _cross3(ez, ex), ez))
    return (centres[0], centres[1]), (rots[0], rots[1])


def link_ellipsoid(
    q: ArrayLike,
    link: int,
    axes: ArrayLike | None = None,
    tool_length: float = DEFAULT_TOOL_LENGTH,
) -> Ellipsoid:
    """The ellipsoid enveloping link 2 or 3 at configuration ``q`` (3.76-3.78).

    Centre: the link midpoint C_i = (O_i + O_{i+1}) / 2. Frame: x along O_i -> O_{i+1}
    (major axis), z along joint axis i (made orthogonal to x; for link 2 the d3 offset
    tilts the segment by 12.2 deg from the plane of rotation), y = z x x, in the plane of
    rotation. ``axes`` (m^-2) defaults to the thesis's printed diagonal
    :data:`THESIS_LINK_ELLIPSOID_AXES`.
    """
    if link not in AVOIDANCE_LINKS:
        raise ValueError(f"link must be 2 or 3, got {link!r}")
    a = THESIS_LINK_ELLIPSOID_AXES[link] if axes is None else axes
    centres, rots = _link_ellipsoid_frames(_geometry(q, tool_length))
    k = link - 2
    return Ellipsoid(np.array(centres[k]), a, np.array(rots[k]).T)


class EllipsoidPair(NamedTuple):
    """Critical points of an ellipsoid pair found in the thesis's two steps (3.56-3.67).

    ``link_point`` I^i_cr (m): the point of the link ellipsoid closest to the obstacle
    ellipsoid's *centre* (step 1); ``obstacle_point`` I^b_cr (m): the point of the obstacle
    ellipsoid closest to I^i_cr (step 2); ``distance`` |I^b - I^i| (m), negative when the
    pair overlaps (I^i inside the obstacle ellipsoid or the obstacle centre inside the link
    ellipsoid). Exact minimum distance when the obstacle is a sphere; for a general
    obstacle ellipsoid it is an upper bound of it.
    """

    link_point: NDArray[np.float64]
    obstacle_point: NDArray[np.float64]
    distance: float


def _pairs_with_sphere(
    centres: Sequence[Vec3],
    axes: Sequence[Vec3],
    rots: Sequence[tuple[Vec3, Vec3, Vec3]],
    c: Vec3,
    radius: float,
    method: str,
) -> list[tuple[Vec3, Vec3, float]]:
    """Two-step critical points (I^i, I^b, signed distance) of k link ellipsoids vs a sphere.

    Step 2 in closed form, identical to (3.55) with A_b = I / r_b^2 (lambda_min =
    r_b^2 - r_b |x0|, the thesis's 3.82-3.84): I^b = c + r_b (I^i - c) / |I^i - c|.
    """
    step1 = _closest_points([c] * len(centres), centres, axes, rots, method)
    out = []
    for il, d1, _ in step1:
        w = _sub(il, c)
        n = _norm(w)
        ib = _add(c, _mul(radius / n, w)) if n > 0.0 else c
        gap = _norm(_sub(ib, il))
        out.append((il, ib, -gap if (n < radius or d1 < 0.0) else gap))
    return out


def ellipsoid_pair_critical_points(
    link: Ellipsoid, obstacle: Ellipsoid, method: Literal["eigen", "secular"] = "eigen"
) -> EllipsoidPair:
    """Thesis two-step critical points between a link ellipsoid and an obstacle ellipsoid.

    Step 1 (3.56-3.61): the point I^i of ``link`` closest to the centre of ``obstacle``.
    Step 2 (3.62-3.67): the point I^b of ``obstacle`` closest to I^i. See
    :class:`EllipsoidPair` for the sign convention and exactness.
    """
    for name, e in (("link", link), ("obstacle", obstacle)):
        if not isinstance(e, Ellipsoid):
            raise ValueError(f"{name} must be an Ellipsoid, got {type(e).__name__}")
    cb = _as_vec3(obstacle.centre)
    ((il, d1, _),) = _closest_points(
        [cb], [_as_vec3(link.centre)], [_as_vec3(link.axes)], [_ellipsoid_axes_tuple(link)], method
    )
    ((ib, d2, _),) = _closest_points(
        [il], [cb], [_as_vec3(obstacle.axes)], [_ellipsoid_axes_tuple(obstacle)], method
    )
    gap = float(np.linalg.norm(np.subtract(ib, il)))
    return EllipsoidPair(np.array(il), np.array(ib), -gap if (d1 < 0.0 or d2 < 0.0) else gap)


def thesis_ellipsoid_semi_axes(
    length: float, height: float, width: float
) -> tuple[float, float, float]:
    """Semi-axes (ra, rb, rc) (m) of the thesis's link ellipsoid construction (3.70-3.75).

    The link ends (``length`` apart) are the foci of the x-y ellipse:
    (l/2)^2 = ra^2 - rb^2 (3.70) with rb^2 = r ra (3.71), r = ``height`` the link's largest
    height at its end, so ra = (r + sqrt(r^2 + l^2)) / 2 (3.73); then the transverse cut
    gives rc = sqrt(p rb) with p = ``width`` (3.75). Link 2 with l = a2 = 0.4318 m and
    r = d2 = 0.2435 m reproduces the printed ra, rb (7.3199, 11.1110 m^-2).
    """
    for name, val in (("length", length), ("height", height), ("width", width)):
        if isinstance(val, bool) or not np.isfinite(val) or val <= 0.0:
            raise ValueError(f"{name} must be a positive finite length (m), got {val!r}")
    ra = 0.5 * (height + math.sqrt(height**2 + length**2))
    rb = math.sqrt(height * ra)
    rc = math.sqrt(width * rb)
    return ra, rb, rc


# --------------------------------------------------------------------------------------
# Moving obstacle (issue 14): the sphere on a smooth, known path
# --------------------------------------------------------------------------------------

MAX_OBSTACLE_SPEED: float = 0.3
"""Largest speed (m/s) of a :class:`MovingObstacle` path (issue 14: up to 0.3 m/s)."""

OBSTACLE_PATH_KINDS: tuple[str, ...] = ("linear", "periodic")
"""Kinds of :class:`MovingObstacle` path (see its docstring)."""


def _finite_float(value: object, name: str, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return v


@dataclass(frozen=True, eq=False)
class MovingObstacle:
    """A sphere of ``radius`` (m) whose centre moves on a smooth known path (m, base frame).

    * ``kind="linear"``: from ``start`` to ``end`` between ``t0`` and ``t1`` (s) with the
      minimum-jerk profile s(u) = 10u^3 - 15u^4 + 6u^5, u = (t - t0) / (t1 - t0), at rest
      at ``start`` before t0 and at ``end`` after t1 (C2 in time: velocity and acceleration
      are continuous, zero at both ends). Peak speed 1.875 |end - start| / (t1 - t0).
    * ``kind="periodic"``: ``centre(t) = start + amplitude * sin(2 pi t / period + phase)``
      (per axis, ``amplitude`` a 3-vector in m, ``period`` s, ``phase`` rad). Peak speed
      2 pi |amplitude| / period.

    The peak speed must not exceed :data:`MAX_OBSTACLE_SPEED`. :meth:`at` gives the
    :class:`Obstacle` at time t, so every distance of this module follows the motion.
    """

    kind: str
    start: NDArray[np.float64]
    radius: float
    end: NDArray[np.float64] | None = None
    t0: float = 0.0
    t1: float = 0.0
    amplitude: NDArray[np.float64] | None = None
    period: float = 0.0
    phase: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in OBSTACLE_PATH_KINDS:
            raise ValueError(
                f"obstacle path kind must be one of {list(OBSTACLE_PATH_KINDS)}, got {self.kind!r}"
            )
        set_ = object.__setattr__
        set_(self, "start", _frozen_vec3(self.start, "obstacle path start"))
        set_(self, "radius", Obstacle(self.start, self.radius).radius)  # validates it
        if self.kind == "linear":
            if self.end is None:
                raise ValueError("a linear obstacle path needs end (m, base frame)")
            set_(self, "end", _frozen_vec3(self.end, "obstacle path end"))
            t0 = _finite_float(self.t0, "obstacle path t0", "a finite time (s)")
            t1 = _finite_float(self.t1, "obstacle path t1", "a finite time (s)")
            if not t1 > t0:
                raise ValueError(f"obstacle path needs t1 > t0 (s), got t0={t0}, t1={t1}")
            set_(self, "t0", t0)
            set_(self, "t1", t1)
            if self.amplitude is not None:
                raise ValueError("amplitude belongs to a periodic obstacle path, not a linear one")
        else:
            if self.amplitude is None:
                raise ValueError("a periodic obstacle path needs amplitude (3 numbers, m)")
            set_(self, "amplitude", _frozen_vec3(self.amplitude, "obstacle path amplitude"))
            period = _finite_float(self.period, "obstacle path period", "a positive time (s)")
            if period <= 0.0:
                raise ValueError(f"obstacle path period must be a positive time (s), got {period}")
            set_(self, "period", period)
            set_(self, "phase", _finite_float(self.phase, "obstacle path phase", "an angle (rad)"))
            if self.end is not None:
                raise ValueError("end belongs to a linear obstacle path, not a periodic one")
        if self.max_speed > MAX_OBSTACLE_SPEED + 1e-12:
            raise ValueError(
                f"obstacle path peak speed {self.max_speed:.4g} m/s exceeds "
                f"{MAX_OBSTACLE_SPEED} m/s"
            )

    @property
    def max_speed(self) -> float:
        """Peak speed of the centre (m/s), closed form (see the class docstring)."""
        if self.kind == "linear":
            assert self.end is not None
            return 1.875 * float(np.linalg.norm(self.end - self.start)) / (self.t1 - self.t0)
        assert self.amplitude is not None
        return 2.0 * math.pi * float(np.linalg.norm(self.amplitude)) / self.period

    def _check_t(self, t: float) -> float:
        return _finite_float(t, "t", "a finite time (s)")

    def position(self, t: float) -> NDArray[np.float64]:
        """Centre (m, base frame) at time t (s)."""
        t = self._check_t(t)
        if self.kind == "linear":
            assert self.end is not None
            u = min(max((t - self.t0) / (self.t1 - self.t0), 0.0), 1.0)
            # products, not u**3: the compiled kernel (fast/_path.py) computes the same
            # expressions, so the two give the same centre bit for bit
            s = u * u * u * (10.0 - 15.0 * u + 6.0 * u * u)
            return self.start + s * (self.end - self.start)
        assert self.amplitude is not None
        w = 2.0 * math.pi / self.period
        return self.start + self.amplitude * math.sin(w * t + self.phase)

    def velocity(self, t: float) -> NDArray[np.float64]:
        """Centre velocity (m/s, base frame) at time t (s): the exact derivative."""
        t = self._check_t(t)
        if self.kind == "linear":
            assert self.end is not None
            h = self.t1 - self.t0
            u = (t - self.t0) / h
            if u <= 0.0 or u >= 1.0:
                return np.zeros(3)
            w = 1.0 - u
            ds = 30.0 * u * u * (w * w) / h
            return ds * (self.end - self.start)
        assert self.amplitude is not None
        w = 2.0 * math.pi / self.period
        return self.amplitude * (w * math.cos(w * t + self.phase))

    def at(self, t: float) -> Obstacle:
        """The fixed :class:`Obstacle` the sphere is at time t (s)."""
        return Obstacle(self.position(t), self.radius)

    @classmethod
    def static(cls, centre: ArrayLike, radius: float) -> MovingObstacle:
        """A sphere at rest at ``centre`` (m, base frame): a linear path of zero length
        (position ``centre`` and velocity 0 at every t)."""
        c = _frozen_vec3(centre, "obstacle centre")
        return cls("linear", c, radius, end=c, t0=0.0, t1=1.0)

    @property
    def is_static(self) -> bool:
        """The centre never moves (a linear path of zero length or a zero amplitude)."""
        if self.kind == "linear":
            assert self.end is not None
            return bool(np.array_equal(self.start, self.end))
        assert self.amplitude is not None
        return not bool(np.any(self.amplitude))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready description (:meth:`from_dict` inverts it)."""
        d: dict[str, object] = {"kind": self.kind, "start": self.start.tolist(), "radius": self.radius}
        if self.kind == "linear":
            assert self.end is not None
            d.update(end=self.end.tolist(), t0=self.t0, t1=self.t1)
        else:
            assert self.amplitude is not None
            d.update(amplitude=self.amplitude.tolist(), period=self.period, phase=self.phase)
        return d

    @classmethod
    def from_dict(cls, data: object) -> MovingObstacle:
        """From :meth:`to_dict`'s form; unknown or missing keys raise ValueError naming them."""
        if not isinstance(data, dict):
            raise ValueError(f"an obstacle path must be a JSON object, got {data!r:.60}")
        kind = data.get("kind")
        if not isinstance(kind, str) or kind not in OBSTACLE_PATH_KINDS:
            raise ValueError(
                f"obstacle path kind must be one of {list(OBSTACLE_PATH_KINDS)}, got {kind!r}"
            )
        allowed = {"kind", "start", "radius"} | (
            {"end", "t0", "t1"} if kind == "linear" else {"amplitude", "period", "phase"}
        )
        unknown = set(data) - allowed
        if kind in OBSTACLE_PATH_KINDS and unknown:
            raise ValueError(f"obstacle path ({kind}) has unknown keys {sorted(unknown)}")
        needed = {"kind", "start", "radius"} | (
            {"end", "t0", "t1"} if kind == "linear" else {"amplitude", "period"}
        )
        missing = needed - set(data)
        if kind in OBSTACLE_PATH_KINDS and missing:
            raise ValueError(f"obstacle path ({kind}) is missing keys {sorted(missing)}")
        return cls(**data)


def _frozen_vec3(x: object, name: str) -> NDArray[np.float64]:
    v = _vec3(x, name)  # type: ignore[arg-type]
    v = np.array(v, dtype=np.float64)
    v.setflags(write=False)
    return v
