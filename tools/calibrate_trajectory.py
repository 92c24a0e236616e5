"""Calibrate the reconstructed thesis trajectory (SPEC section 4) and print its criteria.

Usage::

    python tools/calibrate_trajectory.py                 # report on the shipped trajectory
    python tools/calibrate_trajectory.py --search        # rerun the search (25-45 min, 2 cores)
    python tools/calibrate_trajectory.py --search --write  # ... and overwrite the data file

The thesis (ch. 2 section 4, Fig. 2.4-2.5) gives its desired trajectory only as figures.
This script searches a small family of curves for one meeting the three criteria of SPEC
section 4 with ``tool_length = params.DEFAULT_TOOL_LENGTH`` and the 310 N payload of the
computed-torque test, and prints the numbers showing that they hold.

Family (18 parameters, :func:`make_trajectory`): four waypoints P0..P3 (m) inside the box
x in [-0.4, 0.3], y in [-0.4, -0.15], z in [-0.1, 0.6] at times 0, t1, t2, 8 s
(t1 in [1, 4], t2 in [4, 7]) joined by the clamped quintic (minimum-jerk) spline of
:mod:`puma_gym.task.trajectory`; alpha and beta each a minimum-jerk step (smooth bang-bang)
between two values over [0, 8] s; gamma: see :func:`gamma_profile`. One of the 8 IK
branches (left/right shoulder x up/down elbow x wrist flip or not).

Hard constraints (penalised, :func:`evaluate`), checked every 0.1 s:
  C1  path inside the box; |sin q5| >= 0.3, |cos(q3 + psi)| >= 0.3, |K| >= 0.08 m (these are
      calibration margins, above the 0.2 / 0.2 / 0.05 of ``check_reachable``); joint steps
      <= 0.1 rad per 0.1 s (continuous motion on one branch); joints at least 10 deg inside
      the nominal PUMA 560 ranges :data:`JOINT_LIMITS`.
  C2  min over t of min(D2, D3) <= 0.33 m (below D0 = 0.4 m); D2, D3 >= 0.42 m at t = 0 and
      t = 8 s (the approach happens during the motion); link 1 (O1-O2) and the tool
      (segment wrist centre - tool point) >= 0.45 m from the obstacle centre; capsule
      clearance >= 0.03 m (no contact with the 0.1 m obstacle sphere without avoidance).
  C3  max |tau_i| <= 0.85 * limit_i for every joint (15 % margin), tau from
      ``ClosedFormModel(payload=310, friction=True).inverse_dynamics`` along the path, and
      the same bound on the breakaway torque |G + payload(315 N)| + Coulomb friction
      (joints 1-3) at every sample: the arm can stop anywhere on the path and start again
      in either direction with the heaviest thesis payload (the SMC tests' 315 N), which
      is what the controllers need at the start of the motion (friction switches on at rest).

Objective (minimised among feasible curves):
  J = sum_{i=1..5} ln^2(max|tau_i| / tau_thesis_i)        (Tab. 2.2 magnitudes; joint 6 is
                                                            excluded, see the notes)
    + 0.1 s^-2 * sum of squared errors of the times D2 < D0 (thesis: 2-3 s) and
      D3 < D0 (thesis: 2-4 s) starts and ends      (thesis ch. 4, MDI1 analysis)
    + 2 m^-1 * shortfall of the path's extent below (0.5, 0.15, 0.5) m in (x, y, z)
                                                   (Fig. 2.4 axis ranges)

Search: stage 1 draws ``--samples`` random parameter vectors (numpy default_rng(seed)),
each on the 4 arm branches; stage 2 runs a CMA-ES (same seed) from each of the best
``--starts``; the best feasible result wins. Deterministic for a given seed.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.robot import params
from puma_gym.robot.dynamics import ClosedFormModel, gravity_torque, payload_torque
from puma_gym.robot.ik import ik_pose
from puma_gym.robot.kinematics import euler_zyz, joint_origins, tool_pose
from puma_gym.task.obstacle import Obstacle, capsule_clearance, link_distances
from puma_gym.task.trajectory import (
    NOMINAL_JOINT_LIMITS,
    Trajectory,
    check_reachable,
    joint_path,
    segment_distance,
    singularity_margins,
    thesis_trajectory,
)

ROOT = Path(__file__).resolve().parents[1]
DATA_FILE = ROOT / "puma_gym" / "data" / "thesis_trajectory.json"

DURATION = 8.0
BOX = np.array([[-0.4, 0.3], [-0.4, -0.15], [-0.1, 0.6]])
PAYLOAD = params.PAYLOAD_N["computed_torque"]  # 310 N, criterion 3 (the thesis's CT test)
ROBUST_PAYLOAD = max(params.PAYLOAD_N.values())  # 315 N (SMC tests), for the breakaway bound
COULOMB = np.maximum(params.FRICTION_COULOMB_POS, -params.FRICTION_COULOMB_NEG)
TOOL = params.DEFAULT_TOOL_LENGTH
LIMITS = np.asarray(params.TORQUE_LIMITS)
THESIS_TAU = np.array([10.6972, 85.4208, 48.6883, 4.8567, 13.9944, 15.9628])  # Tab. 2.2
D0 = params.INFLUENCE_DISTANCE[2]
THESIS_D2_WINDOW = (2.0, 3.0)  # s, D2 critical (thesis ch. 4 section 1.4.1 b)
THESIS_D3_WINDOW = (2.0, 4.0)  # s, D3 critical
EXTENT_TARGET = np.array([0.5, 0.15, 0.5])  # m, Fig. 2.4 data extents (see notes)
EXTENT_WEIGHT = 2.0  # 1/m
BRANCHES = ("ldn", "ldf", "lun", "luf", "rdn", "rdf", "run", "ruf")
JOINT_LIMITS = NOMINAL_JOINT_LIMITS  # rad, (6, 2): nominal PUMA 560 ranges, see trajectory.py
CAL_JOINT_MARGIN = math.radians(10.0)

# calibration margins (C1-C3)
CAL_WRIST, CAL_ELBOW, CAL_SHOULDER = 0.3, 0.3, 0.08
CAL_STEP = 0.1
CAL_DMIN, CAL_DEND, CAL_FAR, CAL_CLEARANCE = 0.33, 0.42, 0.45, 0.03
CAL_TORQUE_RATIO = 0.85

LO = np.array([*BOX[:, 0]] * 4 + [1.0, 4.0, -2 * np.pi, -2 * np.pi, 0.25, 0.25])
HI = np.array([*BOX[:, 1]] * 4 + [4.0, 7.0, 2 * np.pi, 2 * np.pi, np.pi - 0.25, np.pi - 0.25])

_MODEL = ClosedFormModel(payload=PAYLOAD, tool_length=TOOL, friction=True)
_OBSTACLE = Obstacle()


def make_trajectory(
    theta: NDArray[np.float64], gamma: tuple[list[float], list[float]] | None = None, **meta: Any
) -> Trajectory:
    """Trajectory of parameter vector ``theta`` (18,) (see module docstring)."""
    pts = np.asarray(theta[:12]).reshape(4, 3)
    t1, t2 = float(theta[12]), float(theta[13])
    g = gamma if gamma is not None else ([0.0], [0.0])
    return Trajectory(
        DURATION,
        [0.0, t1, t2, DURATION],
        pts,
        ([0.0, DURATION], [float(theta[14]), float(theta[15])]),
        ([0.0, DURATION], [float(theta[16]), float(theta[17])]),
        g,
        **meta,
    )


@dataclass
class Metrics:
    """Criteria figures of one trajectory on one branch."""

    violation: float
    objective: float
    tau_max: NDArray[np.float64]
    tau_time: NDArray[np.float64]
    static_max: NDArray[np.float64]
    breakaway_max: NDArray[np.float64]
    margins: NDArray[np.float64]  # min |sin q5|, |cos(q3+psi)|, |K|
    margin_times: NDArray[np.float64]
    max_step: float
    d2_min: tuple[float, float]  # (m, s)
    d3_min: tuple[float, float]
    d2_window: tuple[float, float] | None
    d3_window: tuple[float, float] | None
    d_start: tuple[float, float]
    d_end: tuple[float, float]
    link1_min: float
    tool_min: float
    clearance_min: dict[int, float]
    extent: NDArray[np.float64]
    box_excess: float
    q_range: NDArray[np.float64]


def _window(ts: NDArray[np.float64], d: NDArray[np.float64]) -> tuple[float, float] | None:
    idx = np.flatnonzero(d < D0)
    return None if idx.size == 0 else (float(ts[idx[0]]), float(ts[idx[-1]]))


def evaluate(traj: Trajectory, branch: str, dt: float = 0.1) -> Metrics | None:
    """Criteria figures (None if the path is unreachable on ``branch``)."""
    ts = np.linspace(0.0, traj.duration, int(round(traj.duration / dt)) + 1)
    try:
        path = joint_path(traj, TOOL, branch, ts)
    except ValueError:
        return None
    xs, _, _ = traj.sample_many(np.linspace(0.0, traj.duration, 801))
    box_excess = float(
        np.sum(np.maximum(BOX[:, 0] - xs[:, :3], 0.0))
        + np.sum(np.maximum(xs[:, :3] - BOX[:, 1], 0.0))
    )
    sm = np.array([singularity_margins(q) for q in path.q])
    steps = np.max(np.abs(np.diff(path.q, axis=0)), axis=1)
    tau = np.array(
        [
            _MODEL.inverse_dynamics(q, v, a)
            for q, v, a in zip(path.q, path.qd, path.qdd, strict=True)
        ]
    )
    grav = np.array([gravity_torque(q) for q in path.q])
    unit = np.array([payload_torque(q, 1.0, TOOL) for q in path.q])  # linear in the weight
    static = grav + PAYLOAD * unit
    # worst-case breakaway: Coulomb friction of joints 1-3 aggravating the holding torque
    breakaway = np.abs(grav + ROBUST_PAYLOAD * unit) + COULOMB
    dd = np.array([link_distances(q, _OBSTACLE, TOOL) for q in path.q])
    far = []
    clear = []
    for q in path.q:
        o = joint_origins(q, TOOL)
        far.append(
            (
                segment_distance(o[1], o[2], _OBSTACLE.centre),
                segment_distance(o[4], o[7], _OBSTACLE.centre),
            )
        )
        c = capsule_clearance(q, _OBSTACLE, tool_length=TOOL)
        clear.append((c[2], c[3]))
    far_a = np.array(far)
    clear_a = np.array(clear)
    tmax = np.max(np.abs(tau), axis=0)
    smax = np.max(np.abs(static), axis=0)
    ext = xs[:, :3].max(axis=0) - xs[:, :3].min(axis=0)
    w2, w3 = _window(ts, dd[:, 0]), _window(ts, dd[:, 1])

    viol = box_excess
    viol += max(0.0, CAL_WRIST - sm[:, 0].min()) + max(0.0, CAL_ELBOW - sm[:, 1].min())
    viol += max(0.0, CAL_SHOULDER - sm[:, 2].min()) + max(0.0, float(steps.max()) - CAL_STEP)
    qmin, qmax = path.q.min(axis=0), path.q.max(axis=0)
    viol += float(np.sum(np.maximum(JOINT_LIMITS[:, 0] + CAL_JOINT_MARGIN - qmin, 0.0)))
    viol += float(np.sum(np.maximum(qmax - (JOINT_LIMITS[:, 1] - CAL_JOINT_MARGIN), 0.0)))
    viol += float(np.sum(np.maximum(tmax / LIMITS - CAL_TORQUE_RATIO, 0.0)))
    bmax = np.max(breakaway, axis=0)
    viol += float(np.sum(np.maximum(bmax / LIMITS - CAL_TORQUE_RATIO, 0.0)))
    viol += max(0.0, float(dd.min()) - CAL_DMIN)
    viol += max(0.0, CAL_DEND - float(dd[0].min())) + max(0.0, CAL_DEND - float(dd[-1].min()))
    viol += max(0.0, CAL_FAR - float(far_a.min()))
    viol += max(0.0, CAL_CLEARANCE - float(clear_a.min()))

    obj = float(np.sum(np.log(np.maximum(tmax[:5], 1e-3) / THESIS_TAU[:5]) ** 2))
    for win, ref in ((w2, THESIS_D2_WINDOW), (w3, THESIS_D3_WINDOW)):
        got = win if win is not None else (traj.duration / 2, traj.duration / 2)
        obj += 0.1 * ((got[0] - ref[0]) ** 2 + (got[1] - ref[1]) ** 2)
    obj += EXTENT_WEIGHT * float(np.sum(np.maximum(EXTENT_TARGET - ext, 0.0)))
    i2, i3 = int(np.argmin(dd[:, 0])), int(np.argmin(dd[:, 1]))
    return Metrics(
        violation=viol,
        objective=obj,
        tau_max=tmax,
        tau_time=ts[np.argmax(np.abs(tau), axis=0)],
        static_max=smax,
        breakaway_max=bmax,
        margins=sm.min(axis=0),
        margin_times=ts[np.argmin(sm, axis=0)],
        max_step=float(steps.max()),
        d2_min=(float(dd[i2, 0]), float(ts[i2])),
        d3_min=(float(dd[i3, 1]), float(ts[i3])),
        d2_window=w2,
        d3_window=w3,
        d_start=(float(dd[0, 0]), float(dd[0, 1])),
        d_end=(float(dd[-1, 0]), float(dd[-1, 1])),
        link1_min=float(far_a[:, 0].min()),
        tool_min=float(far_a[:, 1].min()),
        clearance_min={2: float(clear_a[:, 0].min()), 3: float(clear_a[:, 1].min())},
        extent=ext,
        box_excess=box_excess,
        q_range=np.stack([path.q.min(axis=0), path.q.max(axis=0)]),
    )


def penalised(theta: NDArray[np.float64], branch: str) -> float:
    """Search cost: objective + 100 * violation (1e3 if unreachable)."""
    try:
        traj = make_trajectory(theta)
    except ValueError:
        return 1e3
    m = evaluate(traj, branch)
    return 1e3 if m is None else m.objective + 100.0 * m.violation


def cmaes(
    f: Any,
    x0: NDArray[np.float64],
    sigma0: float,
    seed: int,
    iters: int,
    popsize: int | None = None,
) -> tuple[float, NDArray[np.float64]]:
    """Minimal CMA-ES (N. Hansen's tutorial) on [LO, HI] rescaled to [0, 1], clipped."""
    rng = np.random.default_rng(seed)
    n = x0.size
    lam = popsize or 4 + int(3 * math.log(n))
    mu = lam // 2
    w = np.log(mu + 0.5) - np.log(np.arange(1, mu + 1))
    w /= w.sum()
    mueff = 1.0 / float(np.sum(w**2))
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    cs = (mueff + 2) / (n + mueff + 5)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (mueff - 2 + 1 / mueff) / ((n + 2) ** 2 + mueff))
    damps = 1 + 2 * max(0.0, math.sqrt((mueff - 1) / (n + 1)) - 1) + cs
    chin = math.sqrt(n) * (1 - 1 / (4 * n) + 1 / (21 * n * n))
    scale = HI - LO
    m = (x0 - LO) / scale
    sigma = sigma0
    pc = np.zeros(n)
    ps = np.zeros(n)
    C = np.eye(n)
    B = np.eye(n)
    D = np.ones(n)
    best = (math.inf, x0.copy())
    for g in range(iters):
        z = rng.standard_normal((lam, n))
        xs = np.clip(m + sigma * (z @ (B * D).T), 0.0, 1.0)
        fs = np.array([f(LO + x * scale) for x in xs])
        order = np.argsort(fs)
        if fs[order[0]] < best[0]:
            best = (float(fs[order[0]]), LO + xs[order[0]] * scale)
        m_old = m
        yw = ((xs[order[:mu]] - m_old) / sigma).T @ w
        m = m_old + sigma * yw
        cinv = B @ np.diag(1 / D) @ B.T
        ps = (1 - cs) * ps + math.sqrt(cs * (2 - cs) * mueff) * (cinv @ yw)
        hsig = float(
            np.linalg.norm(ps) / math.sqrt(1 - (1 - cs) ** (2 * (g + 1))) / chin < 1.4 + 2 / (n + 1)
        )
        pc = (1 - cc) * pc + hsig * math.sqrt(cc * (2 - cc) * mueff) * yw
        ya = (xs[order[:mu]] - m_old) / sigma
        C = (
            (1 - c1 - cmu) * C
            + c1 * (np.outer(pc, pc) + (1 - hsig) * cc * (2 - cc) * C)
            + cmu * (ya.T * w) @ ya
        )
        sigma *= math.exp((cs / damps) * (np.linalg.norm(ps) / chin - 1))
        C = np.triu(C) + np.triu(C, 1).T
        ev, B = np.linalg.eigh(C)
        D = np.sqrt(np.maximum(ev, 1e-20))
    return best


