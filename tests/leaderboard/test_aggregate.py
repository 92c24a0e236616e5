"""Score, rliable IQM and confidence intervals, Pareto front."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from leaderboard import aggregate as ag
from puma_gym.robot.params import TORQUE_LIMITS
from puma_gym.stats import load_rliable


def _row(**kw):
    r = {
        "agent": "a",
        "kind": "baseline",
        "controller": "smc_mdi1",
        "avoidance": "none",
        "scenario": "s0",
        "seed": 0,
        "status": "ok",
        "max_e_x_mm": 0.2,
        "max_e_y_mm": 0.2,
        "max_e_z_mm": 0.2,
        "max_e_alpha_deg": 0.05,
        "max_e_beta_deg": 0.05,
        "min_clearance_m": 0.05,
        "collided": 0.0,
        "diverged": 0.0,
    }
    for j in range(6):
        r[f"max_tau_{j + 1}"] = 0.5 * float(TORQUE_LIMITS[j])
    r.update(kw)
    return r


def test_score_formula() -> None:
    s = ag.row_scores(pd.DataFrame([_row()])).iloc[0]
    # errors at the references -> 0.5; clearance 5 cm -> 0.5; torques at half the limits -> 0.5
    assert s["s_track"] == pytest.approx(0.5) and s["s_clear"] == pytest.approx(0.5)
    assert s["s_torque"] == pytest.approx(0.5) and s["score"] == pytest.approx(0.5)
    assert s["track_err_mm"] == pytest.approx(0.2) and s["torque_ratio"] == pytest.approx(0.5)
    pos = ag.row_scores(
        pd.DataFrame([_row(max_e_alpha_deg=np.nan, max_e_beta_deg=np.nan, max_e_x_mm=0.0)])
    )
    assert pos["s_track"].iloc[0] == pytest.approx((1.0 + 0.5 + 0.5) / 3)  # NaN axes skipped
    for bad in (
        {"collided": 1.0},
        {"diverged": 1.0},
        {"status": "failed"},
        {"min_clearance_m": np.nan},
    ):
        assert ag.row_scores(pd.DataFrame([_row(**bad)]))["score"].iloc[0] == 0.0
    far = ag.row_scores(pd.DataFrame([_row(min_clearance_m=0.5)]))
    assert far["s_clear"].iloc[0] == 1.0


def test_iqm_matches_rliable() -> None:
    load_rliable()
    from rliable import metrics

    x = np.random.default_rng(0).uniform(size=(3, 11))
    assert ag.iqm(x) == pytest.approx(metrics.aggregate_iqm(x))
    y = np.stack([x, 2 * x], axis=2)
    y[0, 0, 1] = np.nan
    cols = ag._iqm_columns(y)
    assert cols[0] == pytest.approx(metrics.aggregate_iqm(x))
    assert cols[1] == pytest.approx(ag.iqm(np.where(np.isnan(y[..., 1]), np.nan, 2 * x)))


def test_aggregate_ranks_with_confidence_intervals() -> None:
    rng = np.random.default_rng(1)
    rows = []
    for agent, err in (("good", 0.1), ("bad", 0.6)):
        for k in range(6):
            for seed in (0, 1, 2) if agent == "good" else (0,):
                rows.append(
                    _row(
                        agent=agent,
                        scenario=f"s{k}",
                        seed=seed,
                        max_e_x_mm=err * rng.uniform(0.8, 1.2),
                    )
                )
    nan = float("nan")
    rows.append(
        _row(agent="crash", status="failed", max_e_x_mm=nan, max_e_y_mm=nan, max_e_z_mm=nan)
    )
    out = ag.aggregate(pd.DataFrame(rows), reps=300)
    assert list(out["agent"]) == ["good", "bad", "crash"] and list(out["rank"]) == [1, 2, 3]
    good = out.iloc[0]
    assert good["n_cells"] == 18 and good["n_scenarios"] == 6 and good["n_seeds"] == 3
    assert good["score_lo"] <= good["score_iqm"] <= good["score_hi"]
    assert good["score_hi"] > good["score_lo"]  # a real interval over scenarios x seeds
    crash = out.iloc[2]
    assert (
        crash["score_iqm"] == 0.0 and crash["n_errors"] == 1 and np.isnan(crash["track_err_mm_iqm"])
    )
    again = ag.aggregate(pd.DataFrame(rows), reps=300)  # seeded bootstrap: reproducible
    pd.testing.assert_frame_equal(out, again)


def test_pareto_mask() -> None:
    pts = pd.DataFrame(
        {
            "err": [1.0, 2.0, 0.5, 3.0, np.nan],
            "clear": [0.1, 0.2, 0.05, 0.1, 1.0],
            "tau": [0.5, 0.5, 0.5, 0.6, 0.1],
        }
    )
    mask = ag.pareto_mask(pts, ["err", "tau"], ["clear"])
    assert mask.tolist() == [True, True, True, False, False]


def test_success_is_defined_from_the_row_columns() -> None:
    rows = [
        _row(),
        _row(collided=1.0),
        _row(diverged=1.0),
        _row(tracking_failed=1.0),
        _row(status="failed"),
        _row(min_clearance_m=-0.001),
        _row(max_tau_2=float(TORQUE_LIMITS[1]) * 1.01),
        _row(max_tau_2=float(TORQUE_LIMITS[1])),  # saturated at the limit: within it
        _row(collided=float("nan"), min_clearance_m=float("nan")),  # no metrics: no success
        _row(max_e_y_mm=5.0),  # at the success bound: within it
        _row(max_e_y_mm=5.001),  # the tool 5 mm off: lost, though the env went on
        _row(max_e_beta_deg=float(np.degrees(0.02)) * 1.001),  # an angle beyond 0.02 rad
        _row(task="position", max_e_alpha_deg=float("nan")),  # not an axis of the task
        _row(task="position", max_e_alpha_deg=9.0),  # another task's column: not read
        _row(task="thesis", max_e_alpha_deg=float("nan")),  # a thesis axis without a value
        _row(task="thesis", max_e_x_mm=float("nan")),
    ]
    got = ag.success_flags(pd.DataFrame(rows)).tolist()
    assert got == [True, False, False, False, False, False, False, True, False,
                   True, False, False, True, True, False, False]
    assert ag.SUCCESS_POSITION_MM == 5.0 and ag.SUCCESS_ANGLE_DEG == pytest.approx(1.1459, abs=1e-4)


def _tier_rows() -> pd.DataFrame:
    rows = []
    for agent, task, kind, fails in (
        ("smc_mdi1/none", "thesis", "baseline", {"b1", "b2", "b3"}),
        ("computed_torque/none", "thesis", "baseline", {"b1", "b2", "b3", "n2"}),
        ("reference/zero_self_motion", "position", "trivial", {"b1", "b2"}),
        ("learned/x", "position", "sb3", {"b2"}),
    ):
        for scen, tier in (("n1", "near"), ("n2", "near"), ("n3", "near"), ("b1", "blocking"),
                           ("b2", "blocking"), ("b3", "blocking"), ("m1", "nominal")):
            rows.append(_row(agent=agent, kind=kind, task=task, scenario=scen, tier=tier,
                             collided=1.0 if scen in fails else 0.0))
    return pd.DataFrame(rows)


def test_task_rankings_rank_each_task_apart_with_tier_strata() -> None:
    out = ag.task_rankings(_tier_rows(), reps=300)
    assert set(out) == {"thesis", "position"}
    th = out["thesis"]["ranking"]
    assert th["agent"].tolist() == ["smc_mdi1/none", "computed_torque/none"]
    assert th["success_iqm"].tolist() == pytest.approx([4 / 7, 3 / 7])
    # strata = tiers: the near tier's 2-of-3 varies under resampling, blocking (all failed)
    # and nominal (one scenario) do not; the interval holds the point and is not degenerate
    ct = th.iloc[1]
    assert ct["success_lo"] < ct["success_iqm"] < ct["success_hi"]
    assert ct["success_lo"] >= (0 + 0 + 1) / 7 - 1e-12 and ct["success_hi"] <= 5 / 7 + 1e-12
    assert np.isnan(th.iloc[0]["poi"])  # the base itself
    assert ct["poi"] < 0.5  # worse than the base on one scenario, equal elsewhere
    pos = out["position"]["ranking"]
    assert pos["agent"].tolist() == ["learned/x", "reference/zero_self_motion"]
    assert pos.iloc[0]["poi"] > 0.5
    tiers = out["position"]["tiers"]
    row = tiers[(tiers["agent"] == "learned/x") & (tiers["tier"] == "blocking")].iloc[0]
    assert row["success"] == pytest.approx(2 / 3) and row["n_scenarios"] == 3
    assert row["lo"] < row["success"] < row["hi"]


def test_task_rankings_are_the_same_in_worker_processes() -> None:
    """``jobs=2`` runs the agents' bootstraps in spawned workers; each bootstrap seeds its
    own resampling, so every number equals the serial run's bit for bit."""
    rows = _tier_rows()
    serial = ag.task_rankings(rows, reps=200)
    parallel = ag.task_rankings(rows, reps=200, jobs=2)
    assert list(serial) == list(parallel)
    for task in serial:
        for part in ("ranking", "tiers"):
            pd.testing.assert_frame_equal(serial[task][part], parallel[task][part], check_exact=True)


