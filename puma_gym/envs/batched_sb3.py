"""Stable-Baselines3 adapter of the batched env (needs the ``rl`` extra: SB3 and torch).

Kept apart from :mod:`puma_gym.envs.batched` so that the core package never imports torch.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.vector import AutoresetMode
from numpy.typing import NDArray
from stable_baselines3.common.vec_env import VecEnv as _SB3VecEnv

from puma_gym.envs.batched import BatchedPuma560AvoidEnv

Arr = NDArray[np.float64]

__all__ = ["BatchedSB3VecEnv"]


class BatchedSB3VecEnv(_SB3VecEnv):
    """Stable-Baselines3 ``VecEnv`` over a :class:`BatchedPuma560AvoidEnv`.

    SB3 semantics: ``reset()`` returns the observations only (seeds from ``seed()`` and
    options from ``set_options()`` apply at the next reset); ``step`` resets finished envs
    in the same step, returns ``done = terminated | truncated``, and each finished env's
    info dict carries ``terminal_observation`` and ``TimeLimit.truncated``. The per-env
    info dicts hold only the keys in ``info_keys`` (default ``("cost", "termination")``):
    building all the batched env's keys for every env would cost more than the physics.
    Wrap with ``VecMonitor`` for episode statistics.

    Args:
        env: a ``BatchedPuma560AvoidEnv`` (it is switched to SAME_STEP autoreset), or
            None to build one from ``num_envs`` and ``**kwargs``.
        info_keys: batched-info keys copied into the per-env info dicts (scalar keys of
            the single env's info, e.g. "cost", "termination", "clearance", "t").
    """

    def __init__(
        self,
        env: BatchedPuma560AvoidEnv | None = None,
        num_envs: int = 64,
        info_keys: Sequence[str] = ("cost", "termination"),
        **kwargs: Any,
    ) -> None:
        if env is None:
            env = BatchedPuma560AvoidEnv(
                num_envs,
                autoreset_mode=AutoresetMode.SAME_STEP,
                full_info=bool(info_keys),
                **kwargs,
            )
        elif kwargs:
            raise ValueError("give either env or the env's keyword arguments, not both")
        env.autoreset_mode = AutoresetMode.SAME_STEP
        env.metadata["autoreset_mode"] = AutoresetMode.SAME_STEP
        if info_keys:
            env.full_info = True
        self.env = env
        self.info_keys = tuple(info_keys)
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: Arr | None = None

    def reset(self) -> Arr:
        seeds = self._seeds if any(s is not None for s in self._seeds) else None
        options = self._options
        opts: dict[str, Any] | None = None
        if any(options):
            if not all(o == options[0] for o in options):
                raise ValueError("BatchedSB3VecEnv applies one options dict to every env")
            opts = dict(options[0])
        obs, _ = self.env.reset(seed=seeds, options=opts)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[Arr, Arr, NDArray[np.bool_], list[dict[str, Any]]]:
        assert self._actions is not None, "step_async must be called before step_wait"
        obs, reward, terminated, truncated, info = self.env.step(self._actions)
        self._actions = None
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        src = info.get("final_info", {}) if done.any() else {}
        for key in self.info_keys:
            values = info[key]
            final = src.get(key) if src else None
            for i in range(self.num_envs):
                v = final[i] if (final is not None and done[i]) else values[i]
                infos[i][key] = v.item() if isinstance(v, np.generic) else v
        if done.any():
            final_obs = info["final_obs"]
            for j in np.flatnonzero(done).tolist():
                infos[j]["terminal_observation"] = final_obs[j]
                infos[j]["TimeLimit.truncated"] = bool(truncated[j] and not terminated[j])
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    # --- attribute access (one underlying object holds every env) --------------------
    def _indices(self, indices: Any) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        value = getattr(self.env, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: Any = None, **method_kwargs: Any
    ) -> list[Any]:
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


# =========================================================================================
# Throughput measurement: python -m puma_gym.envs.batched [num_envs ...]
# =========================================================================================
def benchmark(
    num_envs: int = 64,
    action_mode: str = "torque",
    steps: int = 2000,
    full_info: bool = True,
    **env_kwargs: Any,
) -> dict[str, float]:
    """Inner steps per second of a ``BatchedPuma560AvoidEnv`` on small random actions.

    Times blocks of env steps (wall and thread CPU time) and reports the medians and the
    best blocks: on a machine shared with other jobs, the best block is the cost without
    preemption, the CPU time the cost without waiting."""
    import time

    env = BatchedPuma560AvoidEnv(
        num_envs, action_mode=action_mode, full_info=full_info, **env_kwargs
    )
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, (64, num_envs, 6))
    if action_mode == "torque":
        actions[:, :, 1] += 0.35  # roughly the shoulder's holding torque
    block = 10 if action_mode == "torque" else 1
    wall, cpu = [], []
    for b in range(max(1, steps // block)):
        t0, c0 = time.perf_counter(), time.thread_time()
        for i in range(block):
            env.step(actions[(b * block + i) % 64])
        wall.append((time.perf_counter() - t0) / block)
        cpu.append((time.thread_time() - c0) / block)
    inner = num_envs * env.action_repeat
    best, median, cpu_median = float(np.min(wall)), float(np.median(wall)), float(np.median(cpu))
    return {
        "step_s_best": best,
        "step_s_median": median,
        "step_cpu_s_median": cpu_median,
        "inner_steps_per_s_best": inner / best,
        "inner_steps_per_s_median": inner / median,
        "inner_steps_per_s_cpu_median": inner / cpu_median,
    }


if __name__ == "__main__":  # pragma: no cover - manual measurement
    import sys

    sizes = [int(a) for a in sys.argv[1:]] or [1, 8, 64]
    for mode in ("torque", "self_motion"):
        for n in sizes:
            r = benchmark(n, mode, steps=2000 if mode == "torque" else 150)
            print(
                f"{mode:11s} N={n:3d}: inner steps/s best block "
                f"{r['inner_steps_per_s_best']:9,.0f} ({r['step_s_best'] * 1e6:6.0f} us/step), "
                f"median {r['inner_steps_per_s_median']:9,.0f}, "
                f"median on CPU time {r['inner_steps_per_s_cpu_median']:9,.0f}"
            )
