"""Shared helpers of the reliability tests: short trajectories, seeded rollouts, hashing,
and small policy objects the leaderboard can import by ``module:attribute``.

Everything here is importable by a fresh interpreter (``python -c``) started in the
repository root, which the fresh-process determinism test relies on.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import puma_gym  # noqa: F401  (registers the ids)
from tests.envs._helpers import SHORT_ACTION_REPEAT, short_trajectory  # noqa: F401  (re-exported)

REPO = Path(__file__).resolve().parents[2]

RANDOMISED: dict[str, Any] = {
    "obstacle_offset_range": (0.04, 0.04, 0.02),
    "payload_range": (150.0, 300.0),
    "mismatch": 0.2,
}
"""Opt-in randomisation: with it, the seed decides the obstacle, payload and plant factors."""


SHORT = short_trajectory()


def make(env_id: str = "Puma560Avoid-v0", **kwargs: Any) -> gym.Env:
    """``gym.make`` on the analytic plant and the short trajectory unless told otherwise
    (self-motion ids on it: :data:`SHORT_ACTION_REPEAT` inner steps per action)."""
    kwargs.setdefault("plant", "analytic")
    kwargs.setdefault("trajectory", SHORT)
    return gym.make(env_id, **{**batched_kwargs(env_id), **kwargs})


def batched_kwargs(env_id: str) -> dict[str, Any]:
    """What the batched env class needs to be ``env_id`` on :data:`SHORT`: the id's
    registered kwargs (the self-motion ids' interface) with :data:`SHORT_ACTION_REPEAT`."""
    kw = dict(gym.spec(env_id).kwargs)
    if kw.get("action_mode") == "self_motion":
        kw["action_repeat"] = SHORT_ACTION_REPEAT
    return kw


def actions(n: int, seed: int = 1, scale: float = 0.05, num_envs: int | None = None) -> np.ndarray:
    """``n`` seeded Gaussian actions (float32), shape (n, 6) or (n, num_envs, 6)."""
    rng = np.random.default_rng(seed)
    shape = (n, 6) if num_envs is None else (n, num_envs, 6)
    return (scale * rng.standard_normal(shape)).astype(np.float32)


INFO_KEYS = ("q", "qd", "tau", "t", "D2", "D3", "clearance", "payload", "obstacle_centre")
"""The info entries compared bitwise by the determinism tests (plus obs, reward, flags)."""


def record_step(obs: Any, reward: Any = None, term: Any = None, trunc: Any = None,
                info: dict[str, Any] | None = None) -> list[np.ndarray]:
    """The arrays of one step (or reset) that must be bitwise reproducible."""
    out = [np.asarray(obs, dtype=np.float64)]
    if reward is not None:
        out += [np.asarray(reward, dtype=np.float64), np.asarray(term), np.asarray(trunc)]
    if info is not None:
        for k in INFO_KEYS:
            if k in info:
                out.append(np.asarray(info[k], dtype=np.float64))
        out.append(np.asarray(sorted(info["mismatch"].items()), dtype=object).astype(str))
    return out


def rollout(env: gym.Env, seed: int, acts: np.ndarray, options: dict | None = None,
            stop_at_end: bool = True, with_info: bool = True) -> list[np.ndarray]:
    """Reset with ``seed`` and step through ``acts``; the first episode only by default
    (``stop_at_end=False``: reset after each end, unseeded, and go on). ``with_info=False``
    records observations, rewards and flags only (what a vector env returns per env)."""
    obs, info = env.reset(seed=seed, options=options)
    out = record_step(obs, info=info if with_info else None)
    for a in acts:
        obs, r, term, trunc, info = env.step(a)
        out += record_step(obs, r, term, trunc, info if with_info else None)
        if term or trunc:
            if stop_at_end:
                break
            obs, info = env.reset()
            out += record_step(obs, info=info if with_info else None)
    return out


def vector_rollout_env0(vec: Any, seed: int, acts: np.ndarray) -> list[np.ndarray]:
    """The first episode of env 0 of a vector env (reset with ``seed``: env 0 gets ``seed``),
    recorded as :func:`rollout` with ``with_info=False``; ``acts`` has shape (n, N, 6)."""
    obs, _ = vec.reset(seed=seed)
    out = record_step(obs[0])
    for a in acts:
        obs, r, term, trunc, _ = vec.step(a)
        out += record_step(obs[0], r[0], term[0], trunc[0])
        if term[0] or trunc[0]:
            break
    return out


def continue_rollout(env: gym.Env, acts: np.ndarray) -> list[np.ndarray]:
    """Step an env already mid-episode through ``acts`` (stops at the episode end)."""
    out: list[np.ndarray] = []
    for a in acts:
        obs, r, term, trunc, info = env.step(a)
        out += record_step(obs, r, term, trunc, info)
        if term or trunc:
            break
    return out


CONFIGS: tuple[tuple[str, str], ...] = (
    ("Puma560Avoid-v0", "analytic"),
    ("Puma560Avoid-v0", "mujoco"),
    ("Puma560AvoidSelfMotion-v0", "analytic"),
)
"""(env id, plant) of the determinism matrix."""
SEED = 11
N_STEPS = {"Puma560Avoid-v0": 250, "Puma560AvoidSelfMotion-v0": 60}
"""Steps per config: three episodes or more (torque: tracking ends after ~80 steps of
these actions; self-motion: 10 inner steps per step, truncated every 20 steps)."""
PICKLE_AFTER = 10


def reference_rollouts() -> dict[str, list[np.ndarray]]:
    """The reference of the determinism matrix: for each config, seed :data:`SEED`, the
    randomised scenario, :data:`N_STEPS` seeded actions, several episodes."""
    out = {}
    for env_id, plant in CONFIGS:
        env = make(env_id, plant=plant, **RANDOMISED)
        out[f"{env_id}/{plant}"] = rollout(env, SEED, actions(N_STEPS[env_id], scale=0.3),
                                           stop_at_end=False)
        env.close()
    return out


def fresh_process_main() -> None:
    """Entry point of the fresh-process test: print the digests of the reference rollouts
    and, given pickle files as arguments, of the continuation of each pickled env."""
    import json
    import pickle
    import sys

    res = {k: digest(v) for k, v in reference_rollouts().items()}
    for path in sys.argv[1:]:
        with open(path, "rb") as f:
            env = pickle.load(f)
        res[path] = digest(continue_rollout(env, actions(250, seed=2, scale=0.3)))
    print(json.dumps(res))


def digest(arrays: list[np.ndarray]) -> str:
    """SHA-256 over the exact bytes (dtype, shape and content) of ``arrays``."""
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes() if a.dtype != object else repr(a.tolist()).encode())
    return h.hexdigest()


