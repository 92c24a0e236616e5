"""The ``random_trajectory`` tier (issue 14): the sampler, the shipped scenarios, their
leaderboard cells, the extension that adds the tier, and the loader's refusals.

Independent checks where possible: the reachability is re-checked with
``check_reachable``, the near / blocking character with the vectorised capsule clearance on
the path's own nominal run and with env episodes of the base controller (MuJoCo, the
scenario's plant; the generator judged with the same env), the plans with their replay.
"""

from __future__ import annotations

import copy
import json
import subprocess
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from leaderboard import planner, tiers
from leaderboard.random_trajectory import path_problem, path_scale, sample_tool_path
from leaderboard.scenarios import content_hash
from puma_gym.robot import params
from puma_gym.task.trajectory import (
    check_reachable,
    stretch_to_box,
    thesis_trajectory,
    trajectory_from_dict,
)

CFG = tiers.GENERATOR["random_trajectory"]
TOOL = params.DEFAULT_TOOL_LENGTH
REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def shipped() -> tiers.TierSet:
    return tiers.load_tier_set(tiers.DEFAULT_OUT)


@pytest.fixture(scope="module")
def rt(shipped: tiers.TierSet) -> list[tiers.TierScenario]:
    return shipped.tier("random_trajectory")


def _pairs(rt: list[tiers.TierScenario]) -> dict[str, dict[str, tiers.TierScenario]]:
    """stem (``random_trajectory-<task>-NN``) -> {"near": ..., "blocking": ...}."""
    out: dict[str, dict[str, tiers.TierScenario]] = {}
    for s in rt:
        stem, kind = s.name.rsplit("-", 1)
        out.setdefault(stem, {})[kind] = s
    return out


def _traj(s: tiers.TierScenario):  # noqa: ANN202 - a Trajectory
    assert s.trajectory is not None
    return trajectory_from_dict(s.trajectory)


# --------------------------------------------------------------------------- the sampler
def test_sampler_is_seeded_and_keeps_the_thesis_structure() -> None:
    """Same seed, same path; another seed, another path; the thesis path's duration, knot
    times and knot counts, gamma and IK branch; waypoints within the stated offsets; at
    rest at both ends (the clamped quintic spline)."""
    a = sample_tool_path(np.random.default_rng(5), CFG).to_dict()
    b = sample_tool_path(np.random.default_rng(5), CFG).to_dict()
    c = sample_tool_path(np.random.default_rng(6), CFG).to_dict()
    assert a == b and a["position"]["xyz"] != c["position"]["xyz"]
    base = thesis_trajectory().to_dict()
    assert a["duration"] == base["duration"] == 8.0
    assert a["position"]["t"] == base["position"]["t"]
    assert a["gamma"] == base["gamma"] and a["ik_branch"] == base["ik_branch"]
    for name in ("alpha", "beta"):
        assert a[name]["t"] == base[name]["t"]
        off = np.abs(np.subtract(a[name]["value"], base[name]["value"]))
        assert np.all(off <= CFG["angle_offset_rad"] + 1e-4)
    off = np.abs(np.subtract(a["position"]["xyz"], base["position"]["xyz"]))
    assert np.all(off <= CFG["waypoint_offset_m"] + 1e-4)
    traj = trajectory_from_dict(a)
    _, v, acc = traj.sample_many(np.array([0.0, 8.0]))
    assert np.allclose(v, 0.0) and np.allclose(acc, 0.0)


def test_path_problem_states_the_speed_scale_and_reachability() -> None:
    """The thesis path passes (scale 1); one stretched to the thesis figure's box is too long
    (the speed-scale criterion); one out of reach is unreachable."""
    assert path_problem(thesis_trajectory(), CFG, TOOL) is None
    big = stretch_to_box(thesis_trajectory(), ((-0.6, 0.6), (-0.7, 0.2), (-0.4, 0.6)))
    ref_len, _ = path_scale(thesis_trajectory())
    assert path_scale(big)[0] > CFG["speed_scale"][1] * ref_len
    assert path_problem(big, CFG, TOOL) == "speed scale"
    d = thesis_trajectory().to_dict()
    d["position"]["xyz"] = (np.add(d["position"]["xyz"], [0.8, 0.0, 0.0])).tolist()
    far = trajectory_from_dict(d)  # the same shape and speed, 0.8 m further out: out of reach
    assert path_problem(far, CFG, TOOL) == "unreachable"


