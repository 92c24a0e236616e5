"""Reproduce the thesis's tables: 7 controllers x 4 avoidance settings on the thesis scenario.

``python -m leaderboard.thesis [--plant mujoco|analytic|both] [--out results/thesis]``

For each plant it runs the 28 cells (thesis task and trajectory, thesis obstacle, the payload
of each controller family's test: 310/315/250 N, no mismatch) through the leaderboard's
runner (atomic CSV after every cell, ``--resume``), then writes

* ``thesis_tables.csv``: one row per thesis table cell: table, controller, avoidance,
  quantity, unit, thesis value, ours, ratio (ours / thesis), plant;
* ``THESIS_TABLES.md``: the tables in the thesis's layout, thesis value beside ours with the
  ratio, plus the maximum torques beside the limits and the chattering figure;
* ``figures/thesis_distances_<controller>_<plant>.png``: D2(t), D3(t) for each avoidance
  method, one figure per controller (like the thesis's Fig. 4.7, 4.12, ...).

No gain is tuned per cell: every controller runs with its documented defaults.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from importlib import resources
from pathlib import Path
from typing import Any, cast

import pandas as pd

from leaderboard.cells import AVOIDANCE_METHODS, CONTROLLERS, OWN_HORIZON, Cell
from leaderboard.registry import resolve_agents
from leaderboard.runner import RunConfig, atomic_write_text, run_cells
from leaderboard.scenarios import load_scenarios, select_scenarios
from puma_gym.readings import READING_NAMES, Reading
from puma_gym.robot.params import TORQUE_LIMITS

__all__ = ["main", "thesis_cells", "compare_with_thesis"]

_COLUMN = {
    "e_x": "max_e_x_mm",
    "e_y": "max_e_y_mm",
    "e_z": "max_e_z_mm",
    "e_alpha": "max_e_alpha_deg",
    "e_beta": "max_e_beta_deg",
    **{f"tau_{j}": f"max_tau_{j}" for j in range(1, 7)},
}


def thesis_values() -> pd.DataFrame:
    """The thesis's printed table values (``puma_gym/data/thesis_tables.csv``)."""
    with resources.files("puma_gym.data").joinpath("thesis_tables.csv").open() as fh:
        return pd.read_csv(fh)


def thesis_cells(plant: str, quick: bool = False) -> list[Cell]:
    """The 28 cells of the thesis scenario on ``plant`` (``quick``: 0.5 s episodes)."""
    scenario = select_scenarios(load_scenarios(), "thesis")[0]
    scenario = replace(scenario, plant=plant)
    agents = resolve_agents([f"{c}/{a}" for c in CONTROLLERS for a in AVOIDANCE_METHODS])
    return [Cell(agent=a, scenario=scenario, seed=0, quick=quick) for a in agents]


def compare_with_thesis(rows: list[dict[str, Any]], plant: str) -> pd.DataFrame:
    """One row per thesis table cell with our value and the ratio ours / thesis."""
    ours = {r["agent"]: r for r in rows if r.get("status") == "ok"}
    out = []
    for rec in thesis_values().itertuples(index=False):
        agent = f"{rec.controller}/{rec.avoidance}"
        row = ours.get(agent)
        value = float(row[_COLUMN[rec.quantity]]) if row is not None else float("nan")
        out.append(
            {
                "plant": plant,
                "table": rec.table,
                "controller": rec.controller,
                "avoidance": rec.avoidance,
                "quantity": rec.quantity,
                "unit": rec.unit,
                "thesis": float(rec.value),
                "ours": value,
                "ratio": value / float(rec.value) if float(rec.value) != 0 else float("nan"),
            }
        )
    return pd.DataFrame(out)


