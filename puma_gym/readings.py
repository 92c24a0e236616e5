"""Readings of the thesis: named sets of model choices where the thesis text is ambiguous.

The benchmark's default is the physically consistent model (``Reading.named("consistent")``,
bit for bit the behaviour before readings existed). ``Reading.named("thesis")`` switches on
the choices that were tested against the thesis's printed tables (issue 15) and adopted
because they reproduce them; every field can also be switched alone with
``dataclasses.replace`` or ``Reading(...)``. Each field is one hypothesis; its physical
meaning, the experiment and the measured verdict are in docs/REPRODUCTION.md, section
"Readings" (experiment: ``python tools/thesis_readings.py``).

Fields (the first value of each is the consistent one):

* ``payload_jacobian``: ``"geometric"`` (the payload's joint torque is ``-Jv^T (0, 0, -W)``
  with the correctly indexed geometric Jacobian: joint 6 turns about the approach axis, on
  which the tool point lies, so the payload exerts no torque on it) or ``"annex3_indexing"``
  (Annex 3 prints the last Jacobian column as ``z5 x (P6 - P5)``: joint 5's axis and lever.
  Read literally for the payload, joint 6 carries the same payload moment as joint 5, which
  is what every thesis table shows: tau_6 / tau_5 = 0.88-1.14 and tau_6 / W = 0.040-0.052 m
  in all 25 cells). Applies to the plant (both backends) and to the controllers' nominal
  model (the payload is known to them, decision D6), so the law compensates it.
* ``reference_jacobian``: ``"euler_task"`` (J+ of the joint reference, of computed torque
  and of method 3's projector is the exact task Jacobian ``dX/dq`` with Euler-rate rows)
  or ``"geometric_rows"`` (the thesis defines only the geometric base Jacobian 0J6; its rows
  (vx, vy, vz, wx, wy) are used with the tracked (alpha, beta) rates, ch. 1 sec. 4.1 and
  Annex 3 give no Euler-rate conversion). Thesis-mode reference, numpy path only.
* ``method2_gain``: ``"method1_scale"`` (decision D18: the repulsive-torque gains give the
  torque scale of method 1 at the same distance, k2 = 9, k3 = 15 N m rad) or
  ``"below_switching_gain"`` (the gains scaled by one factor so that the open-loop peak of
  the method-2 torque along the thesis path equals the smallest switching gain of the
  thesis's SMC laws, MDI's K = 4 N m: the thesis's tracking is unchanged under method 2,
  which needs avoidance torques the sliding-mode switch dominates).
* ``reference_timing``: ``"same_period"`` (the law at t_k tracks the reference of t_k) or
  ``"one_period_late"`` (it tracks the reference of t_{k-1}: one control period of delay on
  the reference path of a sampled-data loop, e.g. a reference block whose output reaches
  the law through a unit delay; the env still measures the error against the reference of
  t_k). It adds about ``h |Xd_dot|`` to a law's own error, whatever its gains: the thesis's
  high-gain laws share an error level that their gains do not explain (MDI, lambda = 750,
  and MDD2, lambda = 75: e_x 0.092-0.096 mm); CASIF1's smaller e_alpha is the one table
  against it (docs/REPRODUCTION.md, row H6, with the caveats). The stack's reference
  generator is given a :class:`~puma_gym.task.trajectory.DelayedTrajectory`
  (``make_stack(..., control_dt=)``).
* ``solver``: ``"fixed_step"`` (1 kHz control, RK4 / MuJoCo step, boundary-layer
  switching D11) or ``"variable_step"`` (the thesis's continuous-time simulation: the laws
  evaluated inside a variable-step solver with ``sign()``; only in
  ``tools/thesis_solver.py``, not in the env: ``make_stack`` / ``make_plant`` raise
  ValueError rather than ignore it).
* ``trajectory_extent``: ``"calibrated"`` (the shipped reconstruction, appendix D) or
  ``"figure_2_4"`` (the path stretched to Fig. 2.4's box, ``task.trajectory.stretch_to_box``;
  experiment only, ``tools/thesis_readings.py --extent``: refused like ``solver``).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, Literal

__all__ = ["READING_NAMES", "Reading", "coerce_reading", "method2_gain_scale"]

PayloadJacobian = Literal["geometric", "annex3_indexing"]
ReferenceJacobian = Literal["euler_task", "geometric_rows"]
Method2Gain = Literal["method1_scale", "below_switching_gain"]
ReferenceTiming = Literal["same_period", "one_period_late"]
Solver = Literal["fixed_step", "variable_step"]
TrajectoryExtent = Literal["calibrated", "figure_2_4"]

_CHOICES: dict[str, tuple[str, ...]] = {
    "payload_jacobian": ("geometric", "annex3_indexing"),
    "reference_jacobian": ("euler_task", "geometric_rows"),
    "method2_gain": ("method1_scale", "below_switching_gain"),
    "reference_timing": ("same_period", "one_period_late"),
    "solver": ("fixed_step", "variable_step"),
    "trajectory_extent": ("calibrated", "figure_2_4"),
}

_KERNEL_FIELDS = frozenset({"payload_jacobian", "method2_gain", "reference_timing"})
"""The fields whose non-consistent value the compiled stack implements (Reading.has_kernel)."""

READING_NAMES = ("consistent", "thesis")
"""Named readings accepted by :meth:`Reading.named` (and by ``reading=`` keywords)."""

METHOD2_SWITCHING_GAIN = 4.0
"""N m: the smallest joint 1-3 switching gain of the thesis's SMC laws (MDI1/MDI2, K = 4 N m),
the target of the ``method2_gain="below_switching_gain"`` calibration."""


@dataclass(frozen=True)
class Reading:
    """One set of answers to the thesis's ambiguities (see the module docstring)."""

    name: str = "custom"
    payload_jacobian: PayloadJacobian = "geometric"
    reference_jacobian: ReferenceJacobian = "euler_task"
    method2_gain: Method2Gain = "method1_scale"
    reference_timing: ReferenceTiming = "same_period"
    solver: Solver = "fixed_step"
    trajectory_extent: TrajectoryExtent = "calibrated"

    def __post_init__(self) -> None:
        if not isinstance(self.name, str):
            raise ValueError(f"Reading.name must be a string, got {self.name!r}")
        for field, allowed in _CHOICES.items():
            value = getattr(self, field)
            if value not in allowed:
                raise ValueError(f"Reading.{field} must be one of {list(allowed)}, got {value!r}")

    @classmethod
    def named(cls, name: str) -> Reading:
        """``"consistent"`` (the default model) or ``"thesis"`` (the adopted switches)."""
        if name == "consistent":
            return cls(name="consistent")
        if name == "thesis":
            # only the switches whose experiment reproduced the thesis (docs/REPRODUCTION.md,
            # "Readings"); the refuted ones stay at their consistent value
            return cls(
                name="thesis",
                payload_jacobian="annex3_indexing",
                method2_gain="below_switching_gain",
                reference_timing="one_period_late",
            )
        raise ValueError(f"reading must be one of {list(READING_NAMES)} or a Reading, got {name!r}")

    @property
    def is_consistent(self) -> bool:
        """True if every field has its consistent (default) value."""
        return all(getattr(self, f) == _CHOICES[f][0] for f in _CHOICES)

    @property
    def has_kernel(self) -> bool:
        """True if the compiled control stack (:mod:`puma_gym.fast`) implements this
        reading: it differs from the consistent one at most in ``payload_jacobian`` (a flag
        of the packed nominal model), ``method2_gain`` (a gain given to the avoidance at
        construction) and ``reference_timing`` (a delayed trajectory given to the reference
        generator, which the compiled reference samples through Python). ``reference_jacobian="geometric_rows"`` has the numpy path only."""
        return set(self.differences()) <= _KERNEL_FIELDS

    def check_runtime(self, where: str) -> Reading:
        """Raise ValueError if a field that exists only as an offline experiment is set
        (``solver="variable_step"``: ``tools/thesis_solver.py``; ``trajectory_extent=
        "figure_2_4"``: ``tools/thesis_readings.py --extent``), naming ``where``; else self."""
        offline = {
            f: getattr(self, f)
            for f in ("solver", "trajectory_extent")
            if getattr(self, f) != _CHOICES[f][0]
        }
        if offline:
            raise ValueError(
                f"{where}: Reading fields {offline} are offline experiments (tools/thesis_solver.py, "
                "tools/thesis_readings.py), not available here"
            )
        return self

    def differences(self) -> dict[str, Any]:
        """The fields that differ from the consistent reading."""
        return {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if f.name in _CHOICES and getattr(self, f.name) != _CHOICES[f.name][0]
        }


