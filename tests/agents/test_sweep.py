"""``python -m agents.sweep``: bad input, a local sweep, resuming, Ray (tiny budgets).

Each training run is 50 env steps of 2 batched envs without periodic evaluation: the
point is the sweep's bookkeeping (folders, resume, executors), and that a sweep's run is
the run ``agents.train`` makes with the same arguments (same weights, same config).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from agents import sweep  # noqa: E402
from agents.train import build_parser as train_parser  # noqa: E402
from agents.train import train  # noqa: E402

TINY = [
    "--timesteps",
    "50",
    "--eval-scenarios",
    "0",
    "--hp",
    "n_envs=2",
    "--hp",
    "sac:gradient_steps=1",
    "--hp",
    "ppo:n_steps=25",
    "--hp",
    "ppo:batch_size=50",
    "--hp",
    "ppo:n_epochs=1",
]
SAC_TINY = {"n_envs": 2, "gradient_steps": 1}
# config.json entries that differ between two runs of the same training
_RUN_LOCAL = {"wall_time_s", "command", "git_dirty"}


def _weights(path: Path, algo: str = "sac") -> dict:
    import stable_baselines3 as sb3

    cls = {"sac": sb3.SAC, "ppo": sb3.PPO}[algo]
    return cls.load(path, device="cpu").policy.state_dict()


def _assert_same_weights(a: Path, b: Path, algo: str = "sac") -> None:
    wa, wb = _weights(a, algo), _weights(b, algo)
    assert wa.keys() == wb.keys()
    for k in wa:
        assert (wa[k] == wb[k]).all(), k  # bitwise: same seed, one torch thread, same env


def _config(run: Path) -> dict:
    cfg = json.loads((run / "config.json").read_text())
    return {k: v for k, v in cfg.items() if k not in _RUN_LOCAL}


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--algos", "dqn"], "--algos"),
        (["--algos", "sac,sac"], "--algos"),
        (["--tasks", "easy"], "--tasks"),
        (["--seeds", "3-1"], "--seeds"),
        (["--seeds", "a"], "--seeds"),
        (["--seeds", "0,0"], "--seeds"),
        (["--jobs", "0"], "--jobs"),
        (["--timesteps", "0"], "--timesteps"),
        (["--threads", "0"], "--threads"),
        (["--eval-freq", "-1"], "--eval-freq"),
        (["--ray-address", "auto"], "--ray-address"),
        (["--hp", "learning_rate"], "--hp"),
        (["--hp", "td3:gamma=0.9"], "--hp"),
        (["--hp", "not_an_argument=1"], "--hp"),
        (["--hp", "sac:gae_lambda=0.9"], "--hp"),  # a PPO argument given to SAC
    ],
)
def test_bad_input_exits_2_naming_the_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], option: str
) -> None:
    rc = sweep.main(["--out", str(tmp_path / "sw"), "--dry-run", *argv])  # never trains
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and option in err, err
    assert not (tmp_path / "sw").exists()  # refused before anything is written


def test_argparse_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        sweep.main(["--out", "x", "--executor", "slurm"])
    assert exc.value.code == 2 and "--executor" in capsys.readouterr().err


def test_seed_lists() -> None:
    assert sweep.parse_seeds("0-2,10") == [0, 1, 2, 10]
    assert sweep.parse_seeds("4") == [4]


def test_local_sweep_is_agents_train_and_resumes(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sw"
    argv = ["--algos", "sac", "--seeds", "0,1", "--out", str(out), *TINY]
    assert sweep.main(argv) == 0
    runs = {p.name for p in out.iterdir() if p.is_dir()} - {sweep.LOG_DIR}
    assert runs == {"sac_redundant_s0", "sac_redundant_s1"}
    s0 = out / "sac_redundant_s0"
    assert {p.name for p in s0.iterdir()} >= set(sweep._RUN_FILES) | {"progress.csv"}

    # the same run through agents.train: same weights, same config (but wall time, command)
    direct = train(
        "sac", "redundant", 50, 0, out=tmp_path / "direct", overrides=SAC_TINY,
        progress=False, eval_scenarios=0,
    )  # fmt: skip
    _assert_same_weights(s0 / "model.zip", direct / "model.zip")
    assert _config(s0) == _config(direct)
    # the recorded command is the agents.train command line of this run alone
    cmd = json.loads((s0 / "config.json").read_text())["command"]
    assert cmd[:3] == ["python", "-m", "agents.train"]
    args = train_parser().parse_args(cmd[3:])
    assert (args.algo, args.task, args.seed, args.timesteps) == ("sac", "redundant", 0, 50)
    assert args.out == s0 and args.eval_scenarios == 0
    assert sorted(args.hp) == sorted(["n_envs=2", "gradient_steps=1"])

    # without --resume an existing sweep folder is refused
    capsys.readouterr()
    assert sweep.main(argv) == 2
    assert "--resume" in capsys.readouterr().err

    # --resume: the complete run is left alone, the interrupted one is trained again
    (out / "sac_redundant_s1" / "evaluations.json").unlink()
    (out / "sac_redundant_s1" / "stale.txt").write_text("from the interrupted run")
    t0 = os.stat(s0 / "config.json").st_mtime_ns
    assert sweep.main([*argv, "--resume"]) == 0
    assert os.stat(s0 / "config.json").st_mtime_ns == t0
    assert sweep.run_complete(out / "sac_redundant_s1")
    assert not (out / "sac_redundant_s1" / "stale.txt").exists()
    rec = json.loads((out / sweep.SWEEP_FILE).read_text())
    assert rec["status"] == "complete"
    assert rec["runs"]["sac_redundant_s0"]["status"] == "skipped (complete)"
    assert rec["runs"]["sac_redundant_s1"]["status"] == "ok"

    # a complete folder of another plan (here: another budget) is not silently reused
    capsys.readouterr()
    other = [a if a != "50" else "60" for a in argv]
    assert sweep.main([*other, "--resume"]) == 2
    assert "not the planned" in capsys.readouterr().err


def test_failed_run_is_recorded_and_the_others_go_on(tmp_path: Path) -> None:
    # --plant mujoco with n_envs=2: agents.train refuses it when the run starts
    out = tmp_path / "sw"
    rc = sweep.main(["--algos", "sac", "--out", str(out), "--plant", "mujoco", *TINY])
    assert rc == 1
    rec = json.loads((out / sweep.SWEEP_FILE).read_text())
    assert rec["runs"]["sac_redundant_s0"]["status"] == "failed"
    assert "analytic" in rec["runs"]["sac_redundant_s0"]["error"]
    assert "Traceback" in (out / sweep.LOG_DIR / "sac_redundant_s0.log").read_text()


def test_ray_executor_runs_the_same_training(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'puma-gym[ray]')")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    out = tmp_path / "ray"
    argv = ["--algos", "sac,ppo", "--seeds", "0", "--out", str(out), *TINY]
    assert sweep.main([*argv, "--executor", "ray", "--jobs", "2"]) == 0
    for name in ("sac_redundant_s0", "ppo_redundant_s0"):
        assert sweep.run_complete(out / name), name
    direct = train(
        "sac", "redundant", 50, 0, out=tmp_path / "direct", overrides=SAC_TINY,
        progress=False, eval_scenarios=0,
    )  # fmt: skip
    _assert_same_weights(out / "sac_redundant_s0" / "model.zip", direct / "model.zip")
    assert _config(out / "sac_redundant_s0") == _config(direct)
    rec = json.loads((out / sweep.SWEEP_FILE).read_text())
    assert rec["executor"] == "ray" and rec["status"] == "complete"