def first_difference(a: list[np.ndarray], b: list[np.ndarray]) -> str | None:
    """None if ``a`` and ``b`` are bitwise equal, else where they first differ."""
    if len(a) != len(b):
        return f"lengths differ: {len(a)} != {len(b)}"
    for i, (x, y) in enumerate(zip(a, b, strict=True)):
        x, y = np.asarray(x), np.asarray(y)
        if x.shape != y.shape or x.dtype != y.dtype:
            return f"entry {i}: {x.dtype}{x.shape} != {y.dtype}{y.shape}"
        same = x.tolist() == y.tolist() if x.dtype == object else x.tobytes() == y.tobytes()
        if not same:
            return f"entry {i}: {x!r} != {y!r}"
    return None


def files_under(path: Path) -> set[str]:
    """Every file and folder below ``path`` (relative names), empty if it does not exist."""
    if not path.exists():
        return set()
    return {str(p.relative_to(path)) for p in path.rglob("*")}


# ---------------------------------------------------------------- leaderboard user policies
class CrashingPolicy:
    """A torque-mode policy that raises on its 3rd call (a user agent with a bug)."""

    action_mode = "torque"

    def __init__(self) -> None:
        self.calls = 0

    def reset(self, seed: int | None = None) -> None:
        self.calls = 0

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        self.calls += 1
        if self.calls >= 3:
            raise ZeroDivisionError("reliability test: the policy crashed on purpose")
        return np.zeros(6, dtype=np.float32), state


