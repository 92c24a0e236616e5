"""The agents' training distribution over the tiers, its avoidance signal, the registered
self-motion ids' defaults and the acceptance criterion (no training here)."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import puma_gym
from agents.residual import AGENT_ENV_DEFAULTS, ResidualReward, RewardConfig
from agents.train_scenarios import (
    DEFAULT_POOL,
    POOL_DIR,
    PoolFileError,
    load_pool,
    pool_has_moving,
)
from leaderboard.acceptance import THESIS_METHODS, success, summarise
from leaderboard.tiers import load_tier_set
from leaderboard.train_pool import (
    GENERATOR,
    GENERATORS,
    MIN_DISTANCE_TO_EVAL,
    MIN_PATH_DISTANCE_TO_EVAL,
    check_pool,
    generate_pool,
    path_distance,
)
from puma_gym.robot.params import TORQUE_LIMITS
from puma_gym.task.obstacle import MovingObstacle

SELF_MOTION_IDS = ("Puma560AvoidSelfMotion-v0", "Puma560AvoidRedundant-v0")
POOL_V1 = POOL_DIR / "train_pool_v1.json"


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


def test_the_version_1_pool_is_kept_and_is_the_static_part_of_version_2() -> None:
    """--version 1 redraws the shipped v1 file; v2's first entries are exactly v1's (the
    moving entries come from their own stream and are appended)."""
    v1 = json.loads(POOL_V1.read_text())
    again = generate_pool(GENERATORS[1])
    for key in ("entries", "generator", "format"):
        assert again[key] == v1[key], key
    v2 = json.loads(DEFAULT_POOL.read_text())
    assert v2["entries"][: len(v1["entries"])] == v1["entries"]
    assert all(e["tier"] == "moving_obstacle" for e in v2["entries"][len(v1["entries"]):])
    assert not pool_has_moving(load_pool(POOL_V1)) and pool_has_moving(load_pool())


def test_the_pool_covers_the_tiers_and_is_held_out_from_the_evaluation_set() -> None:
    doc = check_pool(DEFAULT_POOL)
    tiers = [e["tier"] for e in doc["entries"]]
    for tier, n in GENERATOR["n"].items():
        assert tiers.count(tier) == n, tier
    ts = load_tier_set(check_plans=False)
    eval_centres = np.array([s.obstacle_centre for s in ts.scenarios if s.task == "position"])
    eval_paths = [MovingObstacle.from_dict(s.obstacle_path) for s in ts.scenarios
                  if s.task == "position" and s.obstacle_path is not None]
    assert len(eval_paths) == 20  # moving_obstacle and moving_blocking (held out by its draw)
    t = np.arange(0.0, 8.0 + 1e-9, 0.01)  # a finer grid than path_distance's 0.04 s
    for e in doc["entries"]:
        if e["tier"] == "nominal":
            continue
        if e["tier"] == "moving_obstacle":
            assert set(e["options"]) == {"obstacle_path"}, e["name"]
            path = MovingObstacle.from_dict(e["options"]["obstacle_path"])
            centre = path.position(0.0)
            p = np.array([path.position(float(x)) for x in t])
            for q in eval_paths:  # largest same-time distance, recomputed
                gap = np.linalg.norm(p - np.array([q.position(float(x)) for x in t]), axis=1).max()
                assert gap >= MIN_PATH_DISTANCE_TO_EVAL, e["name"]
            assert path.max_speed <= 0.3 and e["moving"]["nominal_min_clearance_m"] < 0.0
        else:
            centre = np.asarray(e["options"]["obstacle_centre"])
        d = np.linalg.norm(eval_centres - centre, axis=1)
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


def test_path_distance() -> None:
    a = {"kind": "linear", "start": [0.3, 0.0, 0.4], "end": [0.3, 0.2, 0.4], "t0": 1.0, "t1": 3.0,
         "radius": 0.1}
    b = {**a, "start": [0.3, 0.0, 0.45], "end": [0.3, 0.2, 0.45]}  # 5 cm above, all the time
    c = {**a, "t0": 2.0, "t1": 4.0}  # the same line 1 s later: largest gap mid-motion
    assert path_distance(a, a) == 0.0
    assert path_distance(a, b) == pytest.approx(0.05)
    t = np.linspace(0, 8, 8001)
    pa, pc = MovingObstacle.from_dict(a), MovingObstacle.from_dict(c)
    ref = max(np.linalg.norm(pa.position(float(x)) - pc.position(float(x))) for x in t)
    assert path_distance(a, c) == pytest.approx(ref, abs=2e-3) and 0.05 < ref < 0.2


def test_the_env_accepts_every_pool_entry() -> None:
    """Every entry passes the env's own scenario_pool validation (placeable, holdable), in the
    single and the batched env with moving_obstacle=True; without the flag the moving entries
    are refused, naming the entry and the flag; the v1 pool still loads without it."""
    pool = load_pool()
    env = gym.make("Puma560AvoidRedundant-v0", plant="analytic", moving_obstacle=True,
                   scenario_pool=pool)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (33,)
    env.close()
    venv = gym.make_vec("Puma560AvoidRedundant-v0", num_envs=32, plant="analytic",
                        moving_obstacle=True, scenario_pool=pool)
    obs, _ = venv.reset(seed=0)
    assert obs.shape == (32, 33)
    venv.close()
    first_moving = next(i for i, o in enumerate(pool) if "obstacle_path" in o)
    with pytest.raises(ValueError, match=rf"scenario_pool\[{first_moving}\].*moving_obstacle=True"):
        gym.make("Puma560AvoidRedundant-v0", plant="analytic", scenario_pool=pool)
    gym.make("Puma560AvoidRedundant-v0", plant="analytic", scenario_pool=load_pool(POOL_V1)).close()


def _zero_run_batched(options: list[dict], moving: bool, steps: int) -> dict[str, np.ndarray]:
    """Zero action in the batched env, env i reset with options[i]; per-step q, clearance,
    termination flags and observations (``steps`` steps or until all ended)."""
    n = len(options)
    venv = gym.make_vec("Puma560AvoidRedundant-v0", num_envs=n, plant="analytic",
                        moving_obstacle=moving)
    base = venv.unwrapped if hasattr(venv, "unwrapped") else venv
    obs, _ = base.reset(seed=0)
    for i, o in enumerate(options):
        mask = np.zeros(n, dtype=bool)
        mask[i] = True
        obs[i] = base.reset(options={**o, "reset_mask": mask})[0][i]
    rec: dict[str, list] = {"obs": [obs.copy()], "q": [], "clear": [], "term": []}
    alive = np.ones(n, dtype=bool)
    for _ in range(steps):
        obs, _, term, trunc, info = base.step(np.zeros((n, 6)))
        rec["obs"].append(obs.copy())
        rec["q"].append(np.asarray(info["q"]).copy())
        rec["clear"].append(np.where(alive, np.asarray(info["inner_min_clearance"]), np.nan))
        rec["term"].append(term.copy())
        alive &= ~(term | trunc)
        if not alive.any():
            break
    venv.close()
    return {k: np.array(v) for k, v in rec.items()}


def test_static_entries_behave_as_before_with_the_moving_flag() -> None:
    """The nominal, a near, a mismatch and a blocking entry: with moving_obstacle=True (a path
    at rest) the episode is the one without the flag (joint states, clearances, collisions),
    and the observation is the static layout plus a zero velocity block."""
    doc = json.loads(DEFAULT_POOL.read_text())
    pool = load_pool()
    picks = [next(o for o, e in zip(pool, doc["entries"], strict=True) if e["tier"] == t)
             for t in ("nominal", "near", "mismatch", "blocking")]
    static = _zero_run_batched(picks, False, 60)
    moving = _zero_run_batched(picks, True, 60)
    assert static["q"].shape == moving["q"].shape
    np.testing.assert_array_equal(static["q"], moving["q"])
    np.testing.assert_array_equal(static["clear"], moving["clear"])
    np.testing.assert_array_equal(static["term"], moving["term"])
    assert static["term"][:, 3].any()  # the blocking entry collides, in both
    from puma_gym.envs.observation import ObservationLayout

    vel = ObservationLayout(3, True).slices()["obstacle_velocity"]
    so, mo = static["obs"], moving["obs"]
    assert mo.shape[-1] == so.shape[-1] + 3
    assert np.all(mo[..., vel] == 0.0)
    np.testing.assert_array_equal(np.delete(mo, np.arange(mo.shape[-1])[vel], axis=-1), so)


def test_moving_pool_entries_collide_without_avoidance_in_the_batched_env() -> None:
    """The generator's acceptance ran the single env; the batched env agrees on 8 entries."""
    doc = json.loads(DEFAULT_POOL.read_text())
    moving = [o for o, e in zip(load_pool(), doc["entries"], strict=True)
              if e["tier"] == "moving_obstacle"][:8]
    rec = _zero_run_batched(moving, True, 200)
    assert rec["term"].any(axis=0).all()
    assert np.all(np.nanmin(rec["clear"], axis=0) < 0.0)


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

    m = SimpleNamespace(task_error=np.zeros(3), clearance_links={2: 0.05, 3: 0.2})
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
    collides on every blocking scenario, the planned reference succeeds on at least 8 in 9
    of them (its proofs were verified on MuJoCo; on the analytic plant blocking-position-07
    reaches a torque limit, max |tau| / limit = 1.0, in the session-5 run), and the batched
    run equals the single env's."""
    from agents import CHECKPOINT_DIR
    from agents.loading import load_agent
    from leaderboard.acceptance import acceptance, run_batched, run_single

    ckpt = sorted(p for p in CHECKPOINT_DIR.iterdir() if p.name.startswith("sac_redundant"))[0]
    # the verdict on the one tier run (0202b3c refuses verdict tiers that were not run)
    res = acceptance({"sac": [ckpt]}, tiers=("blocking",), verdict_tiers=("blocking",))
    assert res["summary"]["success_rate"]["base"]["blocking"] == 0.0
    # 19 of the 20 position scenarios since the extension (agents_results.md 0.5: 0.95)
    assert res["summary"]["success_rate"]["planned"]["blocking"] >= 8 / 9
    agent = load_agent(ckpt, task="position")
    blk = [s for s in load_tier_set().scenarios if s.task == "position" and s.tier == "blocking"]
    b = run_batched(agent, agent.env_kwargs, blk[:1])[0]
    s = run_single(agent, {**agent.env_kwargs, "plant": "analytic"}, blk[0])
    assert b["success"] == s["success"] and b["min_clearance_m"] == pytest.approx(s["min_clearance_m"], abs=1e-6)