STAGE1_MAX_RADIUS = 0.32
"""Stage-1 prior (m): waypoints are drawn uniformly in the box with horizontal distance
sqrt(x^2 + y^2) <= 0.32 m from axis 1. Beyond it the static joint-2 torque with 310 N plus
Coulomb friction exceeds 0.87 of its limit for every approach direction and branch (map on
a 0.1 m grid, 300 directions, docs/notes/trajectory_calibration.md); CMA-ES may leave it."""


def _sample_waypoints(rng: np.random.Generator) -> NDArray[np.float64]:
    out = []
    while len(out) < 4:
        p = rng.uniform(BOX[:, 0], BOX[:, 1])
        if math.hypot(p[0], p[1]) <= STAGE1_MAX_RADIUS:
            out.append(p)
    return np.concatenate(out)


def search(
    seed: int, samples: int, starts: int, iters: int, jobs: int = 1
) -> tuple[NDArray[np.float64], str]:
    """Stage 1 random sampling, stage 2 CMA-ES; returns (theta, branch) of the best."""
    rng = np.random.default_rng(seed)
    pool = []
    t0 = time.time()
    for _ in range(samples):
        pts = _sample_waypoints(rng)
        theta = np.concatenate(
            [
                pts,
                [rng.uniform(1.5, 4.0), rng.uniform(4.0, 6.5)],
                rng.uniform(-np.pi, np.pi, 2),
                rng.uniform(0.3, np.pi - 0.3, 2),
            ]
        )
        for br in BRANCHES:
            pool.append((penalised(theta, br), br, theta))
    pool.sort(key=lambda r: r[0])
    print(
        f"stage 1: {samples} samples x {len(BRANCHES)} branches in {time.time() - t0:.0f} s;"
        f" best costs {[round(r[0], 2) for r in pool[:starts]]}",
        flush=True,
    )
    tasks = [
        (k, br, np.clip(theta0, LO, HI), seed + k, iters)
        for k, (_, br, theta0) in enumerate(pool[:starts])
    ]
    if jobs > 1:
        with multiprocessing.get_context("spawn").Pool(jobs) as pool_:
            results = pool_.map(_stage2, tasks)
    else:
        results = [_stage2(t) for t in tasks]
    best = (math.inf, pool[0][2], pool[0][1])
    for (k, br, _, _, _), (cost, theta) in zip(tasks, results, strict=True):
        print(f"stage 2 start {k} ({br}): {pool[k][0]:.3f} -> {cost:.4f}", flush=True)
        if cost < best[0]:
            best = (cost, theta, br)
    return best[1], best[2]


