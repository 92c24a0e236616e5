"""Tests of puma_gym.task.obstacle: distances, cone-sphere criterion, ellipsoids.

Every closed form is checked against an independent computation (brute-force sampling,
finite differences, scipy minimisation, or the generic FK in robot.kinematics).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize

from puma_gym.robot import kinematics as kin
from puma_gym.robot.params import LINK_CAPSULE_RADIUS, OBSTACLE_CENTRE, OBSTACLE_RADIUS
from puma_gym.task import obstacle as ob
from puma_gym.task.obstacle import (
    CONE_END_RADIUS,
    THESIS_LINK_ELLIPSOID_AXES,
    Ellipsoid,
    Obstacle,
    capsule_clearance,
    cone_sphere_distance,
    cone_sphere_gradient,
    ellipsoid_h0_matrix,
    ellipsoid_pair_critical_points,
    link_closest_points,
    link_distances,
    link_ellipsoid,
    point_ellipsoid_closest,
    segment_distance,
    thesis_ellipsoid_semi_axes,
)

angles = st.floats(-math.pi, math.pi, allow_nan=False)
joint_vectors = st.lists(angles, min_size=6, max_size=6).map(np.array)
coords = st.floats(-1.0, 1.0, allow_nan=False)
points = st.lists(coords, min_size=3, max_size=3).map(np.array)


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


# --------------------------------------------------------------------------------------
# Obstacle
# --------------------------------------------------------------------------------------


def test_default_obstacle_is_the_thesis_obstacle() -> None:
    o = Obstacle()
    np.testing.assert_array_equal(o.centre, OBSTACLE_CENTRE)
    assert o.radius == OBSTACLE_RADIUS == 0.1
    np.testing.assert_allclose(o.ellipsoid.semi_axes, [0.1, 0.1, 0.1], rtol=1e-15)
    with pytest.raises(ValueError):
        o.centre[0] = 1.0  # read-only


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"centre": [0.0, 0.0]}, "centre"),
        ({"centre": [0.0, np.nan, 0.0]}, "centre"),
        ({"centre": [[0.0, 0.0, 0.0]]}, "centre"),
        ({"centre": "abc"}, "centre"),
        ({"radius": 0.0}, "radius"),
        ({"radius": -0.1}, "radius"),
        ({"radius": np.inf}, "radius"),
        ({"radius": "big"}, "radius"),
        ({"radius": True}, "radius"),
    ],
)
def test_obstacle_rejects_bad_inputs_naming_the_parameter(kwargs: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        Obstacle(**kwargs)


# --------------------------------------------------------------------------------------
# Arm geometry used by the kernels == generic FK
# --------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(joint_vectors)
def test_arm_geometry_matches_generic_forward_kinematics(q: np.ndarray) -> None:
    geo = ob._arm_geometry(q.tolist())
    fr = kin.frames(q)
    # Same formulas up to rounding (1e-12 m on lengths below 1 m).
    np.testing.assert_allclose(np.array(geo.origins), fr[1:5, :3, 3], atol=1e-12)
    np.testing.assert_allclose(np.array(geo.axes), fr[1:4, :3, 2], atol=1e-12)


# --------------------------------------------------------------------------------------
# Segment distance and capsule clearance
# --------------------------------------------------------------------------------------


def _brute_segment(a: np.ndarray, b: np.ndarray, c: np.ndarray, n: int = 20001) -> float:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return float(np.min(np.linalg.norm(a + t * (b - a) - c, axis=1)))


@settings(max_examples=80, deadline=None)
@given(points, points, points)
def test_segment_distance_matches_brute_force_sampling(a, b, c) -> None:
    d, lam, n = segment_distance(a, b, c)
    brute = _brute_segment(a, b, c)
    # The exact minimum is a lower bound of the sampled one, and the sampled one exceeds it
    # by at most half the sample spacing (|b - a| / 20000 / 2 <= 1e-4 m for |b - a| <= 3.5 m).
    spacing = np.linalg.norm(b - a) / 20000
    assert d <= brute + 1e-12
    assert brute - d <= 0.5 * spacing + 1e-12
    assert 0.0 <= lam <= 1.0
    np.testing.assert_allclose(n, a + lam * (b - a), atol=1e-12)
    assert abs(np.linalg.norm(n - c) - d) < 1e-12


def test_segment_distance_clips_lambda_and_handles_a_point_segment() -> None:
    a, b = np.zeros(3), np.array([1.0, 0.0, 0.0])
    d, lam, n = segment_distance(a, b, [-1.0, 1.0, 0.0])
    assert (d, lam) == pytest.approx((math.sqrt(2), 0.0))
    np.testing.assert_array_equal(n, a)
    d, lam, n = segment_distance(a, b, [3.0, 0.0, 4.0])
    assert (d, lam) == pytest.approx((math.hypot(2.0, 4.0), 1.0))
    d, lam, n = segment_distance(a, b, [0.25, 2.0, 0.0])
    assert (d, lam) == pytest.approx((2.0, 0.25))
    d, lam, _ = segment_distance(a, a, [0.0, 3.0, 4.0])
    assert (d, lam) == (5.0, 0.0)


@pytest.mark.parametrize(
    "args", [([0, 0], [1, 0, 0], [0, 0, 0]), ([0, 0, 0], [1, 0, np.nan], [0, 0, 0])]
)
def test_segment_distance_rejects_bad_vectors(args) -> None:
    with pytest.raises(ValueError, match="start|end|centre"):
        segment_distance(*args)


@settings(max_examples=40, deadline=None)
@given(joint_vectors)
def test_link_distances_are_the_segment_distances_of_the_joint_origins(q) -> None:
    o = kin.joint_origins(q)
    c = OBSTACLE_CENTRE
    d2, d3 = link_distances(q)
    assert d2 == pytest.approx(segment_distance(o[2], o[3], c).distance, abs=1e-12)
    assert d3 == pytest.approx(segment_distance(o[3], o[4], c).distance, abs=1e-12)
    pts = link_closest_points(q)
    assert pts[2].distance == pytest.approx(d2, abs=1e-15)
    assert pts[3].distance == pytest.approx(d3, abs=1e-15)


def _capsule_surface(a: np.ndarray, b: np.ndarray, r: float, n: int = 160) -> np.ndarray:
    """Dense sample of a capsule surface (cylinder + two hemispheres)."""
    axis = (b - a) / np.linalg.norm(b - a)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    t = np.linspace(0.0, 1.0, n)
    ring = np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2
    cyl = (a + t[:, None, None] * (b - a) + r * ring[None]).reshape(-1, 3)
    ph = np.linspace(0.0, np.pi / 2, n // 2)
    caps = []
    for centre, sgn in ((a, -1.0), (b, 1.0)):
        dirs = (
            np.cos(ph)[:, None, None] * ring[None] + sgn * np.sin(ph)[:, None, None] * axis
        ).reshape(-1, 3)
        caps.append(centre + r * dirs)
    return np.vstack([cyl, *caps])


def test_capsule_clearance_matches_brute_force_surface_sampling() -> None:
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 12:
        q = rng.uniform(-np.pi, np.pi, 6)
        clear = capsule_clearance(q)
        o = kin.joint_origins(q)
        for link, (i, j) in ob.LINK_SEGMENT_ORIGINS.items():
            if clear[link] <= 0.01:
                continue  # separated shapes only: the sampled surface bound needs it
            surf = _capsule_surface(o[i], o[j], LINK_CAPSULE_RADIUS[link])
            brute = np.min(np.linalg.norm(surf - OBSTACLE_CENTRE, axis=1)) - OBSTACLE_RADIUS
            # Sampling spacing on the surface is <= 2 pi r / 160 and |b - a| / 160 (< 3 mm);
            # the sampled minimum over-estimates the exact one by well under 1 mm.
            assert clear[link] <= brute + 1e-12
            assert brute - clear[link] < 1e-3
            checked += 1


def test_capsule_clearance_validates_radii() -> None:
    q = np.zeros(6)
    with pytest.raises(ValueError, match="capsule_radius"):
        capsule_clearance(q, capsule_radius={2: 0.1})
    with pytest.raises(ValueError, match="capsule_radius"):
        capsule_clearance(q, capsule_radius={2: 0.1, 3: -1.0})
    with pytest.raises(ValueError, match="q"):
        capsule_clearance(np.zeros(5))
    with pytest.raises(ValueError, match="obstacle"):
        capsule_clearance(q, obstacle="sphere")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tool_length"):
        link_distances(q, tool_length=-1.0)


# --------------------------------------------------------------------------------------
# Cone-sphere criterion (method 3)
# --------------------------------------------------------------------------------------


def _cone_geometric(q: np.ndarray, link: int) -> float:
    """D_i = d^2 - r_d^2 - r_b^2 from the cone picture (3.99-3.101), independently."""
    o = kin.joint_origins(q)
    a, b = o[link], o[link + 1]
    length = np.linalg.norm(b - a)
    axis = (b - a) / length
    w = OBSTACLE_CENTRE - a
    foot = float(w @ axis)  # |O_i M_i| (signed)
    d2 = float(w @ w) - foot**2
    rd = CONE_END_RADIUS[link] * foot / length
    return d2 - rd**2 - OBSTACLE_RADIUS**2


@settings(max_examples=40, deadline=None)
@given(joint_vectors)
def test_cone_sphere_distance_matches_the_cone_construction(q) -> None:
    d = cone_sphere_distance(q)
    for link in (2, 3):
        assert d[link] == pytest.approx(_cone_geometric(q, link), abs=1e-12)


@pytest.mark.parametrize("clip", [False, True])
def test_cone_sphere_gradient_matches_central_differences(clip: bool) -> None:
    rng = np.random.default_rng(3)
    h = 1e-6
    for _ in range(40):
        q = rng.uniform(-np.pi, np.pi, 6)
        _, grad = cone_sphere_gradient(q, clip_to_segment=clip)
        for link in (2, 3):
            fd = np.zeros(6)
            for j in range(6):
                e = np.zeros(6)
                e[j] = h
                fd[j] = (
                    cone_sphere_distance(q + e, clip_to_segment=clip)[link]
                    - cone_sphere_distance(q - e, clip_to_segment=clip)[link]
                ) / (2 * h)
            # Central differences: truncation O(h^2 |D'''|) ~ 1e-12, rounding ~ 1e-16 / h:
            # 1e-8 m^2/rad absolute is 4 orders above both and far below |grad| ~ 0.1-1.
            np.testing.assert_allclose(grad[link], fd, atol=1e-8)
            # Joints beyond the link do not move it (thesis: 1-2 for D2, 1-3 for D3).
            assert np.all(grad[link][link:] == 0.0)


def test_clipped_cone_criterion_uses_the_end_points_beyond_the_ends() -> None:
    rng = np.random.default_rng(4)
    seen = set()
    for _ in range(300):
        q = rng.uniform(-np.pi, np.pi, 6)
        thesis = cone_sphere_distance(q)
        clipped = cone_sphere_distance(q, clip_to_segment=True)
        for link in (2, 3):
            lam = link_closest_points(q)[link].lam
            if 0.0 < lam < 1.0:
                assert clipped[link] == pytest.approx(thesis[link], abs=1e-12)
                seen.add("inside")
            else:
                # beyond an end the line distance is shorter than the end-point distance
                assert clipped[link] >= thesis[link] - 1e-12
                end = kin.joint_origins(q)[link if lam == 0.0 else link + 1]
                r = 0.0 if lam == 0.0 else CONE_END_RADIUS[link]
                d2 = float(np.sum((end - OBSTACLE_CENTRE) ** 2))
                assert clipped[link] == pytest.approx(d2 - r**2 - OBSTACLE_RADIUS**2, abs=1e-12)
                seen.add("outside")
    assert seen == {"inside", "outside"}
    with pytest.raises(ValueError, match="clip_to_segment"):
        cone_sphere_distance(np.zeros(6), clip_to_segment="yes")  # type: ignore[arg-type]


def test_cone_sphere_thesis_printed_gradient_3_110_is_wrong() -> None:
    """3.110 prints dD = d(|V|^2) - C0 d(P.V); 3.105 has the factor 2 (P.V): check which."""
    q = np.array([0.4, -0.8, 0.9, 0.0, 0.0, 0.0])
    _, grad = cone_sphere_gradient(q)
    o = kin.joint_origins(q)
    fr = kin.frames(q)
    a, b = o[3], o[4]
    p, v = b - a, OBSTACLE_CENTRE - a
    c0 = ob.cone_sphere_coefficient(float(np.linalg.norm(p)), CONE_END_RADIUS[3])
    printed = np.zeros(3)
    for j in range(3):
        z, oj = fr[j + 1, :3, 2], fr[j + 1, :3, 3]
        dv = -np.cross(z, a - oj)
        dp = np.cross(z, p)
        printed[j] = 2 * v @ dv - c0 * (dp @ v + p @ dv)
    assert not np.allclose(printed, grad[3][:3], atol=1e-3)


def test_cone_sphere_rejects_bad_parameters() -> None:
    q = np.zeros(6)
    with pytest.raises(ValueError, match="end_radius"):
        cone_sphere_distance(q, end_radius={2: 0.1})
    with pytest.raises(ValueError, match="sphere_radius"):
        cone_sphere_gradient(q, sphere_radius=-0.1)


# --------------------------------------------------------------------------------------
# Ellipsoids (method 2)
# --------------------------------------------------------------------------------------


def _sphere_dirs(th: np.ndarray, ph: np.ndarray) -> np.ndarray:
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)


def _surface(e: Ellipsoid, x: np.ndarray) -> np.ndarray:
    """Surface point(s) of ``e`` at spherical parameters x[..., 0] = theta, x[..., 1] = phi."""
    return e.centre + (_sphere_dirs(x[..., 0], x[..., 1]) * e.semi_axes) @ e.rotation.T


def _grid(n: int) -> np.ndarray:
    th, ph = np.meshgrid(np.linspace(0.0, np.pi, n), np.linspace(0.0, 2 * np.pi, 2 * n))
    return np.stack([th.ravel(), ph.ravel()], axis=1)


def _brute_point_ellipsoid(p: np.ndarray, e: Ellipsoid) -> float:
    """Min of |x - p| over the surface: dense (theta, phi) grid, then BFGS from the best."""
    g = _grid(60)
    best = g[np.argmin(np.sum((_surface(e, g) - p) ** 2, axis=1))]
    r = minimize(
        lambda x: float(np.sum((_surface(e, x) - p) ** 2)),
        best,
        method="BFGS",
        options={"gtol": 1e-13},
    )
    return math.sqrt(r.fun)


def _random_ellipsoid(rng: np.random.Generator) -> Ellipsoid:
    semi = rng.uniform(0.05, 0.5, 3)
    return Ellipsoid(rng.uniform(-0.5, 0.5, 3), 1.0 / semi**2, _random_rotation(rng))


def test_point_ellipsoid_distance_matches_scipy_minimisation() -> None:
    rng = np.random.default_rng(11)
    for _ in range(15):
        e = _random_ellipsoid(rng)
        p = rng.uniform(-1.5, 1.5, 3)
        if e.level(p) <= 1.05:
            continue
        res = point_ellipsoid_closest(p, e)
        # The closest point is on the surface and realises the distance.
        assert e.level(res.point) == pytest.approx(1.0, abs=1e-9)
        assert np.linalg.norm(res.point - p) == pytest.approx(res.distance, abs=1e-12)
        # Against BFGS on the surface parametrisation (converged to ~1e-8 m).
        assert res.distance == pytest.approx(_brute_point_ellipsoid(p, e), abs=1e-7)
        # The secular-equation root is the same multiplier (1e-12 relative).
        sec = point_ellipsoid_closest(p, e, method="secular")
        assert sec.multiplier == pytest.approx(res.multiplier, rel=1e-9, abs=1e-13)
        np.testing.assert_allclose(sec.point, res.point, atol=1e-10)
        assert res.multiplier < 0.0  # outside point: lambda_min < 0 (3.34)


def test_h0_smallest_real_eigenvalue_solves_the_secular_equation() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        a = 1.0 / rng.uniform(0.05, 0.5, 3) ** 2
        x0 = rng.uniform(-1.0, 1.0, 3)
        ev = np.linalg.eigvals(ellipsoid_h0_matrix(x0, a))
        lam = min(e.real for e in ev if abs(e.imag) < 1e-9)
        v = x0 / np.sqrt(a)
        # sum v_k^2 / (1/a_k - lambda)^2 = 1 (3.45) to rounding
        assert np.sum(v**2 / (1.0 / a - lam) ** 2) == pytest.approx(1.0, rel=1e-8)
        # With x~0 = A^(+1/2) x0 instead (a misreading of 3.42/3.60) the root is different.
        bad = min(
            e.real
            for e in np.linalg.eigvals(ellipsoid_h0_matrix(x0 * a, a))
            if abs(e.imag) < 1e-9
        )
        assert not math.isclose(bad, lam, rel_tol=1e-3)


def test_point_inside_ellipsoid_gives_negative_distance_to_nearest_surface_point() -> None:
    rng = np.random.default_rng(2)
    for _ in range(10):
        e = _random_ellipsoid(rng)
        p = e.centre + e.rotation @ (0.5 * e.semi_axes * rng.uniform(-1, 1, 3) / np.sqrt(3))
        res = point_ellipsoid_closest(p, e)
        assert res.distance < 0.0
        assert e.level(res.point) == pytest.approx(1.0, abs=1e-9)
        assert -res.distance == pytest.approx(_brute_point_ellipsoid(p, e), abs=1e-7)


def test_sphere_closest_point_is_the_radial_projection() -> None:
    s = Obstacle([0.1, 0.2, 0.3], 0.25).ellipsoid
    p = np.array([1.0, -0.5, 0.7])
    res = point_ellipsoid_closest(p, s)
    w = p - s.centre
    np.testing.assert_allclose(res.point, s.centre + 0.25 * w / np.linalg.norm(w), atol=1e-12)
    # lambda_min = r^2 - r |x0| (the thesis's 3.82-3.84 factor)
    assert res.multiplier == pytest.approx(0.25**2 - 0.25 * np.linalg.norm(w), rel=1e-10)


def _brute_pair(e1: Ellipsoid, e2: Ellipsoid) -> float:
    """True min distance between two separated ellipsoid surfaces: grids, then BFGS."""
    g = _grid(30)
    p1, p2 = _surface(e1, g), _surface(e2, g)
    d2 = np.sum(p1**2, 1)[:, None] + np.sum(p2**2, 1)[None] - 2 * p1 @ p2.T
    i, j = np.unravel_index(np.argmin(d2), d2.shape)

    def f(x: np.ndarray) -> float:
        return float(np.sum((_surface(e1, x[:2]) - _surface(e2, x[2:])) ** 2))

    r = minimize(f, np.concatenate([g[i], g[j]]), method="BFGS", options={"gtol": 1e-13})
    return math.sqrt(r.fun)


def test_pair_with_a_sphere_is_the_exact_minimum_distance() -> None:
    rng = np.random.default_rng(13)
    done = 0
    while done < 6:
        e = _random_ellipsoid(rng)
        s = Obstacle(rng.uniform(-1.2, 1.2, 3), rng.uniform(0.05, 0.2)).ellipsoid
        pair = ellipsoid_pair_critical_points(e, s)
        if pair.distance <= 0.02:
            continue
        assert e.level(pair.link_point) == pytest.approx(1.0, abs=1e-9)
        assert s.level(pair.obstacle_point) == pytest.approx(1.0, abs=1e-9)
        # Against a brute-force minimisation over both surfaces (converged to ~1e-8 m).
        assert pair.distance == pytest.approx(_brute_pair(e, s), abs=1e-6)
        done += 1


def test_pair_two_steps_are_an_upper_bound_for_a_general_obstacle_ellipsoid() -> None:
    rng = np.random.default_rng(17)
    done = 0
    gaps = []
    while done < 5:
        e1, e2 = _random_ellipsoid(rng), _random_ellipsoid(rng)
        e2 = Ellipsoid(e2.centre + rng.uniform(-1.5, 1.5, 3), e2.axes, e2.rotation)
        pair = ellipsoid_pair_critical_points(e1, e2)
        if pair.distance <= 0.05:
            continue
        # Each step is an exact point-ellipsoid problem ...
        step1 = point_ellipsoid_closest(e2.centre, e1)
        np.testing.assert_allclose(pair.link_point, step1.point, atol=1e-12)
        step2 = point_ellipsoid_closest(pair.link_point, e2)
        np.testing.assert_allclose(pair.obstacle_point, step2.point, atol=1e-12)
        # ... but the pair found is not, in general, the closest pair.
        true = _brute_pair(e1, e2)
        assert pair.distance >= true - 1e-7
        gaps.append(pair.distance - true)
        done += 1
    assert max(gaps) > 1e-4  # the two-step answer is strictly worse for some pairs


def test_link_ellipsoid_frame_and_printed_axes() -> None:
    q = np.array([0.3, -0.7, 0.5, 0.2, -0.4, 0.1])
    fr = kin.frames(q)
    o = fr[:, :3, 3]
    for link in (2, 3):
        e = link_ellipsoid(q, link)
        np.testing.assert_allclose(e.centre, 0.5 * (o[link] + o[link + 1]), atol=1e-12)
        seg = o[link + 1] - o[link]
        np.testing.assert_allclose(e.rotation[:, 0], seg / np.linalg.norm(seg), atol=1e-12)
        # z lies in the plane (link axis, joint axis) and is perpendicular to x
        z_joint = fr[link, :3, 2]
        assert e.rotation[:, 2] @ z_joint > 0.97
        np.testing.assert_allclose(e.rotation.T @ e.rotation, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(e.axes, THESIS_LINK_ELLIPSOID_AXES[link])
    with pytest.raises(ValueError, match="link"):
        link_ellipsoid(q, 4)


def test_printed_ellipsoids_versus_the_links() -> None:
    """Finding: Ae2 has the link-2 ends at its foci; Ae3 is too short for link 3."""
    semi2 = 1.0 / np.sqrt(THESIS_LINK_ELLIPSOID_AXES[2])
    semi3 = 1.0 / np.sqrt(THESIS_LINK_ELLIPSOID_AXES[3])
    assert math.sqrt(semi2[0] ** 2 - semi2[1] ** 2) == pytest.approx(0.4318 / 2, abs=1e-5)
    assert semi2[1] ** 2 / semi2[0] == pytest.approx(0.2435, abs=1e-5)  # r = d2
    ra, rb, _ = thesis_ellipsoid_semi_axes(0.4318, 0.2435, 0.01)
    assert (1 / ra**2, 1 / rb**2) == pytest.approx((7.3199, 11.1110), abs=2e-4)
    q = np.array([0.3, -0.7, 0.5, 0.0, 0.0, 0.0])
    o = kin.joint_origins(q)
    e2, e3 = link_ellipsoid(q, 2), link_ellipsoid(q, 3)
    assert e2.level(o[2]) < 1.0 and e2.level(o[3]) < 1.0  # link 2 inside its ellipsoid
    assert e3.level(o[3]) > 1.0 and e3.level(o[4]) > 1.0  # link 3 ends stick out
    assert semi3[0] < 0.5 * np.linalg.norm(o[4] - o[3])


def test_ellipsoid_validation() -> None:
    with pytest.raises(ValueError, match="axes"):
        Ellipsoid(np.zeros(3), [1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="rotation"):
        Ellipsoid(np.zeros(3), [1.0, 1.0, 1.0], 2 * np.eye(3))
    with pytest.raises(ValueError, match="centre"):
        Ellipsoid(np.zeros(2), [1.0, 1.0, 1.0])
    e = Ellipsoid(np.zeros(3), [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="method"):
        point_ellipsoid_closest(np.ones(3), e, method="newton")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="ellipsoid"):
        point_ellipsoid_closest(np.ones(3), "e")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="length"):
        thesis_ellipsoid_semi_axes(0.0, 0.1, 0.1)


def test_vectorised_link_clearances_equal_capsule_clearance_row_by_row() -> None:
    # Same closed forms (vectorised vs scalar floats): equal to rounding, 1e-12 m.
    from puma_gym.task.obstacle import link_clearances

    rng = np.random.default_rng(3)
    q = rng.uniform(-3.0, 3.0, (100, 6))
    centres = rng.uniform(-0.8, 0.8, (100, 3))
    radii = rng.uniform(0.02, 0.2, 100)
    got = link_clearances(q, centres, radii)
    want = np.array([[*capsule_clearance(q[i], Obstacle(centres[i], radii[i])).values()]
                     for i in range(100)])
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)
    one = link_clearances(q, centres[0], 0.1)  # one sphere for every row
    want1 = np.array([[*capsule_clearance(qi, Obstacle(centres[0], 0.1)).values()] for qi in q])
    np.testing.assert_allclose(one, want1, rtol=0.0, atol=1e-12)
