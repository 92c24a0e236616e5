"""``python -m agents.acceptance``: the learned agents on the held-out tiers (issue 14 item 3).

On the version-2 scenario set (``leaderboard/scenarios_v2.json``, loaded and verified by
:func:`leaderboard.tiers.load_tier_set`), position task, every tier the set has for it
(``nominal``, ``near``, ``mismatch``, ``blocking``; ``moving_obstacle`` when present), through
the public env API:

* the learned agents (one checkpoint per training seed, grouped by algorithm) and the base
  controller (``smc_mdi1``, zero self-motion) in the agents' own interface (their
  ``config.json`` ``env_kwargs``), on ``gym.make_vec``'s batched env (analytic plant, one
  env per scenario; reset options of the scenario per env);
* the thesis avoidance methods (``repulsive_forces``, ``repulsive_torques``,
  ``repulsive_velocity``, in the same self-motion stack, zero learned action) and the
  planner's proof replay (:class:`leaderboard.planned.PlannedSelfMotionPolicy`, in the
  interface its proofs were verified in) on the ``blocking`` tier, single env
  (``leaderboard.planner.verify_plan``), same plant.

**Success** of an episode (:func:`success`, the proofs' criterion,
``leaderboard.planner.verify_plan``): it reaches the horizon (no termination), the capsule
clearance of links 2-3 stays > 0 at every inner step, the tool position error stays within
``planner.TASK_BOUND`` (5 mm), and max |tau| / limit < 1.

Statistics: success rate per tier; on ``blocking``, the paired difference agent - reference
per scenario (agent seeds x scenarios, minus the reference's success on that scenario),
mean and 95 % CI by rliable's stratified bootstrap (:func:`puma_gym.stats.stratified_bootstrap`,
seeds resampled within scenarios, scenarios resampled); the gap to the planned reference the
same way; tracking: the agent's max position error over the base controller's, per
(seed, scenario) cell where the base controller succeeds (criterion: within 1.1).

The analytic plant is used because the shared 2-core machine runs a MuJoCo episode in 3-16 s
(the proofs were verified on MuJoCo; on the analytic plant the planned replay passes them
too, checked in this run). This module imports ``leaderboard`` (the tier set and the
planned reference): it is a script on top of both packages, imported by nothing in
``agents``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["THESIS_METHODS", "success", "run_batched", "run_single", "acceptance", "main"]

THESIS_METHODS: tuple[str, ...] = ("repulsive_forces", "repulsive_torques", "repulsive_velocity")
TASK = "position"
BOOTSTRAP_REPS = 2000
TRACKING_RATIO = 1.1


def success(termination: Any, min_clearance: float, max_pos_err: float, max_tau_ratio: float) -> bool:
    """The success criterion (module docstring; ``leaderboard.planner.verify_plan``'s ``ok``
    for the position task): lengths in m, torque as a fraction of the limit."""
    from leaderboard.planner import TASK_BOUND

    return bool(
        termination is None
        and min_clearance > 0.0
        and max_pos_err <= TASK_BOUND["position_m"]
        and max_tau_ratio < 1.0
    )


def _options(scen: Any) -> dict[str, Any]:
    """The reset options of a tier scenario (its obstacle, payload and mismatch)."""
    kw = scen.env_kwargs("smc_mdi1")
    return {
        "obstacle_centre": list(kw["obstacle_centre"]),
        "obstacle_radius": float(kw["obstacle_radius"]),
        "payload": float(kw["payload"]),
        "mismatch": float(kw["mismatch"]),
    }


def run_batched(policy: Any, env_kwargs: Mapping[str, Any], scenarios: Sequence[Any]) -> list[dict[str, Any]]:
    """One deterministic episode of ``policy`` per scenario, all at once in
    ``gym.make_vec("Puma560Avoid-v0", num_envs=len(scenarios), plant="analytic", **env_kwargs)``
    (env i reset with scenario i's options); one row per scenario."""
    import gymnasium as gym

    import puma_gym  # noqa: F401 - registers the ids
    from puma_gym.robot.params import TORQUE_LIMITS

    n = len(scenarios)
    kw = {k: v for k, v in dict(env_kwargs).items() if k != "plant"}
    env = gym.make_vec("Puma560Avoid-v0", num_envs=n, plant="analytic", **kw)
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    obs, _ = base.reset(seed=0)
    for i, sc in enumerate(scenarios):
        mask = np.zeros(n, dtype=bool)
        mask[i] = True
        o, _ = base.reset(options={**_options(sc), "reset_mask": mask})
        obs[i] = o[i]
    clear = np.full(n, np.inf)
    perr = np.zeros(n)
    tau = np.zeros(n)
    term: list[Any] = [None] * n
    t_end = np.zeros(n)
    running = np.ones(n, dtype=bool)
    if hasattr(policy, "reset"):
        policy.reset(seed=0)
    while running.any():
        action, _ = policy.predict(obs, deterministic=True)
        action = np.broadcast_to(np.asarray(action, dtype=np.float64), (n, 6))
        obs, _, terminated, truncated, info = base.step(action)
        for i in np.flatnonzero(running).tolist():
            clear[i] = min(clear[i], float(info["inner_min_clearance"][i]))
            perr[i] = max(perr[i], float(np.max(np.asarray(info["inner_max_abs_task_error"][i])[:3])))
            tau[i] = max(tau[i], float(np.max(np.asarray(info["inner_max_abs_tau"][i]) / TORQUE_LIMITS)))
            t_end[i] = float(info["t"][i])
            if terminated[i] or truncated[i]:
                term[i] = info["termination"][i] if terminated[i] else None
                term[i] = None if term[i] in ("", None) else str(term[i])
        running &= ~(terminated | truncated)
    base.close()
    return [_row(sc.name, term[i], clear[i], perr[i], tau[i], t_end[i]) for i, sc in enumerate(scenarios)]


def _row(name: str, term: Any, clear: float, perr: float, tau: float, t_end: float) -> dict[str, Any]:
    return {
        "scenario": name, "termination": term, "min_clearance_m": float(clear),
        "max_pos_err_m": float(perr), "max_tau_ratio": float(tau), "t_end_s": float(t_end),
        "success": success(term, clear, perr, tau),
    }


def run_single(policy: Any, env_kwargs: Mapping[str, Any], scen: Any) -> dict[str, Any]:
    """One episode in ``gym.make("Puma560Avoid-v0", **env_kwargs, <scenario kwargs>)``
    (``leaderboard.planner.verify_plan``)."""
    from leaderboard import planner

    kw = {**dict(env_kwargs), **_options(scen)}
    v = planner.verify_plan(kw, policy)
    return _row(scen.name, v.termination, v.min_clearance, v.max_position_error,
                v.max_torque_ratio, v.t_end)


class _Zero:
    def predict(self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True):
        return np.zeros(np.shape(obs)[:-1] + (6,), dtype=np.float32), state


def _ci(matrix: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Mean of a (runs, scenarios) matrix and its stratified-bootstrap 95 % CI."""
    from puma_gym.stats import stratified_bootstrap

    m = np.asarray(matrix, dtype=np.float64)
    point, ci = stratified_bootstrap(
        m, lambda x: np.array([np.mean(x)]), reps=BOOTSTRAP_REPS, seed=seed
    )
    return {"mean": float(point[0]), "lo": float(ci[0][0]), "hi": float(ci[1][0])}


def acceptance(
    groups: Mapping[str, Sequence[str | Path]],
    *,
    tiers: Sequence[str] | None = None,
    scenario_file: str | Path | None = None,
    references: bool = True,
    reuse: Mapping[str, Any] | None = None,
    log: Any = None,
) -> dict[str, Any]:
    """The acceptance statistics (module docstring). ``groups``: name -> checkpoint folders
    (one per training seed); ``tiers``: the tiers to run (default every tier of the set for
    the position task); ``reuse``: a previous result of this function on the same scenario
    set, whose rows (base controller, references, groups) are taken instead of being run
    again (its scenario-set hash must match)."""
    from agents.loading import load_agent
    from leaderboard.planned import PlannedSelfMotionPolicy
    from leaderboard.tiers import _self_motion_kwargs, load_tier_set

    say = log or (lambda *_: None)
    ts = load_tier_set(scenario_file)
    scen = [s for s in ts.scenarios if s.task == TASK and (tiers is None or s.tier in tiers)]
    by_tier: dict[str, list[Any]] = {}
    for s in scen:
        by_tier.setdefault(s.tier, []).append(s)
    names = [s.name for s in scen]
    out: dict[str, Any] = {"scenario_set_sha256": ts.sha256 if hasattr(ts, "sha256") else None,
                           "plant": "analytic", "tiers": {t: [s.name for s in v] for t, v in by_tier.items()},
                           "rows": {}, "seconds": {}}
    old_rows: dict[str, Any] = {}
    if reuse is not None:
        if reuse.get("scenario_set_sha256") != out["scenario_set_sha256"]:
            raise ValueError("reuse: the previous result is of another scenario set")
        old_rows = dict(reuse["rows"])
        out["rows"].update(old_rows)
        out["seconds"].update(reuse.get("seconds", {}))
    interface: dict[str, Any] | None = None
    for group, paths in groups.items():
        t0 = time.perf_counter()
        rows = []
        for p in paths:
            agent = load_agent(p, task=TASK)
            kw = dict(agent.env_kwargs)
            if interface is None:
                interface = {k: v for k, v in kw.items()}
            rows.append(run_batched(agent, kw, scen))
            say(f"{group} {p}: {sum(r['success'] for r in rows[-1])}/{len(scen)} succeed")
        out["rows"][group] = rows
        out["seconds"][group] = round(time.perf_counter() - t0, 1)
    if interface is None:
        raise ValueError("groups must name at least one checkpoint")
    t0 = time.perf_counter()
    if "base" not in old_rows:
        out["rows"]["base"] = [run_batched(_Zero(), interface, scen)]
        out["seconds"]["base"] = round(time.perf_counter() - t0, 1)
    blocking = by_tier.get("blocking", [])
    if references and blocking and "planned" not in old_rows:
        for method in THESIS_METHODS:
            t0 = time.perf_counter()
            kw = {**interface, "avoidance": method, "plant": "analytic"}
            out["rows"][method] = [[run_single(_Zero(), kw, s) for s in blocking]]
            out["seconds"][method] = round(time.perf_counter() - t0, 1)
            say(f"{method}: {sum(r['success'] for r in out['rows'][method][0])}/{len(blocking)}")
        t0 = time.perf_counter()
        planned = PlannedSelfMotionPolicy()
        rows = []
        for s in blocking:
            kw = {**_self_motion_kwargs(s), "plant": "analytic"}
            rows.append(run_single(planned, kw, s))
        out["rows"]["planned"] = [rows]
        out["seconds"]["planned"] = round(time.perf_counter() - t0, 1)
        say(f"planned: {sum(r['success'] for r in rows)}/{len(blocking)}")
    groups_all = [g for g in out["rows"] if g not in ("base", "planned", *THESIS_METHODS)]
    out["summary"] = summarise(out["rows"], by_tier, names, groups_all)
    return out


def _success_matrix(rows_by_run: Sequence[Sequence[Mapping[str, Any]]], wanted: Sequence[str]) -> np.ndarray:
    index = [{r["scenario"]: r for r in run} for run in rows_by_run]
    return np.array([[float(ix[n]["success"]) for n in wanted] for ix in index])


def summarise(
    rows: Mapping[str, Any], by_tier: Mapping[str, Sequence[Any]], names: Sequence[str],
    groups: Sequence[str],
) -> dict[str, Any]:
    """Success rates per tier, paired differences on ``blocking`` and tracking ratios."""
    summ: dict[str, Any] = {"success_rate": {}, "blocking_vs": {}, "tracking": {}}
    for who, runs in rows.items():
        have = {r["scenario"] for r in runs[0]}
        summ["success_rate"][who] = {
            t: float(_success_matrix(runs, [s.name for s in v]).mean())
            for t, v in by_tier.items() if all(s.name in have for s in v)
        }
    blk = [s.name for s in by_tier.get("blocking", [])]
    base_rows = {r["scenario"]: r for r in rows["base"][0]}
    for g in groups:
        agent = _success_matrix(rows[g], blk) if blk else None
        if agent is not None:
            summ["blocking_vs"][g] = {"success_rate": _ci(agent)}
            for ref in ("base", *THESIS_METHODS, "planned"):
                if ref not in rows:
                    continue
                r = _success_matrix(rows[ref], blk)[0]
                diff = agent - r[None, :] if ref != "planned" else r[None, :] - agent
                key = f"planned - {g}" if ref == "planned" else f"{g} - {ref}"
                summ["blocking_vs"][g][key] = _ci(diff)
        ratios = []
        for run in rows[g]:
            for r in run:
                b = base_rows[r["scenario"]]
                if b["success"] and b["max_pos_err_m"] > 0:
                    ratios.append(r["max_pos_err_m"] / b["max_pos_err_m"])
        ratios_a = np.asarray(ratios)
        summ["tracking"][g] = {
            "cells": int(ratios_a.size),
            "within_1.1": float(np.mean(ratios_a <= TRACKING_RATIO)) if ratios_a.size else None,
            "median_ratio": float(np.median(ratios_a)) if ratios_a.size else None,
            "max_ratio": float(np.max(ratios_a)) if ratios_a.size else None,
        }
    return summ


def format_summary(summ: Mapping[str, Any]) -> str:
    lines = ["success rate per tier (position task):"]
    for who, per in summ["success_rate"].items():
        lines.append(f"  {who:22s} " + "  ".join(f"{t} {v:.2f}" for t, v in per.items()))
    lines.append("blocking tier, mean [95% CI] (stratified bootstrap over seeds x scenarios):")
    for g, d in summ["blocking_vs"].items():
        for k, v in d.items():
            star = " *" if v["lo"] > 0 or v["hi"] < 0 else ""
            lines.append(f"  {g:10s} {k:34s} {v['mean']:+.3f} [{v['lo']:+.3f}, {v['hi']:+.3f}]{star}")
    lines.append("tracking (cells where the base controller succeeds; agent / base max position error):")
    for g, d in summ["tracking"].items():
        lines.append(f"  {g:10s} cells {d['cells']}, within {TRACKING_RATIO}: {d['within_1.1']}, "
                     f"median {d['median_ratio']}, max {d['max_ratio']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m agents.acceptance", description=__doc__.split("\n")[0])
    ap.add_argument("--group", action="append", metavar="NAME=DIR[,DIR...]", required=True,
                    help="a group of checkpoints (one per training seed), e.g. sac=agents/checkpoints/sac_redundant_s0,...")
    ap.add_argument("--tiers", default=None, help="comma-separated tiers (default: all of the set)")
    ap.add_argument("--no-references", action="store_true", help="skip the thesis methods and the planned reference")
    ap.add_argument("--json", type=Path, default=None, help="write the rows and the summary here")
    ap.add_argument("--reuse", type=Path, default=None, metavar="JSON",
                    help="take the rows of a previous --json run (same scenario set) instead of running them")
    args = ap.parse_args(argv)
    groups: dict[str, list[str]] = {}
    for item in args.group:
        name, sep, dirs = item.partition("=")
        if not sep or not name or not dirs:
            print(f"error: --group expects NAME=DIR[,DIR...], got {item!r}", file=sys.stderr)
            return 2
        groups[name] = [d for d in dirs.split(",") if d]
    import torch

    torch.set_num_threads(1)
    reuse = None
    if args.reuse is not None:
        if args.reuse.stat().st_size > 64 << 20:
            print(f"error: --reuse {args.reuse} is larger than 64 MiB", file=sys.stderr)
            return 2
        reuse = json.loads(args.reuse.read_text())
    res = acceptance(groups, tiers=None if args.tiers is None else args.tiers.split(","),
                     references=not args.no_references, reuse=reuse,
                     log=lambda m: print(m, file=sys.stderr, flush=True))
    print(format_summary(res["summary"]))
    print(f"seconds: {res['seconds']}")
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
