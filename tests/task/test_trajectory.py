"""Tests of puma_gym.task.trajectory: spline, continuity, file format, thesis calibration."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from puma_gym.robot import params
from puma_gym.task.trajectory import (
    FORMAT,
    MAX_KNOTS,
    NOMINAL_JOINT_LIMITS,
    Trajectory,
    check_reachable,
    joint_path,
    load_trajectory,
    singularity_margins,
    thesis_trajectory,
    trajectory_from_dict,
)

BOX = np.array([[-0.4, 0.3], [-0.4, -0.15], [-0.1, 0.6]])


def _example() -> Trajectory:
    """A generic trajectory with unequal knot spacing and a held angle (knots inside (0, T))."""
    return Trajectory(
        8.0,
        [0.0, 1.3, 2.0, 4.5, 8.0],
        [
            [0.1, -0.2, 0.0],
            [0.0, -0.25, 0.2],
            [-0.05, -0.3, 0.25],
            [-0.1, -0.2, 0.4],
            [0.0, -0.2, 0.1],
        ],
        ([0.5, 7.5], [-1.0, 0.4]),
        ([1.0, 3.0, 6.0], [1.5, 2.2, 1.9]),
        ([0.0], [0.3]),
    )


def _spec() -> dict:
    return _example().to_dict()


# --- spline and continuity ---------------------------------------------------------------


def test_interpolates_knots_and_holds_outside() -> None:
    tr = _example()
    for t, p in zip(*tr.position_knots, strict=True):
        assert np.allclose(tr.sample(t)[0][:3], p, atol=1e-12)
    # alpha is held before its first knot (0.5 s) and after its last (7.5 s)
    assert tr.sample(0.2)[0][3] == pytest.approx(-1.0, abs=1e-15)
    assert tr.sample(7.8)[0][3] == pytest.approx(0.4, abs=1e-12)
    assert tr.sample(4.0)[0][5] == 0.3  # one knot: constant


def test_two_knots_is_minimum_jerk_step() -> None:
    """Two knots give v0 + (v1 - v0)(10 s^3 - 15 s^4 + 6 s^5): the smooth bang-bang profile."""
    tr = _example()
    for t in np.linspace(0.5, 7.5, 15):
        s = (t - 0.5) / 7.0
        expected = -1.0 + 1.4 * (10 * s**3 - 15 * s**4 + 6 * s**5)
        x, v, a = tr.sample(t)
        assert x[3] == pytest.approx(expected, abs=1e-12)
        assert v[3] == pytest.approx(1.4 * (30 * s**2 - 60 * s**3 + 30 * s**4) / 7.0, abs=1e-12)
        assert a[3] == pytest.approx(1.4 * (60 * s - 180 * s**2 + 120 * s**3) / 49.0, abs=1e-12)


@pytest.mark.parametrize("make", [_example, thesis_trajectory])
def test_derivatives_match_finite_differences(make) -> None:
    """Returned velocity/acceleration are the derivatives of the returned position/velocity.

    Central differences with h = 1e-5 s have error h^2/6 * (3rd derivative) ~ 1e-11 plus
    rounding ~ 1e-16 / h = 1e-11; tolerance 1e-7 (units/s and units/s^2) leaves margin
    and still catches any wrong coefficient (a factor error would be ~1e-2).
    """
    tr = make()
    h = 1e-5
    rng = np.random.default_rng(0)
    times = np.concatenate([rng.uniform(h, tr.duration - h, 200), tr.breakpoints[1:] + 3e-5])
    for t in times:
        xp, vp, _ = tr.sample(t + h)
        xm, vm, _ = tr.sample(t - h)
        _, v, a = tr.sample(t)
        assert np.allclose((xp - xm) / (2 * h), v, atol=1e-7), t
        assert np.allclose((vp - vm) / (2 * h), a, atol=1e-7), t


@pytest.mark.parametrize("make", [_example, thesis_trajectory])
def test_no_jumps_at_breakpoints(make) -> None:
    """Position, velocity and acceleration are continuous across every piece boundary.

    Across 2 eps = 2e-9 s a C2 function changes by at most |jerk| * 2e-9 in acceleration
    (jerk is below 10 units/s^3 here); tolerance 1e-8 everywhere (a jump would be >> 1e-6).
    """
    tr = make()
    eps = 1e-9
    for b in [*tr.breakpoints[1:], tr.duration]:
        left = tr.sample(b - eps)
        right = tr.sample(b + eps)
        for lv, rv in zip(left, right, strict=True):
            assert np.allclose(lv, rv, atol=1e-8), b


def test_c4_at_interior_knots() -> None:
    """The quintic spline is C3 (indeed C4) at interior knots: the jerk, estimated by
    one-sided differences of the acceleration (h = 1e-4 s, error ~ snap * h ~ 1e-3 m/s^3),
    matches across each knot within 5e-3 m/s^3; the jerk itself is of order 0.1-0.5 m/s^3,
    so a C2-only spline (jerk jump) would fail."""
    tr = _example()
    h = 1e-4
    for b in (1.3, 2.0, 4.5):
        acc = [tr.sample(b + k * h)[2][:3] for k in (-2, -1, 1, 2)]
        jerk_left = (acc[1] - acc[0]) / h
        jerk_right = (acc[3] - acc[2]) / h
        assert np.allclose(jerk_left, jerk_right, atol=5e-3)


def test_end_conditions_and_hold() -> None:
    for tr in (_example(), thesis_trajectory()):
        x0, v0, a0 = tr.sample(0.0)
        xT, vT, aT = tr.sample(tr.duration)
        assert np.all(v0 == 0.0) and np.all(a0 == 0.0)
        assert np.all(vT == 0.0) and np.all(aT == 0.0)
        # just inside: velocity ~ a t^2-ish, tiny (C2 at rest)
        assert np.max(np.abs(tr.sample(1e-4)[1])) < 1e-6
        assert np.max(np.abs(tr.sample(tr.duration - 1e-4)[1])) < 1e-6
        x_late, v_late, a_late = tr.sample(tr.duration + 5.0)
        assert np.array_equal(x_late, xT) and not v_late.any() and not a_late.any()
        assert np.array_equal(tr.sample(-1.0)[0], x0)


def test_sample_many_matches_sample() -> None:
    tr = _example()
    ts = np.array([-1.0, 0.0, 0.3, 1.3, 2.0, 5.5, 8.0, 9.0])
    X, V, A = tr.sample_many(ts)
    for i, t in enumerate(ts):
        x, v, a = tr.sample(t)
        assert np.allclose(X[i], x, atol=1e-13)
        assert np.allclose(V[i], v, atol=1e-13)
        assert np.allclose(A[i], a, atol=1e-13)


def test_sample_rejects_nan_and_returns_fresh_arrays() -> None:
    tr = _example()
    with pytest.raises(ValueError, match="t must be"):
        tr.sample(float("nan"))
    x, _, _ = tr.sample(9.0)
    x[0] = 123.0
    assert tr.sample(9.0)[0][0] != 123.0


def test_immutable() -> None:
    tr = _example()
    with pytest.raises(AttributeError):
        tr._duration = 3.0  # type: ignore[misc]
    with pytest.raises(AttributeError):
        tr.duration = 3.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        tr.position_knots[1][0, 0] = 1.0
    with pytest.raises(ValueError):
        tr.breakpoints[0] = 1.0


def test_thesis_trajectory_shape_and_box() -> None:
    tr = thesis_trajectory()
    assert tr.duration == pytest.approx(params.TRAJECTORY_DURATION)
    assert tr.ik_branch is not None
    X, _, _ = tr.sample_many(np.linspace(0.0, tr.duration, 4001))
    assert np.all(X[:, :3] >= BOX[:, 0]) and np.all(X[:, :3] <= BOX[:, 1])
    # open curve: the ends are apart (> 10 cm), and it moves in all three axes
    assert np.linalg.norm(X[0, :3] - X[-1, :3]) > 0.1
    assert np.all(np.ptp(X[:, :3], axis=0) > 0.05)
    # alpha and beta: one smooth bang-bang between two values each (2 knots)
    for name in ("alpha", "beta"):
        t, v = tr.angle_knots(name)
        assert t.size == 2 and abs(v[1] - v[0]) > math.radians(5)
    assert thesis_trajectory() is tr  # cached


# --- file format -------------------------------------------------------------------------


def test_round_trip(tmp_path: Path) -> None:
    tr = _example()
    path = tmp_path / "traj.json"
    tr.save(path)
    back = load_trajectory(path)
    assert back == tr
    ts = np.linspace(-0.5, 8.5, 101)
    for a, b in zip(tr.sample_many(ts), back.sample_many(ts), strict=True):
        assert np.array_equal(a, b)
    th = thesis_trajectory()
    assert trajectory_from_dict(json.loads(th.to_json())) == th
    assert th.provenance == trajectory_from_dict(th.to_dict()).provenance


def test_degree_units(tmp_path: Path) -> None:
    spec = _spec()
    spec["units"]["angle"] = "deg"
    for name in ("alpha", "beta", "gamma"):
        spec[name]["value"] = [math.degrees(v) for v in spec[name]["value"]]
    tr = trajectory_from_dict(spec)
    assert np.allclose(tr.sample(3.0)[0], _example().sample(3.0)[0], atol=1e-12)
    assert tr.to_dict()["units"]["angle"] == "rad"


def _mutate(path: str, value) -> dict:
    spec = _spec()
    keys = path.split(".")
    obj = spec
    for k in keys[:-1]:
        obj = obj[k] if not k.isdigit() else obj[int(k)]
    last = keys[-1]
    if value is _DELETE:
        del obj[last]
    elif last.isdigit():
        obj[int(last)] = value
    else:
        obj[last] = value
    return spec


_DELETE = object()

BAD_CASES = [
    # (mutation path, new value, text the error must contain)
    ("format", "other.format", "format"),
    ("format_version", 2, "format_version"),
    ("format_version", True, "format_version"),
    ("units", _DELETE, "units"),
    ("units.time", "ms", "units.time"),
    ("units.position", "mm", "units.position"),
    ("units.angle", "grad", "units.angle"),
    ("units.speed", "m/s", "units.speed"),
    ("duration", -8.0, "duration"),
    ("duration", "8", "duration"),
    ("duration", float("inf"), "duration"),
    ("position", _DELETE, "position"),
    ("position.t", [0.0, 1.3, 1.3, 4.5, 8.0], "position.t"),
    ("position.t", [0.0, 2.0, 1.3, 4.5, 8.0], "position.t"),
    ("position.t", [0.0, 1.3, 2.0, 4.5, 9.0], "position.t"),
    ("position.t", [-1.0, 1.3, 2.0, 4.5, 8.0], "position.t"),
    ("position.t", [0.0, 1.3, 2.0, 8.0], "position.xyz"),
    ("position.xyz.1", [0.0, float("nan"), 0.2], "position.xyz"),
    ("position.xyz.1", [0.0, 0.2], "position.xyz"),
    ("position.xyz.1", [0.0, "a", 0.2], "position.xyz"),
    ("position.xyz", "abc", "position.xyz"),
    ("position.points", [[0, 0, 0]], "position.points"),
    ("alpha.value", [1.0, float("inf")], "alpha.value"),
    ("alpha.value", [1.0], "alpha.value"),
    ("alpha.value", [True, 1.0], "alpha.value"),
    ("beta.t", [1.0, 3.0, 3.0], "beta.t"),
    ("beta.t", [], "beta.t"),
    ("gamma", _DELETE, "gamma"),
    ("gamma.values", [0.0], "gamma.values"),
    ("gamma", [0.0], "gamma"),
    ("ik_branch", "xyz", "ik_branch"),
    ("description", 5, "description"),
    ("alpha_d", {"t": [0.0], "value": [0.0]}, "alpha_d"),
]


@pytest.mark.parametrize(("path", "value", "field"), BAD_CASES)
def test_bad_file_raises_naming_the_field(tmp_path: Path, path: str, value, field: str) -> None:
    spec = _mutate(path, value)
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(spec))  # json writes NaN / Infinity literals, which json reads back
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        load_trajectory(f)


def test_malformed_and_missing_files(tmp_path: Path) -> None:
    f = tmp_path / "bad.json"
    f.write_text('{"format": "puma_gym.trajectory", ')
    with pytest.raises(ValueError, match="not valid JSON"):
        load_trajectory(f)
    f.write_text("[1, 2, 3]")
    with pytest.raises(ValueError, match="trajectory must be a JSON object"):
        load_trajectory(f)
    with pytest.raises(ValueError, match="cannot read"):
        load_trajectory(tmp_path / "missing.json")


def test_too_many_knots() -> None:
    spec = _spec()
    n = MAX_KNOTS + 1
    spec["gamma"] = {"t": np.linspace(0, 8, n).tolist(), "value": [0.0] * n}
    with pytest.raises(ValueError, match="gamma"):
        trajectory_from_dict(spec)


def test_format_constant_in_file() -> None:
    assert _spec()["format"] == FORMAT


# --- reachability ------------------------------------------------------------------------


def test_check_reachable_names_failure_time() -> None:
    """A waypoint 1.2 m from the shoulder is out of reach (max reach ~0.92 m)."""
    far = Trajectory(
        4.0,
        [0.0, 4.0],
        [[0.0, -0.2, 0.1], [0.0, -0.2, 1.3]],
        ([0.0], [-1.5]),
        ([0.0], [2.0]),
        ([0.0], [0.0]),
    )
    with pytest.raises(ValueError, match=r"t = \d+\.\d+ s"):
        check_reachable(far, payload=0.0, dt=0.05)
    with pytest.raises(ValueError, match="t = "):
        joint_path(far, branch="ldn", dt=0.05)


def test_check_reachable_joint_limit_failure() -> None:
    """A range ending below the shipped trajectory's q1 fails and names the joint and time."""
    tr = thesis_trajectory()
    q0 = joint_path(tr, params.DEFAULT_TOOL_LENGTH, times=[0.0]).q[0]
    limits = np.array(NOMINAL_JOINT_LIMITS)
    limits[0] = (q0[0] - 1.0, q0[0] - 0.5)
    with pytest.raises(ValueError, match=r"t = 0\.0000 s.*joint 1"):
        check_reachable(tr, payload=0.0, dt=0.1, joint_limits=limits)
    with pytest.raises(ValueError, match="joint_limits"):
        check_reachable(tr, payload=0.0, dt=0.1, joint_limits=np.zeros((5, 2)))


