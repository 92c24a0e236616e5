"""``python -m leaderboard`` (``make leaderboard``): evaluate every agent, publish the results.

See ``python -m leaderboard --help`` (it lists the agents, scenarios and options).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import puma_gym
from leaderboard import lock, runner
from leaderboard.cells import ENV_ID, PLANTS, Cell, env_ready
from leaderboard.plans import DEFAULT_PLAN, PLANS, plan_agents
from leaderboard.registry import AgentError, all_agents, resolve_agents, validate_agent
from leaderboard.runner import (
    CSV_NAME,
    DEFAULT_EVALUATOR,
    JSON_NAME,
    ResumeError,
    RunConfig,
    plan_cells,
    provenance_base,
    run_cells,
)
from leaderboard.scenarios import ScenarioFileError, load_scenarios, select_scenarios
from puma_gym import provenance

PUBLISHED = Path(__file__).with_name("LEADERBOARD.md")
DEFAULT_SEEDS = "0,1,2"
QUICK_SEEDS = "0,1"
DEFAULT_SCENARIOS = "all"
QUICK_SCENARIOS = "thesis"
DEFAULT_REPS = 2000
QUICK_REPS = 200
MIN_REPS = 1
BATCH_SIZE = 64
"""Default ``--batch`` of plan ``tiers``."""


class UsageError(ValueError):
    """Bad command-line input (reported as ``error: ...``, exit status 2)."""


def _epilog() -> str:
    lines = [
        "agents (--agent NAME, a shell pattern such as 'smc_mdi1/*', a path to an SB3 .zip"
        " (with --agent-env ID if it has no config.json), or module:attr):"
    ]
    try:
        agents = all_agents()
        baselines = [a for a in agents if a.kind == "baseline"]
        controllers = list(dict.fromkeys(a.controller for a in baselines))
        avoidances = list(dict.fromkeys(a.avoidance for a in baselines))
        lines.append(f"  <controller>/<avoidance>: {len(baselines)} thesis baselines")
        lines.append(f"    controllers: {', '.join(controllers)}")
        lines.append(f"    avoidance:   {', '.join(avoidances)}")
        for a in agents:
            if a.kind != "baseline":
                lines.append(f"  {a.name}: {a.description}")
        if not any(a.kind == "sb3" for a in agents):
            lines.append(
                "  learned/<name>: each agents/checkpoints/<name>/ (model.zip + config.json); "
                "none shipped yet"
            )
    except Exception as exc:  # noqa: BLE001 - help must always print
        lines.append(f"  (cannot list agents: {exc})")
    lines.append("")
    lines.append(
        "plans (--plan NAME: each part pairs agents with the scenarios of their task; "
        f"`make leaderboard` = --plan {DEFAULT_PLAN} --publish):"
    )
    for name, parts in PLANS.items():
        lines.append(f"  {name}:")
        for part in parts:
            lines.append(
                f"    {part.name:12s} scenarios {part.scenarios}: {part.description} "
                f"({', '.join(part.agents) if len(part.agents) < 5 else str(len(part.agents)) + ' patterns'})"
            )
    lines.append("")
    lines.append(
        "scenarios (--scenarios all | nominal | eval | names or patterns, comma-separated):"
    )
    try:
        ss = load_scenarios()
        for s in ss.scenarios:
            lines.append(f"  {s.name:22s} [{s.group}] {s.description}")
        lines.append(f"  scenario set sha256 {ss.sha256}")
    except Exception as exc:  # noqa: BLE001
        lines.append(f"  (cannot load the scenario file: {exc})")
    lines.append("")
    lines.append(
        "outputs in --out: leaderboard.csv (one row per cell), leaderboard.json (provenance), "
        "summary.csv (per agent), summary_self_motion.csv (self-motion agents on the position "
        "task), LEADERBOARD.md, index.html, figures/*.png, traces/*.csv.gz; .leaderboard.lock "
        "while a run writes (one run per folder: a second one exits with status 2)"
    )
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m leaderboard",
        description="Evaluate every agent of the puma-gym benchmark on the scenario set and "
        "publish the leaderboard (CSV, provenance JSON, Markdown, figures, HTML page).",
        epilog=_epilog(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument(
        "--quick",
        action="store_true",
        help=f"smoke run: short episodes, scenarios '{QUICK_SCENARIOS}', seeds {QUICK_SEEDS}",
    )
    ap.add_argument(
        "--agent",
        action="append",
        metavar="AGENT",
        help="agent to evaluate (repeatable; default: every registered and shipped agent)",
    )
    ap.add_argument(
        "--agent-env",
        metavar="ID",
        default=None,
        help="the env a model file given with --agent was trained for, one of "
        f"{', '.join(puma_gym.ENV_IDS)}: required for a model.zip without a config.json "
        "(the env decides torque policy or self-motion residual; nothing is guessed from the "
        "observation size); the model's spaces must be that env's; a config.json's env_id "
        "wins and a different --agent-env is an error",
    )
    ap.add_argument(
        "--scenarios",
        metavar="SEL",
        help=f"scenario selection (default: {DEFAULT_SCENARIOS}; --quick: {QUICK_SCENARIOS})",
    )
    ap.add_argument(
        "--plan",
        choices=sorted(PLANS),
        default=None,
        help="a named evaluation plan instead of --scenarios: each part runs its agents on its "
        f"scenarios (see below; `make leaderboard` uses {DEFAULT_PLAN!r}); --agent then "
        "restricts the plan to those agents",
    )
    ap.add_argument(
        "--plant", choices=PLANTS, default="mujoco", help="plant backend of every scenario"
    )
    ap.add_argument(
        "--seeds",
        metavar="LIST",
        help=f"seeds, e.g. 0,1,2 or 0-4 (default {DEFAULT_SEEDS}; --quick {QUICK_SEEDS}); "
        "deterministic agents use the first one",
    )
    ap.add_argument(
        "--jobs",
        "-j",
        type=int,
        default=os.cpu_count() or 1,
        metavar="N",
        help="parallel worker processes (default: the number of CPUs)",
    )
    ap.add_argument(
        "--executor",
        choices=("process", "ray"),
        default="process",
        help="local process pool (default) or Ray tasks",
    )
    ap.add_argument(
        "--ray-address",
        metavar="ADDR",
        default=None,
        help="Ray cluster to join (default: start a local Ray instance)",
    )
    ap.add_argument(
        "--out",
        type=Path,
        default=Path("results"),
        metavar="DIR",
        help="results folder (default results/)",
    )
    ap.add_argument(
        "--resume",
        action="store_true",
        help="keep the cells already in DIR/leaderboard.csv, run the rest (every kept row "
        "is verified: a cell of the plan or of a recorded run, its checksum and trace file)",
    )
    ap.add_argument(
        "--retry-failed", action="store_true", help="with --resume, run failed cells again"
    )
    ap.add_argument(
        "--scenario-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="another scenario file (verified against the hash it records)",
    )
    ap.add_argument(
        "--traces",
        choices=("nominal", "all", "none"),
        default="nominal",
        help="which cells save per-step traces (default: the nominal scenarios)",
    )
    ap.add_argument(
        "--reps",
        type=int,
        default=None,
        metavar="N",
        help=f"bootstrap resamples (default {DEFAULT_REPS}; --quick {QUICK_REPS})",
    )
    ap.add_argument(
        "--publish",
        action="store_true",
        help=f"also write the published copy {PUBLISHED.relative_to(PUBLISHED.parents[1])}",
    )
    ap.add_argument(
        "--no-figures", action="store_true", help="skip the PNG figures (tables only, faster)"
    )
    ap.add_argument(
        "--batch",
        type=int,
        default=None,
        metavar="N",
        help="run up to N cells of one agent together in the batched compiled env (analytic "
        "plant; leaderboard/batched.py: what it cannot run goes to the single env); 0: off "
        f"(default: {BATCH_SIZE} with --plan tiers, else 0)",
    )
    ap.add_argument(
        "--list", action="store_true", help="list agents and scenarios in detail, then exit"
    )
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument(
        "--clips",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="render the page's clips (leaderboard.clips, ~1 min; default: on with --publish)",
    )
    ap.add_argument("--strict", action="store_true", help="exit with status 1 if any cell failed")
    ap.add_argument(
        "--evaluator",
        default=None,
        metavar="MODULE:FUNC",
        help=f"single-cell evaluation function (advanced; default {DEFAULT_EVALUATOR})",
    )
    return ap


def parse_seeds(text: str) -> list[int]:
    """``0,1,2`` or ``0-4`` (or a mix) -> a list of distinct non-negative seeds."""
    seeds: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        m = re.fullmatch(r"(\d+)-(\d+)", part)
        if m:
            seeds.extend(range(int(m[1]), int(m[2]) + 1))
        elif re.fullmatch(r"\d+", part):
            seeds.append(int(part))
        else:
            raise UsageError(
                f"--seeds must be non-negative integers such as 0,1,2 or 0-4, got {text!r}"
            )
    if not seeds:
        raise UsageError(f"--seeds selects no seed: {text!r}")
    return list(dict.fromkeys(seeds))


def _print_list() -> None:
    print("agents:")
    for a in all_agents():
        extra = f" path={a.path}" if a.path else ""
        stoch = " stochastic" if a.stochastic else ""
        print(
            f"  {a.name:40s} {a.kind:9s} {a.controller}/{a.avoidance} {a.action_mode}{stoch}{extra}"
        )
    ss = load_scenarios()
    print(f"\nscenarios ({ss.path}, sha256 {ss.sha256}):")
    for s in ss.scenarios:
        payload = "thesis" if s.payload is None else f"{s.payload:g} N"
        print(
            f"  {s.name:22s} {s.group:8s} task={s.task:13s} obstacle={list(s.obstacle_centre)} "
            f"payload={payload} mismatch={s.mismatch:g}"
        )


def check_out_dir(out: Path) -> None:
    """``--out`` must be a folder, or a path where one can be created (nothing is written)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder; give a results folder")
    parent = out
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise UsageError(f"--out {out}: {parent} is a file, so the folder cannot be created")
    if parent.exists() and not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out}: {parent} is not writable")