def _stage2(
    task: tuple[int, str, NDArray[np.float64], int, int],
) -> tuple[float, NDArray[np.float64]]:
    _, br, theta0, seed, iters = task
    return cmaes(lambda th: penalised(th, br), theta0, 0.1, seed, iters)


def gamma_profile(
    theta: NDArray[np.float64], branch: str, n_knots: int = 33
) -> tuple[list[float], list[float], float]:
    """gamma_d knots keeping joint 6 still along the path (thesis J+ motion: q6 constant).

    q6 is fixed at 0 at t = 0; gamma is the roll of the tool realised along the path with
    q6 = 0 (q1..q5 do not depend on gamma), sampled at ``n_knots`` equally spaced knots;
    returns (times, values, largest |gamma_spline - gamma_exact| over a 0.01 s grid).
    """
    base = make_trajectory(theta)
    fine = np.linspace(0.0, DURATION, 801)
    path = joint_path(base, TOOL, branch, fine)
    gam = []
    for q in path.q:
        qq = q.copy()
        qq[5] = 0.0
        gam.append(float(euler_zyz(tool_pose(qq, TOOL))[2]))
    g = np.unwrap(np.array(gam))
    idx = np.linspace(0, fine.size - 1, n_knots).round().astype(int)
    times, values = fine[idx].tolist(), g[idx].tolist()
    traj = make_trajectory(theta, (times, values))
    err = float(np.max(np.abs(traj.sample_many(fine)[0][:, 5] - g)))
    return times, values, err


