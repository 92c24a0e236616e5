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
import math
import os
import re
import zipfile
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from puma_gym.userfiles import open_user_zip, parse_json, read_user_json, read_zip_member

__all__ = [
    "CheckpointError",
    "ResidualAgent",
    "load_agent",
    "read_config",
    "check_config",
    "read_model_data",
    "space_shape",
    "policy_parameter_count",
    "config_env_keys",
    "POLICY_CLASSES",
    "ACTIVATIONS",
    "MAX_MEMBER_BYTES",
    "MAX_DATA_BYTES",
    "MAX_CONFIG_BYTES",
    "MAX_MODEL_BYTES",
    "MAX_POLICY_PARAMETERS",
    "MAX_SPACE_ELEMENTS",
    "CONFIG_FORMAT",
]

CONFIG_FORMAT = "puma-gym-agent/1"
MAX_MEMBER_BYTES = 64 * 1024 * 1024
"""Largest uncompressed ``policy.pth`` (bytes), and largest sum of its records: a guard
against zip bombs (:data:`MAX_POLICY_PARAMETERS` float32 weights take 40 MB)."""
MAX_DATA_BYTES = 4 * 1024 * 1024
"""Largest uncompressed ``data`` member (bytes; the shipped models' take 30-40 KB)."""
MAX_CONFIG_BYTES = 1024 * 1024
"""Largest ``config.json`` (bytes; ``agents.train`` writes under 3 KB)."""
MAX_MODEL_BYTES = 256 * 1024 * 1024
"""Largest ``model.zip`` on disk (bytes): the weights plus the optimizers' state."""
MAX_POLICY_PARAMETERS = 10_000_000
"""Most parameters a config's ``policy_kwargs.net_arch`` may ask for (actor, critics and
target critics together, :func:`policy_parameter_count`), checked before the network is
built: ``[40000, 40000]`` would allocate 1.6e9 floats (6 GB). The shipped [128, 128]
networks have 0.1 M."""
MAX_SPACE_ELEMENTS = 65536
"""Most entries of an observation or action space read from a model (the env's have 30
or 36, and 6); a space is at most 4-D and 1-D for actions."""
_MAX_LAYERS = 32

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
_BOOL_KWARGS = (
    "use_sde",
    "use_expln",
    "ortho_init",
    "full_std",
    "squash_output",
    "share_features_extractor",
    "normalize_images",
)
_NUMBER_KWARGS = {"log_std_init": (-20.0, 20.0), "clip_mean": (0.0, 1e6)}
_MAX_CRITICS = 10

_CONFIG_STR_FIELDS = ("algo", "env_id", "base_controller", "avoidance", "action_mode", "task")
_ENV_STR_KWARGS = (
    "plant",
    "task",
    "action_mode",
    "base_controller",
    "avoidance",
    "reference_mode",
    "self_motion_hold",
    "trajectory",
)
_NOT_FROM_CONFIG = ("render_mode", "width", "height", "render_quality", "render_every")
"""Env parameters a checkpoint's config may not set (nothing it is evaluated in renders)."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded: missing, corrupt, unsafe or incompatible."""


Error = Callable[[str], Exception]


def _resolve_paths(path: str | Path) -> tuple[Path, Path, Path | None]:
    """(model.zip, config.json, the folder model.zip must lie in or None): a folder holds
    both (neither may point outside it); a model file named directly may lie anywhere,
    its config.json must lie in its folder."""
    p = Path(path)
    if os.path.isdir(p):
        return p / "model.zip", p / "config.json", p
    return p, p.parent / "config.json", None


def config_env_keys() -> tuple[str, ...]:
    """The ``env_kwargs`` keys a checkpoint config may set: the env's keywords (the fields of
    :class:`~puma_gym.envs.config.EnvConfig`) but the rendering ones."""
    import dataclasses

    from puma_gym.envs.config import EnvConfig

    return tuple(
        f.name
        for f in dataclasses.fields(EnvConfig)
        if f.init and f.name not in _NOT_FROM_CONFIG
    )


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_shape_list(value: Any, name: str, source: str, error: Error) -> tuple[int, ...]:
    if not isinstance(value, list | tuple) or not value or len(value) > 4:
        raise error(
            f"{source}: {name} must be a list of 1 to 4 positive integers, got {value!r:.80}"
        )
    if not all(_is_int(v) and 1 <= v <= MAX_SPACE_ELEMENTS for v in value):
        raise error(
            f"{source}: {name} must be a list of positive integers of at most "
            f"{MAX_SPACE_ELEMENTS}, got {value!r:.80}"
        )
    shape = tuple(int(v) for v in value)
    if math.prod(shape) > MAX_SPACE_ELEMENTS:
        raise error(
            f"{source}: {name} {shape} has {math.prod(shape)} entries, above the limit of "
            f"{MAX_SPACE_ELEMENTS}"
        )
    return shape


