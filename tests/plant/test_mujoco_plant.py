"""Tests of the MuJoCo plant and its MJCF (puma_gym/assets): the numbers in the XML equal
puma_gym.robot.params, poses equal the modified-DH FK, friction/payload are applied exactly,
energy is conserved, runs are deterministic, clearance is right, divergence is handled and
bad inputs are rejected. Model-vs-model agreement lives in test_model_agreement.py."""

from __future__ import annotations

import math
from importlib import resources

import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray

from puma_gym.plant.base import Plant, PlantDiverged
from puma_gym.plant.mujoco_plant import (
    CAPSULE_GEOMS,
    LINK_BODIES,
    MujocoPlant,
    load_model,
    scene_path,
)
from puma_gym.robot import dynamics as dyn
from puma_gym.robot import params as P
from puma_gym.robot.kinematics import frames, joint_origins

Vec = NDArray[np.float64]
Q_HOME = np.array([0.0, -0.6, 2.4, 0.0, 1.3, 0.0])
# Same math on both sides (one 4x4 product chain per frame): only rounding differs. Measured
# max error 2e-15 m / 2e-15 on 2000 random q; 1e-12 leaves room for other BLAS/platforms.
FK_TOL = 1e-12


def _random_q(rng: np.random.Generator, n: int) -> Vec:
    return rng.uniform(-math.pi, math.pi, size=(n, 6))


def _warnings(data: mujoco.MjData) -> dict[str, int]:
    return {
        w.name: int(data.warning[int(w)].number)
        for w in mujoco.mjtWarning.__members__.values()
        if w != mujoco.mjtWarning.mjNWARNING and data.warning[int(w)].number
    }


def _friction_law(qd: Vec) -> Vec:
    """SPEC section 2 friction, written out independently of the plant and of dynamics.py."""
    f = np.zeros(6)
    for i in range(6):
        if qd[i] > 0:
            f[i] = P.FRICTION_COULOMB_POS[i] + P.FRICTION_VISCOUS_POS[i] * qd[i]
        elif qd[i] < 0:
            f[i] = P.FRICTION_COULOMB_NEG[i] + P.FRICTION_VISCOUS_NEG[i] * qd[i]
    return f


def _segment_point_distance(a: Vec, b: Vec, p: Vec) -> float:
    ab = b - a
    lam = float(np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0))
    return float(np.linalg.norm(a + lam * ab - p))


def _numpy_clearance(q: Vec, centre: Vec, radius: float) -> dict[int, float]:
    o = joint_origins(q)
    return {
        2: _segment_point_distance(o[2], o[3], centre) - P.LINK_CAPSULE_RADIUS[2] - radius,
        3: _segment_point_distance(o[3], o[4], centre) - P.LINK_CAPSULE_RADIUS[3] - radius,
    }


# ------------------------------------------------------------------ the MJCF itself
@pytest.mark.parametrize("name", ["scene.xml", "puma560.xml"])
def test_model_loads_and_steps_without_warnings(name: str) -> None:
    """Menagerie practice: load and step every model, fail on any MuJoCo warning."""
    with resources.as_file(scene_path()) as scene:
        model = mujoco.MjModel.from_xml_path(str(scene.with_name(name)))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.ctrl[:] = 0.5 * P.TORQUE_LIMITS * np.array([0.1, 1.0, 0.5, 0.1, 0.1, 0.1])
    mujoco.mj_step(model, data, 1000)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    assert _warnings(data) == {}


def test_home_keyframe() -> None:
    model = load_model()
    np.testing.assert_array_equal(model.key("home").qpos, Q_HOME)


