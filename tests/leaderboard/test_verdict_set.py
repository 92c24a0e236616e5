"""The fresh verdict draws of the agents' retrainings (leaderboard/verdict_set.py, issue 14).

The shipped draw (``leaderboard/verdict/verdict_v4.json``) is checked independently of the
generator: it loads and verifies, its kept tiers are the shipped set's entries byte for byte,
its verdict tiers are new (not the shipped set's scenarios), held out from the training pool it
names, collide without avoidance and are cleared by their plans through the env.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from leaderboard import planner, tiers, verdict_set
from leaderboard.held_out import MIN_DISTANCE_TO_EVAL, PoolHoldOut

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "leaderboard" / "verdict" / "verdict_v4.json"
POOL_V3 = ROOT / "agents" / "pools" / "train_pool_v3.json"


@pytest.fixture(scope="module")
def drawn() -> tiers.TierSet:
    return tiers.load_tier_set(SHIPPED)


def test_stream_key_without_a_draw_is_the_shipped_tiers_key() -> None:
    """The shipped tiers' generators are unchanged: no draw gives the old two-entry key, whose
    stream is the one the shipped set was drawn from."""
    assert tiers._stream_key(14, "blocking", None) == [14, tiers.TIERS.index("blocking")]
    assert tiers._stream_key(14, "moving_blocking", 4) == [14, tiers.TIERS.index("moving_blocking"), 4]
    a = np.random.default_rng(tiers._stream_key(14, "blocking", None)).random(4)
    b = np.random.default_rng([14, 2]).random(4)
    c = np.random.default_rng(tiers._stream_key(14, "blocking", 4)).random(4)
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_shipped_draw_has_the_stated_tiers_and_provenance(drawn: tiers.TierSet) -> None:
    doc = json.loads(SHIPPED.read_text())
    src = tiers.load_tier_set()
    gen = doc["generator"]
    assert gen["draw"] == 4 and gen["source"]["sha256"] == src.sha256
    assert gen["pool_file"]["path"] == "agents/pools/train_pool_v3.json"
    assert gen["pool_file"]["sha256"] == hashlib.sha256(POOL_V3.read_bytes()).hexdigest()
    counts = {t: len([s for s in drawn.scenarios if s.tier == t]) for t in tiers.TIERS}
    assert counts["blocking"] == verdict_set.N_BLOCKING == 20
    assert counts["moving_blocking"] == verdict_set.N_MOVING_BLOCKING == 10
    assert {s.task for s in drawn.scenarios} == {"position"}
    # the kept tiers: the shipped set's position entries, byte for byte, in order
    src_doc = json.loads(tiers.DEFAULT_OUT.read_text())
    kept = [e for e in src_doc["scenarios"]
            if e["task"] == "position" and e["tier"] in verdict_set.KEPT_TIERS]
    assert [e for e in doc["scenarios"] if e["tier"] in verdict_set.KEPT_TIERS] == kept


def test_verdict_tiers_are_new_and_held_out_from_the_pool(drawn: tiers.TierSet) -> None:
    """No verdict scenario is one of the shipped set's (the agents' designers saw those
    results), and each is held out from the v3 pool by the pool's own rules."""
    pool = PoolHoldOut(POOL_V3)
    old = np.array([s.obstacle_centre for s in tiers.load_tier_set().scenarios
                    if s.tier in verdict_set.VERDICT_TIERS], dtype=float)
    for s in drawn.scenarios:
        if s.tier not in verdict_set.VERDICT_TIERS:
            continue
        assert s.proof is not None, s.name
        assert pool.problem(s.task, s.obstacle_centre, s.obstacle_path) is None, s.name
        gap = float(np.linalg.norm(old - np.asarray(s.obstacle_centre), axis=1).min())
        assert gap > MIN_DISTANCE_TO_EVAL, (s.name, gap)


def _collides_and_replays(s: tiers.TierScenario, plan_file: str | None) -> None:
    from leaderboard.planned import PlannedSelfMotionPolicy

    kw = tiers._self_motion_kwargs(s)
    if s.obstacle_path is not None:
        kw["plant"] = tiers.GENERATOR["moving_obstacle"]["plant"]
    assert tiers._zero_action_run(kw)[0] == "collision", s.name
    v = planner.verify_plan(tiers._self_motion_kwargs(s), PlannedSelfMotionPolicy(plan_file))
    assert v.ok and v.termination is None and v.min_clearance > 0.0, (s.name, v)


def test_one_scenario_per_verdict_tier_collides_and_its_plan_clears_it(drawn: tiers.TierSet) -> None:
    """Through the env: the base controller without avoidance collides; the shipped plan
    clears the sphere, task-exact, within the torque limits (MuJoCo, as the proofs)."""
    for tier in verdict_set.VERDICT_TIERS:
        s = next(s for s in drawn.scenarios if s.tier == tier)
        _collides_and_replays(s, drawn.plan_file)