def test_check_reachable_euler_singularity() -> None:
    """beta_d through 0 (tool pointing straight up) is the task's representation singularity."""
    up = Trajectory(
        2.0, [0.0], [[0.0, -0.2, 0.1]], ([0.0], [0.3]), ([0.0, 2.0], [0.5, 0.0]), ([0.0], [0.0])
    )
    with pytest.raises(ValueError, match=r"t = .*sin beta"):
        check_reachable(up, payload=0.0, dt=0.05)


def test_check_reachable_torque_failure_names_time_and_joint() -> None:
    """Arm stretched horizontally with 310 N at the tool: joint 2 static torque far over 107 N m."""
    reach = Trajectory(
        2.0,
        [0.0, 2.0],
        [[0.3, -0.2, 0.2], [0.55, -0.2, 0.2]],
        ([0.0], [-1.5]),
        ([0.0], [2.0]),
        ([0.0], [0.0]),
    )
    with pytest.raises(ValueError, match=r"t = .* joint 2"):
        check_reachable(reach, payload=310.0, branch="ldn", dt=0.05)


# --- calibration criteria (regression test of the data, SPEC section 4) -------------------


@pytest.fixture(scope="module")
def thesis_path():
    tr = thesis_trajectory()
    return tr, joint_path(tr, params.DEFAULT_TOOL_LENGTH, dt=0.02)


