"""``python -m leaderboard.acceptance``: the learned agents on the held-out tiers (issue 14 item 3).

On a version-2 scenario set (default ``leaderboard/scenarios_v2.json``; ``--scenarios`` a
retraining's fresh verdict draw, :mod:`leaderboard.verdict_set`; loaded and verified by
:func:`leaderboard.tiers.load_tier_set`), position task, the tiers of :data:`ACCEPTANCE_TIERS`
the set has for it (``nominal``, ``near``, ``mismatch``, ``blocking``, ``random_trajectory``,
``moving_obstacle``: every tier the set had before ``moving_blocking``, which ``--tiers``
names), through the public env API:

* the learned agents (one checkpoint per training seed, grouped by algorithm) and the base
  controller (``smc_mdi1``, zero self-motion) in the agents' own interface (their
  ``config.json`` ``env_kwargs``), on ``gym.make_vec``'s batched env (analytic plant, one
  env per scenario; reset options of the scenario per env);
* the thesis avoidance methods (``repulsive_forces``, ``repulsive_torques``,
  ``repulsive_velocity``, in the same self-motion stack and the same interface as the
  agents, zero learned action) and ``reference/planned_self_motion`` on the tiers of
  :data:`REFERENCE_TIERS`, single env (``leaderboard.planner.verify_plan``), same plant:
  on ``blocking`` the planner's proof replay
  (:class:`leaderboard.planned.PlannedSelfMotionPolicy`, in the interface its proofs were
  verified in), on ``moving_obstacle`` (no proof: the planner optimises against a fixed
  sphere) a zero self-motion, as the leaderboard's reference does there.

A moving scenario runs in an env with ``moving_obstacle=True`` (the batched env: reset
option ``obstacle_path``; the single env: the path as a one-entry ``scenario_pool``); a
group whose interface has no ``moving_obstacle=True`` (the session-3 agents, which do not
observe the obstacle velocity) is not run on that tier. In an env with
``moving_obstacle=True`` a static scenario is a path at rest (the same episode).

**Success** of an episode (:func:`success`, the proofs' criterion,
``leaderboard.planner.verify_plan``): it reaches the horizon (no termination), the capsule
clearance of links 2-3 stays > 0 at every inner step, the tool position error stays within
``planner.TASK_BOUND`` (5 mm), and max |tau| / limit < 1.

Statistics: success rate per tier; on each tier of :data:`REFERENCE_TIERS` and on both
pooled, the paired difference agent - reference per scenario (agent seeds x scenarios,
minus the reference's success on that scenario), mean and 95 % CI by rliable's stratified
bootstrap (:func:`puma_gym.stats.stratified_bootstrap`, seeds resampled within scenarios,
scenarios resampled); the gap to the planned reference the same way; tracking: the agent's
max position error over the base controller's, per (seed, scenario) cell where the base
controller succeeds (criterion: every cell within :data:`TRACKING_RATIO`).

**Verdict** (:func:`verdict`, the issue's acceptance, stated before the evaluation): a
group passes if on *each* tier of :data:`REFERENCE_TIERS` the 95 % CI of its paired
difference to the base controller and to every thesis method lies above zero, and its
tracking ratio is within :data:`TRACKING_RATIO` in every cell where the base controller
succeeds.

The analytic plant is used because the shared 2-core machine runs a MuJoCo episode in 3-16 s
(the proofs were verified on MuJoCo; on the analytic plant the planned replay passes 8 of
the 9 position-task blocking proofs in the session-5 run: on ``blocking-position-07`` a
torque reaches its limit, max |tau| / limit = 1.0). This module imports ``leaderboard`` (the tier set and the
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

from puma_gym.task.trajectory import trajectory_from_dict

__all__ = [
    "PriorOnly", "THESIS_METHODS", "REFERENCE_TIERS", "ACCEPTANCE_TIERS", "success", "run_batched", "run_single", "acceptance",
    "summarise", "verdict", "main",
]

THESIS_METHODS: tuple[str, ...] = ("repulsive_forces", "repulsive_torques", "repulsive_velocity")
REFERENCE_TIERS: tuple[str, ...] = ("blocking", "moving_obstacle")
"""The tiers the thesis methods and the planned reference are run on, and the acceptance's
(the session-4 statement; ``--verdict-tiers`` names others, e.g. the session-6 statement
``blocking,moving_blocking``: docs/notes/agents_results.md, section 0.4)."""
ACCEPTANCE_TIERS: tuple[str, ...] = (
    "nominal", "near", "mismatch", "blocking", "random_trajectory", "moving_obstacle",
)
"""The tiers run by default (every tier of the set before ``moving_blocking``): a tier added
to the set later does not join the acceptance silently."""
POOLED = "+".join(REFERENCE_TIERS)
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
    """The reset options of a tier scenario (its obstacle, static or moving, payload and
    mismatch)."""
    kw = scen.env_kwargs("smc_mdi1")
    opts: dict[str, Any] = {"payload": float(kw["payload"]), "mismatch": float(kw["mismatch"])}
    if getattr(scen, "obstacle_path", None) is not None:
        opts["obstacle_path"] = dict(scen.obstacle_path)
    else:
        opts["obstacle_centre"] = list(kw["obstacle_centre"])
        opts["obstacle_radius"] = float(kw["obstacle_radius"])
    return opts


def _make_kwargs(scen: Any) -> dict[str, Any]:
    """The scenario as ``gym.make`` kwargs of the single env (a moving obstacle as a
    one-entry ``scenario_pool``, with ``moving_obstacle=True``; a scenario's own tool path
    as ``trajectory``)."""
    opts = _options(scen)
    path = opts.pop("obstacle_path", None)
    if path is not None:
        opts.update(moving_obstacle=True, scenario_pool=[{"obstacle_path": path}])
    if getattr(scen, "trajectory", None) is not None:  # its own tool path (random_trajectory)
        opts["trajectory"] = trajectory_from_dict(scen.trajectory)
    return opts


def runnable(env_kwargs: Mapping[str, Any], scen: Any) -> bool:
    """Whether an interface can run the scenario (a moving one needs ``moving_obstacle=True``)."""
    return getattr(scen, "obstacle_path", None) is None or env_kwargs.get("moving_obstacle") is True


def run_batched(
    policy: Any, env_kwargs: Mapping[str, Any], scenarios: Sequence[Any],
    options: Sequence[Mapping[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """One deterministic episode of ``policy`` per scenario, all at once in
    ``gym.make_vec("Puma560Avoid-v0", num_envs=len(scenarios), plant="analytic", **env_kwargs)``
    (env i reset with scenario i's options, or with ``options[i]``: reset options such as
    a training-pool entry's; the scenarios then only need a ``name``); one row per scenario."""
    import gymnasium as gym

    import puma_gym  # noqa: F401 - registers the ids
    from puma_gym.robot.params import TORQUE_LIMITS

    n = len(scenarios)
    # A scenario's own tool path (random_trajectory) is an env kwarg, not a reset option:
    # one vec env per path, never the scenario on the thesis path.
    paths = [json.dumps(getattr(sc, "trajectory", None), sort_keys=True) for sc in scenarios]
    if len(set(paths)) > 1:
        rows: list[dict[str, Any]] = [{} for _ in scenarios]
        for path in dict.fromkeys(paths):
            idx = [i for i, p in enumerate(paths) if p == path]
            sub = run_batched(policy, env_kwargs, [scenarios[i] for i in idx],
                              None if options is None else [options[i] for i in idx])
            for i, row in zip(idx, sub, strict=True):
                rows[i] = row
        return rows
    kw = {k: v for k, v in dict(env_kwargs).items() if k != "plant"}
    if getattr(scenarios[0], "trajectory", None) is not None:
        kw["trajectory"] = trajectory_from_dict(scenarios[0].trajectory)
    env = gym.make_vec("Puma560Avoid-v0", num_envs=n, plant="analytic", **kw)
    base = env.unwrapped if hasattr(env, "unwrapped") else env
    obs, _ = base.reset(seed=0)
    for i, sc in enumerate(scenarios):
        mask = np.zeros(n, dtype=bool)
        mask[i] = True
        opts = dict(options[i]) if options is not None else _options(sc)
        o, _ = base.reset(options={**opts, "reset_mask": mask})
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

    kw = {**dict(env_kwargs), **_make_kwargs(scen)}
    v = planner.verify_plan(kw, policy)
    return _row(scen.name, v.termination, v.min_clearance, v.max_position_error,
                v.max_torque_ratio, v.t_end)


class PriorOnly:
    """The scripted prior of a gate alone: what a prior-plus-residual agent behind ``gate`` (an
    :class:`agents.gate.ForesightGate` with ``prior_gain``) sends with a zero residual,
    ``g * clip(prior, -1, 1)`` (:func:`agents.gate.gate_action`), in the agents' interface
    (``env_kwargs``: :data:`puma_gym.SELF_MOTION_INTERFACE`, the position task, the obstacle
    velocity observed). The row that says what the learned residual adds to its prior."""

    def __init__(self, gate: Any) -> None:
        import puma_gym
        from agents.gate import ForesightGate

        if not isinstance(gate, ForesightGate) or not gate.prior_gain:
            raise ValueError("a prior row needs a foresight gate with prior_gain > 0, got "
                             f"{getattr(gate, 'to_dict', lambda: gate)()!r}")
        if gate.task != TASK:
            raise ValueError(f"a prior row's gate task must be {TASK!r}, got {gate.task!r}")
        self.gate = gate
        self.env_kwargs: dict[str, Any] = {"action_mode": "self_motion",
                                           **puma_gym.SELF_MOTION_INTERFACE,
                                           "task": TASK, "moving_obstacle": True}
        if gate.self_motion_scale != self.env_kwargs["self_motion_scale"]:
            raise ValueError(f"a prior row's gate self_motion_scale must be the interface's "
                             f"{self.env_kwargs['self_motion_scale']}, got {gate.self_motion_scale}")

    def __repr__(self) -> str:
        return f"PriorOnly(prior_gain={self.gate.prior_gain:g})"

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True):
        from agents.gate import gate_action

        o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        return gate_action(self.gate, o, np.zeros((len(o), 6))), state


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
    groups: Mapping[str, Sequence[str | Path | PriorOnly]],
    *,
    tiers: Sequence[str] | None = None,
    scenario_file: str | Path | None = None,
    references: bool = True,
    reuse: Mapping[str, Any] | None = None,
    log: Any = None,
    verdict_tiers: Sequence[str] = REFERENCE_TIERS,
) -> dict[str, Any]:
    """The acceptance statistics (module docstring). ``groups``: name -> checkpoint folders
    (one per training seed); ``tiers``: the tiers to run (default :data:`ACCEPTANCE_TIERS`,
    those the set has for the position task); ``reuse``: a previous result of this function on the same scenario
    set, whose rows (base controller, references, groups) are taken instead of being run
    again when they cover the scenarios needed (its scenario-set hash must match);
    ``verdict_tiers``: the tiers of the references and the verdict (each must be run)."""
    from agents.loading import load_agent
    from leaderboard.planned import PlannedSelfMotionPolicy
    from leaderboard.tiers import _self_motion_kwargs, load_tier_set

    say = log or (lambda *_: None)
    ts = load_tier_set(scenario_file)
    wanted = ACCEPTANCE_TIERS if tiers is None else tuple(tiers)
    if not verdict_tiers or len(set(verdict_tiers)) != len(verdict_tiers):
        raise ValueError(f"verdict tiers must name at least one tier, each once, got "
                         f"{list(verdict_tiers)}")
    missing = [t for t in verdict_tiers if t not in wanted]
    if missing:
        raise ValueError(f"verdict tiers {missing} are not among the tiers run {list(wanted)}")
    scen = [s for s in ts.scenarios if s.task == TASK and s.tier in wanted]
    by_tier: dict[str, list[Any]] = {}
    for s in scen:
        by_tier.setdefault(s.tier, []).append(s)
    names = [s.name for s in scen]
    out: dict[str, Any] = {"scenario_set_sha256": ts.sha256 if hasattr(ts, "sha256") else None,
                           "plant": "analytic", "tiers": {t: [s.name for s in v] for t, v in by_tier.items()},
                           "rows": {}, "seconds": {}, "interfaces": {}}
    old_rows: dict[str, Any] = {}
    if reuse is not None:
        if reuse.get("scenario_set_sha256") != out["scenario_set_sha256"]:
            raise ValueError("reuse: the previous result is of another scenario set")
        old_rows = dict(reuse["rows"])
        out["rows"].update(old_rows)
        out["seconds"].update(reuse.get("seconds", {}))
        out["interfaces"].update(reuse.get("interfaces", {}))

    def covered(who: str, wanted: Sequence[Any]) -> bool:
        have = {r["scenario"] for r in old_rows.get(who, [[]])[0]}
        return who in old_rows and all(s.name in have for s in wanted)

    interface: dict[str, Any] | None = None
    for group, paths in groups.items():
        kept = old_rows.get(group)
        if kept is not None and len(kept) == len(paths) and group in out["interfaces"]:
            kw = dict(out["interfaces"][group])
            if covered(group, [s for s in scen if runnable(kw, s)]):  # taken from reuse
                if interface is None or (kw.get("moving_obstacle") is True
                                         and interface.get("moving_obstacle") is not True):
                    interface = kw
                continue
        t0 = time.perf_counter()
        rows = []
        for p in paths:  # a checkpoint folder, or a loaded policy (PriorOnly)
            agent = p if isinstance(p, PriorOnly) else load_agent(p, task=TASK)
            kw = dict(agent.env_kwargs)
            if interface is None or (kw.get("moving_obstacle") is True
                                     and interface.get("moving_obstacle") is not True):
                interface = dict(kw)
            out["interfaces"][group] = kw
            sub = [s for s in scen if runnable(kw, s)]
            rows.append(run_batched(agent, kw, sub))
            say(f"{group} {p}: {sum(r['success'] for r in rows[-1])}/{len(sub)} succeed")
        out["rows"][group] = rows
        out["seconds"][group] = round(time.perf_counter() - t0, 1)
    if interface is None:
        interface = dict(out["interfaces"].get("base") or {})
        if not interface:
            raise ValueError("groups must name at least one checkpoint")
    t0 = time.perf_counter()
    base_scen = [s for s in scen if runnable(interface, s)]
    if not covered("base", base_scen):
        out["rows"]["base"] = [run_batched(_Zero(), interface, base_scen)]
        out["seconds"]["base"] = round(time.perf_counter() - t0, 1)
        out["interfaces"]["base"] = interface
    ref_scen = [s for t in verdict_tiers for s in by_tier.get(t, []) if runnable(interface, s)]
    if references and ref_scen:
        for method in THESIS_METHODS:
            if covered(method, ref_scen):
                continue
            t0 = time.perf_counter()
            kw = {**interface, "avoidance": method, "plant": "analytic"}
            out["rows"][method] = [[run_single(_Zero(), kw, s) for s in ref_scen]]
            out["seconds"][method] = round(time.perf_counter() - t0, 1)
            say(f"{method}: {sum(r['success'] for r in out['rows'][method][0])}/{len(ref_scen)}")
        if not covered("planned", ref_scen):
            t0 = time.perf_counter()
            planned = PlannedSelfMotionPolicy(ts.plan_file)  # the set's own proofs
            prows: list[dict[str, Any]] = []
            for s in ref_scen:  # the proof's replay; no proof (moving): zero self-motion
                kw = {**_self_motion_kwargs(s), "plant": "analytic"}
                if s.proof:  # blocking, moving_blocking
                    prows.append(run_single(planned, kw, s))
                else:
                    prows.append(run_single(_Zero(), kw, s))
            out["rows"]["planned"] = [prows]
            out["seconds"]["planned"] = round(time.perf_counter() - t0, 1)
            say(f"planned: {sum(r['success'] for r in prows)}/{len(ref_scen)}")
    groups_all = [g for g in out["rows"] if g not in ("base", "planned", *THESIS_METHODS)]
    out["verdict_tiers"] = list(verdict_tiers)
    out["summary"] = summarise(out["rows"], by_tier, names, groups_all, verdict_tiers)
    return out