# ------------------------------------------------------------------- the shipped tier
def test_shipped_tier_is_stated(shipped: tiers.TierSet, rt: list[tiers.TierScenario]) -> None:
    """The counts the generator record states, a near and a blocking scenario per path,
    each path reachable on its branch (checked again here), at the speed scale, and the
    report's counts equal to the file's."""
    doc = json.loads(Path(shipped.path).read_text())
    gen, report = doc["generator"], doc["report"]
    per_task = gen["n_per_task"]["random_trajectory"]
    pairs = _pairs(rt)
    for task in CFG["tasks"]:
        assert sum(s.task == task for s in rt) == 2 * per_task == report["counts"][
            f"random_trajectory/{task}"]
    ref_len, ref_speed = path_scale(thesis_trajectory())
    lo, hi = CFG["speed_scale"]
    for stem, pair in pairs.items():
        assert set(pair) == {"near", "blocking"}, stem
        assert pair["near"].trajectory == pair["blocking"].trajectory
        traj = _traj(pair["near"])
        assert traj.duration == 8.0
        rep = check_reachable(traj, TOOL, payload=tiers.TRAJECTORY_CHECK_PAYLOAD)
        assert rep.static_torque_ratio < 1.0
        length, speed = path_scale(traj)
        assert lo <= length / ref_len <= hi and lo <= speed / ref_speed <= hi
    # the paths differ from each other and from the thesis path
    docs = {json.dumps(p["near"].trajectory, sort_keys=True) for p in pairs.values()}
    assert len(docs) == len(pairs)
    assert json.dumps(thesis_trajectory().to_dict(), sort_keys=True) not in docs


def test_shipped_geometry_on_each_paths_own_nominal_run(rt: list[tiers.TierScenario]) -> None:
    """Kinematic check on the nominal run along the scenario's own path: the near obstacle
    stays >= 2 cm clear and inside the influence zone, the blocking one penetrates (its
    recorded nominal clearance, recomputed); on the thesis path neither would hold for
    every scenario (the trajectory matters)."""
    differs = 0
    for s in rt:
        nom = planner.nominal_run(s.task, s.tool_length, _traj(s))
        clear = float(planner.link_clearances(nom.q_d, s.obstacle_centre, s.obstacle_radius).min())
        thesis = planner.nominal_run(s.task, s.tool_length)
        clear_thesis = float(
            planner.link_clearances(thesis.q_d, s.obstacle_centre, s.obstacle_radius).min()
        )
        differs += abs(clear - clear_thesis) > 1e-3
        if s.blocking is None:
            assert clear >= tiers.NEAR_MIN_CLEARANCE, s.name
            run = tiers._run_geometry(s.task, s.tool_length, _traj(s))
            assert tiers._thesis_distance_min(run, np.asarray(s.obstacle_centre)) < 0.4
        else:
            assert clear == pytest.approx(s.blocking["nominal_min_clearance_m"], abs=1e-4)
            assert clear < 0.0, s.name
    assert differs >= len(rt) // 2


def test_nominal_run_of_the_thesis_path_is_unchanged_by_the_argument() -> None:
    """trajectory=None and the thesis trajectory give the same run, bit for bit."""
    a = planner.nominal_run("position", TOOL)
    b = planner.nominal_run("position", TOOL, thesis_trajectory())
    assert np.array_equal(a.q_d, b.q_d) and np.array_equal(a.tool, b.tool)


def _first(rt: list[tiers.TierScenario], task: str, kind: str) -> tiers.TierScenario:
    return next(s for s in rt if s.task == task and s.name.endswith(kind))


def test_one_near_is_clear_and_one_blocking_collides_and_its_plan_solves_it(
    shipped: tiers.TierSet, rt: list[tiers.TierScenario],
) -> None:
    """Env episodes (MuJoCo, base controller smc_mdi1, zero self-motion) on the position
    task's first path: the near scenario runs the full 8 s on its path, the blocking one
    collides, and the shipped plan's replay solves it (collision-free, task-exact)."""
    from leaderboard.planned import PlannedSelfMotionPolicy

    near, block = _first(rt, "position", "near"), _first(rt, "position", "blocking")
    v = planner.verify_plan(tiers._self_motion_kwargs(near), tiers._ZeroSelfMotion())
    assert v.ok and v.termination is None and v.max_torque_ratio < 1.0, v
    assert tiers._zero_action_run(tiers._self_motion_kwargs(block))[0] == "collision"
    v = planner.verify_plan(
        tiers._self_motion_kwargs(block), PlannedSelfMotionPolicy(shipped.plan_file)
    )
    assert v.ok and v.min_clearance > 0.0, v


