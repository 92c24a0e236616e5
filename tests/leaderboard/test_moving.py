"""Moving-obstacle cells (the ``moving_obstacle`` tier of ``leaderboard/scenarios_v2.json``).

Independent computations: the obstacle centre the env reports and the policy sees is
compared with ``MovingObstacle.position(t)`` of the scenario's path, the env's clearance
with ``puma_gym.task.obstacle.capsule_clearance`` at that centre; the batched cells with the
single-env evaluation of the same cells; the adapter's index map with the blocks of
``ObservationLayout`` and with a real env's two observations of one state.
"""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import puma_gym  # noqa: F401  (registers the env ids)
from leaderboard.adapter import (
    DROP_OBSTACLE_VELOCITY,
    DropObstacleVelocity,
    adapt_policy,
    static_observation_indices,
)
from leaderboard.batched import batch_key, batch_support, run_batch
from leaderboard.cells import METRIC_COLUMNS, Cell, Scenario
from leaderboard.evaluate import run_cell
from leaderboard.registry import all_agents, load_policy, shipped_agents, validate_agent
from leaderboard.runner import ResumeError, RunConfig, read_rows, run_cells
from leaderboard.tiers import load_tier_set
from puma_gym.envs.observation import ObservationLayout, observation_divisor
from puma_gym.robot.kinematics import TASKS, task_dim
from puma_gym.rollout import run_episode
from puma_gym.task.obstacle import MovingObstacle, Obstacle, capsule_clearance

SHIPPED_CHECKPOINTS = Path(__file__).resolve().parents[2] / "agents" / "checkpoints"
AGENTS = {a.name: a for a in all_agents()}
TIERS = load_tier_set()

# Tolerances of single-env vs batched minima (m). A learned agent: the network predicts on
# a batch in the batched path (float32 matrix products of another shape) and the residual's
# rounding then drifts (measured up to 5e-10 m on two moving position scenarios). A
# baseline: the plant path is not the same at the start (the torque-mode policy's first
# command is zero, the in-env stack acts from the first inner step; leaderboard/batched.py),
# the transient decays to rounding (measured 6e-17 m on the minimum clearance of
# moving_obstacle-thesis-08). A reference (zero self-motion in both paths) runs the same
# plant path: bit for bit (asserted as such).
LEARNED_TOL = 1e-6
BASELINE_TOL = 1e-9


def _scenario(name: str, plant: str = "analytic") -> Scenario:
    ts = TIERS.by_name(name)
    return replace(ts.to_scenario(), tier=ts.tier, plant=plant)


def _early_moving(task: str, n: int) -> list[str]:
    """The ``n`` moving scenarios of ``task`` whose sphere starts moving first (the base
    controller collides early: short, cheap episodes)."""
    sc = sorted(TIERS.tier("moving_obstacle"), key=lambda s: float(s.obstacle_path["t0"]))
    return [s.name for s in sc if s.task == task][:n]


def _early_static(task: str) -> str:
    sc = sorted(TIERS.tier("blocking"), key=lambda s: float(s.blocking["time_s"]))
    return next(s.name for s in sc if s.task == task)


# ------------------------------------------------------------------ the scenario and cell
def test_scenario_carries_the_path_in_its_key_and_env() -> None:
    name = _early_moving("thesis", 1)[0]
    sc = _scenario(name)
    ts = TIERS.by_name(name)
    assert sc.moving and sc.obstacle_path == ts.obstacle_path
    cell = Cell(AGENTS["smc_mdi1/none"], sc, 0)
    assert cell.env_kwargs()["moving_obstacle"] is True
    assert cell.reset_options() == {"obstacle_path": ts.obstacle_path}
    # the key changes with the path (fingerprint) and not with the dict's key order
    moved = dict(ts.obstacle_path, t1=float(ts.obstacle_path["t1"]) + 0.01)
    assert Cell(cell.agent, replace(sc, obstacle_path=moved), 0).key != cell.key
    shuffled = dict(reversed(list(ts.obstacle_path.items())))
    assert Cell(cell.agent, replace(sc, obstacle_path=shuffled), 0).key == cell.key
    # the round trip keeps it; a fixed-obstacle scenario's dict (and key) has no path
    assert Scenario.from_dict(sc.to_dict()) == sc
    static = _scenario("near-thesis-01")
    assert "obstacle_path" not in static.to_dict() and static.reset_options() is None
    assert "moving_obstacle" not in Cell(cell.agent, static, 0).env_kwargs()
    ident = cell.identity()
    assert json.loads(ident["obstacle_path"]) == ts.obstacle_path
    assert "observation_adapter" not in ident  # a baseline reads either layout


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"start": [0.0, -0.5, -0.2]}, "must start (t = 0) at obstacle_centre"),
        ({"radius": 0.05}, "differs from obstacle_radius"),
        ({"kind": "spiral"}, "obstacle_path is malformed"),
    ],
)
def test_scenario_refuses_a_bad_path(change: dict, words: str) -> None:
    ts = TIERS.by_name(_early_moving("thesis", 1)[0])
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        replace(ts.to_scenario(), obstacle_path={**ts.obstacle_path, **change})
    with pytest.raises(ValueError, match="must be a JSON object"):
        replace(ts.to_scenario(), obstacle_path=[1, 2, 3])  # type: ignore[arg-type]


