"""Scenario tiers (issue 14): the version-2 file's bad-input refusals, the planner's
geometry against independent computations, and the blocking tier's collisions.

Bad input: each malformed / unreachable / start-intersecting field gives an error naming
the scenario and the field; the CLI exits 2 and writes nothing.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from leaderboard import planner, tiers
from leaderboard.scenarios import content_hash
from puma_gym.robot import params
from puma_gym.task.obstacle import link_points

SHIPPED = tiers.DEFAULT_OUT


def _doc(scenarios: list[dict]) -> dict:
    doc = {"format": tiers.FORMAT, "description": "test", "scenarios": scenarios}
    doc["sha256"] = content_hash(doc)
    return doc


NEAR = {"name": "near-x", "tier": "near", "task": "position",
        "obstacle_centre": [-0.25, -0.5, -0.4], "payload": None}


def _write(tmp_path: Path, scenarios: list[dict], raw: str | None = None) -> Path:
    p = tmp_path / "set.json"
    p.write_text(raw if raw is not None else json.dumps(_doc(scenarios)))
    return p


def test_a_valid_minimal_file_loads(tmp_path: Path) -> None:
    ts = tiers.load_tier_set(_write(tmp_path, [NEAR]))
    assert [s.name for s in ts.scenarios] == ["near-x"]
    assert ts.scenarios[0].to_scenario().group == "eval"


# a small sphere just outside the shoulder O2 at the start configuration: clear of the
# base column (its radial distance 0.256 m > 0.2 + 0.03 m), inside link 2's capsule
def _on_link2_at_start() -> list[float]:
    q0 = planner.nominal_run("position").q_d[0]
    o2 = link_points(q0[None])[0][0]
    return [round(float(v), 4) for v in 1.05 * o2]


TRAJ_OUT_OF_REACH = {
    "format": "puma_gym.trajectory", "format_version": 1,
    "units": {"time": "s", "position": "m", "angle": "rad"}, "duration": 8.0,
    "position": {"t": [0.0, 8.0], "xyz": [[0.216, -0.15, 0.0715], [1.5, 0.0, 0.0]]},
    "alpha": {"t": [0.0, 8.0], "value": [1.1633, 0.2731]},
    "beta": {"t": [0.0, 8.0], "value": [0.7077, 1.0136]},
    "gamma": {"t": [0.0, 8.0], "value": [-2.98, -2.83]},
}


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"tier": "blockng"}, "'tier' must be one of"),
        ({"tier": None}, "'tier' must be one of"),
        ({"task": "pos"}, "task must be one of"),
        ({"obstacle_centre": [0.0, 0.0]}, "obstacle_centre must be 3 numbers"),
        ({"obstacle_centre": [0.0, 0.0, 0.0]}, "field 'obstacle_centre': the obstacle at t = 0 "
         "puts the obstacle"),
        ({"obstacle_centre": "START"}, "field 'obstacle_centre': the obstacle at t = 0 makes the "
         "obstacle"),
        ({"colour": "red"}, "unknown fields ['colour']"),
        ({"trajectory": [1, 2]}, "field 'trajectory' must be a JSON object"),
        ({"trajectory": {"format": "puma_gym.trajectory"}}, "field 'trajectory' is malformed"),
        ({"trajectory": TRAJ_OUT_OF_REACH}, "field 'trajectory'"),
        ({"obstacle_path": {"kind": "linear", "start": [-0.25, -0.5, -0.4], "radius": 0.1,
                            "end": [-0.25, -0.5, 0.6], "t0": 0.0, "t1": 1.0}},
         "field 'obstacle_path' is malformed: obstacle path peak speed"),
        ({"obstacle_path": {"kind": "periodic", "start": [-0.2, -0.5, -0.4], "radius": 0.1,
                            "amplitude": [0.1, 0, 0], "period": 8.0}},
         "field 'obstacle_path' must start at obstacle_centre"),
        ({"tier": "moving_obstacle"}, "tier 'moving_obstacle' needs the field 'obstacle_path'"),
        ({"tier": "moving_obstacle", "obstacle_path": [1, 2]},
         "field 'obstacle_path' must be a JSON object"),
        ({"tier": "moving_obstacle", "obstacle_path": {"kind": "spiral"}},
         "field 'obstacle_path' is malformed: obstacle path kind must be one of"),
        # unreachable: it drives into the robot base at t ~ 4 s (a valid speed)
        ({"tier": "moving_obstacle", "obstacle_path": {
            "kind": "linear", "start": [-0.25, -0.5, -0.4], "end": [0.0, -0.1, -0.4],
            "t0": 2.0, "t1": 6.0, "radius": 0.1}},
         "field 'obstacle_path': the obstacle at t = 4."),
        ({"tier": "moving_obstacle", "obstacle_path": "START_PATH"},
         "field 'obstacle_path': the obstacle at t = 0 s makes the obstacle"),
        ({"tier": "random_trajectory"}, "tier 'random_trajectory' needs the field 'trajectory'"),
        ({"tier": "blocking"}, "tier 'blocking' needs the field 'blocking'"),
        ({"tier": "blocking", "blocking": {"nominal_min_clearance_m": 0.05}},
         "field 'blocking': nominal_min_clearance_m must be a negative number"),
        ({"tier": "blocking", "blocking": {"nominal_min_clearance_m": -0.02}},
         "field 'proof' is required"),
        ({"proof": {"plan": "x"}}, "field 'proof' belongs to the blocking tier only"),
        ({"tier": "nominal", "mismatch": 0.1}, "field 'tier' 'nominal' is the thesis scenario"),
        ({"tier": "moving_blocking"}, "tier 'moving_blocking' needs the field 'obstacle_path'"),
        ({"tier": "moving_blocking", "task": "thesis", "obstacle_path": "REST_PATH"},
         "field 'task': tier 'moving_blocking' is for the redundant tasks"),
        ({"tier": "moving_blocking", "obstacle_path": "REST_PATH"},
         "field 'proof' is required for tier 'moving_blocking'"),
        ({"tier": "moving_blocking", "obstacle_path": "REST_PATH", "proof": {"plan": "x"}},
         "field 'proof' lacks ['planned_min_clearance_m'"),
        ({"tier": "moving_blocking", "obstacle_path": "REST_PATH",
          "blocking": {"nominal_min_clearance_m": -0.02}},
         "field 'blocking' does not belong to tier 'moving_blocking'"),
        ({"tier": "moving_obstacle", "obstacle_path": "REST_PATH", "proof": {"plan": "x"}},
         "field 'proof' belongs to the blocking tier only"),
    ],
)
def test_bad_scenario_field_is_refused_naming_scenario_and_field(
    tmp_path: Path, change: dict, field: str
) -> None:
    entry = {**NEAR, **copy.deepcopy(change)}
    if entry.get("obstacle_centre") == "START":
        entry["obstacle_centre"] = _on_link2_at_start()
        entry["obstacle_radius"] = 0.03
    if entry.get("obstacle_path") == "REST_PATH":  # a valid path: the sphere at rest at NEAR's
        entry["obstacle_path"] = {"kind": "linear", "start": NEAR["obstacle_centre"],
                                  "end": NEAR["obstacle_centre"], "t0": 0.0, "t1": 1.0,
                                  "radius": params.OBSTACLE_RADIUS}
    if entry.get("obstacle_path") == "START_PATH":  # a path that starts inside link 2
        c = _on_link2_at_start()
        entry.update(obstacle_centre=c, obstacle_radius=0.03, obstacle_path={
            "kind": "periodic", "start": c, "amplitude": [0.0, 0.0, 0.01], "period": 4.0,
            "radius": 0.03})
    p = _write(tmp_path, [entry])
    with pytest.raises(tiers.TierFileError) as err:
        tiers.load_tier_set(p)
    msg = str(err.value)
    assert "scenario 'near-x'" in msg and str(p) in msg
    assert field in msg, msg


def test_unreachable_trajectory_names_the_field(tmp_path: Path) -> None:
    p = _write(tmp_path, [{**NEAR, "trajectory": TRAJ_OUT_OF_REACH}])
    with pytest.raises(tiers.TierFileError, match="scenario 'near-x': field 'trajectory'.*unreach"):
        tiers.load_tier_set(p)


@pytest.mark.parametrize(
    ("raw", "needle"),
    [
        ("{not json", "is not valid JSON"),
        (json.dumps({"format": "puma-gym-scenarios/1", "scenarios": []}), "is not a puma-gym"),
        (json.dumps({"format": tiers.FORMAT, "scenarios": [NEAR], "sha256": "0" * 64}),
         "does not match the hash"),
        (json.dumps(_doc([])), "non-empty list"),
        (json.dumps(_doc([NEAR, NEAR])), "duplicate scenario names ['near-x']"),
    ],
)
def test_bad_file_is_refused(tmp_path: Path, raw: str, needle: str) -> None:
    with pytest.raises(tiers.TierFileError) as err:
        tiers.load_tier_set(_write(tmp_path, [], raw=raw))
    assert needle in str(err.value)


def test_oversized_file_is_refused_before_reading(tmp_path: Path) -> None:
    p = tmp_path / "big.json"
    p.write_bytes(b" " * (tiers.MAX_FILE_BYTES + 1))
    with pytest.raises(tiers.TierFileError, match="more than the"):
        tiers.load_tier_set(p)


def test_cli_check_exits_2_and_names_the_field(tmp_path: Path, capsys) -> None:
    p = _write(tmp_path, [{**NEAR, "tier": "blockng"}])
    before = sorted(tmp_path.iterdir())
    assert tiers.main(["--check", str(p)]) == 2
    err = capsys.readouterr().err
    assert "scenario 'near-x'" in err and "'tier'" in err
    assert sorted(tmp_path.iterdir()) == before  # nothing written


@pytest.mark.parametrize(
    "argv",
    [["--out", "X", "--tasks", "thesis,pos"], ["--out", "X", "--seed", "-1"],
     ["--out", "X", "--n", "0"], [], ["--out", "X", "--check", "Y"], ["--bogus"]],
)
def test_cli_bad_arguments_exit_2_and_write_nothing(tmp_path: Path, argv: list[str]) -> None:
    argv = [str(tmp_path / a) if a in ("X", "Y") else a for a in argv]
    assert tiers.main(argv) == 2
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------------------------------
# Planner geometry against independent computations
# ---------------------------------------------------------------------------------------


def test_vectorised_clearance_matches_capsule_clearance() -> None:
    from puma_gym.task.obstacle import Obstacle, capsule_clearance

    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (50, 6))
    c = rng.uniform(-0.6, 0.6, (50, 3))
    got = np.array([planner.link_clearances(q[i : i + 1], c[i], 0.08)[0] for i in range(50)])
    ref = np.array([list(capsule_clearance(q[i], Obstacle(c[i], 0.08)).values()) for i in range(50)])
    assert np.allclose(got, ref, atol=1e-12)  # same closed form: rounding only


def test_vectorised_ik_matches_ik_pose_and_realises_the_task() -> None:
    from puma_gym.robot.ik import branch_of, ik_pose
    from puma_gym.robot.kinematics import tool_pose

    nom = planner.nominal_run("position")
    coef = np.full((2, planner.N_COEF - 2), 0.3)
    q = planner.planned_path(nom, coef)
    rot, _ = planner._offset_rotations("position", coef, len(nom.t), float(nom.t[-1]))
    b = branch_of(nom.q_d[0])
    for k in range(0, len(q), 40):
        target = nom.tool[k].copy()
        target[:3, :3] = rot[k] @ target[:3, :3]
        dq = (ik_pose(target, nom.tool_length, b) - q[k] + np.pi) % (2 * np.pi) - np.pi
        assert np.max(np.abs(dq)) < 1e-9
        # the planned path keeps the tool point of the nominal run (task-exact): forward
        # kinematics, an independent computation, to 1e-12 m
        assert np.allclose(tool_pose(q[k], nom.tool_length)[:3, 3], nom.tool[k][:3, 3], atol=1e-12)
    assert np.allclose(q[0], nom.q_d[0], atol=1e-12)  # starts at the start configuration


def test_plan_interface_is_the_generic_self_motion_default() -> None:
    """The plans' interface is what ``Puma560Avoid-v0`` in self-motion mode defaults to
    (the tiers were generated and verified there) and matches ``STEP_DT``."""
    from puma_gym.envs.config import EnvConfig

    cfg = EnvConfig.from_kwargs(action_mode="self_motion")
    for key, value in planner.PLAN_INTERFACE.items():
        assert getattr(cfg, key) == value, key
    assert planner.PLAN_INTERFACE["action_repeat"] * cfg.control_dt == pytest.approx(planner.STEP_DT)


def test_nominal_run_is_the_env_run() -> None:
    """The planner's nominal run is the arm's motion in the env with a zero input: the
    measured q follows it to 1e-5 rad (measured 3.6e-7 rad over the whole episode: the base
    controller's tracking error; a different reference would differ by 1e-3 rad or more)."""
    import gymnasium as gym

    import puma_gym  # noqa: F401

    nom = planner.nominal_run("position")
    env = gym.make("Puma560AvoidRedundant-v0", **planner.PLAN_INTERFACE)
    env.reset(seed=0)
    for k in range(1, 201):
        _, _, term, trunc, info = env.step(np.zeros(6, np.float32))
        assert np.allclose(info["q"], nom.q_d[k], atol=1e-5), k
    env.close()


# ---------------------------------------------------------------------------------------
# The shipped set
# ---------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shipped() -> tiers.TierSet:
    if not SHIPPED.exists():
        pytest.fail(f"{SHIPPED} is not shipped")
    return tiers.load_tier_set(SHIPPED)


def test_shipped_set_loads_and_keeps_the_thesis_scenario(shipped: tiers.TierSet) -> None:
    from leaderboard.scenarios import load_scenarios

    v1 = load_scenarios()  # the version-1 set still loads
    thesis_v1 = v1.by_name("thesis")
    assert shipped.by_name("thesis").to_scenario() == thesis_v1
    counts = {t: len(shipped.tier(t)) for t in tiers.GENERATED_TIERS}
    assert counts["near"] >= 10 and counts["mismatch"] >= 10 and counts["nominal"] == 3


def test_shipped_blocking_redundant_scenarios_have_verified_proofs(shipped: tiers.TierSet) -> None:
    from leaderboard.planned import load_plans

    plans = load_plans(shipped.plan_file)
    for s in shipped.tier("blocking"):
        assert s.blocking is not None and s.blocking["nominal_min_clearance_m"] < 0
        if s.task in tiers.REDUNDANT_TASKS:
            assert s.proof is not None
            rec = plans[s.proof["plan"]].record
            assert rec["verification"]["ok"] and rec["verification"]["min_clearance_m"] > 0


def _run_zero(s: tiers.TierScenario) -> str | None:
    term, _ = tiers._zero_action_run(tiers._self_motion_kwargs(s))
    return term


def test_a_few_blocking_scenarios_collide_without_avoidance(shipped: tiers.TierSet) -> None:
    """Independent check: the base controller smc_mdi1, zero self-motion, through the env."""
    by_task: dict[str, tiers.TierScenario] = {}
    for s in shipped.tier("blocking"):
        by_task.setdefault(s.task, s)
    assert by_task
    for s in by_task.values():
        assert _run_zero(s) == "collision", s.name


@pytest.mark.slow
def test_every_blocking_scenario_collides_without_avoidance(shipped: tiers.TierSet) -> None:
    for s in shipped.tier("blocking"):
        assert _run_zero(s) == "collision", s.name


def test_planned_reference_solves_one_blocking_scenario(shipped: tiers.TierSet) -> None:
    """The replay of one shipped proof through the env: collision-free, task-exact."""
    from leaderboard.planned import PlannedSelfMotionPolicy

    s = next(s for s in shipped.tier("blocking") if s.task == "position")
    v = planner.verify_plan(tiers._self_motion_kwargs(s), PlannedSelfMotionPolicy(shipped.plan_file))
    assert v.ok and v.termination is None and v.min_clearance > 0.0, v


@pytest.mark.slow
def test_planned_reference_solves_every_redundant_blocking_scenario(shipped: tiers.TierSet) -> None:
    from leaderboard.planned import PlannedSelfMotionPolicy

    pol = PlannedSelfMotionPolicy(shipped.plan_file)
    for s in shipped.tier("blocking"):
        if s.task in tiers.REDUNDANT_TASKS:
            v = planner.verify_plan(tiers._self_motion_kwargs(s), pol)
            assert v.ok, (s.name, v)


def test_planned_policy_refuses_a_scenario_without_plan(shipped: tiers.TierSet) -> None:
    from leaderboard.planned import PlannedSelfMotionPolicy

    pol = PlannedSelfMotionPolicy(shipped.plan_file)
    obs = np.zeros(30)
    obs[21:24] = params.OBSTACLE_CENTRE  # obstacle block of the position task (m = 3)
    with pytest.raises(ValueError, match="no unique plan"):
        pol.predict(obs)


def _plan_observation(entry, size: int, trajectory) -> np.ndarray:
    """An observation at t = 0 with the plan's obstacle centre and the desired pose of
    ``trajectory`` (every other entry zero)."""
    from puma_gym.envs.observation import (
        ANGLE_SCALE,
        POSITION_SCALE,
        TASK_INDEX,
        ObservationLayout,
    )

    m = 3 if entry.task == "position" else 5
    layout = ObservationLayout(m, size != ObservationLayout(m).size)
    s = layout.slices()
    obs = np.zeros(layout.size)
    obs[s["obstacle_centre"]] = np.asarray(entry.obstacle_centre) / POSITION_SCALE
    scale = np.array([POSITION_SCALE] * 3 + [ANGLE_SCALE] * (m - 3))
    obs[s["task_desired"]] = trajectory.sample(0.0)[0][TASK_INDEX[entry.task]] / scale
    return obs


def test_planned_policy_reads_the_moving_layout(shipped: tiers.TierSet) -> None:
    """The plan is recognised in the static layout (30 entries on the position task) and in
    the moving one (33: the velocity after the centre), so a proof can be replayed in a
    moving_obstacle=True env; other sizes refuse."""
    from leaderboard.planned import PlannedSelfMotionPolicy
    from puma_gym.task.trajectory import thesis_trajectory

    pol = PlannedSelfMotionPolicy(shipped.plan_file)
    entry = next(e for e in pol.plans.values() if e.task == "position" and e.trajectory is None)
    for size in (30, 33):
        assert pol._select(_plan_observation(entry, size, thesis_trajectory())) is entry
    with pytest.raises(ValueError, match="no unique plan"):
        pol._select(np.zeros(31))


def test_planned_policy_tells_a_plan_from_another_path_at_its_centre(
    shipped: tiers.TierSet,
) -> None:
    """A plan made on a random tool path is not replayed on the thesis path with the same
    obstacle centre (review finding: the centre alone selected it): the desired pose in the
    observation must be the plan's path's."""
    from leaderboard.planned import PlannedSelfMotionPolicy
    from puma_gym.task.trajectory import thesis_trajectory

    pol = PlannedSelfMotionPolicy(shipped.plan_file)
    entry = next(e for e in pol.plans.values() if e.trajectory is not None)
    size = 30 if entry.task == "position" else 36
    assert pol._select(_plan_observation(entry, size, entry.trajectory)) is entry
    with pytest.raises(ValueError, match="no unique plan"):
        pol._select(_plan_observation(entry, size, thesis_trajectory()))


def test_moving_planner_with_a_sphere_at_rest_is_the_static_planner() -> None:
    """``plan_self_motion`` takes one centre per instant of the nominal run (a moving
    obstacle, ``planner.path_centres``); the same centre at every instant gives the static
    search's result exactly."""
    nominal = planner.nominal_run("position")
    centre = np.asarray(params.OBSTACLE_CENTRE)
    a = planner.plan_self_motion("position", centre, 0.1, seed=3, max_evaluations=40)
    b = planner.plan_self_motion(
        "position", np.tile(centre, (len(nominal.t), 1)), 0.1, seed=3, max_evaluations=40
    )
    assert np.array_equal(a.coef, b.coef) and a.min_clearance == b.min_clearance


def _generate_small(out_dir: Path) -> dict:
    out = out_dir / "set.json"
    assert tiers.main(["--out", str(out), "--n", "1", "--tasks", "thesis"]) == 0
    return json.loads(out.read_text())


def test_cli_generates_a_loadable_set(tmp_path: Path) -> None:
    """A small generation (1 scenario per tier, one random path, thesis task: no planner)
    end to end."""
    doc = _generate_small(tmp_path)
    ts = tiers.load_tier_set(tmp_path / "set.json")
    # moving_blocking is for the redundant tasks only (none here)
    assert {s.tier for s in ts.scenarios} == set(tiers.TIERS) - {"moving_blocking"}
    assert doc["report"]["counts"] == {
        "near/thesis": 1, "mismatch/thesis": 1, "blocking/thesis": 1,
        "moving_obstacle/thesis": 1, "random_trajectory/thesis": 2,  # one path: near, blocking
    }
    assert (tmp_path / "planned" / "planned_self_motion.json").exists()


@pytest.mark.slow
def test_generation_is_seeded(tmp_path: Path) -> None:
    a = _generate_small(tmp_path / "a")
    b = _generate_small(tmp_path / "b")
    assert a["scenarios"] == b["scenarios"] and a["sha256"] == b["sha256"]


# ---------------------------------------------------------------------------------------
# The moving-obstacle tier
# ---------------------------------------------------------------------------------------


def test_shipped_moving_tier_is_stated_and_collides_without_avoidance(
    shipped: tiers.TierSet,
) -> None:
    """>= 10 per redundant task, peak speed <= 0.3 m/s, clear at t = 0 (the loader's
    check), and, independently of the generator (MuJoCo plant here, the generator ran the
    analytic one), the base controller without avoidance collides on one per task."""
    from puma_gym.task.obstacle import MAX_OBSTACLE_SPEED, MovingObstacle

    moving = shipped.tier("moving_obstacle")
    for task in ("position", "vertical_free"):
        assert sum(s.task == task for s in moving) >= 10
    first: dict[str, tiers.TierScenario] = {}
    for s in moving:
        path = MovingObstacle.from_dict(s.obstacle_path)
        assert path.max_speed <= MAX_OBSTACLE_SPEED
        first.setdefault(s.task, s)
    for s in first.values():
        assert _run_zero(s) == "collision", s.name


def test_extending_the_moving_tier_keeps_every_other_entry(tmp_path: Path) -> None:
    """--extend-moving redraws only the moving tier: the other entries stay byte-identical
    and a full generation with the same seed gives the same moving entries."""
    doc = _generate_small(tmp_path)
    path = tmp_path / "set.json"
    before = [e for e in doc["scenarios"] if e["tier"] != "moving_obstacle"]
    assert tiers.main(["--extend-moving", str(path), "--n", "1"]) == 0
    after = json.loads(path.read_text())
    assert [e for e in after["scenarios"] if e["tier"] != "moving_obstacle"] == before
    moving = [e for e in after["scenarios"] if e["tier"] == "moving_obstacle"]
    assert moving == [e for e in doc["scenarios"] if e["tier"] == "moving_obstacle"]
    tiers.load_tier_set(path)


def test_cli_extend_moving_refuses_a_bad_file(tmp_path: Path, capsys) -> None:
    p = _write(tmp_path, [{**NEAR, "tier": "moving_obstacle"}])
    text = p.read_text()
    assert tiers.main(["--extend-moving", str(p)]) == 2
    assert "needs the field 'obstacle_path'" in capsys.readouterr().err
    assert p.read_text() == text and sorted(tmp_path.iterdir()) == [p]  # nothing written


def test_moving_candidate_paths_cross_link_3_and_respect_the_limits() -> None:
    """The generator's geometry against brute force: each accepted candidate's path has a
    peak speed <= 0.3 m/s, is clear at t = 0 and brings the sphere into link 3's capsule
    along the nominal run (capsule_clearance, numpy, at the path's position)."""
    from puma_gym.task.obstacle import MovingObstacle, capsule_clearance

    run = tiers._run_geometry("position", params.DEFAULT_TOOL_LENGTH)
    cfg = tiers.GENERATOR["moving_obstacle"]
    rng = np.random.default_rng(0)
    accepted = 0
    for _ in range(60):
        cand, why = tiers._moving_candidate(rng, run, cfg, params.DEFAULT_TOOL_LENGTH, 8.0)
        if cand is None:
            assert why in tiers._MOVING_DROP_REASONS
            continue
        accepted += 1
        path = MovingObstacle.from_dict(cand["path"])
        assert path.max_speed <= 0.3
        assert min(capsule_clearance(run["q"][0], path.at(0.0)).values()) >= 0.03
        worst = min(min(capsule_clearance(q, path.at(float(t))).values())
                    for q, t in zip(run["q"][::5], run["t"][::5], strict=True))
        assert worst < 0.01  # sampled every 50 ms: within 1 cm of the exact minimum (< 0)
        assert cand["nominal_min_clearance_m"] < 0.0
    assert accepted >= 3


# ---------------------------------------------------------------------------------------
# The moving-blocking tier
# ---------------------------------------------------------------------------------------

BASE_COMMIT = "c0cfd4a"
"""The commit whose set ``--extend-moving-blocking`` extended into the shipped one."""


def test_shipped_moving_blocking_tier_has_its_plans_and_is_held_out(shipped: tiers.TierSet) -> None:
    """10 per redundant task, each with a verified plan of its own centre and path (the
    loader's check, repeated here on the records), and held out from the training pool."""
    from leaderboard.held_out import PoolHoldOut
    from leaderboard.planned import load_plans

    mb = shipped.tier("moving_blocking")
    assert sorted({s.task for s in mb}) == ["position", "vertical_free"]
    for task in ("position", "vertical_free"):
        assert sum(s.task == task for s in mb) == 10
    plans = load_plans(shipped.plan_file)
    pool = PoolHoldOut()
    for s in mb:
        assert s.proof is not None and s.obstacle_path is not None and s.blocking is None
        rec = plans[s.proof["plan"]].record
        assert rec["obstacle_path"] == s.obstacle_path and rec["task"] == s.task
        assert rec["verification"]["ok"] and rec["verification"]["min_clearance_m"] > 0
        assert s.proof["verified_min_clearance_m"] == rec["verification"]["min_clearance_m"]
        assert pool.problem(s.task, s.obstacle_centre, s.obstacle_path) is None, s.name


def _moving_blocking_proof_replays(s: tiers.TierScenario, plan_file: str | None) -> None:
    from leaderboard.planned import PlannedSelfMotionPolicy

    kw = tiers._self_motion_kwargs(s)
    kw["plant"] = tiers.GENERATOR["moving_obstacle"]["plant"]
    assert tiers._zero_action_run(kw)[0] == "collision", s.name
    v = planner.verify_plan(tiers._self_motion_kwargs(s), PlannedSelfMotionPolicy(plan_file))
    assert v.ok and v.termination is None and v.min_clearance > 0.0, (s.name, v)


def test_one_moving_blocking_scenario_collides_and_its_proof_replays(
    shipped: tiers.TierSet,
) -> None:
    """Through the env: the base controller without avoidance collides with the moving
    sphere; the shipped plan (found by the planned policy from the first observation)
    clears it, task-exact, within the torque limits."""
    s = next(s for s in shipped.tier("moving_blocking") if s.task == "position")
    _moving_blocking_proof_replays(s, shipped.plan_file)


@pytest.mark.slow
def test_every_moving_blocking_scenario_collides_and_its_proof_replays(
    shipped: tiers.TierSet,
) -> None:
    for s in shipped.tier("moving_blocking"):
        _moving_blocking_proof_replays(s, shipped.plan_file)


def _git_show(path: str) -> dict:
    import subprocess

    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(["git", "-C", str(root), "show", f"{BASE_COMMIT}:{path}"],
                             capture_output=True, check=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        pytest.skip(f"git history with {BASE_COMMIT} not available")
    return json.loads(out)


def test_the_moving_blocking_extension_kept_every_other_entry_and_plan(
    shipped: tiers.TierSet,
) -> None:
    """The shipped set is the set of BASE_COMMIT extended by --extend-moving-blocking: every
    other scenario entry and plan byte for byte (as JSON values), the tier appended."""
    old = _git_show("leaderboard/scenarios_v2.json")
    old_plans = _git_show("leaderboard/planned/planned_self_motion.json")["plans"]
    new = json.loads(SHIPPED.read_text())
    later = _extension_names(new)  # appended after this extension (the blocking one)
    assert [e for e in new["scenarios"] if e["tier"] != "moving_blocking"
            and e["name"] not in later] == old["scenarios"]
    assert new["scenarios"][: len(old["scenarios"])] == old["scenarios"]
    new_plans = json.loads(Path(shipped.plan_file).read_text())["plans"]
    assert {k: v for k, v in new_plans.items() if k in old_plans} == old_plans
    added = set(new_plans) - set(old_plans) - later
    assert added == {s.name for s in shipped.tier("moving_blocking")}
    for key in ("near", "blocking", "moving_obstacle", "random_trajectory"):
        assert new["generator"][key] == old["generator"][key]


def _extension_names(doc: dict) -> set[str]:
    """The names of the blocking tier's extension in a set document (its report)."""
    return {n for names in doc.get("report", {}).get("names", {}).values() for n in names}


BLOCKING_EXTENSION_BASE = "fa00f01efcde287e9710ab824fc17d7d2950827d"
"""The commit before ``--extend-blocking`` grew the shipped set's blocking tier."""


def test_the_blocking_extension_kept_every_other_entry_and_plan(
    shipped: tiers.TierSet,
) -> None:
    """The shipped set is BLOCKING_EXTENSION_BASE's extended by --extend-blocking: every
    other entry and plan unchanged, the extension's 11 position scenarios appended, each
    named on from the main draw's 9, proved (a verified plan) and held out from the
    training pool that was drawn before them."""
    import subprocess

    from leaderboard.held_out import PoolHoldOut

    def show(rel: str) -> dict:
        try:
            out = subprocess.run(["git", "show", f"{BLOCKING_EXTENSION_BASE}:{rel}"],
                                 cwd=Path(__file__).resolve().parents[2], check=True,
                                 capture_output=True, text=True, timeout=30).stdout
        except (OSError, subprocess.SubprocessError):
            pytest.skip("the commit before the extension is not in this checkout's history")
        return json.loads(out)

    old = show("leaderboard/scenarios_v2.json")
    old_plans = show("leaderboard/planned/planned_self_motion.json")["plans"]
    new = json.loads(SHIPPED.read_text())
    names = _extension_names(new)
    assert sorted(names) == [f"blocking-position-{k:02d}" for k in range(10, 21)]
    assert [e for e in new["scenarios"] if e["name"] not in names] == old["scenarios"]
    new_plans = json.loads(Path(shipped.plan_file).read_text())["plans"]
    assert {k: v for k, v in new_plans.items() if k not in names} == old_plans
    hold = PoolHoldOut()
    for s in shipped.tier("blocking"):
        if s.name in names:
            assert s.task == "position" and s.proof and s.name in new_plans
            assert new_plans[s.name]["verification"]["ok"] is True
            assert hold.problem(s.task, s.obstacle_centre, None) is None
    assert len([s for s in shipped.tier("blocking") if s.task == "position"]) == 20
    assert new["generator"]["blocking_extension"] == tiers.GENERATOR["blocking_extension"]


def test_extend_blocking_swaps_only_its_extension(tmp_path: Path, monkeypatch) -> None:
    """--extend-blocking on the shipped set (copied), with a stand-in drawing 2 of the
    extension's scenarios: the previous extension's entries and plans are replaced, the main
    draw's blocking scenarios and every other entry and plan kept, the result verifies;
    --n is refused for it (exit 2, nothing written)."""
    import shutil

    shipped_ts = tiers.load_tier_set(SHIPPED)
    (tmp_path / "planned").mkdir()
    shutil.copy(SHIPPED, tmp_path / "set.json")
    shutil.copy(shipped_ts.plan_file, tmp_path / "planned" / "planned_self_motion.json")
    plans = json.loads(Path(shipped_ts.plan_file).read_text())["plans"]
    before = json.loads(SHIPPED.read_text())
    names = _extension_names(before)
    keep = [s for s in shipped_ts.tier("blocking") if s.name in names][:2]
    seen = {}

    def stand_in(seed, tasks, have, log=None, runs=None, hold_out=None):
        seen["have"] = dict(have)
        return keep, {s.name: plans[s.name] for s in keep}, {
            "counts": {"blocking_extension/position": 2},
            "names": {"blocking_extension/position": [s.name for s in keep]}, "seconds": {}}

    monkeypatch.setattr(tiers, "blocking_extension", stand_in)
    path = tmp_path / "set.json"
    assert tiers.main(["--extend-blocking", str(path), "--n", "3"]) == 2
    assert path.read_text() == SHIPPED.read_text()
    assert tiers.main(["--extend-blocking", str(path)]) == 0
    assert seen["have"] == {"thesis": 10, "vertical_free": 10, "position": 9}
    after = json.loads(path.read_text())
    assert [e for e in after["scenarios"] if e["name"] not in names] == [
        e for e in before["scenarios"] if e["name"] not in names]
    assert [e["name"] for e in after["scenarios"] if e["name"] in names] == [
        s.name for s in keep]
    new_plans = json.loads((tmp_path / "planned" / "planned_self_motion.json").read_text())["plans"]
    assert set(new_plans) == (set(plans) - names) | {s.name for s in keep}
    assert after["report"]["counts"]["blocking_extension/position"] == 2
    assert after["report"]["counts"]["blocking/position"] == 9
    tiers.load_tier_set(path)


def test_extend_moving_blocking_swaps_only_its_tier(tmp_path: Path, monkeypatch) -> None:
    """The extension on a set that already has the tier (the shipped one, copied): the tier
    is replaced by the redrawn one (here a stand-in drawing one shipped scenario per task),
    its old plans dropped, every other entry and plan kept, the result verifies."""
    import shutil

    shipped_ts = tiers.load_tier_set(SHIPPED)
    (tmp_path / "planned").mkdir()
    shutil.copy(SHIPPED, tmp_path / "set.json")
    shutil.copy(shipped_ts.plan_file, tmp_path / "planned" / "planned_self_motion.json")
    plans = json.loads(Path(shipped_ts.plan_file).read_text())["plans"]
    keep = [s for s in shipped_ts.tier("moving_blocking") if s.name.endswith("-01")]

    def stand_in(seed, tasks, n, log=None, runs=None, hold_out=None):
        return keep, {s.name: plans[s.name] for s in keep}, {
            "counts": {f"moving_blocking/{s.task}": 1 for s in keep}, "seconds": {}}

    monkeypatch.setattr(tiers, "moving_blocking_tier", stand_in)
    path = tmp_path / "set.json"
    assert tiers.main(["--extend-moving-blocking", str(path), "--n", "1"]) == 0
    after = json.loads(path.read_text())
    before = json.loads(SHIPPED.read_text())
    assert [e for e in after["scenarios"] if e["tier"] != "moving_blocking"] == [
        e for e in before["scenarios"] if e["tier"] != "moving_blocking"]
    assert [e["name"] for e in after["scenarios"] if e["tier"] == "moving_blocking"] == [
        s.name for s in keep]
    new_plans = json.loads((tmp_path / "planned" / "planned_self_motion.json").read_text())["plans"]
    assert set(new_plans) == {k for k in plans if not k.startswith("moving_blocking")} | {
        s.name for s in keep}
    assert after["report"]["counts"]["moving_blocking/position"] == 1
    tiers.load_tier_set(path)


def _with_plan_file(
    tmp_path: Path, entry: dict, plan_change: dict | None, name: str | None = None,
) -> Path:
    """A set of ``entry`` beside a plan file of the shipped plan ``name`` (default the one
    ``entry`` names), with the record's keys ``plan_change`` replaced."""
    from leaderboard.planned import plans_document

    plans = json.loads(Path(tiers.load_tier_set(SHIPPED).plan_file).read_text())["plans"]
    name = name or entry["proof"]["plan"]
    rec = {**plans[name], **(plan_change or {})}
    pdoc = plans_document({name: rec})
    (tmp_path / "plans.json").write_text(json.dumps(pdoc))
    doc = {"format": tiers.FORMAT, "description": "test", "scenarios": [entry],
           "plan_file": {"path": "plans.json", "sha256": pdoc["sha256"]}}
    doc["sha256"] = content_hash(doc)
    p = tmp_path / "set.json"
    p.write_text(json.dumps(doc))
    return p


def _shipped_entry(tier: str) -> dict:
    doc = json.loads(SHIPPED.read_text())
    return next(e for e in doc["scenarios"] if e["tier"] == tier and e["task"] == "position")


@pytest.mark.parametrize(
    ("entry_change", "plan_change", "needle"),
    [
        (None, None, None),  # the shipped entry and its plan load
        ({"proof": "OTHER_PLAN"}, None, "plan 'nope' is not in the plan file"),
        (None, {"task": "vertical_free"}, "is for another task or obstacle"),
        (None, {"obstacle_centre": [0.0, -0.5, 0.2]}, "is for another task or obstacle"),
        (None, {"obstacle_path": None}, "planned against another obstacle path"),
        (None, "SHIFTED_PATH", "planned against another obstacle path"),
    ],
)
def test_moving_blocking_plan_must_be_its_task_centre_and_path(
    tmp_path: Path, entry_change, plan_change, needle,
) -> None:
    entry = copy.deepcopy(_shipped_entry("moving_blocking"))
    name = entry["proof"]["plan"]
    if entry_change is not None:
        entry["proof"] = {**entry["proof"], "plan": "nope"}
    if plan_change == "SHIFTED_PATH":  # same start, another end
        path = copy.deepcopy(entry["obstacle_path"])
        path["end"] = [v + 0.01 for v in path["end"]]
        plan_change = {"obstacle_path": path}
    p = _with_plan_file(tmp_path, entry, plan_change, name)
    if needle is None:
        assert [s.tier for s in tiers.load_tier_set(p).scenarios] == ["moving_blocking"]
        return
    with pytest.raises(tiers.TierFileError) as err:
        tiers.load_tier_set(p)
    msg = str(err.value)
    assert f"scenario {entry['name']!r}: field 'proof'" in msg and needle in msg, msg


def test_a_static_blocking_plan_with_an_obstacle_path_is_refused(tmp_path: Path) -> None:
    entry = _shipped_entry("blocking")
    mb = _shipped_entry("moving_blocking")
    p = _with_plan_file(tmp_path, entry, {"obstacle_path": mb["obstacle_path"]})
    with pytest.raises(tiers.TierFileError, match="planned against another obstacle path"):
        tiers.load_tier_set(p)


def test_moving_blocking_tier_is_appended_and_drawn_from_its_own_stream() -> None:
    assert tiers.TIERS[-1] == "moving_blocking"
    assert tiers.TIERS.index("moving_obstacle") == 5 and tiers.TIERS.index("random_trajectory") == 3
    assert "moving_blocking" in tiers.GENERATED_TIERS


def test_acceptance_default_tiers_leave_out_moving_blocking() -> None:
    from leaderboard import acceptance

    assert "moving_blocking" not in acceptance.ACCEPTANCE_TIERS
    assert set(acceptance.REFERENCE_TIERS) <= set(acceptance.ACCEPTANCE_TIERS)


@pytest.mark.slow
def test_extend_moving_blocking_draws_the_shipped_tier_again(tmp_path: Path) -> None:
    """The real extension on the shipped set without its tier (and its plans), 1 per task:
    the first vertical_free scenario is the shipped one (the tier's own seeded stream;
    vertical_free is drawn first), every other entry kept."""
    import shutil

    from leaderboard.planned import plans_document

    ts = tiers.load_tier_set(SHIPPED)
    doc = json.loads(SHIPPED.read_text())
    pdoc = json.loads(Path(ts.plan_file).read_text())
    pdoc = plans_document({k: v for k, v in pdoc["plans"].items()
                           if not k.startswith("moving_blocking")})
    doc["scenarios"] = [e for e in doc["scenarios"] if e["tier"] != "moving_blocking"]
    doc["plan_file"] = {"path": "planned/planned_self_motion.json", "sha256": pdoc["sha256"]}
    doc.pop("sha256")
    doc["sha256"] = content_hash(doc)
    (tmp_path / "planned").mkdir()
    (tmp_path / "planned" / "planned_self_motion.json").write_text(json.dumps(pdoc))
    path = tmp_path / "set.json"
    path.write_text(json.dumps(doc))
    assert tiers.main(["--extend-moving-blocking", str(path), "--n", "1"]) == 0
    after = json.loads(path.read_text())
    assert after["scenarios"][: len(doc["scenarios"])] == doc["scenarios"]
    drawn = {e["name"]: e for e in after["scenarios"] if e["tier"] == "moving_blocking"}
    shipped_vf = next(e for e in json.loads(SHIPPED.read_text())["scenarios"]
                      if e["name"] == "moving_blocking-vertical_free-01")
    assert drawn["moving_blocking-vertical_free-01"] == shipped_vf
    assert "moving_blocking-position-01" in drawn
    shutil.rmtree(tmp_path / "planned")