@pytest.mark.slow
def test_every_verdict_scenario_collides_and_its_plan_clears_it(drawn: tiers.TierSet) -> None:
    for s in drawn.scenarios:
        if s.tier in verdict_set.VERDICT_TIERS:
            _collides_and_replays(s, drawn.plan_file)


@pytest.mark.parametrize("draw", [0, -1, True, 2.0, "4"])
def test_a_bad_draw_is_refused_naming_it(draw: object) -> None:
    with pytest.raises(ValueError, match="draw must be an integer >= 1"):
        verdict_set.draw_verdict_set(draw, POOL_V3)  # type: ignore[arg-type]


def test_cli_refuses_an_existing_out_and_a_bad_pool_and_writes_nothing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "v.json"
    out.write_text("keep")
    assert verdict_set.main(["--draw", "5", "--pool", str(POOL_V3), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and out.read_text() == "keep"
    fresh = tmp_path / "w.json"
    bad = tmp_path / "pool.json"
    bad.write_text("{}")
    assert verdict_set.main(["--draw", "5", "--pool", str(bad), "--out", str(fresh)]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and not fresh.exists() and not (tmp_path / "planned").exists()


def test_acceptance_cli_refuses_a_missing_scenario_file(tmp_path: Path, capsys) -> None:
    from leaderboard import acceptance

    missing = tmp_path / "none.json"
    assert acceptance.main(["--group", f"g={tmp_path}", "--scenarios", str(missing)]) == 2
    assert f"scenario file {missing} not found" in capsys.readouterr().err


GATE = {"kind": "foresight", "open_m": 0.08, "full_m": 0.02, "horizon_s": 1.5, "samples": 31,
        "prior_gain": 16.0}


def test_prior_row_is_the_scripted_prior_behind_the_gate() -> None:
    """The acceptance's prior row sends what tools/agents_pool_candidates.py's scripted
    foresight policy sends (section 0.7's rows), in the agents' interface; a zero input where
    the gate is closed."""
    import importlib.util

    import gymnasium as gym

    import puma_gym  # noqa: F401
    from agents.gate import gate_from_dict
    from leaderboard.acceptance import PriorOnly

    spec = importlib.util.spec_from_file_location("apc", ROOT / "tools" / "agents_pool_candidates.py")
    assert spec is not None and spec.loader is not None
    apc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(apc)
    gate = gate_from_dict({"task": "position", **GATE})
    prior = PriorOnly(gate)
    scripted = apc.ScriptedRepulsion(16.0, gate, 0.5)
    blocking = next(s for s in tiers.load_tier_set(SHIPPED).scenarios if s.tier == "blocking")
    env = gym.make("Puma560Avoid-v0", plant="analytic", **prior.env_kwargs)
    obs, _ = env.reset(seed=0, options={"obstacle_centre": list(blocking.obstacle_centre)})
    opened = 0
    for _ in range(60):  # 2.4 s: the gate opens before the collision
        a, _ = prior.predict(obs)
        b, _ = scripted.predict(obs)
        assert np.array_equal(a, b)
        opened += bool(np.any(a))
        obs, _, terminated, truncated, _ = env.step(a[0])
        if terminated or truncated:
            break
    env.close()
    assert opened > 0


@pytest.mark.parametrize("spec, needle", [
    ({"kind": "proximity"}, "foresight gate with prior_gain > 0"),
    ({**GATE, "prior_gain": 0.0}, "foresight gate with prior_gain > 0"),
    ({**GATE, "task": "vertical_free"}, "gate task must be 'position'"),
])
def test_prior_row_refuses_a_gate_without_prior_or_of_another_task(spec: dict, needle: str) -> None:
    from agents.gate import gate_from_dict
    from leaderboard.acceptance import PriorOnly

    with pytest.raises(ValueError, match=needle):
        PriorOnly(gate_from_dict({"task": "position", **spec}))


@pytest.mark.parametrize("argv, needle", [
    (["--prior", "p={kind: proximity}"], "--prior"),
    (["--prior", "p=[1"], "--prior"),
    (["--prior", "p=3"], "GATE must be a mapping"),
    (["--prior", "=x"], "NAME=GATE"),
    ([], "at least one --group or --prior"),
])
def test_acceptance_cli_refuses_a_bad_prior(argv: list[str], needle: str, capsys) -> None:
    from leaderboard import acceptance

    assert acceptance.main(argv) == 2
    assert needle in capsys.readouterr().err


def test_acceptance_replays_the_proofs_of_the_set_it_is_given(monkeypatch) -> None:
    """On a verdict draw the planned reference replays that draw's plans (its own plan file),
    not the shipped set's (the first acceptance run on draw 4 stopped at 'no unique plan')."""
    from leaderboard import acceptance, planned

    seen: list[object] = []

    class Recorder:
        def __init__(self, plan_file=None) -> None:  # noqa: ANN001
            seen.append(plan_file)

    def fake_run(policy, kw, scen):  # noqa: ANN001, ANN202
        return acceptance._row(scen.name, None, 0.01, 1e-6, 0.5, 8.0)

    monkeypatch.setattr(planned, "PlannedSelfMotionPolicy", Recorder)
    monkeypatch.setattr(acceptance, "run_single", fake_run)
    monkeypatch.setattr(acceptance, "run_batched",
                        lambda pol, kw, scen, options=None: [fake_run(pol, kw, s) for s in scen])
    from agents.gate import gate_from_dict

    out = acceptance.acceptance(
        {"prior": [acceptance.PriorOnly(gate_from_dict({"task": "position", **GATE}))]},
        tiers=["blocking"], verdict_tiers=["blocking"], scenario_file=SHIPPED,
    )
    assert seen == [tiers.load_tier_set(SHIPPED).plan_file]
    assert out["scenario_set_sha256"] == tiers.load_tier_set(SHIPPED).sha256


DRAW5 = ROOT / "leaderboard" / "verdict" / "verdict_v5_moving.json"


def test_the_moving_power_extension_is_a_new_held_out_draw_of_one_tier() -> None:
    """Draw 5 (agents_results 0.10): 30 moving_blocking scenarios only, from its own stream,
    held out from the v3 pool, none starting where a draw-4 or shipped one starts, the kept
    tiers the shipped set's; one collides without avoidance and its plan clears it."""
    ts = tiers.load_tier_set(DRAW5)
    doc = json.loads(DRAW5.read_text())
    assert doc["generator"]["draw"] == 5 and doc["generator"]["verdict_tiers"] == ["moving_blocking"]
    moving = [s for s in ts.scenarios if s.tier == "moving_blocking"]
    assert len(moving) == 30 and not [s for s in ts.scenarios if s.tier == "blocking"]
    pool = PoolHoldOut(POOL_V3)
    seen = [s.obstacle_centre for s in tiers.load_tier_set(SHIPPED).scenarios
            if s.tier in verdict_set.VERDICT_TIERS]
    seen += [s.obstacle_centre for s in tiers.load_tier_set().scenarios
             if s.tier in verdict_set.VERDICT_TIERS]
    old = np.array(seen, dtype=float)
    for s in moving:
        assert pool.problem(s.task, s.obstacle_centre, s.obstacle_path) is None, s.name
        assert float(np.linalg.norm(old - np.asarray(s.obstacle_centre), axis=1).min()) > MIN_DISTANCE_TO_EVAL
    src_doc = json.loads(tiers.DEFAULT_OUT.read_text())
    kept = [e for e in src_doc["scenarios"]
            if e["task"] == "position" and e["tier"] in verdict_set.KEPT_TIERS]
    assert [e for e in doc["scenarios"] if e["tier"] in verdict_set.KEPT_TIERS] == kept
    _collides_and_replays(moving[0], ts.plan_file)


@pytest.mark.slow
def test_every_scenario_of_the_moving_power_extension_collides_and_its_plan_clears_it() -> None:
    ts = tiers.load_tier_set(DRAW5)
    for s in ts.scenarios:
        if s.tier == "moving_blocking":
            _collides_and_replays(s, ts.plan_file)


@pytest.mark.parametrize("kwargs, needle", [
    ({"tiers": ()}, "tiers must name verdict tiers"),
    ({"tiers": ("near",)}, "tiers must name verdict tiers"),
    ({"tiers": ("blocking", "blocking")}, "tiers must name verdict tiers"),
    ({"n_blocking": 0}, "n_blocking must be an integer in \\[1, 100\\]"),
    ({"n_moving_blocking": 101}, "n_moving_blocking must be an integer in \\[1, 100\\]"),
    ({"n_moving_blocking": 3.0}, "n_moving_blocking must be an integer"),
])
def test_a_bad_tier_choice_or_size_is_refused_naming_it(kwargs: dict, needle: str) -> None:
    with pytest.raises(ValueError, match=needle):
        verdict_set.draw_verdict_set(5, POOL_V3, **kwargs)


def test_a_new_draw_records_the_pools_content_hash() -> None:
    """Draws after 5 also record the pool's own content hash, the one every checkpoint's
    config.json names (draws 4 and 5 recorded only the file's bytes hash)."""
    from agents.train_scenarios import pool_sha256

    cfg = json.loads((ROOT / "agents/checkpoints/sac_v4_s0/config.json").read_text())
    hp = next(a for a in cfg["command"] if a.startswith("scenario_pool="))
    want = json.loads(hp.split("=", 1)[1])["sha256"]
    assert verdict_set._pool_content_sha(POOL_V3) == pool_sha256(POOL_V3) == want
