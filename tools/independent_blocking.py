"""Blocking placements drawn independently of the project's tier generator, run against the
shipped agents through the public env API (issue 14's "how it is checked").

Procedure (not the one of ``leaderboard.tiers``):

1. the base controller's nominal run on the position task (``smc_mdi1``, no avoidance, the
   shipped v4 agents' env: ``config.json``'s ``env_id`` and ``env_kwargs``, analytic plant)
   gives the sweep of links 2-3;
2. a placement: a random inner step after the first second, a random point on link 2 or 3's
   axis there, the sphere (the thesis radius) put against it from a random direction
   perpendicular to the axis, penetrating the link's capsule by ``pen``. Distribution ``A``:
   either link, 20-90 % along the axis, pen 1-3 cm; ``B``: link 3 only, 50-100 % along it
   (towards the wrist, where self-motion moves the link most), pen 0.5-2 cm;
3. kept if the env accepts it (``reset(options={"obstacle_centre": ...})``) and the base
   controller collides;
4. each kept placement: the planner's search (``leaderboard.planner.plan_self_motion``: does
   a clear path exist, kinematically), the thesis's repulsive velocity (the same env with
   ``avoidance="repulsive_velocity"``, zero action) and the ten v4 agents (deterministic).

Success is the leaderboard's: the 8 s horizon reached without collision, divergence or
tracking loss, every position axis within 5 mm, every torque below its limit.

Usage: ``python tools/independent_blocking.py --placements 80 --dist A --out FILE.json``
(about 10 s per kept placement on this project's machine); ``--proved``: keep drawing until
``--placements`` of them are cleared by the planner (the solvable ones: the test that can
tell agents from method 3), ``--stream K`` another seed stream for a parallel run. Writes one JSON document: the
procedure's parameters, every placement with every outcome, and the summary it prints.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import puma_gym  # noqa: E402,F401  (registers the ids)
from agents.loading import load_agent  # noqa: E402
from leaderboard.planner import plan_self_motion  # noqa: E402
from puma_gym.metrics import EpisodeRecorder  # noqa: E402
from puma_gym.robot.params import LINK_CAPSULE_RADIUS, OBSTACLE_RADIUS  # noqa: E402
from puma_gym.task.obstacle import link_points  # noqa: E402

AGENTS = [f"{a}_v4_s{s}" for a in ("ppo", "sac") for s in range(5)]
DISTRIBUTIONS = {
    "A": {"links": (2, 3), "along": (0.2, 0.9), "pen_m": (0.01, 0.03)},
    "B": {"links": (3,), "along": (0.5, 1.0), "pen_m": (0.005, 0.02)},
}
SEED = 20261225  # this check's own stream (the tiers use default_rng([14, tier, draw]))


def _env(avoidance: str = "none") -> Any:
    cfg = json.loads((ROOT / "agents/checkpoints/ppo_v4_s0/config.json").read_text())
    return gym.make(cfg["env_id"], **{**cfg["env_kwargs"], "plant": "analytic",
                                      "avoidance": avoidance})


def run_episode(env: Any, policy: Any, centre: np.ndarray) -> tuple[bool, dict[str, float], np.ndarray]:
    """(success, EpisodeRecorder summary, q over the env steps) of one episode with the
    obstacle at ``centre`` (m); ``policy`` None: the zero self-motion action."""
    obs, info = env.reset(seed=0, options={"obstacle_centre": [float(x) for x in centre],
                                           "obstacle_radius": OBSTACLE_RADIUS})
    rec = EpisodeRecorder(task="position")
    rec.add(info)
    if hasattr(policy, "reset"):
        policy.reset(seed=0)
    qs = [np.asarray(info["q"]).copy()]
    done = False
    while not done:
        a = (np.zeros(6) if policy is None
             else np.asarray(policy.predict(obs, deterministic=True)[0], dtype=np.float64).reshape(6))
        obs, _, term, trunc, info = env.step(a)
        rec.add(info)
        qs.append(np.asarray(info["q"]).copy())
        done = bool(term or trunc)
    s = rec.summary()
    ok = (s["collided"] == 0 and s["diverged"] == 0 and s["tracking_failed"] == 0
          and s["duration_s"] >= 7.99
          and max(s["max_e_x_mm"], s["max_e_y_mm"], s["max_e_z_mm"]) <= 5.0
          and max(s[f"max_tau_{j}_ratio"] for j in range(1, 7)) < 1.0)
    return ok, s, np.array(qs)


def draw_placements(
    n: int, dist: str, max_tries: int = 2000, stream: int = 0, proved: bool = False
) -> tuple[list[dict[str, Any]], int]:
    """``n`` placements where the base controller collides (see the module docstring);
    ``proved``: only those the planner clears (``n`` of them; the others are counted in
    ``tries``). ``stream`` > 0 draws from ``[SEED, ord(dist), stream]`` (a parallel run)."""
    spec = DISTRIBUTIONS[dist]
    rng = np.random.default_rng([SEED, ord(dist)] + ([stream] if stream else []))
    base = _env()
    _, _, qs = run_episode(base, None, base.unwrapped.nominal_obstacle_centre)
    o2, o3, o4 = link_points(qs)
    out: list[dict[str, Any]] = []
    tries = 0
    while len(out) < n and tries < max_tries:
        tries += 1
        k = int(rng.integers(len(qs) // 8, len(qs) - 1))
        link = int(rng.choice(spec["links"]))
        a, b = (o2[k], o3[k]) if link == 2 else (o3[k], o4[k])
        p = a + rng.uniform(*spec["along"]) * (b - a)
        axis = (b - a) / np.linalg.norm(b - a)
        d = rng.normal(size=3)
        d -= (d @ axis) * axis
        d /= np.linalg.norm(d)
        pen = float(rng.uniform(*spec["pen_m"]))
        c = p + d * (LINK_CAPSULE_RADIUS[link] + OBSTACLE_RADIUS - pen)
        try:
            _, s, _ = run_episode(base, None, c)
        except ValueError:  # refused by the env (the arm at the start, the base, ...)
            continue
        if s["collided"] != 1.0:
            continue
        pl = {"centre": [round(float(x), 5) for x in c], "link": link, "env_step": k,
              "pen_cm": round(pen * 100, 2)}
        if proved:
            if not plan_self_motion("position", c, OBSTACLE_RADIUS, seed=0).found:
                continue
            pl["planner_found"] = True
        out.append(pl)
    return out, tries


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--placements", type=int, default=40)
    ap.add_argument("--dist", choices=sorted(DISTRIBUTIONS), default="A")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--proved", action="store_true",
                    help="keep only placements the planner clears (--placements of them)")
    ap.add_argument("--stream", type=int, default=0, help="another seed stream (>= 1)")
    ap.add_argument("--max-tries", type=int, default=2000)
    ap.add_argument("--summarize", action="store_true",
                    help="print the summary of an existing --out file (no episodes run)")
    args = ap.parse_args(argv)
    if args.summarize:
        if not args.out.is_file() or args.out.stat().st_size > 10_000_000:
            print(f"error: --out {args.out}: not a file of at most 10 MB", file=sys.stderr)
            return 2
        doc = json.loads(args.out.read_text())
        print(json.dumps(_summary(doc["placements"]), indent=1))
        return 0
    if args.placements < 1:
        print("error: --placements must be >= 1", file=sys.stderr)
        return 2
    if args.out.exists():
        print(f"error: --out {args.out} exists (a check is written once)", file=sys.stderr)
        return 2
    t0 = time.time()
    placements, tries = draw_placements(args.placements, args.dist, args.max_tries,
                                        args.stream, args.proved)
    base = _env()
    method3 = _env("repulsive_velocity")
    agents = {n: load_agent(ROOT / "agents/checkpoints" / n, env=base) for n in AGENTS}
    for pl in placements:
        c = np.array(pl["centre"])
        if "planner_found" not in pl:
            pl["planner_found"] = bool(plan_self_motion("position", c, OBSTACLE_RADIUS, seed=0).found)
        pl["repulsive_velocity"] = run_episode(method3, None, c)[0]
        for name, ag in agents.items():
            pl[name] = run_episode(base, ag, c)[0]
        print(json.dumps(pl), flush=True)
    summary = _summary(placements)
    seed = [SEED, ord(args.dist)] + ([args.stream] if args.stream else [])
    doc = {"procedure": {"seed": seed, "distribution": args.dist, "proved_only": args.proved,
                         **DISTRIBUTIONS[args.dist], "tries": tries,
                         "wall_s": round(time.time() - t0, 1)},
           "summary": summary, "placements": placements}
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    return 0


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    m3 = np.array([r["repulsive_velocity"] for r in rows], dtype=float)
    planned = np.array([r["planner_found"] for r in rows])
    out: dict[str, Any] = {"placements": len(rows), "planner_found": int(planned.sum()),
                           "repulsive_velocity_success": int(m3.sum())}
    from puma_gym.stats import stratified_bootstrap

    for algo in ("ppo", "sac"):
        ag = np.array([[r[f"{algo}_v4_s{s}"] for s in range(5)] for r in rows], dtype=float)
        # paired difference (seed mean - method 3) per placement, bootstrap over placements
        diff = (ag.mean(axis=1) - m3)[:, None]
        pt, ci = stratified_bootstrap(diff, lambda x: np.array([np.mean(x)]), reps=2000, seed=0)
        out[algo] = {
            "difference_vs_repulsive_velocity": [round(float(pt[0]), 3),
                                                 round(float(ci[0, 0]), 3),
                                                 round(float(ci[1, 0]), 3)],
            "success_rate": round(float(ag.mean()), 3),
            "success_where_repulsive_velocity_collides": round(float(ag[m3 == 0].mean()), 3)
            if (m3 == 0).any() else None,
            "placements_won_over_repulsive_velocity": int(((ag.mean(axis=1) > 0.5) & (m3 == 0)).sum()),
            "placements_lost_to_repulsive_velocity": int(((ag.mean(axis=1) < 0.5) & (m3 == 1)).sum()),
        }
    return out


if __name__ == "__main__":
    raise SystemExit(main())
