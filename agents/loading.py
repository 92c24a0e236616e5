"""Load a residual agent checkpoint without executing pickled code.

A checkpoint is a folder holding ``model.zip`` (a Stable-Baselines3 zip, as ``model.save``
writes it) and ``config.json`` (written by ``agents.train``). Stable-Baselines3's own
``SAC.load`` unpickles (cloudpickle) every entry of the zip's ``data`` file that is not
plain JSON: the policy class, the spaces, the schedules, the replay-buffer class. Unpickling
a file runs whatever code it names, so a model file from elsewhere is a program.

:func:`load_agent` never unpickles:

1. ``config.json`` and the zip's ``data`` member are read as JSON (``json.loads``); the
   serialized (``":serialized:"``) entries of ``data`` are never decoded, only their plain
   fields are read (the spaces' ``_shape`` / ``low`` / ``high``);
2. the policy class comes from a fixed table (:data:`POLICY_CLASSES`: SAC, PPO) by the
   algorithm *name* in ``config.json``; the network is rebuilt from the JSON
   ``policy_kwargs`` (activation functions by name from :data:`ACTIVATIONS`);
3. the weights are read with ``torch.load(..., weights_only=True)`` (tensors only; torch
   refuses any other pickled object) and loaded with ``load_state_dict(strict=True)``.

Checks, each a clear :class:`CheckpointError`: missing files or members, members larger
than :data:`MAX_MEMBER_BYTES`, an unknown algorithm or activation, observation or action
shapes that disagree between ``config.json``, the zip and the weights, and (with
``env=``/``task=``) a checkpoint trained for another observation or action space.

The loaded :class:`ResidualAgent` has the SB3 ``predict`` signature and the attributes the
leaderboard reads (``action_mode``, ``base_controller``, ``avoidance``, ``task``).
See ``agents/README.md`` for the trust model.
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "CheckpointError",
    "ResidualAgent",
    "load_agent",
    "read_config",
    "POLICY_CLASSES",
    "ACTIVATIONS",
    "MAX_MEMBER_BYTES",
    "CONFIG_FORMAT",
]

CONFIG_FORMAT = "puma-gym-agent/1"
MAX_MEMBER_BYTES = 64 * 1024 * 1024
"""Largest uncompressed zip member read (bytes): a guard against zip bombs."""

POLICY_CLASSES: dict[str, tuple[str, str]] = {
    "SAC": ("stable_baselines3.sac.policies", "SACPolicy"),
    "PPO": ("stable_baselines3.common.policies", "ActorCriticPolicy"),
}
"""Algorithm name -> (module, policy class) rebuilt by the safe loader."""

ACTIVATIONS = ("ReLU", "Tanh", "ELU", "LeakyReLU", "GELU", "SiLU")
"""``torch.nn`` activation classes a config may name."""

_POLICY_KWARG_KEYS = {
    "SAC": {
        "net_arch",
        "activation_fn",
        "use_sde",
        "log_std_init",
        "use_expln",
        "clip_mean",
        "n_critics",
        "share_features_extractor",
        "normalize_images",
    },
    "PPO": {
        "net_arch",
        "activation_fn",
        "ortho_init",
        "use_sde",
        "log_std_init",
        "full_std",
        "use_expln",
        "squash_output",
        "share_features_extractor",
        "normalize_images",
    },
}


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded: missing, corrupt, unsafe or incompatible."""


def _resolve_paths(path: str | Path) -> tuple[Path, Path]:
    p = Path(path)
    if p.is_dir():
        model, cfg = p / "model.zip", p / "config.json"
    else:
        model, cfg = p, p.parent / "config.json"
    if not model.is_file():
        raise CheckpointError(f"checkpoint model file {model} not found")
    if not cfg.is_file():
        raise CheckpointError(
            f"checkpoint config {cfg} not found: the safe loader rebuilds the network from "
            "it (agents.train writes it next to model.zip)"
        )
    return model, cfg


def read_config(path: str | Path) -> dict[str, Any]:
    """The ``config.json`` of a checkpoint folder (or of the folder of a ``model.zip``)."""
    _, cfg_path = _resolve_paths(path)
    try:
        cfg = json.loads(cfg_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"checkpoint config {cfg_path} is not valid JSON: {exc}") from None
    if not isinstance(cfg, dict):
        raise CheckpointError(f"checkpoint config {cfg_path} must be a JSON object")
    return cfg


def _read_member(zf: zipfile.ZipFile, name: str, model: Path) -> bytes:
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise CheckpointError(
            f"checkpoint model file {model} has no {name!r} member (not an SB3 model?)"
        ) from None
    if info.file_size > MAX_MEMBER_BYTES:
        raise CheckpointError(
            f"checkpoint model file {model}: member {name!r} is {info.file_size} bytes "
            f"uncompressed, above the {MAX_MEMBER_BYTES} byte limit"
        )
    return zf.read(name)


