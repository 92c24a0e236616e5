"""The batched fast path of the runner (``leaderboard/batched.py``, plan ``tiers``).

Independent computation: each batched cell is compared with the single-env evaluation of
the same cell (``leaderboard.evaluate.run_cell``: the baseline's torque-mode policy, one env,
on the same analytic plant), and (slow) the success outcome with the MuJoCo plant.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from leaderboard.aggregate import success_flags
from leaderboard.batched import batch_key, batch_support, run_batch
from leaderboard.cells import Cell
from leaderboard.evaluate import run_cell
from leaderboard.registry import all_agents
from leaderboard.runner import RunConfig, plan_units, read_rows, run_cells
from leaderboard.tiers import load_tier_set

AGENTS = {a.name: a for a in all_agents()}
TIERS = load_tier_set()


def _scenario(name: str, plant: str = "analytic"):
    ts = TIERS.by_name(name)
    return replace(ts.to_scenario(), tier=ts.tier, plant=plant)


def _early_blocking(task: str, n: int) -> list[str]:
    """The ``n`` blocking scenarios of ``task`` whose nominal run collides earliest (short
    episodes for the base controller: cheap tests)."""
    sc = sorted(TIERS.tier("blocking"), key=lambda s: float(s.blocking["time_s"]))
    return [s.name for s in sc if s.task == task][:n]


# Tolerances: the batched stack is the single env's compiled stack with the same plant;
# they differ by rounding (the torque-mode policy decodes q from the scaled observation, a
# relative 1e-16 change) and, for a baseline, by its start: the torque-mode policy's first
# command is zero (one control step of delay), the in-env stack acts from the first inner
# step. That start transient decays to rounding within 0.3 s (measured: 2e-4 mm at 0.1 s,
# 3e-10 mm at 0.2 s, 1e-13 mm at 0.3 s), so a baseline's traces are compared from
# TRANSIENT_S on, its outcome and distance minima over the whole episode. 1e-6 (m, N m, mm)
# is far below any table digit and above the rounding drift; traces are compared relative to
# their scale (max(1, |value|)): a learned agent's batch predict rounds differently from its
# single predict, and over a full episode that drifts a 100 N m torque by 1.5e-6 N m (1.5e-8
# relative, measured on learned/ppo_redundant_s0).
TOL = 1e-6
TRANSIENT_S = 0.3
MINIMA = ("min_clearance_m", "min_D2_m", "min_D3_m", "duration_s")
MAXIMA = ("max_e_x_mm", "max_e_y_mm", "max_e_z_mm", "max_tau_1", "max_tau_2", "max_tau_3")
FLAGS = ("collided", "diverged", "tracking_failed")
TRACE_COLUMNS = ("e_x_mm", "e_y_mm", "e_z_mm", "tau_1", "tau_2", "tau_3", "D2", "D3")


def _compare(cells: list[Cell], trace_tol: float = TOL) -> None:
    batched = run_batch(cells)
    for cell, res in zip(cells, batched, strict=True):
        single = run_cell(cell)
        for col in FLAGS:
            assert res.row[col] == single.row[col], (cell.key, col)
        baseline = cell.agent.kind == "baseline"
        for col in MINIMA + (() if baseline else MAXIMA):
            assert res.row[col] == pytest.approx(single.row[col], abs=TOL, rel=TOL), (cell.key, col)
        st = single.traces.set_index(single.traces["t"].round(6))
        bt = res.traces.set_index(res.traces["t"].round(6))
        times = [t for t in bt.index if t >= (TRANSIENT_S if baseline else 0.0) and t in st.index]
        assert len(times) > 10
        for col in TRACE_COLUMNS:
            a, b = st.loc[times, col].to_numpy(), bt.loc[times, col].to_numpy()
            diff = np.abs(a - b) / np.maximum(1.0, np.abs(a))
            assert diff.max() < trace_tol, (cell.key, col, diff.max())


def test_baseline_as_zero_residual_self_motion_equals_its_torque_mode_policy() -> None:
    """A thesis baseline in the batch (self-motion stack, zero residual) = its torque-mode
    policy in the single env, on the same plant: cells ending early (collision, tracking
    loss) keep it cheap."""
    names = _early_blocking("thesis", 2)
    for agent in ("smc_mdi1/none", "computed_torque/repulsive_forces"):
        _compare([Cell(AGENTS[agent], _scenario(n), 0) for n in names])


@pytest.mark.slow
def test_batched_cells_equal_single_env_on_every_kind() -> None:
    """Full episodes, mismatch drawn from the seed: baselines with each avoidance, a
    learned agent (batch predict), the random reference (per-cell policies, 2 seeds)."""
    names = ["near-thesis-01", "mismatch-thesis-02", "thesis"]
    for agent in ("smc_mdd1/repulsive_torques", "smc_mdi1/repulsive_velocity"):
        _compare([Cell(AGENTS[agent], _scenario(n), 0) for n in names])
    pos = ["near-position-02", "mismatch-position-03", _early_blocking("position", 1)[0]]
    learned = sorted(a for a in AGENTS if a.startswith("learned/"))
    for agent in learned[:1] + ["reference/planned_self_motion"]:
        _compare([Cell(AGENTS[agent], _scenario(n), 0) for n in pos])
    _compare([Cell(AGENTS["reference/random_self_motion"], _scenario(pos[0]), s) for s in (0, 1)])


ADAPTIVE_TRACE_TOL = 1e-3
"""Relative tolerance on the traces of an adaptive SMC law (MDI2) after TRANSIENT_S: its
adaptation integrates the start transient (the torque-mode policy's first command is zero,
the in-env stack acts from the first step), so theta, and the torques with it, keep a
difference of ~1e-4 relative (measured 9.9e-5 on tau_1 over 8 s; MDD2: 8e-12). Outcome flags
and distance minima still agree to TOL."""


def test_adaptive_sliding_mode_in_the_batch_equals_its_torque_mode_policy() -> None:
    names = _early_blocking("thesis", 1) + ["near-thesis-01"]
    for agent in ("smc_mdi2/none", "smc_mdd2/repulsive_torques"):
        _compare([Cell(AGENTS[agent], _scenario(n), 0) for n in names], ADAPTIVE_TRACE_TOL)


def test_batch_support_is_one_check_with_a_reason() -> None:
    sc = _scenario("near-thesis-01")
    assert batch_support(Cell(AGENTS["smc_mdi1/none"], sc, 0)) is None
    # CASIF (puma_gym/fast/_casif.py) and the adaptive SMC laws (their theta per env) are
    # in the compiled batch kernel: every thesis baseline batches on the analytic plant
    for agent in ("casif1/none", "smc_mdi2/none", "smc_mdd2/repulsive_torques"):
        assert batch_support(Cell(AGENTS[agent], sc, 0)) is None, agent
    assert "analytic" in str(batch_support(Cell(AGENTS["smc_mdi1/none"], replace(sc, plant="mujoco"), 0)))
    assert "quick" in str(batch_support(Cell(AGENTS["smc_mdi1/none"], sc, 0, quick=True)))


def test_plan_units_groups_by_agent_and_falls_back() -> None:
    names = ["near-thesis-01", "near-thesis-02", "near-thesis-03"]
    cells = [Cell(AGENTS["smc_mdi1/none"], _scenario(n), 0) for n in names] + [
        Cell(AGENTS["smc_mdi2/none"], replace(_scenario(n), plant="mujoco"), 0) for n in names
    ]  # the MuJoCo cells fall back to the single env
    cfg = RunConfig(out_dir=Path("/nonexistent"), batch=2)
    units = plan_units(cells, cfg)
    assert [len(u) for u in units] == [2, 1, 1, 1, 1]  # batches first, then single cells
    assert [u[0].agent.name for u in units] == ["smc_mdi1/none"] * 2 + ["smc_mdi2/none"] * 3
    assert {batch_key(c) for c in units[0]} == {batch_key(cells[0])}
    assert plan_units(cells, RunConfig(out_dir=Path("/nonexistent"))) == [[c] for c in cells]
    fake = RunConfig(out_dir=Path("/nonexistent"), batch=64,
                     evaluator="tests.leaderboard.conftest:fake_run_cell")
    assert all(len(u) == 1 for u in plan_units(cells, fake))  # a custom evaluator: never batched


def test_batched_run_records_every_cell_and_resumes(tmp_path: Path) -> None:
    """The runner with batches: one row per cell with its checksum, trace of the nominal
    cell, and ``--resume`` keeps every row (row_sha256 verified)."""
    names = _early_blocking("thesis", 2) + ["thesis"]
    cells = [Cell(AGENTS["smc_mdi1/none"], _scenario(n), 0) for n in names]
    cfg = RunConfig(out_dir=tmp_path, batch=8, progress=False)
    out = run_cells(cells, cfg)
    assert out.n_run == 3 and out.n_failed == 0
    rows = read_rows(tmp_path / "leaderboard.csv")
    assert [r["key"] for r in rows] == [c.key for c in cells]
    assert all(r["row_sha256"] and r["tier"] and r["batched"] == "3" for r in rows)
    assert sum(bool(r["traces"]) for r in rows) == 1  # the nominal tier's cell
    again = run_cells(cells, RunConfig(out_dir=tmp_path, batch=8, progress=False, resume=True))
    assert again.n_skipped == 3 and again.n_run == 0


@pytest.mark.slow
def test_success_outcomes_agree_with_mujoco_on_a_sample() -> None:
    """The tier ranking runs on the analytic plant: on a sample across tiers and tasks
    the success outcome of each cell is the same as on MuJoCo (single env)."""
    sample = {
        "smc_mdi1/none": ["thesis", "near-thesis-03", "mismatch-thesis-04",
                          _early_blocking("thesis", 1)[0]],
        "smc_mdi1/repulsive_forces": ["near-thesis-05", _early_blocking("thesis", 2)[1]],
        "reference/zero_self_motion": ["near-position-04", "mismatch-position-05",
                                       _early_blocking("position", 1)[0]],
        "reference/planned_self_motion": [_early_blocking("position", 2)[1]],
    }
    for agent, names in sample.items():
        cells = [Cell(AGENTS[agent], _scenario(n), 0) for n in names]
        fast = pd.DataFrame([dict(r.row, status="ok") for r in run_batch(cells)])
        ref = pd.DataFrame([dict(run_cell(replace(c, scenario=replace(c.scenario, plant="mujoco"))).row,
                                 status="ok") for c in cells])
        assert success_flags(fast).tolist() == success_flags(ref).tolist(), agent
        assert np.allclose(fast["min_clearance_m"], ref["min_clearance_m"], atol=1e-3)
