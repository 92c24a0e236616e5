"""Plant-vs-model mismatch hook (`Plant.set_mismatch`) on both backends."""

import numpy as np
import pytest

from puma_gym.plant import make_plant
from puma_gym.robot.dynamics import ClosedFormModel

Q0 = np.array([0.3, -0.6, 0.4, 0.2, 0.8, 0.1])


def _run(plant, n=50, tau=None):
    plant.reset(Q0)
    for _ in range(n):
        plant.step(np.zeros(6) if tau is None else tau)
    return plant.q


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_scaling_mass_alone_leaves_free_fall_unchanged(backend):
    # A and G both scale with the masses, so qdd = -A^-1 G is invariant (no payload, no
    # friction, zero torque). Rounding only: tolerance 1e-10 rad after 50 steps.
    plant = make_plant(backend, payload=0.0, friction=False)
    q_nominal = _run(plant)
    plant.set_mismatch(mass_scale=1.3)
    np.testing.assert_allclose(_run(plant), q_nominal, atol=1e-10)


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
def test_mismatch_changes_motion_and_resets_exactly(backend):
    plant = make_plant(backend, payload=300.0)
    q_nominal = _run(plant)
    plant.set_mismatch(mass_scale=1.2, friction_scale=0.7)
    q_mismatch = _run(plant)
    # the payload does not scale: heavier links fall differently under the same payload
    assert np.max(np.abs(q_mismatch - q_nominal)) > 1e-6
    plant.set_mismatch(1.0, 1.0)
    np.testing.assert_array_equal(_run(plant), q_nominal)


def test_analytic_mismatch_matches_scaled_closed_form():
    plant = make_plant("analytic", payload=200.0)
    plant.set_mismatch(mass_scale=1.1, friction_scale=0.9)
    ref = ClosedFormModel(payload=200.0, inertia_scale=1.1, gravity_scale=1.1, friction_scale=0.9)
    qd = np.array([0.2, -0.1, 0.3, 0.0, 0.1, 0.0])
    tau = np.array([1.0, 20.0, 5.0, 0.1, 0.2, 0.0])
    np.testing.assert_allclose(
        plant.model.forward_dynamics(Q0, qd, tau), ref.forward_dynamics(Q0, qd, tau), rtol=1e-12
    )


@pytest.mark.parametrize("backend", ["analytic", "mujoco"])
@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, 100.0, "x"])
def test_bad_mismatch_names_the_parameter(backend, bad):
    plant = make_plant(backend)
    with pytest.raises(ValueError, match="mass_scale"):
        plant.set_mismatch(mass_scale=bad)