def test_rows_without_tier_are_not_ranked_per_task() -> None:
    assert ag.task_rankings(pd.DataFrame([_row(task="thesis")])) == {}


@pytest.mark.parametrize("with_nan", [False, True])
def test_ranking_statistics_vectorized_equal_the_scalar_ones(with_nan: bool) -> None:
    """The vectorised tier statistics (the ranking's fast bootstrap) are the scalar ones on
    every resample, to the bit: success mean (NaN-aware), IQMs with NaN rows, the means."""
    from leaderboard.aggregate import (
        _mean_of,
        _mean_resamples,
        _tier_iqm_of_strata,
        _tier_iqm_resamples,
    )
    from puma_gym.stats import _independent_resamples

    rng = np.random.default_rng(9)
    strata = []
    for n in (1, 6, 20, 30):
        a = rng.normal(size=(n, 1, 4))
        a[:, 0, 0] = rng.integers(0, 2, size=n)
        if with_nan:
            a[rng.random(a.shape) < 0.15] = np.nan
        strata.append(a)
    res = _independent_resamples(strata, 50, 4)
    vec = _tier_iqm_resamples(*res)
    one = _mean_resamples(*[r[..., :1] for r in res])
    for r in range(50):
        want = _tier_iqm_of_strata(*[x[r] for x in res])
        assert np.array_equal(vec[r], want, equal_nan=True)
        cat = np.concatenate([x[r][..., :1] for x in res], axis=0)
        assert np.array_equal(one[r], _mean_of(cat), equal_nan=True)
