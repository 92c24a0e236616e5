"""Cells, scenarios and the hashed scenario file."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from leaderboard import scenarios as sc
from leaderboard.cells import (
    REQUIRED_COLUMNS,
    TASKS,
    AgentSpec,
    Cell,
    Scenario,
    thesis_payload,
)


def _agent(name: str = "smc_mdi1/none", **kw) -> AgentSpec:
    kw.setdefault("kind", "baseline")
    kw.setdefault("controller", name.split("/")[0])
    return AgentSpec(name=name, **kw)


def test_thesis_payloads_per_family() -> None:
    assert thesis_payload("computed_torque") == 310.0
    assert thesis_payload("smc_mdd2") == 315.0
    assert thesis_payload("casif2") == 250.0
    with pytest.raises(ValueError, match="no thesis payload"):
        thesis_payload("pid")


def test_scenario_validation_names_the_scenario() -> None:
    with pytest.raises(ValueError, match="'bad'.*task"):
        Scenario(name="bad", task="nope")
    with pytest.raises(ValueError, match="mismatch"):
        Scenario(name="bad", mismatch=0.9)
    with pytest.raises(ValueError, match="name"):
        Scenario(name="a|b")


def test_cell_key_is_stable_and_tracks_content() -> None:
    s = Scenario(name="thesis", payload=None, group="nominal")
    c = Cell(_agent(), s, seed=3)
    assert c.key == Cell(_agent(), Scenario(name="thesis", group="nominal"), seed=3).key
    assert c.key.startswith("smc_mdi1/none|thesis@") and c.key.endswith("|mujoco|s3|full")
    assert Cell(_agent(), s, seed=3, quick=True).key != c.key
    assert Cell(_agent(), replace(s, plant="analytic"), seed=3).key != c.key
    assert Cell(_agent(), replace(s, mismatch=0.1), seed=3).key != c.key


def test_env_kwargs_resolve_the_thesis_payload_and_action_mode() -> None:
    s = Scenario(name="thesis", group="nominal")
    ct = Cell(_agent("computed_torque/none"), s, 0).env_kwargs()
    assert ct["payload"] == 310.0 and ct["action_mode"] == "torque" and "base_controller" not in ct
    casif = Cell(_agent("casif1/repulsive_velocity", avoidance="repulsive_velocity"), s, 0)
    assert casif.env_kwargs()["payload"] == 250.0
    sm = AgentSpec(
        name="x",
        kind="trivial",
        controller="smc_mdi1",
        action_mode="self_motion",
        env_kwargs={"self_motion_scale": 0.3},
    )
    kw = Cell(sm, replace(s, payload=200.0), 0).env_kwargs()
    assert kw["payload"] == 200.0 and kw["base_controller"] == "smc_mdi1"
    assert kw["action_mode"] == "self_motion" and kw["self_motion_scale"] == 0.3
    ident = Cell(sm, s, 4).identity()
    assert ident["seed"] == 4 and ident["payload_N"] == 315.0
    assert set(ident) <= set(REQUIRED_COLUMNS)


def test_shipped_scenario_file_is_verified_and_pinned() -> None:
    ss = sc.load_scenarios()
    assert ss.sha256 == sc.PINNED_SHA256
    assert ss.names()[0] == "thesis"
    thesis = ss.by_name("thesis")
    assert thesis.payload is None and thesis.mismatch == 0.0 and thesis.task == "thesis"
    evals = [s for s in ss.scenarios if s.group == "eval"]
    assert len(evals) == sc.N_PER_TASK * len(TASKS)
    for task in TASKS:  # stratified over the task variants
        assert sum(s.task == task for s in evals) == sc.N_PER_TASK
    half = sc.RANGES["obstacle_offset_m"]
    nominal = (-0.25, -0.5, -0.4)
    for s in evals:  # inside the documented ranges
        assert sc.RANGES["payload_N"][0] <= s.payload <= sc.RANGES["payload_N"][1]
        assert sc.RANGES["mismatch"][0] <= s.mismatch <= sc.RANGES["mismatch"][1]
        for v, c, h in zip(s.obstacle_centre, nominal, half, strict=True):
            assert abs(v - c) <= h + 1e-9


def test_scenario_file_is_reproducible_from_its_seed() -> None:
    doc = sc.generate_document()
    shipped = json.loads(sc.SCENARIO_FILE.read_text())
    assert doc == shipped
    assert sc.dump_document(doc) == sc.SCENARIO_FILE.read_text()


def test_edited_scenario_file_is_rejected(tmp_path: Path) -> None:
    doc = json.loads(sc.SCENARIO_FILE.read_text())
    doc["scenarios"][3]["payload"] = 999.0
    bad = tmp_path / "edited.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(sc.ScenarioFileError, match="edited.json.*does not match"):
        sc.load_scenarios(bad)
    doc["sha256"] = sc.content_hash(doc)  # consistent, but not the expected set
    bad.write_text(json.dumps(doc))
    with pytest.raises(sc.ScenarioFileError, match="not the expected"):
        sc.load_scenarios(bad, expected_sha256=sc.PINNED_SHA256)
    assert sc.load_scenarios(bad).sha256 == doc["sha256"]
    with pytest.raises(sc.ScenarioFileError, match="not found"):
        sc.load_scenarios(tmp_path / "missing.json")
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(sc.ScenarioFileError, match="junk.json.*not valid JSON"):
        sc.load_scenarios(tmp_path / "junk.json")


def test_select_scenarios() -> None:
    ss = sc.load_scenarios()
    assert [s.name for s in sc.select_scenarios(ss, "all")] == ss.names()
    assert {s.group for s in sc.select_scenarios(ss, "nominal")} == {"nominal"}
    assert [s.name for s in sc.select_scenarios(ss, "eval-0[12],thesis")] == [
        "thesis",
        "eval-01",
        "eval-02",
    ]
    with pytest.raises(ValueError, match="unknown scenario 'thesys'.*did you mean thesis"):
        sc.select_scenarios(ss, "thesys")


def test_the_memoised_fingerprint_is_the_content_hash() -> None:
    """Scenario.fingerprint is memoised on the instance: it equals the hash a fresh copy
    computes, and a changed scenario (dataclasses.replace) gets its own."""
    import dataclasses

    from leaderboard.scenarios import load_scenarios

    s = load_scenarios().scenarios[0]
    first = s.fingerprint()
    assert s.fingerprint() == first
    assert dataclasses.replace(s).fingerprint() == first
    assert dataclasses.replace(s, mismatch=(s.mismatch or 0.0) + 0.01).fingerprint() != first
