"""The agent registry: every agent the leaderboard can evaluate, by name.

Built-in agents
---------------
* ``<controller>/<avoidance>`` (``kind="baseline"``): the 7 thesis controllers x the 4
  avoidance settings, torque mode (``computed_torque/none``, ..., ``casif2/repulsive_velocity``).
* ``trivial/zero_self_motion``: the self-motion env with a zero action on
  :data:`BEST_BASE_CONTROLLER` (no avoidance): what a residual agent must beat.
* ``trivial/random_self_motion``: uniform random self-motion actions in [-1, 1] (stochastic).
* ``reference/zero_self_motion``, ``reference/random_self_motion``,
  ``reference/repulsive_velocity_self_motion``: the references of the learned residual
  agents, in their env (``Puma560AvoidRedundant-v0``, position task) with their interface
  kwargs (:func:`self_motion_interface`): the zero and the random self-motion action on
  :data:`BEST_BASE_CONTROLLER`, and the thesis's repulsive-velocity avoidance in the base
  controller's null space with a zero learned action (what a learned self-motion must beat
  to be worth learning).
* ``reference/planned_self_motion`` (``kind="object"``, :class:`PlannedSelfMotionReference`):
  the headroom an agent could reach. On a blocking scenario with a stored proof
  (``leaderboard/planned/planned_self_motion.json``) it replays the planner's self-motion
  (:class:`leaderboard.planned.PlannedSelfMotionPolicy`); on every other scenario it sends
  the zero self-motion action, i.e. it is the base controller there (decided: the planner
  only proves the blocking tier; elsewhere the base controller needs no avoidance, and a
  reference ranked on fewer scenarios would not be comparable). Env: the planner's own,
  ``Puma560AvoidRedundant-v0`` with its registered defaults (zero-order hold, as the proofs
  were verified), position task.
* ``learned/<folder>`` (``kind="sb3"``): every shipped checkpoint
  ``agents/checkpoints/<folder>/`` with ``model.zip`` and ``config.json``. The model is
  loaded only when the agent is validated or evaluated.

``config.json`` of a checkpoint (as ``agents.train`` writes it; ``algo`` and
``policy_kwargs`` are what the safe loader rebuilds the network from)::

    {"algo": "SAC", "env_id": "Puma560AvoidSelfMotion-v0",
     "policy_kwargs": {"net_arch": [128, 128]},
     "env_kwargs": {"base_controller": "smc_mdi1", "avoidance": "none", "task": "thesis", ...},
     "stochastic": false, "description": "..."}

Model files are loaded with ``agents.loading.load_agent`` only: it never unpickles (SB3's
``cls.load`` would run any code pickled in the zip), so ``--agent x.zip`` cannot run code
from ``x.zip``.

A user's own agent on the command line (``--agent``): a path to an SB3 ``.zip`` (with a
``config.json`` beside it, same format; without one, the algorithm and plain-JSON
``policy_kwargs`` are read from the zip's metadata and the env must be named with
``--agent-env ID``, the ``agent_env`` argument of :func:`resolve_agents`: nothing is guessed
from the observation size, which the torque and the self-motion envs share), or
``module:attribute`` naming a policy object
(or a zero-argument factory of one) with ``predict(obs) -> (action, state)`` and an
``action_mode`` attribute (``"torque"`` or ``"self_motion"``); optional attributes
``base_controller``, ``avoidance``, ``task``, ``stochastic``.

New built-in agents are added with :func:`register_agent`.
"""

from __future__ import annotations

import difflib
import fnmatch
import importlib
import json
import os
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from leaderboard.cells import AVOIDANCE_METHODS, CONTROLLERS, TASKS, AgentSpec
from leaderboard.planner import PLAN_INTERFACE

__all__ = [
    "BEST_BASE_CONTROLLER",
    "CHECKPOINT_DIR",
    "AgentError",
    "register_agent",
    "builtin_agents",
    "all_agents",
    "resolve_agents",
    "validate_agent",
    "load_policy",
    "ZeroSelfMotionPolicy",
    "RandomSelfMotionPolicy",
    "PlannedSelfMotionReference",
    "PLANNED_REFERENCE",
    "expected_observation_size",
    "check_env_id",
    "env_interface",
    "SELF_MOTION_INTERFACE",
    "self_motion_interface",
    "self_motion_references",
]

BEST_BASE_CONTROLLER = "smc_mdi1"
"""Base controller of the trivial references: inverse-model sliding mode (the thesis finds
the inverse-model laws track best; the adaptive variant improves only slightly) and the
self-motion env's default ``base_controller``, so it is the base the residual agents use."""

