"""How far links 2-3 can move under pure self-motion along the thesis trajectory.

``python tools/self_motion_reach.py``

At t = 0, 2, 4, 6, 8 s of the reconstructed thesis trajectory (the tool pose sampled, joint
angles by analytic IK on the trajectory's branch) it sweeps the free coordinate(s) of each
task variant at fixed task coordinates (:func:`puma_gym.robot.ik.self_motion_reach`) and
prints the largest displacement of the elbow O3 and the wrist centre O4 (cm), the ends of
links 2-3 (a straight link moves at most as much as its farther end). Pure numpy, ~10 s.
"""

from __future__ import annotations

import sys

import numpy as np

from puma_gym.robot.ik import ik_pose, self_motion_reach
from puma_gym.robot.kinematics import euler_to_rotation
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH
from puma_gym.task.trajectory import thesis_trajectory

TIMES_S = (0.0, 2.0, 4.0, 6.0, 8.0)
TASKS = ("thesis", "vertical_free", "position")


def main() -> int:
    traj = thesis_trajectory()
    print("| t (s) | task | O3 reach (cm) | O4 reach (cm) | samples reachable |")
    print("|---|---|---|---|---|")
    for t in TIMES_S:
        X = traj.sample(min(t, traj.duration))[0]
        T = np.eye(4)
        T[:3, :3] = euler_to_rotation(X[3], X[4], X[5])
        T[:3, 3] = X[:3]
        q = ik_pose(T, DEFAULT_TOOL_LENGTH, traj.ik_branch)
        for task in TASKS:
            r = self_motion_reach(q, task, DEFAULT_TOOL_LENGTH, n_samples=48)
            print(
                f"| {t:.0f} | {task} | {100 * r.o3:.1f} | {100 * r.o4:.1f} "
                f"| {r.n_reachable}/{r.n_samples} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
