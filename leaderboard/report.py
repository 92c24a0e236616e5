"""Leaderboard outputs: ``LEADERBOARD.md``, PNG figures and a self-contained ``index.html``.

Everything is built from the results CSV (and the saved traces), the aggregate table of
:mod:`leaderboard.aggregate`, the provenance JSON and the thesis tables
(``puma_gym/data/thesis_tables.csv``). Figures use matplotlib's Agg backend; the HTML page
embeds them as base64 PNGs and needs no other file. Every file is written atomically.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from leaderboard.aggregate import BASE_AGENTS, SCORING_MARKDOWN, SUCCESS_MARKDOWN, fmt_ci
from leaderboard.cells import AVOIDANCE_METHODS, CONTROLLERS
from leaderboard.clips import clips_sections
from leaderboard.page import (  # the page's building blocks, importable from here too
    Report,
    Section,
    _html_text,  # noqa: F401
    _inline_md,  # noqa: F401
    html_table,  # noqa: F401
    render_html,
)
from leaderboard.runner import atomic_write_bytes, atomic_write_text
from puma_gym.robot.params import INFLUENCE_DISTANCE, TORQUE_LIMITS

__all__ = ["Report", "build_report", "thesis_tables", "format_summary", "REGENERATE"]

REGENERATE = (
    "Regenerate with `make leaderboard` (= `python -m leaderboard --plan tiers --publish`: "
    "the thesis tables (28 baselines, thesis scenario, MuJoCo), then every agent on every "
    "scenario of its task in the tier set `leaderboard/scenarios_v2.json` (analytic plant, "
    "batched), ranked per task by success rate; 3.5-4.5 min on 2 cores), which writes "
    "`results/LEADERBOARD.md`, `results/index.html`, the figures, the clips and this "
    "published copy (`leaderboard/LEADERBOARD.md`); `--plan thesis` is the leaderboard "
    "before the tiers, `make leaderboard-full` (= `python -m leaderboard`) the version-1 "
    "evaluation set."
)
THESIS_SCENARIO = "thesis"
AXIS_LABELS = {
    "e_x": ("|e_x|", "mm"),
    "e_y": ("|e_y|", "mm"),
    "e_z": ("|e_z|", "mm"),
    "e_alpha": ("|e_alpha|", "deg"),
    "e_beta": ("|e_beta|", "deg"),
}
AVOIDANCE_SHORT = {
    "none": "none",
    "repulsive_forces": "forces",
    "repulsive_torques": "torques",
    "repulsive_velocity": "velocity",
}


# ----------------------------------------------------------------------------- data helpers
def thesis_tables() -> pd.DataFrame:
    """The thesis's result tables (columns table, controller, avoidance, quantity, unit, value)."""
    with resources.files("puma_gym.data").joinpath("thesis_tables.csv").open() as fh:
        df = pd.read_csv(fh, dtype={"table": str})
    return df


