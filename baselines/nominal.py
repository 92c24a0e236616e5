"""The base controller's nominal run: its CLIK joint reference with a zero self-motion input.

With a zero self-motion input the self-motion env's reference does not depend on the plant
(the base controller ``smc_mdi1`` tracks it to ~1e-6 rad), so one kinematic rollout of the
reference generator gives the arm's motion along a tool path. The blocking tiers' planner
(:mod:`leaderboard.planner`, which re-exports these names) turns it into planned paths, and
the residual agents' foresight gate (:class:`agents.gate.ForesightGate`) predicts from it
where the arm is going.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from puma_gym.robot import params
from puma_gym.robot.kinematics import frames
from puma_gym.task.trajectory import Trajectory

__all__ = ["BASE_CONTROLLER", "STEP_DT", "NominalRun", "nominal_run"]

BASE_CONTROLLER = "smc_mdi1"
"""The base controller of the self-motion env and of every blocking proof."""

STEP_DT = 0.01
"""Env-step period (s) of the self-motion env (control_dt 1 ms x action_repeat 10)."""


@dataclass(frozen=True)
class NominalRun:
    """The base controller's CLIK joint reference at the env-step instants.

    ``t`` (n,) s; ``q_d`` (n, 6) rad; ``tool`` (n, 4, 4) the tool pose of ``q_d`` (m,
    base frame). With a zero self-motion input the reference does not depend on the plant;
    the arm's measured q in the env follows it to < 1e-6 rad (tests/leaderboard/test_tiers.py).
    """

    task: str
    tool_length: float
    t: NDArray[np.float64]
    q_d: NDArray[np.float64]
    tool: NDArray[np.float64] = field(repr=False)


@lru_cache(maxsize=32)
def nominal_run(
    task: str, tool_length: float = params.DEFAULT_TOOL_LENGTH, trajectory: Trajectory | None = None
) -> NominalRun:
    """Roll out the env's reference generator (clik mode) with zero input along
    ``trajectory`` (None: the thesis trajectory, exactly as before the argument existed).
    Cached per (task, tool length, trajectory): a Trajectory hashes by its content."""
    from baselines import make_stack
    from puma_gym.envs.puma560_avoid import start_configuration
    from puma_gym.task.trajectory import thesis_trajectory

    traj = thesis_trajectory() if trajectory is None else trajectory
    stack = make_stack(
        BASE_CONTROLLER, task=task, tool_length=tool_length, reference_mode="clik",
        trajectory=traj,  # make_stack's default is this same thesis_trajectory() object
    )
    ref = stack.reference
    try:
        ref.fast = True
    except ImportError:  # pragma: no cover - numba is a core dependency
        pass
    ref.reset(start_configuration(traj, tool_length))
    dt = 1.0e-3
    n_inner = int(round(traj.duration / dt))
    repeat = int(round(STEP_DT / dt))
    qs = [ref.q_d]
    for k in range(1, n_inner + 1):
        ref.step(k * dt, dt)
        if k % repeat == 0:
            qs.append(ref.q_d)
    q_d = np.array(qs)
    t = STEP_DT * np.arange(len(q_d), dtype=np.float64)
    tool = np.array([frames(q, tool_length)[7] for q in q_d])
    for a in (t, q_d, tool):
        a.setflags(write=False)
    return NominalRun(task, float(tool_length), t, q_d, tool)