def _success_matrix(rows_by_run: Sequence[Sequence[Mapping[str, Any]]], wanted: Sequence[str]) -> np.ndarray:
    index = [{r["scenario"]: r for r in run} for run in rows_by_run]
    return np.array([[float(ix[n]["success"]) for n in wanted] for ix in index])


def _paired(rows: Mapping[str, Any], g: str, wanted: Sequence[str]) -> dict[str, Any]:
    """Group ``g``'s success rate and paired differences to each reference on the
    scenarios ``wanted`` (mean and CI; module docstring)."""
    agent = _success_matrix(rows[g], wanted)
    res: dict[str, Any] = {"scenarios": len(wanted), "success_rate": _ci(agent)}
    for ref in ("base", *THESIS_METHODS, "planned"):
        if ref not in rows or not _covers(rows[ref], wanted):
            continue
        r = _success_matrix(rows[ref], wanted)[0]
        diff = agent - r[None, :] if ref != "planned" else r[None, :] - agent
        key = f"planned - {g}" if ref == "planned" else f"{g} - {ref}"
        res[key] = _ci(diff)
    return res


def _covers(runs: Sequence[Sequence[Mapping[str, Any]]], wanted: Sequence[str]) -> bool:
    return all({r["scenario"] for r in run} >= set(wanted) for run in runs)