def _check_net_arch(value: Any, algo: str | None, source: str, error: Error) -> None:
    allowed = "a list of layer widths or an object {'pi': [...], 'qf'/'vf': [...]}"

    def widths(v: Any, where: str) -> None:
        if not isinstance(v, list) or len(v) > _MAX_LAYERS:
            raise error(
                f"{source}: {where} must be a list of at most {_MAX_LAYERS} layer widths "
                f"(positive integers), got {v!r:.80}"
            )
        if not all(_is_int(w) and w >= 1 for w in v):
            raise error(f"{source}: {where} must hold positive integers, got {v!r:.80}")

    if isinstance(value, dict):
        keys = {"SAC": {"pi", "qf"}, "PPO": {"pi", "vf"}}.get(algo or "", {"pi", "qf", "vf"})
        unknown = set(value) - keys
        if unknown or not value:
            raise error(
                f"{source}: policy_kwargs.net_arch must be {allowed}; got keys "
                f"{sorted(value)} (allowed: {sorted(keys)})"
            )
        for k, v in value.items():
            widths(v, f"policy_kwargs.net_arch.{k}")
    else:
        widths(value, "policy_kwargs.net_arch")


def _check_policy_kwargs(raw: Any, algo: str | None, source: str, error: Error) -> None:
    if not isinstance(raw, dict):
        raise error(f"{source}: policy_kwargs must be a JSON object, got {raw!r:.80}")
    if algo in _POLICY_KWARG_KEYS:
        unknown = set(raw) - _POLICY_KWARG_KEYS[algo]
        if unknown:
            raise error(
                f"{source}: policy_kwargs has keys {sorted(unknown)} the safe loader does "
                f"not rebuild for {algo}; allowed: {sorted(_POLICY_KWARG_KEYS[algo])}"
            )
    if "net_arch" in raw:
        _check_net_arch(raw["net_arch"], algo, source, error)
    if "activation_fn" in raw and raw["activation_fn"] not in ACTIVATIONS:
        raise error(
            f"{source}: unknown activation_fn {raw['activation_fn']!r:.80} in "
            f"policy_kwargs; allowed: {ACTIVATIONS}"
        )
    for key in _BOOL_KWARGS:
        if key in raw and not isinstance(raw[key], bool):
            raise error(
                f"{source}: policy_kwargs.{key} must be a JSON boolean (true or false), got "
                f"{raw[key]!r:.80}"
            )
    for key, (lo, hi) in _NUMBER_KWARGS.items():
        v = raw.get(key)
        if key in raw and not (
            isinstance(v, int | float) and not isinstance(v, bool) and lo <= v <= hi
        ):
            raise error(
                f"{source}: policy_kwargs.{key} must be a number in [{lo}, {hi}], got {v!r:.80}"
            )
    if "n_critics" in raw and not (
        _is_int(raw["n_critics"]) and 1 <= raw["n_critics"] <= _MAX_CRITICS
    ):
        raise error(
            f"{source}: policy_kwargs.n_critics must be an integer in [1, {_MAX_CRITICS}], got "
            f"{raw['n_critics']!r:.80}"
        )


