"""Faults (issue 8, part 2): forced simulation divergence, MuJoCo warnings, crashing cells.

Divergence is forced for real, not mocked where the public surface allows it:

* MuJoCo plant: the ``MjModel`` is public (``env.unwrapped.model``): a huge actuator gear
  (huge torques) or a huge ``opt.timestep``.
* analytic plant: ``plant.step`` with a huge torque; through the env, the env module's
  torque limits raised (the action scaling) so that an action of 1 commands 1e9 N m.

Every case must end the episode with ``info["diverged"] = True``, raise nothing (no numpy
``RuntimeWarning`` either: warnings are errors here), keep a finite observation, and leave
the env usable: after ``reset`` it runs exactly as a fresh env.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import signal
import subprocess
import sys
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from puma_gym.envs import puma560_avoid
from puma_gym.plant import PlantDiverged, make_plant
from puma_gym.robot.params import TORQUE_LIMITS
from tests.reliability._helpers import actions, first_difference, make, rollout

ONES = np.ones(6, dtype=np.float32)


@contextlib.contextmanager
def no_warnings() -> Iterator[None]:
    """Any Python warning (numpy overflow, invalid value, ...) is an error inside."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@contextlib.contextmanager
def huge_gear(model, gear: float = 1e9) -> Iterator[None]:  # noqa: ANN001
    """Multiply every actuator's torque by ``gear`` (MjModel.actuator_gear), then restore."""
    saved = model.actuator_gear[:, 0].copy()
    model.actuator_gear[:, 0] = gear
    try:
        yield
    finally:
        model.actuator_gear[:, 0] = saved


# ----------------------------------------------------------------------------- plants
def test_analytic_plant_huge_torque_raises_plant_diverged_and_keeps_its_state() -> None:
    plant = make_plant("analytic")
    q0 = np.array([0.1, -0.2, 0.3, 0.0, 0.5, 0.0])
    for tau in (1e8, 1e100, 1e300):
        plant.reset(q0)
        with no_warnings(), pytest.raises(PlantDiverged, match="non-finite or exceeded"):
            plant.step(np.full(6, tau))
        assert plant.diverged
        np.testing.assert_array_equal(plant.q, q0)  # the last finite state
        assert plant.t == 0.0
        with pytest.raises(PlantDiverged, match="reset"):
            plant.step(np.zeros(6))
    plant.reset(q0)
    plant.step(np.zeros(6))
    assert not plant.diverged and plant.t == pytest.approx(1e-3)


def test_mujoco_plant_diverges_on_a_huge_gear() -> None:
    plant = make_plant("mujoco")
    q0 = np.array([0.1, -0.2, 0.3, 0.0, 0.5, 0.0])
    with huge_gear(plant.model, 1e30):
        plant.reset(q0)
        with no_warnings(), pytest.raises(PlantDiverged, match="mjWARN_BADQACC"):
            plant.step(np.full(6, 1.0))
        assert plant.diverged
        np.testing.assert_array_equal(plant.q, q0)  # the last finite state
        assert plant.warnings().get("mjWARN_BADQACC", 0) >= 1
        with pytest.raises(PlantDiverged, match="reset"):
            plant.step(np.zeros(6))
    plant.reset(q0)
    assert plant.warnings() == {}
    plant.step(np.zeros(6))
    assert not plant.diverged


def test_mujoco_plant_clamps_a_huge_finite_torque_silently() -> None:
    plant = make_plant("mujoco")
    plant.reset(np.array([0.1, -0.2, 0.3, 0.0, 0.5, 0.0]))
    with no_warnings():
        plant.step(np.full(6, 1e300))
    assert not plant.diverged and np.all(np.isfinite(plant.qd))


def test_analytic_plant_dt_assignment_is_validated_and_used() -> None:
    plant = make_plant("analytic")
    with pytest.raises(ValueError, match="dt"):
        plant.dt = 1.0e3  # MujocoPlant refuses it
    plant.dt = 2.0e-3
    plant.reset(np.zeros(6))
    plant.step(np.zeros(6))
    reference = make_plant("analytic", dt=2.0e-3)
    reference.reset(np.zeros(6))
    reference.step(np.zeros(6))
    np.testing.assert_array_equal(plant.q, reference.q)


