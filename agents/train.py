"""``python -m agents.train``: train a residual self-motion agent with Stable-Baselines3.

Usage::

    python -m agents.train --algo sac --task redundant --timesteps 40000 --seed 0
    python -m agents.train --algo ppo --task redundant --seed 1 --hp learning_rate=1e-4

Hyperparameters come from ``agents/hyperparams/<algo>.yml`` (rl-baselines3-zoo's format,
entry = the task preset's env id; :func:`load_hyperparams`), overridden by ``--hp KEY=VALUE``
(VALUE parsed as YAML).
The actor's output layer is zeroed before training (:func:`agents.residual.zero_init_residual`):
the deterministic policy starts exactly at the base controller (checked, and recorded in
the config as ``zero_init_checked``).

Output folder (``--out``, default ``runs/<algo>_<task>_s<seed>_<time>``):

* ``model.zip``: the SB3 model (``model.save``); load it with :func:`agents.loading.load_agent`;
* ``config.json``: the exact configuration: algorithm, every SB3 argument, policy kwargs,
  env id and the agent's interface env kwargs (``env_kwargs``, the part the leaderboard
  reuses), the training randomisation (``train_env_kwargs``), reward, seed, budget, git
  commit (and whether the tree was dirty), package versions, the command line, wall time,
  env and plant steps;
* ``evaluations.json``: the periodic evaluations (deterministic policy on
  :data:`agents.evaluate.VALIDATION_SEED` scenarios, step 0 included);
* ``progress.csv`` (SB3 logger) and ``tb/`` (TensorBoard, when ``tensorboard`` is installed).

torch runs on one thread (``--threads``): the machine is shared.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import shlex
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.evaluate import (
    VALIDATION_SEED,
    _batched_supported,
    eval_scenarios,
    evaluate_policy,
    evaluate_policy_batched,
    trajectory_hash,
)
from agents.gate import gate_action
from agents.residual import (
    TASK_PRESETS,
    TRAIN_RANDOMISATION,
    RewardConfig,
    agent_env_kwargs,
    make_env,
    make_vec_env,
    residual_is_zero,
    zero_init_residual,
)
from puma_gym import provenance

__all__ = ["ALGOS", "HYPERPARAMS_DIR", "load_hyperparams", "train", "main"]

ALGOS = ("sac", "ppo")
HYPERPARAMS_DIR = Path(__file__).resolve().parent / "hyperparams"
REPO_ROOT = Path(__file__).resolve().parent.parent
CONFIG_FORMAT = "puma-gym-agent/1"
_META_KEYS = {
    "n_timesteps",
    "policy",
    "policy_kwargs",
    "env_kwargs",
    "reward",
    "eval_freq",
    "eval_scenarios",
    "train_episode_s",
    "n_envs",
    "scenario_pool",
    "normalize",
    "action_gate",
}


class ConfigError(ValueError):
    """Bad hyperparameters or command-line input."""


REWARD_WRAPPER = "agents.residual.ResidualReward"
TRAIN_SECTION = "agents.train"
_TRAIN_SECTION_KEYS = {"eval_freq", "eval_scenarios", "train_episode_s", "scenario_pool"}
MAX_HYPERPARAMS_BYTES = 1 << 20


def load_hyperparams(algo: str, task: str, path: str | Path | None = None) -> dict[str, Any]:
    """The hyperparameters of preset ``task`` in ``agents/hyperparams/<algo>.yml`` (or ``path``).

    The file is in rl-baselines3-zoo's format, keyed by env id (``TASK_PRESETS[task].env_id``),
    so ``rl_zoo3.train --conf-file`` uses it as it is. Returned in agents.train's form: the
    entry's ``env_wrapper`` (only :data:`REWARD_WRAPPER`) becomes ``reward`` (its
    ``config``), the training randomisation is taken out of ``env_kwargs`` (it must equal
    :data:`agents.residual.TRAIN_RANDOMISATION`, which :func:`train` applies), and the
    ``agents.train`` section's entry for the env id (``eval_freq``, ``eval_scenarios``,
    ``train_episode_s``) is merged in.
    """
    if algo not in ALGOS:
        raise ConfigError(f"--algo must be one of {ALGOS}, got {algo!r}")
    if task not in TASK_PRESETS:
        raise ConfigError(f"--task must be one of {sorted(TASK_PRESETS)}, got {task!r}")
    env_id = TASK_PRESETS[task].env_id
    file = Path(path) if path is not None else HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        size = file.stat().st_size
        if size > MAX_HYPERPARAMS_BYTES:
            raise ConfigError(f"{file} is {size} bytes; a hyperparameter file is at most 1 MiB")
        doc = yaml.safe_load(file.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"cannot read hyperparameters {file}: {exc}") from None
    if not isinstance(doc, dict) or env_id not in doc:
        raise ConfigError(
            f"{file} has no entry for env id {env_id!r} (task preset {task!r}); "
            f"entries: {sorted(k for k in (doc or {}) if k != TRAIN_SECTION)}"
        )
    hp = doc[env_id]
    if not isinstance(hp, dict):
        raise ConfigError(f"{file}: entry {env_id!r} must be a mapping")
    hp = dict(hp)
    if "reward" in hp:
        raise ConfigError(
            f"{file}: entry {env_id!r}: the reward goes in env_wrapper "
            f"(- {REWARD_WRAPPER}: {{config: {{...}}}}), not in a 'reward' key"
        )
    hp["reward"] = _reward_from_wrapper(hp.pop("env_wrapper", None), f"{file}: {env_id}")
    env_kwargs = dict(hp.get("env_kwargs") or {})
    for key, value in TRAIN_RANDOMISATION.items():
        if key in env_kwargs and _as_list(env_kwargs.pop(key)) != _as_list(value):
            raise ConfigError(
                f"{file}: {env_id} env_kwargs {key} must be the training randomisation "
                f"{list(value)} (agents.residual.TRAIN_RANDOMISATION), or be left out"
            )
    hp["env_kwargs"] = env_kwargs
    section = doc.get(TRAIN_SECTION) or {}
    extra = section.get(env_id) or {} if isinstance(section, dict) else None
    if not isinstance(extra, dict):
        raise ConfigError(f"{file}: {TRAIN_SECTION} must map env ids to mappings")
    unknown = set(extra) - _TRAIN_SECTION_KEYS
    if unknown:
        raise ConfigError(
            f"{file}: {TRAIN_SECTION}.{env_id} has unknown keys {sorted(unknown)}; "
            f"allowed: {sorted(_TRAIN_SECTION_KEYS)}"
        )
    hp.update(extra)
    return hp


def _scenario_pool(raw: Any) -> tuple[list[dict[str, Any]], dict[str, Any]] | None:
    """(pool entries, record for config.json) of an ``agents.train`` ``scenario_pool``
    setting ``{file: <path relative to agents/>, sha256: <hex>}`` (None: no pool)."""
    if raw is None:
        return None
    from agents.train_scenarios import PoolFileError, load_pool

    if not isinstance(raw, dict) or set(raw) != {"file", "sha256"}:
        raise ConfigError(
            f"scenario_pool must be a mapping with the keys 'file' and 'sha256', got {raw!r}"
        )
    path = Path(raw["file"])
    if not path.is_absolute():
        path = Path(__file__).resolve().parent / path
    try:
        pool = load_pool(path, expect_sha256=str(raw["sha256"]))
    except PoolFileError as exc:
        raise ConfigError(str(exc)) from None
    return pool, {"file": str(raw["file"]), "sha256": str(raw["sha256"]), "entries": len(pool)}


def _as_list(value: Any) -> Any:
    return [float(v) for v in value] if isinstance(value, list | tuple) else value


def _reward_from_wrapper(raw: Any, where: str) -> dict[str, Any] | None:
    """The ResidualReward ``config`` of an rl_zoo3 ``env_wrapper`` entry (None: no entry)."""
    if raw is None:
        return None
    items = raw if isinstance(raw, list) else [raw]
    if len(items) != 1:
        raise ConfigError(f"{where}: env_wrapper must be the single wrapper {REWARD_WRAPPER}")
    item = items[0]
    name, kwargs = (
        next(iter(item.items())) if isinstance(item, dict) and len(item) == 1 else (item, {})
    )
    if name != REWARD_WRAPPER:
        raise ConfigError(f"{where}: env_wrapper must be {REWARD_WRAPPER}, got {item!r}")
    kwargs = dict(kwargs or {})
    if set(kwargs) - {"config"}:
        raise ConfigError(f"{where}: {REWARD_WRAPPER} takes only 'config', got {sorted(kwargs)}")
    config = kwargs.get("config")
    if config is not None and not isinstance(config, dict):
        raise ConfigError(f"{where}: {REWARD_WRAPPER} config must be a mapping")
    return config


def _parse_overrides(items: list[str] | None) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--hp expects KEY=VALUE, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def _algo_class(algo: str) -> Any:
    import stable_baselines3 as sb3

    return {"sac": sb3.SAC, "ppo": sb3.PPO}[algo]


def _sb3_kwargs(algo: str, hp: dict[str, Any]) -> dict[str, Any]:
    import inspect

    cls = _algo_class(algo)
    allowed = set(inspect.signature(cls.__init__).parameters) - {"self", "policy", "env"}
    kwargs = {k: v for k, v in hp.items() if k not in _META_KEYS}
    unknown = set(kwargs) - allowed
    if unknown:
        raise ConfigError(
            f"unknown {algo.upper()} hyperparameters {sorted(unknown)}; allowed: {sorted(allowed)} "
            f"and {sorted(_META_KEYS)}"
        )
    for key in ("tensorboard_log", "verbose", "seed", "device", "_init_setup_model"):
        if key in kwargs:
            raise ConfigError(f"{key} is set by agents.train, not by the hyperparameter file")
    if isinstance(kwargs.get("train_freq"), list):
        kwargs["train_freq"] = tuple(kwargs["train_freq"])
    return kwargs


def _normalize_setting(raw: Any, n_envs: int) -> dict[str, bool] | None:
    """rl-baselines3-zoo's ``normalize`` key, reward normalisation only: None (absent or
    false), else ``{"norm_obs": False, "norm_reward": True}``. Observation normalisation is
    refused: a checkpoint is its policy weights alone (``agents.loading`` reads no running
    statistics), so the policy must see the env's own observation."""
    if raw is None or raw is False:
        return None
    if raw is True:
        raise ConfigError(
            "normalize: true would normalise observations, which a shipped checkpoint cannot "
            "reproduce (no statistics are saved); use normalize: {norm_obs: false, "
            "norm_reward: true}"
        )
    if not isinstance(raw, dict) or set(raw) != {"norm_obs", "norm_reward"} or raw[
        "norm_obs"] is not False or raw["norm_reward"] is not True:
        raise ConfigError(
            f"normalize must be {{norm_obs: false, norm_reward: true}} (or false), got {raw!r}"
        )
    if n_envs < 2:
        raise ConfigError("normalize needs the batched env (n_envs > 1)")
    return {"norm_obs": False, "norm_reward": True}