def _num(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return v


def _fmt(x: Any, digits: int = 4) -> str:
    v = _num(x)
    if math.isnan(v):
        return "-"
    if v != 0 and (abs(v) >= 1e4 or abs(v) < 10 ** -(digits - 1)):
        return f"{v:.{digits - 1}e}"
    return (
        f"{v:.{digits}g}" if abs(v) < 1 else f"{v:.{max(digits - int(math.log10(abs(v))) - 1, 0)}f}"
    )


# ----------------------------------------------------------------------------- tables
def _ci(row: Any, metric: str, digits: int = 3) -> str:
    """``fmt_ci`` of an aggregated row's ``<metric>_iqm`` / ``_lo`` / ``_hi`` columns."""
    return fmt_ci(row[f"{metric}_iqm"], row[f"{metric}_lo"], row[f"{metric}_hi"], digits)


def ranking_table(agg: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for _, r in agg.iterrows():
        rows.append(
            {
                "rank": int(r["rank"]),
                "agent": r["agent"],
                "kind": r["kind"],
                "task": r.get("tasks", ""),
                "score IQM [95% CI]": _ci(r, "score"),
                "max pos. error IQM (mm)": _ci(r, "track_err_mm", 3),
                "min clearance IQM (m)": _ci(r, "clearance_m", 3),
                "max torque/limit IQM": _ci(r, "torque_ratio", 2),
                "cells": int(r["n_cells"]),
                "failed": int(r["n_failed"]),
                "Pareto": "yes" if bool(r["pareto"]) else "",
            }
        )
    return pd.DataFrame(rows)


SELF_MOTION_TASK = "position"
SELF_MOTION_KINDS = ("sb3", "trivial", "reference", "object")


def self_motion_rows(df: pd.DataFrame) -> pd.DataFrame:
    """The rows of the self-motion agents (learned, references, user objects) on the
    position-task scenarios: what the self-motion section aggregates."""
    if df.empty or "task" not in df or "kind" not in df:
        return df.iloc[0:0]
    return df[(df["task"].astype(str) == SELF_MOTION_TASK) & df["kind"].isin(SELF_MOTION_KINDS)]


def self_motion_table(agg: pd.DataFrame) -> pd.DataFrame:
    """One row per self-motion agent on the position task: clearance, tracking, torque."""
    rows = []
    for _, r in agg.iterrows():
        rows.append(
            {
                "rank": int(r["rank"]),
                "agent": r["agent"],
                "kind": r["kind"],
                "avoidance": r["avoidance"],
                "min clearance IQM (m)": _ci(r, "clearance_m", 4),
                "max pos. error IQM (mm)": _ci(r, "track_err_mm", 4),
                "max torque/limit IQM": _ci(r, "torque_ratio", 3),
                "score IQM [95% CI]": _ci(r, "score"),
                "cells": int(r["n_cells"]),
                "failed": int(r["n_failed"]),
            }
        )
    return pd.DataFrame(rows)


def _self_motion_section(
    agg_sm: pd.DataFrame | None, df: pd.DataFrame, provenance: dict[str, Any], figures: list[str]
) -> Section:
    sub = self_motion_rows(df)
    scen = ", ".join(f"`{s}`" for s in dict.fromkeys(sub["scenario"].astype(str))) or "none"
    interfaces = []
    for name, a in (provenance.get("agents") or {}).items():
        if name in set(sub["agent"].astype(str)):
            kw = {k: v for k, v in (a.get("env_kwargs") or {}).items()}
            text = ", ".join(f"{k}={v}" for k, v in sorted(kw.items()))
            if text not in interfaces:
                interfaces.append(text)
    learned = sorted(str(a) for a in set(sub["agent"].astype(str)) if a.startswith("learned/"))
    text = (
        "The learned residual agents beside their references, on the position-task scenarios "
        f"({scen}), aggregated over those cells only (IQM and 95% stratified-bootstrap CI, "
        "as in the ranking): `reference/zero_self_motion` (the base controller "
        "alone), `reference/random_self_motion` (uniform random self-motion, every seed) "
        "and `reference/repulsive_velocity_self_motion` (the thesis's repulsive velocity in "
        "the base controller's null space, zero learned action), all in the learned "
        "agents' env (`Puma560AvoidRedundant-v0`, base controller `smc_mdi1`). Min "
        "clearance: higher is better; max position error and max torque/limit: lower is "
        "better; `failed`: cells that raised, collided, diverged or lost tracking (score 0). "
        f"Env interface kwargs: {'; '.join(f'`{t}`' for t in interfaces) or '-'}. "
        + (
            f"Learned agents: {len(learned)}."
            if learned
            else "No learned agent shipped in this run (agents/checkpoints/ is empty)."
        )
    )
    return Section(
        "Self-motion agents on the position task: learned vs references",
        text=text,
        table=self_motion_table(agg_sm) if agg_sm is not None and not agg_sm.empty else None,
        figures=figures,
    )


def _reference_rows(df: pd.DataFrame, scenario: str = THESIS_SCENARIO) -> pd.DataFrame:
    """Rows of ``scenario`` (the thesis scenario), one per agent (its first seed); the
    rows of the version-1 scenario (no ``tier``) only: the tier set's nominal scenario of
    the same name runs on another plant in plan ``tiers``."""
    if df.empty or "scenario" not in df:
        return df.iloc[0:0]
    sub = df[df["scenario"] == scenario].copy()
    if "tier" in sub:
        sub = sub[sub["tier"].isna() | (sub["tier"].astype(str) == "")]
    if sub.empty:
        return sub
    sub["_seed"] = pd.to_numeric(sub["seed"], errors="coerce")
    sub = sub.sort_values("_seed").drop_duplicates("agent", keep="first")
    return sub.set_index("agent")


def thesis_layout_tables(df: pd.DataFrame, theses: pd.DataFrame) -> list[Section]:
    """The thesis's tables (2.1 ... 5.4), ours beside the thesis's values."""
    ref = _reference_rows(df)
    sections = []
    for table_id, t in theses.groupby("table", sort=False):
        controller = str(t["controller"].iloc[0])
        quantities = list(dict.fromkeys(t["quantity"]))
        is_torque = quantities[0].startswith("tau_")
        rows = []
        avoidances = [a for a in AVOIDANCE_METHODS if a in set(t["avoidance"])]
        for avoidance in avoidances:
            agent = f"{controller}/{avoidance}"
            rec: dict[str, str] = {"avoidance": avoidance}
            have = agent in ref.index
            for q in quantities:
                thesis_v = t[(t["avoidance"] == avoidance) & (t["quantity"] == q)]["value"]
                col = f"max_{q}" if is_torque else f"max_{q}_{AXIS_LABELS[q][1]}"
                label = q if is_torque else AXIS_LABELS[q][0]
                rec[f"{label} ours"] = (
                    _fmt(ref.loc[agent, col]) if have and col in ref.columns else "-"
                )
                rec[f"{label} thesis"] = _fmt(thesis_v.iloc[0]) if len(thesis_v) else "-"
            if is_torque and have and "chattering_Nm_per_step" in ref.columns:
                rec["chattering ours (N m/step)"] = _fmt(ref.loc[agent, "chattering_Nm_per_step"])
            rows.append(rec)
        if is_torque:
            title = f"Table {table_id}: {controller}, maximum |torque| (N m)"
            limits = ", ".join(f"tau_{j + 1} {TORQUE_LIMITS[j]:g}" for j in range(6))
            text = f"Torque limits (N m): {limits}."
        else:
            title = f"Table {table_id}: {controller}, maximum |tracking error| (mm, deg)"
            text = ""
        sections.append(Section(title=title, text=text, table=pd.DataFrame(rows), level=3))
    return sections


def scenario_table(provenance: dict[str, Any]) -> pd.DataFrame:
    rows = []
    for name, s in (provenance.get("scenarios") or {}).items():
        payload = s.get("payload")
        rows.append(
            {
                "scenario": name,
                "group": s.get("group", ""),
                "task": s.get("task", ""),
                "plant": s.get("plant", ""),
                "obstacle centre (m)": ", ".join(f"{v:.3f}" for v in s.get("obstacle_centre", [])),
                "payload (N)": "thesis (310/315/250)" if payload is None else f"{payload:.0f}",
                "mismatch": f"+-{100 * float(s.get('mismatch', 0)):.0f}%",
            }
        )
    return pd.DataFrame(rows)


def failures_table(df: pd.DataFrame) -> pd.DataFrame:
    if df.empty or "status" not in df:
        return pd.DataFrame()
    bad = df[df["status"].astype(str) != "ok"]
    return pd.DataFrame(
        {"cell": bad["key"].astype(str), "error": bad["error"].astype(str).str.slice(0, 300)}
    ).reset_index(drop=True)


# ----------------------------------------------------------------------------- tier ranking
def _pct_ci(point: float, lo: float, hi: float) -> str:
    return fmt_ci(point, lo, hi, 2)


def tier_ranking_table(rank: pd.DataFrame) -> pd.DataFrame:
    """The per-task ranking (``leaderboard.aggregate.task_rankings``) as a report table."""
    rows = []
    for _, r in rank.iterrows():
        rows.append(
            {
                "rank": int(r["rank"]),
                "agent": r["agent"],
                "success rate [95% CI]": _pct_ci(r["success_iqm"], r["success_lo"], r["success_hi"]),
                "min clearance IQM (m)": _ci(r, "clearance_m", 4),
                "max pos. error IQM (mm)": _ci(r, "track_err_mm", 3),
                "max torque/limit IQM": _ci(r, "torque_ratio", 3),
                "P(improvement) over base": "base" if r["agent"] in BASE_AGENTS.values()
                else fmt_ci(r["poi"], r["poi_lo"], r["poi_hi"], 2),
                "scenarios": int(r["n_scenarios"]),
                "cells": int(r["n_cells"]),
                "successes": int(r["n_success"]),
            }
        )
    return pd.DataFrame(rows)


def tier_breakdown_table(tiers: pd.DataFrame, order: list[str]) -> pd.DataFrame:
    """Success rate per agent (rows, in ranking order) and tier (columns) with CI."""
    if tiers.empty:
        return pd.DataFrame()
    names = list(dict.fromkeys(tiers["tier"]))
    rows = []
    for agent in order:
        t = tiers[tiers["agent"] == agent].set_index("tier")
        rec: dict[str, str] = {"agent": agent}
        for tier in names:
            if tier in t.index:
                r = t.loc[tier]
                rec[f"{tier} (n={int(r['n_scenarios'])})"] = _pct_ci(r["success"], r["lo"], r["hi"])
            else:
                rec[tier] = "-"
        rows.append(rec)
    return pd.DataFrame(rows)


TASK_NOTES = {
    "thesis": "The thesis task (tool position and two angles; self-motion = joint 6 alone): "
    "the 28 thesis baselines (controller x avoidance, torque mode) and the trivial "
    "references (`trivial/*`: zero / random self-motion on `smc_mdi1`). On the `blocking` "
    "tier no motion of joint 6 clears links 2-3: a controller succeeds there only by "
    "leaving the path within the 5 cm tracking bound (docs/SCENARIOS.md).",
    "position": "The position task (3 redundant DOF): the learned residual agents "
    "(`learned/*`, whatever `agents/checkpoints/` holds) and their references. "
    "`reference/planned_self_motion` replays the planner's proof on the blocking "
    "scenarios (each has one) and sends zero self-motion on the other tiers, where it "
    "equals the base controller: it is the headroom on `blocking`. On the "
    "`moving_obstacle` tier a learned agent trained without the obstacle velocity sees the "
    "observation through the adapter `drop_obstacle_velocity` (the sphere's current "
    "centre, distances and clearances, not its velocity; docs/SCENARIOS.md).",
}


def tier_sections(tiers: dict[str, dict[str, pd.DataFrame]], provenance: dict[str, Any]) -> list[Section]:
    """The per-task rankings and per-tier breakdowns of plan ``tiers``."""
    plan = provenance.get("plan") or {}
    ts = plan.get("tier_set") or {}
    skipped = plan.get("skipped_scenarios") or {}
    out = [
        Section(
            "Ranking per task variant (scenario tiers)",
            text=f"Scenario set `{_repo_relative(ts.get('path', '?'))}` (sha256 "
            f"`{ts.get('sha256', '?')}`), every tier, on the **analytic plant** (the batched "
            "compiled env where the agent allows it; success outcomes agree with MuJoCo on a "
            "sample, `tests/leaderboard/test_batched.py`). An agent is ranked only against "
            "agents of its task, by success rate (definition below), best first."
            + (
                " Scenarios left out (a field cells cannot carry yet): "
                + ", ".join(f"`{k}`" for k in skipped)
                + "."
                if skipped
                else ""
            ),
        )
    ]
    for task, parts in tiers.items():
        rank = parts["ranking"]
        out.append(
            Section(
                f"{task} task: ranking",
                text=TASK_NOTES.get(task, "")
                + f" Base controller for P(improvement): `{BASE_AGENTS.get(task, '-')}`.",
                table=tier_ranking_table(rank),
                level=3,
            )
        )
        out.append(
            Section(
                f"{task} task: success rate per tier",
                text="Success rate per tier, 95 % bootstrap CI over the tier's scenarios.",
                table=tier_breakdown_table(parts["tiers"], rank["agent"].tolist()),
                level=3,
            )
        )
    out.append(Section("How success and the tier ranking are computed", text=SUCCESS_MARKDOWN))
    return out


def format_tier_summary(tiers: dict[str, dict[str, pd.DataFrame]]) -> str:
    """Plain-text per-task rankings (what the CLI prints for plan ``tiers``)."""
    cols = ["rank", "agent", "success rate [95% CI]", "min clearance IQM (m)",
            "P(improvement) over base", "cells"]
    parts = []
    for task, p in tiers.items():
        t = tier_ranking_table(p["ranking"])[cols]
        parts.append(f"{task} task\n" + t.to_string(index=False))
    return "\n\n".join(parts)


# ----------------------------------------------------------------------------- figures
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80, metadata={"Software": None})
    _plt().close(fig)
    return buf.getvalue()


def _load_traces(out_dir: Path, rel: Any) -> pd.DataFrame | None:
    if not isinstance(rel, str) or not rel:
        return None
    path = out_dir / rel
    if not path.exists():
        return None
    try:
        return pd.read_csv(path)
    except (OSError, ValueError):
        return None


def _trace_sets(
    df: pd.DataFrame, out_dir: Path, scenario: str = THESIS_SCENARIO
) -> dict[str, pd.DataFrame]:
    """Traces of ``scenario`` (the thesis scenario) by agent (first seed)."""
    ref = _reference_rows(df, scenario)
    out = {}
    for agent, r in ref.iterrows():
        tr = _load_traces(out_dir, r.get("traces"))
        if tr is not None and "t" in tr:
            out[str(agent)] = tr
    return out


def _lines(ax: Any, series: list[tuple[str, pd.DataFrame]], col: str) -> bool:
    drawn = False
    for label, tr in series:
        if col in tr:
            ax.plot(tr["t"], tr[col], lw=1.0, label=label)
            drawn = True
    return drawn


def _controller_figures(traces: dict[str, pd.DataFrame]) -> dict[str, bytes]:
    plt = _plt()
    figs: dict[str, bytes] = {}
    d0 = float(INFLUENCE_DISTANCE[2])
    for controller in CONTROLLERS:
        series = [
            (AVOIDANCE_SHORT[a], traces[f"{controller}/{a}"])
            for a in AVOIDANCE_METHODS
            if f"{controller}/{a}" in traces
        ]
        if not series:
            continue
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), sharex=True)
        for ax, col in zip(axes, ("D2", "D3"), strict=True):
            _lines(ax, series, col)
            ax.axhline(d0, color="k", ls=":", lw=0.8, label="D0")
            ax.set_title(f"{col}(t), {controller}")
            ax.set_xlabel("t (s)")
            ax.set_ylabel(f"{col} (m)")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.subplots_adjust(left=0.08, right=0.98, top=0.88, bottom=0.16, wspace=0.25)
        figs[f"distances_{controller}.png"] = _png(fig)

        err_cols = [
            c
            for c in ("e_x_mm", "e_y_mm", "e_z_mm", "e_alpha_deg", "e_beta_deg")
            if any(c in tr for _, tr in series)
        ]
        if err_cols:
            fig, axes = plt.subplots(
                1, len(err_cols), figsize=(3.0 * len(err_cols), 2.8), sharex=True
            )
            for ax, col in zip(np.atleast_1d(axes), err_cols, strict=True):
                _lines(ax, series, col)
                ax.set_title(col.replace("_mm", " (mm)").replace("_deg", " (deg)"), fontsize=9)
                ax.set_xlabel("t (s)")
                ax.grid(alpha=0.3)
            np.atleast_1d(axes)[0].legend(fontsize=6)
            fig.suptitle(f"Tracking errors, {controller}, thesis scenario", fontsize=10)
            fig.subplots_adjust(left=0.05, right=0.99, top=0.8, bottom=0.17, wspace=0.3)
            figs[f"errors_{controller}.png"] = _png(fig)

        fig, axes = plt.subplots(2, 3, figsize=(10, 5), sharex=True)
        for j, ax in enumerate(axes.ravel()):
            _lines(ax, series, f"tau_{j + 1}")
            lim = float(TORQUE_LIMITS[j])
            ax.axhline(lim, color="r", ls=":", lw=0.8)
            ax.axhline(-lim, color="r", ls=":", lw=0.8)
            ax.set_title(f"tau_{j + 1} (N m), limit {lim:g}", fontsize=9)
            ax.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=6)
        for ax in axes[1]:
            ax.set_xlabel("t (s)")
        fig.suptitle(f"Joint torques, {controller}, thesis scenario", fontsize=10)
        fig.subplots_adjust(left=0.06, right=0.99, top=0.88, bottom=0.09, wspace=0.22, hspace=0.3)
        figs[f"torques_{controller}.png"] = _png(fig)
    return figs