def check_evaluator(path: str) -> None:
    """``--evaluator`` must name an importable ``module:function``."""
    import importlib

    module_name, sep, attr = path.partition(":")
    if not sep or not module_name or not attr:
        raise UsageError(
            f"--evaluator must be MODULE:FUNCTION (e.g. {DEFAULT_EVALUATOR}), got {path!r}"
        )
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - any import failure is a bad --evaluator
        raise UsageError(
            f"--evaluator {path}: cannot import module {module_name!r} "
            f"({type(exc).__name__}: {exc}); the default is {DEFAULT_EVALUATOR}"
        ) from None
    fn: Any = module
    for part in attr.split("."):
        fn = getattr(fn, part, None)
        if fn is None:
            raise UsageError(f"--evaluator {path}: module {module_name!r} has no {attr!r}")
    if not callable(fn):
        raise UsageError(f"--evaluator {path}: {attr!r} is not a function (cell -> CellResult)")


def check_cells_against_env(cells: list[Cell], scenario_file: str) -> None:
    """Build (on the cheap analytic plant, never stepped) the env of every distinct scenario
    and agent configuration the cells use, so that a scenario the env refuses (obstacle in
    the arm's base or at its start posture, a payload the arm cannot hold, ...) is an error
    up front, naming the scenario and its field, instead of a failure of every cell."""
    import gymnasium as gym

    import puma_gym  # noqa: F401  (registers the env ids)

    def build(env_id: str, kwargs: dict[str, Any]) -> None:
        env = gym.make(env_id, disable_env_checker=True, **env_ready(kwargs))
        env.close()

    seen: set[str] = set()
    for c in cells:
        # the scenario alone, in torque mode (its own fields)
        kw = dict(c.scenario.env_kwargs(c.agent.controller), plant="analytic")
        key = json.dumps([ENV_ID, kw], sort_keys=True, default=str)
        if key not in seen:
            seen.add(key)
            try:
                build(ENV_ID, kw)
            except (ValueError, TypeError, gym.error.Error) as exc:
                raise ScenarioFileError(
                    f"scenario file {scenario_file}: scenario {c.scenario.name!r} is not one the "
                    f"env accepts: {exc}"
                ) from None
        # the cell's own env (the agent's interface kwargs with the scenario)
        kw = dict(c.env_kwargs(), plant="analytic")
        key = json.dumps([c.env_id, kw], sort_keys=True, default=str)
        if key not in seen:
            seen.add(key)
            try:
                build(c.env_id, kw)
            except (ValueError, TypeError, gym.error.Error) as exc:
                raise UsageError(
                    f"agent {c.agent.name!r} on scenario {c.scenario.name!r}: its env "
                    f"{c.env_id} cannot be built: {exc}"
                ) from None


