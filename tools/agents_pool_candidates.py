"""Candidates for a fourth retraining, on the training pool (docs/notes/agents_results.md 0.6).

    python tools/agents_pool_candidates.py [CHECKPOINT ...]             # ~40 s + 10 s per checkpoint
    python tools/agents_pool_candidates.py --eval-tracking              # method 3 on the set's tracking tiers
    python tools/agents_pool_candidates.py --scripted 8 --gate 0.2,0.08 # a scripted policy, ~25 s
    python tools/agents_pool_candidates.py --scripted 16 --gate 0.08,0.02 --gate-kind foresight \
        --horizon 1.5 --samples 31                                     # foresight-gated, ~40 s

On the entries of ``agents/pools/train_pool_v3.json`` (the training distribution, not held
out) of the tiers blocking, moving_obstacle, near and mismatch: the base controller (zero
self-motion), the repulsive velocity in the agents' stack with a zero residual, and each
checkpoint (its own interface, gate included); successes (``leaderboard.acceptance.success``),
collisions and tracking (cells within 1.1 times the base controller's max tool position
error, where it succeeds). ``--eval-tracking``: the base controller and the repulsive
velocity on the evaluation set's nominal, near, mismatch and random_trajectory tiers
(position task), no agent. ``--scripted GAIN`` (with ``--gate OPEN,FULL`` or without): a
scripted policy instead of checkpoints, method 3's null-space direction computed from the
observation (``RepulsiveVelocity(energy_term=False).velocity`` at the observed q and
obstacle, position-task Jacobian) times GAIN, sent through the action channel (divided by
``self_motion_scale``, clipped to [-1, 1]) and gated by ``agents.gate.ProximityGate``
(horizon 0.5 s, 6 samples) or, with ``--gate-kind foresight``, ``agents.gate.ForesightGate``
(the clearance predicted along the thesis path's nominal future; section 0.7).

The batched kernel runs the repulsive velocity's self-motion stack (the single env's
compiled stack, held bit for bit to the Python loop) but the batched env lists only
``avoidance="none"`` (``puma_gym.envs.compiled.BATCHED_SELF_MOTION``: what it routes to the
batch is tested against single envs); this script widens that list in its own process and
first checks its two first scenarios against the single env (the same rows, or it stops).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from types import SimpleNamespace

INTERFACE_FROM = Path(__file__).resolve().parents[1] / "agents/checkpoints/sac_v3_s0"
POOL = Path(__file__).resolve().parents[1] / "agents/pools/train_pool_v3.json"
TIERS = ("blocking", "moving_obstacle", "near", "mismatch")


def _summary(who: str, rows: list[dict], base: list[dict], tiers: list[str]) -> str:
    per = []
    for t in dict.fromkeys(tiers):
        sel = [(r, b) for r, b, tt in zip(rows, base, tiers, strict=True) if tt == t]
        ok = sum(r["success"] for r, _ in sel)
        col = sum(r["termination"] == "collision" for r, _ in sel)
        rat = [r["max_pos_err_m"] / b["max_pos_err_m"] for r, b in sel if b["success"]]
        w = f", tracking {sum(x <= 1.1 for x in rat)}/{len(rat)} (max {max(rat):.3g})" if rat else ""
        per.append(f"{t} {ok}/{len(sel)} (collisions {col}){w}")
    return f"{who}: " + "; ".join(per)


class ScriptedRepulsion:
    """The ``--scripted`` policy (module docstring): observation in, action out. With a
    proximity gate or none: ``clip(g * prior, -1, 1)`` (section 0.6's rows); with a
    foresight gate the prior is the gate's own (``prior_gain``) and the action is what a
    prior-plus-residual agent with a zero residual sends, ``g * clip(prior, -1, 1)``
    (:func:`agents.gate.gate_action`; section 0.7)."""

    def __init__(self, gain: float, gate: object | None, scale: float) -> None:
        from agents.gate import ForesightGate

        self.gain, self.scale = gain, scale
        self.gate = gate
        if isinstance(gate, ForesightGate):  # the same gate, carrying the prior
            fields = {k: v for k, v in gate.to_dict().items() if k != "kind"}
            self.gate = ForesightGate(**{**fields, "prior_gain": gain, "self_motion_scale": scale})

    def predict(self, obs, state=None, episode_start=None, deterministic=True):  # noqa: ANN001, ANN201
        import numpy as np

        from agents.gate import ForesightGate, gate_action, repulsion_prior

        o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        if isinstance(self.gate, ForesightGate):
            return gate_action(self.gate, o, np.zeros((len(o), 6))), state
        g = self.gate(o) if self.gate is not None else np.ones(len(o))
        prior = repulsion_prior(o, "position", self.gain, self.scale, g > 0)
        return np.clip(g[:, None] * prior, -1.0, 1.0).astype(np.float32), state


def main(argv: list[str] | None = None) -> int:
    from puma_gym.envs import compiled

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoints", nargs="*", type=Path)
    ap.add_argument("--eval-tracking", action="store_true")
    ap.add_argument("--scripted", type=float, default=None, metavar="GAIN")
    ap.add_argument("--gate", default=None, metavar="OPEN,FULL")
    ap.add_argument("--horizon", default=0.5, type=float)
    ap.add_argument("--samples", default=6, type=int)
    ap.add_argument("--gate-kind", default="proximity", choices=("proximity", "foresight"))
    args = ap.parse_args(argv)
    compiled.BATCHED_SELF_MOTION["avoidance"] = ("none", "repulsive_velocity")
    from agents.loading import load_agent
    from leaderboard.acceptance import _Zero, run_batched, run_single
    from leaderboard.tiers import load_tier_set
    from leaderboard.train_pool import check_pool

    kw = json.loads((INTERFACE_FROM / "config.json").read_text())["env_kwargs"]
    rv = {**kw, "avoidance": "repulsive_velocity"}
    if args.eval_tracking:
        scen = [s for s in load_tier_set(None).scenarios if s.task == "position"
                and s.tier in ("nominal", "near", "mismatch", "random_trajectory")]
        names, options, tiers = scen, None, [s.tier for s in scen]
    else:
        entries = [e for e in check_pool(POOL)["entries"] if e["tier"] in TIERS]
        names = [SimpleNamespace(name=e["name"]) for e in entries]
        options = [e["options"] for e in entries]
        tiers = [e["tier"] for e in entries]
    base = run_batched(_Zero(), kw, names, options)
    rows = run_batched(_Zero(), rv, names, options)
    if args.eval_tracking:  # the widened batch against the single env on two scenarios
        for s, r in list(zip(names, rows, strict=True))[:2]:
            single = run_single(_Zero(), {**rv, "plant": "analytic"}, s)
            if any(single[k] != r[k] for k in ("max_pos_err_m", "min_clearance_m", "success")):
                raise SystemExit(f"batched method 3 differs from the single env on {s.name}")
    print(_summary("base controller", base, base, tiers), flush=True)
    print(_summary("repulsive velocity", rows, base, tiers), flush=True)
    if args.scripted is not None:
        from agents.gate import gate_from_dict

        gate = None
        if args.gate is not None:
            op, full = (float(x) for x in args.gate.split(","))
            gate = gate_from_dict({"kind": args.gate_kind, "open_m": op, "full_m": full,
                                   "horizon_s": float(args.horizon), "samples": int(args.samples)})
        pol = ScriptedRepulsion(args.scripted, gate, float(kw["self_motion_scale"]))
        label = f"{args.gate} {args.gate_kind} {args.horizon:g} s" if gate is not None else "none"
        print(_summary(f"scripted gain {args.scripted:g} gate {label}",
                       run_batched(pol, kw, names, options), base, tiers), flush=True)
    for path in args.checkpoints:
        agent = load_agent(path, task="position")
        print(_summary(str(path), run_batched(agent, dict(agent.env_kwargs), names, options),
                       base, tiers), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