class NaNPolicy:
    """A torque-mode policy that returns NaN actions (the env must refuse them)."""

    action_mode = "torque"

    def reset(self, seed: int | None = None) -> None:
        return None

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return np.full(6, np.nan, dtype=np.float32), state


class ZeroTorquePolicy:
    """A torque-mode policy that always returns zero torque (a well-behaved user agent)."""

    action_mode = "torque"

    def reset(self, seed: int | None = None) -> None:
        return None

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        return np.zeros(6, dtype=np.float32), state


class NoModePolicy:
    """A policy object without ``action_mode`` (the leaderboard must reject it)."""

    def predict(self, obs: Any, state: Any = None, **_: Any) -> tuple[np.ndarray, Any]:
        return np.zeros(6, dtype=np.float32), state


def _pid_alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - alive, another user's
        return True
    return True


def _sync_folder() -> Path | None:
    import os

    sync = os.environ.get("PUMA_REL_SYNC")
    return Path(sync) if sync else None


def _log(msg: str) -> None:
    import os
    import time

    folder = _sync_folder()
    if folder is not None:
        with open(folder / "log.txt", "a") as f:
            f.write(f"{time.time():.3f} pid={os.getpid()} {msg}\n")


def _announce_running() -> None:
    """With ``PUMA_REL_SYNC=<folder>``: mark this worker process as running a slow cell."""
    import os

    folder = _sync_folder()
    if folder is not None:
        (folder / f"slow-{os.getpid()}").touch()


def _wait_for_a_running_slow_cell(timeout: float = 30.0) -> None:
    """With ``PUMA_REL_SYNC``: wait until a live worker announced a running slow cell
    (markers of dead workers, from an earlier pool, do not count)."""
    import time

    folder = _sync_folder()
    if folder is None:
        return
    _log("dying waits")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(_pid_alive(int(p.name.split("-")[1])) for p in folder.glob("slow-*")):
            return
        time.sleep(0.02)
    _log("dying gave up waiting")


class DyingPolicy:
    """A torque-mode policy whose worker process dies (``os._exit``) on its 2nd call; in
    the main process (``--jobs 1``) it raises instead, so a test can never kill pytest.

    With ``PUMA_REL_SYNC`` set it dies only once a :class:`SlowZeroPolicy` cell is running
    in another live worker, so that a sound cell is in flight when this worker dies.
    """

    action_mode = "torque"

    def __init__(self) -> None:
        self.calls = 0

    def reset(self, seed: int | None = None) -> None:
        self.calls = 0

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        import multiprocessing
        import os

        self.calls += 1
        if self.calls >= 2:
            if multiprocessing.parent_process() is None:
                raise RuntimeError("DyingPolicy: would kill the main process")
            _wait_for_a_running_slow_cell()
            _log("dying exits")
            os._exit(3)
        return np.zeros(6, dtype=np.float32), state


class SlowZeroPolicy(ZeroTorquePolicy):
    """:class:`ZeroTorquePolicy` whose first action takes 8 s (announced with
    ``PUMA_REL_SYNC``): a long, sound cell."""

    def reset(self, seed: int | None = None) -> None:
        self.first = True

    def predict(self, obs: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        import time

        if getattr(self, "first", True):
            self.first = False
            _announce_running()
            _log("slow sleeps")
            time.sleep(8.0)
            _log("slow done")
        return np.zeros(6, dtype=np.float32), state