def _select(ss: Any, selection: str, plant: str) -> list[Any]:
    try:
        scenarios = select_scenarios(ss, selection)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    return [replace(s, plant=plant) for s in scenarios]


def _check_coverage(
    agents: list[Any], cells: list[Cell], scenario_names: list[str], asked: bool
) -> None:
    """An agent without a scenario of its task: an error if asked for by name (``asked``),
    else (the default agent set) a note on stderr."""
    covered = {c.agent.name for c in cells}
    for a in agents:
        if a.name not in covered:
            msg = (
                f"agent {a.name!r} (task {a.task!r}) has no scenario of its task among "
                f"{scenario_names}"
            )
            if asked:
                raise UsageError(msg)
            print(
                f"note: {msg}; skipped (add its task's scenarios to evaluate it)", file=sys.stderr
            )


def _tier_scenarios(
    part: Any, plant: str, tier_set: Any, skipped: dict[str, str]
) -> list[Any]:
    """The version-2 scenarios of a ``tiers:`` plan part (leaderboard Scenarios with their
    tier, for the ``moving_obstacle`` tier their obstacle path, for the ``random_trajectory``
    tier their trajectory), restricted to ``part.tasks``. ``skipped`` (printed and recorded in
    the provenance's plan) names any scenario left out, never dropped silently; none is
    now."""
    wanted = part.tiers
    known = list(dict.fromkeys(s.tier for s in tier_set.scenarios))
    if wanted != ("*",):
        bad = [t for t in wanted if t not in known]
        if bad:
            raise UsageError(f"plan part {part.name}: unknown tier(s) {bad}; the set has {known}")
    out = []
    for ts in tier_set.scenarios:
        if wanted != ("*",) and ts.tier not in wanted:
            continue
        if part.tasks is not None and ts.task not in part.tasks:
            continue
        out.append(replace(ts.to_scenario(), tier=ts.tier, plant=plant))
    return out


