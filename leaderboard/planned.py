"""``reference/planned_self_motion``: replay of the planner's proof for blocking scenarios.

The shipped plan file (``leaderboard/planned/planned_self_motion.json``, written by
``python -m leaderboard.tiers``) holds, for each blocking scenario of a redundant task, the
coefficients of the planned self-motion (:mod:`leaderboard.planner`). The policy
recognises the scenario from its first observation (the obstacle-centre block, the task
dimension and the desired pose of the plan's task and tool path), rebuilds the planned joint path from the coefficients and drives the
self-motion env (``Puma560AvoidRedundant-v0`` defaults: base controller ``smc_mdi1``, no
avoidance, clik reference, ``self_motion_scale`` 0.5) with the null-space input of
:func:`leaderboard.planner.null_space_input`. On a scenario without a plan it raises
(a reference agent that silently did nothing would rank as the base controller).

Loadable as an ``object`` agent: ``leaderboard.planned:PlannedSelfMotionPolicy``.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from leaderboard import planner
from puma_gym.robot.kinematics import task_dim
from puma_gym.task.trajectory import Trajectory, trajectory_from_dict

__all__ = [
    "PLAN_FILE",
    "PLAN_FORMAT",
    "MAX_PLAN_FILE_BYTES",
    "PlanEntry",
    "PlanFileError",
    "load_plans",
    "plans_document",
    "PlannedSelfMotionPolicy",
]

PLAN_FILE = Path(__file__).with_name("planned") / "planned_self_motion.json"
PLAN_FORMAT = "puma-gym-planned-self-motion/1"
MAX_PLAN_FILE_BYTES = 2_000_000
"""A plan file larger than this (bytes) is refused before it is read."""

_MATCH_TOL = 1e-6  # m: obstacle centre of the observation vs the plan's (both from the file)


def _thesis_trajectory() -> Trajectory:
    from puma_gym.task.trajectory import thesis_trajectory

    return thesis_trajectory()


class PlanFileError(ValueError):
    """A plan file that is missing, too large, malformed or whose hash does not match."""


@dataclass(frozen=True)
class PlanEntry:
    """One scenario's plan: task, obstacle (m), tool length (m), coefficients (rad) and the
    tool path it was planned on (None: the thesis trajectory; a ``random_trajectory``
    scenario's plan record embeds its trajectory document under ``trajectory``)."""

    scenario: str
    task: str
    obstacle_centre: tuple[float, float, float]
    obstacle_radius: float
    tool_length: float
    coef: NDArray[np.float64]
    record: dict[str, Any]
    trajectory: Trajectory | None = None

    def path(self) -> NDArray[np.float64]:
        """The planned joint path q* (n, 6) rad at the env-step instants."""
        nominal = planner.nominal_run(self.task, self.tool_length, self.trajectory)
        return planner.planned_path(nominal, self.coef)


def _hash(doc: dict[str, Any]) -> str:
    body = {k: v for k, v in doc.items() if k != "sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def plans_document(entries: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The plan-file document (with its ``sha256``) of ``entries`` (name -> record)."""
    doc: dict[str, Any] = {
        "format": PLAN_FORMAT,
        "description": "Planned self-motion of the blocking scenarios (leaderboard/planner.py); "
        "replayed by leaderboard.planned:PlannedSelfMotionPolicy.",
        "basis": {
            "offset_axes": {k: list(v) for k, v in planner.OFFSET_AXES.items()},
            "n_control_points": planner.N_COEF,
            "fixed_zero_control_points": 2,
            "spline": "clamped cubic B-spline on [0, duration], uniform interior knots",
            "feedback_gain_per_s": planner.FEEDBACK_GAIN,
            "base_controller": planner.BASE_CONTROLLER,
        },
        "plans": entries,
    }
    doc["sha256"] = _hash(doc)
    return doc


def load_plans(path: str | Path | None = None) -> dict[str, PlanEntry]:
    """Read and verify a plan file (default: the shipped one); name -> :class:`PlanEntry`."""
    p = Path(path) if path is not None else PLAN_FILE
    try:
        size = p.stat().st_size
    except FileNotFoundError:
        raise PlanFileError(f"plan file {p} not found") from None
    if size > MAX_PLAN_FILE_BYTES:
        raise PlanFileError(f"plan file {p} has {size} bytes, more than {MAX_PLAN_FILE_BYTES}")
    try:
        doc = json.loads(p.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PlanFileError(f"plan file {p} is not valid JSON: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != PLAN_FORMAT:
        raise PlanFileError(f"plan file {p} is not a {PLAN_FORMAT} document")
    if doc.get("sha256") != _hash(doc):
        raise PlanFileError(f"plan file {p}: its content does not match its sha256")
    out = {}
    for name, rec in doc.get("plans", {}).items():
        where = f"plan file {p}: plan {name!r}"
        try:
            task = rec["task"]
            axes = planner.OFFSET_AXES[task]
            coef = np.asarray(rec["coef"], dtype=np.float64)
            if coef.shape != (len(axes), planner.N_COEF - 2) or not np.all(np.isfinite(coef)):
                raise ValueError(f"coef must be {len(axes)} x {planner.N_COEF - 2} finite numbers")
            centre = tuple(float(v) for v in rec["obstacle_centre"])
            if len(centre) != 3:
                raise ValueError("obstacle_centre must be 3 numbers (m)")
            raw_traj = rec.get("trajectory")
            traj = None if raw_traj is None else trajectory_from_dict(raw_traj)
            entry = PlanEntry(
                name, task, centre, float(rec["obstacle_radius"]),
                float(rec["tool_length"]), coef, dict(rec), traj,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanFileError(f"{where}: {exc!s}") from None
        out[name] = entry
    return out


class PlannedSelfMotionPolicy:
    """Replays the shipped plan of the scenario it is run on (see the module docstring).

    ``predict(obs, ...) -> (action, None)``; the action is the null-space input divided by
    ``self_motion_scale`` (0.5 rad/s), clipped to [-1, 1].
    """

    def __init__(self, plan_file: str | Path | None = None) -> None:
        self.plans = load_plans(plan_file)
        self._path: NDArray[np.float64] | None = None
        self._entry: PlanEntry | None = None

    def reset(self, seed: int | None = None) -> None:
        """Forget the scenario: the next observation selects the plan again."""
        self._path = None
        self._entry = None

    def find(self, obs: Any) -> PlanEntry | None:
        """The plan of this observation's scenario, or None if no plan (or more than one)
        matches; see :meth:`_select`."""
        hits = self._matches(np.asarray(obs, dtype=np.float64).reshape(-1))
        return hits[0] if len(hits) == 1 else None

    def _select(self, obs: NDArray[np.float64]) -> PlanEntry:
        """The plan of this observation's scenario (ValueError unless exactly one matches)."""
        hits = self._matches(obs)
        if len(hits) != 1:
            raise ValueError(
                f"no unique plan for this observation (obstacle centre block, {obs.shape[0]} "
                f"entries): {len(hits)} plans match; the planned reference only runs on the "
                "blocking scenarios of the plan file"
            )
        return hits[0]

    def _matches(self, obs: NDArray[np.float64]) -> list[PlanEntry]:
        """The plans whose obstacle centre (at t = 0 a moving path's start) and whose
        task's desired pose at the observed time are this observation's: the pose tells
        the task and the tool path apart (two plans may share a centre on different paths
        or tasks)."""
        from puma_gym.envs.observation import (
            ANGLE_SCALE,
            POSITION_SCALE,
            TASK_INDEX,
            ObservationLayout,
        )

        size = obs.shape[0]
        hits = []
        for e in self.plans.values():
            m = task_dim(e.task)
            layouts = {ObservationLayout(m, mv).size: ObservationLayout(m, mv) for mv in (False, True)}
            if size not in layouts:  # the static or the moving layout
                continue
            s = layouts[size].slices()
            centre = obs[s["obstacle_centre"]] * POSITION_SCALE
            if np.max(np.abs(centre - np.asarray(e.obstacle_centre))) >= _MATCH_TOL:
                continue
            traj = e.trajectory if e.trajectory is not None else _thesis_trajectory()
            t = float(obs[s["phase"]][0]) * traj.duration
            scale = np.array([POSITION_SCALE] * 3 + [ANGLE_SCALE] * (m - 3))
            desired = traj.sample(t)[0][TASK_INDEX[e.task]]
            if np.max(np.abs(obs[s["task_desired"]] * scale - desired)) < _MATCH_TOL:
                hits.append(e)
        return hits

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[NDArray[np.float32], None]:
        from puma_gym.envs.puma560_avoid import decode_observation

        obs = np.asarray(obs, dtype=np.float64)
        if self._entry is None or (episode_start is not None and bool(np.any(episode_start))):
            self._entry = self._select(obs)
            self._path = self._entry.path()
        e, path = self._entry, self._path
        assert path is not None
        dec = decode_observation(obs, e.task, planner.STEP_DT * (len(path) - 1))
        k = int(round(float(dec["t"]) / planner.STEP_DT))
        z = planner.null_space_input(path, k, dec["q"], e.task, e.tool_length)
        a = np.clip(z / planner.SELF_MOTION_SCALE, -1.0, 1.0)
        return a.astype(np.float32), None