def _self_motion_figure(
    df: pd.DataFrame,
    traces: dict[str, pd.DataFrame],
    scenario: str = THESIS_SCENARIO,
    name: str = "distances_self_motion.png",
) -> dict[str, bytes]:
    if df.empty:
        return {}
    kinds = df.drop_duplicates("agent").set_index("agent")["kind"].astype(str)
    names = [a for a in traces if kinds.get(a, "baseline") != "baseline"]
    if not names:
        return {}
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2), sharex=True)
    series = [(a, traces[a]) for a in names]
    for ax, col in zip(axes, ("D2", "D3"), strict=True):
        _lines(ax, series, col)
        ax.axhline(float(INFLUENCE_DISTANCE[2]), color="k", ls=":", lw=0.8)
        ax.set_title(f"{col}(t), self-motion agents, {scenario}", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.88, bottom=0.16, wspace=0.25)
    return {name: _png(fig)}


def _pareto_figure(agg: pd.DataFrame) -> dict[str, bytes]:
    pts = agg.dropna(subset=["track_err_mm_iqm", "clearance_m_iqm", "torque_ratio_iqm"])
    if pts.empty:
        return {}
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 5))
    sc = ax.scatter(
        pts["track_err_mm_iqm"],
        pts["clearance_m_iqm"],
        c=pts["torque_ratio_iqm"],
        cmap="viridis",
        s=np.where(pts["pareto"], 70, 25),
        edgecolors=np.where(pts["pareto"], "red", "none"),
        linewidths=1.2,
    )
    front = pts[pts["pareto"]].sort_values("track_err_mm_iqm")
    for _, r in front.iterrows():
        ax.annotate(
            str(r["agent"]),
            (r["track_err_mm_iqm"], r["clearance_m_iqm"]),
            fontsize=7,
            xytext=(4, 3),
            textcoords="offset points",
        )
    fig.colorbar(sc, ax=ax, label="max torque / limit (IQM)")
    ax.set_xlabel("max position error (mm, IQM) - lower is better")
    ax.set_ylabel("min clearance (m, IQM) - higher is better")
    ax.set_title("Pareto view: tracking vs clearance vs torque (red: non-dominated)")
    ax.margins(x=0.2, y=0.08)
    ax.grid(alpha=0.3)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.92, bottom=0.1)
    return {"pareto.png": _png(fig)}