# ----------------------------------------------------------------------------- env
def _force(env, how: str, monkeypatch: pytest.MonkeyPatch, stack: contextlib.ExitStack) -> None:  # noqa: ANN001
    u = env.unwrapped
    if how == "huge_gear":
        stack.enter_context(huge_gear(u.model))
    elif how == "huge_timestep":
        monkeypatch.setattr(u.model.opt, "timestep", 1.0e3)
    elif how == "huge_torque":
        monkeypatch.setattr(puma560_avoid, "TORQUE_LIMITS", TORQUE_LIMITS * 1e9)
    else:  # pragma: no cover
        raise ValueError(how)


TORQUE_ENV, SELF_MOTION_ENV = "Puma560Avoid-v0", "Puma560AvoidSelfMotion-v0"


@pytest.mark.parametrize(
    ("env_id", "plant", "how"),
    [
        (TORQUE_ENV, "mujoco", "huge_gear"),
        (TORQUE_ENV, "mujoco", "huge_timestep"),
        (TORQUE_ENV, "analytic", "huge_torque"),
        (SELF_MOTION_ENV, "mujoco", "huge_gear"),
        (SELF_MOTION_ENV, "mujoco", "huge_timestep"),
    ],
)
def test_forced_divergence_ends_the_episode_and_reset_recovers(
    env_id: str, plant: str, how: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    env = make(env_id, plant=plant)
    obs0, _ = env.reset(seed=0)
    env.step(np.zeros(6, np.float32))  # a good step first
    with monkeypatch.context() as m, contextlib.ExitStack() as stack:
        _force(env, how, m, stack)
        with no_warnings():
            steps = 0
            while True:
                obs, reward, term, trunc, info = env.step(ONES)
                steps += 1
                if term or trunc or steps > 50:
                    break
        assert term and not trunc, info["termination"]
        assert info["diverged"] is True and info["termination"] == "diverged"
        assert np.all(np.isfinite(obs)) and env.observation_space.contains(obs)
        assert math.isfinite(reward) and reward == sum(info["reward_terms"].values())
        assert reward == -puma560_avoid.DIVERGENCE_PENALTY
        if how == "huge_gear":
            assert info["mujoco_warnings"].get("mjWARN_BADQACC", 0) >= 1  # surfaced in info
        with pytest.raises(RuntimeError, match="reset"):
            env.step(ONES)
    # usable again: after reset it runs exactly as a fresh env
    acts = actions(30, seed=5)
    again = rollout(env, 3, acts)
    fresh = rollout(make(env_id, plant=plant), 3, acts)
    assert first_difference(again, fresh) is None
    obs, info = env.reset(seed=0)
    np.testing.assert_array_equal(obs, obs0)
    assert not info["diverged"] and info["mujoco_warnings"] == {}


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_time_step_extremes_of_the_documented_range(plant: str) -> None:
    """control_dt at its bounds: 0.1 s (the arm cannot follow: a tracking end, not a
    divergence) and 1e-6 s (runs, time exact); nothing raises."""
    with no_warnings():
        env = make(plant=plant, control_dt=0.1)
        env.reset(seed=0)
        obs, _, term, _, info = env.step(ONES)
        assert term and info["termination"] == "tracking" and not info["diverged"]
        assert np.all(np.isfinite(obs))
        env = make(plant=plant, control_dt=1e-6)
        env.reset(seed=0)
        for _ in range(100):
            obs, _, term, trunc, info = env.step(ONES)
        assert not (term or trunc) and np.all(np.isfinite(obs))
        assert info["t"] == pytest.approx(1e-4, rel=1e-12)


@pytest.mark.parametrize("plant", ["analytic", "mujoco"])
def test_extreme_valid_inputs_never_raise(plant: str) -> None:
    """The harshest documented settings (lightest plant with 10x friction, the largest
    payload the trajectory can hold, 10x that (up to 1000 N) on the plant, largest obstacle
    offsets, bang-bang torques, the longest action repeat): the episode ends by the env's
    own rules and nothing raises."""
    env = make(plant=plant, action_repeat=1000, obstacle_offset_range=(0.04, 0.04, 0.02))
    heaviest = env.unwrapped.max_holdable_payload()  # options['payload'] above it is refused
    options = {"payload": heaviest, "mismatch": {"mass": 0.1, "friction": 10.0, "payload": 10.0}}
    with no_warnings():
        for seed in range(3):
            env.reset(seed=seed, options=options)
            for k in range(20):
                obs, r, term, trunc, info = env.step(ONES * (-1) ** k)
                assert np.all(np.isfinite(obs)) and math.isfinite(r)
                if term or trunc:
                    break
            assert term or trunc


def test_mujoco_warnings_do_not_write_files_in_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    env = make(plant="mujoco")
    env.reset(seed=0)
    with huge_gear(env.unwrapped.model):
        info = env.step(ONES)[4]
    assert info["diverged"] and info["mujoco_warnings"]
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- leaderboard
AGENTS = "tests.reliability._helpers:"


def _leaderboard(tmp_path: Path, *argv: str) -> tuple[int, list[dict[str, str]], str]:
    from leaderboard.__main__ import main

    out = tmp_path / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main([
            "--quick", "--plant", "analytic", "--scenarios", "thesis", "--seeds", "0",
            "--no-figures", "--no-progress", "--reps", "10", "--out", str(out), *argv,
        ])  # fmt: skip
    with open(out / "leaderboard.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return rc, rows, err.getvalue()


def test_crashing_cells_are_recorded_as_failed_and_the_run_goes_on(tmp_path: Path) -> None:
    """Real cells (no fake evaluator): a policy that raises, one that returns NaN actions
    (refused by env.step) and a sound one, in one run."""
    agents = ["CrashingPolicy", "NaNPolicy", "ZeroTorquePolicy"]
    rc, rows, err = _leaderboard(
        tmp_path, "--jobs", "1", "--strict", *[x for a in agents for x in ("--agent", AGENTS + a)]
    )
    assert rc == 1 and "2 cell(s) failed" in err  # --strict: exit status 1, everything written
    by = {r["agent"].split(":")[-1]: r for r in rows}
    assert set(by) == set(agents)
    assert by["CrashingPolicy"]["status"] == "failed"
    assert (
        "ZeroDivisionError: reliability test: the policy crashed on purpose"
        in (by["CrashingPolicy"]["error"])
    )
    assert by["NaNPolicy"]["status"] == "failed"
    assert "action must be finite" in by["NaNPolicy"]["error"]
    ok = by["ZeroTorquePolicy"]
    assert ok["status"] == "ok" and ok["error"] == "" and float(ok["env_steps"]) > 0
    report = (tmp_path / "out" / "LEADERBOARD.md").read_text()
    assert "Failed cells" in report and "ZeroDivisionError" in report


@pytest.mark.slow
def test_a_dying_worker_is_recorded_as_failed_and_the_run_goes_on(tmp_path: Path) -> None:
    """A cell whose worker process exits (os._exit) is retried once, then recorded as
    failed; the run completes and writes its report."""
    rc, rows, err = _leaderboard(tmp_path, "--jobs", "2", "--agent", AGENTS + "DyingPolicy")
    assert rc == 0 and "1 cell(s) failed" in err
    (row,) = rows
    assert row["status"] == "failed" and "worker process died" in row["error"]
    assert (tmp_path / "out" / "LEADERBOARD.md").exists()


@pytest.mark.slow
def test_a_dying_worker_does_not_fail_the_cells_beside_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sync = tmp_path / "sync"
    sync.mkdir()
    monkeypatch.setenv("PUMA_REL_SYNC", str(sync))  # the sound cell is in flight at the death
    rc, rows, _ = _leaderboard(
        tmp_path,
        "--jobs",
        "2",
        "--agent",
        AGENTS + "DyingPolicy",
        "--agent",
        AGENTS + "SlowZeroPolicy",
    )
    by = {r["agent"].split(":")[-1]: r for r in rows}
    assert by["DyingPolicy"]["status"] == "failed"
    log = (sync / "log.txt").read_text() if (sync / "log.txt").exists() else ""
    assert by["SlowZeroPolicy"]["status"] == "ok", (by["SlowZeroPolicy"]["error"], log)


# ----------------------------------------------------------------------------- process lifetime
REPO = Path(__file__).resolve().parents[2]


def sleeping_cell(cell: object) -> None:
    """Evaluator of the kill test: marks its worker as mid-cell (``running-<pid>`` in
    ``$PUMA_REL_SLEEP_DIR``), then sleeps until the test kills the run."""
    (Path(os.environ["PUMA_REL_SLEEP_DIR"]) / f"running-{os.getpid()}").touch()
    time.sleep(300)
    raise RuntimeError("unreachable: the test kills the leaderboard first")


def _gone(p: Any) -> bool:  # psutil.Process
    import psutil

    try:
        return p.status() == psutil.STATUS_ZOMBIE  # dead, not yet reaped by init
    except psutil.NoSuchProcess:
        return True


def _wait_gone(procs: list[Any], timeout: float) -> list[Any]:
    t_end = time.monotonic() + timeout
    alive = [p for p in procs if not _gone(p)]
    while alive and time.monotonic() < t_end:
        time.sleep(0.1)
        alive = [p for p in alive if not _gone(p)]
    return alive


def test_kill_9_of_the_leaderboard_leaves_no_worker_alive(tmp_path: Path) -> None:
    """Issue 18 R7: ``kill -9`` of ``python -m leaderboard --jobs 2`` while both pool workers
    are mid-cell. Before the fix both workers (~270 MB each) and the multiprocessing
    resource tracker ran on; now every descendant is gone within seconds (the workers by
    ``PR_SET_PDEATHSIG``, the tracker once no worker holds its pipe)."""
    psutil = pytest.importorskip("psutil")
    sync = tmp_path / "sync"
    sync.mkdir()
    env = dict(os.environ, PYTHONPATH=str(REPO), PUMA_REL_SLEEP_DIR=str(sync))
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "leaderboard", "--quick", "--plant", "analytic", "--scenarios",
            "thesis", "--seeds", "0", "--jobs", "2", "--no-figures", "--no-progress",
            "--evaluator", "tests.reliability.test_faults:sleeping_cell", "--agent",
            "smc_mdi1/none", "--agent", "casif1/none", "--out", str(tmp_path / "out"),
        ],
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip
    family: list[Any] = []
    try:
        t_end = time.monotonic() + 300
        while len(list(sync.glob("running-*"))) < 2:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            assert time.monotonic() < t_end, "the workers never started their cells"
            time.sleep(0.1)
        family = psutil.Process(proc.pid).children(recursive=True)
        workers = {int(p.name.split("-")[1]) for p in sync.glob("running-*")}
        assert workers <= {p.pid for p in family}
        assert len(family) >= 3, [p.cmdline() for p in family]  # 2 workers + resource tracker
        t_kill = time.monotonic()
        proc.kill()
        proc.wait(timeout=30)
        alive = _wait_gone(family, timeout=10.0)
        assert not alive, [(p.pid, p.cmdline()) for p in alive]
        print(f"\n{len(family)} descendants gone {time.monotonic() - t_kill:.2f} s after kill -9")
    finally:
        proc.kill()
        for p in family:
            with contextlib.suppress(Exception):
                p.kill()


_INTERMEDIATE = (
    "import subprocess, sys, time\n"
    "code = ('import os, time\\n'\n"
    "        'from leaderboard.runner import start_parent_watchdog\\n'\n"
    "        'start_parent_watchdog(os.getppid(), 0.1)\\n'\n"
    "        'print(os.getpid(), flush=True)\\n'\n"
    "        'time.sleep(120)\\n')\n"
    "subprocess.Popen([sys.executable, '-c', code])\n"
    "time.sleep(120)\n"
)


def test_the_parent_watchdog_alone_ends_an_orphaned_worker(tmp_path: Path) -> None:
    """The fallback of PR_SET_PDEATHSIG (non-Linux systems): a process running only
    :func:`leaderboard.runner.start_parent_watchdog` exits once its parent is killed."""
    psutil = pytest.importorskip("psutil")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    mid = subprocess.Popen(
        [sys.executable, "-c", _INTERMEDIATE], cwd=REPO, env=env, stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    child = None
    try:
        assert mid.stdout is not None
        child = psutil.Process(int(mid.stdout.readline()))
        assert child.ppid() == mid.pid
        mid.kill()
        mid.wait(timeout=30)
        assert not _wait_gone([child], timeout=5.0), "the orphan outlived the watchdog"
    finally:
        mid.kill()
        if child is not None:
            with contextlib.suppress(Exception):
                child.kill()


# ----------------------------------------------------------------------------- Ray under faults
def ray_fault_cell(cell: Any) -> Any:
    """The leaderboard tests' fake evaluation, with fault injection for the Ray test: the
    first attempt of the cell of agent ``$PUMA_REL_RAY_DIE_ONCE`` and every attempt of
    ``$PUMA_REL_RAY_DIE_ALWAYS`` kill their own Ray worker (SIGKILL) mid-cell. Attempts are
    counted in ``$PUMA_REL_RAY_DIR`` (``attempt-<agent>-<pid>``)."""
    from tests.leaderboard.conftest import fake_run_cell

    folder = Path(os.environ["PUMA_REL_RAY_DIR"])
    name = cell.agent.name
    (folder / f"attempt-{name.replace('/', '_')}-{os.getpid()}").touch()
    die = name == os.environ.get("PUMA_REL_RAY_DIE_ALWAYS")
    if name == os.environ.get("PUMA_REL_RAY_DIE_ONCE"):
        try:
            os.close(os.open(folder / "died-once", os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            die = True
        except FileExistsError:
            pass
    if die:
        os.kill(os.getpid(), signal.SIGKILL)
    return fake_run_cell(cell)


def _csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        out = list(csv.DictReader(fh))
    for r in out:
        r.pop("wall_s")
    return out


@pytest.mark.slow
def test_ray_run_with_a_worker_killed_mid_cell(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Issue 18, under load: Ray workers killed (SIGKILL) mid-cell. A cell whose worker dies
    once is retried by Ray (``max_retries``) and the run gives the undisturbed run's CSV;
    a cell whose worker dies on every attempt is reported failed and nothing else is lost."""
    ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'puma-gym[ray]')")
    import logging

    from leaderboard import registry
    from leaderboard.cells import Scenario
    from leaderboard.runner import MAX_ATTEMPTS, RunConfig, plan_cells, run_cells
    from tests.leaderboard.conftest import FAKE_EVALUATOR

    for name in ("CRASH", "INTERRUPT_AFTER", "SLEEP", "DIE", "SYNC"):
        monkeypatch.delenv(f"PUMA_FAKE_{name}", raising=False)
    agents = registry.resolve_agents(["smc_mdi1/none", "casif1/none", "trivial/random_self_motion"])
    cells = plan_cells(agents, [Scenario(name="thesis", group="nominal")], [0, 1])
    run_cells(cells, RunConfig(out_dir=tmp_path / "ref", evaluator=FAKE_EVALUATOR, progress=False))
    faults = tmp_path / "faults"
    faults.mkdir()
    monkeypatch.setenv("PUMA_REL_RAY_DIR", str(faults))  # before ray.init: workers inherit
    monkeypatch.setenv("PUMA_REL_RAY_DIE_ONCE", "smc_mdi1/none")
    monkeypatch.setenv("PUMA_REL_RAY_DIE_ALWAYS", "casif1/none")
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    try:
        fault = "tests.reliability.test_faults:ray_fault_cell"
        t0 = time.perf_counter()
        cfg = RunConfig(
            out_dir=tmp_path / "ray", jobs=2, executor="ray", evaluator=fault, progress=False
        )
        out = run_cells(cells, cfg)
        wall = time.perf_counter() - t0
    finally:
        ray.shutdown()

    def attempts(agent: str) -> int:
        return len(list(faults.glob(f"attempt-{agent.replace('/', '_')}-*")))

    assert (faults / "died-once").exists()
    assert attempts("smc_mdi1/none") == 2  # killed once, retried once
    assert attempts("casif1/none") == MAX_ATTEMPTS  # killed on every attempt
    assert out.n_run == len(cells) == 4 and out.n_failed == 1  # nothing lost
    got = {r["key"]: r for r in _csv_rows(tmp_path / "ray" / "leaderboard.csv")}
    ref = {r["key"]: r for r in _csv_rows(tmp_path / "ref" / "leaderboard.csv")}
    assert set(got) == set(ref)
    for key, row in got.items():
        if row["agent"] == "casif1/none":
            assert row["status"] == "failed" and row["error"].startswith("ray: "), row["error"]
        else:
            assert row == ref[key]  # the retried cell too: the undisturbed run's values
    print(f"\nray run with 3 worker kills: {len(cells)} cells, {wall:.1f} s")
