"""Per-episode metrics of the thesis tables, computed from the env's per-step ``info`` only.

Usage::

    rec = EpisodeRecorder(task="thesis")
    obs, info = env.reset(seed=0)
    rec.add(info)                      # the reset info is the t = 0 sample
    while not done:
        obs, r, term, trunc, info = env.step(action)
        rec.add(info)
    metrics = rec.summary()            # dict of floats: the table quantities
    traces = rec.traces()              # pandas.DataFrame: t, D2, D3, errors, torques

Quantities (units in the key names): maximum absolute tracking error per task axis
(``max_e_x_mm``... in mm, angles in degrees, as the thesis tables), RMS errors, maximum
absolute torque per joint (N m) and its ratio to the limit, the saturation count, a
chattering figure (mean |delta tau| per inner step, N m), minimum D2, D3 and clearance (m),
time with D2 or D3 below the influence distance (s), control energy (integral of
|tau|^2 dt, N^2 m^2 s), and whether the episode collided or diverged.

With ``action_repeat > 1`` the maxima and minima use the env's inner-step extrema
(``info["inner_*"]``), so they are exact over every plant step, not only over env steps.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from puma_gym.robot.kinematics import TASKS
from puma_gym.robot.params import INFLUENCE_DISTANCE, TORQUE_LIMITS

__all__ = [
    "BatchEpisodeRecorder",
    "ERROR_COLUMNS",
    "EpisodeRecorder",
    "TASK_AXES",
    "TORQUE_COLUMNS",
    "summarize_columns",
    "summarize_episode",
    "traces_from_columns",
]

TASK_AXES: dict[str, tuple[str, ...]] = {
    "thesis": ("x", "y", "z", "alpha", "beta"),
    "vertical_free": ("x", "y", "z", "beta", "gamma"),
    "position": ("x", "y", "z"),
}
"""Names of the task-error components of each task, in ``info["task_error"]`` order."""
assert tuple(TASK_AXES) == TASKS, "TASK_AXES must cover kinematics.TASKS, in order"

ERROR_COLUMNS = ("max_e_x_mm", "max_e_y_mm", "max_e_z_mm", "max_e_alpha_deg", "max_e_beta_deg")
TORQUE_COLUMNS = tuple(f"max_tau_{j}" for j in range(1, 7))


def _error_unit(axis: str) -> tuple[str, float]:
    return ("mm", 1.0e3) if axis in ("x", "y", "z") else ("deg", float(np.degrees(1.0)))


_FIELDS = (
    "t", "task_error", "tau", "D2", "D3", "clearance", "cost", "max_abs_tau", "max_abs_err",
    "min_D2", "min_D3", "min_clearance", "abs_dtau_sum", "inner_steps", "saturated",
    "termination",
)
"""The fields of one recorded sample (:func:`_sample`), the columns :func:`summarize_columns`
reads."""


def _sample(info: Mapping[str, Any]) -> dict[str, Any]:
    """One step's recorded fields from an env ``info`` (the single env's scalars and (6,) /
    (m,) arrays, or the batched env's (N,) / (N, 6) / (N, m) arrays: the same expressions
    apply entry by entry). The one place that says which info key feeds which field and
    what stands in for a key the env did not give."""
    tau = np.asarray(info["tau"], dtype=np.float64)
    err = np.asarray(info["task_error"], dtype=np.float64)
    sat = np.asarray(info.get("saturated", np.zeros(tau.shape, dtype=bool)))
    return {
        "t": np.asarray(info["t"], dtype=np.float64).copy(),
        "task_error": err.copy(),
        "tau": tau.copy(),
        "D2": np.asarray(info["D2"], dtype=np.float64).copy(),
        "D3": np.asarray(info["D3"], dtype=np.float64).copy(),
        "clearance": np.asarray(info["clearance"], dtype=np.float64).copy(),
        "cost": np.asarray(info.get("cost", 0.0), dtype=np.float64).copy(),
        "max_abs_tau": np.asarray(info.get("inner_max_abs_tau", np.abs(tau)), dtype=np.float64).copy(),
        "max_abs_err": np.asarray(
            info.get("inner_max_abs_task_error", np.abs(err)), dtype=np.float64
        ).copy(),
        "min_D2": np.asarray(info.get("inner_min_D2", info["D2"]), dtype=np.float64).copy(),
        "min_D3": np.asarray(info.get("inner_min_D3", info["D3"]), dtype=np.float64).copy(),
        "min_clearance": np.asarray(
            info.get("inner_min_clearance", info["clearance"]), dtype=np.float64
        ).copy(),
        "abs_dtau_sum": np.asarray(
            info.get("inner_abs_dtau_sum", np.zeros(tau.shape)), dtype=np.float64
        ).copy(),
        "inner_steps": np.asarray(info.get("inner_steps", 1), dtype=np.int64).copy(),
        "saturated": np.sum(sat, axis=-1, dtype=np.int64),
        "termination": np.asarray(info.get("termination"), dtype=object).copy(),
    }


def _stack_samples(samples: Sequence[Mapping[str, Any]]) -> dict[str, np.ndarray]:
    """Recorded samples as arrays over the steps (field -> (T, ...)); the one place both
    recorders and :func:`summarize_episode` turn samples into columns."""
    if not samples:
        raise ValueError("summarize_episode needs at least one recorded step")
    return {f: np.stack([s[f] for s in samples]) for f in _FIELDS}


class EpisodeRecorder:
    """Accumulates per-step ``info`` dicts of one episode and summarises them."""

    def __init__(self, task: str = "thesis", influence_distance: float | None = None) -> None:
        self.task, self.axes, self.d0 = _task_axes(task, influence_distance)
        self._rows: list[dict[str, Any]] = []

    def add(self, info: Mapping[str, Any]) -> None:
        """Record one step's ``info`` (the reset info included, as t = 0)."""
        self._rows.append(_sample(info))

    def __len__(self) -> int:
        return len(self._rows)

    def columns(self) -> dict[str, np.ndarray]:
        """The recorded samples as arrays over the steps (field -> (T, ...))."""
        return _stack_samples(self._rows)

    def summary(self) -> dict[str, float]:
        """The table quantities of the episode (see the module docstring)."""
        return summarize_columns(self.columns(), self.axes, self.d0)

    def traces(self) -> pd.DataFrame:
        """Per-step traces: t, D2, D3, clearance, each error component (mm/deg), each torque."""
        return traces_from_columns(self.columns(), self.axes)