def run_reading_cell(
    cell: Cell, reading: Reading, policy_delay: float | None = None
) -> tuple[dict[str, Any], pd.DataFrame | None]:
    """Run one thesis cell under ``reading`` through the public API, ``gym.make(...,
    reading=reading)`` + ``baselines.make(..., reading=reading)`` and ``env.step`` (the
    leaderboard's episode loop and metrics), returning (row, traces). The stacks run on
    their default backend: compiled for the consistent reading, numpy for a reading without
    a kernel (:func:`puma_gym.control.make_stack`). ``policy_delay`` (s, optional): give
    the policy the env's trajectory that much late (a
    :class:`~puma_gym.task.trajectory.DelayedTrajectory`; ``tools/thesis_readings.py --lag``).
    """
    import gymnasium as gym

    import baselines
    from leaderboard.evaluate import QUICK_DURATION_S
    from puma_gym.envs.puma560_avoid import puma_env
    from puma_gym.rollout import run_episode
    from puma_gym.task.trajectory import DelayedTrajectory

    env = gym.make(cell.env_id, max_episode_steps=OWN_HORIZON, **cell.make_kwargs(), reading=reading)
    try:
        base = puma_env(env)
        policy = baselines.make(
            cell.agent.controller,
            cell.agent.avoidance,
            task=base.task,
            tool_length=base.tool_length,
            trajectory=(
                base.trajectory
                if policy_delay is None
                else DelayedTrajectory(base.trajectory, policy_delay)
            ),
            control_dt=base.control_dt * base.action_repeat,
            reading=reading,
        )
        t0 = time.perf_counter()
        episode = run_episode(
            env, policy, cell.seed, max_time=QUICK_DURATION_S if cell.quick else None
        )
        rec = episode.recorder
        row: dict[str, Any] = dict(rec.summary())
        traces = rec.traces()
        row.update(
            agent=cell.agent.name,
            status="ok",
            episode_wall_s=time.perf_counter() - t0,
            env_steps=episode.env_steps,
            final_t_s=float(traces["t"].iloc[-1]),
        )
        return row, traces
    except Exception as exc:  # noqa: BLE001  (reported in the table, as the runner does)
        return {"agent": cell.agent.name, "status": "failed", "error": repr(exc)}, None
    finally:
        env.close()


_D0 = 0.4
"""m: the influence distance D0 of the thesis (both links)."""


def _pos_err(row: dict[str, Any]) -> float:
    return max(float(row[f"max_e_{a}_mm"]) for a in "xyz")


def _min_d(row: dict[str, Any]) -> float:
    return min(float(row["min_D2_m"]), float(row["min_D3_m"]))


