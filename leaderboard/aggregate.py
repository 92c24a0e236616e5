"""Per-agent aggregates: normalised score, rliable IQM with stratified-bootstrap CIs, Pareto.

Score of one cell (one row of the CSV), in [0, 1], higher is better::

    score = 0                                   if the cell failed, collided, diverged or
                                                lost tracking (status != ok, collided,
                                                diverged or tracking_failed)
    score = 0.5 S_track + 0.3 S_clear + 0.2 S_torque   otherwise

    S_track  = mean over the task's error axes a of 1 / (1 + e_a / r_a),
               e_a the maximum absolute error, r = 0.2 mm (x, y, z), 0.05 deg (angles):
               an error equal to the thesis-scale reference halves the term
    S_clear  = min(1, max(0, c / 0.10 m)), c the minimum capsule-obstacle clearance:
               0 at contact, 1 from a 10 cm margin on (the env's clearance-reward margin)
    S_torque = 1 - mean_j min(1, tau_max_j / tau_limit_j): torque headroom to the
               thesis limits (97.6, 107.36, 89.4, 24.2, 20.1, 21.3 N m)

Per agent: the interquartile mean (IQM) of the score over its scenarios x seeds, with a 95%
confidence interval from rliable's stratified bootstrap (``rliable.library.
get_interval_estimates``, 2000 resamples, ``task_bootstrap=True``: runs = seeds are resampled
within each scenario and the scenarios themselves are resampled, since the evaluation set
is a sample of the documented ranges). The same bootstrap gives IQMs and CIs of the raw
quantities: maximum position error (mm, max over x, y, z), minimum clearance (m) and the
maximum torque ratio (max over joints of tau_max / limit).

Ranking: by score IQM, descending (ties: higher CI lower bound, then name). The Pareto
view marks the agents not dominated on (position error IQM: lower, clearance IQM: higher,
torque ratio IQM: lower).
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from leaderboard.planner import TASK_BOUND
from puma_gym.metrics import TASK_AXES
from puma_gym.robot.params import TORQUE_LIMITS
from puma_gym.stats import stratified_bootstrap

__all__ = [
    "SCORE_WEIGHTS",
    "TRACK_REFERENCE",
    "CLEARANCE_REFERENCE_M",
    "SCORING_MARKDOWN",
    "iqm",
    "row_scores",
    "aggregate",
    "pareto_mask",
]

SCORE_WEIGHTS = {"tracking": 0.5, "clearance": 0.3, "torque": 0.2}
TRACK_REFERENCE = {"mm": 0.2, "deg": 0.05}
CLEARANCE_REFERENCE_M = 0.10
BOOTSTRAP_REPS = 2000
CHANNELS = ("score", "track_err_mm", "clearance_m", "torque_ratio")

SCORING_MARKDOWN = """\
**Score of a cell** (one agent, scenario, seed), in [0, 1], higher is better:
`score = 0.5 S_track + 0.3 S_clear + 0.2 S_torque`, and `score = 0` if the cell failed,
collided, diverged or lost tracking.

* `S_track` = mean over the task's error axes of `1 / (1 + e / r)`, `e` the maximum
  absolute error, `r` = 0.2 mm (x, y, z) or 0.05 deg (angles): an error equal to this
  thesis-scale reference halves the term.
* `S_clear` = `clip(c / 0.10 m, 0, 1)`, `c` the minimum capsule-obstacle clearance of links
  2-3 (0 at contact, 1 from a 10 cm margin on).
* `S_torque` = `1 - mean_j min(1, tau_max_j / tau_limit_j)`, the headroom to the thesis torque
  limits.

