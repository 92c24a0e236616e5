"""MovingObstacle: position and velocity of the obstacle path (issue 14, moving obstacle).

Velocity is checked against central finite differences of the position (step 1e-6 s: the
truncation error h^2 |p'''| / 6 is < 1e-10 m/s for these paths, the rounding error
~1e-16 / 1e-6 = 1e-10 m/s; tolerance 1e-7 m/s leaves three orders of margin).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from puma_gym.task.obstacle import (
    MAX_OBSTACLE_SPEED,
    MovingObstacle,
    capsule_clearance,
)

LINEAR = {"kind": "linear", "start": [-0.25, -0.5, -0.4], "end": [-0.1, -0.6, -0.35],
          "t0": 1.0, "t1": 4.0, "radius": 0.1}
PERIODIC = {"kind": "periodic", "start": [-0.25, -0.5, -0.4], "amplitude": [0.1, 0.05, 0.0],
            "period": 4.0, "phase": 0.3, "radius": 0.08}


@pytest.mark.parametrize("spec", [LINEAR, PERIODIC], ids=["linear", "periodic"])
def test_velocity_matches_finite_differences(spec: dict) -> None:
    ob = MovingObstacle.from_dict(spec)
    h = 1e-6
    for t in np.linspace(-0.5, 8.5, 91):
        fd = (ob.position(t + h) - ob.position(t - h)) / (2 * h)
        assert np.allclose(ob.velocity(t), fd, atol=1e-7), t


@pytest.mark.parametrize("spec", [LINEAR, PERIODIC], ids=["linear", "periodic"])
def test_max_speed_is_the_sampled_peak(spec: dict) -> None:
    ob = MovingObstacle.from_dict(spec)
    speeds = [np.linalg.norm(ob.velocity(t)) for t in np.linspace(0.0, 8.0, 80001)]
    # sampled every 0.1 ms: the peak is found to 1e-6 relative (smooth maximum)
    assert max(speeds) == pytest.approx(ob.max_speed, rel=1e-6)
    assert ob.max_speed <= MAX_OBSTACLE_SPEED


def test_linear_path_ends_at_rest() -> None:
    ob = MovingObstacle.from_dict(LINEAR)
    assert np.array_equal(ob.position(0.0), ob.start)
    assert np.allclose(ob.position(4.0), ob.end, atol=1e-15)
    assert np.array_equal(ob.position(9.0), ob.end)
    assert not np.any(ob.velocity(0.5)) and not np.any(ob.velocity(4.5))
    # acceleration continuous at t0, t1 (C2): the velocity's FD slope goes to zero there
    h = 1e-4
    for t in (1.0, 4.0):
        acc = (ob.velocity(t + h) - ob.velocity(t - h)) / (2 * h)
        assert np.max(np.abs(acc)) < 1e-3


def test_obstacle_at_t_follows_the_path() -> None:
    ob = MovingObstacle.from_dict(PERIODIC)
    q = np.array([-1.32, 1.18, -0.99, -0.55, -0.87, 0.0])
    for t in (0.0, 1.3, 2.7):
        o = ob.at(t)
        assert np.array_equal(o.centre, ob.position(t)) and o.radius == ob.radius
        assert capsule_clearance(q, o) == capsule_clearance(q, ob.at(t))
    assert capsule_clearance(q, ob.at(0.0)) != capsule_clearance(q, ob.at(1.3))


def test_round_trip() -> None:
    for spec in (LINEAR, PERIODIC):
        ob = MovingObstacle.from_dict(spec)
        again = MovingObstacle.from_dict(ob.to_dict())
        for t in (0.0, 2.5, 7.0):
            assert np.array_equal(again.position(t), ob.position(t))


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"kind": "circle"}, "kind must be one of"),
        ({"t1": 1.0}, "t1 > t0"),
        ({"end": [1.0, 1.0, 1.0], "t1": 1.5}, "exceeds 0.3 m/s"),
        ({"start": [0.0, float("nan"), 0.0]}, "start"),
        ({"radius": -0.1}, "radius"),
        ({"t0": "1"}, "t0"),
        ({"extra": 1}, "unknown keys ['extra']"),
        ({"amplitude": [0.1, 0.0, 0.0]}, "unknown keys ['amplitude']"),
    ],
)
def test_bad_linear_path_is_refused(change: dict, needle: str) -> None:
    with pytest.raises(ValueError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        MovingObstacle.from_dict({**LINEAR, **change})


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        ({"period": 0.0}, "period must be a positive"),
        ({"amplitude": [0.3, 0.0, 0.0], "period": 2 * math.pi}, None),
        ({"amplitude": [0.4, 0.0, 0.0], "period": 2 * math.pi}, "exceeds"),
        ({"amplitude": [0.1, 0.0]}, "amplitude"),
    ],
)
def test_bad_periodic_path_is_refused(change: dict, needle: str | None) -> None:
    spec = {**PERIODIC, **change}
    if needle is None:  # exactly at the speed limit: accepted
        assert MovingObstacle.from_dict(spec).max_speed == pytest.approx(MAX_OBSTACLE_SPEED)
        return
    with pytest.raises(ValueError, match=needle):
        MovingObstacle.from_dict(spec)
    missing = {k: v for k, v in PERIODIC.items() if k != "period"}
    with pytest.raises(ValueError, match=r"missing keys \['period'\]"):
        MovingObstacle.from_dict(missing)