def check_config(cfg: Any, source: str, error: Error = CheckpointError) -> dict[str, Any]:
    """Check a checkpoint config (the JSON object of ``config.json``) against the allow-
    lists and bounds, before anything it names is imported or allocated; returns it.

    ``env_id`` one of ``puma_gym.ENV_IDS`` (never a ``module:Name`` for ``gym.make`` to
    import); ``env_kwargs`` an object with keys from :func:`config_env_keys`;
    ``policy_kwargs`` with the keys the safe loader rebuilds, ``net_arch`` a list of at
    most 32 positive widths (its parameter count is bounded by :func:`load_agent` once the
    spaces are known); ``stochastic`` a JSON boolean; ``observation_shape`` /
    ``action_shape`` lists of positive integers (at most :data:`MAX_SPACE_ELEMENTS`
    entries). ``source`` names the file in messages; raises ``error``.
    """
    if not isinstance(cfg, dict):
        raise error(f"{source} must be a JSON object, got {type(cfg).__name__}")
    for key in _CONFIG_STR_FIELDS:
        if cfg.get(key) is not None and not isinstance(cfg[key], str):
            raise error(f"{source}: {key} must be a string, got {cfg[key]!r:.80}")
    env_id = cfg.get("env_id")
    if env_id is not None:
        import puma_gym

        if env_id not in puma_gym.ENV_IDS:
            raise error(
                f"{source}: env_id {env_id!r:.80} is not a puma-gym environment; allowed: "
                f"{list(puma_gym.ENV_IDS)}"
            )
    env_kwargs = cfg.get("env_kwargs")
    if env_kwargs is not None:
        if not isinstance(env_kwargs, dict):
            raise error(
                f"{source}: env_kwargs must be a JSON object of env keyword arguments, got "
                f"{env_kwargs!r:.80}"
            )
        allowed = config_env_keys()
        unknown = sorted(k for k in env_kwargs if k not in allowed)
        if unknown:
            raise error(
                f"{source}: env_kwargs has unknown keys {unknown}; allowed: {list(allowed)}"
            )
        for key in _ENV_STR_KWARGS:
            if env_kwargs.get(key) is not None and not isinstance(env_kwargs[key], str):
                raise error(
                    f"{source}: env_kwargs.{key} must be a string, got {env_kwargs[key]!r:.80}"
                )
    if "stochastic" in cfg and not isinstance(cfg["stochastic"], bool):
        raise error(
            f"{source}: stochastic must be a JSON boolean (true or false), got "
            f"{cfg['stochastic']!r:.80}"
        )
    for key in ("observation_shape", "action_shape"):
        if cfg.get(key) is not None:
            _check_shape_list(cfg[key], key, source, error)
    if cfg.get("policy_kwargs") is not None:
        algo = str(cfg.get("algo") or "").upper() or None
        _check_policy_kwargs(cfg["policy_kwargs"], algo, source, error)
    if cfg.get("action_gate") is not None:
        _config_gate(cfg, source, error)
    return cfg


def _config_gate(cfg: Mapping[str, Any], source: str, error: Error = CheckpointError) -> Any:
    """The checkpoint's ``action_gate`` as a gate (:func:`agents.gate.gate_from_dict`: a
    ProximityGate, or the ForesightGate of ``kind: foresight``; its ``task`` must be the
    interface's), or None; raises ``error`` naming the field."""
    raw = cfg.get("action_gate")
    if raw is None:
        return None
    from agents.gate import ForesightGate, gate_from_dict

    try:
        gate = gate_from_dict(raw)
    except (TypeError, ValueError) as exc:
        raise error(f"{source}: action_gate: {exc}") from None
    task = (cfg.get("env_kwargs") or {}).get("task")
    if task is not None and gate.task != task:
        raise error(f"{source}: action_gate task {gate.task!r} is not env_kwargs.task {task!r}")
    if isinstance(gate, ForesightGate):  # the foresight gate's wrist geometry is the env's
        from puma_gym.robot.params import DEFAULT_TOOL_LENGTH

        l6 = (cfg.get("env_kwargs") or {}).get("tool_length", DEFAULT_TOOL_LENGTH)
        if gate.tool_length != l6:
            raise error(f"{source}: action_gate tool_length {gate.tool_length!r} is not the "
                        f"interface's tool_length {l6!r} m")
    scale = (cfg.get("env_kwargs") or {}).get("self_motion_scale")
    if isinstance(gate, ForesightGate) and gate.prior_gain and scale is not None and gate.self_motion_scale != scale:
        raise error(f"{source}: action_gate self_motion_scale {gate.self_motion_scale!r} is not "
                    f"env_kwargs.self_motion_scale {scale!r} (the prior's action units)")
    return gate


def read_config(path: str | Path) -> dict[str, Any]:
    """The ``config.json`` of a checkpoint folder (or of the folder of a ``model.zip``):
    a regular file inside that folder of at most :data:`MAX_CONFIG_BYTES` bytes, UTF-8
    JSON, checked by :func:`check_config`."""
    _, cfg_path, _ = _resolve_paths(path)
    if not os.path.lexists(cfg_path):
        raise CheckpointError(
            f"checkpoint config {cfg_path} not found: the safe loader rebuilds the network from "
            "it (agents.train writes it next to model.zip)"
        )
    cfg = read_user_json(
        cfg_path,
        what="checkpoint config",
        max_bytes=MAX_CONFIG_BYTES,
        within=cfg_path.parent,
        error=CheckpointError,
    )
    return check_config(cfg, f"checkpoint config {cfg_path}")


