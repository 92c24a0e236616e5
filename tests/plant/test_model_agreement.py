"""Agreement of the MuJoCo model (Armstrong 1986 link data, puma560.xml) with the thesis's
closed-form "significant terms" model (Annex 4, puma_gym.robot.dynamics), term by term.

The two models are *not* the same: the closed form drops small terms and rounds its
coefficients (SPEC section 2). The tolerances below are the measured disagreement on 5,000
uniformly random configurations (seed 1, q in [-pi, pi]^6) plus a margin, so that the
tests pin the expected, documented mismatch and fail on anything larger (a wrong frame, a
wrong inertia, a sign). Measured (MuJoCo vs closed form):

    term  measured                              test bound
    a11   +3.9% .. +9.8% (mean +6.8%)           rel in [+2%, +12%]   ("about 8% higher")
    a22   -0.64% .. +0.11%                      |rel| < 1.5%
    a33   -1.9% .. -1.4%                        |rel| < 2.5%
    a44   +0.9%; a55 -0.2%; a66 +1.6%           |rel| < 2.5%         (SPEC: within 5%)
    a12   max |d| 0.0057 (0.7% of max|a12| 0.82) |d| < 0.012 kg m^2
    a13   max |d| 0.0014 (1.1% of max|a13| 0.13) |d| < 0.003 kg m^2
    a23   max |d| 0.023, mean d -0.019          |d| < 0.035, mean d in [-0.026, -0.012]
          (the constant 0.333 is about 6% too high for the link data: "about 5% lower")
    other entries (dropped by the closed form, incl. a34, a35): max |A_mj| 0.0034   < 0.005
    g2    max |d| 0.31 N m (0.7% of max|g2| 45.6)  |d| < 0.6 N m
    g3    max |d| 0.083 N m (1.0% of max|g3| 8.4)  |d| < 0.15 N m
    g4,g5 max |d| 3e-4 N m (0.9% of 0.028)          |d| < 6e-4 N m;  g1 = g6 = 0
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from numpy.typing import NDArray

from puma_gym.plant.mujoco_plant import MujocoPlant
from puma_gym.robot import dynamics as dyn

Vec = NDArray[np.float64]
N_SAMPLES = 1000


@pytest.fixture(scope="module")
def samples() -> dict[str, Vec]:
    """MuJoCo M(q) and G(q) (= qfrc_bias at zero velocity) and the closed forms, per q."""
    plant = MujocoPlant(friction=False, payload=0.0)
    m, d = plant.model, plant.data
    rng = np.random.default_rng(1)
    qs = rng.uniform(-math.pi, math.pi, size=(N_SAMPLES, 6))
    m_mj = np.zeros((N_SAMPLES, 6, 6))
    g_mj = np.zeros((N_SAMPLES, 6))
    for k, q in enumerate(qs):
        plant.reset(q)  # runs mj_forward at zero velocity
        mujoco.mj_fullM(m, d, m_mj[k])
        g_mj[k] = d.qfrc_bias
    m_cf = np.array([dyn.mass_matrix(q) for q in qs])
    g_cf = np.array([dyn.gravity_torque(q) for q in qs])
    return {"m_mj": m_mj, "m_cf": m_cf, "g_mj": g_mj, "g_cf": g_cf}


def test_mass_matrix_is_symmetric_positive_definite(samples: dict[str, Vec]) -> None:
    m_mj = samples["m_mj"]
    np.testing.assert_array_equal(m_mj, np.swapaxes(m_mj, 1, 2))
    assert np.all(np.linalg.eigvalsh(m_mj) > 0.1)  # motor inertias >= 0.179 on the diagonal


def test_a11_is_about_eight_percent_higher(samples: dict[str, Vec]) -> None:
    rel = samples["m_mj"][:, 0, 0] / samples["m_cf"][:, 0, 0] - 1.0
    assert rel.min() > 0.02 and rel.max() < 0.12
    assert 0.05 < rel.mean() < 0.09


@pytest.mark.parametrize(
    ("i", "bound"), [(1, 0.015), (2, 0.025), (3, 0.025), (4, 0.025), (5, 0.025)]
)
def test_diagonal_terms_agree(samples: dict[str, Vec], i: int, bound: float) -> None:
    rel = samples["m_mj"][:, i, i] / samples["m_cf"][:, i, i] - 1.0
    assert np.abs(rel).max() < bound


@pytest.mark.parametrize(("i", "j", "bound"), [(0, 1, 0.012), (0, 2, 0.003), (1, 2, 0.035)])
def test_significant_off_diagonal_terms_agree(
    samples: dict[str, Vec], i: int, j: int, bound: float
) -> None:
    diff = samples["m_mj"][:, i, j] - samples["m_cf"][:, i, j]
    assert np.abs(diff).max() < bound
    # the terms really vary with q (the comparison is not between two near-zero numbers)
    assert np.abs(samples["m_cf"][:, i, j]).max() > 10 * np.abs(diff).max()


def test_a23_is_lower_than_the_closed_form(samples: dict[str, Vec]) -> None:
    diff = samples["m_mj"][:, 1, 2] - samples["m_cf"][:, 1, 2]
    assert -0.026 < diff.mean() < -0.012


def test_dropped_terms_are_small(samples: dict[str, Vec]) -> None:
    """Entries outside the closed form's significant set (and its tiny a34, a35) < 0.005."""
    significant = np.zeros((6, 6), dtype=bool)
    for i, j in [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2), (3, 3), (4, 4), (5, 5)]:
        significant[i, j] = significant[j, i] = True
    others = np.abs(samples["m_mj"][:, ~significant]).max()
    assert others < 0.005
    assert np.abs(samples["m_mj"] - samples["m_cf"])[:, ~significant].max() < 0.005


