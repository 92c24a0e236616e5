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

from typing import Any

import numpy as np
import pandas as pd

from puma_gym.robot.kinematics import TASKS
from puma_gym.robot.params import INFLUENCE_DISTANCE, TORQUE_LIMITS

__all__ = ["EpisodeRecorder", "TASK_AXES", "ERROR_COLUMNS", "TORQUE_COLUMNS", "summarize_episode"]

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


class EpisodeRecorder:
    """Accumulates per-step ``info`` dicts of one episode and summarises them."""

    def __init__(self, task: str = "thesis", influence_distance: float | None = None) -> None:
        if task not in TASK_AXES:
            raise ValueError(f"task must be one of {sorted(TASK_AXES)}, got {task!r}")
        self.task = task
        self.axes = TASK_AXES[task]
        self.d0 = float(
            influence_distance if influence_distance is not None else INFLUENCE_DISTANCE[2]
        )
        self._rows: list[dict[str, Any]] = []

    def add(self, info: dict[str, Any]) -> None:
        """Record one step's ``info`` (the reset info included, as t = 0)."""
        self._rows.append(
            {
                "t": float(info["t"]),
                "task_error": np.asarray(info["task_error"], dtype=np.float64).copy(),
                "tau": np.asarray(info["tau"], dtype=np.float64).copy(),
                "D2": float(info["D2"]),
                "D3": float(info["D3"]),
                "clearance": float(info["clearance"]),
                "cost": float(info.get("cost", 0.0)),
                "max_abs_tau": np.asarray(
                    info.get("inner_max_abs_tau", np.abs(info["tau"])), dtype=np.float64
                ),
                "max_abs_err": np.asarray(
                    info.get("inner_max_abs_task_error", np.abs(info["task_error"])),
                    dtype=np.float64,
                ),
                "min_D2": float(info.get("inner_min_D2", info["D2"])),
                "min_D3": float(info.get("inner_min_D3", info["D3"])),
                "min_clearance": float(info.get("inner_min_clearance", info["clearance"])),
                "abs_dtau_sum": np.asarray(
                    info.get("inner_abs_dtau_sum", np.zeros(6)), dtype=np.float64
                ),
                "inner_steps": int(info.get("inner_steps", 1)),
                "saturated": int(np.sum(info.get("saturated", np.zeros(6, dtype=bool)))),
                "termination": info.get("termination"),
            }
        )

    def __len__(self) -> int:
        return len(self._rows)

    def summary(self) -> dict[str, float]:
        """The table quantities of the episode (see the module docstring)."""
        return summarize_episode(self._rows, self.axes, self.d0)

    def traces(self) -> pd.DataFrame:
        """Per-step traces: t, D2, D3, clearance, each error component (mm/deg), each torque."""
        data: dict[str, Any] = {"t": [r["t"] for r in self._rows]}
        errs = np.array([r["task_error"] for r in self._rows]).reshape(len(self._rows), -1)
        for k, axis in enumerate(self.axes):
            unit, scale = _error_unit(axis)
            data[f"e_{axis}_{unit}"] = errs[:, k] * scale
        taus = np.array([r["tau"] for r in self._rows]).reshape(len(self._rows), 6)
        for j in range(6):
            data[f"tau_{j + 1}"] = taus[:, j]
        for key in ("D2", "D3", "clearance"):
            data[key] = [r[key] for r in self._rows]
        return pd.DataFrame(data)


def summarize_episode(
    rows: list[dict[str, Any]], axes: tuple[str, ...], d0: float
) -> dict[str, float]:
    """Summarise recorded rows (see :class:`EpisodeRecorder`)."""
    if not rows:
        raise ValueError("summarize_episode needs at least one recorded step")
    out: dict[str, float] = {}
    max_err = np.max(np.array([r["max_abs_err"] for r in rows]), axis=0)
    errs = np.array([r["task_error"] for r in rows])
    for k, axis in enumerate(axes):
        unit, scale = _error_unit(axis)
        out[f"max_e_{axis}_{unit}"] = float(max_err[k] * scale)
        out[f"rms_e_{axis}_{unit}"] = float(np.sqrt(np.mean(errs[:, k] ** 2)) * scale)
    for col in ERROR_COLUMNS:  # thesis table columns always exist (NaN if not in the task)
        out.setdefault(col, float("nan"))
    max_tau = np.max(np.array([r["max_abs_tau"] for r in rows]), axis=0)
    for j in range(6):
        out[f"max_tau_{j + 1}"] = float(max_tau[j])
        out[f"max_tau_{j + 1}_ratio"] = float(max_tau[j] / TORQUE_LIMITS[j])
    steps = sum(r["inner_steps"] for r in rows[1:]) or 1
    dtau = (
        np.sum(np.array([r["abs_dtau_sum"] for r in rows[1:]]).reshape(-1, 6), axis=0)
        if len(rows) > 1
        else np.zeros(6)
    )
    out["chattering_Nm_per_step"] = float(np.mean(dtau) / steps)
    out["saturation_count"] = float(sum(r["saturated"] for r in rows[1:]))
    out["min_D2_m"] = float(min(r["min_D2"] for r in rows))
    out["min_D3_m"] = float(min(r["min_D3"] for r in rows))
    out["min_clearance_m"] = float(min(r["min_clearance"] for r in rows))
    t = np.array([r["t"] for r in rows])
    dt = np.diff(t, prepend=t[0])
    below = np.array([min(r["D2"], r["D3"]) < d0 for r in rows])
    out["time_below_D0_s"] = float(np.sum(dt[below]))
    tau = np.array([r["tau"] for r in rows])
    out["control_energy"] = float(np.sum(np.sum(tau**2, axis=1) * dt))
    out["max_cost"] = float(max(r["cost"] for r in rows))
    out["duration_s"] = float(t[-1])
    term = rows[-1]["termination"]
    out["collided"] = float(term == "collision")
    out["diverged"] = float(term == "diverged")
    out["tracking_failed"] = float(term == "tracking")
    return out