def test_verdict_needs_every_ci_above_zero_on_each_acceptance_tier() -> None:
    """Synthetic rows on blocking and moving_obstacle (3 scenarios each): an agent that
    succeeds everywhere passes against references that fail everywhere; the same agent
    against a thesis method that succeeds on the moving tier does not (its difference there
    is 0), and the pooled tier is reported; a tracking ratio above 1.1 in one cell fails."""
    from leaderboard.acceptance import POOLED, REFERENCE_TIERS, verdict

    class S:
        def __init__(self, name: str, tier: str) -> None:
            self.name, self.tier = name, tier

    scen = {t: [S(f"{t}{i}", t) for i in range(3)] for t in ("near", *REFERENCE_TIERS)}
    names = [s.name for v in scen.values() for s in v]
    row = lambda n, ok, e=1e-3: {"scenario": n, "success": ok, "max_pos_err_m": e}  # noqa: E731
    base = [[row(n, n.startswith("near")) for n in names]]
    agent = [[row(n, True) for n in names] for _ in range(3)]
    rows = {"sac": agent, "base": base, "planned": [[row(n, True) for n in names]],
            **{m: [[row(n, n.startswith("near")) for n in names]] for m in THESIS_METHODS}}
    summ = summarise(rows, scen, names, ["sac"])
    assert summ["verdict"]["sac"]["pass"] is True
    assert summ["vs"][POOLED]["sac"]["scenarios"] == 6
    assert summ["tracking"]["sac"]["cells"] == 9 and summ["tracking"]["sac"]["max_ratio"] == 1.0
    rows2 = dict(rows)
    rows2["repulsive_velocity"] = [[row(n, not n.startswith("blocking")) for n in names]]
    summ2 = summarise(rows2, scen, names, ["sac"])
    v = verdict(summ2, "sac")
    assert v["pass"] is False
    assert v["tiers"]["moving_obstacle"]["not_above_zero"] == ["repulsive_velocity"]
    assert v["tiers"]["blocking"]["ci_above_zero"] is True
    rows3 = dict(rows)
    rows3["sac"] = [[row(n, True, 1.2e-3 if n == "near0" and k == 0 else 1e-3) for n in names]
                    for k in range(3)]
    assert summarise(rows3, scen, names, ["sac"])["verdict"]["sac"]["tracking_within"] is False
    # a tier missing for the group: no verdict
    rows4 = {**rows, "sac": [[r for r in run if not r["scenario"].startswith("moving")] for run in agent]}
    assert summarise(rows4, scen, names, ["sac"])["verdict"]["sac"]["pass"] is None


