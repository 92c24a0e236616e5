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
    with pytest.raises(CheckpointError, match=message.replace("(", r"\(")):
        load_agent(bad)


def test_a_gate_on_the_single_env_is_refused(tmp_path: Path) -> None:
    pytest.importorskip("stable_baselines3")
    from agents.train import ConfigError, train

    with pytest.raises(ConfigError, match="action_gate trains on the batched env"):
        train("sac", "redundant", 8, seed=0, out=tmp_path / "x", progress=False,
              eval_scenarios=0, overrides={"n_envs": 1, "action_gate": {"open_m": 0.05}})