# ------------------------------------------------------------------ the adapter
@pytest.mark.parametrize("task", TASKS)
def test_adapter_index_map_is_the_layout_without_the_velocity(task: str) -> None:
    m = task_dim(task)
    idx = static_observation_indices(task)
    full, static = ObservationLayout(m, moving=True), ObservationLayout(m)
    assert idx.size == static.size == full.size - 3 and len(set(idx.tolist())) == idx.size
    fs, ss = full.slices(), static.slices()
    for name, sl in ss.items():  # block by block: the same block of the moving layout
        assert idx[sl].tolist() == list(range(fs[name].start, fs[name].stop)), name
    vel = set(range(fs["obstacle_velocity"].start, fs["obstacle_velocity"].stop))
    assert vel.isdisjoint(idx.tolist()) and vel | set(idx.tolist()) == set(range(full.size))
    # every kept entry has its static scale
    assert np.array_equal(
        observation_divisor(task, 8.0, moving=True)[idx], observation_divisor(task, 8.0)
    )


@pytest.mark.parametrize("task", ["thesis", "position"])
def test_adapter_gives_the_static_envs_observation(task: str) -> None:
    """One state, two envs: the fixed obstacle of ``moving_obstacle=False`` and the same
    sphere as a path at rest with ``moving_obstacle=True`` (the env accepts obstacle_centre
    with the flag): the adapted observation is the static one, bit for bit."""
    kw = {"plant": "analytic", "task": task}
    static = gym.make("Puma560Avoid-v0", **kw)
    moving = gym.make("Puma560Avoid-v0", moving_obstacle=True, **kw)
    o_s, _ = static.reset(seed=3)
    o_m, _ = moving.reset(seed=3)
    for _ in range(5):
        a = np.full(6, 0.1)
        o_s, *_ = static.step(a)
        o_m, *_ = moving.step(a)
    assert o_m.shape == (o_s.size + 3,)
    adapter = DropObstacleVelocity(None, task)
    assert np.array_equal(adapter.adapt(o_m), o_s)
    assert np.array_equal(adapter.adapt(np.stack([o_m, o_m])), np.stack([o_s, o_s]))
    with pytest.raises(ValueError, match="moving-obstacle observation has"):
        adapter.adapt(o_s)
    assert adapt_policy("p", None, task) == "p"
    with pytest.raises(ValueError, match="unknown observation adapter"):
        adapt_policy("p", "other", task)
    static.close()
    moving.close()


def test_learned_agent_runs_through_the_adapter_single_and_batched(checkpoints: Path) -> None:
    """A learned agent trained without moving_obstacle: its moving cells use the adapter
    (CSV column), the single env and the batch give the same outcome and minimum
    clearance; an agent whose config says moving_obstacle=True gets the flag (and no
    adapter) on every tier, fixed obstacles included."""
    # a shipped session-3 checkpoint: trained on fixed obstacles (no velocity observed)
    (spec,) = [a for a in shipped_agents(SHIPPED_CHECKPOINTS) if a.name == "learned/sac_redundant_s0"]
    assert "moving_obstacle" not in spec.env_kwargs
    spec = validate_agent(spec)
    cells = [Cell(spec, _scenario(n), 0) for n in _early_moving("position", 2)]
    assert all(c.observation_adapter == DROP_OBSTACLE_VELOCITY for c in cells)
    assert cells[0].identity()["observation_adapter"] == DROP_OBSTACLE_VELOCITY
    assert all(batch_support(c) is None for c in cells)
    static_cell = Cell(spec, _scenario("near-position-01"), 0)
    assert static_cell.observation_adapter is None
    assert batch_key(static_cell) != batch_key(cells[0])
    batched = run_batch(cells)
    for cell, res in zip(cells, batched, strict=True):
        single = run_cell(cell)
        assert single.row["collided"] == res.row["collided"], cell.key
        assert res.row["min_clearance_m"] == pytest.approx(
            single.row["min_clearance_m"], abs=LEARNED_TOL
        )
    trained_moving = replace(spec, env_kwargs={**spec.env_kwargs, "moving_obstacle": True})
    for sc in (_scenario("near-position-01"), cells[0].scenario):
        c = Cell(trained_moving, sc, 0)
        assert c.moving and c.env_kwargs()["moving_obstacle"] is True
        assert c.observation_adapter is None