def _score_figure(agg: pd.DataFrame) -> dict[str, bytes]:
    pts = agg.dropna(subset=["score_iqm"])
    if pts.empty:
        return {}
    plt = _plt()
    pts = pts.iloc[::-1]
    fig, ax = plt.subplots(figsize=(7.5, max(2.5, 0.22 * len(pts) + 1)))
    y = np.arange(len(pts))
    # plain arrays: matplotlib's finiteness probe calls float() on a one-row Series
    # (a pandas FutureWarning a one-agent run printed)
    lo = (pts["score_iqm"] - pts["score_lo"]).clip(lower=0).to_numpy(dtype=float)
    hi = (pts["score_hi"] - pts["score_iqm"]).clip(lower=0).to_numpy(dtype=float)
    ax.errorbar(pts["score_iqm"].to_numpy(dtype=float), y, xerr=[lo, hi], fmt="o", ms=3, capsize=2)
    ax.set_yticks(y)
    ax.set_yticklabels(pts["agent"], fontsize=7)
    ax.set_xlabel("score (IQM, 95% stratified-bootstrap CI)")
    ax.grid(alpha=0.3, axis="x")
    fig.subplots_adjust(left=0.33, right=0.97, top=0.98, bottom=0.6 / max(2.5, 0.22 * len(pts) + 1))
    return {"scores.png": _png(fig)}


