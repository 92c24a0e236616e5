"""Slow: a short SAC training improves over its zero initialisation on a fixed scenario."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

BUDGET = 3000
"""Env steps (20 training episodes of 6 s at 25 Hz): a few minutes on one core."""


def _return(policy, env, seed: int = 0) -> tuple[float, float]:
    obs, _ = env.reset(seed=seed)
    total, clear = 0.0, np.inf
    while True:
        a, _ = policy.predict(obs, deterministic=True)
        obs, r, term, trunc, info = env.step(a)
        total += r
        clear = min(clear, info["inner_min_clearance"])
        if term or trunc:
            return total, clear


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="known (docs/notes/agents_results.md section 0.3): with the pool-v2 training "
    "settings (clearance weight 10 at a 0.25 m margin, termination penalty 500, 32 batched "
    "envs, 80 gradient steps per rollout) 3,000 SAC steps lose the tool on the thesis "
    "scenario: return -586 (a tracking termination) against the zero-init -101, min "
    "clearance 0.142 vs 0.133 m (measured 2026-12-24); the retrained SAC loses it on 3 of 5 "
    "seeds at 30,000 steps too. strict: the test says when a change of the agent fixes it",
)
def test_sac_improves_over_zero_init_on_a_fixed_scenario(tmp_path: Path) -> None:
    from agents.evaluate import ZeroPolicy
    from agents.loading import load_agent
    from agents.residual import make_env
    from agents.train import train

    out = train(
        "sac",
        "redundant",
        BUDGET,
        seed=0,
        out=tmp_path / "run",
        progress=False,
        eval_scenarios=0,
        randomise=False,
    )
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["zero_init_checked"] and cfg["env_steps"] >= BUDGET
    agent = load_agent(out)
    interface = {k: v for k, v in agent.env_kwargs.items() if k != "task"}
    env = make_env(
        "redundant",
        "mujoco",
        randomise=False,
        reward=cfg["reward"],
        env_overrides=interface,
        episode_s=cfg["train_episode_s"],
    )
    r_zero, c_zero = _return(ZeroPolicy(), env)
    r_agent, c_agent = _return(agent, env)
    env.close()
    assert r_agent > r_zero, (
        f"trained return {r_agent:.2f} <= zero-init return {r_zero:.2f} "
        f"(min clearance {c_agent:.4f} vs {c_zero:.4f} m)"
    )
