"""The moving obstacle in the env (``moving_obstacle=True``, reset option ``obstacle_path``).

Independent computations:

* the clearance in ``info`` against :func:`capsule_clearance` (numpy, brute force) at the
  obstacle's position ``MovingObstacle.position(t)`` at the info's time;
* a path moving into the arm ends the episode by collision at the first step whose
  brute-force clearance is negative (``action_repeat=1``: every inner step is observed);
* whole episodes with a moving obstacle: the single env on its numpy backend (numpy
  measurement and stack) against its compiled backend (tolerance 1e-9 on the observation,
  as ``test_fast_measure.py``'s self-motion rollouts: the SMC's boundary layer amplifies
  rounding) and against the batched env (``test_batched.py``'s tolerances);
* MuJoCo's contacts with the moved mocap obstacle (contacts enabled for the capsule-obstacle
  pairs only, as ``tests/plant/test_contacts.py``) against the clearance.

With the flag off nothing changes: the observation layouts keep 36 / 30 entries, the
flag-on observation is the flag-off one with the velocity block inserted (same bits
elsewhere, static obstacle), and an ``obstacle_path`` option is refused.
"""

from __future__ import annotations

import re
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
import pytest

from puma_gym.envs.batched import BatchedPuma560AvoidEnv
from puma_gym.envs.config import EnvConfig
from puma_gym.envs.observation import ObservationLayout, decode_observation
from puma_gym.envs.puma560_avoid import Puma560AvoidEnv
from puma_gym.fast._stack import FF
from puma_gym.plant.mujoco_plant import CAPSULE_GEOMS
from puma_gym.robot import params
from puma_gym.robot.kinematics import joint_origins
from puma_gym.task.obstacle import MovingObstacle, capsule_clearance
from tests.envs._helpers import short_trajectory
from tests.envs.test_batched import assert_same

C0 = np.asarray(params.OBSTACLE_CENTRE, dtype=np.float64)
TRAJ = short_trajectory(0.6)
PERIODIC = {"kind": "periodic", "start": C0.tolist(), "amplitude": [0.03, 0.02, 0.01],
            "period": 1.0, "phase": 0.4, "radius": 0.1}
LINEAR = {"kind": "linear", "start": C0.tolist(), "end": (C0 + [0.05, 0.04, 0.0]).tolist(),
          "t0": 0.05, "t1": 0.5, "radius": 0.09}


def _brute_clearance(info: dict[str, Any], path: MovingObstacle, tool_length: float) -> float:
    clear = capsule_clearance(info["q"], path.at(float(info["t"])), tool_length=tool_length)
    return min(clear.values())


def _into_the_arm(q0: np.ndarray, tool_length: float) -> dict[str, Any]:
    """A linear path from 3 cm outside link 3's capsule (at its middle, radially outward)
    to 7 cm inside it, in 0.8 s (peak speed 1.875 * 0.1 / 0.8 = 0.23 m/s)."""
    o = joint_origins(q0, tool_length)
    a, b = o[3], o[4]
    axis = (b - a) / np.linalg.norm(b - a)
    mid = 0.5 * (a + b)
    out = np.array([mid[0], mid[1], 0.0])
    out -= axis * out.dot(axis)
    out /= np.linalg.norm(out)
    r = 0.05
    surface = params.LINK_CAPSULE_RADIUS[3] + r
    return {"kind": "linear", "start": (mid + (surface + 0.03) * out).tolist(),
            "end": (mid + (surface - 0.07) * out).tolist(), "t0": 0.05, "t1": 0.85,
            "radius": r}