# ----------------------------------------------------------------------------- build
def _repo_relative(path: Any) -> str:
    """``path`` relative to the repository when it lies inside it (portable reports)."""
    repo = Path(__file__).resolve().parent.parent
    try:
        return str(Path(str(path)).resolve().relative_to(repo))
    except ValueError:
        return str(path)


def _header_lines(prov: dict[str, Any], n_rows: int) -> list[str]:
    git = prov.get("git") or {}
    commit = git.get("commit") or "unknown"
    dirty = " (with uncommitted changes)" if git.get("dirty") else ""
    pkg = prov.get("package") or {}
    quick = " **quick smoke run (short episodes)**" if prov.get("quick") else ""
    when = prov.get("finished_utc") or prov.get("started_utc") or "?"
    command = prov.get("command")
    ran = f" Command: `{' '.join(str(c) for c in command)}`." if command else ""
    return [
        f"puma-gym {pkg.get('version', '?')}, commit `{commit[:12]}`{dirty};"
        f" env `{prov.get('env_id', '?')}`, plant `{prov.get('plant', '?')}`;{quick}",
        f"scenario set sha256 `{prov.get('scenario_sha256', '?')}`{_tier_set_note(prov)};"
        f" {n_rows} cells; seeds {prov.get('seeds', '?')}; generated {when}.{ran}",
    ]