def _space_fields(data: Mapping[str, Any], key: str, model: Path) -> dict[str, Any]:
    space = data.get(key)
    if not isinstance(space, dict) or "_shape" not in space:
        raise CheckpointError(f"checkpoint model file {model}: no readable {key} in its data")
    raw = space["_shape"]
    try:
        shape = tuple(int(v) for v in (json.loads(raw) if isinstance(raw, str) else raw))
    except (TypeError, ValueError, json.JSONDecodeError):
        shape = tuple(int(v) for v in re.findall(r"-?\d+", str(raw)))
    out: dict[str, Any] = {"shape": shape, "type": str(space.get(":type:", ""))}
    for bound in ("low", "high"):
        text = space.get(bound)
        if isinstance(text, str):
            nums = re.findall(r"-?inf|-?\d+\.?\d*(?:e[-+]?\d+)?", text)
            out[bound] = np.array([float(v) for v in nums]) if nums else None
    return out


def _torch_module(name: str) -> Any:
    import torch.nn as nn

    if name not in ACTIVATIONS:
        raise CheckpointError(
            f"unknown activation_fn {name!r} in checkpoint config; allowed: {ACTIVATIONS}"
        )
    return getattr(nn, name)


def _policy_kwargs(algo: str, raw: Any) -> dict[str, Any]:
    if not isinstance(raw, dict):
        raise CheckpointError("checkpoint config policy_kwargs must be a JSON object")
    unknown = set(raw) - _POLICY_KWARG_KEYS[algo]
    if unknown:
        raise CheckpointError(
            f"checkpoint config policy_kwargs has keys {sorted(unknown)} the safe loader does "
            f"not rebuild for {algo}; allowed: {sorted(_POLICY_KWARG_KEYS[algo])}"
        )
    kw = dict(raw)
    if "activation_fn" in kw:
        kw["activation_fn"] = _torch_module(str(kw["activation_fn"]))
    return kw


