"""The issue-4 repair study: avoidance methods 1-2 with and without the null-space projection.

``python tools/avoidance_projection_study.py [--plant mujoco|analytic|both] [--quick]``

For every controller x torque-based avoidance method (``repulsive_forces``,
``repulsive_torques``) it runs the thesis scenario exactly as ``python -m leaderboard.thesis``
does (same env kwargs, same ``puma_gym.rollout.run_episode`` loop, same metrics from
``info``) twice: with the thesis's reading (avoidance torque added as it is,
``avoidance_projection="none"``) and with the repair (the torque projected through the
dynamically consistent null-space projector of the task, ``"dynamic"``,
:func:`puma_gym.control.stack.dynamic_null_space_torque`). It writes
``results/avoidance_projection/avoidance_projection.csv`` and prints a Markdown table
(``--markdown FILE`` also writes it). Nothing is tuned: every controller and avoidance
method keeps its documented defaults; only the projection differs between the two rows.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import pandas as pd

import baselines
import puma_gym  # noqa: F401  (registers the env ids)
from leaderboard.evaluate import QUICK_DURATION_S
from leaderboard.runner import atomic_write_text
from leaderboard.thesis import thesis_cells
from puma_gym.robot.params import TORQUE_LIMITS
from puma_gym.rollout import run_episode

TORQUE_METHODS = ("repulsive_forces", "repulsive_torques")
PROJECTIONS = ("none", "dynamic")


def run(plant: str, quick: bool, task: str = "thesis") -> list[dict[str, Any]]:
    """One row per (controller, torque avoidance method, projection) on ``plant``; ``task``
    replaces the thesis task (e.g. ``"position"``, where the null space reaches links 2-3)."""
    rows = []
    for cell in thesis_cells(plant, quick=quick):
        if cell.agent.avoidance not in TORQUE_METHODS:
            continue
        for projection in PROJECTIONS:
            env = gym.make(cell.env_id, **{**cell.env_kwargs(), "task": task})
            base = env.unwrapped
            policy = baselines.make(
                cell.agent.controller,
                avoidance=cell.agent.avoidance,
                task=base.task,
                tool_length=base.tool_length,
                trajectory=base.trajectory,
                control_dt=base.control_dt * base.action_repeat,
                avoidance_projection=projection,
                backend="numpy",  # the study's published figures are the numpy path's
            )
            t0 = time.perf_counter()
            rec = run_episode(env, policy, 0, max_time=QUICK_DURATION_S if quick else None).recorder
            env.close()
            s = rec.summary()
            rows.append(
                {
                    "plant": plant,
                    "task": task,
                    "controller": cell.agent.controller,
                    "avoidance": cell.agent.avoidance,
                    "projection": projection,
                    "max_pos_err_mm": max(s["max_e_x_mm"], s["max_e_y_mm"], s["max_e_z_mm"]),
                    "max_ori_err_deg": max(s["max_e_alpha_deg"], s["max_e_beta_deg"]),
                    "max_tau_ratio": max(
                        s[f"max_tau_{j + 1}"] / TORQUE_LIMITS[j] for j in range(6)
                    ),
                    "min_D2_m": s["min_D2_m"],
                    "min_D3_m": s["min_D3_m"],
                    "min_clearance_m": s["min_clearance_m"],
                    "collided": bool(s.get("collided", False)),
                    "diverged": bool(s.get("diverged", False)),
                    "wall_s": time.perf_counter() - t0,
                }
            )
            r = rows[-1]
            print(
                f"{plant:8s} {task:8s} {r['controller']:16s} {r['avoidance']:18s} {projection:7s} "
                f"e={r['max_pos_err_mm']:.4f} mm {r['max_ori_err_deg']:.4f} deg "
                f"clear={r['min_clearance_m']:.4f} m  ({r['wall_s']:.1f} s)",
                flush=True,
            )
    return rows


def markdown(df: pd.DataFrame) -> str:
    """Thesis reading beside the repair, one line per controller x method x plant."""
    lines = [
        "| plant | task | controller | method | max pos err mm (thesis reading -> projected) "
        "| max ori err deg | min clearance m | max tau / limit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (plant, task, ctrl, meth), g in df.groupby(
        ["plant", "task", "controller", "avoidance"], sort=False
    ):
        a = g[g.projection == "none"].iloc[0]
        b = g[g.projection == "dynamic"].iloc[0]
        lines.append(
            f"| {plant} | {task} | {ctrl} | {meth} | {a.max_pos_err_mm:.3f} -> {b.max_pos_err_mm:.4f} "
            f"| {a.max_ori_err_deg:.3f} -> {b.max_ori_err_deg:.4f} "
            f"| {a.min_clearance_m:.4f} -> {b.min_clearance_m:.4f} "
            f"| {a.max_tau_ratio:.3f} -> {b.max_tau_ratio:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--plant", choices=("mujoco", "analytic", "both"), default="mujoco")
    parser.add_argument("--task", choices=("thesis", "position", "vertical_free"), default="thesis")
    parser.add_argument("--quick", action="store_true", help="0.5 s episodes (smoke test)")
    parser.add_argument("--out", type=Path, default=Path("results/avoidance_projection"))
    parser.add_argument("--markdown", type=Path, default=None)
    args = parser.parse_args(argv)
    plants = ("mujoco", "analytic") if args.plant == "both" else (args.plant,)
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for plant in plants:
        rows += run(plant, args.quick, args.task)
    df = pd.DataFrame(rows)
    args.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(args.out / f"avoidance_projection_{args.task}.csv", df.to_csv(index=False))
    md = markdown(df)
    if args.markdown is not None:
        atomic_write_text(args.markdown, md)
    print(md)
    print(f"{len(rows)} runs in {time.perf_counter() - t0:.1f} s wall time")
    return 0


if __name__ == "__main__":
    sys.exit(main())
