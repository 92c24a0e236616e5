"""``--agent-env``: a model file is evaluated only in the env it was trained for.

A ``model.zip`` without ``config.json`` names no env, and its observation size does not
decide one (the torque env ``Puma560Avoid-v0`` and the self-motion env
``Puma560AvoidSelfMotion-v0`` both have 36 entries): the CLI needs ``--agent-env ID``, the
env decides torque policy or self-motion residual, and the model's spaces must be that env's.
The model files are built here (SB3's zip layout; a real, untrained network where one is
loaded), nothing is trained.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import puma_gym
from leaderboard import registry
from leaderboard.__main__ import build_parser, main, prepare
from leaderboard.registry import AgentError

TORQUE_ID, SELF_MOTION_ID, REDUNDANT_ID = (
    "Puma560Avoid-v0",
    "Puma560AvoidSelfMotion-v0",
    "Puma560AvoidRedundant-v0",
)
QUICK = [
    "--quick", "--plant", "analytic", "--scenarios", "thesis", "--seeds", "0",
    "--jobs", "1", "--no-figures", "--no-progress", "--reps", "10",
]  # fmt: skip


def _env_shapes(env_id: str) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The spaces of the registered env itself (an independent source: the env is built)."""
    env = gym.make(env_id, plant="analytic")
    try:
        return tuple(env.observation_space.shape), tuple(env.action_space.shape)
    finally:
        env.close()


def _fake_zip(path: Path, obs: int, act: int = 6) -> Path:
    """A zip with the metadata layout of an SB3 PPO save (no weights: never fully loaded)."""
    data = {
        "policy_class": {"__module__": "stable_baselines3.common.policies"},
        "clip_range": 0.2,
        "observation_space": {"_shape": f"[{obs}]", "dtype": "float64"},
        "action_space": {"_shape": f"[{act}]", "dtype": "float32"},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("data", json.dumps(data))
    return path


def _real_ppo_zip(path: Path, obs: int) -> Path:
    """A plain ``model.save`` of an untrained PPO (what rl_zoo3 leaves: no config.json)."""
    sb3 = pytest.importorskip("stable_baselines3")
    from gymnasium import spaces

    class Env(gym.Env):
        observation_space = spaces.Box(-np.inf, np.inf, (obs,), np.float64)
        action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)

        def reset(self, seed=None, options=None):  # noqa: ANN001, ANN202
            return np.zeros(obs), {}

        def step(self, action):  # noqa: ANN001, ANN202
            return np.zeros(obs), 0.0, False, False, {}

    path.parent.mkdir(parents=True, exist_ok=True)
    model = sb3.PPO(
        "MlpPolicy", Env(), policy_kwargs={"net_arch": [8]}, n_steps=8, batch_size=8, device="cpu"
    )
    model.save(path)
    assert not (path.parent / "config.json").exists()
    return path