@pytest.mark.slow
def test_every_shipped_scenario_is_what_its_half_says(
    shipped: tiers.TierSet, rt: list[tiers.TierScenario],
) -> None:
    """All of them: near runs the full episode torque-feasibly, blocking collides without
    avoidance, every redundant-task blocking scenario is solved by its plan."""
    from leaderboard.planned import PlannedSelfMotionPolicy

    pol = PlannedSelfMotionPolicy(shipped.plan_file)
    for s in rt:
        kw = tiers._self_motion_kwargs(s)
        if s.blocking is None:
            v = planner.verify_plan(kw, tiers._ZeroSelfMotion())
            assert v.ok, (s.name, v)
        else:
            assert tiers._zero_action_run(kw)[0] == "collision", s.name
            if s.task in tiers.REDUNDANT_TASKS:
                assert planner.verify_plan(kw, pol).ok, s.name


def test_shipped_plans_carry_their_trajectory(
    shipped: tiers.TierSet, rt: list[tiers.TierScenario],
) -> None:
    from leaderboard.planned import load_plans

    plans = load_plans(shipped.plan_file)
    for s in rt:
        if s.blocking is not None and s.task in tiers.REDUNDANT_TASKS:
            assert s.proof is not None
            e = plans[s.proof["plan"]]
            assert e.record["trajectory"] == s.trajectory and e.trajectory == _traj(s)
            assert e.record["verification"]["ok"]
        elif s.blocking is None:
            assert s.proof is None


BEFORE_THE_TIER = "e84b9d5545bd47620e8534e7bd02b17cc15bbfaa"
"""The last commit of main before the random_trajectory tier was merged (be9fcb7)."""


def test_existing_scenarios_and_plans_are_those_before_the_tier(shipped: tiers.TierSet) -> None:
    """The extension changed no other entry: every scenario and plan of the files before the
    tier (commit :data:`BEFORE_THE_TIER`) is in the shipped ones, unchanged (skipped where
    that commit is not in the git history, e.g. a shallow clone)."""
    def show(rel: str) -> dict:
        try:
            out = subprocess.run(["git", "show", f"{BEFORE_THE_TIER}:{rel}"], cwd=REPO,
                                 check=True, capture_output=True, text=True).stdout
        except (OSError, subprocess.CalledProcessError):
            pytest.skip(f"commit {BEFORE_THE_TIER[:10]} is not in this checkout's history")
        return json.loads(out)

    old = show("leaderboard/scenarios_v2.json")
    assert not any(e["tier"] == "random_trajectory" for e in old["scenarios"])
    new = json.loads(tiers.DEFAULT_OUT.read_text())
    later = ("random_trajectory", "moving_blocking")  # moving_blocking: appended after it
    grown = {n for names in new["report"].get("names", {}).values() for n in names}
    assert [e for e in new["scenarios"] if e["tier"] not in later
            and e["name"] not in grown] == old["scenarios"]  # (and the blocking extension)
    old_p = show("leaderboard/planned/planned_self_motion.json")
    new_p = json.loads(Path(shipped.plan_file or "").read_text())
    assert {k: new_p["plans"][k] for k in old_p["plans"]} == old_p["plans"]