CHECKPOINT_DIR = Path(__file__).resolve().parent.parent / "agents" / "checkpoints"
"""Where shipped learned agents live: one folder per agent with model.zip and config.json."""

SELF_MOTION_ENV_ID = "Puma560AvoidSelfMotion-v0"
REDUNDANT_ENV_ID = "Puma560AvoidRedundant-v0"

SELF_MOTION_INTERFACE: dict[str, Any] = {
    "reference_mode": "clik",
    "self_motion_scale": 0.5,
    "self_motion_hold": "first_order",
    "action_repeat": 40,
}
"""Interface kwargs of the residual agents (``agents.residual.AGENT_ENV_DEFAULTS`` updated
with the ``env_kwargs`` of ``agents/hyperparams/sac.yml``, preset ``redundant``; a test
keeps the two equal): the references use them when no checkpoint is shipped."""


UNKNOWN_ENV = ""
"""``AgentSpec.env_id`` of a model file whose env is not known (no ``env_id`` in a
``config.json`` and no ``--agent-env``): :func:`validate_agent` refuses it."""


class AgentError(ValueError):
    """An agent that cannot be evaluated: unknown name, missing/corrupt/incompatible model."""


def check_env_id(env_id: str, what: str = "--agent-env") -> str:
    """``env_id`` if it is one of ``puma_gym.ENV_IDS``, else :class:`AgentError` naming
    ``what``, the allowed ids and the closest ones."""
    import puma_gym

    if env_id in puma_gym.ENV_IDS:
        return env_id
    close = difflib.get_close_matches(str(env_id), list(puma_gym.ENV_IDS), n=2, cutoff=0.5)
    hint = f"; did you mean {' or '.join(close)}?" if close else ""
    raise AgentError(
        f"{what} {env_id!r} is not a puma-gym environment{hint} (allowed: "
        f"{', '.join(puma_gym.ENV_IDS)})"
    )


def env_interface(env_id: str, env_kwargs: Mapping[str, Any] | None = None) -> tuple[str, str]:
    """(action mode, task) of ``gym.make(env_id, **env_kwargs)``: the id's registered kwargs,
    updated by ``env_kwargs``, over the env's defaults (``EnvConfig``). The action mode says
    whether an agent of that env is a torque policy or a self-motion residual."""
    import dataclasses

    import gymnasium as gym

    import puma_gym  # noqa: F401  (registers the ids)
    from puma_gym.envs.config import EnvConfig

    defaults = {f.name: f.default for f in dataclasses.fields(EnvConfig)}
    kw = {**defaults, **gym.spec(check_env_id(env_id, "env_id")).kwargs, **dict(env_kwargs or {})}
    return str(kw["action_mode"]), str(kw["task"])


