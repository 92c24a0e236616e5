"""Issue 15: the thesis readings (puma_gym.readings) and the switches they drive."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

import baselines
from puma_gym.control.reference import _geometric_rows, _geometric_rows_rates
from puma_gym.plant import make_plant
from puma_gym.readings import (
    METHOD2_OPEN_LOOP_PEAK,
    METHOD2_SWITCHING_GAIN,
    Reading,
    coerce_reading,
    method2_gain_scale,
)
from puma_gym.robot.dynamics import ClosedFormModel, payload_torque
from puma_gym.robot.kinematics import frames, geometric_jacobian

RNG = np.random.default_rng(15)
Q = [RNG.uniform(-2.5, 2.5, 6) for _ in range(20)]


def test_named_readings_and_validation() -> None:
    assert Reading.named("consistent").is_consistent
    thesis = Reading.named("thesis")
    assert not thesis.is_consistent
    assert thesis.differences() == {
        "payload_jacobian": "annex3_indexing",
        "method2_gain": "below_switching_gain",
        "reference_timing": "one_period_late",
    }
    assert coerce_reading(None) == Reading.named("consistent")
    assert coerce_reading("thesis") == thesis
    with pytest.raises(ValueError, match="reading must be one of"):
        Reading.named("literal")
    with pytest.raises(ValueError, match="payload_jacobian"):
        Reading(payload_jacobian="annex3")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="reading must be"):
        coerce_reading(3)  # type: ignore[arg-type]


@pytest.mark.parametrize("q", Q[:8])
def test_geometric_payload_torque_is_minus_jv_transpose_force(q: np.ndarray) -> None:
    # independent: the geometric Jacobian's linear rows (kinematics, not the closed form)
    w = 310.0
    jv = geometric_jacobian(q)[:3]
    expected = -jv.T @ np.array([0.0, 0.0, -w])
    # 1e-9 N m: both are exact closed forms of the same geometry (rounding only)
    np.testing.assert_allclose(payload_torque(q, w), expected, atol=1e-9)


@pytest.mark.parametrize("q", Q[:8])
def test_annex3_payload_joint6_uses_joint5_axis_and_lever(q: np.ndarray) -> None:
    # Annex 3's printed last column z5 x (P6 - P5), from the MDH frames (independent of
    # the closed form): z5 = frame 5's z axis, P5 = its origin, P6 = the tool point
    w = 315.0
    fr = frames(q)
    z5, p5, pt = fr[5, :3, 2], fr[5, :3, 3], fr[-1, :3, 3]
    col6 = np.cross(z5, pt - p5)
    geo = payload_torque(q, w)
    ann = payload_torque(q, w, payload_jacobian="annex3_indexing")
    np.testing.assert_array_equal(ann[:5], geo[:5])  # columns 1-5 untouched, bit for bit
    np.testing.assert_allclose(ann[5], -col6 @ np.array([0.0, 0.0, -w]), atol=1e-9)
    assert abs(geo[5]) < 1e-12  # the consistent model: no payload moment about z6
    np.testing.assert_allclose(ann[5], geo[4], atol=1e-12)  # = joint 5's moment


def test_closed_form_model_carries_the_reading() -> None:
    q, qd = Q[0], RNG.normal(size=6)
    geo = ClosedFormModel(payload=310.0)
    ann = ClosedFormModel(payload=310.0, payload_jacobian="annex3_indexing")
    d = ann.bias(q, qd) - geo.bias(q, qd)
    np.testing.assert_array_equal(d[:5], 0.0)
    np.testing.assert_allclose(d[5], payload_torque(q, 310.0, payload_jacobian="annex3_indexing")[5])
    assert "annex3_indexing" in repr(ann) and "payload_jacobian" not in repr(geo)
    with pytest.raises(ValueError, match="payload_jacobian"):
        ClosedFormModel(payload_jacobian="x")


def test_plants_apply_the_annex3_payload_on_joint6() -> None:
    q0 = np.array([-1.8, 1.3, -1.0, 0.2, -1.0, 0.0])
    tau = np.zeros(6)
    for backend in ("analytic", "mujoco"):
        geo = make_plant(backend, payload=315.0)
        ann = make_plant(backend, payload=315.0, reading="thesis")
        # the payload setter and set_mismatch rebuild the analytic model: the reading survives
        ann.payload = 300.0
        ann.set_mismatch(1.0, 1.0)
        ann.payload = 315.0
        for p in (geo, ann):
            p.reset(q0)
            p.step(tau)
        # joint 6 has a66 = 0.19 kg m^2 and no inertial coupling in the closed form: after one
        # 1 ms step from rest, qd6 = -g6 dt / a66 (to O(dt^2)); MuJoCo's link-data a66 differs
        g6 = payload_torque(q0, 315.0, payload_jacobian="annex3_indexing")[5]
        dqd6 = ann.qd[5] - geo.qd[5]
        assert np.sign(dqd6) == -np.sign(g6) and abs(dqd6) > 0.5 * abs(g6) * 1e-3 / 0.25
        if backend == "analytic":
            np.testing.assert_allclose(dqd6, -g6 * 1e-3 / 0.19, rtol=1e-2)
        else:
            np.testing.assert_allclose(ann._qfrc_applied[5], -g6, rtol=1e-12)


def test_consistent_reading_is_bit_for_bit_the_default() -> None:
    for ctrl, av in (("smc_mdi1", "repulsive_velocity"), ("smc_mdd2", "repulsive_torques"), ("casif1", "none")):
        a = baselines.make_stack(ctrl, av)
        b = baselines.make_stack(ctrl, av, reading="consistent")
        q = None
        for k in range(30):
            t = k * 1e-3
            if q is None:
                a.reset(), b.reset()
                q = a.reference.reset().q_d.copy()
            qd = np.zeros(6)
            ta, tb = a.step(t, q, qd, 1e-3).tau_cmd, b.step(t, q, qd, 1e-3).tau_cmd
            np.testing.assert_array_equal(ta, tb)


def test_thesis_reading_runs_compiled_and_sets_the_nominal_model() -> None:
    """The thesis reading (H1 + H4) has a kernel; H3 (geometric rows) has the numpy path
    only, and asking for the compiled one is refused naming the reading."""
    with pytest.raises(ValueError, match="needs control_dt"):
        baselines.make_stack("smc_mdi1", reading="thesis")  # one_period_late needs the period
    stack = baselines.make_stack("smc_mdi1", reading="thesis", control_dt=1e-3)
    assert stack.controller.model.payload_jacobian == "annex3_indexing"
    assert stack.reference.trajectory.delay == 1e-3
    assert stack.backend == "compiled" and Reading.named("thesis").has_kernel
    rows = Reading(name="rows", reference_jacobian="geometric_rows")
    assert not rows.has_kernel
    rows_stack = baselines.make_stack("smc_mdi1", reading=rows)
    assert rows_stack.backend == "numpy"  # the default for a reading without a kernel
    with pytest.raises(ValueError, match="no kernel for reading .rows."):
        rows_stack.fast = True
    stack.set_scenario(stack._obstacle, 250.0)  # a payload change keeps the reading
    assert stack.controller.model.payload_jacobian == "annex3_indexing"
    assert stack.controller.model.payload == 250.0
    consistent = baselines.make_stack("smc_mdi1")
    assert consistent.controller.model.payload_jacobian == "geometric"


def test_method2_gain_reading() -> None:
    rd = Reading(method2_gain="below_switching_gain")
    g = method2_gain_scale(rd)
    base = method2_gain_scale(Reading())
    for link in (2, 3):
        assert g[link] == pytest.approx(base[link] * METHOD2_SWITCHING_GAIN / METHOD2_OPEN_LOOP_PEAK)
    stack = baselines.make_stack("smc_mdi1", "repulsive_torques", reading=rd)
    assert stack.avoidance.gain == pytest.approx(g)
    with pytest.raises(ValueError, match="conflicts with reading.method2_gain"):
        baselines.make_stack("smc_mdi1", "repulsive_torques", reading=rd, avoidance_params={"gain": 1.0})


def test_method2_open_loop_peak_constant_is_measured() -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
    from thesis_readings import method2_peak

    # the constant is the tool's measurement rounded to 0.01 N m
    assert method2_peak() == pytest.approx(METHOD2_OPEN_LOOP_PEAK, abs=0.01)


@pytest.mark.parametrize("q", Q[:4])
def test_geometric_rows_rates_are_the_time_derivative(q: np.ndarray) -> None:
    # d/dt (Jg(q)+ r(t)) along q_dot = qd0, by central differences in t (independent of the
    # Jacobian-rate formula); h = 1e-5 s, truncation ~h^2 |d3/dt3| ~1e-9, tolerance 1e-6
    r = RNG.normal(size=5) * 0.2
    rdot = RNG.normal(size=5)
    qd0, qdd0 = _geometric_rows_rates(q, 0.05625, r, rdot)
    jac = _geometric_rows(q, 0.05625)
    np.testing.assert_allclose(jac @ qd0, r, atol=1e-12)

    def f(h: float) -> np.ndarray:
        qq = q + h * qd0 + 0.5 * h * h * qdd0
        jj = _geometric_rows(qq, 0.05625)
        return jj.T @ np.linalg.solve(jj @ jj.T, r + h * rdot)

    h = 1e-5
    np.testing.assert_allclose(qdd0, (f(h) - f(-h)) / (2 * h), atol=1e-6)


def test_geometric_rows_reading_moves_joints_1_to_3_under_self_motion() -> None:
    rd = Reading(reference_jacobian="geometric_rows")
    stack = baselines.make_stack("smc_mdi1", "repulsive_velocity", reading=rd)
    assert stack.reference.velocity_jacobian == "geometric_rows"
    q = stack.reference.reset().q_d
    jac = stack.reference.jacobian(q)
    n = np.eye(6) - np.linalg.pinv(jac) @ jac
    # the geometric rows' null space is a rotation about the world vertical through the
    # tool point: it involves joints 1-3 (the Euler task's is joint 6 alone)
    assert np.linalg.norm(n[:3, :3]) > 1e-3
    with pytest.raises(ValueError, match="geometric_rows"):
        stack.reference.fast = True
    with pytest.raises(ValueError, match="needs mode='thesis'"):
        baselines.make_stack("smc_mdi1", reading=rd, reference_mode="clik")


def test_offline_only_fields_are_refused_where_they_would_be_ignored() -> None:
    for rd in (Reading(solver="variable_step"), Reading(trajectory_extent="figure_2_4")):
        with pytest.raises(ValueError, match="make_stack: Reading fields"):
            baselines.make_stack("smc_mdi1", reading=rd)
        with pytest.raises(ValueError, match="make_plant: Reading fields"):
            make_plant("analytic", reading=rd)


def test_reading_dataclass_is_frozen() -> None:
    rd = Reading.named("thesis")
    with pytest.raises(dataclasses.FrozenInstanceError):
        rd.solver = "variable_step"  # type: ignore[misc]


def test_the_thesis_reading_through_the_public_api() -> None:
    """Issue 15's check: ``gym.make(..., reading="thesis")`` + ``baselines.make(...,
    reading="thesis")``. Under the thesis reading joint 6 holds joint 5's payload moment
    (Annex 3's last column), so the two torques are within 30 % of each other as in every
    thesis table (tau_6 / tau_5 is 0.88-1.14 there); under the consistent reading tau_6 is
    the rounding of zero (the tool point is on z6)."""
    import gymnasium as gym

    from leaderboard.thesis import run_reading_cell, thesis_cells

    cell = next(c for c in thesis_cells("analytic", quick=True) if c.agent.name == "smc_mdi1/none")
    env = gym.make("Puma560Avoid-v0", plant="analytic", reading="thesis")
    assert env.unwrapped.reading.name == "thesis"
    env.close()
    row, _ = run_reading_cell(cell, Reading.named("thesis"))
    assert row["status"] == "ok", row
    assert 0.7 < row["max_tau_6"] / row["max_tau_5"] < 1.3
    row0, _ = run_reading_cell(cell, Reading.named("consistent"))
    assert row0["status"] == "ok" and row0["max_tau_6"] < 1e-6
    with pytest.raises(ValueError, match="reading"):
        gym.make("Puma560Avoid-v0", reading="thesys")


def test_delayed_trajectory_is_the_trajectory_seen_late() -> None:
    """DelayedTrajectory.sample(t) is the plain trajectory's sample at t - delay (the start
    held before it), bit for bit; it is not a file format and compares with its delay."""
    import copy
    import pickle

    from puma_gym.task.trajectory import DelayedTrajectory, thesis_trajectory

    plain = thesis_trajectory()
    late = DelayedTrajectory(plain, 1e-3)
    for t in (0.0, 5e-4, 1e-3, 2.5, 7.9995, 8.0, 8.0005, 9.0):
        for got, want in zip(late.sample(t), plain.sample(t - 1e-3), strict=True):
            assert np.array_equal(got, want), t
    ts = np.linspace(0.0, 8.01, 301)
    for got, want in zip(late.sample_many(ts), plain.sample_many(ts - 1e-3), strict=True):
        assert np.array_equal(got, want)
    assert late != plain and plain != late and late == DelayedTrajectory(plain, 1e-3)
    assert late != DelayedTrajectory(plain, 2e-3)
    assert hash(late) == hash(DelayedTrajectory(plain, 1e-3))
    assert pickle.loads(pickle.dumps(late)) == late == copy.deepcopy(late)
    with pytest.raises(TypeError, match="not a file format"):
        late.to_json()
    for bad in (0.0, -1e-3, 0.2, float("nan")):
        with pytest.raises(ValueError, match="delay"):
            DelayedTrajectory(plain, bad)
    twice = DelayedTrajectory(late, 2e-3)  # the wrapped object's own sample: delays add
    for got, want in zip(twice.sample(1.0), plain.sample(1.0 - 3e-3), strict=True):
        assert np.array_equal(got, want)
    with pytest.raises(ValueError, match="Trajectory"):
        DelayedTrajectory(object(), 1e-3)  # type: ignore[arg-type]


def test_delayed_trajectory_keeps_a_subclass_sample() -> None:
    """A Trajectory subclass that overrides sample() is seen late, not replaced by its knots'
    polynomial (review of 928ee27: the first version rebuilt it from the knots)."""
    from puma_gym.task.trajectory import DelayedTrajectory, thesis_trajectory

    class Raised(type(thesis_trajectory())):  # type: ignore[misc]
        __slots__ = ()

        def sample(self, t):  # noqa: ANN001, ANN202 - the test's override
            x, v, a = super().sample(t)
            x[2] += 0.01
            return x, v, a

    base = thesis_trajectory()
    raised = Raised(
        base.duration, *base.position_knots, alpha=base.angle_knots("alpha"),
        beta=base.angle_knots("beta"), gamma=base.angle_knots("gamma"),
    )
    late = DelayedTrajectory(raised, 1e-3)
    assert late.sample(2.0)[0][2] == raised.sample(2.0 - 1e-3)[0][2]
    assert late.sample(2.0)[0][2] == base.sample(2.0 - 1e-3)[0][2] + 0.01
    stack = baselines.make_stack("smc_mdi1", trajectory=raised, reading="thesis", control_dt=1e-3)
    assert stack.reference.trajectory.wrapped is raised
    with pytest.raises(ValueError, match="control_dt"):  # checked under every reading
        baselines.make_stack("smc_mdi1", control_dt=-1.0)


def test_one_period_late_reference_adds_the_kinematic_lag() -> None:
    """H6 against an independent computation: with ``reference_timing="one_period_late"``
    the law tracks X_d(t - h), so the measured error is the consistent run's own error plus
    X_d(t) - X_d(t - h), computed here from the trajectory alone (h = 1 ms, analytic
    plant, smc_mdi1, 0.5 s). Tolerance: the law does not respond to a shifted reference
    exactly as to the true one while the arm breaks away from rest against Coulomb friction
    (measured: 3.0 % of the lag's peak at 26-35 ms), so 5 % of the peak over the whole
    window and 1 % after the first 0.1 s (measured 0.5 %)."""
    from leaderboard.thesis import run_reading_cell, thesis_cells
    from puma_gym.task.trajectory import thesis_trajectory

    cell = next(c for c in thesis_cells("analytic", quick=True) if c.agent.name == "smc_mdi1/none")
    row, late = run_reading_cell(cell, Reading(name="h6", reference_timing="one_period_late"))
    row0, base = run_reading_cell(cell, Reading.named("consistent"))
    assert row["status"] == row0["status"] == "ok"
    traj = thesis_trajectory()
    t = late["t"].to_numpy()
    assert np.array_equal(t, base["t"].to_numpy())
    lag = np.array([traj.sample(x)[0][:3] - traj.sample(x - 1e-3)[0][:3] for x in t]) * 1e3
    for i, axis in enumerate("xyz"):
        got = late[f"e_{axis}_mm"].to_numpy() - base[f"e_{axis}_mm"].to_numpy()
        peak = np.max(np.abs(lag[:, 0]))
        assert np.max(np.abs(got - lag[:, i])) <= 0.05 * peak, axis
        assert np.max(np.abs(got - lag[:, i])[t > 0.1]) <= 0.01 * peak, axis
    assert row["max_e_x_mm"] > 5 * row0["max_e_x_mm"]  # the lag dominates the law's error