# ------------------------------------------------------------------- leaderboard cells
def test_cells_carry_the_trajectory_in_key_env_and_batch(rt: list[tiers.TierScenario]) -> None:
    """The leaderboard Scenario has the path (fingerprint and key change with it), the env
    of the cell tracks it (single env and batched env), and the batch runs it: outcome and
    clearance equal to the single env's."""
    from leaderboard.batched import _batch_kwargs, _make_env, batch_key, batch_support, run_batch
    from leaderboard.cells import Cell
    from leaderboard.evaluate import run_cell
    from leaderboard.registry import all_agents

    agent = next(a for a in all_agents() if a.name == "smc_mdi1/none")
    s = _first(rt, "thesis", "blocking")
    sc = replace(s.to_scenario(), tier=s.tier, plant="analytic")
    bare = replace(sc, trajectory=None)
    assert sc.to_dict()["trajectory"] == s.trajectory and "trajectory" not in bare.to_dict()
    assert sc.fingerprint() != bare.fingerprint()
    cell = Cell(agent, sc, 0)
    assert Cell(agent, bare, 0).key != cell.key
    assert batch_support(cell) is None
    assert batch_key(cell) != batch_key(Cell(agent, bare, 0))
    env = _make_env(1, _batch_kwargs(cell)[0])
    try:
        assert env.trajectory == _traj(s)
    finally:
        env.close()
    import gymnasium as gym

    assert cell.env_kwargs()["trajectory"] == s.trajectory  # JSON, as the provenance has it
    single = gym.make(cell.env_id, **cell.make_kwargs())
    try:
        assert single.unwrapped.config.trajectory == _traj(s)
    finally:
        single.close()
    res = run_batch([cell])[0]
    one = run_cell(cell)
    for col in ("collided", "duration_s"):
        assert res.row[col] == one.row[col]
    assert res.row["min_clearance_m"] == pytest.approx(one.row["min_clearance_m"], abs=1e-6)
    assert res.row["collided"] == 1.0  # the blocking obstacle on its own path


def test_a_trajectory_object_kwarg_is_not_batched() -> None:
    """A Trajectory object in the kwargs (its repr, which the batch key would hold, is not
    its content) could let two paths share a batch: the batch refuses it with the reason,
    the single env runs it."""
    from leaderboard.batched import batch_support
    from leaderboard.cells import Cell, Scenario
    from leaderboard.registry import all_agents

    agent = next(a for a in all_agents() if a.name == "smc_mdi1/none")
    odd = replace(agent, env_kwargs={"trajectory": thesis_trajectory()})
    why = batch_support(Cell(odd, Scenario("x", plant="analytic"), 0))
    assert why is not None and "trajectory" in why


# --------------------------------------------------------------------- the extension
def test_extension_adds_the_tier_and_keeps_the_rest(tmp_path: Path) -> None:
    """--extend-random-trajectory on a one-scenario set (thesis task, one path): the old
    entry unchanged, the new pair equal to the shipped first thesis pair (same seed: the
    tier's own generator), the result loads; a second extension gives the same file."""
    near = {"name": "near-x", "tier": "near", "task": "thesis",
            "obstacle_centre": [-0.25, -0.5, -0.4], "payload": None}
    doc = {"format": tiers.FORMAT, "description": "test", "scenarios": [near],
           "generator": {"seed": 14, "tasks": ["thesis"], "n_per_task": {}}}
    doc["sha256"] = content_hash(doc)
    p = tmp_path / "set.json"
    p.write_text(json.dumps(doc))
    assert tiers.main(["--extend-random-trajectory", str(p), "--n", "1"]) == 0
    out = json.loads(p.read_text())
    assert out["scenarios"][0] == near
    new = out["scenarios"][1:]
    assert [e["name"] for e in new] == [
        "random_trajectory-thesis-01-near", "random_trajectory-thesis-01-blocking"]
    shipped = {e["name"]: e for e in json.loads(tiers.DEFAULT_OUT.read_text())["scenarios"]}
    assert new == [shipped[e["name"]] for e in new]
    ts = tiers.load_tier_set(p)
    assert len(ts.tier("random_trajectory")) == 2 and ts.plan_file is not None
    first = p.read_text()
    assert tiers.main(["--extend-random-trajectory", str(p), "--n", "1"]) == 0
    assert p.read_text() == first


def test_extension_refuses_a_bad_file(tmp_path: Path, capsys) -> None:
    bad = {"name": "rt-x", "tier": "random_trajectory", "task": "thesis",
           "obstacle_centre": [-0.25, -0.5, -0.4], "payload": None}
    doc = {"format": tiers.FORMAT, "description": "test", "scenarios": [bad]}
    doc["sha256"] = content_hash(doc)
    p = tmp_path / "set.json"
    p.write_text(json.dumps(doc))
    text = p.read_text()
    assert tiers.main(["--extend-random-trajectory", str(p)]) == 2
    assert "needs the field 'trajectory'" in capsys.readouterr().err
    assert p.read_text() == text and sorted(tmp_path.iterdir()) == [p]


