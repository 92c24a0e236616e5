"""Property-based fuzzing (issue 8, part 5): kinematics, IK, distances, env kwargs.

The robot, IK and obstacle modules have their own hypothesis tests (round trips, brute-force
distances); these add properties those do not state, over wider inputs (large and tiny
angles, arbitrary, unreachable and degenerate targets), and fuzz the env's kwargs and reset
options with values of every type. docs/RELIABILITY.md lists what they found.
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, example, given, settings
from hypothesis import strategies as st

from puma_gym.robot import ik
from puma_gym.robot import kinematics as kin
from puma_gym.robot.params import LINK_CAPSULE_RADIUS
from puma_gym.task.obstacle import Obstacle, capsule_clearance, link_distances, segment_distance
from tests.reliability._helpers import make

FUZZ = settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])

angles = st.floats(-math.pi, math.pi, allow_nan=False)
joint = st.lists(angles, min_size=6, max_size=6).map(np.array)
wide_joint = st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=6, max_size=6).map(np.array)
tool = st.floats(0.0, 0.3, allow_nan=False)
point = st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=3, max_size=3).map(np.array)
unit_quaternion = (
    st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=4, max_size=4)
    .map(np.array)
    .filter(lambda v: np.linalg.norm(v) > 0.1)
    .map(lambda v: v / np.linalg.norm(v))
)


def rotation_from_quaternion(qt: np.ndarray) -> np.ndarray:
    w, x, y, z = qt
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])  # fmt: skip


# ----------------------------------------------------------------------------- kinematics
@FUZZ
@given(q=wide_joint, l6=tool)
def test_frames_are_rigid_transforms_for_any_angles(q: np.ndarray, l6: float) -> None:
    fr = kin.frames(q, l6)
    assert fr.shape == (8, 4, 4) and np.all(np.isfinite(fr))
    R = fr[:, :3, :3]
    np.testing.assert_allclose(np.einsum("kji,kjl->kil", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(fr[:, 3], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (8, 4)))


@FUZZ
@given(q=joint, k=st.lists(st.integers(-3, 3), min_size=6, max_size=6).map(np.array), l6=tool)
def test_frames_are_2pi_periodic(q: np.ndarray, k: np.ndarray, l6: float) -> None:
    np.testing.assert_allclose(kin.frames(q + 2 * np.pi * k, l6), kin.frames(q, l6), atol=1e-12)


@FUZZ
@given(q=joint, dq1=angles, l6=tool)
def test_joint_1_rotates_the_whole_arm_about_the_vertical(q: np.ndarray, dq1: float, l6: float) -> None:
    q2 = q.copy()
    q2[0] += dq1
    Rz = kin.rotation_z(dq1)
    o1, o2 = kin.joint_origins(q, l6), kin.joint_origins(q2, l6)
    np.testing.assert_allclose(o2, o1 @ Rz.T, atol=1e-12)
    d1 = link_distances(q, Obstacle((0.3, 0.2, -0.1), 0.1), l6)
    c2 = Rz @ np.array([0.3, 0.2, -0.1])
    d2 = link_distances(q2, Obstacle(c2, 0.1), l6)
    np.testing.assert_allclose(d2, d1, atol=1e-12)


@FUZZ
@given(q=joint, l6=tool)
def test_geometric_jacobian_matches_finite_differences(q: np.ndarray, l6: float) -> None:
    J = kin.geometric_jacobian(q, l6)
    h = 1e-6
    T0 = kin.tool_pose(q, l6)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        Tp, Tm = kin.tool_pose(q + dq, l6), kin.tool_pose(q - dq, l6)
        v = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h)
        W = dR @ T0[:3, :3].T  # skew(omega)
        w = np.array([W[2, 1], W[0, 2], W[1, 0]])
        # central differences of O(1) trig terms: truncation ~h^2, rounding ~eps/h ~ 1e-10
        np.testing.assert_allclose(J[:3, i], v, atol=1e-8)
        np.testing.assert_allclose(J[3:, i], w, atol=1e-8)


@FUZZ
@given(q=joint, l6=tool, task=st.sampled_from(kin.TASKS))
def test_task_jacobian_matches_finite_differences_of_the_task_coordinates(
    q: np.ndarray, l6: float, task: str
) -> None:
    beta = kin.euler_zyz(kin.tool_pose(q, l6))[1]
    assume(0.05 < beta < math.pi - 0.05)  # away from the ZYZ representation singularity
    J = kin.task_jacobian(q, task, l6)
    h = 1e-6
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        d = kin.task_error(kin.task_coordinates(q + dq, task, l6),
                           kin.task_coordinates(q - dq, task, l6), task) / (2 * h)
        np.testing.assert_allclose(J[:, i], d, atol=1e-6 / math.sin(beta))


@FUZZ
@given(x=st.floats(-1e12, 1e12, allow_nan=False))
@example(x=-math.pi)
@example(x=math.pi)
@example(x=-1e-300)
@example(x=3 * math.pi)
def test_wrap_angle_lands_in_the_half_open_interval(x: float) -> None:
    w = kin.wrap_angle(x)
    assert -math.pi < w <= math.pi
    assert kin.wrap_angle(w) == w  # idempotent
    if abs(x) < 1e6:
        assert abs(math.remainder(x - w, 2 * math.pi)) < 1e-9


@FUZZ
@given(qt=unit_quaternion)
@example(qt=np.array([0.0, 1.0, -0.0, 0.0]))  # found by hypothesis: R = diag(1, -1, -1)
def test_euler_zyz_round_trips_every_rotation(qt: np.ndarray) -> None:
    """Including the singular beta = 0, pi: euler_to_rotation(euler_zyz(R)) == R."""
    R = rotation_from_quaternion(qt)
    a, b, g = kin.euler_zyz(R)
    assert 0.0 <= b <= math.pi and -math.pi < a <= math.pi and -math.pi < g <= math.pi
    np.testing.assert_allclose(kin.euler_to_rotation(a, b, g), R, atol=1e-9)


def _ry(beta: float) -> np.ndarray:
    return kin.rotation_y(beta)


@pytest.mark.parametrize(
    "R",
    [
        np.diag([1.0, -1.0, -1.0]) * np.array([[1.0, -0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
        np.array(_ry(-0.5)) * np.array([[1, 1, 1], [1, 1, -1.0], [1, 1, 1]]),  # R23 = -0.0
    ],
    ids=["beta_pi_gamma", "regular_alpha"],
)
def test_euler_zyz_angles_are_in_the_half_open_interval(R: np.ndarray) -> None:
    a, _, g = kin.euler_zyz(R)
    assert -math.pi < a <= math.pi and -math.pi < g <= math.pi, (a, g)


# ----------------------------------------------------------------------------- IK
@FUZZ
@given(p=point, qt=unit_quaternion, l6=tool, q_ref=joint)
@example(p=np.zeros(3), qt=np.array([1.0, 0, 0, 0]), l6=0.0, q_ref=np.zeros(6))  # shoulder
@example(p=np.array([0.0, 0.0, 0.8636]), qt=np.array([1.0, 0, 0, 0]), l6=0.0, q_ref=np.zeros(6))
def test_ik_on_any_target_is_exact_or_says_unreachable(
    p: np.ndarray, qt: np.ndarray, l6: float, q_ref: np.ndarray
) -> None:
    """Arbitrary poses in a 6 m box: every returned solution reproduces the pose; an
    unreachable one raises IKUnreachable (a ValueError), never anything else."""
    T = np.eye(4)
    T[:3, :3] = rotation_from_quaternion(qt)
    T[:3, 3] = p
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sols = ik.ik_all(T, l6)
        try:
            near = ik.ik_nearest(T, l6, q_ref)
        except ik.IKUnreachable:
            assert sols == []
            return
    assert len(sols) == 8
    for q in [*sols, near]:
        Tq = kin.tool_pose(q, l6)
        np.testing.assert_allclose(Tq[:3, 3], p, atol=1e-9)
        np.testing.assert_allclose(Tq[:3, :3], T[:3, :3], atol=1e-8)


@FUZZ
@given(q=joint, l6=tool, task=st.sampled_from(kin.TASKS), damping=st.sampled_from([0.0, 1e-3]))
def test_null_space_projector_properties(q: np.ndarray, l6: float, task: str, damping: float) -> None:
    beta = kin.euler_zyz(kin.tool_pose(q, l6))[1]
    assume(0.05 < beta < math.pi - 0.05)
    J = kin.task_jacobian(q, task, l6)
    s = np.linalg.svd(J, compute_uv=False)
    assume(s[-1] > 1e-3)  # away from kinematic singularities
    P = ik.null_space_projector(J, damping)
    Jp = ik.pseudo_inverse(J, damping)
    assert np.all(np.isfinite(P)) and np.all(np.isfinite(Jp))
    if damping == 0.0:
        np.testing.assert_allclose(J @ Jp, np.eye(J.shape[0]), atol=1e-8)
        np.testing.assert_allclose(J @ P, 0.0, atol=1e-8)
        np.testing.assert_allclose(P @ P, P, atol=1e-8)
        np.testing.assert_allclose(P, P.T, atol=1e-10)
    else:  # damped: bounded, and still a contraction
        assert np.linalg.norm(P, 2) <= 1.0 + 1e-9


@FUZZ
@given(q=joint, l6=tool, task=st.sampled_from(kin.TASKS))
def test_ik_task_round_trip(q: np.ndarray, l6: float, task: str) -> None:
    X = kin.task_coordinates(q, task, l6)
    a, b, g = kin.euler_zyz(kin.tool_pose(q, l6))
    assume(1e-6 < b < math.pi - 1e-6)
    free = {"thesis": g, "vertical_free": a, "position": (a, b, g)}[task]
    branch = ik.branch_of(q)
    q2 = ik.ik_task(X, task, l6, branch, free)
    np.testing.assert_allclose(
        kin.task_error(X, kin.task_coordinates(q2, task, l6), task), 0.0, atol=1e-8
    )


# ----------------------------------------------------------------------------- distances
@FUZZ
@given(a=point, b=point, c=point, shift=point, scale=st.floats(1e-3, 1e3))
def test_segment_distance_symmetries(a, b, c, shift, scale) -> None:  # noqa: ANN001
    d = segment_distance(a, b, c).distance
    assert math.isfinite(d) and d >= 0.0
    assert d <= min(np.linalg.norm(a - c), np.linalg.norm(b - c)) + 1e-12
    assert segment_distance(b, a, c).distance == pytest.approx(d, abs=1e-12)
    assert segment_distance(a + shift, b + shift, c + shift).distance == pytest.approx(d, abs=1e-9)
    assert segment_distance(a * scale, b * scale, c * scale).distance == pytest.approx(
        d * scale, rel=1e-9, abs=1e-9 * scale
    )


@FUZZ
@given(a=point, c=point)
def test_degenerate_segment_is_a_point(a, c) -> None:  # noqa: ANN001
    assert segment_distance(a, a, c).distance == pytest.approx(np.linalg.norm(a - c), abs=1e-12)


@FUZZ
@given(q=wide_joint, centre=point, radius=st.floats(1e-3, 1.0), l6=tool)
def test_link_distances_and_clearances_are_consistent(q, centre, radius, l6) -> None:  # noqa: ANN001
    ob = Obstacle(centre, radius)
    d2, d3 = link_distances(q, ob, l6)
    assert math.isfinite(d2) and math.isfinite(d3) and d2 >= 0.0 and d3 >= 0.0
    clear = capsule_clearance(q, ob, tool_length=l6)
    # the env's formula (Puma560AvoidEnv._measure): clearance = D - capsule radius - R
    assert clear[2] == pytest.approx(d2 - LINK_CAPSULE_RADIUS[2] - radius, abs=1e-12)
    assert clear[3] == pytest.approx(d3 - LINK_CAPSULE_RADIUS[3] - radius, abs=1e-12)


junk = st.one_of(
    st.none(), st.booleans(), st.text(max_size=3), st.integers(-10**6, 10**6),
    st.floats(allow_nan=True, allow_infinity=True), st.lists(st.floats(), max_size=4),
    st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
)  # fmt: skip


@FUZZ
@given(centre=junk, radius=junk)
def test_obstacle_rejects_junk_with_value_error(centre: Any, radius: Any) -> None:
    try:
        ob = Obstacle(centre, radius)
    except ValueError:
        return
    assert np.all(np.isfinite(ob.centre)) and ob.centre.shape == (3,)
    assert math.isfinite(ob.radius) and ob.radius > 0.0


# ----------------------------------------------------------------------------- env kwargs
GOOD_KWARGS: dict[str, st.SearchStrategy] = {
    "plant": st.sampled_from(["analytic", "mujoco"]),
    "task": st.sampled_from(list(kin.TASKS)),
    "tool_length": st.floats(0.0, 0.2),
    "payload": st.floats(0.0, 400.0),
    "payload_range": st.tuples(st.floats(0.0, 150.0), st.floats(150.0, 320.0)),
    "obstacle_centre": st.tuples(st.floats(-0.35, -0.15), st.floats(-0.6, -0.4), st.floats(-0.5, -0.3)),
    "obstacle_radius": st.floats(0.001, 0.15),
    "obstacle_offset_range": st.tuples(*[st.floats(0.0, 0.05)] * 3),
    "mismatch": st.floats(0.0, 0.5),
    "control_dt": st.floats(1e-4, 0.01),
    "action_repeat": st.integers(1, 20),
    "reward_weights": st.dictionaries(st.sampled_from(["tracking", "effort", "clearance"]),
                                      st.floats(0.0, 10.0), max_size=3),
    "ik_branch": st.sampled_from([None, "ldn", "lun", "rdn"]),
    "self_motion_scale": st.floats(0.0, 10.0),
}  # fmt: skip


@st.composite
def env_kwargs(draw: Any) -> tuple[dict[str, Any], str | None]:
    """Plausible kwargs (a random subset), and in half the cases one of them replaced by
    junk: (kwargs, the junk key or None)."""
    kw = {name: draw(good) for name, good in GOOD_KWARGS.items() if draw(st.booleans())}
    bad = None
    if draw(st.booleans()):
        bad = draw(st.sampled_from(sorted(GOOD_KWARGS)))
        kw[bad] = draw(junk)
    return kw, bad


@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(case=env_kwargs(), mode=st.sampled_from(["torque", "self_motion"]), seed=st.integers(0, 2**31))
def test_env_kwargs_build_a_working_env_or_raise_value_error(
    case: tuple[dict, str | None], mode: str, seed: int
) -> None:
    """Any kwargs: ValueError (never TypeError, IndexError, a numpy error or a warning), or
    an env whose reset and steps give finite observations in its space."""
    kw, bad = case
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            env = make(action_mode=mode, **kw)
        except ValueError as exc:
            if bad is None:
                event("ValueError (plausible values)")
            else:
                # not naming it is fine when the junk happens to be valid and another value fails
                event("ValueError naming the junk key" if bad in str(exc) else "ValueError (another key)")
            return
        event("built" + (f" (junk accepted: {bad}={type(kw[bad]).__name__})" if bad else ""))
        obs, info = env.reset(seed=seed)
        assert env.observation_space.contains(obs), obs
        rng = np.random.default_rng(seed)
        for _ in range(3):
            obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 6).astype(np.float32))
            assert np.all(np.isfinite(obs)) and math.isfinite(r)
            if term or trunc:
                break
        env.close()


@st.composite
def reset_options(draw: Any) -> dict[str, Any]:
    choices = {
        "obstacle_centre": st.tuples(st.floats(-0.35, -0.15), st.floats(-0.6, -0.4), st.floats(-0.5, -0.3)),
        "obstacle_offset_range": st.tuples(*[st.floats(0.0, 0.05)] * 3),
        "payload": st.floats(0.0, 300.0),
        "payload_range": st.tuples(st.floats(0.0, 150.0), st.floats(150.0, 300.0)),
        "mismatch": st.one_of(st.floats(0.0, 0.5), st.fixed_dictionaries(
            {}, optional={"mass": st.floats(0.1, 10.0), "friction": st.floats(0.1, 10.0),
                          "payload": st.floats(0.1, 10.0)})),
    }
    opts = {name: draw(good) for name, good in choices.items() if draw(st.booleans())}
    if opts and draw(st.booleans()):
        opts[draw(st.sampled_from(sorted(opts)))] = draw(junk)
    return opts


@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(options=reset_options(), seed=st.integers(0, 2**31))
def test_reset_options_work_or_raise_value_error(options: dict, seed: int) -> None:
    env = _env_for_reset()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            obs, info = env.reset(seed=seed, options=options)
            event("reset")
        except ValueError as exc:
            event(f"ValueError: {str(exc).split()[0]}")
            obs, info = env.reset(seed=seed)  # the env is still usable
        assert env.observation_space.contains(obs)
        obs, r, *_ = env.step(np.zeros(6, np.float32))
        assert np.all(np.isfinite(obs)) and math.isfinite(r)


_ENV: dict[str, Any] = {}


def _env_for_reset() -> Any:
    if "env" not in _ENV:
        _ENV["env"] = make(obstacle_offset_range=(0.02, 0.02, 0.02))
    return _ENV["env"]


# ----------------------------------------------------------------------------- plants
finite_torque = st.lists(st.floats(-1e308, 1e308, allow_nan=False), min_size=6, max_size=6).map(np.array)


@pytest.mark.parametrize(
    "backend",
    [
        "analytic",
        "mujoco",  # F1 (fixed): the finiteness check overflowed for |tau| > ~1e154
    ],
)
@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow,
                                                                  HealthCheck.function_scoped_fixture])
@given(q=joint, qd=st.lists(st.floats(-50, 50), min_size=6, max_size=6).map(np.array), tau=finite_torque)
@example(q=np.zeros(6), qd=np.zeros(6), tau=np.full(6, 1e300))
def test_plant_step_on_any_finite_torque_is_fine_or_plant_diverged(backend, q, qd, tau) -> None:  # noqa: ANN001
    """Any finite torque, any state: a finite step or PlantDiverged with the state kept,
    and no warning."""
    from puma_gym.plant import PlantDiverged, make_plant

    plant = _PLANTS.setdefault(backend, make_plant(backend))
    plant.reset(q, qd)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            plant.step(tau)
        except PlantDiverged:
            np.testing.assert_array_equal(plant.q, q)
            return
    assert np.all(np.isfinite(plant.q)) and np.all(np.isfinite(plant.qd))


_PLANTS: dict[str, Any] = {}


# ----------------------------------------------------------------------------- files
def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (tuple of keys/indices) into a JSON document."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


def _mutated(doc: dict, path: tuple, value: Any) -> dict:
    import copy

    doc = copy.deepcopy(doc)
    obj = doc
    for k in path[:-1]:
        obj = obj[k]
    if value is _DELETE:
        del obj[path[-1]]
    else:
        obj[path[-1]] = value
    return doc


_DELETE = object()
json_junk = st.one_of(junk, st.just(_DELETE), st.lists(st.integers(), max_size=3))


@st.composite
def trajectory_docs(draw: Any) -> dict:
    from tests.reliability._helpers import SHORT

    doc = SHORT.to_dict()
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        value = draw(json_junk)
        if value is _DELETE and isinstance(path[-1], int):
            continue
        doc = _mutated(doc, path, value)
    return doc


@settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])
@given(doc=trajectory_docs())
def test_trajectory_documents_load_or_raise_value_error(doc: dict) -> None:
    from puma_gym.task.trajectory import Trajectory, trajectory_from_dict

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            traj = trajectory_from_dict(doc)
        except ValueError:
            event("ValueError")
            return
    event("loaded")
    assert isinstance(traj, Trajectory)
    X, V, A = traj.sample(0.5 * traj.duration)
    assert np.all(np.isfinite(X)) and np.all(np.isfinite(V)) and np.all(np.isfinite(A))


@st.composite
def scenario_docs(draw: Any) -> dict:
    import json

    from leaderboard.scenarios import SCENARIO_FILE, content_hash

    doc = json.loads(SCENARIO_FILE.read_text())
    paths = [p for p in _paths(doc) if p[0] in ("scenarios", "format")]
    path = draw(st.sampled_from(paths))
    value = draw(json_junk)
    if not (value is _DELETE and isinstance(path[-1], int)):
        doc = _mutated(doc, path, value)
    doc["sha256"] = content_hash(doc)
    return doc


@settings(deadline=None, max_examples=100, suppress_health_check=[HealthCheck.too_slow])
@given(doc=scenario_docs())
def test_scenario_files_load_or_raise_scenario_file_error(doc: dict, tmp_path_factory) -> None:  # noqa: ANN001
    import json

    from leaderboard.scenarios import ScenarioFileError, load_scenarios

    path = tmp_path_factory.mktemp("scen") / "set.json"
    try:
        path.write_text(json.dumps(doc))
    except (TypeError, ValueError):
        return  # not JSON-serialisable: no such file can exist
    try:
        ss = load_scenarios(path)
    except ScenarioFileError:
        event("ScenarioFileError")
        return
    event("loaded")
    for s in ss.scenarios:
        assert len(s.obstacle_centre) == 3
