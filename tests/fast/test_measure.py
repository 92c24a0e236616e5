"""FastMeasure (the env's measurement in one compiled call) == the numpy functions."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from puma_gym.fast.measure import FastMeasure  # noqa: E402
from puma_gym.robot import kinematics  # noqa: E402
from puma_gym.task.obstacle import Obstacle, link_distances  # noqa: E402
from puma_gym.task.trajectory import thesis_trajectory  # noqa: E402
from tests.fast.test_kernels import L6, close, random_q  # noqa: E402

_IDX = {"thesis": [0, 1, 2, 3, 4], "vertical_free": [0, 1, 2, 4, 5], "position": [0, 1, 2]}


@pytest.mark.parametrize("task", ["thesis", "vertical_free", "position"])
def test_measure_equals_numpy(task):
    traj = thesis_trajectory()
    fm = FastMeasure(traj, task, L6)
    rng = np.random.default_rng(2)
    m = kinematics.task_dim(task)
    for q in random_q(rng, 30):
        qd = rng.normal(size=6)
        t = float(rng.uniform(-1.0, traj.duration + 1.0))
        ob = Obstacle(rng.normal(size=3) * 0.5, 0.1)
        out = fm(q, qd, t, ob.centre)
        L = FastMeasure.layout
        X = kinematics.task_coordinates(q, task, L6)
        x6, v6, _ = traj.sample(t)
        X_d, Xd_dot = x6[_IDX[task]], v6[_IDX[task]]
        e = kinematics.task_error(X_d, X, task)
        rate = Xd_dot - kinematics.task_jacobian(q, task, L6) @ qd
        for key, ref in (("X", X), ("X_d", X_d), ("Xd_dot", Xd_dot), ("task_error", e),
                         ("task_error_rate", rate)):
            assert close(ref, out[L[key]][:m]), key
        d2, d3 = link_distances(q, ob, L6)
        assert close(d2, out[L["D2"]]) and close(d3, out[L["D3"]])
