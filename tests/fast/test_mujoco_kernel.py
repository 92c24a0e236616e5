"""``mj_step`` called from the compiled kernel (puma_gym.fast._mujoco) against the Python
``MujocoPlant``: the same C function on the same inputs, so every comparison is bit for bit."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import puma_gym  # noqa: F401  (registers the ids)
from puma_gym.envs.batched import BatchedPuma560AvoidEnv
from puma_gym.fast._batch import PARALLEL_MIN_ENVS
from puma_gym.fast._mujoco import mujoco_row, mujoco_step
from puma_gym.plant.base import PlantDiverged
from puma_gym.plant.mujoco_plant import MujocoPlant
from puma_gym.robot.params import TORQUE_LIMITS
from tests.envs._helpers import SHORT

Q0 = np.array([0.1, -0.5, 0.3, 0.2, 0.4, 0.0])


def _twins(**kw: object) -> tuple[MujocoPlant, MujocoPlant]:
    a, b = MujocoPlant(**kw), MujocoPlant(**kw)  # type: ignore[arg-type]
    for p in (a, b):
        p.set_mismatch(1.1, 0.8)
        p.reset(Q0)
    return a, b


@pytest.mark.parametrize(
    "kw",
    [{"payload": 200.0}, {"friction": False}, {"wrist_friction": True, "payload": 50.0}],
    ids=["payload", "no-friction", "wrist-friction"],
)
def test_kernel_step_is_the_python_plant_step_bit_for_bit(kw: dict) -> None:
    """2,000 random full-range torques: state, applied forces and outputs identical."""
    a, b = _twins(**kw)
    row, fric = mujoco_row(b)
    out = np.empty(12)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        tau = rng.uniform(-1.0, 1.0, 6) * TORQUE_LIMITS
        a.step(tau)
        assert mujoco_step(row, fric, tau, a.DIVERGENCE_BOUND, out)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd)
    assert np.array_equal(out, np.concatenate([a.q, a.qd]))
    assert np.array_equal(a.data.qfrc_applied, b.data.qfrc_applied)


def test_kernel_step_restores_the_last_state_on_divergence_as_the_plant() -> None:
    a, b = _twins()
    qd = np.zeros(6)
    qd[1] = 0.999 * a.DIVERGENCE_BOUND  # the next step leaves the bound
    a.reset(Q0, qd)
    b.reset(Q0, qd)
    row, fric = mujoco_row(b)
    out = np.full(12, -1.0)
    with pytest.raises(PlantDiverged):
        a.step(np.zeros(6))
    assert not mujoco_step(row, fric, np.zeros(6), a.DIVERGENCE_BOUND, out)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.qd, b.qd)
    assert np.array_equal(b.q, Q0)
    assert np.all(out == -1.0)  # nothing written on failure


@pytest.mark.parametrize("n", [2, PARALLEL_MIN_ENVS + 2], ids=["serial", "parallel"])
def test_batched_mujoco_env_is_single_envs_bit_for_bit_with_a_moving_obstacle(n: int) -> None:
    """The self-motion mode with a moving obstacle and mismatch: observations, rewards,
    flags and the MuJoCo scene's obstacle (mocap body) equal gym.make's, env by env."""
    kw = dict(plant="mujoco", action_mode="self_motion", task="position",
              action_repeat=10, trajectory=SHORT, moving_obstacle=True, mismatch=0.1)  # fmt: skip
    venv = BatchedPuma560AvoidEnv(n, **kw)
    envs = [gym.make("Puma560Avoid-v0", **kw) for _ in range(n)]
    obs, _ = venv.reset(seed=7)
    for i, e in enumerate(envs):
        assert np.array_equal(e.reset(seed=7 + i)[0], obs[i])
    rng = np.random.default_rng(1)
    for _ in range(15):
        a = rng.uniform(-1.0, 1.0, (n, 6))
        obs, rew, term, trunc, info = venv.step(a)
        for i, e in enumerate(envs):
            o, r, t, tr, inf = e.step(a[i])
            assert np.array_equal(o, obs[i]) and r == rew[i] and (t, tr) == (term[i], trunc[i])
            mocap = venv._plants[i].data.mocap_pos[0]
            assert np.array_equal(mocap, e.unwrapped.plant.data.mocap_pos[0])
            assert np.array_equal(mocap, inf["obstacle_centre"])
        if (term | trunc).any():
            break


_WORKER_WARNING = textwrap.dedent(
    """
    import logging, numpy as np
    from puma_gym.envs.batched import BatchedPuma560AvoidEnv
    records = []
    class Keep(logging.Handler):
        def emit(self, record): records.append(record.getMessage())
    log = logging.getLogger("puma_gym.plant.mujoco"); log.setLevel(logging.INFO)
    log.addHandler(Keep())
    venv = BatchedPuma560AvoidEnv(20, plant="mujoco")
    venv.reset(seed=0)
    venv._plants[19].data.qfrc_applied[5] = 1e300  # the last env: a worker thread's share
    _, _, term, _, info = venv.step(np.zeros((20, 6)))
    assert info["termination"][19] == "diverged" and term.sum() == 1, info["termination"]
    w = info["mujoco_warnings"]
    assert w["mjWARN_BADQACC"][19] == 1 and w["_mjWARN_BADQACC"].sum() == 1, w
    assert records == [], records  # a parallel step drops the text (quiet_mujoco_warnings)
    print("ok")
    """
)


def test_a_mujoco_warning_on_a_worker_thread_is_counted_without_crashing() -> None:
    """The project's warning handler is a Python function; called by MuJoCo from the
    kernel's worker thread it aborted the process, so a parallel step runs with a C
    handler that drops the text and the count is reported. In a subprocess (with a
    timeout): an abort or a deadlock fails the test instead of the test run."""
    done = subprocess.run(
        [sys.executable, "-c", _WORKER_WARNING], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


_TWO_THREADS = textwrap.dedent(
    """
    import threading, time, numpy as np, mujoco
    from puma_gym.envs.batched import BatchedPuma560AvoidEnv
    from tests.envs._helpers import SHORT
    n = 20
    a = BatchedPuma560AvoidEnv(n, plant="mujoco", trajectory=SHORT)
    b = BatchedPuma560AvoidEnv(n, plant="mujoco", trajectory=SHORT)
    a.reset(seed=0); b.reset(seed=0)
    before = mujoco.get_mju_user_warning()
    stop = time.time() + 8.0
    def warn():
        while time.time() < stop:
            a._plants[n - 1].data.qfrc_applied[5] = 1e300  # a warning on a worker, every step
            a.step(np.zeros((n, 6)))
    def plain():
        while time.time() < stop:
            b.step(np.zeros((n, 6)))
    ts = [threading.Thread(target=f) for f in (warn, plain)]
    [t.start() for t in ts]; [t.join() for t in ts]
    assert mujoco.get_mju_user_warning() is before
    print("ok")
    """
)


def test_two_threads_stepping_parallel_mujoco_batches_keep_the_process_alive() -> None:
    """The silent handler is installed by the first parallel step in and restored by the
    last one out (an unlocked swap aborted the process when two threads stepped batches:
    found by review); afterwards the process's own handler is back."""
    done = subprocess.run(
        [sys.executable, "-c", _TWO_THREADS], capture_output=True, text=True, timeout=300,
        cwd=str(Path(__file__).resolve().parents[2]),
    )
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