# ------------------------------------------------------------------ layouts and flags
def test_flag_off_layouts_unchanged_and_flag_on_inserts_the_velocity() -> None:
    for task, size in (("thesis", 36), ("position", 30), ("vertical_free", 36)):
        off = Puma560AvoidEnv(plant="analytic", task=task, trajectory=TRAJ)
        on = Puma560AvoidEnv(plant="analytic", task=task, trajectory=TRAJ, moving_obstacle=True)
        assert off.observation_space.shape == (size,)
        assert on.observation_space.shape == (size + 3,)
        o_off, i_off = off.reset(seed=1)
        o_on, i_on = on.reset(seed=1)
        sl = on.observation_layout.slices()["obstacle_velocity"]
        np.testing.assert_array_equal(np.delete(o_on, np.r_[sl]), o_off)  # same bits
        assert not np.any(o_on[sl])  # a static obstacle: a path at rest
        assert not np.any(i_off["obstacle_velocity"]) and not np.any(i_on["obstacle_velocity"])
        a = np.full(6, 0.05)
        o_off = off.step(a)[0]
        o_on = on.step(a)[0]
        np.testing.assert_array_equal(np.delete(o_on, np.r_[sl]), o_off)
        for obs in (o_off, o_on):  # the decoder tells the layouts apart by their size
            dec = decode_observation(obs, task, TRAJ.duration)
            np.testing.assert_allclose(dec["obstacle_centre"], C0, atol=1e-15)
            np.testing.assert_array_equal(dec["obstacle_velocity"], np.zeros(3))
            np.testing.assert_allclose(dec["q"], off._plant.q, atol=1e-15)
        with pytest.raises(ValueError, match=f"shape \\({size},\\) or \\({size + 3},\\)"):
            decode_observation(o_on[:-1], task, TRAJ.duration)
        assert ObservationLayout(5, True).size == 39


def test_an_obstacle_path_needs_the_flag() -> None:
    env = Puma560AvoidEnv(plant="analytic", trajectory=TRAJ)
    with pytest.raises(ValueError, match="moving_obstacle=True"):
        env.reset(options={"obstacle_path": PERIODIC})
    with pytest.raises(ValueError, match=r"scenario_pool\[0\]\['obstacle_path'\].*moving_obstacle"):
        EnvConfig(plant="analytic", trajectory=TRAJ, scenario_pool=[{"obstacle_path": PERIODIC}])
    with pytest.raises(ValueError, match="moving_obstacle must be True or False"):
        EnvConfig(plant="analytic", trajectory=TRAJ, moving_obstacle="yes")


BAD_PATHS: list[tuple[Any, str]] = [
    ("a string", "must be a MovingObstacle.to_dict"),
    ({**PERIODIC, "kind": "spiral"}, "kind must be one of"),
    ({**PERIODIC, "period": 0.1}, "peak speed"),
    ({**PERIODIC, "colour": 1}, "unknown keys"),
    ({k: v for k, v in LINEAR.items() if k != "end"}, "missing keys"),
    ({**LINEAR, "end": [0.0, -0.1, -0.4], "t0": 0.0, "t1": 3.0},
     r"at t = [12]\.\d+ s puts the obstacle .* inside the robot base"),
    ({**LINEAR, "start": [-0.05, -0.1, -0.4], "t0": 0.0, "t1": 3.0}, "at t = 0 s puts the obstacle .* inside the robot base"),
]


@pytest.mark.parametrize(("path", "match"), BAD_PATHS)
def test_bad_paths_are_refused_naming_the_option(path: Any, match: str) -> None:
    env = Puma560AvoidEnv(plant="analytic", trajectory=short_trajectory(3.0), moving_obstacle=True)
    with pytest.raises(ValueError, match=r"options\['obstacle_path'\]") as exc:
        env.reset(options={"obstacle_path": path})
    assert re.search(match, str(exc.value)), str(exc.value)
    with pytest.raises(ValueError, match="own centre and radius"):
        env.reset(options={"obstacle_path": PERIODIC, "obstacle_radius": 0.05})


def test_a_path_touching_the_arm_at_the_start_is_refused() -> None:
    env = Puma560AvoidEnv(plant="analytic", trajectory=TRAJ, moving_obstacle=True)
    path = _into_the_arm(env.config.q0, env.tool_length)
    inside = {**path, "start": path["end"]}  # starts 7 cm inside link 3's capsule
    with pytest.raises(ValueError, match=r"obstacle_path'\] at t = 0 s .* intersect link 3"):
        env.reset(options={"obstacle_path": inside})
    with pytest.raises(ValueError, match=r"scenario_pool\[0\]\['obstacle_path'\] at t = 0 s"):
        EnvConfig(plant="analytic", trajectory=TRAJ, moving_obstacle=True,
                  scenario_pool=[{"obstacle_path": inside}])