def _policy_kwargs(raw: Any) -> tuple[dict[str, Any], dict[str, Any]]:
    """(kwargs for SB3, JSON-able copy for config.json)."""
    from agents.loading import ACTIVATIONS

    if raw is None:
        return {}, {}
    if not isinstance(raw, dict):
        raise ConfigError(f"policy_kwargs must be a mapping, got {raw!r}")
    js = json.loads(json.dumps(raw))
    kw = dict(raw)
    if "activation_fn" in kw:
        name = kw["activation_fn"]
        if name not in ACTIVATIONS:
            raise ConfigError(f"activation_fn must be one of {ACTIVATIONS}, got {name!r}")
        import torch.nn as nn

        kw["activation_fn"] = getattr(nn, name)
    return kw, js


def _effective_policy_kwargs(model: Any, given: dict[str, Any]) -> dict[str, Any]:
    """The policy kwargs SB3 actually used (it adds e.g. ``use_sde``), JSON-able."""
    out = dict(given)
    for key, value in dict(getattr(model, "policy_kwargs", {}) or {}).items():
        if key == "activation_fn":
            out[key] = value.__name__
        elif key not in out:
            out[key] = json.loads(json.dumps(value))
    return out




def _versions() -> dict[str, str | None]:
    """Python and the versions of the libraries a trained model depends on."""
    return {
        "python": platform.python_version(),
        **provenance.versions(
            ("puma-gym", "stable-baselines3", "torch", "gymnasium", "mujoco", "numpy")
        ),
    }