@pytest.mark.parametrize(("i", "bound"), [(1, 0.6), (2, 0.15), (3, 6e-4), (4, 6e-4)])
def test_gravity_terms_agree(samples: dict[str, Vec], i: int, bound: float) -> None:
    diff = samples["g_mj"][:, i] - samples["g_cf"][:, i]
    assert np.abs(diff).max() < bound
    assert np.abs(samples["g_cf"][:, i]).max() > 40 * bound  # a real comparison


def test_gravity_on_joints_1_and_6_is_zero(samples: dict[str, Vec]) -> None:
    # axis 1 is vertical; link 6's COM lies on axis 6: both exactly 0 up to rounding
    assert np.abs(samples["g_mj"][:, [0, 5]]).max() < 1e-9
    assert np.abs(samples["g_cf"][:, [0, 5]]).max() == 0.0


# ------------------------------------------------------------------ plant vs plant
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("friction", "payload"), [(False, 0.0), (True, 310.0)])
def test_mujoco_and_analytic_plants_agree_on_passive_motion(
    seed: int, friction: bool, payload: float
) -> None:
    """0.2 s of unactuated motion from a random state in both plants.

    They integrate different models (link data vs closed form: A differs by up to ~10% in
    a11 and a few % elsewhere, G by ~1%), so the displacement differs by a few per cent of
    itself: measured ||q_mj - q_an|| / ||q_an - q0|| <= 3.2% over 12 such runs (0.08 to
    1.9 rad of motion). Bound 6%. (Friction also differs slightly by construction: the
    analytic plant evaluates it in every RK4 stage, MuJoCo once per step.)
    """
    analytic_plant = pytest.importorskip("puma_gym.plant.analytic_plant")
    rng = np.random.default_rng(seed)
    q0 = rng.uniform(-1.5, 1.5, 6)
    qd0 = rng.uniform(-1.0, 1.0, 6)
    plants = [
        MujocoPlant(friction=friction, payload=payload),
        analytic_plant.AnalyticPlant(friction=friction, payload=payload),
    ]
    for plant in plants:
        plant.reset(q0, qd0)
        for _ in range(200):
            plant.step(np.zeros(6))
    q_mj, q_an = plants[0].q, plants[1].q
    assert plants[0].t == plants[1].t == pytest.approx(0.2)
    motion = np.linalg.norm(q_an - q0)
    assert motion > 0.05  # a real motion
    assert np.linalg.norm(q_mj - q_an) < 0.06 * motion