def read_model_data(
    model: str | Path, *, within: str | Path | None = None, error: Error = CheckpointError
) -> dict[str, Any]:
    """The plain-JSON ``data`` member of the SB3 zip ``model`` (never unpickled): the
    archive at most :data:`MAX_MODEL_BYTES`, the member at most :data:`MAX_DATA_BYTES`
    inflated (streamed, refused past the cap), JSON nested at most 64 deep."""
    what = "checkpoint model file"
    with open_user_zip(
        model, what=what, max_bytes=MAX_MODEL_BYTES, within=within, error=error
    ) as zf:
        raw = read_zip_member(
            zf, "data", what=what, source=str(model), max_bytes=MAX_DATA_BYTES, error=error
        )
    data = parse_json(raw, what=what, source=f"{model} (member 'data')", error=error)
    if not isinstance(data, dict):
        raise error(f"{what} {model}: data is not a JSON object")
    return data


_SHAPE_TEXT = re.compile(r"^\s*[\[(]\s*(\d+(?:\s*,\s*\d+)*)?\s*,?\s*[\])]\s*$")


def space_shape(
    data: Mapping[str, Any], key: str, source: str, error: Error = CheckpointError
) -> tuple[int, ...]:
    """The ``_shape`` of the space ``key`` in a model's ``data``: a JSON list of positive
    integers or its text (``"[30]"``, ``"(30,)"``), at most 4-D and
    :data:`MAX_SPACE_ELEMENTS` entries; ``error`` naming ``source`` otherwise."""
    space = data.get(key)
    if not isinstance(space, dict) or "_shape" not in space:
        raise error(f"{source}: no readable {key} in its data")
    raw = space["_shape"]
    if isinstance(raw, str):
        m = _SHAPE_TEXT.match(raw) if len(raw) < 200 else None
        if m is None or m.group(1) is None:
            raise error(
                f"{source}: {key}._shape must be a list of positive integers such as [30], "
                f"got {raw!r:.80}"
            )
        raw = [int(v) for v in m.group(1).split(",")]
    return _check_shape_list(raw, f"{key}._shape", source, error)


def _space_fields(data: Mapping[str, Any], key: str, model: Path) -> dict[str, Any]:
    source = f"checkpoint model file {model}"
    shape = space_shape(data, key, source)
    space = data[key]
    out: dict[str, Any] = {"shape": shape, "type": str(space.get(":type:", ""))}
    n = math.prod(shape)
    for bound in ("low", "high"):
        text = space.get(bound)
        if isinstance(text, str):
            nums = re.findall(r"-?inf|-?\d+\.?\d*(?:e[-+]?\d+)?", text)
            if len(nums) > n:  # each number of a bound is one entry of the space
                raise CheckpointError(
                    f"{source}: {key}.{bound} has {len(nums)} numbers for the shape {shape}"
                )
            out[bound] = np.array([float(v) for v in nums]) if nums else None
    return out


def _mlp_parameters(n_in: int, hidden: list[int], n_out: int | None) -> tuple[int, int]:
    """(weights + biases of the MLP n_in -> hidden -> n_out, width of its last layer)."""
    total, prev = 0, n_in
    for h in hidden:
        total += (prev + 1) * h
        prev = h
    if n_out is not None:
        total += (prev + 1) * n_out
    return total, prev


def policy_parameter_count(
    algo: str, policy_kwargs: Mapping[str, Any], n_obs: int, n_act: int
) -> int:
    """The parameters (weights + biases) of the SB3 policy ``policy_kwargs`` describes for
    ``n_obs`` flat observations and ``n_act`` actions, counted without building it: SAC's
    actor (mean and log-std heads) plus ``n_critics`` Q-networks and their targets; PPO's
    policy and value networks and heads (gSDE's log-std matrix counted as full width).
    Exact for the default heads (a test compares it with the built network)."""
    arch = policy_kwargs.get("net_arch")
    if algo == "SAC":
        pi = qf = list(arch) if isinstance(arch, list) else [256, 256]
        if isinstance(arch, dict):
            pi, qf = list(arch.get("pi", [])), list(arch.get("qf", []))
        latent, last = _mlp_parameters(n_obs, pi, None)
        actor = latent + 2 * (last + 1) * n_act
        critic, _ = _mlp_parameters(n_obs + n_act, qf, 1)
        n_critics = int(policy_kwargs.get("n_critics", 2))
        return actor + 2 * n_critics * critic
    pi = vf = list(arch) if isinstance(arch, list) else [64, 64]
    if isinstance(arch, dict):
        pi, vf = list(arch.get("pi", [])), list(arch.get("vf", []))
    p_lat, p_last = _mlp_parameters(n_obs, pi, None)
    v_lat, v_last = _mlp_parameters(n_obs, vf, None)
    log_std = p_last * n_act if policy_kwargs.get("use_sde") else n_act
    return p_lat + v_lat + (p_last + 1) * n_act + (v_last + 1) + log_std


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