def qualitative_claims(
    rows: dict[str, dict[str, Any]], traces: dict[str, pd.DataFrame]
) -> list[dict[str, str]]:
    """The thesis's qualitative claims checked on one reading's 28 runs of one plant.

    ``rows``/``traces``: per agent name (``controller/avoidance``), the summary row and the
    per-step traces. Each claim gets a stated criterion, ``holds`` (``yes``, ``no``, ``partly``
    or ``vacuous``) and the numbers behind it.
    """
    ok = {a: r for a, r in rows.items() if r.get("status") == "ok"}

    def get(c: str, a: str) -> dict[str, Any] | None:
        return ok.get(f"{c}/{a}")

    out: list[dict[str, str]] = []
    # 1. methods 1-2 move the links away with tracking unchanged
    n, k, detail = 0, 0, []
    for c in CONTROLLERS:
        base = get(c, "none")
        for m in ("repulsive_forces", "repulsive_torques"):
            r = get(c, m)
            if base is None or r is None:
                continue
            n += 1
            dd = (_min_d(r) - _min_d(base)) * 1e3
            ratio = _pos_err(r) / max(_pos_err(base), 1e-12)
            hit = dd > 1.0 and ratio <= 1.5 and r.get("final_t_s", 8.0) >= 8.0 - 1e-6
            k += hit
            detail.append(f"{c} {m.split('_')[1]}: +{dd:.1f} mm, x{ratio:.3g}")
    out.append({
        "claim": "methods 1-2 move the links away with tracking unchanged",
        "criterion": "min(D2, D3) +1 mm or more and max position error at most 1.5x the no-avoidance run's, full 8 s",
        "holds": _verdict(k, n),
        "numbers": f"{k}/{n} runs; " + "; ".join(detail),
    })
    # 2. repulsive torques give the largest clearance
    n, k, detail = 0, 0, []
    for c in CONTROLLERS:
        rs = {m: get(c, m) for m in AVOIDANCE_METHODS}
        if any(v is None for v in rs.values()):
            continue
        n += 1
        best = max(rs, key=lambda m: float(rs[m]["min_clearance_m"]))  # type: ignore[index]
        k += best == "repulsive_torques"
        detail.append(f"{c}: {float(rs['repulsive_torques']['min_clearance_m']):.4f} m (best: {best.split('_')[-1]})")  # type: ignore[index]
    out.append({
        "claim": "repulsive torques give the largest clearance",
        "criterion": "min capsule clearance with method 2 >= every other setting's, per controller",
        "holds": _verdict(k, n),
        "numbers": f"{k}/{n} controllers; " + "; ".join(detail),
    })
    # 3. repulsive velocity acts only when needed
    n, k, vac, detail = 0, 0, 0, []
    for c in CONTROLLERS:
        a, b = traces.get(f"{c}/repulsive_velocity"), traces.get(f"{c}/none")
        if a is None or b is None or len(a) != len(b):
            continue
        n += 1
        dtau = (a[[f"tau_{j}" for j in range(1, 7)]].to_numpy() - b[[f"tau_{j}" for j in range(1, 7)]].to_numpy())
        dtau = abs(dtau).max(axis=1)
        inside = b[["D2", "D3"]].min(axis=1).to_numpy() < _D0
        d_in = float(dtau[inside].max()) if inside.any() else 0.0
        d_out = float(dtau[~inside].max()) if (~inside).any() else 0.0
        if d_in < 1e-3:
            vac += 1
        elif d_out <= 0.01 * d_in:
            k += 1
        detail.append(f"{c}: {d_in:.3g} N m inside, {d_out:.3g} outside")
    verdict = "vacuous (no effect)" if n and vac == n else _verdict(k, n - vac)
    out.append({
        "claim": "repulsive velocity acts only when needed",
        "criterion": "max abs(tau(velocity) - tau(none)) while D < D0 >= 1e-3 N m, and outside at most 1% of it",
        "holds": verdict,
        "numbers": f"{k}/{n} act only inside, {vac}/{n} no effect; " + "; ".join(detail),
    })
    # 4. MDI2 better than MDI1, MDD2 better than MDD1 / 5. avoidance improves MDD1
    for two, one in (("smc_mdi2", "smc_mdi1"), ("smc_mdd2", "smc_mdd1")):
        n, k, detail = 0, 0, []
        for m in AVOIDANCE_METHODS:
            r2, r1 = get(two, m), get(one, m)
            if r2 is None or r1 is None:
                continue
            n += 1
            e2, e1 = _pos_err(r2), _pos_err(r1)
            k += e2 < 0.999 * e1  # better by more than 0.1% (equal to 3 digits is no effect)
            detail.append(f"{m}: {e2:.4g} vs {e1:.4g} mm")
        out.append({
            "claim": f"{two.upper()[4:]} better than {one.upper()[4:]}",
            "criterion": "max position error of the adaptive law < 0.999x the non-adaptive one's, per avoidance setting",
            "holds": _verdict(k, n),
            "numbers": f"{k}/{n}; " + "; ".join(detail),
        })
    base = get("smc_mdd1", "none")
    n, k, detail = 0, 0, []
    for m in AVOIDANCE_METHODS[1:]:
        r = get("smc_mdd1", m)
        if base is None or r is None:
            continue
        n += 1
        k += _pos_err(r) < _pos_err(base)
        detail.append(f"{m}: {_pos_err(r):.4g} mm")
    out.append({
        "claim": "avoidance improves MDD1",
        "criterion": "max position error with the method < without (MDD1)",
        "holds": _verdict(k, n),
        "numbers": f"{k}/{n}; none {(_pos_err(base) if base else float('nan')):.4g} mm; " + "; ".join(detail),
    })
    # 6. CASIF2's small permanent alpha/beta error at the end of the cycle
    n, k, detail = 0, 0, []
    for m in AVOIDANCE_METHODS:
        tr = traces.get(f"casif2/{m}")
        if tr is None:
            continue
        n += 1
        tail = tr[tr["t"] >= tr["t"].iloc[-1] - 0.5]
        ang = max(float(tail["e_alpha_deg"].abs().mean()), float(tail["e_beta_deg"].abs().mean()))
        ang_max = max(float(tr["e_alpha_deg"].abs().max()), float(tr["e_beta_deg"].abs().max()))
        pos = max(float(tail[f"e_{a}_mm"].abs().mean()) for a in "xyz")
        pos_max = max(float(tr[f"e_{a}_mm"].abs().max()) for a in "xyz")
        hit = ang >= 0.1 * ang_max and pos < 0.1 * pos_max
        k += hit
        detail.append(f"{m}: last 0.5 s {ang:.3g} deg ({ang / max(ang_max, 1e-12):.2f} of max), position {pos:.3g} mm ({pos / max(pos_max, 1e-12):.2f})")
    out.append({
        "claim": "CASIF2: small permanent alpha/beta error at the end of the cycle (position errors gone)",
        "criterion": "mean abs(e_angle) over the last 0.5 s >= 0.1 of its maximum while the position's < 0.1 of its maximum",
        "holds": _verdict(k, n),
        "numbers": f"{k}/{n}; " + "; ".join(detail),
    })
    return out