class BatchEpisodeRecorder:
    """:class:`EpisodeRecorder` for the N episodes of a batched env at once: one ``add`` per
    step records the (N, ...) info arrays of the envs still running (``active``), and
    ``summary(i)`` / ``traces(i)`` give env i's episode, the same numbers as an
    EpisodeRecorder fed with env i's info of each of its steps. Costs O(fields) Python per
    step instead of O(N x fields)."""

    def __init__(
        self, n: int, task: str = "thesis", influence_distance: float | None = None
    ) -> None:
        if int(n) < 1:
            raise ValueError(f"n (number of envs) must be >= 1, got {n}")
        self.n = int(n)
        self.task, self.axes, self.d0 = _task_axes(task, influence_distance)
        self._steps: list[dict[str, Any]] = []
        self._count = np.zeros(self.n, dtype=np.int64)
        self._stacked: dict[str, np.ndarray] | None = None

    def add(self, info: Mapping[str, Any], active: np.ndarray | None = None) -> None:
        """Record this step's batched ``info`` for the envs where ``active`` (bool (N,);
        default all). An env's samples must be a run of steps: once it is left out, it
        cannot be recorded again (its episode has ended)."""
        act = np.ones(self.n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        if act.shape != (self.n,):
            raise ValueError(f"active must be a bool array of shape ({self.n},), got {act.shape}")
        k = len(self._steps)
        if np.any(act & (self._count != k)):
            raise ValueError("an env left out of an earlier step cannot be recorded again")
        self._steps.append(_sample(info))
        self._count[act] += 1
        self._stacked = None

    def add_per_env(self, infos: Sequence[Mapping[str, Any]]) -> None:
        """Record one step of every env where env i's sample is row i of ``infos[i]`` (e.g.
        the reset infos of envs reset one at a time with a ``reset_mask``)."""
        if len(infos) != self.n:
            raise ValueError(f"add_per_env needs {self.n} infos (one per env), got {len(infos)}")
        if len(self._steps) != 0:
            raise ValueError("add_per_env records the first step only")
        rows = [_sample(info) for info in infos]
        self._steps.append({f: np.stack([r[f][i] for i, r in enumerate(rows)]) for f in _FIELDS})
        self._count += 1
        self._stacked = None

    def __len__(self) -> int:
        return len(self._steps)

    def columns(self, i: int) -> dict[str, np.ndarray]:
        """Env ``i``'s recorded samples as arrays over its steps (field -> (T_i, ...))."""
        if not 0 <= int(i) < self.n:
            raise ValueError(f"env index must be in [0, {self.n}), got {i}")
        k = int(self._count[i])
        if k == 0:
            raise ValueError("summarize_episode needs at least one recorded step")
        if self._stacked is None:
            self._stacked = _stack_samples(self._steps)
        return {f: np.ascontiguousarray(v[:k, i]) for f, v in self._stacked.items()}

    def summary(self, i: int) -> dict[str, float]:
        """Env ``i``'s table quantities (as :meth:`EpisodeRecorder.summary`)."""
        return summarize_columns(self.columns(i), self.axes, self.d0)

    def traces(self, i: int) -> pd.DataFrame:
        """Env ``i``'s per-step traces (as :meth:`EpisodeRecorder.traces`)."""
        return traces_from_columns(self.columns(i), self.axes)


def _task_axes(task: str, influence_distance: float | None) -> tuple[str, tuple[str, ...], float]:
    if task not in TASK_AXES:
        raise ValueError(f"task must be one of {sorted(TASK_AXES)}, got {task!r}")
    d0 = float(influence_distance if influence_distance is not None else INFLUENCE_DISTANCE[2])
    return task, TASK_AXES[task], d0


def traces_from_columns(cols: Mapping[str, np.ndarray], axes: tuple[str, ...]) -> pd.DataFrame:
    """Per-step traces of recorded columns: t, each error component (mm/deg), each torque,
    D2, D3, clearance."""
    n = len(cols["t"])
    data: dict[str, Any] = {"t": cols["t"].tolist()}
    errs = cols["task_error"].reshape(n, -1)
    for k, axis in enumerate(axes):
        unit, scale = _error_unit(axis)
        data[f"e_{axis}_{unit}"] = errs[:, k] * scale
    taus = cols["tau"].reshape(n, 6)
    for j in range(6):
        data[f"tau_{j + 1}"] = taus[:, j]
    for key in ("D2", "D3", "clearance"):
        data[key] = cols[key].tolist()
    return pd.DataFrame(data)


def summarize_episode(
    rows: list[dict[str, Any]], axes: tuple[str, ...], d0: float
) -> dict[str, float]:
    """Summarise recorded samples (dicts of the :data:`_FIELDS`, one per step)."""
    return summarize_columns(_stack_samples(rows), axes, d0)


def summarize_columns(
    cols: Mapping[str, np.ndarray], axes: tuple[str, ...], d0: float
) -> dict[str, float]:
    """Summarise recorded columns (field -> array over the T >= 1 steps; see the module
    docstring for the quantities). The minima and maxima of scalar fields use Python's
    ``min``/``max`` over the steps in order (NaN handling as before: a NaN sample is kept
    only where Python's comparison keeps it)."""
    n = len(cols["t"])
    if n == 0:
        raise ValueError("summarize_episode needs at least one recorded step")
    out: dict[str, float] = {}
    max_err = np.max(cols["max_abs_err"], axis=0)
    errs = cols["task_error"]
    for k, axis in enumerate(axes):
        unit, scale = _error_unit(axis)
        out[f"max_e_{axis}_{unit}"] = float(max_err[k] * scale)
        out[f"rms_e_{axis}_{unit}"] = float(np.sqrt(np.mean(errs[:, k] ** 2)) * scale)
    for col in ERROR_COLUMNS:  # thesis table columns always exist (NaN if not in the task)
        out.setdefault(col, float("nan"))
    max_tau = np.max(cols["max_abs_tau"], axis=0)
    for j in range(6):
        out[f"max_tau_{j + 1}"] = float(max_tau[j])
        out[f"max_tau_{j + 1}_ratio"] = float(max_tau[j] / TORQUE_LIMITS[j])
    steps = sum(cols["inner_steps"][1:].tolist()) or 1
    dtau = (
        np.sum(cols["abs_dtau_sum"][1:].reshape(-1, 6), axis=0) if n > 1 else np.zeros(6)
    )
    out["chattering_Nm_per_step"] = float(np.mean(dtau) / steps)
    out["saturation_count"] = float(sum(cols["saturated"][1:].tolist()))
    out["min_D2_m"] = float(min(cols["min_D2"].tolist()))
    out["min_D3_m"] = float(min(cols["min_D3"].tolist()))
    out["min_clearance_m"] = float(min(cols["min_clearance"].tolist()))
    t = np.asarray(cols["t"], dtype=np.float64)
    dt = np.diff(t, prepend=t[0])
    below = np.array(
        [min(a, b) < d0 for a, b in zip(cols["D2"].tolist(), cols["D3"].tolist(), strict=True)]
    )
    out["time_below_D0_s"] = float(np.sum(dt[below]))
    tau = cols["tau"]
    out["control_energy"] = float(np.sum(np.sum(tau**2, axis=1) * dt))
    out["max_cost"] = float(max(cols["cost"].tolist()))
    out["duration_s"] = float(t[-1])
    term = cols["termination"][-1]
    out["collided"] = float(term == "collision")
    out["diverged"] = float(term == "diverged")
    out["tracking_failed"] = float(term == "tracking")
    return out