def summarise(
    rows: Mapping[str, Any], by_tier: Mapping[str, Sequence[Any]], names: Sequence[str],
    groups: Sequence[str],
    verdict_tiers: Sequence[str] = REFERENCE_TIERS,
) -> dict[str, Any]:
    """Success rates per tier; paired differences per tier of ``verdict_tiers`` and on
    them pooled (``vs[tier][group]``; ``blocking_vs`` = ``vs["blocking"]``); tracking ratios
    (all cells where the base controller succeeds, and per tier); :func:`verdict`."""
    summ: dict[str, Any] = {"success_rate": {}, "vs": {}, "tracking": {}}
    for who, runs in rows.items():
        summ["success_rate"][who] = {
            t: float(_success_matrix(runs, [s.name for s in v]).mean())
            for t, v in by_tier.items() if _covers(runs, [s.name for s in v])
        }
    sets = {t: [s.name for s in by_tier[t]] for t in verdict_tiers if by_tier.get(t)}
    if len(sets) > 1:
        sets["+".join(verdict_tiers)] = [n for t in verdict_tiers for n in sets.get(t, [])]
    for tier, wanted in sets.items():
        summ["vs"][tier] = {g: _paired(rows, g, wanted) for g in groups if _covers(rows[g], wanted)}
    summ["blocking_vs"] = summ["vs"].get("blocking", {})
    base_rows = {r["scenario"]: r for r in rows["base"][0]}
    tier_of = {s.name: t for t, v in by_tier.items() for s in v}
    for g in groups:
        ratios: list[float] = []
        per_tier: dict[str, list[float]] = {}
        for run in rows[g]:
            for r in run:
                b = base_rows.get(r["scenario"])
                if b is not None and b["success"] and b["max_pos_err_m"] > 0:
                    x = r["max_pos_err_m"] / b["max_pos_err_m"]
                    ratios.append(x)
                    per_tier.setdefault(tier_of.get(r["scenario"], "?"), []).append(x)
        summ["tracking"][g] = {**_ratio_stats(ratios),
                               "per_tier": {t: _ratio_stats(v) for t, v in per_tier.items()}}
    summ["verdict"] = {g: verdict(summ, g, verdict_tiers) for g in groups}
    return summ