def _verdict(k: int, n: int) -> str:
    if n == 0:
        return "not run"
    return "yes" if k == n else ("no" if k == 0 else f"partly ({k}/{n})")


def count_within(cmp: pd.DataFrame) -> dict[str, int]:
    """Cells within x2 and x1.25 of the thesis (ratio ours / thesis)."""
    import numpy as np

    r = cmp["ratio"].to_numpy(dtype=float)
    ok = np.isfinite(r) & (r > 0)
    lr = np.abs(np.log(np.where(ok, r, 1.0)))
    return {
        "cells": len(r),
        "x2": int(np.sum(ok & (lr <= np.log(2.0) + 1e-12))),
        "x1.25": int(np.sum(ok & (lr <= np.log(1.25) + 1e-12))),
    }


def _markdown(cmp: pd.DataFrame, rows: dict[str, list[dict[str, Any]]], wall: dict[str, float]) -> str:
    lines = [
        "# The thesis's tables, reproduced",
        "",
        "Generated by `python -m leaderboard.thesis`. Thesis scenario: thesis task and",
        "trajectory (reconstructed, see docs/REPRODUCTION.md), thesis obstacle, payload of each",
        "controller family's test (310/315/250 N), no model mismatch, every controller with its",
        "documented default parameters (no per-cell tuning). Cells: `ours / thesis (ratio)`.",
        "",
    ]
    for plant, seconds in wall.items():
        lines.append(f"* {plant} plant: 28 runs in {seconds:.1f} s wall time.")
    lines.append("")
    limits = ", ".join(f"{v:g}" for v in TORQUE_LIMITS)
    for plant, sub in cmp.groupby("plant", sort=False):
        lines += [f"## Plant: {plant}", ""]
        for table, t in sub.groupby("table", sort=False):
            controller = t["controller"].iloc[0]
            quantities = list(dict.fromkeys(t["quantity"]))
            unit = ", ".join(dict.fromkeys(t["unit"]))
            kind = "maximum |torque|" if quantities[0].startswith("tau") else "maximum |error|"
            lines += [f"### Table {table}: {controller}, {kind} ({unit})", ""]
            lines.append("| avoidance | " + " | ".join(quantities) + " |")
            lines.append("|---" * (len(quantities) + 1) + "|")
            for avoidance, ta in t.groupby("avoidance", sort=False):
                cells = []
                for q in quantities:
                    r = ta[ta["quantity"] == q].iloc[0]
                    cells.append(f"{r.ours:.4g} / {r.thesis:.4g} ({r.ratio:.2f})")
                lines.append(f"| {avoidance} | " + " | ".join(cells) + " |")
            if quantities[0].startswith("tau"):
                lines.append(f"| limits | {limits.replace(', ', ' | ')} |")
            lines.append("")
        lines += ["### Clearance and chattering (all 28 runs)", ""]
        lines.append(
            "| agent | min D2 (m) | min D3 (m) | min clearance (m) | chattering (N m/step) | saturated steps |"
        )
        lines.append("|---|---|---|---|---|---|")
        for r in rows[plant]:
            if r.get("status") != "ok":
                lines.append(f"| {r['agent']} | failed: {r.get('error', '')[:80]} |||||")
                continue
            lines.append(
                f"| {r['agent']} | {float(r['min_D2_m']):.4f} | {float(r['min_D3_m']):.4f} | "
                f"{float(r['min_clearance_m']):.4f} | {float(r.get('chattering_Nm_per_step', 'nan')):.4g} | "
                f"{float(r.get('saturation_count', 'nan')):.0f} |"
            )
        lines.append("")
    return "\n".join(lines) + "\n"