# ------------------------------------------------------------------------ bad input
def _one(tmp_path: Path, entry: dict, plan_file: dict | None = None) -> Path:
    doc = {"format": tiers.FORMAT, "description": "test", "scenarios": [entry]}
    if plan_file is not None:
        doc["plan_file"] = plan_file
    doc["sha256"] = content_hash(doc)
    p = tmp_path / "set.json"
    p.write_text(json.dumps(doc))
    return p


def test_an_unreachable_trajectory_is_refused_naming_scenario_and_field(
    tmp_path: Path, rt: list[tiers.TierScenario],
) -> None:
    s = _first(rt, "thesis", "near").to_dict()
    s["name"] = "rt-bad"
    s["trajectory"] = copy.deepcopy(s["trajectory"])
    s["trajectory"]["position"]["xyz"][2] = [1.5, 0.0, 0.0]
    with pytest.raises(tiers.TierFileError,
                       match="scenario 'rt-bad': field 'trajectory' is unreachable"):
        tiers.load_tier_set(_one(tmp_path, s))
    s["trajectory"]["position"]["xyz"][2] = [0.0, "x", 0.0]
    with pytest.raises(tiers.TierFileError, match="scenario 'rt-bad': field 'trajectory' is malformed"):
        tiers.load_tier_set(_one(tmp_path, s))


def test_a_blocking_pair_needs_a_proof_on_its_own_trajectory(
    tmp_path: Path, shipped: tiers.TierSet, rt: list[tiers.TierScenario],
) -> None:
    """A redundant-task blocking scenario of the tier without proof, or whose plan was made
    on another trajectory, is refused naming the scenario and the field."""
    s = _first(rt, "position", "blocking").to_dict()
    no_proof = {k: v for k, v in s.items() if k != "proof"}
    with pytest.raises(tiers.TierFileError, match="field 'proof' is required"):
        tiers.load_tier_set(_one(tmp_path, no_proof))
    # the shipped plan file, with this scenario's plan moved onto another trajectory
    from leaderboard.planned import plans_document

    pdoc = json.loads(Path(shipped.plan_file or "").read_text())
    rec = copy.deepcopy(pdoc["plans"][s["proof"]["plan"]])
    other = next(x for x in rt if x.task == "position" and x.trajectory != s["trajectory"])
    for traj, ok in ((s["trajectory"], True), (other.trajectory, False), (None, False)):
        rec["trajectory"] = traj
        if traj is None:
            del rec["trajectory"]
        plan = plans_document({s["proof"]["plan"]: rec})
        (tmp_path / "plans.json").write_text(json.dumps(plan))
        p = _one(tmp_path, s, {"path": "plans.json", "sha256": plan["sha256"]})
        if ok:
            tiers.load_tier_set(p)
        else:
            with pytest.raises(tiers.TierFileError,
                               match=f"scenario '{s['name']}': field 'proof'.*another trajectory"):
                tiers.load_tier_set(p)


def test_acceptance_runs_each_scenario_on_its_own_path(rt: list[tiers.TierScenario]) -> None:
    """The acceptance script's batched runner (a path is an env kwarg: one vec env per
    path) and its single-env runner give each scenario its own path: the same outcome."""
    from leaderboard.acceptance import _Zero, run_batched, run_single

    scen = [_first(rt, "position", "near"), _first(rt, "position", "blocking")]
    scen.append(next(s for s in rt if s.task == "position" and s.blocking is not None
                     and s.trajectory != scen[0].trajectory))
    kw = {"action_mode": "self_motion", "base_controller": "smc_mdi1", "task": "position"}
    rows = run_batched(_Zero(), kw, scen)
    assert [r["termination"] for r in rows] == [None, "collision", "collision"]
    one = run_single(_Zero(), {**kw, "plant": "analytic"}, scen[2])
    assert one["termination"] == "collision"
    assert one["min_clearance_m"] == pytest.approx(rows[2]["min_clearance_m"], abs=1e-6)


def test_the_planned_reference_cannot_mistake_a_scenario(shipped: tiers.TierSet) -> None:
    """The planned reference recognises its scenario by the obstacle centre alone: no
    scenario of the set without that plan has a plan's centre (so no plan is replayed on
    another path or obstacle)."""
    from leaderboard.planned import load_plans

    plans = load_plans(shipped.plan_file)
    for s in shipped.scenarios:
        own = s.proof["plan"] if s.proof else None
        for name, e in plans.items():
            if name != own:
                assert np.max(np.abs(np.subtract(e.obstacle_centre, s.obstacle_centre))) > 1e-6