def _ratio_stats(ratios: Sequence[float]) -> dict[str, Any]:
    a = np.asarray(ratios, dtype=np.float64)
    return {
        "cells": int(a.size),
        "within_1.1": float(np.mean(a <= TRACKING_RATIO)) if a.size else None,
        "median_ratio": float(np.median(a)) if a.size else None,
        "mean_ratio": float(np.mean(a)) if a.size else None,
        "max_ratio": float(np.max(a)) if a.size else None,
    }


def verdict(
    summ: Mapping[str, Any], g: str, verdict_tiers: Sequence[str] = REFERENCE_TIERS
) -> dict[str, Any]:
    """The acceptance of group ``g`` (module docstring): per tier of ``verdict_tiers``
    whether every paired-difference CI to the base controller and the thesis methods is above
    zero (and which are not), the tracking criterion, and ``pass`` (None if a tier or a
    reference is missing)."""
    out: dict[str, Any] = {"tiers": {}}
    complete = True
    ok = True
    for tier in verdict_tiers:
        d = summ["vs"].get(tier, {}).get(g)
        refs = [f"{g} - {r}" for r in ("base", *THESIS_METHODS)]
        if d is None or any(k not in d for k in refs):
            complete = False
            out["tiers"][tier] = None
            continue
        failing = [k.split(" - ", 1)[1] for k in refs if not d[k]["lo"] > 0.0]
        out["tiers"][tier] = {"ci_above_zero": not failing, "not_above_zero": failing}
        ok = ok and not failing
    tr = summ["tracking"].get(g, {})
    tracking_ok = None if not tr.get("cells") else bool(tr["max_ratio"] <= TRACKING_RATIO)
    out["tracking_within"] = tracking_ok
    if tracking_ok is None:
        complete = False
    out["pass"] = (ok and bool(tracking_ok)) if complete else None
    return out