def _distance_figures(out: Path, plant: str, rows: list[dict[str, Any]]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    by_agent = {r["agent"]: r for r in rows if r.get("status") == "ok" and r.get("traces")}
    for controller in CONTROLLERS:
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.4), sharey=True)
        any_line = False
        for avoidance in AVOIDANCE_METHODS:
            r = by_agent.get(f"{controller}/{avoidance}")
            if r is None:
                continue
            tr = pd.read_csv(out / plant / r["traces"])
            for ax, col in zip(axes, ("D2", "D3"), strict=True):
                ax.plot(tr["t"], tr[col], label=avoidance, lw=1.2)
            any_line = True
        if not any_line:
            plt.close(fig)
            continue
        for ax, col in zip(axes, ("D2", "D3"), strict=True):
            ax.axhline(0.4, color="k", ls=":", lw=0.8, label="D0 = 0.4 m")
            ax.set_xlabel("t (s)")
            ax.set_title(f"{col}(t)")
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("distance to the obstacle centre (m)")
        axes[1].legend(fontsize=7)
        fig.suptitle(f"{controller}, thesis scenario, {plant} plant", fontsize=10)
        fig.tight_layout()
        path = out / "figures" / f"thesis_distances_{controller}_{plant}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


_HISTORY_CONTROLLERS = ("computed_torque", "smc_mdi1", "casif2")
"""Controllers whose time histories are drawn (thesis Fig. 2.6, 4.3-4.6, 5.8-5.11)."""