def _plan_cells(
    args: argparse.Namespace, ss: Any, seeds: list[int]
) -> tuple[list[Cell], dict[str, Any]]:
    """The cells of ``--plan``: each part's agents on the part's scenarios of their task."""
    known = resolve_agents(None)
    asked = (
        {a.name for a in resolve_agents(args.agent, agent_env=args.agent_env)}
        if args.agent or args.agent_env
        else None
    )
    cells: list[Cell] = []
    parts = []
    in_plan: set[str] = set()
    skipped: dict[str, str] = {}
    tier_doc: dict[str, Any] | None = None
    tier_set: Any = None
    for part in PLANS[args.plan]:
        plant = part.plant or args.plant
        if part.tiers is not None:
            if tier_set is None:  # verified once (5 s), shared by the parts
                tier_set = _tier_set()
            tier_doc = {"path": tier_set.path, "sha256": tier_set.sha256}
            scenarios = _tier_scenarios(part, plant, tier_set, skipped)
        else:
            scenarios = _select(ss, part.scenarios, plant)
            if part.tasks is not None:
                scenarios = [s for s in scenarios if s.task in part.tasks]
        agents = plan_agents(part, known)
        in_plan.update(a.name for a in agents)
        if asked is not None:
            agents = [a for a in agents if a.name in asked]
        agents = [validate_agent(a) for a in agents]
        part_cells = plan_cells(agents, scenarios, seeds, quick=args.quick)
        _check_coverage(agents, part_cells, [s.name for s in scenarios], asked is not None)
        cells += part_cells
        parts.append(
            {
                "name": part.name,
                "description": part.description,
                "scenarios": part.scenarios,
                **({"plant": part.plant} if part.plant else {}),
                **({"tasks": list(part.tasks)} if part.tasks else {}),
                "agents": sorted({c.agent.name for c in part_cells}),
            }
        )
    for name, why in skipped.items():
        print(f"note: scenario {name} skipped: {why}", file=sys.stderr)
    if asked is not None and asked - in_plan:
        named = {t.strip() for raw in (args.agent or []) for t in raw.split(",")}
        by_pattern = sorted(a for a in asked - in_plan if a not in named)
        if by_pattern:  # matched by a pattern (e.g. reference/*): not this plan's agents
            print(
                f"note: --plan {args.plan} has no part for {by_pattern} (matched by a pattern); "
                "skipped",
                file=sys.stderr,
            )
            asked -= set(by_pattern)
    if asked is not None and asked - in_plan:
        raise UsageError(
            f"--plan {args.plan} has no part for the agent(s) {sorted(asked - in_plan)}; "
            "run them with --scenarios instead"
        )
    keys = [c.key for c in cells]
    if len(set(keys)) != len(keys):
        raise UsageError(f"plan {args.plan}: an agent is in two parts on the same scenario")
    doc: dict[str, Any] = {"name": args.plan, "parts": parts}
    if tier_doc is not None:
        doc["tier_set"] = tier_doc
    if skipped:
        doc["skipped_scenarios"] = skipped
    return cells, doc