def format_summary(summ: Mapping[str, Any]) -> str:
    lines = ["success rate per tier (position task):"]
    for who, per in summ["success_rate"].items():
        lines.append(f"  {who:22s} " + "  ".join(f"{t} {v:.2f}" for t, v in per.items()))
    for tier, per_group in summ["vs"].items():
        lines.append(f"{tier}, mean [95% CI] (stratified bootstrap over seeds x scenarios):")
        for g, d in per_group.items():
            for k, v in d.items():
                if not isinstance(v, dict):
                    continue
                star = " *" if v["lo"] > 0 or v["hi"] < 0 else ""
                lines.append(f"  {g:10s} {k:34s} {v['mean']:+.3f} [{v['lo']:+.3f}, {v['hi']:+.3f}]{star}")
    lines.append("tracking (cells where the base controller succeeds; agent / base max position error):")
    for g, d in summ["tracking"].items():
        lines.append(f"  {g:10s} cells {d['cells']}, within {TRACKING_RATIO}: {d['within_1.1']}, "
                     f"median {d['median_ratio']}, mean {d['mean_ratio']}, max {d['max_ratio']}")
        for t, x in d.get("per_tier", {}).items():
            lines.append(f"  {'':10s}   {t}: cells {x['cells']}, median {x['median_ratio']}, "
                         f"max {x['max_ratio']}")
    lines.append("verdict (each acceptance tier: every CI vs base and thesis methods > 0; tracking):")
    for g, v in summ.get("verdict", {}).items():
        lines.append(f"  {g:10s} pass {v['pass']}: {json.dumps(v['tiers'])}, tracking within "
                     f"{TRACKING_RATIO}: {v['tracking_within']}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m leaderboard.acceptance", description=__doc__.split("\n")[0])
    ap.add_argument("--group", action="append", metavar="NAME=DIR[,DIR...]", default=[],
                    help="a group of checkpoints (one per training seed), e.g. sac=agents/checkpoints/sac_redundant_s0,...")
    ap.add_argument("--prior", action="append", metavar="NAME=GATE", default=[],
                    help="a row of a foresight gate's scripted prior alone (zero residual), GATE "
                    "its action_gate mapping, e.g. 'prior={kind: foresight, open_m: 0.08, "
                    "full_m: 0.02, horizon_s: 1.5, samples: 31, prior_gain: 16.0}'")
    ap.add_argument("--tiers", default=None, help="comma-separated tiers (default: "
                    f"{','.join(ACCEPTANCE_TIERS)})")
    ap.add_argument("--verdict-tiers", default=",".join(REFERENCE_TIERS),
                    help="comma-separated tiers of the references and the verdict, among those "
                    f"run (default: {','.join(REFERENCE_TIERS)})")
    ap.add_argument("--scenarios", type=Path, default=None, metavar="FILE",
                    help="the scenario set (default: leaderboard/scenarios_v2.json; a retraining's "
                    "fresh verdict draw: leaderboard/verdict/verdict_v<N>.json, "
                    "leaderboard.verdict_set)")
    ap.add_argument("--no-references", action="store_true", help="skip the thesis methods and the planned reference")
    ap.add_argument("--json", type=Path, default=None, help="write the rows and the summary here")
    ap.add_argument("--reuse", type=Path, default=None, metavar="JSON",
                    help="take the rows of a previous --json run (same scenario set) instead of running them")
    args = ap.parse_args(argv)
    groups: dict[str, list[Any]] = {}
    for item in args.group:
        name, sep, dirs = item.partition("=")
        if not sep or not name or not dirs:
            print(f"error: --group expects NAME=DIR[,DIR...], got {item!r}", file=sys.stderr)
            return 2
        groups[name] = [d for d in dirs.split(",") if d]
    for item in args.prior:
        name, sep, raw = item.partition("=")
        try:
            import yaml

            from agents.gate import gate_from_dict

            if not sep or not name or name in groups:
                raise ValueError("expects a new NAME=GATE")
            spec = yaml.safe_load(raw)
            if not isinstance(spec, dict):
                raise ValueError(f"GATE must be a mapping, got {spec!r:.60}")
            groups[name] = [PriorOnly(gate_from_dict({"task": TASK, **spec}))]
        except (ValueError, TypeError, yaml.YAMLError) as exc:
            print(f"error: --prior {item!r}: {exc}", file=sys.stderr)
            return 2
    if not groups:
        print("error: give at least one --group or --prior", file=sys.stderr)
        return 2
    import torch

    torch.set_num_threads(1)
    reuse = None
    if args.reuse is not None:
        if args.reuse.stat().st_size > 64 << 20:
            print(f"error: --reuse {args.reuse} is larger than 64 MiB", file=sys.stderr)
            return 2
        reuse = json.loads(args.reuse.read_text())
    try:
        res = acceptance(groups, tiers=None if args.tiers is None else args.tiers.split(","),
                         scenario_file=args.scenarios,
                         references=not args.no_references, reuse=reuse,
                         log=lambda m: print(m, file=sys.stderr, flush=True),
                         verdict_tiers=[t for t in args.verdict_tiers.split(",") if t])
    except ValueError as exc:  # TierFileError included
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_summary(res["summary"]))
    print(f"seconds: {res['seconds']}")
    if args.json is not None:
        args.json.write_text(json.dumps(res, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
