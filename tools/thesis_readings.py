"""Issue 15: test each thesis reading (one hypothesis per ``puma_gym.readings.Reading`` field).

``python tools/thesis_readings.py --method2-peak``
    the open-loop peak of method 2 along the thesis path (the ``below_switching_gain``
    calibration constant ``readings.METHOD2_OPEN_LOOP_PEAK``).
``python tools/thesis_readings.py --experiment NAME [--plant analytic|mujoco] [--jobs 2]``
    runs the thesis cells that a hypothesis affects under the readings it compares and
    writes ``results/readings/<NAME>_<plant>.csv`` (one row per cell and reading; the
    comparison with the thesis is ``leaderboard.thesis.compare_with_thesis``).
    Experiments: ``method2`` (the 7 repulsive-torque cells, H1 alone vs H1 + H4),
    ``reference_jacobian`` (H1 + H3; ``--agents smc_mdi1/none`` is the run quoted),
    ``reference_timing`` (all 28 cells: H1 + H4, H6 alone, H1 + H4 + H6 = "thesis").
``python tools/thesis_readings.py --lag 0.5e-3,1e-3,2e-3 [--plant ...]``
    H6's sensitivity to the size of the lag: the 28 cells under H1 + H4 with the policy
    given the trajectory each delay late (a ``DelayedTrajectory``; the control period
    stays 1 ms, so 1e-3 is the thesis reading itself).
``python tools/thesis_readings.py --h1-columns`` / ``--h3-mismatch`` / ``--extent``
    H3's velocity-reference inconsistency; H5's stretched path against the torque limits.
``python tools/thesis_readings.py --count CSV...``
    cells within x2 and x1.25 of the thesis, per reading and plant.

Same env loop, metrics and cells as ``python -m leaderboard.thesis`` (its
``run_reading_cell``); no gain is tuned per cell.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from multiprocessing import Pool
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from leaderboard.thesis import compare_with_thesis, run_reading_cell, thesis_cells  # noqa: E402
from puma_gym.readings import Reading  # noqa: E402

H1 = Reading(name="H1", payload_jacobian="annex3_indexing")
H1_H4 = replace(H1, name="H1+H4", method2_gain="below_switching_gain")
H1_H3 = replace(H1, name="H1+H3", reference_jacobian="geometric_rows")
H6 = Reading(name="H6", reference_timing="one_period_late")
H1_H4_H6 = replace(H1_H4, name="H1+H4+H6", reference_timing="one_period_late")
EXPERIMENTS = {
    "method2": ([H1, H1_H4], lambda a: a.endswith("/repulsive_torques")),
    "reference_jacobian": ([H1_H3], lambda a: True),
    "reference_timing": ([H1_H4, H6, H1_H4_H6], lambda a: True),
}


def method2_peak(dt: float = 0.01) -> float:
    """max_t max_j |tau_s,j| (N m) of method 2 (gains TORQUE_GAIN) along q_d(t), no avoidance."""
    from puma_gym.avoidance import make_avoidance
    from puma_gym.control.reference import JointReferenceGenerator
    from puma_gym.task.obstacle import Obstacle
    from puma_gym.task.trajectory import thesis_trajectory

    traj = thesis_trajectory()
    gen = JointReferenceGenerator(traj, task="thesis")
    ref = gen.reset()
    av = make_avoidance("repulsive_torques", Obstacle())
    peak = 0.0
    n = int(round(traj.duration / dt))
    for k in range(n + 1):
        if k:
            ref = gen.step(k * dt, dt)
        peak = max(peak, float(np.max(np.abs(av.torque(ref.q_d)))))
    return peak


def extent_experiment() -> str:
    """H5: the reconstructed path stretched to Fig. 2.4's box; is it reachable and holdable?"""
    from puma_gym.task.trajectory import check_reachable, stretch_to_box, thesis_trajectory

    lines = []
    for payload in (310.0, 315.0, 250.0, 0.0):
        traj = stretch_to_box(thesis_trajectory())
        xyz = np.array([traj.sample(t)[0][:3] for t in np.linspace(0, traj.duration, 801)])
        ext = xyz.max(axis=0) - xyz.min(axis=0)
        try:
            rep = check_reachable(traj, 0.05625, payload)
            verdict = f"reachable, {rep}"
        except ValueError as exc:
            verdict = f"fails: {exc}"
        lines.append(f"payload {payload:.0f} N, path extent {np.round(ext, 3).tolist()} m: {verdict}")
    return "\n".join(lines)


def h1_columns(payload: float = 310.0, dt: float = 0.01) -> str:
    """H1: max |tau| of the inverse dynamics along the reference (computed-torque test,
    310 N) with the payload through the geometric Jacobian, through Annex 3's indexing in
    every column (column i = joint i-1's, column 1 = joint 1's) and in the last one only."""
    from puma_gym.control.reference import JointReferenceGenerator
    from puma_gym.robot.dynamics import inverse_dynamics, payload_torque
    from puma_gym.task.trajectory import thesis_trajectory

    gen = JointReferenceGenerator(thesis_trajectory(), task="thesis")
    r = gen.reset()
    peaks = {"geometric": np.zeros(6), "annex3, every column": np.zeros(6), "annex3, column 6 (H1)": np.zeros(6)}
    for k in range(int(round(8.0 / dt)) + 1):
        if k:
            r = gen.step(k * dt, dt)
        tau0 = inverse_dynamics(r.q_d, r.qd_d, r.qdd_d, payload=0.0)
        pg = payload_torque(r.q_d, payload)
        shifted = np.r_[pg[0], pg[0], pg[1], pg[2], pg[3], pg[4]]
        last = payload_torque(r.q_d, payload, payload_jacobian="annex3_indexing")
        for name, load in zip(peaks, (pg, shifted, last), strict=True):
            peaks[name] = np.maximum(peaks[name], np.abs(tau0 + load))
    out = [f"{name}: max |tau| = {np.round(v, 2).tolist()} N m" for name, v in peaks.items()]
    out.append("thesis Tab. 2.2: [10.7, 85.42, 48.69, 4.86, 13.99, 15.96] N m")
    return "\n".join(out)


