"""The compiled obstacle path (``puma_gym.fast._path``) against ``MovingObstacle``.

Position and velocity agree to 1e-15 m (m/s): the kernels evaluate the same expressions;
``u**3`` is written ``u*u*u`` in the kernel (numba may not lower the power to the same
libm call), which differs by at most an ulp of the profile s(u) <= 1, times a path length
below 1 m.
"""

from __future__ import annotations

import numpy as np
import pytest

from puma_gym.fast._path import PATH_LAYOUT, pack_path, path_position, path_velocity
from puma_gym.task.obstacle import MovingObstacle

PATHS = {
    "linear": {"kind": "linear", "start": [-0.25, -0.5, -0.4], "end": [-0.1, -0.6, -0.35],
               "t0": 1.0, "t1": 4.0, "radius": 0.1},
    "periodic": {"kind": "periodic", "start": [-0.25, -0.5, -0.4],
                 "amplitude": [0.1, 0.05, -0.02], "period": 4.0, "phase": 0.3, "radius": 0.08},
    "static": MovingObstacle.static([0.3, -0.2, 0.1], 0.05).to_dict(),
}


@pytest.mark.parametrize("name", list(PATHS))
def test_compiled_path_equals_the_numpy_path(name: str) -> None:
    ob = MovingObstacle.from_dict(PATHS[name])
    pp = pack_path(ob)
    assert pp.shape == (PATH_LAYOUT.size,)
    pos, vel = np.empty(3), np.empty(3)
    # before, inside and after the linear window; several periods of the periodic one
    for t in np.concatenate([np.linspace(-0.5, 9.0, 381), [1.0, 4.0, 2.5]]):
        path_position(pp, float(t), pos)
        path_velocity(pp, float(t), vel)
        np.testing.assert_allclose(pos, ob.position(float(t)), rtol=0, atol=1e-15, err_msg=t)
        np.testing.assert_allclose(vel, ob.velocity(float(t)), rtol=0, atol=1e-15, err_msg=t)
    if name == "static":
        assert not np.any(vel) and np.array_equal(pos, ob.start)


def test_pack_refuses_an_unknown_kind() -> None:
    class Fake:
        kind = "spiral"
        start = np.zeros(3)

    with pytest.raises(ValueError, match="unknown obstacle path kind 'spiral'"):
        pack_path(Fake())