@dataclass
class ResidualAgent:
    """A loaded residual self-motion agent: ``predict(obs) -> (action, state)``.

    ``observation_shape`` / ``action_shape`` are the spaces it was trained for; ``predict``
    raises ``ValueError`` for an observation of another shape.
    """

    policy: Any
    algo: str
    config: dict[str, Any]
    observation_shape: tuple[int, ...]
    action_shape: tuple[int, ...]
    path: Path
    action_mode: str = "self_motion"
    base_controller: str = "smc_mdi1"
    avoidance: str = "none"
    task: str | None = None
    env_id: str | None = None
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    stochastic: bool = False

    def reset(self, seed: int | None = None) -> None:
        """Stateless policy: nothing to reset (kept for the leaderboard's policy protocol)."""
        return None

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The policy's normalised action(s) in [-1, 1] (float32) for one observation of
        ``observation_shape`` or a batch (n, *observation_shape) (SB3's predict signature).

        Raises ValueError naming the observation for a wrong shape or a NaN/inf entry (the
        network would turn it into NaN actions or fail inside torch)."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.shape == self.observation_shape
        if not single and obs.shape[1:] != self.observation_shape:
            raise ValueError(
                f"agent {self.path} was trained for observations of shape {self.observation_shape} "
                f"(task {self.task!r}), got shape {obs.shape}"
            )
        if not np.all(np.isfinite(obs)):
            bad = np.argwhere(~np.isfinite(obs)).tolist()
            raise ValueError(
                f"agent {self.path}: observation must be finite, got NaN/inf at indices "
                f"{bad[:10]}{' ...' if len(bad) > 10 else ''}"
            )
        action, _ = self.policy.predict(obs, deterministic=deterministic)
        action = np.asarray(action, dtype=np.float32)
        return action, state

    def check_env(self, env: Any) -> None:
        """Raise :class:`CheckpointError` if ``env``'s spaces are not the training ones."""
        obs_shape = tuple(getattr(env.observation_space, "shape", ()) or ())
        act_shape = tuple(getattr(env.action_space, "shape", ()) or ())
        if obs_shape != self.observation_shape:
            raise CheckpointError(
                f"agent {self.path} was trained for observation shape {self.observation_shape} "
                f"(task {self.task!r}), but this env's observation shape is {obs_shape}"
            )
        if act_shape != self.action_shape:
            raise CheckpointError(
                f"agent {self.path} was trained for action shape {self.action_shape}, but this "
                f"env's action shape is {act_shape}"
            )


def _expected_shapes(
    env: Any = None, task: str | None = None
) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
    if env is not None:
        return (
            tuple(env.observation_space.shape or ()),
            tuple(env.action_space.shape or ()),
        )
    if task is not None:
        from puma_gym.envs.puma560_avoid import ObservationLayout
        from puma_gym.robot.kinematics import task_dim

        return (ObservationLayout(task_dim(task)).size,), (6,)
    return None


def load_agent(path: str | Path, *, env: Any = None, task: str | None = None) -> ResidualAgent:
    """Load the checkpoint at ``path`` (a folder, or its ``model.zip``) without unpickling.

    ``env`` (a gymnasium env) or ``task`` (a ``kinematics.TASKS`` name): the observation and
    action spaces the agent will be used on; a checkpoint trained for other spaces raises
    :class:`CheckpointError` naming both.
    """
    model_path, _ = _resolve_paths(path)
    cfg = read_config(path)
    algo = str(cfg.get("algo", "")).upper()
    if algo not in POLICY_CLASSES:
        raise CheckpointError(
            f"checkpoint {model_path}: algo {cfg.get('algo')!r} is not one the safe loader "
            f"rebuilds ({sorted(POLICY_CLASSES)})"
        )
    try:
        zf = zipfile.ZipFile(model_path)
    except (zipfile.BadZipFile, OSError) as exc:
        raise CheckpointError(
            f"checkpoint model file {model_path} is not a zip file: {exc}"
        ) from None
    with zf:
        try:
            data = json.loads(_read_member(zf, "data", model_path))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CheckpointError(
                f"checkpoint model file {model_path}: data is not JSON: {exc}"
            ) from None
        weights_bytes = _read_member(zf, "policy.pth", model_path)
    if not isinstance(data, dict):
        raise CheckpointError(f"checkpoint model file {model_path}: data is not a JSON object")
    obs_f = _space_fields(data, "observation_space", model_path)
    act_f = _space_fields(data, "action_space", model_path)
    obs_shape, act_shape = obs_f["shape"], act_f["shape"]
    for key, zshape in (("observation_shape", obs_shape), ("action_shape", act_shape)):
        if key in cfg and tuple(cfg[key]) != zshape:
            raise CheckpointError(
                f"checkpoint {model_path}: config.json {key} {tuple(cfg[key])} disagrees with "
                f"the model's {zshape}"
            )
    if "Box" not in obs_f["type"] or "Box" not in act_f["type"] or len(act_shape) != 1:
        raise CheckpointError(
            f"checkpoint {model_path}: expected Box observation and 1-D Box action spaces, got "
            f"{obs_f['type']} {obs_shape} and {act_f['type']} {act_shape}"
        )
    low, high = act_f.get("low"), act_f.get("high")
    if low is None or high is None or low.shape != act_shape or high.shape != act_shape:
        raise CheckpointError(f"checkpoint {model_path}: unreadable action-space bounds")
    if env is not None or task is not None:
        expected = _expected_shapes(env, task)
        assert expected is not None
        if obs_shape != expected[0]:
            where = "this env" if env is not None else f"task {task!r}"
            raise CheckpointError(
                f"checkpoint {model_path} was trained for observation shape {obs_shape} (task "
                f"{(cfg.get('env_kwargs') or {}).get('task')!r}), but {where} has observation "
                f"shape {expected[0]}"
            )
        if act_shape != expected[1]:
            raise CheckpointError(
                f"checkpoint {model_path} was trained for action shape {act_shape}, but the env's "
                f"action shape is {expected[1]}"
            )

    import importlib

    import torch
    from gymnasium import spaces

    try:
        state = torch.load(io.BytesIO(weights_bytes), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure: refuse the file
        raise CheckpointError(
            f"checkpoint {model_path}: policy.pth is not a plain tensor state dict ({exc})"
        ) from None
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {model_path}: policy.pth is not a state dict")
    module_name, cls_name = POLICY_CLASSES[algo]
    policy_cls = getattr(importlib.import_module(module_name), cls_name)
    obs_space = spaces.Box(-np.inf, np.inf, shape=obs_shape, dtype=np.float64)
    act_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
    kwargs = _policy_kwargs(algo, cfg.get("policy_kwargs") or {})
    if "use_sde" not in kwargs and isinstance(data.get("use_sde"), bool):
        # on-policy algorithms (PPO) pass use_sde to the policy outside policy_kwargs; the
        # zip's data holds it as a plain JSON field (gSDE changes the log_std parameter's shape)
        kwargs["use_sde"] = data["use_sde"]
    try:
        policy = policy_cls(obs_space, act_space, lambda _: 0.0, **kwargs)
        policy.load_state_dict(state, strict=True)
    except (RuntimeError, TypeError, ValueError) as exc:
        raise CheckpointError(
            f"checkpoint {model_path}: the weights do not fit the network of config.json "
            f"(policy_kwargs {cfg.get('policy_kwargs')}): {exc}"
        ) from None
    policy.set_training_mode(False)
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    return ResidualAgent(
        policy=policy,
        algo=algo,
        config=cfg,
        observation_shape=obs_shape,
        action_shape=act_shape,
        path=model_path,
        action_mode=str(env_kwargs.get("action_mode", "self_motion")),
        base_controller=str(env_kwargs.get("base_controller", "smc_mdi1")),
        avoidance=str(env_kwargs.get("avoidance", "none")),
        task=env_kwargs.get("task"),
        env_id=cfg.get("env_id"),
        env_kwargs=env_kwargs,
        stochastic=bool(cfg.get("stochastic", False)),
    )