def env_space_shapes(
    env_id: str, task: str, moving: bool = False
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(observation shape, action shape) of the env ``env_id`` on ``task`` (the env's own
    ``puma_gym.envs.observation.ObservationLayout``; the shapes do not depend on the action
    mode, the trajectory or the bounds; ``moving``: an env made with ``moving_obstacle=True``,
    3 entries longer; actions are always 6 torques or self-motion inputs)."""
    from puma_gym.envs.observation import ObservationLayout
    from puma_gym.robot.kinematics import task_dim

    return (ObservationLayout(task_dim(task), moving).size,), (6,)


_REGISTRY: dict[str, AgentSpec] = {}


def register_agent(spec: AgentSpec, *, replace: bool = False) -> AgentSpec:
    """Add ``spec`` to the built-in agents (``replace=True`` to overwrite a name)."""
    if spec.name in _REGISTRY and not replace:
        raise AgentError(f"agent {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def _register_builtins() -> None:
    for controller in CONTROLLERS:
        for avoidance in AVOIDANCE_METHODS:
            register_agent(
                AgentSpec(
                    name=f"{controller}/{avoidance}",
                    kind="baseline",
                    controller=controller,
                    avoidance=avoidance,
                    description=f"thesis controller {controller}, avoidance {avoidance}",
                )
            )
    register_agent(
        AgentSpec(
            name="trivial/zero_self_motion",
            kind="trivial",
            controller=BEST_BASE_CONTROLLER,
            avoidance="none",
            action_mode="self_motion",
            env_id=SELF_MOTION_ENV_ID,
            description=f"zero self-motion action on {BEST_BASE_CONTROLLER} (no avoidance)",
        )
    )
    register_agent(
        AgentSpec(
            name="trivial/random_self_motion",
            kind="trivial",
            controller=BEST_BASE_CONTROLLER,
            avoidance="none",
            action_mode="self_motion",
            stochastic=True,
            env_id=SELF_MOTION_ENV_ID,
            description=f"uniform random self-motion actions on {BEST_BASE_CONTROLLER}",
        )
    )
    register_agent(
        AgentSpec(
            name=PLANNED_REFERENCE,
            kind="object",
            controller=BEST_BASE_CONTROLLER,
            avoidance="none",
            path="leaderboard.registry:PlannedSelfMotionReference",
            action_mode="self_motion",
            task="position",
            env_id=REDUNDANT_ENV_ID,
            # the plans' own interface, not the id's default (the agents'): a plan replayed
            # at another action rate or hold is another motion
            env_kwargs=dict(PLAN_INTERFACE),
            description="the planner's proof replayed on blocking scenarios with a stored "
            f"proof, zero self-motion elsewhere ({BEST_BASE_CONTROLLER}, position task)",
        )
    )


PLANNED_REFERENCE = "reference/planned_self_motion"
"""Name of the planned-self-motion reference agent."""

_register_builtins()


def builtin_agents() -> list[AgentSpec]:
    """Baselines, trivial references and anything added with :func:`register_agent`."""
    return list(_REGISTRY.values())


def _loading() -> Any:
    """``agents.loading``: the checks and bounded readers of checkpoint files (numpy only;
    torch is imported when a model is loaded)."""
    try:
        from agents import loading
    except ImportError as exc:  # pragma: no cover - agents/ ships with the leaderboard
        raise AgentError(f"reading agent model files needs the agents package ({exc})") from None
    return loading


def _read_config(folder: Path) -> dict[str, Any]:
    """``folder/config.json`` read and checked as ``agents.loading.read_config`` does (a
    regular file inside the folder, size-capped, allow-listed fields), or ``{}`` if there
    is none (a plain ``model.save`` zip)."""
    cfg_path = folder / "config.json"
    if not os.path.lexists(cfg_path):
        return {}
    loading = _loading()
    try:
        return loading.read_config(folder)
    except loading.CheckpointError as exc:
        raise AgentError(str(exc).replace("checkpoint config", "agent config", 1)) from None


def _spec_from_config(
    name: str, model: Path, cfg: dict[str, Any], description: str, env_id: str | None = None
) -> AgentSpec:
    """The spec of ``model`` evaluated in ``env_id`` (default: the config's ``env_id``;
    :data:`UNKNOWN_ENV` if neither names one). A known env decides the action mode and the
    task (its registered kwargs updated by the config's ``env_kwargs``); a config whose
    ``action_mode`` or ``task`` field says otherwise is refused."""
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    env_id = env_id if env_id is not None else str(cfg.get("env_id") or UNKNOWN_ENV)
    if env_id != UNKNOWN_ENV:
        mode, env_task = env_interface(env_id, env_kwargs)
        for key, value in (("action_mode", mode), ("task", env_task)):
            stated = cfg.get(key)
            if stated is not None and stated != value:
                raise AgentError(
                    f"agent {name!r} ({model}): its config.json says {key} {stated!r}, but the "
                    f"env it is evaluated in ({env_id} with its env_kwargs) has {key} {value!r}"
                )
        env_kwargs["action_mode"], env_kwargs["task"] = mode, env_task
    controller = env_kwargs.pop("base_controller", cfg.get("base_controller", BEST_BASE_CONTROLLER))
    avoidance = env_kwargs.pop("avoidance", cfg.get("avoidance", "none"))
    action_mode = env_kwargs.pop("action_mode", cfg.get("action_mode", "self_motion"))
    task = env_kwargs.pop("task", cfg.get("task"))
    # scenario quantities are set by the leaderboard, not by the training config
    for key in (
        "plant",
        "payload",
        "obstacle_centre",
        "obstacle_radius",
        "mismatch",
        "tool_length",
    ):
        env_kwargs.pop(key, None)
    try:
        return AgentSpec(
            name=name,
            kind="sb3",
            controller=str(controller),
            avoidance=str(avoidance),
            path=str(model),
            stochastic=cfg.get("stochastic", False),
            action_mode=str(action_mode),
            task=task,
            algo=cfg.get("algo"),
            env_id=str(env_id),
            env_kwargs=env_kwargs,
            description=str(cfg.get("description", description)),
        )
    except ValueError as exc:
        raise AgentError(f"agent {name!r} ({model}): {exc}") from None


def shipped_agents(checkpoint_dir: str | Path | None = None) -> list[AgentSpec]:
    """Learned agents under ``agents/checkpoints/*/`` (``model.zip`` + ``config.json``)."""
    root = Path(checkpoint_dir) if checkpoint_dir is not None else CHECKPOINT_DIR
    if not root.is_dir():
        return []
    out = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        model = folder / "model.zip"
        if not os.path.lexists(model):
            continue
        cfg = _read_config(folder)
        out.append(
            _spec_from_config(
                f"learned/{folder.name}", model, cfg, f"shipped checkpoint {folder.name}"
            )
        )
    return out


def self_motion_interface(learned: list[AgentSpec]) -> tuple[dict[str, Any], str]:
    """The interface env kwargs of the position-task references, and where they come from.

    Those of the shipped position-task learned agents (``learned``) when they all agree;
    the most common ones if they differ; :data:`SELF_MOTION_INTERFACE` (the agents'
    training defaults) when none is shipped.
    """
    pos = [a for a in learned if a.task == "position" and a.action_mode == "self_motion"]
    if not pos:
        return dict(SELF_MOTION_INTERFACE), "the residual agents' training defaults"
    counts: dict[str, int] = {}
    for a in pos:
        key = json.dumps(dict(a.env_kwargs), sort_keys=True, default=str)
        counts[key] = counts.get(key, 0) + 1
    best = max(counts, key=lambda k: counts[k])
    src = "the shipped checkpoints' config.json"
    if len(counts) > 1:
        src += f" (the most common of {len(counts)} different interfaces)"
    return json.loads(best), src


def self_motion_references(learned: list[AgentSpec] | None = None) -> list[AgentSpec]:
    """The references of the learned residual agents (``reference/*``): position task,
    ``Puma560AvoidRedundant-v0``, base controller :data:`BEST_BASE_CONTROLLER`, the learned
    agents' interface kwargs (:func:`self_motion_interface`)."""
    interface, src = self_motion_interface(list(learned or []))
    where = f"position task, learned agents' interface ({src})"
    common: dict[str, Any] = {
        "controller": BEST_BASE_CONTROLLER,
        "action_mode": "self_motion",
        "task": "position",
        "env_id": REDUNDANT_ENV_ID,
        "env_kwargs": interface,
    }
    return [
        AgentSpec(
            name="reference/zero_self_motion",
            kind="trivial",
            avoidance="none",
            description=f"zero self-motion action on {BEST_BASE_CONTROLLER}, {where}",
            **common,
        ),
        AgentSpec(
            name="reference/random_self_motion",
            kind="trivial",
            avoidance="none",
            stochastic=True,
            description=f"uniform random self-motion actions on {BEST_BASE_CONTROLLER}, {where}",
            **common,
        ),
        AgentSpec(
            name="reference/repulsive_velocity_self_motion",
            kind="reference",
            avoidance="repulsive_velocity",
            description=f"thesis repulsive velocity on {BEST_BASE_CONTROLLER}, zero learned "
            f"action, {where}",
            **common,
        ),
    ]


def all_agents(checkpoint_dir: str | Path | None = None) -> list[AgentSpec]:
    """The default agent set: built-ins, the learned agents' references, shipped checkpoints."""
    learned = shipped_agents(checkpoint_dir)
    builtin = builtin_agents()
    names = {a.name for a in builtin}
    refs = [a for a in self_motion_references(learned) if a.name not in names]
    return builtin + refs + learned


def _user_model_spec(token: str, agent_env: str | None = None) -> AgentSpec:
    """The spec of a user's model file (or folder holding ``model.zip``). The path is made
    absolute but not resolved: a ``config.json`` is looked for beside the name the user
    gave, and a folder's ``model.zip`` may not point outside the folder.

    The env: the ``config.json``'s ``env_id``, else ``agent_env`` (``--agent-env``), else
    :data:`UNKNOWN_ENV` (refused by :func:`validate_agent`, once the file's own checks
    passed); an ``agent_env`` other than the config's ``env_id`` is an error."""
    model = Path(os.path.abspath(token))
    if not os.path.lexists(model):
        raise AgentError(f"agent model file {token} not found")
    if model.is_dir():
        folder, model = model, model / "model.zip"
        if not os.path.lexists(model):
            raise AgentError(f"agent folder {token} has no model.zip")
        real, real_folder = Path(os.path.realpath(model)), Path(os.path.realpath(folder))
        if real_folder not in real.parents:
            raise AgentError(
                f"agent model file {model} resolves to {real}, outside its folder {token} (a "
                "symlink?): only regular files inside the folder are read"
            )
    try:
        rel = os.path.relpath(model, Path.cwd())
    except ValueError:
        rel = str(model)
    if rel.startswith(".."):
        rel = str(model)
    name = "user:" + (rel[:-4] if rel.endswith(".zip") else rel)
    cfg = _read_config(model.parent)
    cfg_env = cfg.get("env_id")
    if cfg_env and agent_env is not None and agent_env != cfg_env:
        raise AgentError(
            f"agent model file {model}: its config.json says env_id {cfg_env!r}, but "
            f"--agent-env is {agent_env!r}; a model is evaluated only in the env it was trained "
            "for: drop --agent-env (the config.json's env_id is used) or fix the config.json"
        )
    env_id = str(cfg_env or agent_env or UNKNOWN_ENV)
    return _spec_from_config(name, model, cfg, f"user model {token}", env_id=env_id)


def _object_spec(token: str) -> AgentSpec:
    obj = _import_object(token)
    mode = getattr(obj, "action_mode", None)
    if mode not in ("torque", "self_motion"):
        raise AgentError(
            f"policy object {token} must have an action_mode attribute, 'torque' or "
            f"'self_motion' (got {mode!r})"
        )
    try:
        return AgentSpec(
            name=f"object:{token}",
            kind="object",
            controller=str(getattr(obj, "base_controller", BEST_BASE_CONTROLLER)),
            avoidance=str(getattr(obj, "avoidance", "none")),
            path=token,
            stochastic=bool(getattr(obj, "stochastic", False)),
            action_mode=mode,
            task=getattr(obj, "task", None),
            env_id=SELF_MOTION_ENV_ID if mode == "self_motion" else "Puma560Avoid-v0",
            description=f"user policy object {token}",
        )
    except ValueError as exc:
        raise AgentError(f"policy object {token}: {exc}") from None


def _import_object(token: str) -> Any:
    module_name, _, attr = token.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise AgentError(
            f"policy object {token}: cannot import module {module_name!r}: {exc}"
        ) from None
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise AgentError(f"policy object {token}: {module_name!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def _looks_like_path(token: str) -> bool:
    return (
        token.endswith(".zip") or os.sep in token and Path(token).exists() or Path(token).is_dir()
    )


def resolve_agents(
    tokens: list[str] | None,
    checkpoint_dir: str | Path | None = None,
    *,
    agent_env: str | None = None,
) -> list[AgentSpec]:
    """Agents named by ``tokens`` (``None``/empty: every default agent).

    Each token is a registry name, a shell pattern over the names (``smc_mdi1/*``,
    ``*/repulsive_velocity``), a path to an SB3 ``.zip`` (or a folder holding ``model.zip``),
    or ``module:attribute``. ``agent_env`` (``--agent-env``, one of ``puma_gym.ENV_IDS``):
    the env of the model files without a ``config.json`` (or whose config has no
    ``env_id``); given without any model file, it is an error. Raises :class:`AgentError`
    naming the first bad token.
    """
    if agent_env is not None:
        check_env_id(agent_env)
    known = all_agents(checkpoint_dir)
    if not tokens:
        if agent_env is not None:
            raise AgentError(
                f"--agent-env {agent_env} names the env of a model file given with --agent, "
                "and no --agent names one"
            )
        return known
    n_models = 0
    by_name = {a.name: a for a in known}
    out: dict[str, AgentSpec] = {}
    for raw in tokens:
        for token in (t.strip() for t in raw.split(",")):
            if not token:
                continue
            if token == "all":
                out.update((a.name, a) for a in known)
            elif token in by_name:
                out[token] = by_name[token]
            elif any(c in token for c in "*?["):
                hits = fnmatch.filter(by_name, token)
                if not hits:
                    raise AgentError(f"agent pattern {token!r} matches no agent (see --list)")
                out.update((h, by_name[h]) for h in hits)
            elif _looks_like_path(token):
                spec = _user_model_spec(token, agent_env)
                out[spec.name] = spec
                n_models += 1
            elif ":" in token and not token.startswith(("user:", "object:")):
                spec = _object_spec(token)
                out[spec.name] = spec
            else:
                close = difflib.get_close_matches(token, list(by_name), n=3, cutoff=0.5)
                hint = f"; did you mean {', '.join(close)}?" if close else ""
                raise AgentError(
                    f"unknown agent {token!r}{hint} (names: see --list; or give a path to an "
                    "SB3 .zip, or module:attribute)"
                )
    if agent_env is not None and not n_models:
        raise AgentError(
            f"--agent-env {agent_env} names the env of a model file given with --agent, and "
            f"none of {tokens} is a model file"
        )
    return list(out.values())


# ----------------------------------------------------------------------------- validation
def expected_observation_size(task: str, moving: bool = False) -> int:
    """Observation length of the env for ``task`` (``ObservationLayout``: 21 + 3 m, m the
    task dimension, and 3 more with ``moving``, an env with ``moving_obstacle=True``)."""
    from puma_gym.envs.observation import ObservationLayout
    from puma_gym.robot.kinematics import task_dim

    return int(ObservationLayout(task_dim(task), moving).size)


def _zip_metadata(path: Path) -> dict[str, Any]:
    """The plain-JSON ``data`` member of the SB3 zip ``path`` (never unpickled), read by
    ``agents.loading.read_model_data``: the member inflated as a stream and refused past
    ``MAX_DATA_BYTES`` (a 1.5 MB zip whose ``data`` inflates to 1 GB costs a few MB)."""
    loading = _loading()

    def error(msg: str) -> AgentError:
        return AgentError(
            f"agent model file {path} is not a readable Stable-Baselines3 model (corrupt?): {msg}"
        )

    return loading.read_model_data(path, error=error)


def _space_shape(data: dict[str, Any], key: str, path: Path) -> tuple[int, ...] | None:
    """The ``_shape`` of space ``key`` (``agents.loading.space_shape``: bounded, integers),
    ``None`` if the data has no such space."""
    space = data.get(key)
    if not isinstance(space, dict) or "_shape" not in space:
        return None
    return _loading().space_shape(data, key, f"agent model file {path}", error=AgentError)


def _detect_algo(data: dict[str, Any]) -> str:
    module = str((data.get("policy_class") or {}).get("__module__", ""))
    for key, algo in ((".sac.", "SAC"), (".td3.", "TD3"), (".dqn.", "DQN"), ("tqc", "TQC")):
        if key in module:
            return algo
    if "clip_range" in data:
        return "PPO"
    if "n_steps" in data:
        return "A2C"
    return "SAC"


def _plain_policy_kwargs(data: dict[str, Any]) -> dict[str, Any] | None:
    """The zip's ``policy_kwargs`` if SB3 stored them as plain JSON (else ``None``)."""
    pk = data.get("policy_kwargs", {})
    if not isinstance(pk, dict) or ":serialized:" in pk:
        return None
    if any(isinstance(v, dict) and ":serialized:" in v for v in pk.values()):
        return None
    return pk


def _model_config(model: Path, algo: str, spec: AgentSpec) -> dict[str, Any] | None:
    """The config ``agents.loading.load_agent`` loads ``model`` with: ``None`` (it reads the
    ``config.json`` beside the model, as ``agents.train`` writes it), else one made from
    the zip's plain-JSON metadata (algorithm, ``policy_kwargs``) and the agent's env
    (``--agent-env``: its id, action mode and task): a plain ``model.save`` zip from
    elsewhere."""
    if os.path.lexists(model.parent / "config.json"):
        return None
    data = _zip_metadata(model)
    pk = _plain_policy_kwargs(data)
    if pk is None:
        raise AgentError(
            f"agent model file {model}: its policy_kwargs are pickled (a custom activation "
            "or network class), which the safe loader does not run; put a config.json beside "
            'it with {"algo": "...", "policy_kwargs": {"net_arch": [...], "activation_fn": '
            '"ReLU"}} (see agents/README.md)'
        )
    env_kwargs: dict[str, Any] = {"action_mode": spec.action_mode}
    if spec.task:
        env_kwargs["task"] = spec.task
    cfg: dict[str, Any] = {"algo": algo, "policy_kwargs": pk, "env_kwargs": env_kwargs}
    if spec.env_id != UNKNOWN_ENV:
        cfg["env_id"] = spec.env_id
    return cfg


def _safe_load(model: Path, algo: str, spec: AgentSpec) -> Any:
    """Load ``model`` with ``agents.loading.load_agent`` (no unpickling: the network is
    rebuilt from JSON and the weights read as plain tensors); :class:`AgentError` if not."""
    loading = _loading()
    config = _model_config(model, algo, spec)
    try:
        return loading.load_agent(model, task=spec.task, config=config)
    except loading.CheckpointError as exc:
        raise AgentError(f"agent model file {model} cannot be loaded: {exc}") from None
    except ImportError as exc:
        raise AgentError(
            f"loading agent model {model} needs torch and stable-baselines3: "
            f"pip install 'puma-gym[rl]' ({exc})"
        ) from None


def _check_trajectory_file(spec: AgentSpec) -> None:
    """A trajectory file named by the agent's config (``env_kwargs.trajectory``) is read
    now (bounded: ``puma_gym.task.trajectory.load_trajectory``), so a bad one is refused
    before any cell runs instead of failing every cell in a worker."""
    traj = spec.env_kwargs.get("trajectory")
    if traj is None:
        return
    from puma_gym.task.trajectory import load_trajectory

    try:
        load_trajectory(traj)
    except (ValueError, TypeError) as exc:
        raise AgentError(
            f"agent {spec.name!r}: config.json env_kwargs.trajectory cannot be used: {exc}"
        ) from None


def validate_agent(spec: AgentSpec, full_load: bool = True) -> AgentSpec:
    """Check that ``spec`` can be evaluated; return it completed (task, algo).

    For an SB3 model: the file exists and is a readable SB3 zip; its env is known (the
    ``env_id`` of its ``config.json`` or ``--agent-env``: a file without one is refused,
    after the checks of its own spaces, with what is missing); its observation and action
    shapes are that env's (:func:`env_space_shapes` for the agent's task); and
    (``full_load``) ``agents.loading.load_agent`` loads it: the network is rebuilt from
    JSON and the weights read as plain tensors, nothing in the file is unpickled (SB3's own
    ``load`` would run code pickled in the zip). Raises :class:`AgentError`.
    """
    if spec.kind == "object":
        obj = _import_object(str(spec.path))
        policy = (
            obj()
            if isinstance(obj, type) or (callable(obj) and not hasattr(obj, "predict"))
            else obj
        )
        if not callable(getattr(policy, "predict", None)):
            raise AgentError(f"policy object {spec.path} has no predict(obs) method")
        return spec
    if spec.kind != "sb3":
        return spec
    path = Path(str(spec.path))
    if not os.path.lexists(path):
        raise AgentError(f"agent {spec.name!r}: model file {path} not found")
    data = _zip_metadata(path)
    obs_shape = _space_shape(data, "observation_space", path)
    act_shape = _space_shape(data, "action_space", path)
    if spec.env_id != UNKNOWN_ENV:
        task = spec.task or env_interface(spec.env_id, spec.env_kwargs)[1]
        moving = spec.env_kwargs.get("moving_obstacle") is True  # trained with the velocity
        want_obs, want_act = env_space_shapes(spec.env_id, task, moving)
        if (obs_shape, act_shape) != (want_obs, want_act):
            raise AgentError(
                f"agent model file {path} does not fit the env it is evaluated in: "
                f"{spec.env_id} ({spec.action_mode} actions, task {task!r}) expects observation "
                f"shape {want_obs} and action shape {want_act}, the model has observation "
                f"shape {obs_shape} and action shape {act_shape}"
            )
    else:
        _check_unknown_env_model(spec, path, obs_shape, act_shape)
    algo = spec.algo or _detect_algo(data)
    _check_trajectory_file(spec)
    if full_load:
        agent = _safe_load(path, algo, replace(spec, task=task, algo=algo))
        if agent.observation_shape != obs_shape:
            raise AgentError(
                f"agent model file {path}: loaded observation shape {agent.observation_shape} "
                f"!= {obs_shape}"
            )
    return replace(spec, task=task, algo=algo)


def _check_unknown_env_model(
    spec: AgentSpec,
    path: Path,
    obs_shape: tuple[int, ...] | None,
    act_shape: tuple[int, ...] | None,
) -> NoReturn:
    """A model file whose env is not known: its own spaces are checked first (a file that
    fits no puma-gym env is named as such), then it is refused, naming what is missing."""
    sizes = {t: expected_observation_size(t) for t in TASKS}
    task = spec.task
    if obs_shape is None or len(obs_shape) != 1:
        raise AgentError(
            f"agent model file {path} was trained for observation shape {obs_shape}; the "
            f"benchmark's observations are 1-D: {sizes}"
        )
    if task is None:
        matches = [t for t in TASKS if sizes[t] == obs_shape[0]]
        if not matches:
            raise AgentError(
                f"agent model file {path} was trained for observation shape {obs_shape}, which is "
                f"no Puma560Avoid observation space (sizes by task: {sizes})"
            )
        task = matches[0]
    elif sizes[task] != obs_shape[0]:
        raise AgentError(
            f"agent model file {path} was trained for observation shape {obs_shape}, but the "
            f"{task!r} task's observation has shape ({sizes[task]},)"
        )
    if act_shape != (6,):
        raise AgentError(f"agent model file {path} has action shape {act_shape}; the env's is (6,)")
    import puma_gym

    fits = [
        f"{i} ({env_interface(i)[0]} actions)"
        for i in puma_gym.ENV_IDS
        if env_space_shapes(i, env_interface(i)[1])[0] == obs_shape
    ]
    where = (
        "its config.json has no env_id"
        if os.path.lexists(path.parent / "config.json")
        else "it has no config.json beside it"
    )
    raise AgentError(
        f"agent model file {path}: the env it was trained for is unknown: {where} and no "
        f"--agent-env was given (its observation shape {obs_shape} fits "
        f"{', '.join(fits) or 'no registered id with its default task'}, so nothing can be "
        "inferred from it); give --agent-env ID (one of "
        f"{', '.join(puma_gym.ENV_IDS)}) or a config.json with env_id beside the model"
    )


# ----------------------------------------------------------------------------- policies
class ZeroSelfMotionPolicy:
    """Always the zero self-motion action: the base controller alone."""

    action_mode = "self_motion"

    def reset(self, seed: int | None = None) -> None:
        return None

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        return np.zeros(6, dtype=np.float32), state


class RandomSelfMotionPolicy:
    """Uniform random self-motion actions in [-1, 1]^6, reproducible from ``seed``."""

    action_mode = "self_motion"

    def __init__(self, seed: int | None = 0) -> None:
        self._rng = np.random.default_rng(seed)

    def reset(self, seed: int | None = None) -> None:
        if seed is not None:
            self._rng = np.random.default_rng(seed)

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        return self._rng.uniform(-1.0, 1.0, 6).astype(np.float32), state


class PlannedSelfMotionReference:
    """``reference/planned_self_motion``: the planner's proof where the plan file has one for
    the scenario (recognised from the first observation, as
    :class:`leaderboard.planned.PlannedSelfMotionPolicy` does), the zero self-motion action
    on every other scenario. ``replaying`` says which of the two the current episode is."""

    action_mode = "self_motion"

    def __init__(self, plan_file: str | Path | None = None) -> None:
        from leaderboard.planned import PlannedSelfMotionPolicy

        self._planned = PlannedSelfMotionPolicy(plan_file)
        self.replaying: bool | None = None

    def reset(self, seed: int | None = None) -> None:
        self._planned.reset(seed)
        self.replaying = None

    def _has_plan(self, obs: Any) -> bool:
        """Whether the plan file has this scenario's plan (the policy's own matching:
        obstacle centre and the desired pose of the plan's task and tool path)."""
        return self._planned.find(obs) is not None

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ):
        start = episode_start is not None and bool(np.any(episode_start))
        if self.replaying is None or start:
            self.replaying = self._has_plan(obs)
            if self.replaying:
                self._planned.reset()
        if self.replaying:
            return self._planned.predict(obs, state, episode_start, deterministic)
        return np.zeros(6, dtype=np.float32), state


def load_policy(spec: AgentSpec, seed: int | None = None, **baseline_params: Any) -> Any:
    """A policy object for ``spec`` with ``predict(obs) -> (action, state)``.

    baseline: ``baselines.make(controller, avoidance=..., **baseline_params)``; sb3: the
    model loaded by ``agents.loading.load_agent`` (safe, no unpickling; CPU); trivial: :class:`ZeroSelfMotionPolicy` /
    :class:`RandomSelfMotionPolicy` (seeded with ``seed``); object: the user's object.
    """
    if spec.kind == "baseline":
        import baselines

        return baselines.make(spec.controller, avoidance=spec.avoidance, **baseline_params)
    if spec.kind in ("trivial", "reference"):
        if spec.name.endswith("random_self_motion"):
            return RandomSelfMotionPolicy(seed)
        return ZeroSelfMotionPolicy()
    if spec.kind == "sb3":
        path = Path(str(spec.path))
        return _safe_load(path, spec.algo or _detect_algo(_zip_metadata(path)), spec)
    obj = _import_object(str(spec.path))
    if isinstance(obj, type) or (callable(obj) and not hasattr(obj, "predict")):
        return obj()
    return obj