# ------------------------------------------------------------------ geometry follows the path
@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_info_clearance_is_the_brute_force_one_at_the_path_position(plant: str) -> None:
    env = Puma560AvoidEnv(plant=plant, trajectory=TRAJ, moving_obstacle=True,
                          action_mode="self_motion", action_repeat=5)
    path = MovingObstacle.from_dict(PERIODIC)
    obs, info = env.reset(seed=0, options={"obstacle_path": PERIODIC})
    moved = 0.0
    while True:
        t = float(info["t"])
        dec = env.decode_observation(obs)
        np.testing.assert_allclose(dec["obstacle_velocity"], path.velocity(t), rtol=0, atol=1e-16)
        np.testing.assert_allclose(dec["obstacle_centre"], path.position(t), rtol=0, atol=1e-16)
        np.testing.assert_allclose(info["obstacle_centre"], path.position(t), rtol=0, atol=0)
        np.testing.assert_allclose(info["obstacle_velocity"], path.velocity(t), rtol=0, atol=0)
        assert abs(info["clearance"] - _brute_clearance(info, path, env.tool_length)) < 1e-12
        moved = max(moved, float(np.linalg.norm(info["obstacle_centre"] - C0)))
        if plant == "mujoco":  # the scene's sphere is where the measurement puts it
            np.testing.assert_array_equal(env.unwrapped.data.mocap_pos[0], info["obstacle_centre"])
        obs, _, term, trunc, info = env.step(np.full(6, 0.2))
        if term or trunc:
            break
    assert moved > 0.02  # the obstacle did move (amplitude 3.7 cm)


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_a_path_into_the_arm_collides_exactly_when_the_clearance_goes_negative(plant: str) -> None:
    env = Puma560AvoidEnv(plant=plant, task="position", trajectory=short_trajectory(1.0),
                          moving_obstacle=True, action_mode="self_motion", action_repeat=1)
    spec = _into_the_arm(env.config.q0, env.tool_length)
    path = MovingObstacle.from_dict(spec)
    _, info = env.reset(seed=0, options={"obstacle_path": spec})
    assert _brute_clearance(info, path, env.tool_length) > 0.02
    steps = 0
    while True:
        _, _, term, trunc, info = env.step(np.zeros(6))  # the base controller holds the task
        steps += 1
        c = _brute_clearance(info, path, env.tool_length)
        assert abs(info["clearance"] - c) < 1e-12
        assert (info["termination"] == "collision") == (c < 0.0), (steps, c, info["termination"])
        if term or trunc:
            break
    assert info["termination"] == "collision" and steps > 100  # the path, not the start


# ------------------------------------------------------------------ backends agree
@pytest.mark.parametrize("avoidance", ["repulsive_velocity", "repulsive_forces", "repulsive_torques"])
def test_numpy_and_compiled_backends_agree_on_a_moving_obstacle(avoidance: str) -> None:
    kw = {"plant": "analytic", "task": "position", "trajectory": TRAJ, "moving_obstacle": True,
          "action_mode": "self_motion", "avoidance": avoidance,
          "self_motion_hold": "first_order"}
    fast, ref = Puma560AvoidEnv(**kw), Puma560AvoidEnv(**kw)
    ref._fast_measure = None
    ref._stack.fast = False
    assert fast._stack.fast
    spec = {**LINEAR, "end": (C0 + [0.06, 0.05, 0.0]).tolist(), "t1": 0.55}
    o1, _ = fast.reset(seed=2, options={"obstacle_path": spec})
    o2, _ = ref.reset(seed=2, options={"obstacle_path": spec})
    np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-9)
    rng = np.random.default_rng(4)
    for k in range(40):
        a = rng.uniform(-1.0, 1.0, 6)
        r1, r2 = fast.step(a), ref.step(a)
        np.testing.assert_allclose(r1[0], r2[0], rtol=0, atol=1e-9, err_msg=f"step {k}")
        assert r1[2:4] == r2[2:4]
        # both stacks' avoidance uses the obstacle where it is now
        centre = r1[4]["obstacle_centre"]
        np.testing.assert_array_equal(fast._stack.avoidance.obstacle.centre, centre)
        np.testing.assert_array_equal(ref._stack.avoidance.obstacle.centre, centre)
        np.testing.assert_array_equal(fast._stack._kernel.ff[FF.AP : FF.AP + 3], centre)
        if r1[2] or r1[3]:
            break


