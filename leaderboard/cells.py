"""The unit of work of the leaderboard: one agent on one scenario with one seed.

A :class:`Cell` is what :func:`leaderboard.evaluate.run_cell` evaluates and what the runner
schedules, records and resumes (by :attr:`Cell.key`). The dataclasses are frozen, picklable
and made of plain values, so cells cross process boundaries (process pool, Ray) unchanged.

Contract with ``run_cell`` (``leaderboard/evaluate.py``)::

    def run_cell(cell: Cell) -> CellResult

* build the environment as ``gym.make(cell.env_id, **cell.make_kwargs())``: the kwargs
  the provenance file records (``cell.env_kwargs()``, plain JSON) with a scenario's
  trajectory document made the Trajectory the env takes (:func:`env_ready`), reset it with ``seed=cell.seed`` and
  ``options=cell.reset_options()`` (a moving obstacle's ``obstacle_path``, else None);
* a learned agent seen through ``cell.observation_adapter`` (``leaderboard.adapter``);
* the policy of ``cell.agent`` (``leaderboard.registry.load_policy(cell.agent)`` gives one);
* ``cell.quick``: a short smoke episode instead of the full trajectory;
* return ``CellResult(row=EpisodeRecorder.summary() (+ anything extra), traces=recorder.traces(),
  error=None)``, or ``error="..."`` for a failure it caught itself. The runner adds the
  identity columns (agent, controller, ..., seed), ``wall_s`` and ``status``; an exception
  raised by ``run_cell`` is caught by the runner and recorded as a failed cell.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from functools import lru_cache
from typing import Any, Literal

import numpy as np
import pandas as pd

from puma_gym.control import AVOIDANCE_NAMES, CONTROLLER_NAMES
from puma_gym.metrics import ERROR_COLUMNS, TORQUE_COLUMNS
from puma_gym.plant import BACKENDS as PLANT_BACKENDS
from puma_gym.robot import params
from puma_gym.robot.kinematics import TASKS as KINEMATIC_TASKS

__all__ = [
    "AgentSpec",
    "Cell",
    "CellResult",
    "Scenario",
    "AGENT_KINDS",
    "CONTROLLERS",
    "AVOIDANCE_METHODS",
    "TASKS",
    "PLANTS",
    "GROUPS",
    "ENV_ID",
    "IDENTITY_COLUMNS",
    "METRIC_COLUMNS",
    "REQUIRED_COLUMNS",
    "META_COLUMNS",
    "thesis_payload",
    "env_ready",
]

ENV_ID = "Puma560Avoid-v0"
"""Environment id every cell is built from (all options are passed as explicit kwargs)."""

CONTROLLERS: tuple[str, ...] = CONTROLLER_NAMES
"""The thesis controllers, in the thesis's order (chapters 2, 4, 5): the core registry's
(:data:`puma_gym.control.CONTROLLER_NAMES`)."""

AVOIDANCE_METHODS: tuple[str, ...] = AVOIDANCE_NAMES
"""The thesis avoidance settings (chapter 3), ``none`` first: the core registry's
(:data:`puma_gym.avoidance.AVOIDANCE_METHODS`)."""

TASKS: tuple[str, ...] = KINEMATIC_TASKS
"""Task variants (:data:`puma_gym.robot.kinematics.TASKS`)."""

PLANTS: tuple[str, ...] = PLANT_BACKENDS
"""Plant backends (:data:`puma_gym.plant.BACKENDS`, ``puma_gym.plant.make_plant``)."""

GROUPS: tuple[str, ...] = ("nominal", "eval")
"""Scenario groups: ``nominal`` (the deterministic thesis conditions), ``eval`` (the drawn set)."""

AGENT_KINDS: tuple[str, ...] = ("baseline", "sb3", "trivial", "reference", "object")
"""``baseline``: a thesis controller (+ avoidance) in torque mode; ``sb3``: a saved
Stable-Baselines3 model; ``trivial``: zero or random self-motion on a base controller;
``reference``: a thesis avoidance method in the self-motion env with a zero action;
``object``: a user policy object given as ``module:attribute``."""

IDENTITY_COLUMNS: tuple[str, ...] = (
    "agent",
    "kind",
    "controller",
    "avoidance",
    "task",
    "plant",
    "scenario",
    "seed",
    "payload_N",
    "mismatch",
    "obstacle_x_m",
    "obstacle_y_m",
    "obstacle_z_m",
    "tool_length_m",
)
"""Columns the runner writes from the cell itself (never from ``run_cell``'s row)."""

METRIC_COLUMNS: tuple[str, ...] = (
    *ERROR_COLUMNS,
    *TORQUE_COLUMNS,
    "min_D2_m",
    "min_D3_m",
    "min_clearance_m",
    "collided",
    "diverged",
)
"""Metric columns every row has (empty when not defined, e.g. angles of the position task,
or when the cell failed). They are ``puma_gym.metrics.EpisodeRecorder.summary()`` keys."""

META_COLUMNS: tuple[str, ...] = ("wall_s", "status", "error", "traces", "key")
"""Bookkeeping columns, last in the CSV: wall time of the cell (s), ``ok``/``failed``,
the error message, the relative path of the saved traces, and :attr:`Cell.key`."""

REQUIRED_COLUMNS: tuple[str, ...] = (*IDENTITY_COLUMNS, *METRIC_COLUMNS, "wall_s")
"""Columns the leaderboard CSV always has (issue 6 item 3), in this order, first."""


def thesis_payload(controller: str) -> float:
    """The thesis's payload (N) in the test of ``controller``: 310 (computed torque),
    315 (sliding-mode laws), 250 (CASIF), from ``puma_gym.robot.params.PAYLOAD_N``."""
    if controller == "computed_torque":
        family = "computed_torque"
    elif controller.startswith("smc_"):
        family = "smc"
    elif controller.startswith("casif"):
        family = "casif"
    else:
        raise ValueError(
            f"no thesis payload for controller {controller!r}; known: {list(CONTROLLERS)}"
        )
    return float(params.PAYLOAD_N[family])


def _number(name: str, value: Any, unit: str) -> float:
    """``value`` as a float, or a ValueError naming the field (no bools, no strings)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        if isinstance(value, (np.integer, np.floating)) and not isinstance(value, np.bool_):
            return float(value)
        raise ValueError(f"{name} must be a number ({unit}), got {value!r}")
    return float(value)


def _check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
    return value


def _check_path(where: str, scenario: Scenario) -> dict[str, Any]:
    """``scenario.obstacle_path`` checked (a well-formed ``MovingObstacle`` document that
    starts at ``obstacle_centre`` with ``obstacle_radius``) and returned as a canonical
    plain-JSON copy (keys sorted), or a ValueError naming the field."""
    from puma_gym.task.obstacle import MovingObstacle

    plain, path = _parsed_document(
        where, "obstacle_path", "a moving obstacle's path", scenario.obstacle_path,
        MovingObstacle.from_dict,
    )
    if not np.allclose(path.position(0.0), scenario.obstacle_centre, rtol=0.0, atol=1e-9):
        raise ValueError(
            f"{where}: obstacle_path must start (t = 0) at obstacle_centre "
            f"{list(scenario.obstacle_centre)} m, it starts at {path.position(0.0).tolist()} m"
        )
    if not math.isclose(path.radius, scenario.obstacle_radius, rel_tol=0.0, abs_tol=1e-12):
        raise ValueError(
            f"{where}: obstacle_path radius {path.radius} m differs from obstacle_radius "
            f"{scenario.obstacle_radius} m"
        )
    return dict(plain)


def env_ready(kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """``kwargs`` (env kwargs as JSON: :meth:`Scenario.env_kwargs`, what the provenance
    records and the batch key holds) with a trajectory *document* turned into the
    :class:`~puma_gym.task.trajectory.Trajectory` the env takes (the env refuses a dict for
    ``trajectory``: a dict is not a file path, tests/reliability ``env-trajectory-dict``).
    Every other kwarg, and a trajectory that is a file path or already a Trajectory, is
    passed unchanged."""
    out = dict(kwargs)
    traj = out.get("trajectory")
    if isinstance(traj, Mapping):
        out["trajectory"] = _trajectory_of(json.dumps(traj, sort_keys=True))
    return out


@lru_cache(maxsize=64)
def _trajectory_of(doc_json: str) -> Any:
    """The Trajectory of a document (one build per distinct path: a Trajectory is frozen,
    so the envs of one path can share it; a build costs ~20 ms, and the plan's checks and
    each batch build the envs of one path many times)."""
    from puma_gym.task.trajectory import trajectory_from_dict

    return trajectory_from_dict(json.loads(doc_json))


def _check_trajectory(where: str, raw: Any) -> dict[str, Any]:
    """``raw`` checked as a well-formed trajectory document and returned as a canonical
    plain-JSON copy, or a ValueError naming the field (its reachability is the env's check,
    ``EnvConfig``, and the tier loader's)."""
    from puma_gym.task.trajectory import trajectory_from_dict

    plain, _ = _parsed_document(
        where, "trajectory", "a puma_gym.trajectory document", raw, trajectory_from_dict
    )
    return plain


def _parsed_document(
    where: str, field: str, what: str, raw: Any, parse: Callable[[dict[str, Any]], Any]
) -> tuple[dict[str, Any], Any]:
    """(canonical plain-JSON copy of ``raw``, keys sorted; ``parse`` of it) for the JSON
    object field ``field`` of a scenario (``what``: what the object is), or a ValueError
    naming the field: not an object, not plain JSON, or refused by ``parse``."""
    if not isinstance(raw, Mapping):
        raise ValueError(f"{where}: {field} must be a JSON object ({what}) or null, got {raw!r:.60}")
    try:
        plain = json.loads(json.dumps(dict(raw), sort_keys=True, allow_nan=False))
        parsed = parse(plain)
    except (TypeError, ValueError, KeyError) as exc:
        raise ValueError(f"{where}: {field} is malformed: {exc}") from None
    return dict(plain), parsed


@dataclass(frozen=True)
class Scenario:
    """One evaluation condition: task variant, plant, obstacle, payload, model mismatch.

    ``payload=None`` means the thesis's payload of the evaluated controller (310/315/250 N,
    :func:`thesis_payload`). ``mismatch`` is the relative range r of the plant-vs-model
    mismatch (0 = none): the env draws the per-episode factors in [1-r, 1+r] from the
    cell's seed, so a scenario with ``mismatch > 0`` is stochastic.
    """

    name: str
    task: str = "thesis"
    plant: str = "mujoco"
    obstacle_centre: tuple[float, float, float] = tuple(float(v) for v in params.OBSTACLE_CENTRE)  # type: ignore[assignment]
    payload: float | None = None
    mismatch: float = 0.0
    tool_length: float = params.DEFAULT_TOOL_LENGTH
    obstacle_radius: float = params.OBSTACLE_RADIUS
    group: str = "eval"
    description: str = ""
    tier: str | None = None
    """The version-2 set's tier (``nominal``, ``near``, ...; ``leaderboard/scenarios_v2.json``)
    or None for a version-1 scenario. Left out of :meth:`to_dict` (and so of the
    fingerprint and the cell key) when None, so version-1 cells keep their keys."""
    obstacle_path: Mapping[str, Any] | None = field(default=None, hash=False)
    """None (a fixed sphere at ``obstacle_centre``) or a moving obstacle's path: a
    :class:`puma_gym.task.obstacle.MovingObstacle` document (``MovingObstacle.from_dict``)
    that starts at ``obstacle_centre`` with ``obstacle_radius``. The env of such a scenario
    is made with ``moving_obstacle=True`` and reset with the reset option ``obstacle_path``
    (:meth:`reset_options`). Kept as a plain JSON object (a canonical copy); left out of
    :meth:`to_dict` when None, so the keys of fixed-obstacle cells do not change."""
    trajectory: Mapping[str, Any] | None = field(default=None, hash=False)
    """None (the thesis trajectory) or the scenario's own tool path: an embedded
    ``puma_gym.trajectory`` document (:func:`puma_gym.task.trajectory.trajectory_from_dict`;
    the ``random_trajectory`` tier). In :meth:`env_kwargs` as the document itself (so the
    provenance's kwargs stay JSON and the batch key holds the path's content), made a
    Trajectory where the env is built (:func:`env_ready`); part of :meth:`to_dict`, hence
    of the fingerprint and the cell key; left out when None (the keys of the other cells do
    not change)."""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or any(c in self.name for c in "|/ "):
            raise ValueError(
                f"scenario name must be a non-empty string without '|', '/', ' ', got {self.name!r}"
            )
        where = f"scenario {self.name!r}"
        _check_choice(f"{where}: task", self.task, TASKS)
        _check_choice(f"{where}: plant", self.plant, PLANTS)
        _check_choice(f"{where}: group", self.group, GROUPS)
        if not isinstance(self.description, str):
            raise ValueError(f"{where}: description must be a string, got {self.description!r}")
        if self.tier is not None and (not isinstance(self.tier, str) or not self.tier):
            raise ValueError(f"{where}: tier must be a non-empty string or null, got {self.tier!r}")
        raw = self.obstacle_centre
        if isinstance(raw, (str, bytes)) or not hasattr(raw, "__len__") or len(raw) != 3:
            raise ValueError(
                f"{where}: obstacle_centre must be 3 numbers (m, base frame), got {raw!r}"
            )
        centre = tuple(
            _number(f"{where}: obstacle_centre[{i}]", v, "m (base frame)")
            for i, v in enumerate(raw)
        )
        if not all(math.isfinite(v) for v in centre):
            raise ValueError(f"{where}: obstacle_centre must be 3 finite numbers (m), got {raw!r}")
        object.__setattr__(self, "obstacle_centre", centre)
        if self.payload is not None:
            payload = _number(f"{where}: payload", self.payload, "N, or null for the thesis's")
            if not 0.0 <= payload <= 1000.0:  # (False for NaN)
                raise ValueError(f"{where}: payload must be in [0, 1000] N, got {self.payload!r}")
            object.__setattr__(self, "payload", payload)
        mismatch = _number(f"{where}: mismatch", self.mismatch, "relative range")
        if not 0.0 <= mismatch <= 0.5:
            raise ValueError(f"{where}: mismatch must be in [0, 0.5], got {self.mismatch!r}")
        object.__setattr__(self, "mismatch", mismatch)
        tool = _number(f"{where}: tool_length", self.tool_length, "m")
        if not 0.0 <= tool <= 1.0:
            raise ValueError(
                f"{where}: tool_length must be a length in [0, 1] m, got {self.tool_length!r}"
            )
        object.__setattr__(self, "tool_length", tool)
        radius = _number(f"{where}: obstacle_radius", self.obstacle_radius, "m")
        if not 1e-3 <= radius <= 1.0:
            raise ValueError(
                f"{where}: obstacle_radius must be a radius in [0.001, 1] m, got "
                f"{self.obstacle_radius!r}"
            )
        object.__setattr__(self, "obstacle_radius", radius)
        if self.obstacle_path is not None:
            object.__setattr__(self, "obstacle_path", _check_path(where, self))
        if self.trajectory is not None:
            object.__setattr__(self, "trajectory", _check_trajectory(where, self.trajectory))

    @property
    def moving(self) -> bool:
        """True if the obstacle moves (the scenario has an ``obstacle_path``)."""
        return self.obstacle_path is not None

    def reset_options(self) -> dict[str, Any] | None:
        """The reset options of the scenario's episode: ``{"obstacle_path": ...}`` for a
        moving obstacle (a fresh copy), None for a fixed one (every value is an env kwarg)."""
        if self.obstacle_path is None:
            return None
        return {"obstacle_path": json.loads(json.dumps(self.obstacle_path))}

    @property
    def deterministic(self) -> bool:
        """True if the scenario itself draws nothing from the seed (no model mismatch)."""
        return self.mismatch == 0.0

    def payload_for(self, controller: str) -> float:
        """The payload weight (N) this scenario applies when ``controller`` is evaluated."""
        return float(self.payload) if self.payload is not None else thesis_payload(controller)

    def env_kwargs(self, controller: str) -> dict[str, Any]:
        """The env kwargs of this scenario (``gym.make(ENV_ID, **kwargs)``); a moving
        obstacle adds ``moving_obstacle=True`` (its path is a reset option,
        :meth:`reset_options`; ``obstacle_centre`` is the path's start)."""
        kw: dict[str, Any] = {
            "plant": self.plant,
            "task": self.task,
            "tool_length": self.tool_length,
            "obstacle_centre": list(self.obstacle_centre),
            "obstacle_radius": self.obstacle_radius,
            "payload": self.payload_for(controller),
            "mismatch": self.mismatch,
        }
        if self.obstacle_path is not None:
            kw["moving_obstacle"] = True
        if self.trajectory is not None:  # a fresh copy: the env never shares our document
            kw["trajectory"] = json.loads(json.dumps(self.trajectory))
        return kw

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["obstacle_centre"] = list(self.obstacle_centre)
        if d["tier"] is None:
            del d["tier"]
        if d["obstacle_path"] is None:
            del d["obstacle_path"]
        else:
            d["obstacle_path"] = json.loads(json.dumps(self.obstacle_path))
        if d["trajectory"] is None:
            del d["trajectory"]
        else:
            d["trajectory"] = json.loads(json.dumps(self.trajectory))
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Scenario:
        if not isinstance(data, Mapping):
            raise ValueError(
                f"a scenario must be a JSON object with the keys "
                f"{[f.name for f in fields(cls)]}, got {type(data).__name__} {data!r:.60}"
            )
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"scenario {data.get('name')!r} has unknown keys {sorted(unknown)}")
        return cls(**dict(data))

    def fingerprint(self) -> str:
        """8 hex digits of the SHA-256 of the scenario's content (part of :attr:`Cell.key`).

        Memoised on the instance (a cell's key is asked for ~10 times per run and the
        scenario's documents are serialised each time: 7 s of a 4,770-cell run); the
        scenario is frozen and its documents are only ever copied, never edited in place."""
        memo = self.__dict__.get("_fingerprint")
        if memo is None:
            text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
            memo = hashlib.sha256(text.encode()).hexdigest()[:8]
            object.__setattr__(self, "_fingerprint", memo)
        return str(memo)


OWN_HORIZON = 2**31 - 1
"""``max_episode_steps`` the leaderboard passes to ``gym.make``: the env truncates itself at
the end of its trajectory, and the id's registered limit (its default episode, e.g. 200
actions of 40 steps for the self-motion ids) would cut an agent with another action repeat
short (the planned reference's 10-step actions ended at 2 s of 8)."""


@dataclass(frozen=True)
class AgentSpec:
    """An agent of the leaderboard (see ``leaderboard.registry``).

    ``controller``/``avoidance``: the thesis controller and avoidance setting the agent runs
    (for ``sb3``/``trivial`` agents, the base controller of the self-motion env).
    ``path``: the model file (``sb3``) or ``module:attribute`` (``object``).
    ``stochastic``: evaluated with every seed (deterministic agents: the first seed only).
    ``task``: the only task variant the agent can be evaluated on (``None``: any).
    ``env_kwargs``: extra env kwargs the agent was trained with (from its ``config.json``).
    """

    name: str
    kind: Literal["baseline", "sb3", "trivial", "reference", "object"]
    controller: str
    avoidance: str = "none"
    path: str | None = None
    stochastic: bool = False
    action_mode: str = "torque"
    task: str | None = None
    algo: str | None = None
    env_id: str = ENV_ID
    env_kwargs: Mapping[str, Any] = field(default_factory=dict, hash=False)
    description: str = ""

    def __post_init__(self) -> None:
        _check_choice(f"agent {self.name!r}: kind", self.kind, AGENT_KINDS)
        _check_choice(
            f"agent {self.name!r}: action_mode", self.action_mode, ("torque", "self_motion")
        )
        if self.task is not None:
            _check_choice(f"agent {self.name!r}: task", self.task, TASKS)
        if "|" in self.name or not self.name:
            raise ValueError(f"agent name must be non-empty and without '|', got {self.name!r}")
        object.__setattr__(self, "env_kwargs", dict(self.env_kwargs))

    def accepts(self, scenario: Scenario) -> bool:
        """Whether the agent can be evaluated on ``scenario`` (its task variant)."""
        return self.task is None or self.task == scenario.task

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["env_kwargs"] = dict(self.env_kwargs)
        return d


@dataclass(frozen=True)
class Cell:
    """One evaluation: ``agent`` on ``scenario`` with ``seed`` (``quick``: a smoke episode)."""

    agent: AgentSpec
    scenario: Scenario
    seed: int
    quick: bool = False

    @property
    def key(self) -> str:
        """Stable identifier, used to resume: ``agent|scenario@fingerprint|plant|s<seed>|full``.

        The scenario fingerprint changes with any scenario value, so results of an edited
        scenario are never mistaken for the current ones.
        """
        s = self.scenario
        mode = "quick" if self.quick else "full"
        return f"{self.agent.name}|{s.name}@{s.fingerprint()}|{s.plant}|s{int(self.seed)}|{mode}"

    @property
    def env_id(self) -> str:
        return self.agent.env_id

    def env_kwargs(self) -> dict[str, Any]:
        """Every kwarg of ``gym.make(cell.env_id, ...)``: the agent's training kwargs, then
        the scenario's, then the action mode (and base controller in self-motion mode)."""
        kw: dict[str, Any] = dict(self.agent.env_kwargs)
        kw.update(self.scenario.env_kwargs(self.agent.controller))
        kw["action_mode"] = self.agent.action_mode
        if self.agent.action_mode == "self_motion":
            kw["base_controller"] = self.agent.controller
            kw["avoidance"] = self.agent.avoidance
        return kw

    def make_kwargs(self) -> dict[str, Any]:
        """:meth:`env_kwargs` as ``gym.make`` takes them (:func:`env_ready`: a scenario's
        trajectory document made a Trajectory)."""
        return env_ready(self.env_kwargs())

    @property
    def moving(self) -> bool:
        """True if the cell's env is made with ``moving_obstacle=True``: a moving-obstacle
        scenario, or an agent trained with ``moving_obstacle=True`` (its env has the
        velocity block on every scenario; a fixed obstacle is then a path at rest)."""
        return self.scenario.moving or self.agent.env_kwargs.get("moving_obstacle") is True

    def reset_options(self) -> dict[str, Any] | None:
        """The options of the cell's ``env.reset`` (:meth:`Scenario.reset_options`)."""
        return self.scenario.reset_options()

    @property
    def observation_adapter(self) -> str | None:
        """The observation adapter the agent is evaluated through, or None.

        :data:`leaderboard.adapter.DROP_OBSTACLE_VELOCITY` for a learned (``sb3``) agent
        trained without ``moving_obstacle`` on a moving-obstacle cell: its network takes
        the observation without the obstacle-velocity block (:mod:`leaderboard.adapter`).
        Every other agent reads the env's observation as it is (the baselines and the
        references decode either layout)."""
        if self.agent.kind == "sb3" and self.moving:
            if self.agent.env_kwargs.get("moving_obstacle") is not True:
                from leaderboard.adapter import DROP_OBSTACLE_VELOCITY

                return DROP_OBSTACLE_VELOCITY
        return None

    def identity(self) -> dict[str, Any]:
        """The identity columns of this cell's CSV row (a moving obstacle adds
        ``obstacle_path``, its path as compact JSON, and ``observation_adapter`` when an
        agent sees the env through one)."""
        s, a = self.scenario, self.agent
        x, y, z = s.obstacle_centre
        return {
            "agent": a.name,
            "kind": a.kind,
            "controller": a.controller,
            "avoidance": a.avoidance,
            "task": s.task,
            "plant": s.plant,
            "scenario": s.name,
            "seed": int(self.seed),
            "payload_N": s.payload_for(a.controller),
            "mismatch": s.mismatch,
            "obstacle_x_m": x,
            "obstacle_y_m": y,
            "obstacle_z_m": z,
            "tool_length_m": s.tool_length,
            **({"tier": s.tier} if s.tier is not None else {}),
            **(
                {"obstacle_path": json.dumps(s.obstacle_path, sort_keys=True, separators=(",", ":"))}
                if s.obstacle_path is not None
                else {}
            ),
            **(
                {"observation_adapter": self.observation_adapter}
                if self.observation_adapter is not None
                else {}
            ),
        }


@dataclass
class CellResult:
    """What ``run_cell`` returns: the metrics row, the per-step traces, or an error."""

    row: dict[str, Any]
    traces: pd.DataFrame | None = None
    error: str | None = None
