"""``--plan thesis`` (``make leaderboard``): the baselines and trivial references on the thesis
scenario, the learned residual agents and their references (zero/random self-motion,
repulsive velocity, in the learned agents' env and interface) on ``thesis-position``, and the
report's section for the self-motion agents on the position task."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from leaderboard import registry
from leaderboard.__main__ import build_parser, main, prepare
from leaderboard.cells import AVOIDANCE_METHODS, CONTROLLERS

REPO = Path(__file__).resolve().parents[2]
REFS = (
    "reference/zero_self_motion",
    "reference/random_self_motion",
    "reference/repulsive_velocity_self_motion",
)
QUICK = ["--quick", "--plant", "analytic", "--seeds", "0,1", "--jobs", "1", "--no-progress"]
QUICK += ["--reps", "10", "--no-figures"]


@pytest.fixture
def no_checkpoints(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(registry, "CHECKPOINT_DIR", tmp_path / "none")


def _prepare(argv: list[str]):
    args = build_parser().parse_args(argv)
    args.argv = argv
    return prepare(args)


def test_interface_defaults_are_the_training_defaults() -> None:
    """The references' fallback interface = agents' AGENT_ENV_DEFAULTS + the hyperparameter
    files' env_kwargs (redundant preset), minus what the registry sets itself."""
    from agents.residual import AGENT_ENV_DEFAULTS
    from agents.train import load_hyperparams

    for algo in ("sac", "ppo"):
        hp = load_hyperparams(algo, "redundant")  # the file's entry as agents.train reads it
        kw = {**AGENT_ENV_DEFAULTS, **hp["env_kwargs"]}
        # moving_obstacle: the registry sets it per scenario (a cell with an obstacle path)
        for key in ("action_mode", "base_controller", "avoidance", "task", "moving_obstacle"):
            kw.pop(key, None)
        assert kw == registry.SELF_MOTION_INTERFACE, algo


def test_references_use_the_shipped_agents_interface(checkpoints: Path) -> None:
    agents = {a.name: a for a in registry.all_agents()}
    learned = agents["learned/sac_tiny"]
    for name in REFS:
        ref = agents[name]
        assert ref.task == "position" and ref.env_id == learned.env_id
        assert ref.controller == learned.controller == registry.BEST_BASE_CONTROLLER
        assert dict(ref.env_kwargs) == dict(learned.env_kwargs)
    assert agents["reference/repulsive_velocity_self_motion"].avoidance == "repulsive_velocity"
    assert agents["reference/random_self_motion"].stochastic
    # a checkpoint with another interface: the most common one wins
    cfg = json.loads((checkpoints / "sac_tiny" / "config.json").read_text())
    for name, repeat in (("b", 40), ("c", 10)):
        shutil.copytree(checkpoints / "sac_tiny", checkpoints / name)
        cfg["env_kwargs"]["action_repeat"] = repeat
        (checkpoints / name / "config.json").write_text(json.dumps(cfg))
    interface, src = registry.self_motion_interface(registry.shipped_agents())
    assert interface["action_repeat"] == 40 and "most common" in src


def test_default_plan_pairs_agents_with_scenarios_of_their_task(checkpoints: Path) -> None:
    cells, prov, _ = _prepare(["--plan", "thesis", "--out", "/tmp/unused-plan-out"])
    by_agent: dict[str, set[str]] = {}
    for c in cells:
        by_agent.setdefault(c.agent.name, set()).add(c.scenario.name)
    baselines = {f"{c}/{a}" for c in CONTROLLERS for a in AVOIDANCE_METHODS}
    for name in baselines | {"trivial/zero_self_motion", "trivial/random_self_motion"}:
        assert by_agent.pop(name) == {"thesis"}, name
    for name in ("learned/sac_tiny", *REFS):
        assert by_agent.pop(name) == {"thesis-position"}, name
    assert not by_agent
    seeds = {c.seed for c in cells if c.agent.name == "reference/random_self_motion"}
    assert seeds == {0, 1, 2}
    assert prov["plan"]["name"] == "thesis"
    assert [p["name"] for p in prov["plan"]["parts"]] == ["torque", "self_motion"]
    assert "learned/sac_tiny" in prov["plan"]["parts"][1]["agents"]
    assert not Path("/tmp/unused-plan-out").exists()


def test_plan_usage_errors(no_checkpoints: None, tmp_path: Path) -> None:
    err = io.StringIO()
    out = tmp_path / "out"
    with contextlib.redirect_stderr(err):
        assert main(["--plan", "thesis", "--scenarios", "thesis", "--out", str(out)]) == 2
        assert main(["--plan", "thesis", "--agent", "nope/*", "--out", str(out)]) == 2
    assert "drop --scenarios" in err.getvalue() and "matches no agent" in err.getvalue()
    assert not out.exists()