def test_kinematic_tree_is_the_mdh_table() -> None:
    """body i: pos = (a_{i-1}, -sin(alpha_{i-1}) d_i, cos(alpha_{i-1}) d_i), quat = Rx(alpha)."""
    model = load_model()
    for i, name in enumerate(LINK_BODIES):
        b = model.body(name)
        alpha, a, d = P.MDH_ALPHA_PREV[i], P.MDH_A_PREV[i], P.MDH_D[i]
        np.testing.assert_allclose(
            b.pos, [a, -math.sin(alpha) * d, math.cos(alpha) * d], rtol=0, atol=1e-15
        )
        np.testing.assert_allclose(
            b.quat, [math.cos(alpha / 2), math.sin(alpha / 2), 0, 0], rtol=0, atol=1e-15
        )
        j = model.joint(f"j{i + 1}")
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.jnt_bodyid[j.id] == b.id
        np.testing.assert_array_equal(j.axis, [0, 0, 1])
        np.testing.assert_array_equal(j.pos, [0, 0, 0])
        assert model.jnt_qposadr[j.id] == i  # qpos[i] is thesis q_{i+1}
    # nothing that alters the thesis dynamics: no limits, springs, damping, dry friction
    assert not model.jnt_limited.any()
    assert not model.jnt_stiffness.any()
    assert not model.dof_damping.any()
    assert not model.dof_frictionloss.any()