def _tier_set() -> Any:
    """The version-2 scenario set (``leaderboard/scenarios_v2.json``, verified)."""
    from leaderboard.tiers import TierFileError, load_tier_set

    try:
        return load_tier_set()
    except TierFileError as exc:
        raise ScenarioFileError(str(exc)) from None


def prepare(args: argparse.Namespace) -> tuple[list[Cell], dict[str, Any], Any]:
    """Validate every input and plan the cells; raises before anything is written."""
    if args.jobs < 1:
        raise UsageError(f"--jobs must be >= 1, got {args.jobs}")
    if args.batch is not None and args.batch < 0:
        raise UsageError(f"--batch must be >= 0, got {args.batch}")
    if args.retry_failed and not args.resume:
        raise UsageError("--retry-failed needs --resume")
    if args.publish and args.quick:
        raise UsageError("--publish publishes a full run; drop --quick")
    if args.reps is not None and args.reps < MIN_REPS:
        raise UsageError(
            f"--reps (bootstrap resamples) must be an integer >= {MIN_REPS}, got {args.reps} "
            f"(default {DEFAULT_REPS}; --quick {QUICK_REPS})"
        )
    check_out_dir(args.out)
    if args.evaluator is not None:
        check_evaluator(args.evaluator)
    ss = load_scenarios(args.scenario_file)
    seeds = parse_seeds(args.seeds or (QUICK_SEEDS if args.quick else DEFAULT_SEEDS))
    plan_doc: dict[str, Any] | None = None
    if args.plan is not None:
        if args.scenarios:
            raise UsageError(
                f"--plan {args.plan} chooses the scenarios of each agent; drop --scenarios"
            )
        cells, plan_doc = _plan_cells(args, ss, seeds)
        scen_sel = f"plan {args.plan}: " + "; ".join(
            f"{p['name']}={p['scenarios']}" for p in plan_doc["parts"]
        )
    else:
        scen_sel = args.scenarios or (QUICK_SCENARIOS if args.quick else DEFAULT_SCENARIOS)
        scenarios = _select(ss, scen_sel, args.plant)
        agents = [validate_agent(a) for a in resolve_agents(args.agent, agent_env=args.agent_env)]
        cells = plan_cells(agents, scenarios, seeds, quick=args.quick)
        _check_coverage(agents, cells, [s.name for s in scenarios], bool(args.agent))
    if not cells:
        raise UsageError(f"no cell to run: no agent accepts the scenarios {scen_sel!r}")
    check_cells_against_env(cells, ss.path)
    prov = provenance_base()
    prov.update(
        {
            "env_id": ENV_ID,
            "plant": args.plant,
            "quick": bool(args.quick),
            "scenario_file": str(ss.path),
            "scenario_sha256": ss.sha256,
            "scenario_selection": scen_sel,
            "plan": plan_doc,
            "seeds": seeds,
            "evaluator": args.evaluator or runner.DEFAULT_EVALUATOR,
            "command": provenance.command_line(
                "leaderboard", sys.argv[1:] if args.argv is None else args.argv
            ),
        }
    )
    return cells, prov, ss


