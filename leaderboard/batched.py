"""Many leaderboard cells in one compiled batch: the fast path of the runner.

The single-env evaluation (:func:`leaderboard.evaluate.run_cell`) costs ~0.25-0.5 ms of
Python per inner step (8000 inner steps per episode, 2-5 s per cell on this project's
machine). The batched env (:class:`puma_gym.envs.batched.BatchedPuma560AvoidEnv`, analytic
plant) steps N episodes in one numba call; this module runs a group of cells of the same
agent and env configuration in it, one env per cell, and returns one
:class:`~leaderboard.cells.CellResult` per cell, with the metrics an
:class:`~puma_gym.metrics.EpisodeRecorder` fed with each env's info would give, recorded
for all envs at once (:class:`~puma_gym.metrics.BatchEpisodeRecorder`).

How each kind of agent runs in the batch:

* ``baseline`` (a thesis controller + avoidance, torque mode in the single env): the
  self-motion mode of the env with the same controller, avoidance and reference
  (``reference_mode="thesis"``, the :class:`baselines.BaselinePolicy` default) and a zero
  residual action. The stack then runs inside the env at every inner step (1 ms), as the
  torque-mode policy does at ``action_repeat=1``, on the same scenario (obstacle and
  nominal payload). One difference: the torque-mode policy's first command is zero (one
  control step of delay), the in-env stack acts from the first inner step; the start
  transients differ (e.g. a 16.5 vs 12.5 N m peak of tau_1 at 0.05 s on
  ``blocking-thesis-07``) and agree to rounding from 0.3 s on; outcomes and distance
  minima agree (tested, ``tests/leaderboard/test_batched.py``). So a maximum error or
  torque reached in the first 0.3 s may differ from the single env's; the thesis tables
  keep the single env (MuJoCo). The env steps in blocks of 10 inner steps, so the
  per-step *samples* (RMS errors, control energy, time below D0) are taken every 10 ms; the
  maxima and minima (errors, torques, distances, clearance) and the outcome are over every
  inner step, as in the single env.
* ``sb3``: the model predicts on the whole batch of observations at once.
* any other policy (trivial, reference, object): one policy object per cell
  (``load_policy(spec, seed=cell.seed)``), each predicting its own env's observation.

A scenario's own tool path (the ``random_trajectory`` tier: ``trajectory``, an embedded
document) is a shared kwarg of the batch (the compiled trajectory table is per env
instance), so the cells of one agent on one path form one batch.

Per-env scenarios: each env is reset with its cell's seed and the scenario's obstacle,
payload and mismatch as reset options (the single env's :class:`ScenarioSampler` draws the
mismatch factors from the seed in the same order), so every env sees its cell's episode. A
moving obstacle's cell is reset with its ``obstacle_path`` (the env made with
``moving_obstacle=True``, as in the single env); a learned agent trained without it sees
the observation through :mod:`leaderboard.adapter` (the velocity block removed), as in
the single env.

Capability: :func:`batch_support` is the one check. It builds (once per configuration) the
batched env of a cell's configuration; whatever the compiled kernel does not implement
(adaptive laws ``smc_mdi2`` / ``smc_mdd2``, CASIF, the MuJoCo plant, quick episodes, a
trajectory kwarg that is not a document or a file path, a moving obstacle the kernel
refuses) makes it return the reason, and the
runner evaluates that cell in the single env. The batched env refuses self-motion
configurations other than the residual agents' (``smc_mdi1``, no avoidance, clik) although
its kernel runs every non-adaptive compiled stack; :class:`_AnyStackBatch` builds the
kernel for the cell's own stack (a workaround listed for the env's owner).
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping, Sequence
from functools import lru_cache
from typing import Any

import numpy as np

from leaderboard.cells import Cell, CellResult

__all__ = ["MAX_BATCH", "batch_support", "batch_key", "run_batch"]

MAX_BATCH = 64
"""Largest number of cells in one batch (the batched env's benchmark size)."""

SCENARIO_KEYS = ("obstacle_centre", "obstacle_radius", "payload", "mismatch")
"""Env kwargs that differ between the cells of one batch: passed as reset options per env
(a moving obstacle's cell passes its ``obstacle_path`` instead of the centre and radius;
``moving_obstacle=True`` stays a shared kwarg, so moving and fixed-obstacle cells of an
agent trained without it are separate batches)."""


def _batch_kwargs(cell: Cell) -> tuple[dict[str, Any], dict[str, Any]]:
    """(env kwargs shared by the batch, per-env reset options) of ``cell``: the id's
    registered kwargs, then the cell's (``Cell.env_kwargs``); a baseline as the
    self-motion stack with a zero residual."""
    import gymnasium as gym

    import puma_gym  # noqa: F401  (registers the ids)

    kw = dict(gym.spec(cell.env_id).kwargs)
    kw.update(cell.env_kwargs())
    if cell.agent.kind == "baseline":
        kw.update(
            action_mode="self_motion",
            base_controller=cell.agent.controller,
            avoidance=cell.agent.avoidance,
            reference_mode="thesis",
        )
    options = {k: kw.pop(k) for k in SCENARIO_KEYS if k in kw}
    moving = cell.reset_options()
    if moving is not None:  # the path has its own centre and radius (the env refuses both)
        for key in ("obstacle_centre", "obstacle_radius"):
            options.pop(key, None)
        options.update(moving)
    kw["plant"] = "analytic"
    return kw, options


def batch_key(cell: Cell) -> str:
    """Cells with the same key can share one batch (same agent, same shared kwargs, same
    observation adapter)."""
    kw, _ = _batch_kwargs(cell)
    adapter = cell.observation_adapter or ""
    return cell.agent.name + "|" + adapter + "|" + json.dumps(kw, sort_keys=True, default=repr)


def batch_support(cell: Cell) -> str | None:
    """``None`` if ``cell`` can run in a batch, else the reason why not (one check)."""
    if cell.quick:
        return "quick smoke episodes run in the single env"
    if cell.scenario.plant != "analytic":
        return f"plant {cell.scenario.plant!r}: the batched env runs the analytic plant only"
    try:
        kw, _ = _batch_kwargs(cell)
    except Exception as exc:  # noqa: BLE001 - an unknown env id: the single env reports it
        return f"{type(exc).__name__}: {exc}"
    # A trajectory document (a random_trajectory scenario's, Scenario.env_kwargs; made a
    # Trajectory in _make_env) or a file path is a shared kwarg with its full content in the
    # batch key, so only cells on the same tool path share a batch. Anything else (a
    # Trajectory object: the key would hold its repr, which is not its content) could put
    # two paths in one batch.
    traj = kw.get("trajectory")
    if traj is not None and not isinstance(traj, (str, Mapping)):
        return (f"a trajectory given as {type(traj).__name__} (not a document or a file): "
                "the batch key cannot tell paths apart; the single env runs it")
    if cell.scenario.obstacle_path is not None:
        why = _path_support(json.dumps(cell.scenario.obstacle_path, sort_keys=True))
        if why is not None:
            return why
    return _config_support(json.dumps(kw, sort_keys=True, default=repr), cell.agent.kind)


@lru_cache(maxsize=256)
def _path_support(path_json: str) -> str | None:
    """None if the compiled kernel evaluates the obstacle path (``pack_path`` packs its
    kind), else the reason (the single env runs every ``MovingObstacle``)."""
    from puma_gym.fast._path import pack_path
    from puma_gym.task.obstacle import MovingObstacle

    try:
        pack_path(MovingObstacle.from_dict(json.loads(path_json)))
    except (TypeError, ValueError, NotImplementedError) as exc:
        return f"obstacle path not in the compiled batch kernel: {exc}"
    return None


@lru_cache(maxsize=256)
def _config_support(kw_json: str, kind: str) -> str | None:
    kw = json.loads(kw_json)
    try:
        env = _make_env(1, kw)
    except NotImplementedError as exc:
        return f"not in the compiled batch kernel: {exc}"
    env.close()
    return None


class _AnyStackBatch:
    """Factory of a :class:`BatchedPuma560AvoidEnv` whose kernel runs the configuration's
    own self-motion stack: the env is built with the residual agents' stack (the only one
    its constructor accepts) and its kernel rebuilt for ``cfg``. Only private attributes of
    the env are touched (``config``, ``_scenario``, ``_kernel``); the kernel itself refuses
    what it cannot run (adaptive laws, CASIF) with NotImplementedError."""

    @staticmethod
    def make(n: int, cfg: Any) -> Any:
        from puma_gym.envs.batched import BatchedPuma560AvoidEnv
        from puma_gym.envs.compiled import kernel_config
        from puma_gym.envs.scenario import ScenarioSampler
        from puma_gym.fast.batch import BatchKernel

        safe = dataclasses.replace(
            cfg, base_controller="smc_mdi1", avoidance="none", reference_mode="clik"
        )
        env = BatchedPuma560AvoidEnv(n, config=safe, full_info=True)
        if safe == cfg:
            return env
        env.config = cfg
        env._scenario = ScenarioSampler(cfg)
        env._kernel = BatchKernel(n, kernel_config(cfg))
        return env


def _make_env(n: int, kw: dict[str, Any]) -> Any:
    from leaderboard.cells import env_ready
    from puma_gym.envs.config import EnvConfig

    cfg = EnvConfig.from_kwargs("leaderboard batch", **env_ready(kw))
    if cfg.action_mode == "self_motion":
        return _AnyStackBatch.make(n, cfg)
    from puma_gym.envs.batched import BatchedPuma560AvoidEnv

    return BatchedPuma560AvoidEnv(n, config=cfg, full_info=True)


def run_batch(cells: Sequence[Cell]) -> list[CellResult]:
    """Evaluate ``cells`` (all with the same :func:`batch_key`) in one batched env."""
    from leaderboard.registry import ZeroSelfMotionPolicy, load_policy
    from puma_gym.metrics import BatchEpisodeRecorder

    cells = list(cells)
    if not cells:
        return []
    keys = {batch_key(c) for c in cells}
    if len(keys) != 1:
        raise ValueError("run_batch needs cells of one agent and configuration")
    t0 = time.perf_counter()
    n = len(cells)
    kw, _ = _batch_kwargs(cells[0])
    env = _make_env(n, kw)
    try:
        spec = cells[0].agent
        shared: Any = None
        policies: list[Any] = []
        if spec.kind == "baseline":
            policies = [ZeroSelfMotionPolicy() for _ in cells]
        elif spec.kind == "sb3":
            from leaderboard.adapter import adapt_policy

            # the one adapter of the single env (a learned agent without the obstacle
            # velocity on moving-obstacle cells), on the whole batch of observations
            shared = adapt_policy(
                load_policy(spec, seed=cells[0].seed), cells[0].observation_adapter, env.task
            )
        else:
            policies = [load_policy(spec, seed=c.seed) for c in cells]
        seeds = [int(c.seed) for c in cells]
        recorder = BatchEpisodeRecorder(n, task=env.task)
        obs = np.zeros(env.observation_space.shape)
        reset_infos = []
        for i, cell in enumerate(cells):
            _, options = _batch_kwargs(cell)
            if i > 0:
                mask = np.zeros(n, dtype=bool)
                mask[i] = True
                options["reset_mask"] = mask
            o, info = env.reset(seed=seeds, options=options)
            obs[i] = o[i]
            if i == 0:
                obs[:] = o
            reset_infos.append(info)
        recorder.add_per_env(reset_infos)  # env i's t = 0 sample: row i of its own reset
        for p, seed in zip(policies, seeds, strict=False):
            if hasattr(p, "reset"):
                p.reset(seed=seed)
        done = np.zeros(n, dtype=bool)
        steps = np.zeros(n, dtype=np.int64)
        start = np.ones((1,), dtype=bool)
        while not done.all():
            if shared is not None:
                actions = np.asarray(shared.predict(obs, deterministic=True)[0], dtype=np.float64)
                actions = actions.reshape(n, 6)
            else:
                actions = np.zeros((n, 6))
                for i, p in enumerate(policies):
                    if not done[i]:
                        a, _ = p.predict(obs[i], episode_start=start, deterministic=True)
                        actions[i] = np.asarray(a, dtype=np.float64).reshape(6)
            start = np.zeros((1,), dtype=bool)
            actions[done] = 0.0
            obs, _, terminated, truncated, info = env.step(actions)
            recorder.add(info, active=~done)
            steps[~done] += 1
            done |= np.asarray(terminated, dtype=bool) | np.asarray(truncated, dtype=bool)
        wall = time.perf_counter() - t0
        out = []
        for i in range(n):
            row: dict[str, Any] = recorder.summary(i)
            row["episode_wall_s"] = wall / n
            row["env_steps"] = int(steps[i])
            row["batched"] = n
            out.append(CellResult(row=row, traces=recorder.traces(i), error=None))
        return out
    finally:
        env.close()