def test_inertial_data_are_armstrong_link_data() -> None:
    model = load_model()
    for i, name in enumerate(LINK_BODIES):
        b = model.body(name)
        np.testing.assert_allclose(b.ipos, P.LINK_COM[i], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(b.iquat, [1, 0, 0, 0])  # principal axes = link axes
        if i == 0:
            # link 1: token mass on its axis, Ixx = Iyy = Izz/2 (README); only Izz matters
            assert b.mass[0] == pytest.approx(1e-3, abs=1e-15)
            assert b.inertia[2] == P.LINK_INERTIA_DIAG[0][2]
        else:
            assert b.mass[0] == P.LINK_MASS[i]
            np.testing.assert_allclose(b.inertia, P.LINK_INERTIA_DIAG[i], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(model.dof_armature, P.MOTOR_INERTIA)
    payload = model.body("payload")
    assert payload.mass[0] == 0.0 and not payload.inertia.any()  # adds no inertia


def test_actuators_are_torque_motors_with_thesis_limits() -> None:
    model = load_model()
    assert model.nu == 6
    for i in range(6):
        assert model.actuator_trntype[i] == mujoco.mjtTrn.mjTRN_JOINT
        assert model.actuator_trnid[i, 0] == model.joint(f"j{i + 1}").id
        np.testing.assert_array_equal(model.actuator_gear[i], [1, 0, 0, 0, 0, 0])
        assert model.actuator_ctrllimited[i]
        np.testing.assert_array_equal(
            model.actuator_ctrlrange[i], [-P.TORQUE_LIMITS[i], P.TORQUE_LIMITS[i]]
        )
        assert model.actuator_biastype[i] == mujoco.mjtBias.mjBIAS_NONE


def test_options_geometry_and_obstacle_equal_params() -> None:
    model = load_model()
    assert model.opt.timestep == 1e-3
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    np.testing.assert_array_equal(model.opt.gravity, [0, 0, -P.GRAVITY])
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_AUTORESET
    # no geom can ever collide physically (distance queries and rendering only)
    assert not model.geom_contype.any() and not model.geom_conaffinity.any()
    for link, gname in CAPSULE_GEOMS.items():
        g = model.geom(gname)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE
        assert g.size[0] == P.LINK_CAPSULE_RADIUS[link]
        assert model.geom_bodyid[g.id] == model.body(f"link{link}").id
    obstacle = model.geom("obstacle")
    assert obstacle.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE
    assert obstacle.size[0] == P.OBSTACLE_RADIUS
    body = model.body("obstacle_body")
    assert model.body_mocapid[body.id] >= 0
    np.testing.assert_array_equal(body.pos, P.OBSTACLE_CENTRE)
    tool = model.site("tool")
    assert model.site_bodyid[tool.id] == model.body("link6").id
    np.testing.assert_array_equal(tool.pos, [0, 0, P.DEFAULT_TOOL_LENGTH])
    np.testing.assert_array_equal(model.body("payload").pos, [0, 0, P.DEFAULT_TOOL_LENGTH])
    assert model.camera("overview").id >= 0


# ------------------------------------------------------------------ kinematics
@pytest.mark.parametrize("tool_length", [P.DEFAULT_TOOL_LENGTH, 0.25])
def test_body_and_site_poses_equal_mdh_frames(tool_length: float) -> None:
    plant = MujocoPlant(tool_length=tool_length)
    m, d = plant.model, plant.data
    site = m.site("tool").id
    payload = m.body("payload").id
    rng = np.random.default_rng(0)
    for q in _random_q(rng, 50):
        plant.reset(q)
        fr = frames(q, tool_length)
        for i, name in enumerate(LINK_BODIES):
            b = m.body(name).id
            np.testing.assert_allclose(d.xpos[b], fr[i + 1, :3, 3], rtol=0, atol=FK_TOL)
            np.testing.assert_allclose(
                d.xmat[b].reshape(3, 3), fr[i + 1, :3, :3], rtol=0, atol=FK_TOL
            )
        np.testing.assert_allclose(d.site_xpos[site], fr[7, :3, 3], rtol=0, atol=FK_TOL)
        np.testing.assert_allclose(
            d.site_xmat[site].reshape(3, 3), fr[7, :3, :3], rtol=0, atol=FK_TOL
        )
        # the payload force acts at the tool point (its inertial frame)
        np.testing.assert_allclose(d.xipos[payload], fr[7, :3, 3], rtol=0, atol=FK_TOL)
        np.testing.assert_array_equal(plant.q, q)


def test_capsules_lie_on_the_thesis_link_segments() -> None:
    """Capsule of link 2 spans O2 -> O3 and link 3 spans O3 -> O4 (SPEC section 5)."""
    plant = MujocoPlant()
    m, d = plant.model, plant.data
    rng = np.random.default_rng(1)
    for q in _random_q(rng, 20):
        plant.reset(q)
        o = joint_origins(q)
        for link, (i, j) in {2: (2, 3), 3: (3, 4)}.items():
            g = m.geom(CAPSULE_GEOMS[link]).id
            axis = d.geom_xmat[g].reshape(3, 3)[:, 2]
            half = m.geom_size[g, 1]
            ends = sorted(
                [d.geom_xpos[g] - half * axis, d.geom_xpos[g] + half * axis],
                key=lambda p, oi=o[i]: float(np.linalg.norm(p - oi)),
            )
            np.testing.assert_allclose(ends[0], o[i], rtol=0, atol=FK_TOL)
            np.testing.assert_allclose(ends[1], o[j], rtol=0, atol=FK_TOL)


# ------------------------------------------------------------------ plant contract
def test_is_a_plant_with_contract_attributes() -> None:
    plant = MujocoPlant(dt=2e-3, payload=310.0, tool_length=0.1, friction=False)
    assert isinstance(plant, Plant)
    assert plant.backend == "mujoco"
    assert isinstance(plant.model, mujoco.MjModel) and isinstance(plant.data, mujoco.MjData)
    assert (plant.dt, plant.payload, plant.tool_length, plant.friction) == (2e-3, 310.0, 0.1, False)
    assert plant.model.opt.timestep == 2e-3
    assert plant.diverged is False
    plant.reset(Q_HOME)
    assert plant.t == 0.0
    np.testing.assert_array_equal(plant.q, Q_HOME)
    np.testing.assert_array_equal(plant.qd, np.zeros(6))
    q = plant.q
    q[0] = 99.0  # properties are copies
    assert plant.q[0] == Q_HOME[0]
    for _ in range(5):
        plant.step(np.zeros(6))
    assert plant.t == 5 * 2e-3
    plant.reset(Q_HOME, np.ones(6))
    assert plant.t == 0.0
    np.testing.assert_array_equal(plant.qd, np.ones(6))


def test_torque_goes_to_ctrl_and_is_clamped_at_the_limits() -> None:
    plant = MujocoPlant(friction=False)
    plant.reset(Q_HOME)
    tau = np.array([1.0, -2.0, 3.0, -0.4, 0.5, -0.6])
    plant.step(tau)
    np.testing.assert_array_equal(plant.data.ctrl, tau)
    np.testing.assert_array_equal(plant.data.actuator_force, tau)
    plant.step(3.0 * P.TORQUE_LIMITS)  # beyond the limits: MuJoCo clamps (documented)
    np.testing.assert_array_equal(plant.data.actuator_force, P.TORQUE_LIMITS)


def test_friction_applied_equals_the_thesis_law() -> None:
    """qfrc_applied = -F(qd at the start of the step), asymmetric, exactly 0 at qd = 0."""
    plant = MujocoPlant(friction=True)
    qd0 = np.array([0.7, -0.4, 0.0, 0.3, -0.2, 0.1])
    plant.reset(Q_HOME, qd0)
    plant.step(np.zeros(6))
    expected = _friction_law(qd0)
    # same float operations (c + k * qd): equal to the last bit
    np.testing.assert_array_equal(plant.data.qfrc_applied, -expected)
    np.testing.assert_allclose(expected, dyn.friction_torque(qd0), rtol=0, atol=1e-12)
    assert expected[0] == 8.43 + 4.94 * 0.7 and expected[1] == -11.34 + 8.53 * -0.4
    assert expected[2] == 0.0  # at rest: no friction (no stiction model)
    # next step uses the new velocity
    qd1 = plant.qd
    np.testing.assert_allclose(plant.friction_torque(), _friction_law(qd1), rtol=0, atol=0)
    plant.step(np.zeros(6))
    np.testing.assert_array_equal(plant.data.qfrc_applied, -_friction_law(qd1))
    # off: no applied force at all
    plant.friction = False
    assert not plant.data.qfrc_applied.any()
    plant.step(np.zeros(6))
    assert not plant.data.qfrc_applied.any()


def test_optional_wrist_friction_matches_the_closed_form_option() -> None:
    plant = MujocoPlant(wrist_friction=True)
    qd0 = np.array([0.7, -0.4, 0.2, 0.3, -0.2, 0.0])
    plant.reset(Q_HOME, qd0)
    plant.step(np.zeros(6))
    want = dyn.friction_torque(qd0, wrist=True)
    assert np.all(want[3:5] != 0.0)
    np.testing.assert_allclose(plant.data.qfrc_applied, -want, rtol=0, atol=1e-12)


@pytest.mark.parametrize("tool_length", [P.DEFAULT_TOOL_LENGTH, 0.3])
def test_payload_torque_is_jv_transpose_of_the_weight(tool_length: float) -> None:
    """xfrc_applied on the payload body gives exactly Jv^T (0, 0, -W) (mj_jacSite at the tool).

    Torques are up to ~300 N m; measured error 6e-14 N m (vs mj_jacSite) and 2e-13 N m (vs
    the closed-form payload torque, pure kinematics): 1e-9 N m is rounding plus margin.
    """
    weight = 310.0
    loaded = MujocoPlant(payload=weight, tool_length=tool_length, friction=False)
    empty = MujocoPlant(payload=0.0, tool_length=tool_length, friction=False)
    site = loaded.model.site("tool").id
    jacp = np.zeros((3, 6))
    rng = np.random.default_rng(2)
    for q in _random_q(rng, 20):
        loaded.reset(q)
        empty.reset(q)
        tau_load = loaded.data.qfrc_smooth - empty.data.qfrc_smooth
        mujoco.mj_jacSite(loaded.model, loaded.data, jacp, None, site)
        np.testing.assert_allclose(tau_load, jacp.T @ [0, 0, -weight], rtol=0, atol=1e-9)
        # and the closed-form holding torque is its opposite (pure kinematics: exact)
        np.testing.assert_allclose(
            tau_load, -dyn.payload_torque(q, weight, tool_length), rtol=0, atol=1e-9
        )
        # a weight, not a mass: the inertia is unchanged
        m_loaded, m_empty = np.zeros((6, 6)), np.zeros((6, 6))
        mujoco.mj_fullM(loaded.model, loaded.data, m_loaded)
        mujoco.mj_fullM(empty.model, empty.data, m_empty)
        np.testing.assert_array_equal(m_loaded, m_empty)


def test_payload_and_tool_length_can_be_changed_live() -> None:
    plant = MujocoPlant(payload=0.0)
    plant.payload = 250.0
    assert plant.data.xfrc_applied[plant.model.body("payload").id, 2] == -250.0
    plant.reset(Q_HOME)  # mj_resetData clears xfrc_applied: the plant re-applies it
    assert plant.data.xfrc_applied[plant.model.body("payload").id, 2] == -250.0
    plant.tool_length = 0.2
    plant.reset(Q_HOME)
    np.testing.assert_allclose(
        plant.data.site_xpos[plant.model.site("tool").id], frames(Q_HOME, 0.2)[7, :3, 3],
        rtol=0, atol=FK_TOL,
    )


def test_energy_is_conserved_without_friction_payload_or_torque() -> None:
    """8 s of free, fast (up to ~6 rad/s) motion under gravity: E = T + V constant.

    Measured drift with RK4 at 1 ms: max |E - E0| = 6e-11 J (E0 = 23.5 J, kinetic up to
    ~40 J); implicitfast would drift 0.12 J on the same run. Bound 1e-8 J: 150x margin, still
    ~1e7 times smaller than what a wrong integrator/applied force would give.
    """
    plant = MujocoPlant(friction=False, payload=0.0)
    m, d = plant.model, plant.data
    q0 = np.array([0.3, -0.6, 2.4, 0.5, 1.3, 0.2])
    qd0 = np.array([1.0, -0.5, 0.8, 2.0, -1.5, 3.0])
    plant.reset(q0, qd0)
    mass_matrix = np.zeros((6, 6))

    def energy() -> float:
        plant.forward()
        mujoco.mj_fullM(m, d, mass_matrix)
        kinetic = 0.5 * plant.qd @ mass_matrix @ plant.qd
        potential = P.GRAVITY * float(m.body_mass @ d.xipos[:, 2])
        return float(kinetic + potential)

    e0 = energy()
    drift = 0.0
    zero = np.zeros(6)
    for k in range(8000):
        plant.step(zero)
        if k % 200 == 199:
            drift = max(drift, abs(energy() - e0))
    assert plant.t == pytest.approx(8.0, abs=1e-12)
    assert np.abs(plant.q - q0).max() > 1.0  # it really moved
    assert drift < 1e-8


def test_two_runs_are_bitwise_identical() -> None:
    """Same inputs, same trajectory to the bit; querying clearance does not perturb it."""
    rng = np.random.default_rng(3)
    taus = rng.uniform(-0.3, 0.3, size=(1500, 6)) * P.TORQUE_LIMITS
    runs = []
    for query in (False, True):
        plant = MujocoPlant(payload=310.0, friction=True)
        plant.reset(Q_HOME, np.array([0.1, -0.2, 0.3, 0.0, 0.1, -0.1]))
        qs = []
        for tau in taus:
            plant.step(tau)
            if query:
                plant.clearance()
                plant.forward()
            qs.append(np.concatenate([plant.q, plant.qd]))
        runs.append(np.array(qs))
    assert np.array_equal(runs[0], runs[1])


# ------------------------------------------------------------------ obstacle clearance
# mj_geomDistance (sphere-capsule is analytic) vs segment-point distance minus radii:
# rounding only, measured max 4e-16 m on 2000 random q.
CLEARANCE_TOL = 1e-12


def test_clearance_equals_numpy_capsule_sphere_distance() -> None:
    plant = MujocoPlant()
    rng = np.random.default_rng(4)
    centre, radius = P.OBSTACLE_CENTRE, P.OBSTACLE_RADIUS
    assert plant.obstacle_radius == radius
    np.testing.assert_array_equal(plant.obstacle_centre, centre)
    assert plant.capsule_radius == P.LINK_CAPSULE_RADIUS
    for q in _random_q(rng, 100):
        plant.reset(q)
        got, want = plant.clearance(), _numpy_clearance(q, centre, radius)
        assert got.keys() == {2, 3}
        for link in (2, 3):
            assert got[link] == pytest.approx(want[link], abs=CLEARANCE_TOL)


@pytest.mark.parametrize("integrator", ["RK4", "Euler"])
def test_clearance_after_a_step_uses_the_current_state(integrator: str) -> None:
    """mj_step leaves data poses from inside the step (a full step stale under Euler, 1e-10 m
    under RK4); clearance() must refresh them before measuring."""
    plant = MujocoPlant(integrator=integrator)
    plant.reset(Q_HOME, np.array([1.0, 1.0, -1.0, 0.0, 0.0, 0.0]))
    for _ in range(50):
        plant.step(np.zeros(6))
    got = plant.clearance()
    want = _numpy_clearance(plant.q, P.OBSTACLE_CENTRE, P.OBSTACLE_RADIUS)
    for link in (2, 3):
        assert got[link] == pytest.approx(want[link], abs=CLEARANCE_TOL)


def test_set_obstacle_moves_and_resizes_and_survives_reset() -> None:
    plant = MujocoPlant()
    q = np.array([0.2, 0.4, -0.3, 0.1, 0.5, 0.0])
    o = joint_origins(q)
    centre = 0.5 * (o[2] + o[3])  # on the link-2 axis: penetration by r + r_capsule
    plant.set_obstacle(centre, 0.2)
    plant.reset(q)
    assert plant.clearance()[2] == pytest.approx(
        -(0.2 + P.LINK_CAPSULE_RADIUS[2]), abs=CLEARANCE_TOL
    )
    rng = np.random.default_rng(5)
    for _ in range(20):
        c = rng.uniform(-0.8, 0.8, 3)
        r = float(rng.uniform(0.02, 0.3))
        plant.set_obstacle(c, r)
        plant.reset(q)  # must keep the obstacle
        got, want = plant.clearance(), _numpy_clearance(q, c, r)
        for link in (2, 3):
            assert got[link] == pytest.approx(want[link], abs=CLEARANCE_TOL)
        np.testing.assert_array_equal(plant.obstacle_centre, c)
        assert plant.obstacle_radius == r
    pts = plant.closest_points()
    for link in (2, 3):
        on_link, on_sphere = pts[link]
        assert np.linalg.norm(on_sphere - on_link) == pytest.approx(
            abs(plant.clearance()[link]), abs=CLEARANCE_TOL
        )
    plant.set_obstacle(P.OBSTACLE_CENTRE)  # radius None: unchanged
    assert plant.obstacle_radius == r


# ------------------------------------------------------------------ divergence
def test_non_finite_dynamics_raise_keep_last_state_and_surface_warnings() -> None:
    plant = MujocoPlant()
    plant.reset(Q_HOME)
    plant.step(np.zeros(6))
    q_before, qd_before, t_before = plant.q, plant.qd, plant.t
    plant.model.opt.gravity[2] = math.nan  # poison the dynamics: qacc becomes NaN
    with pytest.raises(PlantDiverged, match="mjWARN_BADQACC"):
        plant.step(np.zeros(6))
    assert plant.diverged
    assert "mjWARN_BADQACC" in plant.warnings()
    np.testing.assert_array_equal(plant.q, q_before)  # last finite state kept
    np.testing.assert_array_equal(plant.qd, qd_before)
    assert plant.t == t_before
    with pytest.raises(PlantDiverged):  # again until reset
        plant.step(np.zeros(6))
    plant.model.opt.gravity[2] = -P.GRAVITY
    plant.reset(Q_HOME)
    assert not plant.diverged and plant.warnings() == {}
    plant.step(np.zeros(6))
    assert np.all(np.isfinite(plant.q))


def test_exploding_state_raises_and_reset_recovers() -> None:
    """A state beyond DIVERGENCE_BOUND counts as divergence even while still finite."""
    plant = MujocoPlant()
    plant.reset(Q_HOME, np.full(6, 0.9 * plant.DIVERGENCE_BOUND))
    with pytest.raises(PlantDiverged, match="reset"):
        for _ in range(100):
            plant.step(np.zeros(6))
    assert plant.diverged
    assert np.all(np.abs(plant.qd) < plant.DIVERGENCE_BOUND)
    plant.reset(Q_HOME)
    for _ in range(10):
        plant.step(np.zeros(6))
    assert not plant.diverged


# ------------------------------------------------------------------ bad inputs
@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda p: p.step(np.zeros(5)), "tau"),
        (lambda p: p.step([0, 0, math.nan, 0, 0, 0]), "tau"),
        (lambda p: p.step([0, 0, 0, math.inf, 0, 0]), "tau"),
        (lambda p: p.step(np.zeros((6, 1))), "tau"),
        (lambda p: p.reset(np.zeros(7)), "q"),
        (lambda p: p.reset([math.nan] * 6), "q"),
        (lambda p: p.reset(np.zeros(6), np.zeros(3)), "qd"),
        (lambda p: p.reset(np.zeros(6), [math.inf] * 6), "qd"),
        (lambda p: p.set_obstacle([0.0, 0.0], 0.1), "centre"),
        (lambda p: p.set_obstacle([0.0, math.nan, 0.0], 0.1), "centre"),
        (lambda p: p.set_obstacle([0.0, 0.0, 0.0], -0.1), "radius"),
        (lambda p: p.set_obstacle([0.0, 0.0, 0.0], math.nan), "radius"),
        (lambda p: setattr(p, "payload", -1.0), "payload"),
        (lambda p: setattr(p, "tool_length", 2.0), "tool_length"),
        (lambda p: setattr(p, "dt", 0.0), "dt"),
    ],
)
def test_bad_inputs_raise_value_error_naming_the_parameter(call, name: str) -> None:  # type: ignore[no-untyped-def]
    plant = MujocoPlant()
    plant.reset(Q_HOME)
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        call(plant)
    plant.step(np.zeros(6))  # the plant is still usable
    assert not plant.diverged


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"dt": -1.0}, "dt"),
        ({"payload": math.nan}, "payload"),
        ({"tool_length": -0.1}, "tool_length"),
        ({"integrator": "leapfrog"}, "integrator"),
    ],
)
def test_bad_constructor_arguments(kwargs: dict[str, object], name: str) -> None:
    with pytest.raises(ValueError, match=rf"\b{name}\b"):
        MujocoPlant(**kwargs)  # type: ignore[arg-type]


def test_pickled_plant_continues_identically():
    """A pickled-and-restored plant steps its own MjData (no stale cached views)."""
    import pickle

    plant = MujocoPlant(payload=300.0)
    plant.reset(np.array([0.3, -0.6, 0.4, 0.2, 0.8, 0.1]), np.array([0.1, -0.2, 0.1, 0.0, 0.3, 0.0]))
    for _ in range(10):
        plant.step(np.full(6, 1.0))
    clone = pickle.loads(pickle.dumps(plant))
    for _ in range(20):
        plant.step(np.full(6, 1.0))
        clone.step(np.full(6, 1.0))
    np.testing.assert_array_equal(clone.q, plant.q)
    np.testing.assert_array_equal(clone.qd, plant.qd)
    assert clone.t == plant.t
