"""Does a float32 observation cost a thesis controller tracking accuracy? (issue 17)

Runs the README loop (``smc_mdi1``, no avoidance, thesis scenario, MuJoCo plant) twice:
the policy reads the observation as the env gives it (float64), then the observation cast
to float32 (what a float32 observation space would give it). Prints the maximum tool
position error (um) and the maximum |q| quantisation of the cast (rad).

    python tools/observation_dtype.py
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import baselines
import puma_gym  # noqa: F401  (registers the ids)


def run(cast: bool) -> tuple[float, float]:
    env = gym.make("Puma560Avoid-v0")
    policy = baselines.make("smc_mdi1", avoidance="none")
    obs, info = env.reset(seed=0)
    policy.reset()
    worst, quant = 0.0, 0.0
    done = False
    while not done:
        seen = obs.astype(np.float32).astype(np.float64) if cast else obs
        quant = max(quant, float(np.abs((seen[:6] - obs[:6]) * np.pi).max()))
        action, _ = policy.predict(seen)
        obs, _, term, trunc, info = env.step(action)
        worst = max(worst, float(np.linalg.norm(info["task_error"][:3])))
        done = term or trunc
    return worst * 1e6, quant


if __name__ == "__main__":
    for cast in (False, True):
        err, quant = run(cast)
        print(f"{'float32' if cast else 'float64'} observation: max position error "
              f"{err:.4f} um, max q quantisation {quant:.2e} rad")
