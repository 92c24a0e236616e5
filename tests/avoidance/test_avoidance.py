"""Tests of puma_gym.avoidance: factory, each method's law, repulsion and inactivity.

"Pushes the link away" is checked on a first-order step: for torque methods, one
forward-dynamics step of the torque alone (qdd = A(q)^-1 tau_s with the closed-form mass
matrix, or qdd = tau_s for a unit-inertia model where only that is guaranteed), for
method 3 one step of q along qs_dot; the method's own distance must grow.
"""

from __future__ import annotations

import numpy as np
import pytest

from puma_gym.avoidance import (
    AVOIDANCE_METHODS,
    RepulsiveForces,
    RepulsiveTorques,
    RepulsiveVelocity,
    avoidance_parameters,
    make_avoidance,
)
from puma_gym.avoidance.base import influence_gate
from puma_gym.robot import kinematics as kin
from puma_gym.robot.dynamics import mass_matrix
from puma_gym.robot.ik import null_space_projector
from puma_gym.task.obstacle import (
    Obstacle,
    cone_sphere_distance,
    ellipsoid_pair_critical_points,
    link_closest_points,
    link_distances,
    link_ellipsoid,
)

OBS = Obstacle()
NAMES = ("none", "repulsive_forces", "repulsive_torques", "repulsive_velocity")


def _sample(rng: np.random.Generator, n: int, accept) -> list[np.ndarray]:
    """n random configurations q (rad) satisfying accept(D2, D3)."""
    out: list[np.ndarray] = []
    for _ in range(200_000):  # a cap, so a too-rare condition fails instead of hanging
        if len(out) == n:
            break
        q = rng.uniform(-np.pi, np.pi, 6)
        if accept(*link_distances(q)):
            out.append(q)
    assert len(out) == n, "sampling condition too rare"
    return out


def _only(link: int, lo: float = 0.2, hi: float = 0.38):
    """Accept configurations with link ``link``'s distance in [lo, hi] m.

    (Link 2 close with link 3 beyond D0 essentially never happens with this obstacle, so the
    per-link tests switch the other link off through its gain instead.)
    """

    def accept(d2: float, d3: float) -> bool:
        return lo <= (d2 if link == 2 else d3) <= hi

    return accept


def _per_link(link: int, value: float) -> dict[int, float]:
    return {link: value, 5 - link: 0.0}


# --------------------------------------------------------------------------------------
# Factory and interface
# --------------------------------------------------------------------------------------


def test_registry_names_and_kinds() -> None:
    assert tuple(AVOIDANCE_METHODS) == NAMES
    kinds = {n: make_avoidance(n).kind for n in NAMES}
    assert kinds == {
        "none": "none",
        "repulsive_forces": "torque",
        "repulsive_torques": "torque",
        "repulsive_velocity": "velocity",
    }
    for n in NAMES:
        m = make_avoidance(n)
        assert m.name == n
        assert m.obstacle.radius == OBS.radius
        assert repr(m).startswith(type(m).__name__)


def test_unknown_name_lists_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match="repulsive_force'.*allowed: none, repulsive_forces"):
        make_avoidance("repulsive_force")


def test_misspelled_parameter_is_named_with_the_allowed_ones() -> None:
    with pytest.raises(ValueError, match=r"'nu2'.*allowed: nu, d0, distance_floor"):
        make_avoidance("repulsive_forces", nu2=20.0)
    with pytest.raises(ValueError, match=r"'reading_mode'.*reading"):
        make_avoidance("repulsive_torques", reading_mode="literal")
    with pytest.raises(ValueError, match=r"'xi'.*\(none\)"):
        make_avoidance("none", xi=1.0)
    assert "active_only_in_influence" in avoidance_parameters("repulsive_velocity")


@pytest.mark.parametrize(
    ("name", "params", "match"),
    [
        ("repulsive_forces", {"nu": -1.0}, "nu"),
        ("repulsive_forces", {"d0": {2: 0.4}}, "d0"),
        ("repulsive_forces", {"d0": 0.0}, "d0"),
        ("repulsive_torques", {"reading": "verbatim"}, "reading"),
        ("repulsive_torques", {"gate_width": -0.1}, "gate_width"),
        ("repulsive_torques", {"min_angle": 0.0}, "min_angle"),
        ("repulsive_torques", {"solver": "qr"}, "solver"),
        ("repulsive_torques", {"link_axes": {2: (1, 1, 1)}}, "link_axes"),
        ("repulsive_velocity", {"xi": np.nan}, "xi"),
        ("repulsive_velocity", {"rho": "0.3"}, "rho"),
        ("repulsive_velocity", {"max_speed": 0.0}, "max_speed"),
        ("repulsive_velocity", {"active_only_in_influence": "yes"}, "active_only_in_influence"),
    ],
)
def test_bad_parameter_values_are_rejected_naming_them(name, params, match) -> None:
    with pytest.raises(ValueError, match=match):
        make_avoidance(name, **params)