def _tier_set_note(prov: dict[str, Any]) -> str:
    """For a plan that runs the tier set: which file and hash its tier parts read (the
    scenario set above is the thesis tables' file)."""
    plan = prov.get("plan")
    tier = plan.get("tier_set") if isinstance(plan, dict) else None
    if not isinstance(tier, dict):
        return ""
    name = Path(str(tier.get("path", "?"))).name
    return f" (the thesis tables), tier set `{name}` sha256 `{tier.get('sha256', '?')}` (the tiers)"


def build_report(
    df: pd.DataFrame,
    agg: pd.DataFrame,
    provenance: dict[str, Any],
    out_dir: Path,
    with_figures: bool = True,
    agg_self_motion: pd.DataFrame | None = None,
    tiers: dict[str, dict[str, pd.DataFrame]] | None = None,
) -> Report:
    """Assemble the report (sections + figures) from the results; ``agg_self_motion``: the
    aggregate of :func:`self_motion_rows` (the self-motion section, when it has rows)."""
    out_dir = Path(out_dir)
    figures: dict[str, bytes] = {}
    traces = _trace_sets(df, out_dir) if with_figures else {}
    sm_rows = self_motion_rows(df)
    sm_figures: list[str] = []
    if with_figures:
        figures.update(_score_figure(agg))
        figures.update(_pareto_figure(agg))
        figures.update(_controller_figures(traces))
        figures.update(_self_motion_figure(df, traces))
        for scen in dict.fromkeys(sm_rows["scenario"].astype(str)):
            if scen == THESIS_SCENARIO:
                continue
            name = f"distances_self_motion_{scen}.png"
            figures.update(
                _self_motion_figure(sm_rows, _trace_sets(sm_rows, out_dir, scen), scen, name)
            )
            if name in figures:
                sm_figures.append(name)
    sections: list[Section] = []
    if tiers:
        sections.extend(tier_sections(tiers, provenance))
        # the mixed ranking below is over the version-1 cells only (the thesis tables')
        if "tier" in df:
            v1 = df["tier"].isna() | (df["tier"].astype(str) == "")
            sm_rows = sm_rows[v1.reindex(sm_rows.index, fill_value=True)]
    sections.append(
        Section(
            "Ranking" if not tiers else "Thesis-scenario cells (MuJoCo): score ranking",
            text="One row per agent, best first (score defined below), over every cell of "
            "the agent; `task` the task variant(s) of its scenarios (agents of different "
            "tasks face different tracking problems: compare the self-motion agents in "
            "their own section below). `failed`: cells that raised, collided, diverged or "
            "lost tracking.",
            table=ranking_table(agg) if not agg.empty else None,
            figures=[f for f in ("scores.png",) if f in figures],
        )
    )
    if not sm_rows.empty and not tiers:
        sections.append(_self_motion_section(agg_self_motion, df, provenance, sm_figures))
    sections.extend(clips_sections(out_dir))  # from results/clips/clips.json, if rendered
    sections.append(Section("How the score and ranking are computed", text=SCORING_MARKDOWN))
    front = agg[agg["pareto"]]["agent"].tolist() if not agg.empty else []
    sections.append(
        Section(
            "Pareto view: tracking error vs clearance vs torque",
            text="Non-dominated agents: " + (", ".join(f"`{a}`" for a in front) or "none") + ".",
            figures=[f for f in ("pareto.png",) if f in figures],
        )
    )
    theses = thesis_tables()
    sections.append(
        Section(
            "The thesis's tables, side by side",
            text="Our values on the `thesis` scenario (first seed) beside the thesis's printed "
            "values (`puma_gym/data/thesis_tables.csv`). `-`: not evaluated in this run.",
        )
    )
    sections.extend(thesis_layout_tables(df, theses))
    fig_names = [f for c in CONTROLLERS for f in (f"distances_{c}.png",) if f in figures]
    fig_names += [f for f in ("distances_self_motion.png",) if f in figures]
    sections.append(
        Section(
            "Distances D2(t), D3(t) (thesis Fig. 4.7 and following)",
            text="Thesis scenario; one panel pair per controller, one line per avoidance method; "
            "dotted: the influence distance D0.",
            figures=fig_names,
        )
    )
    sections.append(
        Section(
            "Tracking errors and torques",
            text="Thesis scenario, per controller; torque limits dotted in red.",
            figures=[
                f
                for c in CONTROLLERS
                for f in (f"errors_{c}.png", f"torques_{c}.png")
                if f in figures
            ],
        )
    )
    sections.append(
        Section(
            "Scenarios",
            text=f"Scenario file `{_repo_relative(provenance.get('scenario_file', '?'))}`, sha256 "
            f"`{provenance.get('scenario_sha256', '?')}`.",
            table=scenario_table(provenance),
        )
    )
    fails = failures_table(df)
    sections.append(
        Section(
            "Failed cells",
            text="None." if fails.empty else f"{len(fails)} cell(s) raised an error:",
            table=None if fails.empty else fails,
        )
    )
    machine = provenance.get("machine") or {}
    libs = ", ".join(f"{k} {v}" for k, v in (provenance.get("libraries") or {}).items() if v)
    sections.append(
        Section(
            "Provenance",
            text=f"Machine: {machine.get('platform', '?')}, {machine.get('cpu_count', '?')} CPUs, "
            f"Python {machine.get('python', '?')}. Libraries: {libs}. Run wall time "
            f"{_num(provenance.get('wall_s')):.1f} s with {provenance.get('executor', '?')} x "
            f"{provenance.get('jobs', '?')}.{_parts_text(provenance)} Full details: "
            f"`leaderboard.json`. {REGENERATE}",
        )
    )
    header = " ".join(_header_lines(provenance, len(df)))
    return Report(sections=sections, figures=figures, header=header)