def test_verdict_tiers_are_a_parameter_and_must_be_run() -> None:
    """The session-6 statement's verdict tiers (blocking, moving_blocking): the verdict and
    the pooled tier follow them; the CLI refuses a verdict tier that is not run (exit 2)."""
    from leaderboard.acceptance import main, verdict

    class S:
        def __init__(self, name: str, tier: str) -> None:
            self.name, self.tier = name, tier

    tiers_ = ("blocking", "moving_blocking")
    scen = {t: [S(f"{t}{i}", t) for i in range(3)] for t in ("near", *tiers_)}
    names = [s.name for v in scen.values() for s in v]
    row = lambda n, ok, e=1e-3: {"scenario": n, "success": ok, "max_pos_err_m": e}  # noqa: E731
    rows = {"sac": [[row(n, True) for n in names] for _ in range(3)],
            "base": [[row(n, n.startswith("near")) for n in names]],
            "planned": [[row(n, True) for n in names]],
            **{m: [[row(n, n.startswith("near")) for n in names]] for m in THESIS_METHODS}}
    summ = summarise(rows, scen, names, ["sac"], tiers_)
    assert summ["verdict"]["sac"]["pass"] is True
    assert set(summ["verdict"]["sac"]["tiers"]) == set(tiers_)
    assert summ["vs"]["blocking+moving_blocking"]["sac"]["scenarios"] == 6
    assert verdict(summ, "sac")["pass"] is None  # the default tiers (moving_obstacle) lack rows
    assert main(["--group", "x=agents/checkpoints/sac_tiers_s0", "--tiers", "blocking",
                 "--verdict-tiers", "blocking,moving_blocking"]) == 2
    for bad in ("", ",", "blocking,blocking"):  # none, or one twice (review)
        assert main(["--group", "x=agents/checkpoints/sac_tiers_s0", "--tiers", "blocking",
                     "--verdict-tiers", bad]) == 2


def test_the_version_3_pool_is_version_2_static_plus_moving_blocking_draws() -> None:
    """--version 3 redraws the shipped v3 file: v2's static entries unchanged, 24 moving
    entries whose crossing depth is the moving_blocking tier's, held out from every tier."""
    v3_path = POOL_DIR / "train_pool_v3.json"
    v3 = json.loads(v3_path.read_text())
    again = generate_pool(GENERATORS[3])
    for key in ("entries", "generator", "format"):
        assert again[key] == v3[key], key
    v2 = json.loads(DEFAULT_POOL.read_text())
    static = [e for e in v2["entries"] if e["tier"] != "moving_obstacle"]
    assert v3["entries"][: len(static)] == static
    moving = v3["entries"][len(static):]
    assert len(moving) == 24 and all(e["tier"] == "moving_obstacle" for e in moving)
    assert v3["generator"]["tiers"]["moving_obstacle"]["penetration_m"] == [0.01, 0.03]
    check_pool(v3_path)  # held out: centres and paths, every evaluation tier