@pytest.mark.parametrize("mode", ["torque", "self_motion"])
def test_batched_env_equals_single_envs_with_moving_obstacles(mode: str) -> None:
    n = 3
    paths = [PERIODIC, LINEAR, {**PERIODIC, "phase": 2.0, "amplitude": [0.0, 0.03, 0.02]}]
    kw: dict[str, Any] = {"task": "position", "trajectory": TRAJ, "moving_obstacle": True,
                          "action_mode": mode}
    if mode == "self_motion":
        kw["action_repeat"] = 10
    pool = [{"obstacle_path": p} for p in paths]
    venv = BatchedPuma560AvoidEnv(n, scenario_pool=pool, **kw)
    ref = gym.vector.SyncVectorEnv(
        [lambda: Puma560AvoidEnv(plant="analytic", scenario_pool=pool, **kw) for _ in range(n)]
    )
    out_b = venv.reset(seed=7)
    out_r = ref.reset(seed=7)
    assert out_b[0].shape == (n, 33)
    assert_same(out_b, out_r, "reset")
    rng = np.random.default_rng(3)
    steps = 60 if mode == "self_motion" else 200
    for t in range(steps):
        a = rng.uniform(-0.3, 0.3, (n, 6))
        if mode == "torque":
            a[:, 1] += 0.5  # roughly hold the arm up under gravity
        b, r = venv.step(a), ref.step(a)
        for name, x, y in zip(("obs", "reward", "terminated", "truncated"), b, r, strict=False):
            assert_same(x, y, f"step {t} {name}")
        assert_same(b[4], r[4], f"step {t} info", 1e-7 if mode == "self_motion" else 1e-10)
    venv.close()
    ref.close()


# ------------------------------------------------------------------ MuJoCo contacts
def _enable_capsule_contacts(plant: Any) -> None:
    """MuJoCo collision detection for the capsule-obstacle pairs only (the contacts test)."""
    m = plant.model
    m.opt.disableflags &= ~int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    bit = 4
    obstacle = m.geom("obstacle").id
    m.geom_contype[obstacle], m.geom_conaffinity[obstacle] = bit, 0
    m.body_contype[m.geom_bodyid[obstacle]] |= bit
    for name in CAPSULE_GEOMS.values():
        gid = m.geom(name).id
        m.geom_contype[gid], m.geom_conaffinity[gid] = 0, bit
        m.body_conaffinity[m.geom_bodyid[gid]] |= bit


def test_mujoco_contacts_follow_the_moved_mocap_obstacle() -> None:
    env = Puma560AvoidEnv(plant="mujoco", task="position", trajectory=short_trajectory(1.0),
                          moving_obstacle=True, action_mode="self_motion", action_repeat=1)
    spec = _into_the_arm(env.config.q0, env.tool_length)
    _enable_capsule_contacts(env._plant)
    _, info = env.reset(seed=0, options={"obstacle_path": spec})
    m, d = env._plant.model, env._plant.data
    ids = {m.geom(name).id: link for link, name in CAPSULE_GEOMS.items()}
    saw_contact = False
    while True:
        mujoco.mj_forward(m, d)  # contacts at the current state and mocap position
        depth = {ids[g]: float(c.dist) for c in d.contact[: d.ncon]
                 for g in (int(c.geom1), int(c.geom2)) if g in ids}
        for link, c in info["clearance_links"].items():
            if c < 0.0:
                saw_contact = True
                assert link in depth and depth[link] == pytest.approx(c, abs=1e-6)
            elif c > 1e-6:  # (exactly at the surface MuJoCo may report either)
                assert link not in depth, (link, c, depth)
        if info["termination"] is not None:
            break
        _, _, term, trunc, info = env.step(np.zeros(6))
        if trunc:
            break
    assert saw_contact and info["termination"] == "collision"
