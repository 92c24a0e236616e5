"""Learned agents: a checkpoint written by ``agents.train`` is discovered as ``learned/<name>``
and evaluated (real env, quick episode) through ``agents.loading.load_agent``; the same model
given as ``--agent path/to/model.zip``. Nothing in the model file is unpickled."""

from __future__ import annotations

import contextlib
import csv
import io
import shutil
from pathlib import Path

import pytest

from leaderboard import registry
from leaderboard.__main__ import build_parser, main, prepare

QUICK = [
    "--quick", "--plant", "analytic", "--scenarios", "thesis-position", "--seeds", "0",
    "--jobs", "1", "--no-figures", "--no-progress", "--reps", "10",
]  # fmt: skip


def _run(argv: list[str]) -> tuple[int, list[dict[str, str]], str]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(argv)
    out = Path(argv[argv.index("--out") + 1])
    rows = []
    if (out / "leaderboard.csv").exists():
        with open(out / "leaderboard.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
    return rc, rows, err.getvalue()


def test_checkpoint_is_discovered_and_loaded_safely(checkpoints: Path) -> None:
    names = [a.name for a in registry.all_agents()]
    assert "learned/sac_tiny" in names and not any("not_an_agent" in n for n in names)
    (spec,) = [a for a in registry.all_agents() if a.kind == "sb3"]
    assert spec.env_id == "Puma560AvoidRedundant-v0" and spec.task == "position"
    assert spec.action_mode == "self_motion" and spec.controller == "smc_mdi1"
    checked = registry.validate_agent(spec)  # full load, by agents.loading.load_agent
    assert checked.algo == "SAC"
    policy = registry.load_policy(checked)
    from agents.loading import ResidualAgent

    assert isinstance(policy, ResidualAgent)
    moving = spec.env_kwargs.get("moving_obstacle") is True  # the hyperparameters' interface
    assert policy.observation_shape == (registry.expected_observation_size("position", moving),)


def test_learned_agent_is_evaluated_by_the_cli(checkpoints: Path, tmp_path: Path) -> None:
    rc, rows, err = _run([*QUICK, "--agent", "learned/*", "--out", str(tmp_path / "out")])
    assert rc == 0, err
    (row,) = rows
    assert row["agent"] == "learned/sac_tiny" and row["kind"] == "sb3"
    assert row["status"] == "ok", row["error"]
    assert row["task"] == "position" and float(row["env_steps"]) > 0


def test_user_model_zip_on_the_command_line(trained: Path, tmp_path: Path) -> None:
    model = tmp_path / "mine" / "model.zip"
    model.parent.mkdir()
    shutil.copy(trained / "model.zip", model)
    shutil.copy(trained / "config.json", model.parent / "config.json")
    rc, rows, err = _run([*QUICK, "--agent", str(model), "--out", str(tmp_path / "out")])
    assert rc == 0, err
    (row,) = rows
    assert row["agent"].startswith("user:") and row["agent"].endswith("mine/model")
    assert row["status"] == "ok", row["error"]


def test_default_set_skips_a_learned_agent_without_scenarios_of_its_task(
    checkpoints: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``make leaderboard`` (--scenarios thesis) with a position-task checkpoint shipped:
    the agent is skipped with a note, not an error; asked for by name it is an error."""
    argv = ["--scenarios", "thesis", "--seeds", "0", "--out", str(tmp_path / "out")]
    args = build_parser().parse_args(argv)
    args.argv = argv
    cells, _, _ = prepare(args)
    assert "learned/sac_tiny" not in {c.agent.name for c in cells} and len(cells) > 28
    assert "learned/sac_tiny" in capsys.readouterr().err
    quick_thesis = [("thesis" if a == "thesis-position" else a) for a in QUICK]
    rc, _, err = _run(
        [*quick_thesis, "--agent", "learned/sac_tiny", "--out", str(tmp_path / "out2")]
    )
    assert rc == 2 and "has no scenario of its task" in err
    assert not (tmp_path / "out").exists() and not (tmp_path / "out2").exists()


class _OpensAFile:
    """Unpickling this creates ``path``: proof that a loader ran code from the model file."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return (open, (str(self.path), "w"))


def test_code_pickled_in_a_model_file_never_runs(trained: Path, tmp_path: Path) -> None:
    """B22: --agent x.zip is validated and loaded by agents.loading.load_agent, which reads
    the zip's data as JSON and never decodes its ':serialized:' (cloudpickle) entries."""
    import base64
    import json
    import pickle
    import zipfile

    marker = tmp_path / "PWNED"
    folder = tmp_path / "evil"
    folder.mkdir()
    shutil.copy(trained / "config.json", folder / "config.json")
    with zipfile.ZipFile(trained / "model.zip") as src:
        members = {n: src.read(n) for n in src.namelist()}
    data = json.loads(members["data"])
    payload = base64.b64encode(pickle.dumps(_OpensAFile(marker))).decode()
    for key in ("policy_class", "lr_schedule", "observation_space"):
        data[key] = {**data[key], ":serialized:": payload}
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(folder / "model.zip", "w") as dst:
        for name, raw in members.items():
            dst.writestr(name, raw)
    spec = registry.validate_agent(registry.resolve_agents([str(folder / "model.zip")])[0])
    registry.load_policy(spec)
    rc, rows, err = _run([*QUICK, "--agent", str(folder), "--out", str(tmp_path / "out")])
    assert rc == 0 and rows[0]["status"] == "ok", (err, rows)
    assert not marker.exists(), "loading the model file ran code pickled in it"