def test_bad_call_inputs() -> None:
    for n in NAMES:
        m = make_avoidance(n)
        with pytest.raises(ValueError, match="q"):
            m.torque(np.zeros(5), None)
        with pytest.raises(ValueError, match="J_task"):
            m.velocity(np.zeros(6), np.zeros((5, 5)))
    with pytest.raises(ValueError, match="obstacle"):
        make_avoidance("repulsive_forces", obstacle=(0, 0, 0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tool_length"):
        make_avoidance("repulsive_velocity", tool_length=-0.1)
    q = np.array([0.3, -0.5, 0.4, 0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match="rank"):
        make_avoidance("repulsive_velocity", active_only_in_influence=False).velocity(
            q, np.ones((2, 6))
        )


def test_calls_not_matching_the_kind_return_zeros() -> None:
    rng = np.random.default_rng(0)
    q = _sample(rng, 1, lambda d2, d3: min(d2, d3) < 0.3)[0]
    jac = kin.task_jacobian(q, "position")
    for n in ("repulsive_forces", "repulsive_torques"):
        m = make_avoidance(n)
        assert np.any(m.torque(q) != 0.0)
        assert np.all(m.velocity(q, jac) == 0.0)
    m = make_avoidance("repulsive_velocity")
    assert np.any(m.velocity(q, jac) != 0.0)
    assert np.all(m.torque(q) == 0.0)
    m = make_avoidance("none")
    assert np.all(m.torque(q) == 0.0) and np.all(m.velocity(q, jac) == 0.0)


# --------------------------------------------------------------------------------------
# Exactly inactive outside the influence zone
# --------------------------------------------------------------------------------------


def test_every_method_is_exactly_zero_outside_the_influence_zone() -> None:
    rng = np.random.default_rng(1)
    methods = [make_avoidance(n) for n in NAMES] + [
        make_avoidance("repulsive_torques", reading="literal"),
        make_avoidance("repulsive_torques", gate_width=0.0),
    ]
    for q in _sample(rng, 30, lambda d2, d3: min(d2, d3) >= 0.4):
        jac = kin.task_jacobian(q, "position")
        for m in methods:
            assert np.all(m.torque(q) == 0.0), m
            assert np.all(m.velocity(q, jac) == 0.0), m


def test_gate_is_continuous_and_exact() -> None:
    assert influence_gate(0.4, 0.4, 0.05) == 0.0
    assert influence_gate(0.41, 0.4, 0.05) == 0.0
    assert influence_gate(0.35, 0.4, 0.05) == 1.0
    assert influence_gate(0.375, 0.4, 0.05) == pytest.approx(0.5)
    assert influence_gate(0.4 - 1e-9, 0.4, 0.05) < 1e-14  # C1: quadratic start
    assert influence_gate(0.4 - 1e-9, 0.4, 0.0) == 1.0  # step


def test_torque_methods_switch_on_continuously_at_d0() -> None:
    """Where min(D2, D3) crosses D0, method 1 and (smooth-gated) method 2 vanish continuously.

    Bisection on the joint-space segment from a configuration inside the zone to one
    outside, down to a 1e-10 rad bracket; just inside, the torques must be tiny (method 1:
    nu (1/D - 1/D0) / D^2 ~ 1e-7 N; method 2: the C1 gate is ~1e-14 there).
    """
    rng = np.random.default_rng(2)
    inside = _sample(rng, 5, lambda d2, d3: min(d2, d3) < 0.35)
    outside = _sample(rng, 5, lambda d2, d3: min(d2, d3) > 0.45)
    m1, m2 = make_avoidance("repulsive_forces"), make_avoidance("repulsive_torques")
    for q_in, q_out in zip(inside, outside, strict=True):
        lo, hi = 0.0, 1.0  # f(lo) < 0 <= f(hi) with f = min(D) - D0 on the segment
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            if min(link_distances(q_in + mid * (q_out - q_in))) < 0.4:
                lo = mid
            else:
                hi = mid
            if (hi - lo) * np.linalg.norm(q_out - q_in) < 1e-10:
                break
        q_lo, q_hi = q_in + lo * (q_out - q_in), q_in + hi * (q_out - q_in)
        for m in (m1, m2):
            assert np.all(m.torque(q_hi) == 0.0)
            assert np.max(np.abs(m.torque(q_lo))) < 1e-5, m


# --------------------------------------------------------------------------------------
# Method 1: repulsive forces
# --------------------------------------------------------------------------------------


def test_forces_match_the_khatib_law_with_the_point_jacobian() -> None:
    rng = np.random.default_rng(3)
    m = RepulsiveForces()
    for q in _sample(rng, 15, lambda d2, d3: min(d2, d3) < 0.4):
        expected = np.zeros(6)
        for link, seg in link_closest_points(q).items():
            d = seg.distance
            if d >= 0.4:
                continue
            nu = {2: 20.0, 3: 8.0}[link]
            f = nu * (1 / d - 1 / 0.4) / d**2 * (seg.point - OBS.centre) / d
            expected += kin.point_jacobian(q, link, seg.point).T @ f
        np.testing.assert_allclose(m.torque(q), expected, rtol=1e-12, atol=1e-12)


def _khatib_potential(q: np.ndarray) -> float:
    u = 0.0
    for nu, d in zip((20.0, 8.0), link_distances(q), strict=True):
        if d < 0.4:
            u += 0.5 * nu * (1 / d - 1 / 0.4) ** 2
    return u


@pytest.mark.parametrize("link", [2, 3])
def test_forces_push_the_link_away_through_the_dynamics(link: int) -> None:
    rng = np.random.default_rng(10 + link)
    m = RepulsiveForces(nu=_per_link(link, {2: 20.0, 3: 8.0}[link]))
    k = link - 2
    for q in _sample(rng, 20, _only(link)):
        tau = m.torque(q)
        qdd = np.linalg.solve(mass_matrix(q), tau)  # the torque alone, from rest
        q_next = q + 0.5 * qdd * 1e-3**2  # one 1 ms step
        assert link_distances(q_next)[k] > link_distances(q)[k]


def test_forces_decrease_the_khatib_potential_when_both_links_are_close() -> None:
    """tau_s = -grad U: a dynamics step lowers U = sum 1/2 nu (1/D - 1/D0)^2 (both links)."""
    rng = np.random.default_rng(4)
    m = RepulsiveForces()
    for q in _sample(rng, 20, lambda d2, d3: max(d2, d3) < 0.38):
        qdd = np.linalg.solve(mass_matrix(q), m.torque(q))
        assert _khatib_potential(q + 0.5 * qdd * 1e-6) < _khatib_potential(q)


# --------------------------------------------------------------------------------------
# Method 2: repulsive torques
# --------------------------------------------------------------------------------------


def test_torque_diagnostics_equal_the_public_ellipsoid_functions() -> None:
    rng = np.random.default_rng(5)
    for solver in ("eigen", "secular"):
        m = RepulsiveTorques(solver=solver)
        for q in _sample(rng, 8, lambda d2, d3: min(d2, d3) < 0.4):
            terms = m.terms(q)
            for k, link in enumerate((2, 3)):
                pair = ellipsoid_pair_critical_points(link_ellipsoid(q, link), OBS.ellipsoid)
                np.testing.assert_allclose(terms["link_point"][k], pair.link_point, atol=1e-10)
                np.testing.assert_allclose(
                    terms["obstacle_point"][k], pair.obstacle_point, atol=1e-10
                )
                assert terms["clearance"][k] == pytest.approx(pair.distance, abs=1e-10)


def test_consistent_torque_matches_an_independent_formula() -> None:
    """tau_j = -k g (u_j . n) / max(dphi, dphi_min), u_j from kinematics.point_jacobian."""
    rng = np.random.default_rng(15)
    m = RepulsiveTorques()
    checked = 0
    for q in _sample(rng, 10, lambda d2, d3: max(d2, d3) < 0.34):
        terms = m.terms(q)
        o = kin.joint_origins(q)
        expected = np.zeros(6)
        for k, link in enumerate((2, 3)):
            il, ib = terms["link_point"][k], terms["obstacle_point"][k]
            if terms["clearance"][k] <= 0.0:
                continue
            n = (ib - il) / np.linalg.norm(ib - il)
            a, b = il - o[link], ib - o[link]
            dphi = np.arccos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1))
            jac = kin.point_jacobian(q, link, il)
            for j in range(link):
                u = jac[:, j] / np.linalg.norm(jac[:, j])
                expected[j] -= m.gain[link] * (u @ n) / max(dphi, m.min_angle)
        if np.all(terms["clearance"] > 0.0):
            # arccos vs atan2 margins: agree to ~1e-8 relative for these angles
            np.testing.assert_allclose(m.torque(q), expected, rtol=1e-6, atol=1e-9)
            checked += 1
    assert checked >= 5


def test_default_gains_follow_their_calibration() -> None:
    """k_i stays within the quartiles of the stated criterion (fewer samples than the docs)."""
    from puma_gym.avoidance.repulsive_torques import TORQUE_GAIN, gain_calibration
    from puma_gym.avoidance.repulsive_velocity import SELF_MOTION_GAIN, speed_calibration

    for link in (2, 3):
        cal = gain_calibration(link, samples=120)
        assert cal["q25"] <= TORQUE_GAIN[link] <= cal["q75"]
    speed = speed_calibration(samples=120)["median"] * SELF_MOTION_GAIN
    assert 0.15 <= speed <= 0.6  # the stated target is 0.3 rad/s


def _ellipsoid_clearance(q: np.ndarray, link: int) -> float:
    return ellipsoid_pair_critical_points(link_ellipsoid(q, link), OBS.ellipsoid).distance


@pytest.mark.parametrize("model", ["unit_inertia", "mass_matrix"])
@pytest.mark.parametrize("link", [2, 3])
def test_consistent_torques_push_the_link_ellipsoid_away(link: int, model: str) -> None:
    """A step of qdd = M^-1 tau moves the critical point along -n: the clearance grows.

    With unit inertia this is exact to first order (d clearance = eps sum_j |w_j|
    (u_j . n)^2 >= 0); with the closed-form mass matrix the coupling could tilt it, and it
    is checked on these samples (it held on 300 of 300 random samples per link).
    """
    rng = np.random.default_rng(20 + link)
    m = RepulsiveTorques(gain=_per_link(link, 9.0))
    k = link - 2
    tested = 0
    for q in _sample(rng, 60, _only(link, 0.2, 0.38)):
        if m.terms(q)["clearance"][k] <= 1e-3:
            continue  # separated pairs only (the overlap branch is tested below)
        tau = m.torque(q)
        assert np.any(tau != 0.0)
        qdd = tau if model == "unit_inertia" else np.linalg.solve(mass_matrix(q), tau)
        q_next = q + 1e-6 * qdd
        assert _ellipsoid_clearance(q_next, link) > _ellipsoid_clearance(q, link)
        tested += 1
    assert tested >= 5


def test_consistent_torques_push_apart_overlapping_ellipsoids() -> None:
    """Overlap: n is the outward normal and the margin saturates at k / dphi_min."""
    rng = np.random.default_rng(6)
    m = RepulsiveTorques(gain=_per_link(2, 9.0))
    tested = 0
    for q in _sample(rng, 1500, _only(2, 0.15, 0.33)):
        terms = m.terms(q)
        if terms["clearance"][0] >= -1e-3:
            continue
        assert terms["margin"][0] == 0.0
        tau = m.torque(q)
        assert np.max(np.abs(tau)) <= m.gain[2] / m.min_angle + 1e-9
        q_next = q + 1e-6 * tau
        assert _ellipsoid_clearance(q_next, 2) > terms["clearance"][0]
        tested += 1
        if tested >= 5:
            break
    assert tested >= 5


def test_literal_reading_acts_on_joint_i_only_and_can_pull_toward_the_obstacle() -> None:
    """Finding: the printed u_r (3.88) is not in the plane of rotation; its sign is arbitrary."""
    rng = np.random.default_rng(7)
    m = RepulsiveTorques(reading="literal", gain=_per_link(3, 1.0))
    toward = 0
    for q in _sample(rng, 60, _only(3, 0.25, 0.38)):
        tau = m.torque(q)
        assert np.all(tau[[0, 1, 3, 4, 5]] == 0.0)  # only joint 3 for link 3
        if m.terms(q)["clearance"][1] > 1e-3 and tau[2] != 0.0:
            if _ellipsoid_clearance(q + 1e-6 * tau, 3) < _ellipsoid_clearance(q, 3):
                toward += 1
    assert toward >= 1


# --------------------------------------------------------------------------------------
# Method 3: repulsive velocity
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("clip", [False, True])
def test_velocity_gradient_matches_finite_differences_of_h(clip: bool) -> None:
    rng = np.random.default_rng(8)
    m = RepulsiveVelocity(active_only_in_influence=False, clip_to_segment=clip)
    h = 1e-6
    for q in _sample(rng, 10, lambda d2, d3: min(d2, d3) < 0.4):
        if min(cone_sphere_distance(q).values()) < 0.01:
            continue  # keep away from the floor of D (kink)
        fd = np.array(
            [(m.criterion(q + h * e) - m.criterion(q - h * e)) / (2 * h) for e in np.eye(6)]
        )
        # |grad h| ~ 1-100; central differences good to ~1e-6 relative here.
        np.testing.assert_allclose(m.gradient(q), fd, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("task", ["thesis", "vertical_free", "position"])
def test_self_motion_stays_in_the_null_space(task: str) -> None:
    rng = np.random.default_rng(9)
    m = RepulsiveVelocity()
    for q in _sample(rng, 10, lambda d2, d3: min(d2, d3) < 0.35):
        jac = kin.task_jacobian(q, task)
        qs = m.velocity(q, jac)
        # |J| ~ 1, |qs| <= max_speed: J qs is rounding only.
        assert np.linalg.norm(jac @ qs) < 1e-10
        np.testing.assert_allclose(null_space_projector(jac) @ qs, qs, atol=1e-10)
        assert np.linalg.norm(qs) <= m.max_speed + 1e-12


def test_thesis_task_self_motion_cannot_move_links_2_and_3() -> None:
    """SPEC section 3 finding: under the stated 5-D task, the null space is joint 6 alone."""
    rng = np.random.default_rng(10)
    m = RepulsiveVelocity(energy_term=False)
    for q in _sample(rng, 10, lambda d2, d3: min(d2, d3) < 0.35):
        qs = m.velocity(q, kin.task_jacobian(q, "thesis"))
        assert np.all(np.abs(qs[:3]) < 1e-9)


@pytest.mark.parametrize("link", [2, 3])
def test_self_motion_pushes_the_link_away(link: int) -> None:
    """q moved along qs_dot (position task, 3 redundant DOF): the cone criterion D_i grows."""
    rng = np.random.default_rng(30 + link)
    m = RepulsiveVelocity(energy_term=False, rho=_per_link(link, 0.3))
    tested = 0
    for q in _sample(rng, 40, _only(link, 0.25, 0.34)):
        if cone_sphere_distance(q)[link] < 2 * m.distance_floor:
            continue
        qs = m.velocity(q, kin.task_jacobian(q, "position"))
        if np.linalg.norm(qs) < 1e-9:
            continue  # this configuration's null space cannot move the link
        q_next = q + 1e-5 * qs
        assert cone_sphere_distance(q_next)[link] > cone_sphere_distance(q)[link]
        tested += 1
    assert tested >= 10


def test_velocity_follows_minus_projected_gradient() -> None:
    rng = np.random.default_rng(11)
    m = RepulsiveVelocity(max_speed=1e6)
    for q in _sample(rng, 5, lambda d2, d3: min(d2, d3) < 0.34):
        jac = kin.task_jacobian(q, "vertical_free")
        expected = m.xi * null_space_projector(jac) @ -m.gradient(q)
        np.testing.assert_allclose(m.velocity(q, jac), expected, rtol=1e-12, atol=1e-12)


def test_active_only_in_influence_false_keeps_the_energy_term_everywhere() -> None:
    rng = np.random.default_rng(12)
    q = _sample(rng, 1, lambda d2, d3: min(d2, d3) > 0.5)[0]
    jac = kin.task_jacobian(q, "position")
    always = RepulsiveVelocity(active_only_in_influence=False, max_speed=1e6)
    expected = always.xi * null_space_projector(jac) @ -always.gradient(q)
    np.testing.assert_allclose(always.velocity(q, jac), expected, atol=1e-12)
    assert np.linalg.norm(always.velocity(q, jac)) > 0.0
    assert np.all(RepulsiveVelocity().velocity(q, jac) == 0.0)