def h3_mismatch(duration: float = 3.0, dt: float = 1e-3) -> str:
    """H3: max |qd_d - dq_d/dt| per joint (rad/s) along the thesis-mode reference, for the
    Euler task Jacobian and for the geometric rows (central differences of q_d)."""
    from puma_gym.control.reference import JointReferenceGenerator
    from puma_gym.task.trajectory import thesis_trajectory

    out = []
    for vj in ("euler_task", "geometric_rows"):
        gen = JointReferenceGenerator(thesis_trajectory(), task="thesis", velocity_jacobian=vj)
        r = gen.reset()
        qs, qds = [r.q_d], [r.qd_d]
        for k in range(1, int(round(duration / dt)) + 1):
            r = gen.step(k * dt, dt)
            qs.append(r.q_d)
            qds.append(r.qd_d)
        q, qd = np.array(qs), np.array(qds)
        d = np.abs((q[2:] - q[:-2]) / (2 * dt) - qd[1:-1]).max(axis=0)
        out.append(f"{vj}: max |qd_d - dq_d/dt| over 0-{duration:g} s = {np.round(d, 4).tolist()} rad/s")
    return "\n".join(out)


def _run(args: tuple[str, str, Reading, float]) -> dict:
    plant, agent, reading, lag = args
    cell = {c.agent.name: c for c in thesis_cells(plant)}[agent]
    row, _ = run_reading_cell(cell, reading, policy_delay=lag or None)
    row["reading"] = reading.name if not lag else f"{reading.name}, policy {lag * 1e3:g} ms late"
    row["plant"] = plant
    print(f"{plant} {reading.name} {agent}: {row.get('status')} t_end={row.get('final_t_s')}", flush=True)
    return row


def count(cmp: pd.DataFrame) -> dict[str, int]:
    r = cmp["ratio"].to_numpy(dtype=float)
    ok = np.isfinite(r) & (r > 0)
    lr = np.abs(np.log(np.where(ok, r, 1.0)))
    return {
        "cells": int(len(r)),
        "within_x2": int(np.sum(ok & (lr <= np.log(2.0)))),
        "within_x1.25": int(np.sum(ok & (lr <= np.log(1.25)))),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--method2-peak", action="store_true")
    ap.add_argument("--extent", action="store_true", help="H5: the path stretched to Fig. 2.4's box")
    ap.add_argument("--h3-mismatch", action="store_true", help="H3: qd_d vs dq_d/dt")
    ap.add_argument("--h1-columns", action="store_true", help="H1: which Jacobian columns")
    ap.add_argument("--experiment", choices=sorted(EXPERIMENTS))
    ap.add_argument("--plant", choices=("analytic", "mujoco"), default="analytic")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--agents", default=None, help="comma-separated subset of the experiment's cells")
    ap.add_argument("--out", type=Path, default=Path("results/readings"))
    ap.add_argument(
        "--lag", default=None, help="H6 sensitivity: comma-separated policy delays (s), e.g. 0.5e-3,2e-3"
    )
    args = ap.parse_args(argv)
    lags: list[float] = []
    if args.lag is not None:
        try:
            lags = [float(v) for v in args.lag.split(",")]
        except ValueError:
            ap.error(f"--lag must be comma-separated delays in s, got {args.lag!r}")
        if not all(0.0 < v <= 0.1 for v in lags):
            ap.error(f"--lag delays must be in (0, 0.1] s, got {args.lag!r}")
    if args.method2_peak:
        print(f"method 2 open-loop peak along the thesis path: {method2_peak():.2f} N m")
    if args.h1_columns:
        print(h1_columns())
    if args.h3_mismatch:
        print(h3_mismatch())
    if args.extent:
        print(extent_experiment())
    if args.experiment or lags:
        if args.experiment:
            readings, which = EXPERIMENTS[args.experiment]
            jobs_of = [(r, 0.0) for r in readings]
            name = args.experiment
        else:
            which = lambda a: True  # noqa: E731 - every cell
            jobs_of = [(H1_H4, lag) for lag in lags]
            name = "lag"
        agents = [c.agent.name for c in thesis_cells(args.plant) if which(c.agent.name)]
        if args.agents:
            agents = [a for a in agents if a in set(args.agents.split(","))]
        jobs = [(args.plant, a, r, lag) for r, lag in jobs_of for a in agents]
        with Pool(args.jobs) as pool:
            rows = pool.map(_run, jobs, chunksize=1)
        df = pd.DataFrame(rows)
        args.out.mkdir(parents=True, exist_ok=True)
        tag = "" if not args.agents else "_subset"
        path = args.out / f"{name}_{args.plant}{tag}.csv"
        df.to_csv(path, index=False)
        for label, sub in df.groupby("reading", sort=False):
            cmp = compare_with_thesis(sub.to_dict("records"), args.plant)
            cmp = cmp[cmp["avoidance"].isin(sub["agent"].str.split("/").str[1])]
            cmp = cmp[[f"{c}/{a}" in set(sub["agent"]) for c, a in zip(cmp.controller, cmp.avoidance, strict=True)]]
            print(label, count(cmp))
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