def test_same_step_autoreset_reports_a_warning_as_sync_vector_env() -> None:
    """An episode ending after a MuJoCo warning: final_info's warning counts and masks are
    those of SyncVectorEnv (the merge raised KeyError: found by review)."""
    from gymnasium.vector import AutoresetMode

    infos = []
    same = AutoresetMode.SAME_STEP
    for mode in ("vector_entry_point", "sync"):
        extra = (
            {"autoreset_mode": same} if mode != "sync"
            else {"vector_kwargs": {"autoreset_mode": same}}
        )
        venv = gym.make_vec("Puma560Avoid-v0", num_envs=2, vectorization_mode=mode,
                            trajectory=SHORT, **extra)  # fmt: skip
        venv.reset(seed=0)
        plant = venv._plants[1] if mode != "sync" else venv.envs[1].unwrapped.plant
        plant.data.qfrc_applied[5] = 1e300
        _, _, term, _, info = venv.step(np.zeros((2, 6)))
        assert term.tolist() == [False, True]
        w = info["final_info"]["mujoco_warnings"]
        infos.append({k: np.asarray(v).tolist() for k, v in w.items()})
        assert info["mujoco_warnings"] == {}
    assert infos[0] == infos[1] == {"mjWARN_BADQACC": [0, 1], "_mjWARN_BADQACC": [False, True]}
