"""The agents' training distribution over the tiers, its avoidance signal, the registered
self-motion ids' defaults and the acceptance criterion (no training here)."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import puma_gym
from agents.acceptance import THESIS_METHODS, success, summarise
from agents.residual import AGENT_ENV_DEFAULTS, ResidualReward, RewardConfig
from agents.train_scenarios import (
    DEFAULT_POOL,
    GENERATOR,
    MIN_DISTANCE_TO_EVAL,
    PoolFileError,
    check_pool,
    generate_pool,
    load_pool,
)
from leaderboard.tiers import load_tier_set
from puma_gym.robot.params import TORQUE_LIMITS

SELF_MOTION_IDS = ("Puma560AvoidSelfMotion-v0", "Puma560AvoidRedundant-v0")


# ----------------------------------------------------------------------- the pool file
def test_the_shipped_pool_is_what_the_stated_procedure_draws() -> None:
    """Regenerating with GENERATOR (seed 1014) gives the shipped entries and counts (the
    report's wall times, and so the file's hash, are the generating run's)."""
    shipped = json.loads(DEFAULT_POOL.read_text())
    again = generate_pool()
    for key in ("entries", "generator", "format"):
        assert again[key] == shipped[key], key
    for key in ("counts", "dropped", "draws", "placements"):
        assert again["report"][key] == shipped["report"][key], key
    assert shipped["generator"]["seed"] == GENERATOR["seed"]


def test_the_pool_covers_the_tiers_and_is_held_out_from_the_evaluation_set() -> None:
    doc = check_pool(DEFAULT_POOL)
    tiers = [e["tier"] for e in doc["entries"]]
    for tier, n in GENERATOR["n"].items():
        assert tiers.count(tier) == n, tier
    ts = load_tier_set(check_plans=False)
    eval_centres = np.array([s.obstacle_centre for s in ts.scenarios if s.task == "position"])
    for e in doc["entries"]:
        if e["tier"] != "nominal":
            d = np.linalg.norm(eval_centres - np.asarray(e["options"]["obstacle_centre"]), axis=1)
            assert d.min() >= MIN_DISTANCE_TO_EVAL, e["name"]
    v2 = json.loads(Path(ts.path).read_text())
    assert GENERATOR["seed"] != v2["generator"]["seed"]  # another seed than the tiers'
    mism = [e["options"] for e in doc["entries"] if e["tier"] == "mismatch"]
    assert all(150 <= o["payload"] <= 315 and 0 <= o["mismatch"] <= 0.2 for o in mism)


def test_a_tampered_pool_file_is_refused(tmp_path: Path) -> None:
    doc = json.loads(DEFAULT_POOL.read_text())
    doc["entries"][0]["options"]["obstacle_centre"][0] += 0.01
    bad = tmp_path / "pool.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(PoolFileError, match="sha256"):
        load_pool(bad)
    with pytest.raises(PoolFileError, match="expected"):
        load_pool(DEFAULT_POOL, expect_sha256="0" * 64)
    big = tmp_path / "big.json"
    big.write_text(" " * (2 << 20))
    with pytest.raises(PoolFileError, match="bytes"):
        load_pool(big)


def test_the_env_accepts_every_pool_entry() -> None:
    """Every entry passes the env's own scenario_pool validation (placeable, holdable)."""
    env = gym.make("Puma560AvoidRedundant-v0", plant="analytic", scenario_pool=load_pool())
    env.close()


def _zero_action_episode(options: dict) -> tuple[list[dict], list[float]]:
    env = ResidualReward(
        gym.make("Puma560AvoidRedundant-v0", plant="analytic"),
        RewardConfig(w_clearance=10.0, clearance_margin=0.25, w_termination=500.0),
    )
    env.reset(seed=0, options=options)
    infos, rewards = [], []
    while True:
        _, r, term, trunc, info = env.step(np.zeros(6, np.float32))
        infos.append(info)
        rewards.append(r)
        if term or trunc:
            break
    env.close()
    return infos, rewards


def test_a_blocking_pool_entry_collides_without_avoidance_and_the_reward_says_so() -> None:
    """Independent of the placement's kinematic construction: the base controller in the env
    collides; the training reward's clearance term is non-zero where the base controller is
    and grows (toward 0) with clearance; the collision costs the termination penalty."""
    entry = next(o for o, e in zip(load_pool(), json.loads(DEFAULT_POOL.read_text())["entries"],
                                   strict=True) if e["tier"] == "blocking")
    infos, rewards = _zero_action_episode(entry)
    assert infos[-1]["termination"] == "collision"
    terms = [i["train_reward_terms"] for i in infos]
    clear = np.array([i["inner_min_clearance"] for i in infos])
    c_term = np.array([t["clearance"] for t in terms])
    assert np.all(c_term[clear < 0.25] < 0.0) and (clear < 0.25).sum() >= 5
    order = np.argsort(clear)  # more clearance, a larger (less negative) term
    assert np.all(np.diff(c_term[order]) >= -1e-12)
    assert terms[-1]["termination"] == -500.0 and all(t["termination"] == 0.0 for t in terms[:-1])
    assert rewards[-1] < -500.0


def test_termination_term_only_at_a_terminal_state() -> None:
    w = ResidualReward.__new__(ResidualReward)
    w.config = RewardConfig(w_termination=7.0)
    w._a_prev = np.zeros(6)
    info = {"inner_min_clearance": 0.3, "clearance": 0.3, "task_error": np.zeros(3), "tau": np.zeros(6),
            "inner_max_abs_task_error": np.zeros(3),
            "inner_max_abs_tau": np.zeros(6), "q": np.zeros(6), "termination": None}
    assert w.terms(np.zeros(6), info)["termination"] == 0.0
    for why in ("collision", "tracking", "diverged"):
        assert w.terms(np.zeros(6), {**info, "termination": why})["termination"] == -7.0


# ------------------------------------------------------- registered ids (issue 17 item 4)
@pytest.mark.parametrize("env_id", SELF_MOTION_IDS)
def test_self_motion_ids_default_to_the_agents_interface(env_id: str) -> None:
    spec = gym.spec(env_id)
    for key, value in puma_gym.SELF_MOTION_INTERFACE.items():
        assert spec.kwargs[key] == value, key
    assert AGENT_ENV_DEFAULTS == puma_gym.SELF_MOTION_INTERFACE
    env = gym.make(env_id, plant="analytic")
    u = env.unwrapped
    assert (u.action_repeat, u.self_motion_hold, u.self_motion_scale) == (40, "first_order", 0.5)
    assert u.config.clearance_margin == puma_gym.SELF_MOTION_CLEARANCE_MARGIN
    assert spec.max_episode_steps == u.horizon == 200  # 8 s at 25 Hz
    env.close()
    assert gym.spec("Puma560Avoid-v0").max_episode_steps == 8000


def test_default_reward_of_the_redundant_id_has_an_avoidance_signal() -> None:
    """Zero action in the thesis scenario: the env's own clearance term is non-zero (the base
    controller passes at ~13 cm, inside the 0.25 m margin; with the torque id's 0.10 m margin
    it is 0 all episode), and it equals -w * sum over links of (1 - c/margin)^2."""
    for margin, expect_signal in ((None, True), (0.10, False)):
        kw = {} if margin is None else {"clearance_margin": margin}
        env = gym.make("Puma560AvoidRedundant-v0", plant="analytic", **kw)
        env.reset(seed=0)
        total = 0.0
        while True:
            _, _, term, trunc, info = env.step(np.zeros(6, np.float32))
            total += info["reward_terms"]["clearance"]
            if term or trunc:
                break
        env.close()
        assert (total < -1.0) == expect_signal, margin
        assert info["termination"] is None


def test_clearance_term_formula_at_one_step() -> None:
    """The env's clearance term at one inner step, recomputed from its clearances."""
    from puma_gym.envs.measure import reward_terms

    m = {"task_error": np.zeros(3), "clearance_links": {2: 0.05, 3: 0.2}}
    w = {"tracking": 1.0, "effort": 1.0, "clearance": 2.0}
    got = reward_terms(m, np.zeros(6), w, 0.25)["clearance"]
    assert got == pytest.approx(-2.0 * ((1 - 0.05 / 0.25) ** 2 + (1 - 0.2 / 0.25) ** 2))
    assert reward_terms(m, np.zeros(6), w, 0.04)["clearance"] == 0.0
    assert reward_terms(m, np.zeros(6), w)["clearance"] == pytest.approx(-2.0 * (1 - 0.5) ** 2)


# --------------------------------------------------------------------- the acceptance
def test_success_criterion() -> None:
    assert success(None, 0.001, 0.004, 0.99)
    assert not success("collision", 0.001, 0.0, 0.5)
    assert not success(None, -1e-6, 0.0, 0.5)
    assert not success(None, 0.01, 0.0051, 0.5)
    assert not success(None, 0.01, 0.0, 1.0)
    assert TORQUE_LIMITS.shape == (6,)


def test_summary_pairs_scenarios_and_signs_the_differences() -> None:
    """Synthetic rows: an agent that succeeds on 2 of 3 blocking scenarios where the base
    controller fails all: the difference is +2/3, the planned reference (3 of 3) is 1/3
    above."""

    class S:
        def __init__(self, name: str, tier: str) -> None:
            self.name, self.tier = name, tier

    blk = [S(f"b{i}", "blocking") for i in range(3)]
    row = lambda n, ok, e=1e-6: {"scenario": n, "success": ok, "max_pos_err_m": e}  # noqa: E731
    rows = {
        "sac": [[row("b0", True), row("b1", True), row("b2", False)] for _ in range(2)],
        "base": [[row("b0", False), row("b1", False), row("b2", False)]],
        "planned": [[row("b0", True), row("b1", True), row("b2", True)]],
        **{m: [[row("b0", False), row("b1", False), row("b2", False)]] for m in THESIS_METHODS},
    }
    summ = summarise(rows, {"blocking": blk}, [s.name for s in blk], ["sac"])
    d = summ["blocking_vs"]["sac"]
    assert d["sac - base"]["mean"] == pytest.approx(2 / 3)
    # scenarios are resampled too: with 3 scenarios the CI spans [0, 1] (not degenerate)
    assert 0.0 <= d["sac - base"]["lo"] < 2 / 3 < d["sac - base"]["hi"] <= 1.0
    assert d["planned - sac"]["mean"] == pytest.approx(1 / 3)
    assert summ["success_rate"]["base"]["blocking"] == 0.0
    assert summ["tracking"]["sac"]["cells"] == 0  # the base controller completes none


@pytest.mark.slow  # ~3-6 min on the shared machine: 9 blocking episodes per policy
def test_acceptance_runs_through_the_public_api() -> None:
    """The acceptance on the blocking tier with one shipped checkpoint: the base controller
    collides on every blocking scenario, the planned reference succeeds on every one (its
    proofs), and the batched run equals the single env's."""
    from agents import CHECKPOINT_DIR
    from agents.acceptance import acceptance, run_batched, run_single
    from agents.loading import load_agent

    ckpt = sorted(p for p in CHECKPOINT_DIR.iterdir() if p.name.startswith("sac_redundant"))[0]
    res = acceptance({"sac": [ckpt]}, tiers=("blocking",))
    assert res["summary"]["success_rate"]["base"]["blocking"] == 0.0
    assert res["summary"]["success_rate"]["planned"]["blocking"] == 1.0
    agent = load_agent(ckpt, task="position")
    blk = [s for s in load_tier_set().scenarios if s.task == "position" and s.tier == "blocking"]
    b = run_batched(agent, agent.env_kwargs, blk[:1])[0]
    s = run_single(agent, {**agent.env_kwargs, "plant": "analytic"}, blk[0])
    assert b["success"] == s["success"] and b["min_clearance_m"] == pytest.approx(s["min_clearance_m"], abs=1e-6)