def history_figures(
    out: Path, plant: str, tag: str, traces: dict[str, pd.DataFrame]
) -> list[Path]:
    """Time histories in the thesis's layout, one PNG per controller: a row per avoidance
    setting with position errors (mm), angle errors (deg), joint torques (N m) and D2, D3
    (m) against time (thesis Fig. 2.6, 4.3-4.7, 5.8-5.12), plus the tool path (Fig. 2.4)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written: list[Path] = []
    folder = out
    folder.mkdir(parents=True, exist_ok=True)
    for c in _HISTORY_CONTROLLERS:
        found = [(a, traces.get(f"{c}/{a}")) for a in AVOIDANCE_METHODS]
        runs = [(a, tr) for a, tr in found if tr is not None]
        if not runs:
            continue
        fig, axes = plt.subplots(len(runs), 4, figsize=(12, 2.1 * len(runs)), squeeze=False)
        for i, (a, tr) in enumerate(runs):
            tr = tr.iloc[::10]  # 10 ms: enough for the figure, keeps the PNG small
            t = tr["t"]
            ax = axes[i]
            for col in ("e_x_mm", "e_y_mm", "e_z_mm"):
                ax[0].plot(t, tr[col], lw=0.8, label=col[2])
            for col in ("e_alpha_deg", "e_beta_deg"):
                ax[1].plot(t, tr[col], lw=0.8, label=col.split("_")[1])
            for j in range(1, 7):
                ax[2].plot(t, tr[f"tau_{j}"], lw=0.8, label=str(j))
            ax[3].plot(t, tr["D2"], lw=0.9, label="D2")
            ax[3].plot(t, tr["D3"], lw=0.9, ls="--", label="D3")
            ax[3].axhline(_D0, color="k", ls=":", lw=0.6)
            ax[0].set_ylabel(a.replace("repulsive_", "rep. "), fontsize=8)
            for x in ax:
                x.tick_params(labelsize=7)
                x.grid(alpha=0.3)
        for x, title in zip(axes[0], ("position error (mm)", "angle error (deg)", "torque (N m)", "D2, D3 (m)"), strict=True):
            x.set_title(title, fontsize=9)
        for x in axes[0]:
            x.legend(fontsize=6, ncol=3, loc="best")
        for x in axes[-1]:
            x.set_xlabel("t (s)", fontsize=8)
        fig.suptitle(f"{c}, thesis scenario, {plant} plant, reading {tag}", fontsize=10)
        fig.tight_layout()
        path = folder / f"history_{c}_{plant}_{tag}.png"
        fig.savefig(path, dpi=60)
        plt.close(fig)
        written.append(path)
    return written


def _run_one(args: tuple[Cell, Reading]) -> tuple[dict[str, Any], pd.DataFrame | None]:
    return run_reading_cell(*args)


def _reading_runs(
    cells: list[Cell], reading: Reading, folder: Path, jobs: int, resume: bool
) -> tuple[dict[str, dict[str, Any]], dict[str, pd.DataFrame]]:
    """Run (or, with ``resume``, reload) the cells under ``reading``; rows and traces."""
    folder.mkdir(parents=True, exist_ok=True)
    rows_path = folder / "rows.csv"
    rows: dict[str, dict[str, Any]] = {}
    traces: dict[str, pd.DataFrame] = {}
    if resume and rows_path.is_file():
        for r in pd.read_csv(rows_path).to_dict("records"):
            tpath = folder / "traces" / (str(r["agent"]).replace("/", "__") + ".csv")
            if r.get("status") == "ok":  # a row without traces (kept) lacks only its figure
                rows[str(r["agent"])] = r
                if tpath.is_file():
                    traces[str(r["agent"])] = pd.read_csv(tpath)
    todo = [c for c in cells if c.agent.name not in rows]
    if todo:
        from multiprocessing import get_context

        with get_context("spawn").Pool(max(1, min(jobs, len(todo)))) as pool:
            for row, tr in pool.imap_unordered(_run_one, [(c, reading) for c in todo]):
                name = str(row["agent"])
                print(f"  {reading.name} {name}: {row.get('status')} t_end={row.get('final_t_s')}", flush=True)
                rows[name] = row
                if tr is not None:
                    (folder / "traces").mkdir(exist_ok=True)
                    tr.to_csv(folder / "traces" / (name.replace("/", "__") + ".csv"), index=False)
                    traces[name] = tr
                atomic_write_text(rows_path, pd.DataFrame(list(rows.values())).to_csv(index=False))
    order = [c.agent.name for c in cells]
    return {a: rows[a] for a in order if a in rows}, traces


def _claims_markdown(claims: dict[str, list[dict[str, str]]]) -> list[str]:
    lines = ["| claim | criterion | " + " | ".join(f"holds ({k})" for k in claims) + " |"]
    lines.append("|---|---|" + "---|" * len(claims))
    first = next(iter(claims.values()))
    for i, c in enumerate(first):
        lines.append(f"| {c['claim']} | {c['criterion']} | " + " | ".join(v[i]["holds"] for v in claims.values()) + " |")
    lines.append("")
    for name, cl in claims.items():
        lines += [f"Numbers, reading {name}:", ""]
        lines += [f"* {c['claim']}: {c['numbers']}" for c in cl]
        lines.append("")
    return lines


def reading_section(
    reading: Reading,
    cmp: dict[str, pd.DataFrame],
    cmp_default: dict[str, pd.DataFrame],
    rows: dict[str, dict[str, dict[str, Any]]],
    claims: dict[str, dict[str, list[dict[str, str]]]],
    wall: dict[str, float],
    figures: list[str],
    base_rows: dict[str, dict[str, dict[str, Any]]] | None = None,
) -> str:
    """The markdown section of a reading (``--reading``), for docs/THESIS_TABLES.md."""
    tag = reading.name
    lines = [
        f"<!-- reading:{tag} -->",
        f"# Reading `{tag}`",
        "",
        f"Generated by `python -m leaderboard.thesis --reading {tag}`: the same 28 cells per plant,",
        "the env's `info` through `env.step`, with the reading's switches "
        f"({', '.join(f'`{k}={v!r}`' for k, v in reading.differences().items()) or 'none'}; "
        "`puma_gym/readings.py`, docs/REPRODUCTION.md section 'Readings'). "
        + (
            "Compiled path (the kernel implements this reading, `Reading.has_kernel`). "
            if reading.has_kernel
            else "Numpy path (this reading has no compiled kernel). "
        )
        + "Cells: `ours / thesis (ratio)`.",
        "",
        "| plant | quantity | cells | within x2, consistent | within x2, " + tag
        + " | within x1.25, consistent | within x1.25, " + tag + " |",
        "|---|---|---|---|---|---|---|",
    ]
    groups = {
        "tau_1..tau_5": lambda q: q.startswith("tau") and q != "tau_6",
        "tau_6": lambda q: q == "tau_6",
        "position errors": lambda q: q in ("e_x", "e_y", "e_z"),
        "angle errors": lambda q: q in ("e_alpha", "e_beta"),
        "all": lambda q: True,
    }
    for plant in cmp:
        for g, f in groups.items():
            a = count_within(cmp_default[plant][cmp_default[plant]["quantity"].map(f)])
            b = count_within(cmp[plant][cmp[plant]["quantity"].map(f)])
            lines.append(f"| {plant} | {g} | {a['cells']} | {a['x2']} | {b['x2']} | {a['x1.25']} | {b['x1.25']} |")
    lines.append("")
    for plant in cmp:
        lines += [f"## Qualitative claims, {plant} plant", ""]
        lines += _claims_markdown(claims[plant])
    lines += ["## Runs that end before 8 s", ""]
    listing = [(p, "consistent", r) for p, r in (base_rows or {}).items()] + [(p, tag, r) for p, r in rows.items()]
    for plant, name, rs in listing:
        short = [f"{a} (t = {float(r.get('final_t_s', float('nan'))):.3f} s)" for a, r in rs.items()
                 if r.get("status") == "ok" and float(r.get("final_t_s", 8.0)) < 8.0 - 1e-6]
        failed = [a for a, r in rs.items() if r.get("status") != "ok"]
        lines.append(f"* {plant}, reading {name}: " + (", ".join(short) or "none")
                     + (f"; failed: {', '.join(failed)}" if failed else ""))
    lines.append("")
    if figures:
        lines += ["## Time histories", ""]
        lines += [f"![{Path(f).stem}]({f})" for f in figures]
        lines.append("")
    body = _markdown(pd.concat(list(cmp.values()), ignore_index=True),
                     {p: list(r.values()) for p, r in rows.items()}, wall)
    body = body.split("\n## Plant: ", 1)[1]
    body = "## Plant: " + body
    body = body.replace("\n### ", "\n#### ").replace("\n## Plant: ", "\n### Plant: ")
    body = body.replace("## Plant: ", f"## Tables, reading {tag}, plant: ", 1) if body.startswith("## Plant: ") else body
    lines.append(body.replace("(all 28 runs)", f"(all 28 runs, reading {tag})"))
    lines.append(f"<!-- /reading:{tag} -->")
    return "\n".join(lines) + "\n"


def _splice(doc: Path, tag: str, section: str) -> None:
    """Put ``section`` into ``doc`` between its reading markers (appended the first time)."""
    text = doc.read_text() if doc.is_file() else ""
    start, end = f"<!-- reading:{tag} -->", f"<!-- /reading:{tag} -->\n"
    if start in text and end in text:
        head, rest = text.split(start, 1)
        tail = rest.split(end, 1)[1]
        text = head + section + tail
    else:
        text = text + ("\n" if text and not text.endswith("\n\n") else "") + section
    atomic_write_text(doc, text)


def main_reading(args: argparse.Namespace, argv: list[str] | None) -> int:
    """``--reading NAME``: the consistent runs (resumed from ``--out``) and the reading's."""
    reading = Reading.named(args.reading)
    plants = ("mujoco", "analytic") if args.plant == "both" else (args.plant,)
    cmp, cmp_default, rows_all, claims, wall, base_all = {}, {}, {}, {}, {}, {}
    figures: list[str] = []
    fig_dir = args.figures if args.figures is not None else args.out / args.reading / "figures"
    for plant in plants:
        cells = thesis_cells(plant, quick=args.quick)
        cfg = RunConfig(
            out_dir=args.out / plant, jobs=args.jobs, resume=True, traces="all",
            progress=not args.no_progress,
            provenance={"command": "python -m leaderboard.thesis " + " ".join(argv or sys.argv[1:])},
        )
        base = run_cells(cells, cfg).rows
        # (the same row dicts as base's: final_t_s below is added to both; a float among
        # the rows' strings, hence Any)
        base_rows: dict[str, dict[str, Any]] = {str(r["agent"]): cast(dict[str, Any], r) for r in base}
        base_traces = {a: pd.read_csv(args.out / plant / r["traces"]) for a, r in base_rows.items()
                       if r.get("status") == "ok" and r.get("traces")}
        for a, tr in base_traces.items():
            base_rows[a]["final_t_s"] = float(tr["t"].iloc[-1])
        t0 = time.perf_counter()
        rows, traces = _reading_runs(cells, reading, args.out / args.reading / plant, args.jobs, args.resume)
        wall[plant] = time.perf_counter() - t0
        rows_all[plant] = rows
        base_all[plant] = base_rows
        cmp[plant] = compare_with_thesis(list(rows.values()), plant)
        cmp_default[plant] = compare_with_thesis(base, plant)
        claims[plant] = {
            "consistent": qualitative_claims(base_rows, base_traces),
            args.reading: qualitative_claims(rows, traces),
        }
        if plant == "analytic" or len(plants) == 1:
            for tag, trs in (("consistent", base_traces), (args.reading, traces)):
                figures += [str(p) for p in history_figures(fig_dir, plant, tag, trs)]
    section = reading_section(reading, cmp, cmp_default, rows_all, claims, wall,
                              [_rel(f, args.docs) for f in figures], base_all)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / f"thesis_tables_{args.reading}.csv",
                      pd.concat(list(cmp.values()), ignore_index=True).to_csv(index=False))
    atomic_write_text(args.out / f"THESIS_TABLES_{args.reading}.md", section)
    if args.docs is not None:
        _splice(args.docs, args.reading, section)
        print(f"updated the reading section of {args.docs}")
    print(f"wrote {args.out / f'THESIS_TABLES_{args.reading}.md'}")
    return 0