class _EvalCallback:
    """Periodic deterministic evaluation on fixed validation scenarios (SB3 callback)."""

    def __new__(cls, *args: Any, **kwargs: Any) -> Any:  # build the real subclass lazily
        from stable_baselines3.common.callbacks import BaseCallback

        class EvalCallback(BaseCallback):
            def __init__(
                self,
                task: str,
                plant: str,
                env_kwargs: dict[str, Any],
                n: int,
                freq: int,
                log: Any,
                reward: Any = None,
                save_path: Any = None,
                gate: Any = None,
            ):
                super().__init__()
                self.gate = gate
                self.reward = reward
                self.save_path = save_path
                self.best: dict[str, Any] | None = None
                self.task = task
                self.plant = plant
                self.env_kwargs = env_kwargs
                self.scenarios = eval_scenarios(n, VALIDATION_SEED) if n > 0 else []
                self.freq = int(freq)
                self.log = log
                self.history: list[dict[str, Any]] = []
                self._next = 0

            def evaluate(self) -> None:
                if not self.scenarios:
                    return
                preset = TASK_PRESETS[self.task]
                policy = _PolicyView(self.model, self.gate)
                if self.plant == "analytic" and _batched_supported(self.env_kwargs):
                    rows = evaluate_policy_batched(
                        policy, self.env_kwargs, self.scenarios, reward=self.reward
                    )
                else:
                    rows = evaluate_policy(
                        policy,
                        preset.env_id,
                        self.env_kwargs,
                        self.scenarios,
                        plant=self.plant,
                        reward=self.reward,
                    )
                rec = {
                    "timesteps": int(self.num_timesteps),
                    "wall_s": time.perf_counter() - self.log["t0"],
                    "min_clearance_m": float(np.mean([r["min_clearance_m"] for r in rows])),
                    "max_pos_err_mm": float(np.max([r["max_pos_err_mm"] for r in rows])),
                    "max_tau_ratio": float(np.max([r["max_tau_ratio"] for r in rows])),
                    "saturation_count": float(np.sum([r["saturation_count"] for r in rows])),
                    "return": float(np.mean([r.get("return", np.nan) for r in rows])),
                    "rows": rows,
                }
                self.history.append(rec)
                for k in (
                    "min_clearance_m",
                    "max_pos_err_mm",
                    "max_tau_ratio",
                    "saturation_count",
                    "return",
                ):
                    self.logger.record(f"eval/{k}", rec[k])
                best = self.best is None or (
                    np.isfinite(rec["return"]) and rec["return"] > self.best["return"]
                )
                if best and self.save_path is not None:
                    self.model.save(self.save_path)
                    self.best = rec
                elif self.best is None:
                    self.best = rec
                print(
                    f"[eval] t={rec['timesteps']:>7d} wall={rec['wall_s']:7.1f}s "
                    f"clearance={rec['min_clearance_m']:.4f} m err={rec['max_pos_err_mm']:.4g} mm "
                    f"tau_ratio={rec['max_tau_ratio']:.3f} sat={rec['saturation_count']:.0f} "
                    f"return={rec['return']:.2f}{' (best)' if best else ''}",
                    file=sys.stderr,
                    flush=True,
                )

            def _on_training_start(self) -> None:
                self.evaluate()
                self._next = self.freq

            def _on_step(self) -> bool:
                if self.freq > 0 and self.num_timesteps >= self._next:
                    self._next += self.freq
                    self.evaluate()
                return True

        return EvalCallback(*args, **kwargs)


