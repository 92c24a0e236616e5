"""Collision physical as well as geometric (issue 14): MuJoCo's contacts between the link-2/3
collision capsules and the obstacle sphere agree with the capsule clearance.

The shipped scene disables contacts (``<flag contact="disable"/>``, contype = conaffinity
= 0: the plant is contact-free by design and the env ends the episode at clearance < 0),
so the test enables MuJoCo's collision detection for exactly the capsule-obstacle pairs on
the plant's own model and data, and compares the contacts ``mj_forward`` produces with
the clearance of :func:`puma_gym.task.obstacle.capsule_clearance` (pure numpy, an
independent computation) at placements 2 mm inside and 2 mm outside each capsule, on
several configurations and at several points along each link.

Tolerance 1e-6 m on the contact depth: MuJoCo's capsule-sphere collider is the exact
closed form (segment distance minus radii); 1e-6 m allows float32-free but iterative
corner cases while being 2000x smaller than the 2 mm probe offsets.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from puma_gym.plant import make_plant
from puma_gym.plant.mujoco_plant import CAPSULE_GEOMS
from puma_gym.robot import params
from puma_gym.robot.kinematics import joint_origins
from puma_gym.task.obstacle import Obstacle, capsule_clearance

OFFSET = 0.002  # m: "just inside" / "just outside"
RADIUS = 0.05  # m: a sphere small enough to touch one link only at these probes


def _plant_with_contacts():
    plant = make_plant("mujoco")
    m = plant.model
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    bit = 4  # a bit no other geom uses: only capsule <-> obstacle pairs can collide
    obstacle = m.geom("obstacle").id
    m.geom_contype[obstacle], m.geom_conaffinity[obstacle] = bit, 0
    m.body_contype[m.geom_bodyid[obstacle]] |= bit  # the broadphase filters by body first
    for name in CAPSULE_GEOMS.values():
        gid = m.geom(name).id
        m.geom_contype[gid], m.geom_conaffinity[gid] = 0, bit
        m.body_conaffinity[m.geom_bodyid[gid]] |= bit
    return plant


def _contacts(plant) -> dict[int, float]:
    """Link -> contact depth (m, negative = penetration) of the MuJoCo contacts now."""
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    ids = {m.geom(name).id: link for link, name in CAPSULE_GEOMS.items()}
    out: dict[int, float] = {}
    for i in range(d.ncon):
        c = d.contact[i]
        pair = {int(c.geom1), int(c.geom2)}
        link = next((ids[g] for g in pair if g in ids), None)
        assert link is not None and m.geom("obstacle").id in pair
        out[link] = min(out.get(link, np.inf), float(c.dist))
    return out


CONFIGS = [
    np.array([-1.322, 1.184, -0.988, -0.545, -0.870, 0.0]),  # thesis start
    np.array([0.3, -0.6, 0.9, 0.2, 0.5, -0.4]),
    np.array([-2.0, 0.4, -0.3, 1.0, -1.0, 0.5]),
]


@pytest.mark.parametrize("q", CONFIGS, ids=["thesis_start", "config_b", "config_c"])
@pytest.mark.parametrize("link", [2, 3])
@pytest.mark.parametrize("lam", [0.3, 0.6, 0.9])
def test_contacts_agree_with_capsule_clearance(q: np.ndarray, link: int, lam: float) -> None:
    plant = _plant_with_contacts()
    plant.reset(q)
    o = joint_origins(q)
    a, b = (o[2], o[3]) if link == 2 else (o[3], o[4])
    axis = (b - a) / np.linalg.norm(b - a)
    perp = np.cross(axis, [0.0, 0.0, 1.0])
    if np.linalg.norm(perp) < 0.1:
        perp = np.cross(axis, [1.0, 0.0, 0.0])
    perp /= np.linalg.norm(perp)
    point = a + lam * (b - a)
    surface = params.LINK_CAPSULE_RADIUS[link] + RADIUS
    for signed in (-OFFSET, +OFFSET):
        centre = point + (surface + signed) * perp
        plant.set_obstacle(centre, RADIUS)
        clear = capsule_clearance(q, Obstacle(centre, RADIUS))
        assert clear[link] == pytest.approx(signed, abs=1e-9)  # the probe is where intended
        contacts = _contacts(plant)
        for lk in (2, 3):
            if clear[lk] < 0.0:
                assert lk in contacts, (lk, clear, contacts)
                assert contacts[lk] == pytest.approx(clear[lk], abs=1e-6)
            else:
                assert lk not in contacts, (lk, clear, contacts)
        # and the plant's own clearance (mj_geomDistance) is the same number
        assert plant.clearance()[link] == pytest.approx(clear[link], abs=1e-6)


def test_shipped_scene_has_no_contacts() -> None:
    """The finding this test documents: the plant as shipped never creates a contact, even
    at 2 cm of penetration (collision is detected geometrically, by the clearance)."""
    plant = make_plant("mujoco")
    q = CONFIGS[0]
    plant.reset(q)
    o = joint_origins(q)
    centre = 0.5 * (o[3] + o[4]) + np.array([0.0, 0.0, params.LINK_CAPSULE_RADIUS[3] + 0.03])
    plant.set_obstacle(centre, 0.05)
    assert capsule_clearance(q, Obstacle(centre, 0.05))[3] < -0.01
    mujoco.mj_forward(plant.model, plant.data)
    assert plant.data.ncon == 0
