"""The residual agents' proximity gate (agents.gate): its clearance against the project's
capsule clearance, its reading of env observations, its errors, and gated checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agents.gate import ProximityGate, gate_action, predicted_clearance
from puma_gym.task.obstacle import Obstacle, capsule_clearance


def _brute(q, qd, c, v, r, taus) -> float:
    """Smallest clearance over the instants by the scalar reference, one config at a time."""
    return min(
        min(capsule_clearance(q + qd * t, Obstacle(c + v * t, r)).values()) for t in taus
    )


def test_predicted_clearance_is_the_capsule_clearance_at_the_extrapolated_instants() -> None:
    # The same closed form in both (vectorised here, scalar floats there): they agree to
    # rounding, 1e-12 m on lengths of ~1 m.
    rng = np.random.default_rng(0)
    n = 200
    q = rng.uniform(-2.5, 2.5, (n, 6))
    qd = rng.uniform(-1.0, 1.0, (n, 6))
    c = rng.uniform(-0.7, 0.7, (n, 3))
    v = rng.uniform(-0.3, 0.3, (n, 3))
    r = rng.uniform(0.05, 0.2, n)
    taus = np.linspace(0.0, 0.5, 6)
    got = predicted_clearance(q, qd, c, v, r, taus)
    want = np.array([_brute(q[i], qd[i], c[i], v[i], r[i], taus) for i in range(n)])
    np.testing.assert_allclose(got, want, rtol=0.0, atol=1e-12)


def _env_obs(steps: int, **options):
    import gymnasium as gym

    import puma_gym  # noqa: F401

    env = gym.make("Puma560Avoid-v0", plant="analytic", action_mode="self_motion", task="position",
                   reference_mode="clik", action_repeat=40, moving_obstacle=True)
    obs, info = env.reset(seed=0, options=options or None)
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.zeros(6, dtype=np.float32))
    env.close()
    return obs, info


def test_the_gate_reads_the_observation_it_is_given() -> None:
    # At tau = 0 the gate's clearance is the env's own (recovered radius included): the
    # observation is float32 (relative rounding 6e-8 on entries of ~1), so 1e-6 m.
    obs, info = _env_obs(20, obstacle_centre=[-0.25, -0.5, -0.4], obstacle_radius=0.12)
    gate = ProximityGate(open_m=0.5, full_m=0.0, horizon_s=0.0, samples=1)
    g = gate(obs)
    clear = min(np.asarray(info["clearance"]).ravel())
    assert g.shape == (1,)
    assert g[0] == pytest.approx((0.5 - clear) / 0.5, abs=1e-6 / 0.5)


def test_a_closed_gate_gives_exactly_zero_and_an_open_one_passes_the_action() -> None:
    obs, _ = _env_obs(1)
    far = ProximityGate(open_m=-1.0, full_m=-2.0)  # no clearance is below -1 m
    near = ProximityGate(open_m=10.0, full_m=5.0)  # every clearance is below 5 m
    a = np.array([0.3, -2.0, 0.5, 0.1, 0.0, 1.0], dtype=np.float32)
    assert np.array_equal(gate_action(far, obs, a), np.zeros(6, dtype=np.float32))
    np.testing.assert_array_equal(gate_action(near, obs, a), np.clip(a, -1, 1))
    batch = np.stack([obs, obs])
    out = gate_action(near, batch, np.stack([a, -a]))
    assert out.shape == (2, 6) and out.dtype == np.float32


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"open_m": 0.02, "full_m": 0.05}, "open_m"),
        ({"open_m": float("nan")}, "open_m"),
        ({"horizon_s": -0.1}, "horizon_s"),
        ({"samples": 0}, "samples"),
        ({"samples": 2.5}, "samples"),
        ({"full_m": True}, "full_m"),
    ],
)
def test_bad_gate_settings_are_refused_by_name(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ProximityGate(**kwargs)


def test_unknown_gate_keys_and_wrong_observations_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown keys.*width"):
        ProximityGate.from_dict({"open_m": 0.05, "width": 3})
    with pytest.raises(ValueError, match="observations must have"):
        ProximityGate()(np.zeros(7))


@pytest.fixture(scope="module")
def gated_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("stable_baselines3")
    from agents.train import train

    out = tmp_path_factory.mktemp("ckpt") / "sac_gated"
    train("sac", "redundant", 64, seed=0, out=out, progress=False, eval_scenarios=0,
          overrides={"policy_kwargs": {"net_arch": [16, 16], "log_std_init": -3.0},
                     "buffer_size": 200, "n_envs": 4, "train_freq": [4, "step"],
                     "gradient_steps": 2,
                     "action_gate": {"open_m": 0.3, "full_m": 0.1, "horizon_s": 0.2, "samples": 3}})
    return out


def test_a_gated_checkpoint_records_and_applies_its_gate(gated_checkpoint: Path) -> None:
    from agents.loading import load_agent

    cfg = json.loads((gated_checkpoint / "config.json").read_text())
    assert cfg["action_gate"] == {"open_m": 0.3, "full_m": 0.1, "horizon_s": 0.2, "samples": 3,
                                  "task": "position"}
    agent = load_agent(gated_checkpoint, task="position")
    assert agent.gate == ProximityGate(open_m=0.3, full_m=0.1, horizon_s=0.2, samples=3)
    obs, _ = _env_obs(20)
    raw, _ = agent.policy.predict(obs, deterministic=True)
    got, _ = agent.predict(obs)
    np.testing.assert_array_equal(got, gate_action(agent.gate, obs, raw))


@pytest.mark.parametrize(
    ("gate", "message"),
    [
        ({"open_m": 0.01, "full_m": 0.05}, "action_gate: gate open_m"),
        ({"open_m": 0.05, "task": "thesis"}, "action_gate task 'thesis' is not env_kwargs.task"),
        ([1, 2], "action_gate: gate must be a mapping"),
        ({"kind": "oracle"}, "action_gate: gate kind must be one of ['foresight', 'proximity']"),
        ({"kind": "foresight", "prior_gain": 2.0, "self_motion_scale": 0.25, "task": "position"},
         "action_gate self_motion_scale 0.25 is not env_kwargs.self_motion_scale 0.5"),
        ({"kind": "foresight", "tool_length": 0.07, "task": "position"},
         "action_gate tool_length 0.07 is not the interface's tool_length"),
    ],
)
def test_a_bad_gate_in_config_json_is_refused_naming_it(
    gated_checkpoint: Path, tmp_path: Path, gate: object, message: str
) -> None:
    import shutil

    from agents.loading import CheckpointError, load_agent

    bad = tmp_path / "bad"
    shutil.copytree(gated_checkpoint, bad)
    cfg = json.loads((bad / "config.json").read_text())
    cfg["action_gate"] = gate
    (bad / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(CheckpointError, match=message.replace("(", r"\(").replace("[", r"\[")):
        load_agent(bad)


def test_a_foresight_gate_in_config_json_is_loaded_and_applied(gated_checkpoint: Path, tmp_path: Path) -> None:
    import shutil

    from agents.gate import ForesightGate
    from agents.loading import load_agent

    ckpt = tmp_path / "foresight"
    shutil.copytree(gated_checkpoint, ckpt)
    cfg = json.loads((ckpt / "config.json").read_text())
    cfg["action_gate"] = {"kind": "foresight", "open_m": 0.3, "full_m": 0.1, "task": "position"}
    (ckpt / "config.json").write_text(json.dumps(cfg))
    agent = load_agent(ckpt, task="position")
    assert agent.gate == ForesightGate(open_m=0.3, full_m=0.1)
    obs, _ = _env_obs(20)
    raw, _ = agent.policy.predict(obs, deterministic=True)
    got, _ = agent.predict(obs)
    np.testing.assert_array_equal(got, gate_action(agent.gate, obs, raw))


def test_a_gate_on_the_single_env_is_refused(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from agents.train import ConfigError, train

    with pytest.raises(ConfigError, match="action_gate trains on the batched env"):
        train("sac", "redundant", 8, seed=0, out=tmp_path / "x", progress=False,
              eval_scenarios=0, overrides={"n_envs": 1, "action_gate": {"open_m": 0.05}})


# ---------------------------------------------------------------------------------------
# The foresight gate
# ---------------------------------------------------------------------------------------

POOL_V3 = Path(__file__).resolve().parents[2] / "agents/pools/train_pool_v3.json"


def _near_options(k: int) -> dict:
    entries = [e for e in json.loads(POOL_V3.read_text())["entries"] if e["tier"] == "near"]
    return entries[k]["options"]


def _zero_then(actions: dict[int, np.ndarray], options: dict, steps: int = 200):
    """Observations and clearances (the env's own, info) of one episode of the agents'
    interface: the actions at the given steps, zero otherwise."""
    import gymnasium as gym

    import puma_gym

    env = gym.make("Puma560AvoidRedundant-v0", moving_obstacle=True, **puma_gym.SELF_MOTION_INTERFACE)
    obs, info = env.reset(seed=0, options=options)
    o, c = [obs], [info["clearance"]]
    for k in range(steps):
        obs, _, term, trunc, info = env.step(actions.get(k, np.zeros(6, np.float32)))
        o.append(obs)
        c.append(info["clearance"])
        if term or trunc:
            break
    env.close()
    return np.array(o), np.array(c)


@pytest.mark.parametrize("k", [0, 5])
def test_foresight_prediction_is_the_zero_input_future(k: int) -> None:
    """With a zero input the arm follows the nominal run, so the gate's predicted clearance
    over the next 1.2 s (31 instants 40 ms apart: the env steps) is the minimum of the
    clearances the env then reports at those steps. Measured 2.0e-7 m (the plant follows
    the CLIK reference to ~1e-6 rad, the prediction is the reference); bound 1e-5 m."""
    from agents.gate import ForesightGate

    gate = ForesightGate(horizon_s=1.2, samples=31)
    obs, clear = _zero_then({}, _near_options(k))
    pred, on_path = gate.predicted_clearance(obs)
    assert on_path.all()
    for i in range(0, len(obs) - 31, 10):
        assert abs(pred[i] - clear[i : i + 31].min()) < 1e-5, i


def test_foresight_prediction_after_a_self_motion_is_within_its_model_error() -> None:
    """After a self-motion (0.6 s of a constant action) the gate holds the arm's tilt of
    the approach axis; a zero input's CLIK reference does not keep it exactly, so the
    prediction is a model, not the future: measured 7.6-9.2 mm from the env's clearances
    over 1.2 s on near entries 0-5 (this test runs entry 0); bound 2 cm (a quarter of the
    default open_m)."""
    from agents.gate import ForesightGate

    gate = ForesightGate(horizon_s=1.2, samples=31)
    push = {k: np.array([0.3, -0.2, 0.2, 0.5, 0.3, -0.4], np.float32) for k in range(10, 25)}
    obs, clear = _zero_then(push, _near_options(0))
    pred, _ = gate.predicted_clearance(obs)
    err = [abs(pred[i] - clear[i : i + 31].min()) for i in range(30, len(obs) - 31, 5)]
    assert max(err) < 0.02


def test_approach_tilt_recovers_the_planners_offset() -> None:
    """The tilt the gate reads from a configuration is the planner's orientation offset
    (rotations about base x then y) that produced it: planned paths with known offsets,
    the tilt of their wrist centres' approach axes against the nominal run's, to 1e-9 rad."""
    from agents.gate import approach_tilt
    from leaderboard import planner
    from puma_gym.robot.kinematics import tool_pose
    from puma_gym.task.obstacle import link_points

    nom = planner.nominal_run("position")
    coef = np.array([[0.1, 0.3, -0.2, 0.4, 0.1, -0.3], [-0.2, 0.2, 0.3, -0.1, 0.2, 0.1]])
    q = planner.planned_path(nom, coef)
    _, ang = planner._offset_rotations("position", coef, len(nom.t), float(nom.t[-1]))
    ks = np.arange(0, len(q), 37)
    p = np.array([tool_pose(q[k], nom.tool_length)[:3, 3] for k in ks])
    _, _, o4 = link_points(q[ks])
    m = (p - o4) / np.linalg.norm(p - o4, axis=1, keepdims=True)
    a, b = approach_tilt(nom.tool[ks, :3, 2], m)
    assert np.allclose(a, ang[ks, 0], atol=1e-9) and np.allclose(b, ang[ks, 1], atol=1e-9)


def test_foresight_gate_closes_off_the_thesis_path_and_opens_before_a_collision() -> None:
    from agents.gate import ForesightGate

    gate = ForesightGate()
    obs, clear = _zero_then({}, _near_options(0), steps=5)
    from puma_gym.envs.observation import ObservationLayout

    s = ObservationLayout(3, True).slices()
    off = obs.copy()
    off[:, s["task_desired"]] += 0.002  # X_d 2 mm (divisor 1 m) off the thesis path
    c, on_path = gate.predicted_clearance(off)
    assert not on_path.any() and np.all(np.isinf(c)) and np.all(gate(off) == 0.0)
    # the same observations on the path, with the obstacle (radius recovered from the
    # observed distance and clearance) grown past the predicted clearance: fully open
    grown = obs.copy()
    grown[:, s["clearance"]] -= 0.5 / 0.4  # radius + 0.5 m (distance divisor 0.4 m)
    assert np.all(gate(grown) == 1.0) and np.all(gate(obs) == 0.0)


def test_foresight_gate_bad_input_names_the_field() -> None:
    from agents.gate import ForesightGate, gate_from_dict

    with pytest.raises(ValueError, match="task must be 'position'"):
        ForesightGate(task="vertical_free")
    with pytest.raises(ValueError, match="path_tolerance_m must be a positive"):
        ForesightGate(path_tolerance_m=0.0)
    with pytest.raises(ValueError, match="gate kind must be one of"):
        gate_from_dict({"kind": "oracle"})
    with pytest.raises(ValueError, match=r"unknown keys \['samplez'\]"):
        gate_from_dict({"kind": "foresight", "samplez": 3})
    with pytest.raises(ValueError, match="open_m must be above full_m"):
        gate_from_dict({"kind": "foresight", "open_m": 0.01, "full_m": 0.02})
    g = gate_from_dict({"kind": "foresight", "horizon_s": 1.0})
    assert isinstance(g, ForesightGate) and gate_from_dict(g.to_dict()) == g
    assert type(gate_from_dict({"open_m": 0.1})) is ProximityGate  # the default kind


def test_the_prior_is_method_3s_direction_and_a_closed_gate_still_gives_zero() -> None:
    """ForesightGate(prior_gain=k): where the gate is open the action is g * clip(prior +
    residual, -1, 1) with prior = the thesis's repulsive velocity (no energy term) at the
    env's true q and obstacle, times k, over the action scale; where it is closed, exactly
    zero whatever the residual. The prior reads q and the obstacle from the (float64)
    observation, the radius recovered from the observed distance and clearance: measured
    8.9e-16 of an action unit; bound 1e-10 (rounding of the recovered radius)."""
    import gymnasium as gym

    import puma_gym
    from agents.gate import ForesightGate
    from puma_gym.avoidance.repulsive_velocity import RepulsiveVelocity
    from puma_gym.robot.kinematics import geometric_jacobian
    from puma_gym.task.obstacle import Obstacle

    env = gym.make("Puma560AvoidRedundant-v0", moving_obstacle=True, **puma_gym.SELF_MOTION_INTERFACE)
    obs, info = env.reset(seed=0, options=_near_options(0))
    for _ in range(60):
        obs, _, _, _, info = env.step(np.zeros(6, np.float32))
    env.close()
    scale = puma_gym.SELF_MOTION_INTERFACE["self_motion_scale"]
    gate = ForesightGate(open_m=5.0, full_m=4.0, prior_gain=3.0, self_motion_scale=scale)  # open
    method = RepulsiveVelocity(Obstacle(info["obstacle_centre"], info["obstacle_radius"]), energy_term=False)
    want = method.velocity(info["q"], geometric_jacobian(info["q"])[:3]) * 3.0 / scale
    got = gate.prior_action(obs, np.array([True]))[0]
    assert np.max(np.abs(got - want)) < 1e-10 and np.max(np.abs(want)) > 1e-3
    residual = np.full(6, 0.2)
    np.testing.assert_allclose(gate_action(gate, obs, residual), np.clip(got + 0.2, -1, 1), atol=1e-6)  # float32 out
    closed = ForesightGate(open_m=-1.0, full_m=-2.0, prior_gain=3.0)
    assert np.all(gate_action(closed, obs, residual) == 0.0)
    with pytest.raises(ValueError, match="prior_gain must be a finite number >= 0"):
        ForesightGate(prior_gain=-1.0)
    with pytest.raises(ValueError, match=r"self_motion_scale must be a positive finite number \(rad/s\)"):
        ForesightGate(self_motion_scale=0.0)


def test_foresight_gate_stays_closed_on_non_finite_observations_and_refuses_a_bad_kind() -> None:
    """A NaN or inf anywhere in an observation predicts nothing (closed, as off the path),
    the other rows of the batch are unaffected; a kind that is not a string is refused by
    name; ForesightGate.from_dict reads its own to_dict."""
    from agents.gate import ForesightGate, gate_from_dict

    gate = ForesightGate(open_m=5.0, full_m=4.0)  # open wherever it predicts
    obs, _ = _zero_then({}, _near_options(0), steps=3)
    bad = obs.copy()
    bad[1, 0] = np.nan
    bad[2, 31] = np.inf  # the phase
    g = gate(bad)
    assert g[0] == 1.0 and g[1] == 0.0 and g[2] == 0.0 and g[3] == 1.0
    with pytest.raises(ValueError, match="gate kind must be one of"):
        gate_from_dict({"kind": ["foresight"]})
    assert ForesightGate.from_dict(gate.to_dict()) == gate
    with pytest.raises(ValueError, match="gate kind must be 'foresight' here"):
        ForesightGate.from_dict({"kind": "proximity"})