class _PolicyView:
    """``predict`` of an SB3 model, deterministic (and gated, as the loaded agent is), for
    the evaluation loop."""

    def __init__(self, model: Any, gate: Any = None) -> None:
        self.model = model
        self.gate = gate

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        action, state = self.model.predict(obs, deterministic=True)
        if self.gate is not None:
            action = gate_action(self.gate, obs, action)
        return action, state


def _gate(raw: Any, task: str) -> Any:
    """The hyperparameters' ``action_gate`` mapping as a gate (None if absent): a
    ProximityGate, or a ForesightGate with ``kind: foresight`` (:func:`agents.gate.gate_from_dict`)."""
    if raw is None:
        return None
    from agents.gate import gate_from_dict

    if not isinstance(raw, dict) or "task" in raw:
        raise ConfigError(f"action_gate must be a mapping of the gate's lengths (no 'task'), got {raw!r}")
    kw = agent_env_kwargs(task)
    fields = {**raw, "task": kw["task"]}
    if raw.get("kind") == "foresight":  # the prior's action units are the interface's
        if raw.get("self_motion_scale", kw["self_motion_scale"]) != kw["self_motion_scale"]:
            raise ConfigError(f"action_gate self_motion_scale must be the interface's "
                              f"{kw['self_motion_scale']!r} rad/s, got {raw['self_motion_scale']!r}")
        fields["self_motion_scale"] = kw["self_motion_scale"]
        from puma_gym.robot.params import DEFAULT_TOOL_LENGTH

        l6 = kw.get("tool_length", DEFAULT_TOOL_LENGTH)  # the prediction's wrist geometry
        if raw.get("tool_length", l6) != l6:
            raise ConfigError(f"action_gate tool_length must be the interface's {l6!r} m, got {raw['tool_length']!r}")
    try:
        return gate_from_dict(fields)
    except ValueError as exc:
        raise ConfigError(f"action_gate: {exc}") from None