def _check_weights_archive(weights: bytes, model: Path) -> None:
    """``policy.pth`` must be torch's zip format with records of at most
    :data:`MAX_MEMBER_BYTES` in all: torch inflates each record to the size its directory
    declares, so a compressed record could otherwise be a zip bomb inside the zip. (The
    legacy non-zip format declares storage sizes in its pickle; it is refused.)"""
    label = f"checkpoint {model}: policy.pth is not a plain tensor state dict"
    try:
        with zipfile.ZipFile(io.BytesIO(weights)) as inner:
            infos = inner.infolist()
    except MemoryError:  # pragma: no cover
        raise
    except Exception as exc:  # noqa: BLE001 - anything but a readable zip: refuse
        raise CheckpointError(
            f"{label} in torch's zip format (torch.save's default since 1.6): "
            f"{type(exc).__name__}: {exc}"
        ) from None
    total = sum(i.file_size for i in infos)
    if len(infos) > 4096 or total > MAX_MEMBER_BYTES:
        raise CheckpointError(
            f"{label} of bounded size: it declares {len(infos)} records of {total} bytes "
            f"in all, above the {MAX_MEMBER_BYTES} byte limit"
        )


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
    gate: Any = None
    """An :class:`agents.gate.ProximityGate` or :class:`agents.gate.ForesightGate`
    (config.json ``action_gate``) the network's action is multiplied by, or None."""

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
        if self.gate is not None:
            from agents.gate import gate_action

            return gate_action(self.gate, obs, action), state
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
    env: Any = None, task: str | None = None, moving: bool = False
) -> tuple[tuple[int, ...], tuple[int, ...]] | None:
    """(observation, action) shapes of ``env``, or of ``task``'s layout (``moving``: with
    the obstacle velocity block, an agent whose interface has ``moving_obstacle=True``)."""
    if env is not None:
        return (
            tuple(env.observation_space.shape or ()),
            tuple(env.action_space.shape or ()),
        )
    if task is not None:
        from puma_gym.envs.puma560_avoid import ObservationLayout
        from puma_gym.robot.kinematics import task_dim

        return (ObservationLayout(task_dim(task), moving).size,), (6,)
    return None


def _check_trajectory_file(cfg: Mapping[str, Any], model_path: Path) -> None:
    """A trajectory file the config names (``env_kwargs.trajectory``) is read now, bounded
    (``puma_gym.task.trajectory.load_trajectory``): a bad one is refused before torch is
    imported instead of when the env is made."""
    traj = (cfg.get("env_kwargs") or {}).get("trajectory")
    if traj is None:
        return
    from puma_gym.task.trajectory import load_trajectory

    try:
        load_trajectory(traj)
    except ValueError as exc:
        raise CheckpointError(
            f"checkpoint {model_path}: config.json env_kwargs.trajectory cannot be used: {exc}"
        ) from None