def _parts_text(provenance: dict[str, Any]) -> str:
    """" Time of the parts: plan 9.9 s, ..." from the provenance's ``timings_s`` ("" if
    absent): how long each part of ``python -m leaderboard`` took before the page."""
    parts = provenance.get("timings_s") or {}
    if not isinstance(parts, dict) or not parts:
        return ""
    names = {"plan_s": "plan and checks", "cells_s": "cells", "aggregate_s": "rankings and "
             "bootstraps", "clips_s": "clips"}
    text = ", ".join(
        f"{names[k]} {_num(v):.1f} s" for k, v in parts.items() if k in names
    )
    return f" Time of the parts: {text} (then the figures and this page)." if text else ""


# ----------------------------------------------------------------------------- render
def _md_escape(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def md_table(df: pd.DataFrame) -> str:
    cols = [str(c) for c in df.columns]
    lines = ["| " + " | ".join(_md_escape(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        lines.append("| " + " | ".join(_md_escape(r[c]) for c in df.columns) + " |")
    return "\n".join(lines)


def render_markdown(report: Report, figure_prefix: str | None = "figures/") -> str:
    """The Markdown text; ``figure_prefix=None`` leaves the figures out (published copy)."""
    out = [
        "# puma-gym leaderboard",
        "",
        f"*{REGENERATE}*",
        "",
        report.header,
        "",
    ]
    if figure_prefix is None:
        out += ["Figures: see `results/index.html` after a run (not committed).", ""]
    for s in report.sections:
        out.append("#" * s.level + " " + s.title)
        out.append("")
        if s.text:
            out += [s.text, ""]
        if s.table is not None and not s.table.empty:
            out += [md_table(s.table), ""]
        if figure_prefix is not None:
            for f in s.figures:
                out += [f"![{f}]({figure_prefix}{f})", ""]
    return "\n".join(out).rstrip() + "\n"


def write_report(report: Report, out_dir: Path, publish_to: Path | None = None) -> list[Path]:
    """Write LEADERBOARD.md, index.html, figures/*.png (and the published copy)."""
    out_dir = Path(out_dir)
    written = []
    fig_dir = out_dir / "figures"
    if fig_dir.is_dir():
        for old in fig_dir.glob("*.png"):
            if old.name not in report.figures:
                old.unlink()
    for name, data in report.figures.items():
        atomic_write_bytes(fig_dir / name, data)
        written.append(fig_dir / name)
    md = out_dir / "LEADERBOARD.md"
    atomic_write_text(md, render_markdown(report))
    page = out_dir / "index.html"
    atomic_write_text(page, render_html(report, regenerate=REGENERATE))
    written += [md, page]
    if publish_to is not None:
        atomic_write_text(publish_to, render_markdown(report, figure_prefix=None))
        written.append(publish_to)
    return written


# ----------------------------------------------------------------------------- console
def format_summary(agg: pd.DataFrame, top: int | None = 15) -> str:
    """Plain-text summary table of the ranking (what the CLI prints at the end)."""
    if agg.empty:
        return "no results"
    t = ranking_table(agg if top is None else agg.head(top))
    cols: Sequence[str] = [
        "rank",
        "agent",
        "score IQM [95% CI]",
        "max pos. error IQM (mm)",
        "min clearance IQM (m)",
        "max torque/limit IQM",
        "failed",
        "Pareto",
    ]
    t = t[list(cols)]
    try:
        from rich.console import Console
        from rich.table import Table

        table = Table(
            title="puma-gym leaderboard"
            + ("" if top is None or len(agg) <= top else f" (top {top} of {len(agg)})")
        )
        for c in cols:
            table.add_column(c, justify="left" if c == "agent" else "right")
        for _, r in t.iterrows():
            table.add_row(*[str(r[c]) for c in cols])
        buf = io.StringIO()
        Console(file=buf, width=160, force_terminal=False).print(table)
        return buf.getvalue()
    except ImportError:
        return t.to_string(index=False)