def test_plan_run_reports_the_self_motion_agents(checkpoints: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    argv = [*QUICK, "--plan", "thesis", "--out", str(out)]
    argv += ["--agent", "learned/*,reference/*,trivial/*,smc_mdi1/none"]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    assert rc == 0, err.getvalue()
    df = pd.read_csv(out / "leaderboard.csv")
    assert (df["status"] == "ok").all(), df["error"].tolist()
    pos = df[df["scenario"] == "thesis-position"]
    assert set(pos["agent"]) == {"learned/sac_tiny", *REFS}
    assert set(df[df["scenario"] == "thesis"]["agent"]) == {
        "smc_mdi1/none",
        "trivial/zero_self_motion",
        "trivial/random_self_motion",
    }
    prov = json.loads((out / "leaderboard.json").read_text())
    learned_kw = prov["cells"][pos[pos["agent"] == "learned/sac_tiny"]["key"].iloc[0]]
    for key in pos["key"]:
        kw = prov["cells"][key]["env_kwargs"]
        assert prov["cells"][key]["env_id"] == "Puma560AvoidRedundant-v0"
        for k in ("action_repeat", "self_motion_hold", "self_motion_scale", "reference_mode"):
            assert kw[k] == learned_kw["env_kwargs"][k], (key, k)
        assert kw["base_controller"] == "smc_mdi1" and kw["task"] == "position"
    sm = pd.read_csv(out / "summary_self_motion.csv")
    assert set(sm["agent"]) == {"learned/sac_tiny", *REFS}
    md = (out / "LEADERBOARD.md").read_text()
    section = md.split("## Self-motion agents on the position task")[1].split("\n## ")[0]
    for name in ("learned/sac_tiny", *REFS):
        assert f"| {name} |" in section, name
    assert "trivial/zero_self_motion" not in section and "smc_mdi1/none" not in section
    assert "min clearance IQM (m)" in section and "max torque/limit IQM" in section
    assert "action_repeat=40" in section
    html = (out / "index.html").read_text()
    assert "Self-motion agents on the position task" in html and "learned/sac_tiny" in html


def test_make_leaderboard_uses_the_plan() -> None:
    make = (REPO / "Makefile").read_text()
    recipe = make.split("\nleaderboard:")[1].split("\n\n")[0]
    assert "-m leaderboard --plan tiers --publish" in recipe
    text = build_parser().format_help()
    assert "--plan" in text and "thesis-position" in text and "tiers:*" in text


def test_tiers_plan_puts_every_agent_on_30_scenarios_of_its_task(checkpoints: Path) -> None:
    """Plan ``tiers``: the thesis tables part (MuJoCo, version-1 ``thesis``), then every agent
    on every scenario of its task in the tier set, every tier (selected by tier name from
    the file), analytic plant, 3 seeds for the stochastic agents only."""
    from leaderboard.tiers import load_tier_set

    cells, prov, _ = _prepare(["--plan", "tiers", "--out", "/tmp/unused-plan-out"])
    ts = load_tier_set()
    tables = [c for c in cells if c.scenario.tier is None]
    assert {c.scenario.name for c in tables} == {"thesis"}
    assert {c.scenario.plant for c in tables} == {"mujoco"} and len(tables) == 28
    tiered = [c for c in cells if c.scenario.tier is not None]
    assert {c.scenario.plant for c in tiered} == {"analytic"}
    by_agent: dict[str, set[str]] = {}
    for c in tiered:
        assert c.agent.task in (None, c.scenario.task)
        by_agent.setdefault(c.agent.name, set()).add(c.scenario.name)
    for name, scen in by_agent.items():
        task = "position" if name.startswith(("learned/", "reference/")) else "thesis"
        want = {s.name for s in ts.scenarios if s.task == task}
        assert scen == want and len(scen) >= 30, name
    assert "reference/planned_self_motion" in by_agent and "learned/sac_tiny" in by_agent
    for c in tiered:
        assert c.seed in ({0, 1, 2} if c.agent.stochastic else {0})
    n_random = sum(c.agent.name == "trivial/random_self_motion" for c in tiered)
    assert n_random == 3 * len(by_agent["trivial/random_self_motion"])
    assert prov["plan"]["tier_set"]["sha256"] == ts.sha256
    # a tier of the set joins by name: the selection is the set's own list of tiers
    assert {c.scenario.tier for c in tiered} == {s.tier for s in ts.scenarios}
    # the moving_obstacle tier is evaluated (no scenario skipped): its cells carry the path
    # and are made with moving_obstacle=True; the learned agent sees them through the adapter
    assert "skipped_scenarios" not in prov["plan"]
    moving = [c for c in tiered if c.scenario.tier == "moving_obstacle"]
    assert moving and all(
        c.scenario.obstacle_path == ts.by_name(c.scenario.name).obstacle_path
        and c.env_kwargs()["moving_obstacle"] is True
        for c in moving
    )
    tiny = next(c.agent for c in tiered if c.agent.name == "learned/sac_tiny")
    learned = {c.observation_adapter for c in moving if c.agent.name == "learned/sac_tiny"}
    # trained with the obstacle velocity (the hyperparameters' interface): no adapter
    want = None if tiny.env_kwargs.get("moving_obstacle") is True else "drop_obstacle_velocity"
    assert learned == {want}, tiny.env_kwargs
    assert {c.observation_adapter for c in moving if c.agent.kind != "sb3"} == {None}


def test_thesis_plan_does_not_get_the_planned_reference(checkpoints: Path) -> None:
    cells, _, _ = _prepare(["--plan", "thesis", "--out", "/tmp/unused-plan-out"])
    assert "reference/planned_self_motion" not in {c.agent.name for c in cells}


def test_report_header_names_the_tier_set_beside_the_scenario_set() -> None:
    """A tiers run reads two files (the thesis tables' scenario set and the tier set): the
    report's header names both hashes, a run without tiers only the first."""
    from leaderboard.report import _tier_set_note

    prov = {"plan": {"tier_set": {"path": "/x/leaderboard/scenarios_v2.json", "sha256": "ab12"}}}
    note = _tier_set_note(prov)
    assert "scenarios_v2.json" in note and "ab12" in note and "thesis tables" in note
    assert _tier_set_note({"plan": None}) == "" and _tier_set_note({}) == ""