# ------------------------------------------------------------------ single env vs batch
def test_moving_baseline_cells_single_env_equal_batch() -> None:
    """Thesis baselines (no avoidance; repulsive forces, whose avoidance acts) on two
    moving scenarios: the batch (in-env stack, zero residual) and the single env
    (torque-mode policy): success flags and episode length equal, distance minima to
    :data:`BASELINE_TOL`."""
    names = _early_moving("thesis", 2)
    for agent in ("smc_mdi1/none", "computed_torque/repulsive_forces"):
        cells = [Cell(AGENTS[agent], _scenario(n), 0) for n in names]
        assert all(batch_support(c) is None for c in cells), agent
        for cell, res in zip(cells, run_batch(cells), strict=True):
            single = run_cell(cell)
            for col in ("collided", "diverged", "tracking_failed", "duration_s"):
                assert res.row[col] == single.row[col], (cell.key, col)
            for col in ("min_clearance_m", "min_D2_m", "min_D3_m"):
                assert res.row[col] == pytest.approx(single.row[col], abs=BASELINE_TOL, rel=0), (
                    cell.key, col)


def test_planned_reference_on_a_moving_scenario_is_zero_self_motion() -> None:
    """``reference/planned_self_motion`` has no proof for a moving obstacle: it runs (no
    crash) and equals the zero self-motion action in its own env, single and batched."""
    spec = AGENTS["reference/planned_self_motion"]
    zero = replace(spec, name="test/zero_self_motion", kind="trivial", path=None)
    sc = _scenario(_early_moving("position", 1)[0])
    planned = run_cell(Cell(spec, sc, 0))
    plain = run_cell(Cell(zero, sc, 0))
    assert planned.error is None
    for col in METRIC_COLUMNS:
        assert planned.row[col] == plain.row[col] or (
            np.isnan(planned.row[col]) and np.isnan(plain.row[col])
        ), col
    (batched,) = run_batch([Cell(spec, sc, 0)])
    assert batched.row["min_clearance_m"] == planned.row["min_clearance_m"]
    policy = load_policy(spec)
    assert isinstance(policy.predict(np.zeros(ObservationLayout(3, True).size))[0], np.ndarray)
    assert policy.replaying is False


