"""Where a self-motion agent's tool tracking error comes from: the reference or the plant.

``python tools/tracking_error_decomposition.py [--plant mujoco|analytic] [--policy PATH|zero|sine]
[--scenario K] [--no-rate-feed]``

One episode of the self-motion env (the policy's own env kwargs for a checkpoint; the
shipped agents' interface for ``zero`` / ``sine``) on evaluation scenario K
(``agents.evaluate.eval_scenarios``). At every control step it records the stack's joint
reference q_d and the plant's q, and splits the tool position error

    X_d - X(q) = (X_d - X(q_d))  +  (X(q_d) - X(q))
                 CLIK reference     the controller's joint tracking, seen at the tool

printing the largest of each (mm) and the largest joint tracking error |q_d - q| per joint
(mrad). ``--no-rate-feed`` drops the ramp slope the env passes to the reference
(``extra_self_motion_rate``), i.e. the reference's acceleration without ``N z_dot``: the
ablation of docs/notes/agents_results.md, section 3. ``sine``: each joint's action a 1 Hz
sine of amplitude 1, phases 0..5 rad. About 5 s per episode.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from puma_gym.robot.kinematics import frames, task_coordinates_from_frames

SHIPPED_INTERFACE = "agents/checkpoints/sac_redundant_s0"
"""A shipped checkpoint whose ``env_kwargs`` define the interface for ``zero`` / ``sine``."""


def _env_kwargs(policy: str) -> tuple[dict[str, Any], str]:
    folder = Path(policy if policy not in ("zero", "sine") else SHIPPED_INTERFACE)
    config = json.loads((folder / "config.json").read_text())
    return dict(config["env_kwargs"]), str(config["env_id"])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    p.add_argument("--policy", default="agents/checkpoints/sac_redundant_s1",
                   help="a checkpoint folder, or 'zero' / 'sine'")
    p.add_argument("--scenario", type=int, default=0, help="evaluation scenario index (0-19)")
    p.add_argument("--no-rate-feed", action="store_true",
                   help="drop the ramp slope fed to the reference (the ablation)")
    args = p.parse_args(argv)
    if not 0 <= args.scenario < 20:
        p.error(f"--scenario must be in 0..19, got {args.scenario}")

    import gymnasium as gym

    import puma_gym  # noqa: F401 - registers the env ids
    from agents.evaluate import eval_scenarios

    kwargs, env_id = _env_kwargs(args.policy)
    agent = None
    if args.policy not in ("zero", "sine"):
        from agents import load_agent

        agent = load_agent(args.policy)
    env = gym.make(env_id, plant=args.plant, **kwargs)
    u = env.unwrapped
    scenario = eval_scenarios(20)[args.scenario]
    obs, _ = env.reset(seed=0, options=scenario.options())
    stack = u._stack
    records: list[tuple[float, np.ndarray, np.ndarray]] = []
    torque = stack.torque

    def recording_torque(t, q, qd, dt, extra_self_motion=None, extra_self_motion_rate=None):  # noqa: ANN001, ANN202
        if args.no_rate_feed:
            extra_self_motion_rate = None
        tau = torque(t, q, qd, dt, extra_self_motion=extra_self_motion,
                     extra_self_motion_rate=extra_self_motion_rate)
        records.append((float(t), stack.reference.q_d, np.array(q, dtype=np.float64)))
        return tau

    stack.torque = recording_torque
    k = 0
    while True:
        if agent is not None:
            action, _ = agent.predict(obs, deterministic=True)
        elif args.policy == "sine":
            action = np.sin(2.0 * np.pi * k / 25.0 + np.arange(6))
        else:
            action = np.zeros(6)
        obs, _, terminated, truncated, _ = env.step(action)
        k += 1
        if terminated or truncated:
            break

    l6 = float(u.tool_length)

    def position(q: np.ndarray) -> np.ndarray:
        return task_coordinates_from_frames(frames(q, l6), "position")

    ref_err, plant_err, total, joint_err = [], [], [], []
    for t, q_d, q in records:
        x_d = np.asarray(u.trajectory.sample(t)[0], dtype=np.float64)[:3]
        x_ref, x = position(q_d), position(q)
        ref_err.append(np.linalg.norm(x_d - x_ref))
        plant_err.append(np.linalg.norm(x_ref - x))
        total.append(np.linalg.norm(x_d - x))
        joint_err.append(np.abs(q_d - q))
    worst = int(np.argmax(total))
    print(f"policy {args.policy}, plant {args.plant}, scenario {scenario.name}, "
          f"rate feed {'off' if args.no_rate_feed else 'on'}: {len(records)} control steps")
    print(f"max tool position error        {1e3 * max(total):.6f} mm (t = {records[worst][0]:.3f} s)")
    print(f"  of which the CLIK reference  {1e3 * max(ref_err):.6f} mm")
    print(f"  of which the joint tracking  {1e3 * max(plant_err):.6f} mm")
    jmax = np.max(np.array(joint_err), axis=0)
    print("max |q_d - q| per joint (mrad) " + " ".join(f"{1e3 * v:.5f}" for v in jmax))
    return 0


if __name__ == "__main__":
    sys.exit(main())