def _run(argv: list[str]) -> tuple[int, str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    return rc, err.getvalue()


def test_model_without_config_or_agent_env_is_refused(tmp_path: Path) -> None:
    n_obs = _env_shapes(TORQUE_ID)[0][0]
    assert _env_shapes(SELF_MOTION_ID)[0][0] == n_obs  # why the size cannot decide
    model = _fake_zip(tmp_path / "zoo" / "ppo.zip", n_obs)
    out = tmp_path / "out"
    rc, err = _run([*QUICK, "--agent", str(model), "--out", str(out)])
    assert rc == 2
    assert err.startswith("error: ") and str(model) in err
    assert "no config.json" in err and "--agent-env" in err
    assert TORQUE_ID in err and SELF_MOTION_ID in err  # both fit: named, not guessed
    assert not out.exists()  # nothing written


def test_torque_model_with_agent_env_runs_as_torque_policy(tmp_path: Path) -> None:
    n_obs = _env_shapes(TORQUE_ID)[0][0]
    model = _real_ppo_zip(tmp_path / "zoo" / "ppo.zip", n_obs)
    out = tmp_path / "out"
    argv = [*QUICK, "--agent", str(model), "--agent-env", TORQUE_ID, "--out", str(out)]
    args = build_parser().parse_args(argv)
    args.argv = argv
    cells, _, _ = prepare(args)
    assert cells and {c.env_id for c in cells} == {TORQUE_ID}
    assert {c.agent.action_mode for c in cells} == {"torque"}
    assert {c.env_kwargs()["action_mode"] for c in cells} == {"torque"}
    assert {c.agent.algo for c in cells} == {"PPO"}
    # the env the cell builds is the torque env with the model's spaces
    env = gym.make(cells[0].env_id, **cells[0].env_kwargs())
    try:
        assert env.unwrapped.action_mode == "torque"
        policy = registry.load_policy(cells[0].agent)
        policy.check_env(env)
    finally:
        env.close()
    rc, err = _run(argv)
    assert rc == 0, err
    with open(out / "leaderboard.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["ok"], rows
    assert rows[0]["scenario"] == "thesis" and rows[0]["agent"].startswith("user:")


def test_model_whose_spaces_do_not_fit_the_env_is_refused(tmp_path: Path) -> None:
    (n_thesis,), _ = _env_shapes(TORQUE_ID)
    (n_pos,), _ = _env_shapes(REDUNDANT_ID)
    assert n_thesis != n_pos
    model = _fake_zip(tmp_path / "pos.zip", n_pos)
    out = tmp_path / "out"
    rc, err = _run([*QUICK, "--agent", str(model), "--agent-env", TORQUE_ID, "--out", str(out)])
    assert rc == 2 and str(model) in err
    assert f"observation shape ({n_thesis},)" in err and f"observation shape ({n_pos},)" in err
    assert not out.exists()
    # the action space counts too
    act3 = _fake_zip(tmp_path / "act3.zip", n_thesis, act=3)
    with pytest.raises(AgentError, match=r"act3.zip.*action shape \(6,\).*action shape \(3,\)"):
        registry.validate_agent(registry.resolve_agents([str(act3)], agent_env=TORQUE_ID)[0])
    # the same position-task model fits the redundant env (self-motion)
    spec = registry.resolve_agents([str(model)], agent_env=REDUNDANT_ID)[0]
    done = registry.validate_agent(spec, full_load=False)
    assert (done.env_id, done.action_mode, done.task) == (REDUNDANT_ID, "self_motion", "position")


def test_unknown_agent_env_is_refused_with_a_suggestion(tmp_path: Path) -> None:
    model = _fake_zip(tmp_path / "m.zip", _env_shapes(TORQUE_ID)[0][0])
    out = tmp_path / "out"
    rc, err = _run([*QUICK, "--agent", str(model), "--agent-env", "Puma560Avoid-v1", "--out",
                    str(out)])  # fmt: skip
    assert rc == 2 and "--agent-env 'Puma560Avoid-v1'" in err
    assert f"did you mean {TORQUE_ID}" in err
    assert all(i in err for i in puma_gym.ENV_IDS)
    assert not out.exists()
    # --agent-env without a model file is not silently ignored
    rc, err = _run([*QUICK, "--agent", "smc_mdi1/none", "--agent-env", TORQUE_ID, "--out",
                    str(out)])  # fmt: skip
    assert rc == 2 and "--agent-env" in err and "model file" in err
    assert not out.exists()


def test_config_env_id_wins_and_a_conflicting_agent_env_is_an_error(tmp_path: Path) -> None:
    n_obs = _env_shapes(SELF_MOTION_ID)[0][0]
    folder = tmp_path / "ckpt"
    _fake_zip(folder / "model.zip", n_obs)
    (folder / "config.json").write_text(
        json.dumps({"algo": "PPO", "env_id": SELF_MOTION_ID, "env_kwargs": {"task": "thesis"}})
    )
    out = tmp_path / "out"
    rc, err = _run([*QUICK, "--agent", str(folder), "--agent-env", TORQUE_ID, "--out", str(out)])
    assert rc == 2 and str(folder / "model.zip") in err
    assert f"env_id {SELF_MOTION_ID!r}" in err and f"--agent-env is {TORQUE_ID!r}" in err
    assert not out.exists()
    # the same --agent-env as the config's, or none: the config's env
    for agent_env in (SELF_MOTION_ID, None):
        spec = registry.resolve_agents([str(folder)], agent_env=agent_env)[0]
        assert (spec.env_id, spec.action_mode) == (SELF_MOTION_ID, "self_motion")
    # a config.json without env_id needs --agent-env as well
    (folder / "config.json").write_text(json.dumps({"algo": "PPO"}))
    with pytest.raises(AgentError, match="config.json has no env_id.*--agent-env"):
        registry.validate_agent(registry.resolve_agents([str(folder)])[0], full_load=False)
    spec = registry.resolve_agents([str(folder)], agent_env=TORQUE_ID)[0]
    assert (spec.env_id, spec.action_mode) == (TORQUE_ID, "torque")
    # a config whose action_mode contradicts its env
    (folder / "config.json").write_text(
        json.dumps({"algo": "PPO", "env_id": TORQUE_ID, "action_mode": "self_motion"})
    )
    with pytest.raises(AgentError, match="action_mode 'self_motion'.*'torque'"):
        registry.resolve_agents([str(folder)])