def coerce_reading(reading: Reading | str | None) -> Reading:
    """A :class:`Reading` from a name, a Reading, or None (= ``"consistent"``)."""
    if reading is None:
        return Reading.named("consistent")
    if isinstance(reading, Reading):
        return reading
    if isinstance(reading, str):
        return Reading.named(reading)
    raise ValueError(f"reading must be one of {list(READING_NAMES)} or a Reading, got {reading!r}")


METHOD2_OPEN_LOOP_PEAK = 115.14
"""N m: the largest |tau_s| of method 2 (consistent reading, gains ``TORQUE_GAIN``) along the
thesis reference path q_d(t) without avoidance, sampled every 10 ms
(``python tools/thesis_readings.py --method2-peak``; pinned by tests/readings)."""


def method2_gain_scale(reading: Reading) -> dict[int, float]:
    """Method 2's per-link gains (N m rad) under ``reading.method2_gain``.

    ``"method1_scale"``: ``repulsive_torques.TORQUE_GAIN`` (D18). ``"below_switching_gain"``:
    the same gains times ``METHOD2_SWITCHING_GAIN / METHOD2_OPEN_LOOP_PEAK`` (one factor for
    both links, so the open-loop peak equals MDI's switching gain K = 4 N m).
    """
    from puma_gym.avoidance.repulsive_torques import TORQUE_GAIN

    if reading.method2_gain == "method1_scale":
        return dict(TORQUE_GAIN)
    factor = METHOD2_SWITCHING_GAIN / METHOD2_OPEN_LOOP_PEAK
    return {link: k * factor for link, k in TORQUE_GAIN.items()}
