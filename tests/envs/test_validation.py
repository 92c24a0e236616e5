"""Bad input: construction kwargs, reset options, actions, call order."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from puma_gym.envs.puma560_avoid import Puma560AvoidEnv, make_env
from puma_gym.robot.params import TORQUE_LIMITS
from puma_gym.task.trajectory import Trajectory, thesis_trajectory
from tests.envs._helpers import SHORT, make


# ------------------------------------------------------------------------ construction
def test_unknown_kwarg_is_rejected_with_a_suggestion() -> None:
    with pytest.raises(ValueError, match=r"'obstacle_radus'.*did you mean 'obstacle_radius'"):
        gym.make("Puma560Avoid-v0", obstacle_radus=0.2)
    with pytest.raises(ValueError, match=r"did you mean 'action_repeat'"):
        make_env(action_repat=2)
    # the standard wording (TypeError too: clients retry without their optional keywords)
    with pytest.raises(ValueError, match="unexpected keyword argument 'zzz'"):
        make_env(zzz=1)


BAD_KWARGS = [
    ({"plant": "bullet"}, "plant"),
    ({"task": "pose"}, "task"),
    ({"tool_length": -0.1}, "tool_length"),
    ({"action_mode": "velocity"}, "action_mode"),
    ({"base_controller": "smc_mdi3"}, r"base_controller.*did you mean 'smc_mdi"),
    ({"action_mode": "self_motion", "avoidance": "repulsive_force"}, r"avoidance.*did you mean"),
    ({"avoidance": "repulsive_forces"}, r"avoidance configures the control stack"),
    ({"controller_params": {"K": 1.0}}, "controller_params"),
    ({"action_mode": "self_motion", "controller_params": 3}, "controller_params"),
    ({"self_motion_scale": -1.0}, "self_motion_scale"),
    ({"payload": -5.0}, "payload"),
    ({"payload": "heavy"}, "payload"),
    ({"payload_range": (200.0, 100.0)}, "payload_range"),
    ({"payload_range": 3.0}, "payload_range"),
    ({"obstacle_centre": (0.1, 0.2)}, "obstacle_centre"),
    ({"obstacle_centre": (0.1, np.nan, 0.0)}, "obstacle_centre"),
    ({"obstacle_radius": -0.1}, "obstacle_radius"),
    ({"obstacle_radius": 0.0}, "obstacle_radius"),
    ({"obstacle_radius": True}, "obstacle_radius"),
    ({"obstacle_offset_range": (0.1, -0.1, 0.0)}, "obstacle_offset_range"),
    ({"obstacle_radius_range": (0.2, 0.1)}, "obstacle_radius_range"),
    ({"obstacle_radius_range": (0.0, 0.1)}, "obstacle_radius_range"),
    ({"obstacle_radius_range": (0.05, 0.6)}, r"obstacle_centre \(with obstacle_radius_range\)"),
    ({"mismatch": 0.9}, "mismatch"),
    ({"mismatch": "small"}, "mismatch"),
    ({"control_dt": 0.0}, "control_dt"),
    ({"control_dt": 1.0}, "control_dt"),
    ({"action_repeat": 0}, "action_repeat"),
    ({"action_repeat": 2.5}, "action_repeat"),
    ({"action_repeat": True}, "action_repeat"),
    ({"reward_weights": {"trackng": 1.0}}, r"reward_weights.*did you mean 'tracking'"),
    ({"reward_weights": {"effort": -1.0}}, "reward_weights"),
    ({"reward_weights": [1.0]}, "reward_weights"),
    ({"render_mode": "rgb"}, "render_mode"),
    ({"width": 0}, "width"),
    ({"height": 10.5}, "height"),
    ({"ik_branch": "xyz"}, "ik_branch"),
    ({"trajectory": 42}, "trajectory"),
    ({"trajectory": "/nonexistent/trajectory.json"}, "trajectory"),
]


@pytest.mark.parametrize(("kwargs", "match"), BAD_KWARGS, ids=[str(k) for k, _ in BAD_KWARGS])
def test_invalid_kwargs_name_the_parameter(kwargs: dict, match: str) -> None:
    kwargs = {"trajectory": SHORT, "plant": "analytic", **kwargs}
    with pytest.raises(ValueError, match=match):
        gym.make("Puma560Avoid-v0", **kwargs)


def test_unknown_controller_param_is_rejected_in_self_motion_mode() -> None:
    with pytest.raises(ValueError, match="allowed parameters"):
        make("Puma560AvoidSelfMotion-v0", plant="analytic", controller_params={"lambdaa": 1.0})


def test_obstacle_inside_the_robot_base_is_rejected() -> None:
    for centre in [(0.0, 0.0, -0.3), (0.15, -0.1, -0.5), (0.0, 0.25, 0.0)]:
        with pytest.raises(ValueError, match=r"obstacle_centre .*inside the robot base"):
            make(plant="analytic", obstacle_centre=centre)
    # a large sphere beside the base reaches into it
    with pytest.raises(ValueError, match="inside the robot base"):
        make(plant="analytic", obstacle_centre=(0.5, 0.0, -0.4), obstacle_radius=0.35)
    with pytest.raises(ValueError, match="below the floor"):
        make(plant="analytic", obstacle_centre=(0.8, 0.0, -0.8))
    # the thesis obstacle and one just outside the base column are fine
    make(plant="analytic")
    make(plant="analytic", obstacle_centre=(-0.31, 0.0, -0.4))


def test_obstacle_touching_the_start_posture_is_rejected() -> None:
    from puma_gym.robot.kinematics import joint_origins

    env = make(plant="analytic")
    q0 = env.unwrapped._q0
    wrist = joint_origins(q0)[4]  # O4, the end of link 3 (the elbow hangs beside the base)
    outward = np.array([wrist[0], wrist[1], 0.0]) / np.hypot(wrist[0], wrist[1])
    with pytest.raises(ValueError, match=r"obstacle_centre .*intersect link [23] at the\s+start"):
        make(plant="analytic", obstacle_centre=wrist + 0.12 * outward)


def test_obstacle_offset_range_is_checked() -> None:
    with pytest.raises(ValueError, match=r"obstacle_offset_range .*inside the robot base"):
        make(plant="analytic", obstacle_offset_range=(0.3, 0.5, 0.1))
    make(plant="analytic", obstacle_offset_range=(0.05, 0.05, 0.05))


def test_unreachable_trajectory_is_rejected_naming_trajectory() -> None:
    base = SHORT.to_dict()
    far = dict(
        base, position={"t": [0.0, 0.2], "xyz": [base["position"]["xyz"][0], [1.5, 0.0, 0.3]]}
    )
    from puma_gym.task.trajectory import trajectory_from_dict

    with pytest.raises(ValueError, match=r"^trajectory is not reachable.*t = "):
        make(plant="analytic", trajectory=trajectory_from_dict(far))
    start_far = dict(base, position={"t": [0.0], "xyz": [[2.0, 0.0, 0.0]]})
    with pytest.raises(ValueError, match=r"^trajectory"):
        make(plant="analytic", trajectory=trajectory_from_dict(start_far))


def test_payload_beyond_the_static_torque_limits_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"^payload: holding 900.0 N .*joint \d"):
        make(plant="analytic", payload=900.0)
    with pytest.raises(ValueError, match=r"^payload_range: holding 950.0 N"):
        make(plant="analytic", payload_range=(0.0, 950.0))
    make(plant="analytic", payload=0.0)


def test_trajectory_from_a_json_path(tmp_path) -> None:
    path = tmp_path / "short.json"
    SHORT.save(path)
    env = make(plant="analytic", trajectory=str(path))
    assert isinstance(env.unwrapped.trajectory, Trajectory)
    assert env.unwrapped.trajectory == SHORT
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    with pytest.raises(ValueError, match="^trajectory"):
        make(plant="analytic", trajectory=bad)


def test_defaults_are_the_thesis_scenario() -> None:
    env = gym.make("Puma560Avoid-v0", plant="analytic").unwrapped
    assert env.trajectory is thesis_trajectory()
    np.testing.assert_array_equal(env.nominal_obstacle_centre, [-0.25, -0.5, -0.4])
    assert env.obstacle_radius == 0.1
    assert env.control_dt == 1e-3 and env.action_repeat == 1
    assert env.nominal_payload == 315.0 and env.mismatch_range == 0.0
    assert env.payload_range is None and env.obstacle_offset_range is None
    assert env.reachability.branch == env.unwrapped.trajectory.ik_branch == "ldf"


# ------------------------------------------------------------------------ reset options
@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"obstacle_center": [0, 0, 0]}, r"unknown keys \['obstacle_center'\].*did you mean"),
        ({"obstacle_centre": [0.0, 0.0]}, r"options\['obstacle_centre'\]"),
        ({"obstacle_centre": [0.0, 0.0, -0.3]}, r"options\['obstacle_centre'\].*robot base"),
        ({"obstacle_offset_range": [-1, 0, 0]}, r"options\['obstacle_offset_range'\]"),
        ({"payload": -1.0}, r"options\['payload'\]"),
        ({"obstacle_radius": 0.0}, r"options\['obstacle_radius'\]"),
        ({"obstacle_radius": 0.5}, r"options\['obstacle_radius'\]: .*robot base"),
        ({"obstacle_radius_range": [0.2]}, r"options\['obstacle_radius_range'\]"),
        ({"payload_range": [5.0, 1.0]}, r"options\['payload_range'\]"),
        ({"mismatch": 2.0}, r"options\['mismatch'\]"),
        ({"mismatch": {"inertia": 1.1}}, r"options\['mismatch'\] has unknown keys"),
        ({"mismatch": {"mass": 50.0}}, r"options\['mismatch'\]\['mass'\]"),
    ],
)
def test_reset_options_are_validated(options: dict, match: str) -> None:
    env = make(plant="analytic")
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)
    env.reset(seed=0)  # still usable


def test_reset_options_apply_to_the_episode() -> None:
    env = make(plant="analytic")
    _, info = env.reset(
        seed=0,
        options={
            "obstacle_centre": [-0.3, -0.55, -0.35],
            "payload": 200.0,
            "mismatch": {"mass": 1.2, "friction": 0.8},
        },
    )
    u = env.unwrapped
    np.testing.assert_array_equal(info["obstacle_centre"], [-0.3, -0.55, -0.35])
    assert info["payload"] == 200.0
    assert info["mismatch"] == {"mass": 1.2, "friction": 0.8, "payload": 1.0}
    assert u.plant.payload == 200.0 and u.plant.mass_scale == 1.2
    # the next reset without options is the nominal scenario again
    _, info = env.reset()
    np.testing.assert_array_equal(info["obstacle_centre"], [-0.25, -0.5, -0.4])
    assert info["payload"] == 315.0 and info["mismatch"]["mass"] == 1.0
    assert u.plant.mass_scale == 1.0


def test_randomisation_is_opt_in_and_seeded() -> None:
    env = make(
        plant="analytic",
        obstacle_offset_range=(0.05, 0.05, 0.02),
        payload_range=(100.0, 300.0),
        mismatch=0.2,
    )
    _, i1 = env.reset(seed=7)
    _, i2 = env.reset(seed=8)
    _, i3 = env.reset(seed=7)
    assert not np.array_equal(i1["obstacle_centre"], i2["obstacle_centre"])
    np.testing.assert_array_equal(i1["obstacle_centre"], i3["obstacle_centre"])
    assert i1["payload"] == i3["payload"] != i2["payload"]
    assert 100.0 <= i1["payload"] <= 300.0
    assert i1["mismatch"] == i3["mismatch"] != i2["mismatch"]
    assert all(0.8 <= v <= 1.2 for v in i1["mismatch"].values())
    assert env.unwrapped.plant.payload == pytest.approx(i3["payload"] * i3["mismatch"]["payload"])
    # through reset options on an env without randomisation
    plain = make(plant="analytic")
    _, j1 = plain.reset(
        seed=7,
        options={
            "mismatch": 0.2,
            "payload_range": (100.0, 300.0),
            "obstacle_offset_range": (0.05, 0.05, 0.02),
        },
    )
    assert j1["mismatch"] != {"mass": 1.0, "friction": 1.0, "payload": 1.0}
    assert not np.array_equal(j1["obstacle_centre"], [-0.25, -0.5, -0.4])


# ------------------------------------------------------------------------ call order, actions
def test_step_before_reset_and_after_the_end_raises() -> None:
    env = Puma560AvoidEnv(plant="analytic", trajectory=SHORT)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, dtype=np.float32))
    env.reset(seed=0)
    term = False
    while not term:  # zero torque: the arm falls, tracking bound
        _, _, term, trunc, info = env.step(np.zeros(6, dtype=np.float32))
        assert not trunc
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, dtype=np.float32))
    env.reset()
    env.step(np.zeros(6, dtype=np.float32))


BAD_ACTIONS = [
    (np.zeros(5, dtype=np.float32), "shape"),
    (np.zeros((1, 6), dtype=np.float32), "shape"),
    (np.zeros(7), "shape"),
    (0.0, "shape"),
    (np.array(["a"] * 6), "dtype"),
    (np.zeros(6, dtype=bool), "dtype"),
    (np.zeros(6, dtype=np.complex128), "dtype"),
    (np.array([None] * 6, dtype=object), "dtype"),
    (np.array([0, 0, np.nan, 0, 0, 0], dtype=np.float32), "finite"),
    (np.array([0, 0, 0, np.inf, 0, 0]), "finite"),
    (np.array([-np.inf, 0, 0, 0, 0, 0]), "finite"),
]


@pytest.mark.parametrize("mode", ["torque", "self_motion"])
@pytest.mark.parametrize(
    ("action", "match"), BAD_ACTIONS, ids=[m + str(i) for i, (_, m) in enumerate(BAD_ACTIONS)]
)
def test_bad_actions_raise_value_error(mode: str, action, match: str) -> None:
    env = make(plant="analytic", action_mode=mode)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    # the env is unchanged and still usable
    assert env.unwrapped._t == 0.0
    env.step(np.zeros(6, dtype=np.float32))


def test_out_of_range_actions_are_clipped_and_reported() -> None:
    for mode in ("torque", "self_motion"):
        env = make(plant="analytic", action_mode=mode)
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 5.0]))
        assert info["action_clipped"] is True
        _, _, _, _, info = env.step(np.array([0, 0, 0, 0, 0, 1.0]))
        assert info["action_clipped"] is False
    env = make(plant="analytic")
    env.reset(seed=0)
    _, _, _, _, info = env.step([-7.0, 0, 0, 0, 0, 0])  # lists are accepted
    assert info["tau_cmd"][0] == -TORQUE_LIMITS[0]


def test_obstacle_radius_randomisation() -> None:
    env = make(plant="analytic", obstacle_radius_range=(0.05, 0.15))
    radii = []
    for seed in range(5):
        _, info = env.reset(seed=seed)
        radii.append(info["obstacle_radius"])
        assert 0.05 <= info["obstacle_radius"] <= 0.15
        assert info["clearance_links"][2] == pytest.approx(info["D2"] - 0.075 - radii[-1])
        assert env.unwrapped.obstacle.radius == radii[-1]
    assert len(set(radii)) == 5
    mj = make(obstacle_radius_range=(0.05, 0.15))
    _, info = mj.reset(seed=1)
    assert mj.unwrapped.plant.obstacle_radius == info["obstacle_radius"] == radii[1]
    _, again = env.reset(seed=3)
    assert again["obstacle_radius"] == radii[3]
    _, info = env.reset(seed=0, options={"obstacle_radius": 0.12})
    assert info["obstacle_radius"] == 0.12
    plain = make(plant="analytic")
    _, info = plain.reset(seed=0)
    assert info["obstacle_radius"] == 0.1
    _, info = plain.reset(seed=0, options={"obstacle_radius_range": (0.02, 0.04)})
    assert 0.02 <= info["obstacle_radius"] <= 0.04


@settings(max_examples=60, deadline=None)
@given(
    arrays(
        np.float64,
        6,
        elements=st.floats(allow_nan=True, allow_infinity=True, width=64),
    )
)
def test_any_float_action_is_clipped_or_rejected(action: np.ndarray) -> None:
    env = _PROPERTY_ENV
    env.reset(seed=0)
    if not np.all(np.isfinite(action)):
        with pytest.raises(ValueError, match="finite"):
            env.step(action)
        return
    _, _, _, _, info = env.step(action)
    assert info["action_clipped"] is bool(np.any(np.abs(action) > 1.0))
    np.testing.assert_array_equal(info["tau_cmd"], np.clip(action, -1.0, 1.0) * TORQUE_LIMITS)


_PROPERTY_ENV = Puma560AvoidEnv(plant="analytic", trajectory=SHORT)