def train(
    algo: str,
    task: str,
    timesteps: int | None,
    seed: int,
    *,
    plant: str | None = None,
    out: str | Path | None = None,
    hyperparams: str | Path | None = None,
    overrides: dict[str, Any] | None = None,
    progress: bool = True,
    threads: int = 1,
    eval_freq: int | None = None,
    eval_scenarios: int | None = None,
    command: list[str] | None = None,
    randomise: bool = True,
) -> Path:
    """Train and save; returns the output folder (see the module docstring)."""
    if task not in TASK_PRESETS:
        raise ConfigError(f"--task must be one of {sorted(TASK_PRESETS)}, got {task!r}")
    hp = load_hyperparams(algo, task, hyperparams)
    hp.update(overrides or {})
    n_timesteps = int(timesteps if timesteps is not None else hp.get("n_timesteps", 40000))
    if n_timesteps < 1:
        raise ConfigError(f"--timesteps must be >= 1, got {n_timesteps}")
    reward = RewardConfig.from_dict(hp.get("reward"))
    env_over = dict(hp.get("env_kwargs") or {})
    policy_kw, policy_kw_json = _policy_kwargs(hp.get("policy_kwargs"))
    sb3_kw = _sb3_kwargs(algo, hp)
    freq = int(eval_freq if eval_freq is not None else hp.get("eval_freq", 10000))
    n_eval = int(eval_scenarios if eval_scenarios is not None else hp.get("eval_scenarios", 2))

    import torch

    torch.set_num_threads(int(threads))
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.monitor import Monitor

    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    out_dir = Path(out) if out is not None else Path("runs") / f"{algo}_{task}_s{seed}_{stamp}"
    out_dir.mkdir(parents=True, exist_ok=True)
    tb = importlib.util.find_spec("tensorboard") is not None

    n_envs = int(hp.get("n_envs", 1))
    if n_envs < 1:
        raise ConfigError(f"n_envs must be >= 1, got {n_envs}")
    if plant is None:
        plant = "analytic" if n_envs > 1 else "mujoco"
    if n_envs > 1 and plant != "analytic":
        raise ConfigError("n_envs > 1 trains on the batched env, which has the analytic plant only")
    episode_s = hp.get("train_episode_s") if n_envs == 1 else None
    pool = _scenario_pool(hp.get("scenario_pool")) if randomise else None
    gate = _gate(hp.get("action_gate"), task)
    if gate is not None and n_envs == 1:
        raise ConfigError("action_gate trains on the batched env (n_envs > 1) only")
    if pool is not None and n_envs == 1:
        raise ConfigError("scenario_pool trains on the batched env (n_envs > 1) only")
    if n_envs > 1:
        env = make_vec_env(
            task, n_envs, randomise=randomise, reward=reward, env_overrides=env_over,
            scenario_pool=None if pool is None else pool[0], gate=gate,
        )
    else:
        env = Monitor(
            make_env(
                task,
                plant,
                randomise=randomise,
                reward=reward,
                env_overrides=env_over,
                episode_s=episode_s,
            )
        )
    norm = _normalize_setting(hp.get("normalize"), n_envs)
    if norm is not None:  # rewards scaled by a running return std (training only)
        from stable_baselines3.common.vec_env import VecNormalize

        env = VecNormalize(env, norm_obs=False, norm_reward=True,
                           gamma=float(sb3_kw.get("gamma", 0.99)))
    cls = _algo_class(algo)
    model = cls(
        hp.get("policy", "MlpPolicy"),
        env,
        policy_kwargs=policy_kw,
        seed=seed,
        device="cpu",
        verbose=0,
        **sb3_kw,
    )
    zero_init_residual(model)
    policy_kw_json = _effective_policy_kwargs(model, policy_kw_json)
    if n_envs > 1:
        env.seed(seed)
        probe = env.reset()
    else:
        probe = np.stack([env.reset(seed=seed + k)[0] for k in range(4)])
    zero_ok = residual_is_zero(model, probe)
    if not zero_ok:
        raise RuntimeError("zero initialisation failed: the deterministic action is not 0")
    model.set_logger(configure(str(out_dir), ["csv"] + (["tensorboard"] if tb else [])))
    interface = agent_env_kwargs(task, **env_over)
    log = {"t0": time.perf_counter()}
    callback = _EvalCallback(
        task, plant, interface, n_eval, freq, log, reward=reward, save_path=out_dir / "model.zip",
        gate=gate,
    )
    wall0 = time.perf_counter()
    model.learn(total_timesteps=n_timesteps, progress_bar=progress, callback=callback)
    wall = time.perf_counter() - wall0
    if not callback.history or callback.history[-1]["timesteps"] != model.num_timesteps:
        callback.evaluate()
    model.save(out_dir / "last_model.zip")
    if callback.best is None or not (out_dir / "model.zip").exists():
        model.save(out_dir / "model.zip")  # no evaluation: the last model
        selected = int(model.num_timesteps)
    else:
        selected = int(callback.best["timesteps"])

    preset = TASK_PRESETS[task]
    obs_shape = list(env.observation_space.shape or ())
    act_shape = list(env.action_space.shape or ())
    git = provenance.git_state(REPO_ROOT)
    cfg = {
        "format": CONFIG_FORMAT,
        "algo": algo.upper(),
        "env_id": preset.env_id,
        "task_preset": task,
        "env_kwargs": interface,
        "train_env_kwargs": {
            "plant": plant,
            **(
                {"scenario_pool": pool[1]}
                if pool is not None
                else {k: list(v) for k, v in TRAIN_RANDOMISATION.items()}
                if randomise
                else {}
            ),
        },
        "train_episode_s": episode_s,
        "n_envs": n_envs,
        "trajectory_sha256": trajectory_hash(),
        "stochastic": False,
        "description": f"{algo.upper()} residual self-motion on {preset.env_id} ({preset.description}), seed {seed}",
        "observation_shape": obs_shape,
        "action_shape": act_shape,
        "policy": hp.get("policy", "MlpPolicy"),
        "policy_kwargs": policy_kw_json,
        "hyperparams": json.loads(json.dumps({k: v for k, v in sb3_kw.items()}, default=list)),
        "reward": reward.to_dict(),
        **({"normalize": norm} if norm is not None else {}),
        **({"action_gate": gate.to_dict()} if gate is not None else {}),
        "seed": int(seed),
        "timesteps": n_timesteps,
        "env_steps": int(model.num_timesteps),
        "inner_steps": int(model.num_timesteps) * int(interface["action_repeat"]),
        "wall_time_s": round(wall, 1),
        "eval_freq": freq,
        "eval_scenarios": n_eval,
        "zero_init_checked": bool(zero_ok),
        "selected_timesteps": selected,
        "selection": "model.zip: the periodic evaluation with the highest mean training-reward "
        "return on the validation scenarios (last_model.zip: the final weights)"
        if n_eval > 0
        else "model.zip: the final weights (no periodic evaluation; = last_model.zip)",
        "git_commit": git["commit"],
        "git_dirty": git["dirty"],
        "versions": _versions(),
        "torch_threads": int(threads),
        "host": {"machine": platform.machine(), "cpus": os.cpu_count()},
        "command": command
        if command is not None
        else provenance.command_line("agents.train", sys.argv[1:]),
        "tensorboard": tb,
    }
    (out_dir / "config.json").write_text(json.dumps(cfg, indent=2) + "\n")
    (out_dir / "evaluations.json").write_text(
        json.dumps(callback.history, indent=1, default=float) + "\n"
    )
    env.close()
    return out_dir


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m agents.train",
        description="Train a residual self-motion agent (SB3) on the puma-gym self-motion env.",
    )
    ap.add_argument("--algo", choices=ALGOS, default="sac")
    ap.add_argument("--task", choices=tuple(TASK_PRESETS), default="redundant")
    ap.add_argument(
        "--timesteps", type=int, default=None, help="env steps (default: the YAML n_timesteps)"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--plant",
        choices=("mujoco", "analytic"),
        default=None,
        help="training plant (default: analytic with the batched env, n_envs > 1; else mujoco)",
    )
    ap.add_argument("--out", type=Path, default=None, metavar="DIR")
    ap.add_argument(
        "--hyperparams", type=Path, default=None, metavar="FILE", help="another YAML file"
    )
    ap.add_argument(
        "--hp", action="append", metavar="KEY=VALUE", help="override a hyperparameter (YAML value)"
    )
    ap.add_argument(
        "--eval-freq", type=int, default=None, metavar="N", help="env steps between evaluations"
    )
    ap.add_argument(
        "--eval-scenarios", type=int, default=None, metavar="N", help="0: no periodic evaluation"
    )
    ap.add_argument(
        "--no-randomise",
        action="store_true",
        help="train on the nominal scenario only (no obstacle/payload randomisation)",
    )
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--no-progress", action="store_true")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    command = provenance.command_line("agents.train", sys.argv[1:] if argv is None else argv)
    try:
        overrides = _parse_overrides(args.hp)
        out = train(
            args.algo,
            args.task,
            args.timesteps,
            args.seed,
            plant=args.plant,
            out=args.out,
            hyperparams=args.hyperparams,
            overrides=overrides,
            progress=not args.no_progress,
            threads=args.threads,
            eval_freq=args.eval_freq,
            eval_scenarios=args.eval_scenarios,
            command=command,
            randomise=not args.no_randomise,
        )
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cfg = json.loads((out / "config.json").read_text())
    print(
        f"saved {out}/model.zip ({(out / 'model.zip').stat().st_size / 1e6:.2f} MB): "
        f"{cfg['env_steps']} env steps, {cfg['wall_time_s']} s; command: {shlex.join(cfg['command'])}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