def _round(theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """Parameters rounded for the data file (0.1 mm, 1 ms, 1e-4 rad)."""
    out = theta.copy()
    out[:12] = np.round(out[:12], 4)
    out[12:14] = np.round(out[12:14], 3)
    out[14:] = np.round(out[14:], 4)
    return out


def write_data(
    theta: NDArray[np.float64], branch: str, seed: int, out: Path = DATA_FILE
) -> Trajectory:
    """Write the trajectory of ``theta`` to ``out`` (default: the package data file)."""
    theta = _round(theta)
    times, values, err = gamma_profile(theta, branch)
    values = [round(v, 6) for v in values]
    traj = make_trajectory(
        theta,
        (times, values),
        description=(
            "Reconstructed desired trajectory of the thesis (ch. 2 section 4, Fig. 2.4-2.5): "
            "tool position through 4 waypoints (clamped quintic spline), alpha and beta "
            "minimum-jerk (smooth bang-bang) steps over 0-8 s, gamma keeping joint 6 still "
            "(q6 = 0) on the ik_branch. Calibrated by tools/calibrate_trajectory.py for "
            "tool_length 0.05625 m and the 310 N payload; see docs/notes/trajectory_calibration.md."
        ),
        ik_branch=branch,
        provenance={
            "tool": "tools/calibrate_trajectory.py",
            "seed": seed,
            "tool_length_m": TOOL,
            "payload_N": PAYLOAD,
            "gamma": f"q6 = 0 along the path, {len(times)} knots, spline error {err:.2e} rad",
        },
    )
    traj.save(out)
    return traj


def report(traj: Trajectory, branch: str | None = None, dt: float = 0.01) -> Metrics:
    """Print the criteria figures of ``traj`` (fine grid) and return them."""
    br = branch or traj.ik_branch or "ldn"
    m = evaluate(traj, br, dt)
    if m is None:
        raise SystemExit(f"trajectory unreachable on branch {br}")
    pt, pxyz = traj.position_knots
    print(f"trajectory: duration {traj.duration} s, branch {br}")
    for t, p in zip(pt, pxyz, strict=True):
        print(f"  waypoint t = {t:5.3f} s  (x, y, z) = ({p[0]:+.4f}, {p[1]:+.4f}, {p[2]:+.4f}) m")
    for name in ("alpha", "beta"):
        t, v = traj.angle_knots(name)
        print(
            f"  {name}: {v[0]:+.4f} -> {v[-1]:+.4f} rad ({math.degrees(v[0]):+.1f} -> "
            f"{math.degrees(v[-1]):+.1f} deg) over [{t[0]}, {t[-1]}] s"
        )
    gt, gv = traj.angle_knots("gamma")
    print(f"  gamma: {gt.size} knots, {gv.min():+.4f} .. {gv.max():+.4f} rad")
    print(f"  extent (x, y, z) = {np.round(m.extent, 3).tolist()} m; box excess {m.box_excess:.2e}")
    rep: Any = "failed"
    try:
        rep = check_reachable(traj, TOOL, PAYLOAD, br)
        reach = f"passes on branch {rep.branch}, static torque ratio {rep.static_torque_ratio:.3f}"
    except ValueError as exc:
        reach = f"FAILS: {exc}"
    print("criterion 1 (reachability, margins):")
    print(f"  min |sin q5|       = {m.margins[0]:.3f} at t = {m.margin_times[0]:.2f} s (>= 0.2)")
    print(f"  min |cos(q3+psi)|  = {m.margins[1]:.3f} at t = {m.margin_times[1]:.2f} s (>= 0.2)")
    print(f"  min shoulder |K|   = {m.margins[2]:.3f} m at t = {m.margin_times[2]:.2f} s (>= 0.05)")
    print(f"  max joint step     = {m.max_step:.4f} rad per {dt} s on one branch")
    print(f"  joint ranges (deg) = {np.round(np.degrees(m.q_range), 1).tolist()}")
    print(f"  check_reachable(tool_length, 310 N): {reach}")
    if not isinstance(rep, str):
        print(f"  min |sin beta_d|   = {rep.euler[0]:.3f} at t = {rep.euler[1]:.2f} s (>= 0.2)")
    print("criterion 2 (obstacle, no avoidance):")
    print(
        f"  min D2 = {m.d2_min[0]:.3f} m at t = {m.d2_min[1]:.2f} s; D2 < D0 during "
        f"{m.d2_window} s (thesis 2-3 s)"
    )
    print(
        f"  min D3 = {m.d3_min[0]:.3f} m at t = {m.d3_min[1]:.2f} s; D3 < D0 during "
        f"{m.d3_window} s (thesis 2-4 s)"
    )
    print(
        f"  D2, D3 at t = 0: {np.round(m.d_start, 3).tolist()}, at t = 8 s: "
        f"{np.round(m.d_end, 3).tolist()} m"
    )
    print(
        f"  link 1 min distance {m.link1_min:.3f} m, tool (wrist-tool segment) {m.tool_min:.3f} m"
    )
    print(
        f"  capsule clearance min: link 2 {m.clearance_min[2]:.3f} m, link 3 "
        f"{m.clearance_min[3]:.3f} m"
    )
    print("criterion 3 (inverse dynamics, 310 N, friction on):")
    for i in range(6):
        print(
            f"  joint {i + 1}: max |tau| = {m.tau_max[i]:7.2f} N m at t = {m.tau_time[i]:.2f} s"
            f"  thesis {THESIS_TAU[i]:7.2f}  limit {LIMITS[i]:6.2f}  ratio "
            f"{m.tau_max[i] / LIMITS[i]:.3f}"
        )
    print(
        f"  static |G + payload| max (310 N): {np.round(m.static_max, 2).tolist()} N m\n"
        f"  breakaway |G + payload(315 N)| + Coulomb max: {np.round(m.breakaway_max, 2).tolist()}"
        f" N m = {np.round(m.breakaway_max / LIMITS, 3).tolist()} of the limits"
    )
    print(f"objective J = {m.objective:.4f}; constraint violation = {m.violation:.2e}")
    return m


def simulate_computed_torque(traj: Trajectory, backend: str = "analytic") -> dict[str, Any]:
    """Run the thesis's computed-torque test (Kp = 20000, 310 N, 1 kHz, thesis mode) on
    ``traj`` and return max task errors (mm, deg) and max |tau| (N m, requested torques)."""
    from puma_gym.control.computed_torque import ComputedTorque
    from puma_gym.control.reference import JointReferenceGenerator
    from puma_gym.plant import make_plant
    from puma_gym.robot.kinematics import task_coordinates, task_error

    dt = 1e-3
    gen = JointReferenceGenerator(traj, task="thesis", tool_length=TOOL)
    ctl = ComputedTorque(task="thesis", tool_length=TOOL)
    plant = make_plant(backend, dt=dt, payload=PAYLOAD, tool_length=TOOL)
    ref = gen.reset()
    plant.reset(ref.q_d)
    ctl.reset()
    n = int(round(traj.duration / dt))
    err = np.zeros(5)
    tau_max = np.zeros(6)
    for k in range(n):
        t = k * dt
        ref = gen.step(t, dt) if k else ref
        tau = ctl.compute(plant.q, plant.qd, ref, dt)
        tau_max = np.maximum(tau_max, np.abs(tau))
        plant.step(tau)
        x_d, _, _ = traj.sample((k + 1) * dt)
        e = task_error(x_d[:5], task_coordinates(plant.q, "thesis", TOOL), "thesis")
        err = np.maximum(err, np.abs(e))
    return {
        "errors_mm": (err[:3] * 1e3).tolist(),
        "errors_deg": np.degrees(err[3:]).tolist(),
        "tau_max": tau_max.tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--search", action="store_true", help="rerun the calibration search")
    ap.add_argument("--write", action="store_true", help="write the result to the data file")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samples", type=int, default=400)
    ap.add_argument("--starts", type=int, default=10)
    ap.add_argument("--iters", type=int, default=150)
    ap.add_argument("--out", type=Path, default=DATA_FILE, help="file written by --write")
    ap.add_argument(
        "--jobs", type=int, default=2, help="processes for stage 2 (results do not depend on it)"
    )
    ap.add_argument("--json", action="store_true", help="print the figures as JSON too")
    ap.add_argument(
        "--simulate",
        action="store_true",
        help="also run the computed-torque test (analytic plant, about 1 min)",
    )
    args = ap.parse_args(argv)
    if args.search:
        theta, br = search(args.seed, args.samples, args.starts, args.iters, args.jobs)
        print("best parameters:", json.dumps(theta.tolist()), br)
        traj = (
            write_data(theta, br, args.seed, args.out)
            if args.write
            else make_trajectory(_round(theta))
        )
        report(traj, br)
    else:
        traj = thesis_trajectory()
        m = report(traj)
        if args.simulate:
            sim = simulate_computed_torque(traj)
            print("computed-torque test (analytic plant, Kp = 20000, 310 N, thesis mode, 1 kHz):")
            print(
                f"  max |e| x, y, z = {np.round(sim['errors_mm'], 4).tolist()} mm "
                "(thesis 0.179, 0.228, 0.350)"
            )
            print(
                f"  max |e| alpha, beta = {np.round(sim['errors_deg'], 4).tolist()} deg "
                "(thesis 0.0215, 0.0233)"
            )
            print(
                f"  max |tau| = {np.round(sim['tau_max'], 2).tolist()} N m "
                "(thesis 10.7, 85.4, 48.7, 4.86, 14.0, 16.0)"
            )
        if args.json:
            print(
                json.dumps(
                    {
                        "tau_max": m.tau_max.tolist(),
                        "margins": m.margins.tolist(),
                        "d2_min": m.d2_min,
                        "d3_min": m.d3_min,
                        "d2_window": m.d2_window,
                        "d3_window": m.d3_window,
                    }
                )
            )
        # sanity: the pose of the first sample is reachable on the stored branch
        X, _, _ = traj.sample(0.0)
        assert traj.ik_branch is not None
        ik_pose(_pose(X), TOOL, traj.ik_branch)
    return 0


def _pose(x: NDArray[np.float64]) -> NDArray[np.float64]:
    from puma_gym.robot.kinematics import euler_to_rotation

    T = np.eye(4)
    T[:3, :3] = euler_to_rotation(float(x[3]), float(x[4]), float(x[5]))
    T[:3, 3] = x[:3]
    return T


if __name__ == "__main__":
    sys.exit(main())
