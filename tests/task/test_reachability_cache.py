"""check_reachable's cached joint path (puma_gym.task.trajectory._joint_path_on_grid): the
same report as an uncached computation, for every payload, and the cache cannot be edited."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from puma_gym.task import trajectory as tr


def test_cached_reports_equal_a_fresh_computation_for_each_payload() -> None:
    traj = tr.thesis_trajectory()
    tr._joint_path_on_grid.cache_clear()
    fresh = [tr.check_reachable(traj, payload=w) for w in (0.0, 10.0)]  # the 2nd uses the cache
    assert tr._joint_path_on_grid.cache_info().hits >= 1
    tr._joint_path_on_grid.cache_clear()
    again = tr.check_reachable(traj, payload=10.0)
    assert dataclasses.astuple(again) == dataclasses.astuple(fresh[1])
    assert fresh[0].max_static_torque != fresh[1].max_static_torque  # the payload still counts
    path = tr.joint_path(traj, times=np.linspace(0.0, traj.duration, 801))
    cached = tr._joint_path_on_grid(traj, tr.DEFAULT_TOOL_LENGTH, traj.ik_branch, 800)
    assert np.array_equal(path.q, cached.q) and np.array_equal(path.qdd, cached.qdd)
    with pytest.raises(ValueError, match="read-only"):
        cached.q[0, 0] = 1.0