def load_agent(
    path: str | Path,
    *,
    env: Any = None,
    task: str | None = None,
    config: Mapping[str, Any] | None = None,
) -> ResidualAgent:
    """Load the checkpoint at ``path`` (a folder, or its ``model.zip``) without unpickling.

    ``env`` (a gymnasium env) or ``task`` (a ``kinematics.TASKS`` name): the observation and
    action spaces the agent will be used on; a checkpoint trained for other spaces raises
    :class:`CheckpointError` naming both. ``config``: the config to use instead of the
    ``config.json`` beside the model (checked the same way; the leaderboard passes one
    made from a plain ``model.save`` zip's metadata).

    Every file is read by ``puma_gym.userfiles`` (regular files, size-capped before they
    are read, members inflated as a stream up to their cap), and everything the config
    asks for is checked (:func:`check_config`, and the network's parameter count against
    :data:`MAX_POLICY_PARAMETERS`) before torch or the policy class is imported.
    """
    model_path, _, folder = _resolve_paths(path)
    what = "checkpoint model file"
    if not os.path.lexists(model_path):
        raise CheckpointError(f"{what} {model_path} not found")
    if config is None:
        cfg = read_config(path)
    else:
        cfg = check_config(dict(config), f"checkpoint config for {model_path}")
    algo = str(cfg.get("algo", "")).upper()
    if algo not in POLICY_CLASSES:
        raise CheckpointError(
            f"checkpoint {model_path}: algo {cfg.get('algo')!r} is not one the safe loader "
            f"rebuilds ({sorted(POLICY_CLASSES)})"
        )
    _check_trajectory_file(cfg, model_path)
    with open_user_zip(
        model_path, what=what, max_bytes=MAX_MODEL_BYTES, within=folder, error=CheckpointError
    ) as zf:
        data_bytes = read_zip_member(
            zf,
            "data",
            what=what,
            source=str(model_path),
            max_bytes=MAX_DATA_BYTES,
            error=CheckpointError,
        )
        data = parse_json(
            data_bytes,
            what=what,
            source=f"{model_path}: data",
            error=lambda m: CheckpointError(m.replace("not valid JSON", "not JSON")),
        )
        del data_bytes
        weights_bytes = read_zip_member(
            zf,
            "policy.pth",
            what=what,
            source=str(model_path),
            max_bytes=MAX_MEMBER_BYTES,
            error=CheckpointError,
        )
    if not isinstance(data, dict):
        raise CheckpointError(f"checkpoint model file {model_path}: data is not a JSON object")
    obs_f = _space_fields(data, "observation_space", model_path)
    act_f = _space_fields(data, "action_space", model_path)
    obs_shape, act_shape = obs_f["shape"], act_f["shape"]
    for key, zshape in (("observation_shape", obs_shape), ("action_shape", act_shape)):
        if cfg.get(key) is not None and tuple(cfg[key]) != zshape:
            raise CheckpointError(
                f"checkpoint {model_path}: config.json {key} {tuple(cfg[key])} disagrees with "
                f"the model's {zshape}"
            )
    if "Box" not in obs_f["type"] or "Box" not in act_f["type"] or len(act_shape) != 1:
        raise CheckpointError(
            f"checkpoint {model_path}: expected Box observation and 1-D Box action spaces, got "
            f"{obs_f['type']!r:.60} {obs_shape} and {act_f['type']!r:.60} {act_shape}"
        )
    low, high = act_f.get("low"), act_f.get("high")
    if low is None or high is None or low.shape != act_shape or high.shape != act_shape:
        raise CheckpointError(f"checkpoint {model_path}: unreadable action-space bounds")
    if env is not None or task is not None:
        moving = (cfg.get("env_kwargs") or {}).get("moving_obstacle") is True
        expected = _expected_shapes(env, task, moving)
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
    raw_kwargs = cfg.get("policy_kwargs") or {}
    n_params = policy_parameter_count(algo, raw_kwargs, math.prod(obs_shape), act_shape[0])
    if n_params > MAX_POLICY_PARAMETERS:
        raise CheckpointError(
            f"checkpoint {model_path}: config.json policy_kwargs {raw_kwargs!r:.120} ask for a network "
            f"of {n_params:.3g} parameters for observation shape {obs_shape}, above the limit "
            f"of {MAX_POLICY_PARAMETERS:.3g} (MAX_POLICY_PARAMETERS); it is not built"
        )
    _check_weights_archive(weights_bytes, model_path)

    import importlib

    import torch
    from gymnasium import spaces

    try:
        state = torch.load(io.BytesIO(weights_bytes), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure: refuse the file
        raise CheckpointError(
            f"checkpoint {model_path}: policy.pth is not a plain tensor state dict ({exc})"
        ) from None
    del weights_bytes
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {model_path}: policy.pth is not a state dict")
    module_name, cls_name = POLICY_CLASSES[algo]
    policy_cls = getattr(importlib.import_module(module_name), cls_name)
    obs_space = spaces.Box(-np.inf, np.inf, shape=obs_shape, dtype=np.float64)
    act_space = spaces.Box(low.astype(np.float32), high.astype(np.float32), dtype=np.float32)
    kwargs = _policy_kwargs(algo, raw_kwargs)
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
        gate=_config_gate(cfg, f"checkpoint config for {model_path}"),
    )
