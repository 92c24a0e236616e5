"""The compiled obstacle path (puma_gym.fast._path) against MovingObstacle: the same
centre and velocity bit for bit, so the compiled step and the Python loop see one sphere
(linear paths differed in 3 % of samples when the two wrote u**3 and u*u*u: found by review)."""

from __future__ import annotations

import numpy as np

from puma_gym.fast._path import pack_path, path_position, path_velocity
from puma_gym.task.obstacle import MovingObstacle


def test_compiled_path_is_moving_obstacle_bit_for_bit() -> None:
    rng = np.random.default_rng(0)
    out = np.empty(3)
    n = 0
    for i in range(60):
        s = rng.uniform(-0.5, 0.5, 3)
        if i % 2 == 0:
            t0 = float(rng.uniform(0, 2))
            path = MovingObstacle("linear", s, 0.1, end=s + rng.uniform(-0.1, 0.1, 3), t0=t0,
                                  t1=t0 + float(rng.uniform(1.5, 4)))  # fmt: skip
        else:
            path = MovingObstacle("periodic", s, 0.1, amplitude=rng.uniform(-0.05, 0.05, 3),
                                  period=float(rng.uniform(1.5, 4)),
                                  phase=float(rng.uniform(-3, 3)))  # fmt: skip
        pp = pack_path(path)
        for k in range(0, 8000, 7):
            t = k * 1e-3
            path_position(pp, t, out)
            assert out.tobytes() == path.position(t).tobytes(), (i, t)
            path_velocity(pp, t, out)
            assert out.tobytes() == path.velocity(t).tobytes(), (i, t)
            n += 1
    assert n > 60_000