**Ranking**: agents sorted by the interquartile mean (IQM) of the score over their
scenarios x seeds; the 95% confidence interval is rliable's stratified bootstrap
(2000 resamples, seeds resampled within scenarios and scenarios resampled). The other
IQM columns use the same bootstrap. **Pareto**: not dominated on (max position error IQM
lower, min clearance IQM higher, max torque ratio IQM lower)."""


def iqm(values: np.ndarray) -> float:
    """Interquartile mean (25% trimmed mean, as ``rliable.metrics.aggregate_iqm``) of the
    finite entries of ``values``; NaN if there are none."""
    v = np.asarray(values, dtype=np.float64).ravel()
    v = np.sort(v[~np.isnan(v)])
    n = v.size
    if n == 0:
        return float("nan")
    k = int(0.25 * n)
    return float(np.mean(v[k : n - k]))


def _iqm_columns(x: np.ndarray) -> np.ndarray:
    """IQM over the first two axes (runs, tasks) of each trailing column, NaNs ignored."""
    flat = x.reshape(x.shape[0] * x.shape[1], -1)
    total = flat.shape[0]
    s = np.sort(flat, axis=0)  # NaNs sort last
    n = total - np.isnan(flat).sum(axis=0)
    if np.all(n == total):
        k = int(0.25 * total)
        return s[k : total - k].mean(axis=0)
    out = np.full(flat.shape[1], np.nan)
    for c in np.flatnonzero(n):
        k = int(0.25 * n[c])
        out[c] = s[k : n[c] - k, c].mean()
    return out


def _num(df: pd.DataFrame, col: str) -> pd.Series:
    if col not in df:
        return pd.Series(np.nan, index=df.index)
    return pd.to_numeric(df[col], errors="coerce")


def row_scores(df: pd.DataFrame) -> pd.DataFrame:
    """The per-cell score and its parts (columns ``score``, ``s_track``, ``s_clear``,
    ``s_torque``, ``track_err_mm``, ``clearance_m``, ``torque_ratio``, ``failed``)."""
    out = pd.DataFrame(index=df.index)
    err_cols = [c for c in df.columns if c.startswith("max_e_") and c.endswith(("_mm", "_deg"))]
    terms = []
    for c in err_cols:
        ref = TRACK_REFERENCE["mm"] if c.endswith("_mm") else TRACK_REFERENCE["deg"]
        terms.append(1.0 / (1.0 + _num(df, c).abs() / ref))
    s_track = (
        pd.concat(terms, axis=1).mean(axis=1, skipna=True)
        if terms
        else pd.Series(np.nan, index=df.index)
    )
    clearance = _num(df, "min_clearance_m")
    s_clear = (clearance / CLEARANCE_REFERENCE_M).clip(0.0, 1.0)
    ratios = pd.concat(
        [_num(df, f"max_tau_{j + 1}") / float(TORQUE_LIMITS[j]) for j in range(6)], axis=1
    )
    s_torque = 1.0 - ratios.clip(upper=1.0).mean(axis=1, skipna=False)
    status = df["status"] if "status" in df else pd.Series("ok", index=df.index)
    failed = (status.astype(str) != "ok") | s_track.isna() | s_clear.isna() | s_torque.isna()
    for flag in ("collided", "diverged", "tracking_failed"):
        failed |= _num(df, flag).fillna(0.0) > 0.5
    w = SCORE_WEIGHTS
    score = w["tracking"] * s_track + w["clearance"] * s_clear + w["torque"] * s_torque
    out["score"] = score.where(~failed, 0.0).astype(float)
    out["s_track"] = s_track
    out["s_clear"] = s_clear
    out["s_torque"] = s_torque
    pos = [c for c in ("max_e_x_mm", "max_e_y_mm", "max_e_z_mm") if c in df]
    out["track_err_mm"] = (
        pd.concat([_num(df, c) for c in pos], axis=1).max(axis=1) if pos else np.nan
    )
    out["clearance_m"] = clearance
    out["torque_ratio"] = ratios.max(axis=1, skipna=False)
    out["failed"] = failed
    return out


def pareto_mask(points: pd.DataFrame, minimise: list[str], maximise: list[str]) -> pd.Series:
    """True for the rows not dominated by another row (rows with a NaN are never optimal)."""
    cols = list(minimise) + list(maximise)
    vals = points[cols].to_numpy(dtype=float).copy()
    vals[:, len(minimise) :] *= -1.0  # all objectives to minimise
    ok = ~np.isnan(vals).any(axis=1)
    mask = np.zeros(len(points), dtype=bool)
    for i in np.flatnonzero(ok):
        others = vals[ok]
        dominated = np.any(np.all(others <= vals[i], axis=1) & np.any(others < vals[i], axis=1))
        mask[i] = not dominated
    return pd.Series(mask, index=points.index)


def _agent_matrix(g: pd.DataFrame) -> tuple[np.ndarray, tuple[int, ...], tuple[str, ...]]:
    """(seeds, scenarios, channels) array of one agent; scenarios missing a seed are dropped."""
    seeds = tuple(sorted(int(v) for v in g["seed"].unique()))
    keep = tuple(
        str(s) for s, sg in g.groupby("scenario", sort=True) if set(sg["seed"]) >= set(seeds)
    )
    x = np.full((len(seeds), len(keep), len(CHANNELS)), np.nan)
    for j, sc in enumerate(keep):
        sg = g[g["scenario"] == sc].drop_duplicates("seed", keep="last").set_index("seed")
        for i, seed in enumerate(seeds):
            x[i, j, :] = sg.loc[seed, list(CHANNELS)].to_numpy(dtype=float)
    return x, seeds, keep


def _bootstrap(
    matrices: dict[str, np.ndarray], reps: int, seed: int
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """IQM and 95% CI of every channel of every agent with rliable's stratified bootstrap.

    Agents whose matrices have the same (seeds, scenarios) layout are bootstrapped in one
    call, stacked along the trailing axis: each agent's resamples are then the same index
    draws, which leaves every agent's own (marginal) interval unchanged and is much faster.
    """
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    groups: dict[tuple[int, int], list[str]] = {}
    for name, x in matrices.items():
        groups.setdefault(x.shape[:2], []).append(name)
    n_ch = len(CHANNELS)
    for names in groups.values():
        stacked = np.concatenate([matrices[n] for n in names], axis=2)
        pt, ci = stratified_bootstrap(stacked, _iqm_columns, reps=reps, seed=seed)
        for k, name in enumerate(names):
            sl = slice(k * n_ch, (k + 1) * n_ch)
            out[name] = (pt[sl], ci[:, sl])
    return out


def aggregate(df: pd.DataFrame, reps: int = BOOTSTRAP_REPS, seed: int = 0) -> pd.DataFrame:
    """One row per agent: counts, IQM and 95% CI of each channel, Pareto flag, rank."""
    if df.empty:
        return pd.DataFrame()
    df = df.copy()
    df["seed"] = pd.to_numeric(df["seed"], errors="coerce").astype(int)
    scores = row_scores(df)
    df = pd.concat([df, scores], axis=1)
    records = []
    matrices: dict[str, np.ndarray] = {}
    status = df["status"].astype(str) if "status" in df else pd.Series("ok", index=df.index)
    for agent, g in df.groupby("agent", sort=False):
        x, _, kept = _agent_matrix(g)
        if x.size:
            matrices[str(agent)] = x
        records.append(
            {
                "agent": str(agent),
                "kind": g["kind"].iloc[0] if "kind" in g else "",
                "controller": g["controller"].iloc[0],
                "avoidance": g["avoidance"].iloc[0],
                "tasks": ",".join(dict.fromkeys(g["task"].astype(str))) if "task" in g else "",
                "n_cells": int(len(g)),
                "n_scenarios": int(g["scenario"].nunique()),
                "n_seeds": int(g["seed"].nunique()),
                "n_failed": int(g["failed"].sum()),
                "n_errors": int((status[g.index] != "ok").sum()),
            }
        )
    estimates = _bootstrap(matrices, reps, seed)
    for rec in records:
        pt, ci = estimates.get(
            rec["agent"], (np.full(len(CHANNELS), np.nan), np.full((2, len(CHANNELS)), np.nan))
        )
        for c, name in enumerate(CHANNELS):
            rec[f"{name}_iqm"] = float(pt[c])
            rec[f"{name}_lo"] = float(ci[0, c])
            rec[f"{name}_hi"] = float(ci[1, c])
    out = pd.DataFrame(records)
    out["pareto"] = pareto_mask(out, ["track_err_mm_iqm", "torque_ratio_iqm"], ["clearance_m_iqm"])
    out = out.sort_values(
        ["score_iqm", "score_lo", "agent"], ascending=[False, False, True], na_position="last"
    ).reset_index(drop=True)
    out.insert(0, "rank", range(1, len(out) + 1))
    return out


def fmt_ci(point: float, lo: float, hi: float, digits: int = 3) -> str:
    """``0.812 [0.790, 0.830]`` (or ``-`` for NaN)."""
    if point is None or (isinstance(point, float) and math.isnan(point)):
        return "-"
    return f"{point:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


# ----------------------------------------------------------------------------- tier ranking
TORQUE_RATIO_TOL = 1e-9
"""Slack of ``torques within limits`` (the env saturates at the limit: ratio 1 exactly)."""

SUCCESS_MARKDOWN = """\
**Success** of a cell (one episode), from its CSV row: `status == ok` (the cell ran) and
`collided == 0` and `diverged == 0` and `tracking_failed == 0` (the env's three
terminations: capsule clearance below 0, a diverged state, tracking error beyond the task
bound of 5 cm in position / 0.5 rad in angle; with none of them the episode reached the
horizon, `duration_s` = the trajectory's 8 s) and `min_clearance_m > 0` and
`max_tau_j / limit_j <= 1` for every joint (torques within the thesis limits) and the
task tracked within the success bound over the whole episode: every position axis within
5 mm (`max_e_x_mm`, `max_e_y_mm`, `max_e_z_mm`) and every task angle within 0.02 rad
(1.15 deg; `max_e_alpha_deg`, `max_e_beta_deg` where the task has them), the bound the
planner's proofs and the agents' acceptance verify (`leaderboard.planner.TASK_BOUND`; the
env's 5 cm / 0.5 rad only ends an episode whose tool is lost).
**Success rate** of an agent: the mean over its scenarios of the per-scenario success
(averaged over seeds for a stochastic agent), with a 95 % stratified-bootstrap CI: the
scenarios are resampled with replacement within each tier (strata = tiers; rliable's
`StratifiedIndependentBootstrap`, `puma_gym.stats.tier_bootstrap`, 2000 resamples), so each
tier keeps its number of scenarios. Min clearance, max position error and max torque
ratio: IQM over the scenarios (per-scenario seed mean) with the same bootstrap.
**P(improvement)** over the task's base controller: rliable's probability of improvement
of the agent's cell score (the score defined below: 0 for a failed episode) over the
base's, per scenario (P(X > Y) + P(X = Y)/2 over pairs of seeds), averaged over the shared
scenarios, with the tier-stratified bootstrap over scenarios. Base: `smc_mdi1/none` for the
thesis task (the thesis's best-tracking law without avoidance) and
`reference/zero_self_motion` for the position task (the residual agents' base controller
with zero self-motion: what a self-motion agent adds to it)."""

BASE_AGENTS = {"thesis": "smc_mdi1/none", "position": "reference/zero_self_motion"}
"""The base controller of each task's ranking (P(improvement) is over it)."""

TIER_CHANNELS = ("success", "clearance_m", "track_err_mm", "torque_ratio")


def success_flags(df: pd.DataFrame) -> pd.Series:
    """The success of each row (see :data:`SUCCESS_MARKDOWN`): bool Series."""
    status = df["status"].astype(str) if "status" in df else pd.Series("ok", index=df.index)
    ok = status == "ok"
    for flag in ("collided", "diverged", "tracking_failed"):
        ok &= ~(_num(df, flag).fillna(0.0) > 0.5)
    # a cell without metrics has no clearance and no torques: not a success (below)
    ok &= _num(df, "min_clearance_m").fillna(-1.0) > 0.0
    for j in range(6):
        ratio = _num(df, f"max_tau_{j + 1}") / float(TORQUE_LIMITS[j])
        ok &= ratio.fillna(np.inf) <= 1.0 + TORQUE_RATIO_TOL
    # every axis of the row's task within the success bound (NaN there: no success; the
    # other tasks' columns are NaN and not read; a task axis without a CSV column, the
    # vertical_free task's gamma, cannot be checked: metrics.ERROR_COLUMNS has none)
    task = df["task"].astype(str) if "task" in df else pd.Series("", index=df.index)
    known = task.isin(list(TASK_AXES))
    for name, axes in (*TASK_AXES.items(), ("", ("x", "y", "z", "alpha", "beta"))):
        rows = (task == name) if name else ~known  # no task named: every column it has
        if not rows.any():
            continue
        for axis in axes:
            col, bound = (
                (f"max_e_{axis}_mm", SUCCESS_POSITION_MM) if axis in ("x", "y", "z")
                else (f"max_e_{axis}_deg", SUCCESS_ANGLE_DEG)
            )
            if col in df:
                value = _num(df, col)
                within = (value <= bound) if name else ~(value > bound)
                ok &= ~rows | within
    return ok


SUCCESS_POSITION_MM = TASK_BOUND["position_m"] * 1e3
"""Largest max |tool position error| per axis (mm) of a successful episode."""
SUCCESS_ANGLE_DEG = math.degrees(TASK_BOUND["angle_rad"])
"""Largest max |task angle error| (deg) of a successful episode."""


def failed_cells(df: pd.DataFrame) -> pd.Series:
    """The rows the ranking tables count as ``failed`` (``row_scores``' ``failed``: the cell
    raised, collided, diverged or lost tracking, or has no metrics); the CLI's summary line
    counts the same."""
    if df.empty:
        return pd.Series(dtype=bool)
    return row_scores(df)["failed"]


def _tier_iqm(x: np.ndarray) -> np.ndarray:
    """Statistic of the tier bootstrap: per channel (trailing axis), the mean for
    ``success`` and the IQM (NaNs ignored) for the others."""
    flat = x.reshape(x.shape[0] * x.shape[1], -1)
    out = np.empty(flat.shape[1])
    out[0] = np.nanmean(flat[:, 0]) if np.isfinite(flat[:, 0]).any() else np.nan
    for c in range(1, flat.shape[1]):
        out[c] = iqm(flat[:, c])
    return out


def _tier_iqm_resamples(*xs: np.ndarray) -> np.ndarray:
    """:func:`_tier_iqm_of_strata` on every resample at once (``xs``: ``(reps, n_s, 1, C)``
    per stratum, tier_bootstrap's ``vectorized``): the same numbers, resample by resample
    (rows with a NaN take the scalar :func:`iqm`)."""
    x = np.concatenate(xs, axis=1)
    reps = x.shape[0]
    flat = x.reshape(reps, x.shape[1] * x.shape[2], -1)
    n = flat.shape[1]
    out = np.empty((reps, flat.shape[2]))
    succ = flat[:, :, 0]
    any_finite = np.isfinite(succ).any(axis=1)
    out[:, 0] = np.nan
    if any_finite.any():
        out[any_finite, 0] = np.nanmean(succ[any_finite], axis=1)
    k = int(0.25 * n)
    for c in range(1, flat.shape[2]):
        col = flat[:, :, c]
        nan_rows = np.isnan(col).any(axis=1)
        out[:, c] = np.sort(col, axis=1)[:, k : n - k].mean(axis=1)
        for r in np.flatnonzero(nan_rows).tolist():
            out[r, c] = iqm(col[r])
    return out


def _mean_resamples(*xs: np.ndarray) -> np.ndarray:
    """The mean of the concatenated strata of every resample (``(reps, n_s, ...)`` each):
    :func:`_mean_of` and the P(improvement) statistic, resample by resample."""
    x = np.concatenate(xs, axis=1)
    return x.reshape(x.shape[0], -1).mean(axis=1)[:, None]


def _scenario_table(g: pd.DataFrame) -> pd.DataFrame:
    """Per scenario of one agent: tier, and the seed means of the tier channels."""
    return (
        g.groupby("scenario", sort=True)
        .agg(tier=("tier", "first"), **{c: (c, "mean") for c in TIER_CHANNELS})
        .reset_index()
    )


def _strata(sc: pd.DataFrame, cols: tuple[str, ...]) -> list[np.ndarray]:
    return [t[list(cols)].to_numpy(dtype=float) for _, t in sc.groupby("tier", sort=True)]


def task_rankings(
    df: pd.DataFrame, reps: int = BOOTSTRAP_REPS, seed: int = 0, jobs: int = 1
) -> dict[str, dict[str, pd.DataFrame]]:
    """Per task variant of the rows that carry a ``tier``: ``{"ranking": one row per agent
    (success rate and IQMs with CIs, P(improvement) over the base, rank), "tiers": success
    rate per agent and tier with CI}``. Agents are ranked by success rate (ties: higher CI
    lower bound, then min clearance IQM, then name).

    ``jobs``: worker processes for the agents' bootstraps (each bootstrap seeds its own
    resampling, so the result is the same for any ``jobs``; tested); 1 runs them here."""
    if df.empty or "tier" not in df:
        return {}
    df = df[df["tier"].notna() & (df["tier"].astype(str) != "")].copy()
    if df.empty:
        return {}
    df["seed"] = pd.to_numeric(df["seed"], errors="coerce").astype(int)
    scores = row_scores(df)
    df["success"] = success_flags(df).astype(float)
    df["score"] = scores["score"]
    df["failed"] = scores["failed"]
    for c in ("clearance_m", "track_err_mm", "torque_ratio"):
        df[c] = scores[c]
    df.loc[df["success"].isna(), "success"] = 0.0
    jobs_in: list[tuple[str, str, pd.DataFrame, pd.DataFrame, bool, int, int]] = []
    for task, tg in df.groupby("task", sort=False):
        base = BASE_AGENTS.get(str(task))
        base_rows = tg[tg["agent"] == base] if base is not None else tg.iloc[0:0]
        for agent, g in tg.groupby("agent", sort=False):
            jobs_in.append((str(task), str(agent), g, base_rows, agent == base, reps, seed))
    if jobs > 1 and len(jobs_in) > 1:
        from leaderboard.runner import worker_pool  # the cells' pool (dies with this process)

        with worker_pool(jobs) as pool:
            results = list(pool.map(_agent_ranking, jobs_in, chunksize=4))
    else:
        results = [_agent_ranking(j) for j in jobs_in]
    out: dict[str, dict[str, pd.DataFrame]] = {}
    for task in dict.fromkeys(j[0] for j in jobs_in):
        records = [r for j, (r, _) in zip(jobs_in, results, strict=True) if j[0] == task]
        tier_records = [t for j, (_, ts) in zip(jobs_in, results, strict=True) if j[0] == task
                        for t in ts]
        rank = pd.DataFrame(records).sort_values(
            ["success_iqm", "success_lo", "clearance_m_iqm", "agent"],
            ascending=[False, False, False, True], na_position="last",
        ).reset_index(drop=True)
        rank.insert(0, "rank", range(1, len(rank) + 1))
        out[task] = {"ranking": rank, "tiers": pd.DataFrame(tier_records)}
    return out


def _agent_ranking(
    job: tuple[str, str, pd.DataFrame, pd.DataFrame, bool, int, int],
) -> tuple[dict[str, object], list[dict[str, object]]]:
    """One agent's ranking row and per-tier rows (``task_rankings``; module level, so a
    worker process can run it)."""
    from puma_gym.stats import probability_of_improvement, tier_bootstrap

    task, agent, g, base_rows, is_base, reps, seed = job
    sc = _scenario_table(g)
    pt, ci = tier_bootstrap(_strata(sc, TIER_CHANNELS), _tier_iqm_of_strata, reps=reps, seed=seed,
                            vectorized=_tier_iqm_resamples)
    rec: dict[str, object] = {
        "agent": agent,
        "kind": g["kind"].iloc[0] if "kind" in g else "",
        "task": task,
        "n_cells": int(len(g)),
        "n_scenarios": int(g["scenario"].nunique()),
        "n_seeds": int(g["seed"].nunique()),
        "n_success": int(g["success"].sum()),
        "n_failed": int(g["failed"].sum()),
    }
    for c, name in enumerate(TIER_CHANNELS):
        rec[f"{name}_iqm"] = float(pt[c])
        rec[f"{name}_lo"] = float(ci[0, c])
        rec[f"{name}_hi"] = float(ci[1, c])
    rec.update(_improvement(g, base_rows, is_base, reps, seed,
                            probability_of_improvement, tier_bootstrap))
    tier_records: list[dict[str, object]] = []
    for tier, tsc in sc.groupby("tier", sort=False):
        tp, tci = tier_bootstrap([tsc[["success"]].to_numpy(dtype=float)], _mean_of,
                                 reps=reps, seed=seed, vectorized=_mean_resamples)
        tier_records.append({"agent": agent, "tier": str(tier),
                             "n_scenarios": int(len(tsc)), "success": float(tp[0]),
                             "lo": float(tci[0, 0]), "hi": float(tci[1, 0])})
    return rec, tier_records


def _tier_iqm_of_strata(*xs: np.ndarray) -> np.ndarray:
    """The ranking's statistic on the resampled strata (tier_bootstrap's layout)."""
    return _tier_iqm(np.concatenate(xs, axis=0))


def _mean_of(x: np.ndarray) -> np.ndarray:
    """The per-tier success statistic: the mean, as a 1-entry array."""
    return np.array([np.mean(x)])


def _improvement(
    g: pd.DataFrame, base: pd.DataFrame, is_base: bool, reps: int, seed: int,
    poi: object, boot: object,
) -> dict[str, float]:
    """P(improvement) of the agent's cell score over the base's (see SUCCESS_MARKDOWN)."""
    nan = {"poi": float("nan"), "poi_lo": float("nan"), "poi_hi": float("nan")}
    if is_base or base.empty:
        return nan
    shared = sorted(set(g["scenario"]) & set(base["scenario"]))
    if not shared:
        return nan
    per: list[tuple[str, float]] = []
    for s in shared:
        x = g[g["scenario"] == s]["score"].to_numpy(dtype=float)
        y = base[base["scenario"] == s]["score"].to_numpy(dtype=float)
        per.append((str(g[g["scenario"] == s]["tier"].iloc[0]), poi(x, y)))  # type: ignore[operator]
    frame = pd.DataFrame(per, columns=["tier", "p"])
    strata = [t[["p"]].to_numpy(dtype=float) for _, t in frame.groupby("tier", sort=True)]
    pt, ci = boot(strata, lambda *xs: np.array([np.mean(np.concatenate(xs, axis=0))]),  # type: ignore[operator]
                  reps=reps, seed=seed, vectorized=_mean_resamples)
    return {"poi": float(pt[0]), "poi_lo": float(ci[0, 0]), "poi_hi": float(ci[1, 0])}
