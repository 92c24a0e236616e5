"""Issue 15's check, independent of ``leaderboard.thesis``: the thesis cells recounted from the
env's ``info`` through the public API only.

``python tools/thesis_public_recount.py [--plant mujoco|analytic] [--reading thesis|consistent]``

For each of the 7 controllers x 4 avoidance settings: ``gym.make("Puma560Avoid-v0", plant=,
reading=, payload=W)`` (W = the thesis's payload of that controller's family, ``PAYLOAD_N``) and
``baselines.make(controller, avoidance, reading=)``, the README loop to the end of the episode,
then max abs(info["task_error"]) per axis (mm, deg) and max abs(info["tau"]) per joint (N m),
compared with ``shared/data/thesis_tables.csv`` (the packaged copy). Prints the cells within a
factor 2 and 1.25 and the runs that ended before the horizon. It uses none of the leaderboard's
episode loop, recorder or comparison, so it checks them.
"""

from __future__ import annotations

import argparse
import sys
from importlib import resources
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import baselines  # noqa: E402
from puma_gym.avoidance import AVOIDANCE_METHODS  # noqa: E402
from puma_gym.robot.params import PAYLOAD_N  # noqa: E402

CONTROLLERS = ("computed_torque", "smc_mdi1", "smc_mdi2", "smc_mdd1", "smc_mdd2", "casif1", "casif2")


def family(controller: str) -> str:
    """The key of ``PAYLOAD_N`` for ``controller`` (its chapter's test)."""
    return next(f for f in PAYLOAD_N if controller.startswith(f))


def run(args: tuple[str, str, str, str]) -> dict[str, Any]:
    """One episode; the maxima of the task error and the torque over it."""
    import gymnasium as gym

    import puma_gym  # noqa: F401  (registers the ids)

    plant, controller, avoidance, reading = args
    env = gym.make("Puma560Avoid-v0", plant=plant, reading=reading, payload=PAYLOAD_N[family(controller)])
    u = env.unwrapped
    policy = baselines.make(
        controller, avoidance, task=u.task, tool_length=u.tool_length, trajectory=u.trajectory,
        control_dt=u.control_dt * u.action_repeat, reading=reading,
    )
    obs, info = env.reset(seed=0)
    policy.reset()
    err, tau = [], []
    terminated = truncated = False
    while not (terminated or truncated):
        action, _ = policy.predict(obs, deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        err.append(np.abs(info["task_error"]))
        tau.append(np.abs(info["tau"]))
    env.close()
    e, t = np.max(err, axis=0), np.max(tau, axis=0)
    row: dict[str, Any] = {"controller": controller, "avoidance": avoidance,
                           "t_end": float(info["t"]), "terminated": bool(terminated)}
    row.update({f"e_{a}": e[i] * 1e3 for i, a in enumerate("xyz")})
    row.update({f"e_{a}": float(np.degrees(e[3 + i])) for i, a in enumerate(("alpha", "beta"))})
    row.update({f"tau_{j + 1}": t[j] for j in range(6)})
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--plant", choices=("mujoco", "analytic"), default="mujoco")
    ap.add_argument("--reading", choices=("thesis", "consistent"), default="thesis")
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    jobs = [(args.plant, c, a, args.reading) for c in CONTROLLERS for a in AVOIDANCE_METHODS]
    with Pool(args.jobs) as pool:
        ours = pd.DataFrame(pool.map(run, jobs, chunksize=1)).set_index(["controller", "avoidance"])
    with resources.files("puma_gym.data").joinpath("thesis_tables.csv").open() as fh:
        thesis = pd.read_csv(fh)
    ratio = np.array(
        [ours.loc[(r.controller, r.avoidance), r.quantity] / r.value for r in thesis.itertuples()]
    )
    lr = np.abs(np.log(ratio))
    early = ours[ours["t_end"] < ours["t_end"].max()]
    print(
        f"{args.plant}, reading {args.reading}: {len(ratio)} cells, within x2 "
        f"{int(np.sum(lr <= np.log(2.0)))}, within x1.25 {int(np.sum(lr <= np.log(1.25)))}; "
        f"ended early: {[f'{c}/{a} at {t:.3f} s' for (c, a), t in early['t_end'].items()] or 'none'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