# ------------------------------------------------------------------ the moving centre
def test_avoidance_and_distances_follow_the_moving_centre() -> None:
    """The thesis method (repulsive forces) in the single env: at every step the centre in
    the policy's observation and in info is the path's position at that time, and the
    env's clearance is the capsule clearance to the sphere there (independent geometry).
    The avoidance reads that centre: the same policy fed the start centre instead acts
    differently."""
    name = _early_moving("thesis", 1)[0]
    cell = Cell(AGENTS["computed_torque/repulsive_forces"], _scenario(name), 0)
    path = MovingObstacle.from_dict(cell.scenario.obstacle_path)
    env = gym.make(cell.env_id, **cell.env_kwargs())
    base = env.unwrapped
    layout = ObservationLayout(task_dim(base.task), moving=True).slices()

    class Spy:
        def __init__(self, inner: object, freeze: bool = False) -> None:
            self.inner, self.freeze, self.seen = inner, freeze, []

        def reset(self, seed: int | None = None) -> None:
            self.inner.reset(seed=seed)

        def predict(self, obs: np.ndarray, **kw: object):
            obs = np.array(obs)
            self.seen.append(obs[layout["obstacle_centre"]].copy())
            if self.freeze:
                obs[layout["obstacle_centre"]] = path.position(0.0)
                obs[layout["obstacle_velocity"]] = 0.0
            return self.inner.predict(obs, **kw)

    def policy(freeze: bool = False) -> Spy:
        return Spy(load_policy(cell.agent, seed=0, task=base.task, tool_length=base.tool_length,
                               trajectory=base.trajectory,
                               control_dt=base.control_dt * base.action_repeat), freeze)

    infos: list[dict] = []
    spy = policy()
    ep = run_episode(env, spy, 0, options=cell.reset_options(), max_time=4.0,
                     on_step=lambda i: infos.append(dict(i)))
    assert len(infos) > 100
    moved = 0.0
    for info in infos:
        want = path.position(float(info["t"]))
        assert np.allclose(info["obstacle_centre"], want, atol=1e-12)
        clear = capsule_clearance(info["q"], Obstacle(want, path.radius), tool_length=base.tool_length)
        assert min(clear.values()) == pytest.approx(float(info["clearance"]), abs=1e-9)
        moved = max(moved, float(np.linalg.norm(want - path.position(0.0))))
    assert moved > 0.05  # the sphere moved within the checked window
    # the observation's centre (what the avoidance reads) is the path's position at each step
    seen = np.array(spy.seen[1:])
    times = np.array([float(i["t"]) for i in infos[: len(seen)]])
    assert np.allclose(seen, [path.position(t) for t in times], atol=1e-12)
    frozen = run_episode(env, policy(freeze=True), 0, options=cell.reset_options(), max_time=4.0)
    a, b = ep.recorder.summary(), frozen.recorder.summary()
    assert a["min_clearance_m"] != b["min_clearance_m"] or a["max_tau_1"] != b["max_tau_1"]
    env.close()


def test_fixed_obstacle_cells_are_unchanged_by_the_flag() -> None:
    """A baseline and a reference on a fixed-obstacle scenario with ``moving_obstacle=True``
    (the env of an agent trained with it: the sphere a path at rest) give the same metrics,
    bit for bit, as without the flag (the baselines' own cells)."""
    for agent, task in (("smc_mdi1/repulsive_forces", "thesis"),
                        ("reference/zero_self_motion", "position")):
        spec = AGENTS[agent]
        sc = _scenario(_early_static(task))
        flagged = replace(spec, env_kwargs={**spec.env_kwargs, "moving_obstacle": True})
        a, b = run_cell(Cell(spec, sc, 0)).row, run_cell(Cell(flagged, sc, 0)).row
        assert Cell(flagged, sc, 0).env_kwargs()["moving_obstacle"] is True
        for col in METRIC_COLUMNS:
            assert a[col] == b[col] or (np.isnan(a[col]) and np.isnan(b[col])), (agent, col)


# ------------------------------------------------------------------ runner and resume
def test_moving_cells_run_batched_and_resume(tmp_path: Path) -> None:
    """Moving cells in the runner: batched, the CSV row carries the path, ``--resume``
    verifies and keeps them; a row whose path was edited is refused."""
    names = _early_moving("thesis", 2)
    cells = [Cell(AGENTS["smc_mdi1/none"], _scenario(n), 0) for n in names]
    out = run_cells(cells, RunConfig(out_dir=tmp_path, batch=8, progress=False))
    assert out.n_run == 2 and out.n_failed == 0
    rows = read_rows(tmp_path / "leaderboard.csv")
    assert [r["key"] for r in rows] == [c.key for c in cells]
    assert all(r["batched"] == "2" and r["tier"] == "moving_obstacle" for r in rows)
    prov = json.loads((tmp_path / "leaderboard.json").read_text())
    for r, c in zip(rows, cells, strict=True):
        assert json.loads(r["obstacle_path"]) == c.scenario.obstacle_path
        # the provenance records the env kwargs and the reset options of the cell
        assert prov["cells"][c.key]["reset_options"] == {"obstacle_path": c.scenario.obstacle_path}
        assert prov["cells"][c.key]["env_kwargs"]["moving_obstacle"] is True
    again = run_cells(cells, RunConfig(out_dir=tmp_path, batch=8, progress=False, resume=True))
    assert again.n_skipped == 2 and again.n_run == 0
    csv_path = tmp_path / "leaderboard.csv"
    with csv_path.open() as fh:
        reader = csv.DictReader(fh)
        fields, edited = reader.fieldnames, list(reader)
    edited[0]["obstacle_path"] = edited[0]["obstacle_path"].replace('"t1":', '"t1":1')
    with csv_path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(edited)
    with pytest.raises(ResumeError, match="obstacle_path"):
        run_cells(cells, RunConfig(out_dir=tmp_path, batch=8, progress=False, resume=True))
