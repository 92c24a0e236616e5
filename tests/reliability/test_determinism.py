"""Determinism (issue 8, part 3): the same seed gives bitwise-identical rollouts.

The matrix (docs/RELIABILITY.md): for each config of :data:`CONFIGS` (torque mode on both
plants, self-motion mode on the analytic plant), with the scenario randomised (obstacle
offset, payload, mismatch: the seed decides them), the reference is a single env's rollout
over several episodes. Compared bitwise (observations, rewards, flags and the main info
entries) with: another instance, the same instance re-seeded, env 0 of a sync and of an
async vector env, a pickled-and-restored env (mid-episode), and a fresh interpreter (two
hash seeds), which also continues an env pickled here. The batched vector env is bitwise
run to run, and against the single env only in the episode, the flags and the scenario
and reference fields; the rest agrees to a measured tolerance (D1, decided: see
:func:`test_batched_env_matches_the_single_env_to_rounding`).
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from tests.reliability._helpers import (
    CONFIGS,
    N_STEPS,
    PICKLE_AFTER,
    RANDOMISED,
    REPO,
    SEED,
    SHORT,
    SHORT_ACTION_REPEAT,
    actions,
    batched_kwargs,
    continue_rollout,
    digest,
    first_difference,
    make,
    reference_rollouts,
    rollout,
    vector_rollout_env0,
)

IDS = [f"{e}/{p}" for e, p in CONFIGS]


@pytest.fixture(scope="module")
def reference() -> dict[str, list[np.ndarray]]:
    return reference_rollouts()


def _acts(env_id: str = "Puma560Avoid-v0") -> np.ndarray:
    return actions(N_STEPS[env_id], scale=0.3)


@pytest.mark.parametrize(("env_id", "plant"), CONFIGS, ids=IDS)
def test_another_instance_and_a_reseeded_instance(reference, env_id: str, plant: str) -> None:
    ref = reference[f"{env_id}/{plant}"]
    acts = _acts(env_id)
    env = make(env_id, plant=plant, **RANDOMISED)
    assert first_difference(rollout(env, SEED, acts, stop_at_end=False), ref) is None
    # the same instance after other episodes, re-seeded
    rollout(env, SEED + 1, actions(25, seed=9, scale=0.3), stop_at_end=False)
    assert first_difference(rollout(env, SEED, acts, stop_at_end=False), ref) is None
    # and the seed matters
    other = rollout(env, SEED + 1, acts[:5])
    assert first_difference(other, ref[: len(other)]) is not None


@pytest.mark.parametrize("mode", ["sync", "async"])
@pytest.mark.parametrize(("env_id", "plant"), CONFIGS, ids=IDS)
def test_vector_env_matches_the_single_env(env_id: str, plant: str, mode: str) -> None:
    acts = actions(N_STEPS[env_id], scale=0.3, num_envs=2)
    acts[:, 0] = _acts(env_id)  # env 0 gets the single env's actions
    single = rollout(make(env_id, plant=plant, **RANDOMISED), SEED, acts[:, 0], with_info=False)
    repeat = {"action_repeat": SHORT_ACTION_REPEAT} if env_id != "Puma560Avoid-v0" else {}
    vec = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode, plant=plant,
                       trajectory=SHORT, **repeat, **RANDOMISED)
    try:
        got = vector_rollout_env0(vec, SEED, acts)
    finally:
        vec.close()
    assert first_difference(got, single) is None


# ----------------------------------------------------------------------------- batched env
def _batched():  # noqa: ANN202
    try:
        from puma_gym.envs.batched import BatchedPuma560AvoidEnv
    except ImportError as exc:  # pragma: no cover - being built in parallel
        pytest.skip(f"puma_gym/envs/batched.py is not available yet: {exc}")
    return BatchedPuma560AvoidEnv


BATCHED_CONFIGS = [c for c in CONFIGS if c[1] == "analytic"]  # the batched env's plant


@pytest.mark.parametrize(("env_id", "plant"), BATCHED_CONFIGS, ids=[f"{e}/{p}" for e, p in BATCHED_CONFIGS])
def test_batched_env_is_run_to_run_bitwise_and_close_to_the_single_env(env_id: str, plant: str) -> None:
    cls = _batched()
    mode = batched_kwargs(env_id)
    acts = actions(N_STEPS[env_id], scale=0.3, num_envs=2)
    acts[:, 0] = _acts(env_id)
    runs = []
    for _ in range(2):
        vec = cls(2, trajectory=SHORT, **mode, **RANDOMISED)
        runs.append(vector_rollout_env0(vec, SEED, acts))
        vec.close()
    assert first_difference(runs[0], runs[1]) is None
    single = rollout(make(env_id, plant=plant, **RANDOMISED), SEED, acts[:, 0], with_info=False)
    assert len(runs[0]) == len(single)
    for a, b in zip(runs[0], single, strict=True):
        np.testing.assert_allclose(a.astype(np.float64), b.astype(np.float64), rtol=1e-9, atol=1e-9)


BATCHED_BITWISE_FIELDS = ("task_desired", "obstacle_centre", "phase", "payload")
"""Observation fields the batched env gives bit for bit as the single env: the seeded
scenario and the reference (same draws, same formulas on scalars of the same value)."""
BATCHED_OBS_ATOL = 1e-10
"""Absolute tolerance on the other observation entries (joint state, scaled task error and
rate, distances, clearances). Measured over the first episode of env 0, 13 seed and action
streams: at most 1.4e-13 (torque mode) and 4.7e-12 (self-motion mode, task_error_rate); 1e-10
leaves 20x (docs/RELIABILITY.md, section 3, D1)."""
BATCHED_REWARD_ATOL = 1e-12
"""Absolute tolerance on the reward (measured: at most 2.1e-14)."""


@pytest.mark.parametrize(("env_id", "plant"), BATCHED_CONFIGS, ids=[f"{e}/{p}" for e, p in BATCHED_CONFIGS])
def test_batched_env_matches_the_single_env_to_rounding(env_id: str, plant: str) -> None:
    """D1 (decided): not bitwise. BatchedPuma560AvoidEnv evaluates the single env's
    formulas with numpy array kernels over the batch (puma_gym/fast/_batch.py:
    vectorised RK4, reductions, Gauss-Jordan inverses), in another operation order than
    the single env's scalar code, so results differ in the last bits from the first step on
    (the scaled task error already at reset, 5.6e-14). Bitwise identity would mean running
    the scalar code per env, i.e. no batching. What is bitwise: the episode (same length,
    same terminated/truncated flags) and the fields of :data:`BATCHED_BITWISE_FIELDS`;
    everything else agrees to :data:`BATCHED_OBS_ATOL` / :data:`BATCHED_REWARD_ATOL`."""
    cls = _batched()
    mode = batched_kwargs(env_id)
    acts = actions(N_STEPS[env_id], scale=0.3, num_envs=2)
    acts[:, 0] = _acts(env_id)
    env = make(env_id, plant=plant, **RANDOMISED)
    single = rollout(env, SEED, acts[:, 0], with_info=False)
    vec = cls(2, trajectory=SHORT, **mode, **RANDOMISED)
    got = vector_rollout_env0(vec, SEED, acts)
    vec.close()
    assert len(got) == len(single)  # the same episode length
    slices = env.unwrapped.observation_layout.slices()
    # records: the reset observation, then (observation, reward, terminated, truncated)
    for i, (a, b) in enumerate(zip(got, single, strict=True)):
        kind = "obs" if i == 0 or i % 4 == 1 else ("reward" if i % 4 == 2 else "flag")
        if kind == "obs":
            for name in BATCHED_BITWISE_FIELDS:
                assert a[slices[name]].tobytes() == b[slices[name]].tobytes(), (i, name)
            np.testing.assert_allclose(a, b, rtol=0.0, atol=BATCHED_OBS_ATOL, err_msg=f"record {i}")
        elif kind == "reward":
            np.testing.assert_allclose(a, b, rtol=0.0, atol=BATCHED_REWARD_ATOL, err_msg=f"record {i}")
        else:
            assert a.tobytes() == b.tobytes(), (i, a, b)  # terminated / truncated: exact


# ----------------------------------------------------------------------------- pickling
@pytest.mark.parametrize(("env_id", "plant"), CONFIGS, ids=IDS)
def test_pickled_and_restored_env_continues_identically(env_id: str, plant: str) -> None:
    acts = _acts(env_id)
    env = make(env_id, plant=plant, **RANDOMISED)
    head = rollout(env, SEED, acts[:PICKLE_AFTER])
    blob = pickle.dumps(env)
    copy = pickle.loads(blob)
    tail_original = continue_rollout(env, acts[PICKLE_AFTER:])
    tail_copy = continue_rollout(copy, acts[PICKLE_AFTER:])
    assert first_difference(tail_copy, tail_original) is None
    # and both equal the uninterrupted rollout
    whole = rollout(make(env_id, plant=plant, **RANDOMISED), SEED, acts)
    assert first_difference(head + tail_original, whole) is None
    # a copy of a copy, after the original has moved on
    again = pickle.loads(pickle.dumps(pickle.loads(blob)))
    assert first_difference(continue_rollout(again, acts[PICKLE_AFTER:]), tail_original) is None


# ----------------------------------------------------------------------------- fresh process
def _fresh_process(hash_seed: str, pickles: list[Path]) -> dict[str, str]:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    proc = subprocess.run(
        [sys.executable, "-c", "from tests.reliability._helpers import fresh_process_main as m; m()",
         *map(str, pickles)],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=300, check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_fresh_process_gives_the_same_rollouts(reference, tmp_path: Path) -> None:
    """Two fresh interpreters (PYTHONHASHSEED 0 and 4242: no dict/set order may matter)
    hash the reference rollouts identically to this process, and continue envs pickled
    here (mid-episode) exactly as this process does."""
    pickles, expected = [], {k: digest(v) for k, v in reference.items()}
    for env_id, plant in CONFIGS:
        env = make(env_id, plant=plant, **RANDOMISED)
        rollout(env, SEED, actions(PICKLE_AFTER, seed=3, scale=0.3))
        path = tmp_path / f"{env_id}-{plant}.pkl"
        path.write_bytes(pickle.dumps(env))
        pickles.append(path)
        expected[str(path)] = digest(continue_rollout(env, actions(250, seed=2, scale=0.3)))
    for hash_seed in ("0", "4242"):
        assert _fresh_process(hash_seed, pickles) == expected


# ----------------------------------------------------------------------------- leaderboard
def test_a_leaderboard_cell_is_reproducible() -> None:
    """The same cell twice (a stochastic agent on a stochastic scenario): every metric
    identical; only wall-clock columns differ."""
    from leaderboard.cells import Cell
    from leaderboard.evaluate import run_cell
    from leaderboard.registry import all_agents
    from leaderboard.scenarios import load_scenarios

    agent = next(a for a in all_agents() if a.name == "trivial/random_self_motion")
    scenario = next(s for s in load_scenarios().scenarios if s.mismatch > 0 and s.task == "thesis")
    from dataclasses import replace

    cell = Cell(agent=agent, scenario=replace(scenario, plant="analytic"), seed=7, quick=True)
    a, b = run_cell(cell), run_cell(cell)
    assert a.error is None and b.error is None
    keep = [k for k in a.row if "wall" not in k]
    assert {k: a.row[k] for k in keep} == {k: b.row[k] for k in keep}
    assert a.traces is not None and a.traces.equals(b.traces)


PICKLE_MAX_BYTES = 2_000_000
"""A pickled env (MuJoCo plant, mid-episode) stays small: measured 0.93 MB, of which the
MjModel 0.37 MB and the MjData (which carries its own model copy) 0.54 MB; a skybox texture of
512 x 3072 texels once made it 10 MB (issue 17)."""


def test_a_pickled_env_is_small() -> None:
    env = make("Puma560Avoid-v0", plant="mujoco")
    env.reset(seed=SEED)
    env.step(np.zeros(6, dtype=np.float32))
    assert len(pickle.dumps(env)) < PICKLE_MAX_BYTES