def _rel(path: str, doc: Path | None) -> str:
    import os

    return os.path.relpath(path, doc.parent) if doc is not None else path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m leaderboard.thesis", description=__doc__.split("\n")[0])
    parser.add_argument("--plant", choices=("mujoco", "analytic", "both"), default="both")
    parser.add_argument("--out", type=Path, default=Path("results/thesis"))
    parser.add_argument("--jobs", "-j", type=int, default=2)
    parser.add_argument("--quick", action="store_true", help="0.5 s episodes (smoke test)")
    parser.add_argument("--resume", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--reading", choices=READING_NAMES, default="consistent",
        help="a reading other than 'consistent' (puma_gym.readings): its tables, the "
        "qualitative claims and time histories, beside the consistent ones",
    )
    parser.add_argument("--docs", type=Path, default=None,
                        help="with --reading: also splice the section into this markdown file")
    parser.add_argument("--figures", type=Path, default=None,
                        help="with --reading: folder of the PNGs (default <out>/<reading>/figures)")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    if args.reading != "consistent":
        return main_reading(args, argv)
    plants = ("mujoco", "analytic") if args.plant == "both" else (args.plant,)
    all_rows: dict[str, list[dict[str, Any]]] = {}
    wall: dict[str, float] = {}
    comparisons = []
    for plant in plants:
        cells = thesis_cells(plant, quick=args.quick)
        cfg = RunConfig(
            out_dir=args.out / plant,
            jobs=args.jobs,
            resume=args.resume,
            traces="all",
            progress=not args.no_progress,
            provenance={"command": "python -m leaderboard.thesis " + " ".join(argv or sys.argv[1:])},
        )
        t0 = time.perf_counter()
        outcome = run_cells(cells, cfg)
        wall[plant] = time.perf_counter() - t0
        print(f"{plant}: {outcome.n_run} runs ({outcome.n_failed} failed) in {wall[plant]:.1f} s wall time")
        all_rows[plant] = outcome.rows
        comparisons.append(compare_with_thesis(outcome.rows, plant))
        _distance_figures(args.out, plant, outcome.rows)
    cmp = pd.concat(comparisons, ignore_index=True)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / "thesis_tables.csv", cmp.to_csv(index=False))
    atomic_write_text(args.out / "THESIS_TABLES.md", _markdown(cmp, all_rows, wall))
    print(f"wrote {args.out / 'thesis_tables.csv'} and {args.out / 'THESIS_TABLES.md'}")
    failed = sum(1 for rows in all_rows.values() for r in rows if r.get("status") != "ok")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