def report(
    out_dir: Path,
    reps: int,
    publish: bool,
    with_figures: bool = True,
    timings: dict[str, float] | None = None,
    clips: bool = False,
    jobs: int = 1,
) -> tuple[Any, list[Path], dict[str, Any], Any]:
    """Aggregate the CSV in ``out_dir`` and write the report files (with ``clips``, first
    the clips of results/clips/, which the page shows: leaderboard.clips). Returns the
    score aggregate, the files written, the per-task tier rankings ({} without tier rows)
    and the rows. ``timings`` (s, filled in): how long the parts took, shown in the report.
    ``jobs``: worker processes for the tier rankings' bootstraps (the same numbers for any
    value)."""
    timings = timings if timings is not None else {}
    import pandas as pd

    from leaderboard.aggregate import aggregate, task_rankings
    from leaderboard.report import build_report, self_motion_rows, write_report
    from leaderboard.runner import atomic_write_text

    df = pd.read_csv(out_dir / CSV_NAME, keep_default_na=True)
    prov = runner.read_json(out_dir / JSON_NAME)
    t0 = time.perf_counter()
    tiers = task_rankings(df, reps=reps, jobs=jobs)
    if tiers:
        for task, parts in tiers.items():
            atomic_write_text(out_dir / f"ranking_{task}.csv", parts["ranking"].to_csv(index=False))
            atomic_write_text(out_dir / f"tiers_{task}.csv", parts["tiers"].to_csv(index=False))
        v1 = df["tier"].isna() | (df["tier"].astype(str) == "")
        agg = aggregate(df[v1], reps=reps)
    else:
        agg = aggregate(df, reps=reps)
    timings["aggregate_s"] = time.perf_counter() - t0
    atomic_write_text(out_dir / "summary.csv", agg.to_csv(index=False))
    sm = self_motion_rows(df) if not tiers else df.iloc[0:0]
    agg_sm = aggregate(sm, reps=reps) if not sm.empty else None
    if agg_sm is not None:
        atomic_write_text(out_dir / "summary_self_motion.csv", agg_sm.to_csv(index=False))
    if clips:  # before the page, which shows results/clips/ (leaderboard.clips)
        from leaderboard.clips import best_ranked_learned, render_clips

        t_clips = time.perf_counter()
        # the tiers plan ranks the learned agents per task (the aggregate above holds only
        # the thesis-scenario cells): the clip shows the position task's best-ranked one
        best = (
            best_ranked_learned(tiers["position"]["ranking"])
            if tiers and "position" in tiers
            else None
        )
        if best is not None:
            render_clips(out_dir, agg, learned=best,
                         learned_source="best-ranked learned agent of the position task")
        else:
            render_clips(out_dir, agg)
        timings["clips_s"] = time.perf_counter() - t_clips
    if timings.get("cells_s") is not None:  # the page shows them (the page's own time: the CLI)
        prov["timings_s"] = {k: round(v, 1) for k, v in timings.items()}
    t_page = time.perf_counter()
    rep = build_report(
        df, agg, prov, out_dir, with_figures=with_figures, agg_self_motion=agg_sm, tiers=tiers
    )
    written = write_report(rep, out_dir, publish_to=PUBLISHED if publish else None)
    timings["page_s"] = time.perf_counter() - t_page
    return agg, written, tiers, df


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = argv
    if args.list:
        try:
            _print_list()
        except (ScenarioFileError, AgentError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        return 0
    t0 = time.perf_counter()
    try:
        cells, prov, ss = prepare(args)
    except (UsageError, ScenarioFileError, AgentError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    reps = args.reps if args.reps is not None else (QUICK_REPS if args.quick else DEFAULT_REPS)
    n_agents = len({c.agent.name for c in cells})
    n_scen = len({c.scenario.name for c in cells})
    tier = (prov.get("plan") or {}).get("tier_set")
    tier_note = f"; tier set sha256 {tier['sha256']}" if tier else ""
    print(
        f"puma-gym leaderboard: {len(cells)} cells ({n_agents} agents x {n_scen} scenarios, seeds "
        f"{prov['seeds']}), {args.executor} x {args.jobs}; scenario set sha256 {ss.sha256}"
        f"{tier_note}",
        file=sys.stderr,
    )
    cfg = RunConfig(
        out_dir=args.out,
        jobs=args.jobs,
        executor=args.executor,
        resume=args.resume,
        retry_failed=args.retry_failed,
        traces=args.traces,
        progress=not args.no_progress,
        evaluator=args.evaluator,
        ray_address=args.ray_address,
        provenance=prov,
        batch=args.batch if args.batch is not None else (BATCH_SIZE if args.plan == "tiers" else 0),
    )
    try:
        held = lock.acquire(args.out, prov["command"])
    except lock.FolderLocked as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: cannot lock the results folder {args.out}: {exc}", file=sys.stderr)
        return 2
    with held:
        if held.took_over is not None:
            print(
                f"note: taking over the stale lock of an earlier run that ended without "
                f"releasing it ({lock.describe(held.took_over)})",
                file=sys.stderr,
            )
        return _run_and_report(args, cfg, cells, reps, ss, t0)


def _run_and_report(
    args: argparse.Namespace,
    cfg: RunConfig,
    cells: list[Cell],
    reps: int,
    ss: Any,
    t0: float,
) -> int:
    """Run the cells and write the report (the caller holds the folder's lock)."""
    t_cells = time.perf_counter()
    try:
        outcome = run_cells(cells, cfg)
    except ResumeError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(
            f"\ninterrupted: the cells done so far are in {args.out / CSV_NAME}; "
            "run again with --resume to finish",
            file=sys.stderr,
        )
        return 130
    except (RuntimeError, OSError) as exc:  # WriteError (disk full, read-only), Ray
        print(f"error: {exc}", file=sys.stderr)
        return 2
    timings = {"plan_s": t_cells - t0, "cells_s": time.perf_counter() - t_cells}
    try:
        clips = args.publish and not args.quick if args.clips is None else args.clips
        agg, written, tiers, df = report(
            args.out,
            reps,
            args.publish,
            with_figures=not args.no_figures,
            timings=timings,
            clips=clips,
            jobs=args.jobs if args.executor == "process" else 1,
        )
    except (RuntimeError, OSError, ResumeError) as exc:
        reason = f"report: {exc}"
        try:
            runner.mark_failed(args.out, reason)
        except (RuntimeError, OSError, ResumeError) as exc2:
            print(
                f"warning: cannot record the failure in {args.out / JSON_NAME}: {exc2}",
                file=sys.stderr,
            )
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from leaderboard.aggregate import failed_cells
    from leaderboard.report import format_summary, format_tier_summary

    print(format_tier_summary(tiers) if tiers else format_summary(agg))
    print(summary_line(outcome, int(failed_cells(df).sum()), time.perf_counter() - t0))
    print(
        "time: "
        + ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in timings.items())
    )
    tier = (cfg.provenance.get("plan") or {}).get("tier_set")
    print(f"scenario set sha256 {ss.sha256}" + (f"; tier set sha256 {tier['sha256']}" if tier else ""))
    print(
        "wrote "
        + ", ".join(
            str(p)
            for p in [args.out / CSV_NAME, args.out / JSON_NAME, *written]
            if p.suffix != ".png"
        )
    )
    if outcome.n_failed:
        print(
            f"warning: {outcome.n_failed} cell(s) failed; see the 'Failed cells' section",
            file=sys.stderr,
        )
        if args.strict:
            return 1
    return 0


def summary_line(outcome: Any, n_failed_cells: int, wall_s: float) -> str:
    """The run's summary line. ``failed`` counts what the tables count
    (``leaderboard.aggregate.failed_cells``: raised, collided, diverged or lost tracking,
    over every row of the CSV, resumed ones included); the cells that raised an error are
    counted apart. (Before, the line said ``0 failed`` while the table listed 3 failed
    cells: it counted only the cells that raised, of this run only.)"""
    return (
        f"{outcome.n_run} cells run, {outcome.n_skipped} resumed; {n_failed_cells} failed "
        f"(raised, collided, diverged or lost tracking; as in the tables), of which "
        f"{outcome.n_failed} raised an error in this run; total wall time {wall_s:.1f} s"
    )


if __name__ == "__main__":
    raise SystemExit(main())