def test_criterion1_reachable_with_margins(thesis_path) -> None:
    tr, path = thesis_path
    rep = check_reachable(
        tr, params.DEFAULT_TOOL_LENGTH, 310.0, dt=0.02, joint_limits=NOMINAL_JOINT_LIMITS
    )
    assert rep.branch == tr.ik_branch
    m = np.array([singularity_margins(q) for q in path.q]).min(axis=0)
    # calibration margins were 0.3 / 0.3 / 0.08 m on a 0.1 s grid; 0.25 / 0.25 / 0.06 here
    assert m[0] > 0.25 and m[1] > 0.25 and m[2] > 0.06, m
    assert rep.euler[0] > 0.25  # |sin beta_d|: away from the ZYZ representation singularity
    # continuous motion on one branch (steps of 0.02 s), 5 deg inside the nominal ranges
    # (calibrated 10 deg inside on a 0.1 s grid)
    assert np.max(np.abs(np.diff(path.q, axis=0))) < 0.05
    margin = math.radians(5.0)
    assert np.all(path.q.min(axis=0) > NOMINAL_JOINT_LIMITS[:, 0] + margin)
    assert np.all(path.q.max(axis=0) < NOMINAL_JOINT_LIMITS[:, 1] - margin)


def test_criterion2_links_2_3_enter_influence_zone(thesis_path) -> None:
    from puma_gym.robot.kinematics import joint_origins
    from puma_gym.task.obstacle import Obstacle, capsule_clearance, link_distances
    from puma_gym.task.trajectory import segment_distance

    _, path = thesis_path
    obs = Obstacle()
    d = np.array([link_distances(q, obs, params.DEFAULT_TOOL_LENGTH) for q in path.q])
    d0 = params.INFLUENCE_DISTANCE[2]
    assert d.min() < d0 - 0.05  # clearly inside D0 = 0.4 m for part of the motion
    assert d[0].min() > d0 and d[-1].min() > d0  # outside at both ends
    inside = np.flatnonzero(d.min(axis=1) < d0)
    assert 0.5 < path.t[inside[-1]] - path.t[inside[0]] < 7.0  # a part, not all, of the motion
    for q in path.q[::5]:
        o = joint_origins(q, params.DEFAULT_TOOL_LENGTH)
        assert segment_distance(o[1], o[2], obs.centre) > 0.45  # link 1 far
        assert segment_distance(o[4], o[7], obs.centre) > 0.45  # wrist-tool segment far
        c = capsule_clearance(q, obs, tool_length=params.DEFAULT_TOOL_LENGTH)
        assert min(c.values()) > 0.0  # no contact without avoidance


def test_criterion3_torques_within_limits_and_thesis_magnitude(thesis_path) -> None:
    from puma_gym.robot.dynamics import ClosedFormModel

    _, path = thesis_path
    model = ClosedFormModel(payload=310.0, tool_length=params.DEFAULT_TOOL_LENGTH, friction=True)
    tau = np.array(
        [model.inverse_dynamics(q, v, a) for q, v, a in zip(path.q, path.qd, path.qdd, strict=True)]
    )
    tmax = np.abs(tau).max(axis=0)
    limits = np.asarray(params.TORQUE_LIMITS)
    assert np.all(tmax < 0.9 * limits), tmax  # calibrated at <= 0.85 on a 0.1 s grid
    # same order of magnitude as Tab. 2.2 (10.7, 85.4, 48.7, 4.9, 14.0) on joints 1-5:
    # within a factor 2. Joint 6 (15.96 N m in the thesis) cannot be reproduced by this
    # model: the payload acts on the z6 axis and q6 is still under J+ (see the notes).
    thesis = np.array([10.6972, 85.4208, 48.6883, 4.8567, 13.9944])
    ratio = tmax[:5] / thesis
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
