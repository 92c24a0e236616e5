"""Desired task trajectory of the tool: the reconstructed thesis trajectory and a file loader.

The thesis (chapter 2 section 4, Fig. 2.4-2.5) shows its desired trajectory only as
figures: an open smooth 3-D tool path inside x in [-0.4, 0.3], y in [-0.4, -0.15],
z in [-0.1, 0.6] m (base frame) run in about 8 s, and "bang-bang" profiles of the ZYZ
angles alpha and beta between two values each. The numbers are not printed, so the
project's trajectory is a reconstruction (SPEC section 4, **decide**), calibrated by
``tools/calibrate_trajectory.py`` and stored as data in
``puma_gym/data/thesis_trajectory.json`` (see docs/notes/trajectory_calibration.md).

Representation
--------------
A trajectory is ``X(t) = (x, y, z, alpha, beta, gamma)`` (m, m, m, rad, rad, rad) over
``[0, duration]`` s. The thesis task uses the first five; ``gamma`` (roll about the
approach vector) is provided for task variants that constrain it (``"vertical_free"``) and
to complete the tool pose for the inverse kinematics.

Each coordinate is given by knots ``(t_k, value_k)``; the position coordinates share one
list of knot times (waypoints). Between its first and last knot a coordinate follows the
*clamped quintic spline* through its knots: piecewise quintic in time, continuous to the
4th derivative at interior knots, with zero velocity and acceleration at the first and
last knot. It is the minimum-jerk interpolant (it minimises the integral of the squared
third derivative among all interpolants with those end conditions). Before its first knot
and after its last one the coordinate holds its end value. So every coordinate is C2 in
time on the whole line (jerk may jump at the first/last knot), starts and ends at rest,
and the whole trajectory holds its final value after ``duration``.

A coordinate with two knots is the minimum-jerk step ``v0 + (v1 - v0) s(tau)``,
``s = 10 tau^3 - 15 tau^4 + 6 tau^5``: its acceleration is one positive lobe then one
negative lobe, the C2 version of the thesis's bang-bang (acceleration) profile, which as a
strict bang-bang would have discontinuous acceleration. A coordinate with one knot is
constant.

File format (JSON, ``format_version`` 1)
----------------------------------------
::

    {
      "format": "puma_gym.trajectory",            # required, exactly this string
      "format_version": 1,                          # required
      "units": {"time": "s", "position": "m", "angle": "rad"},   # required; angle may be "deg"
      "duration": 8.0,                              # s, in (0, MAX_DURATION]
      "position": {"t": [t0, ...], "xyz": [[x, y, z], ...]},      # >= 1 waypoint
      "alpha": {"t": [...], "value": [...]},        # >= 1 knot each
      "beta":  {"t": [...], "value": [...]},
      "gamma": {"t": [...], "value": [...]},
      "description": "...",                         # optional, free text
      "ik_branch": "ldn",                           # optional, IK branch code (see ik.IKBranch)
      "provenance": {...}                           # optional, free JSON (not interpreted)
    }

Knot times are in ``[0, duration]`` and strictly increasing per coordinate, at least
:data:`MIN_KNOT_SPACING` (1 us) apart; ``duration`` is at most :data:`MAX_DURATION` (1 h);
values are finite numbers (not booleans, not quoted numbers); angles are continuous
values (not wrapped: a profile from 3 to 3.5 rad is written as such, not wrapped to
(-pi, pi]). At most :data:`MAX_KNOTS` knots per coordinate. Any violation raises
ValueError naming the offending field. Files are written
with angles in rad.

Speed: :meth:`Trajectory.sample` is called at 1 kHz by the environment; it does one
bisection and one (3 x 6) @ (6 x 6) product (a few microseconds).
"""

from __future__ import annotations

import bisect
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cache, lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.params import (
    DEFAULT_TOOL_LENGTH,
    MDH_A_PREV,
    MDH_D,
    TORQUE_LIMITS,
    validate_tool_length,
)
from puma_gym.userfiles import read_user_json

__all__ = [
    "DelayedTrajectory",
    "FORMAT",
    "FORMAT_VERSION",
    "COORDINATES",
    "MAX_KNOTS",
    "MAX_DURATION",
    "MIN_KNOT_SPACING",
    "MAX_FILE_BYTES",
    "THESIS_TRAJECTORY_FILE",
    "WRIST_MARGIN",
    "ELBOW_MARGIN",
    "SHOULDER_MARGIN",
    "EULER_MARGIN",
    "NOMINAL_JOINT_LIMITS",
    "MAX_JOINT_STEP",
    "Trajectory",
    "JointPath",
    "ReachabilityReport",
    "thesis_trajectory",
    "load_trajectory",
    "trajectory_from_dict",
    "singularity_margins",
    "joint_path",
    "check_reachable",
    "segment_distance",
]

FORMAT: Final[str] = "puma_gym.trajectory"
"""Value of the ``"format"`` field of a trajectory file."""
FORMAT_VERSION: Final[int] = 1
"""Supported ``"format_version"``."""
COORDINATES: Final[tuple[str, ...]] = ("x", "y", "z", "alpha", "beta", "gamma")
"""Order of the coordinates in X (m, m, m, rad, rad, rad)."""
MAX_KNOTS: Final[int] = 1000
"""Maximum knots per coordinate (the spline system is solved densely at load time)."""
MAX_DURATION: Final[float] = 3600.0
"""Maximum ``duration`` (s). The reachability check samples the whole trajectory (every
0.01-0.02 s), so a duration like 1e12 s would not fit in memory; an hour is far beyond
any episode (the thesis trajectory lasts 8 s)."""
MIN_KNOT_SPACING: Final[float] = 1.0e-6
"""Minimum time (s) between two knots of a coordinate. The quintic spline divides by the
knot interval to the fifth power; knots closer than this make it overflow (1e-70 s
apart: division by zero and NaN samples). 1 us is a thousandth of the default 1 ms
control step."""
MAX_FILE_BYTES: Final[int] = 4 * 1024 * 1024
"""Largest trajectory file read (bytes), checked before it is read (``puma_gym.userfiles``):
:data:`MAX_KNOTS` knots of all six coordinates, written with ``indent``, take under 1 MB."""
THESIS_TRAJECTORY_FILE: Final[str] = "thesis_trajectory.json"
"""Name of the reconstructed thesis trajectory in package ``puma_gym.data``."""

_ANGLE_UNITS: Final[dict[str, float]] = {"rad": 1.0, "deg": math.pi / 180.0}
_UNITS_REQUIRED: Final[dict[str, tuple[str, ...]]] = {
    "time": ("s",),
    "position": ("m",),
    "angle": tuple(_ANGLE_UNITS),
}
_TOP_REQUIRED: Final[tuple[str, ...]] = (
    "format",
    "format_version",
    "units",
    "duration",
    "position",
    "alpha",
    "beta",
    "gamma",
)
_TOP_OPTIONAL: Final[tuple[str, ...]] = ("description", "ik_branch", "provenance")
_ANGLES: Final[tuple[str, ...]] = ("alpha", "beta", "gamma")

# --- Reachability margins (SPEC section 4 criterion 1; docs/notes/trajectory_calibration.md)
WRIST_MARGIN: Final[float] = 0.2
"""Minimum |sin q5| along a reachable trajectory (wrist singularity at sin q5 = 0)."""
ELBOW_MARGIN: Final[float] = 0.2
"""Minimum |cos(q3 + psi)| (psi = atan2(a3, d4)): the elbow is stretched or folded (workspace
boundary, elbow singularity) at cos(q3 + psi) = 0; the value is |sin| of the angle between
the upper arm O2->O3 and the forearm O3->O4 in the arm plane."""
SHOULDER_MARGIN: Final[float] = 0.05
"""Minimum |K| (m), the wrist centre's reach along x1 in the arm plane: the shoulder
singularity (the two shoulder branches meet) is K = 0, the wrist centre on the vertical
cylinder of radius d2 + d3 about axis 1."""
EULER_MARGIN: Final[float] = 0.2
"""Minimum |sin beta_d|: the ZYZ Euler-rate matrix, hence the thesis task Jacobian, is
singular at sin(beta) = 0 (alpha undefined)."""
NOMINAL_JOINT_LIMITS: Final[NDArray[np.float64]] = np.radians(
    [
        [-160.0, 160.0],
        [-45.0, 225.0],
        [-225.0, 45.0],
        [-110.0, 170.0],
        [-100.0, 100.0],
        [-266.0, 266.0],
    ]
)
"""Nominal PUMA 560 joint ranges (rad), shape (6, 2), for these MDH frames: Corke's toolbox
ranges, as used with exactly this MDH table in MathWorks' puma560MDH model. Not in the
thesis (optional in :func:`check_reachable`). The q5 range (wrist bend from straight,
+-100 deg) does not depend on the angle convention; the others assume that the MDH zero
is the robot's zero."""
NOMINAL_JOINT_LIMITS.setflags(write=False)
MAX_JOINT_STEP: Final[float] = 0.1
"""Largest joint change (rad) accepted between consecutive samples of the reachability
check (a larger one is a branch jump or an IK discontinuity)."""


# =========================================================================================
# Clamped quintic spline
# =========================================================================================


def _quintic_segment(
    y0: NDArray[np.float64],
    v0: NDArray[np.float64],
    a0: NDArray[np.float64],
    y1: NDArray[np.float64],
    v1: NDArray[np.float64],
    a1: NDArray[np.float64],
    h: float,
) -> NDArray[np.float64]:
    """Coefficients (6, d) in powers of tau in [0, h] of the quintic Hermite segment."""
    dy = y1 - y0
    c3 = (20.0 * dy - (8.0 * v1 + 12.0 * v0) * h - (3.0 * a0 - a1) * h * h) / (2.0 * h**3)
    c4 = (-30.0 * dy + (14.0 * v1 + 16.0 * v0) * h + (3.0 * a0 - 2.0 * a1) * h * h) / (2.0 * h**4)
    c5 = (12.0 * dy - 6.0 * (v1 + v0) * h - (a0 - a1) * h * h) / (2.0 * h**5)
    return np.stack([y0, v0, 0.5 * a0, c3, c4, c5])


def _clamped_quintic_spline(
    times: NDArray[np.float64], values: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Segment coefficients (n-1, 6, d) of the clamped C4 quintic spline through the knots.

    ``times`` (n,) strictly increasing, ``values`` (n, d), n >= 2. End conditions: zero
    velocity and acceleration at both ends. Unknowns are the velocities and accelerations
    at the interior knots; equations are continuity of the 3rd and 4th derivatives there
    (formulas of the quintic Hermite segment, derived symbolically).
    """
    n, d = values.shape
    h = np.diff(times)
    vel = np.zeros((n, d))
    acc = np.zeros((n, d))
    m = n - 2
    if m > 0:
        # Unknown vector u = (v_1, a_1, ..., v_m, a_m); row pairs per interior knot k.
        A = np.zeros((2 * m, 2 * m))
        rhs = np.zeros((2 * m, d))
        for k in range(1, n - 1):
            hl, hr = h[k - 1], h[k]
            row_j, row_s = 2 * (k - 1), 2 * (k - 1) + 1
            # jerk at the end of the left segment (knots k-1, k) minus jerk at the start of
            # the right segment (knots k, k+1) = 0, as linear forms in (y, v, a).
            jl = {  # left segment end: -3a0/h + 9a1/h - 24v0/h^2 - 36v1/h^2 + 60(y1-y0)/h^3
                ("v", k - 1): -24.0 / hl**2,
                ("a", k - 1): -3.0 / hl,
                ("v", k): -36.0 / hl**2,
                ("a", k): 9.0 / hl,
            }
            jr = {  # right segment start: -9a0/h + 3a1/h - 36v0/h^2 - 24v1/h^2 + 60(y1-y0)/h^3
                ("v", k): -36.0 / hr**2,
                ("a", k): -9.0 / hr,
                ("v", k + 1): -24.0 / hr**2,
                ("a", k + 1): 3.0 / hr,
            }
            sl = {  # left end: -24a0/h^2 + 36a1/h^2 - 168v0/h^3 - 192v1/h^3 + 360(y1-y0)/h^4
                ("v", k - 1): -168.0 / hl**3,
                ("a", k - 1): -24.0 / hl**2,
                ("v", k): -192.0 / hl**3,
                ("a", k): 36.0 / hl**2,
            }
            sr = {  # right start: 36a0/h^2 - 24a1/h^2 + 192v0/h^3 + 168v1/h^3 - 360(y1-y0)/h^4
                ("v", k): 192.0 / hr**3,
                ("a", k): 36.0 / hr**2,
                ("v", k + 1): 168.0 / hr**3,
                ("a", k + 1): -24.0 / hr**2,
            }
            rhs[row_j] = (
                -60.0 * (values[k] - values[k - 1]) / hl**3
                + 60.0 * (values[k + 1] - values[k]) / hr**3
            )
            rhs[row_s] = (
                -360.0 * (values[k] - values[k - 1]) / hl**4
                - 360.0 * (values[k + 1] - values[k]) / hr**4
            )
            for row, left, right in ((row_j, jl, jr), (row_s, sl, sr)):
                for sign, form in ((1.0, left), (-1.0, right)):
                    for (kind, idx), coef in form.items():
                        if 1 <= idx <= n - 2:  # end knots have v = a = 0
                            col = 2 * (idx - 1) + (0 if kind == "v" else 1)
                            A[row, col] += sign * coef
        # Column scaling by the mean knot spacing keeps the system well conditioned.
        hs = float(np.mean(h))
        scale = np.tile([hs, hs * hs], m)
        u = np.linalg.solve(A * scale, rhs) * scale[:, None]
        vel[1:-1] = u[0::2]
        acc[1:-1] = u[1::2]
    return np.stack(
        [
            _quintic_segment(values[k], vel[k], acc[k], values[k + 1], vel[k + 1], acc[k + 1], h[k])
            for k in range(n - 1)
        ]
    )


_FACT = np.array([1.0, 1.0, 2.0, 6.0, 24.0, 120.0])


def _taylor_at(coef: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
    """Coefficients (6, d) of the same quintic re-expanded about ``tau`` (Taylor shift)."""
    out = np.zeros_like(coef)
    for m in range(6):
        # m-th derivative at tau divided by m!
        acc = np.zeros(coef.shape[1])
        for i in range(m, 6):
            acc = acc + coef[i] * (math.factorial(i) / math.factorial(i - m)) * tau ** (i - m)
        out[m] = acc / _FACT[m]
    return out


# =========================================================================================
# Validation helpers (every error names the field)
# =========================================================================================


def _finite_number(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{field} must be a number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{field} must be finite, got {value!r}")
    return out


def _number_array(value: Any, field: str, shape_tail: tuple[int, ...]) -> NDArray[np.float64]:
    """A finite float array of shape (n, *shape_tail), n >= 1, or ValueError naming ``field``."""
    if isinstance(value, (str, bytes, Mapping)) or value is None:
        raise ValueError(f"{field} must be a list of numbers, got {value!r}")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{field} must be a list of numbers, got {value!r}") from None
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != shape_tail or arr.shape[0] < 1:
        want = "(n,)" if not shape_tail else f"(n, {', '.join(map(str, shape_tail))})"
        raise ValueError(f"{field} must have shape {want} with n >= 1, got shape {arr.shape}")
    if _has_bool(value):
        raise ValueError(f"{field} must contain numbers, not booleans")
    bad = _first_non_number(value)
    if bad is not None:
        raise ValueError(f"{field} must contain numbers, got {bad!r} (a quoted number is a string)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{field} must be finite, got non-finite values")
    if arr.shape[0] > MAX_KNOTS:
        raise ValueError(f"{field} has {arr.shape[0]} knots, more than MAX_KNOTS = {MAX_KNOTS}")
    return arr


def _has_bool(value: Any) -> bool:
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, (list, tuple)):
        return any(_has_bool(v) for v in value)
    return False


def _first_non_number(value: Any) -> Any:
    """The first leaf of nested lists/tuples that is not a real number (e.g. a string that
    ``np.array(dtype=float64)`` would parse), or None if every leaf is a number."""
    if isinstance(value, (list, tuple)):
        for v in value:
            bad = _first_non_number(v)
            if bad is not None:
                return bad
        return None
    if isinstance(value, np.ndarray):
        return None if value.dtype.kind in "iuf" else value
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool):
        return None
    return value


def _knot_times(value: Any, field: str, duration: float) -> NDArray[np.float64]:
    """Knot times (s): strictly increasing, at least :data:`MIN_KNOT_SPACING` s apart, in
    [0, ``duration``]; else ValueError naming ``field``."""
    t = _number_array(value, field, ())
    if t.size > 1 and not np.all(np.diff(t) > 0.0):
        k = int(np.argmin(np.diff(t) > 0.0))
        raise ValueError(
            f"{field} must be strictly increasing, got {t[k]!r} then {t[k + 1]!r} at index {k + 1}"
        )
    if t.size > 1 and np.min(np.diff(t)) < MIN_KNOT_SPACING:
        k = int(np.argmin(np.diff(t)))
        raise ValueError(
            f"{field} knots must be at least MIN_KNOT_SPACING = {MIN_KNOT_SPACING} s apart, got "
            f"{t[k]!r} then {t[k + 1]!r} at index {k + 1}"
        )
    if t[0] < 0.0 or t[-1] > duration:
        raise ValueError(f"{field} must lie in [0, duration = {duration}] s, got [{t[0]}, {t[-1]}]")
    return t


def _check_keys(
    obj: Any, field: str, required: Sequence[str], optional: Sequence[str] = ()
) -> None:
    if not isinstance(obj, Mapping):
        raise ValueError(f"{field} must be a JSON object, got {type(obj).__name__}")
    for key in obj:
        if key not in required and key not in optional:
            allowed = ", ".join(list(required) + list(optional))
            name = f"{field}.{key}" if field != "trajectory" else str(key)
            raise ValueError(f"unknown field {name!r} (allowed: {allowed})")
    for key in required:
        if key not in obj:
            name = f"{field}.{key}" if field != "trajectory" else key
            raise ValueError(f"missing field {name!r}")


# =========================================================================================
# Trajectory
# =========================================================================================


class Trajectory:
    """Immutable desired task trajectory X(t) = (x, y, z, alpha, beta, gamma).

    Build from knots (see the module docstring), or with :func:`load_trajectory`,
    :func:`trajectory_from_dict` or :func:`thesis_trajectory`.

    Parameters
    ----------
    duration:
        s, > 0; the trajectory holds its value at ``duration`` afterwards.
    position_t, position_xyz:
        waypoint times (n,) in s and positions (n, 3) in m (base frame).
    alpha, beta, gamma:
        ``(times, values)`` knots of each ZYZ angle (s, rad).
    description, ik_branch, provenance:
        metadata, kept in files (``ik_branch``: the IK branch code the trajectory was
        calibrated on, e.g. ``"ldn"``; ``provenance``: free JSON-compatible mapping).
    """

    __slots__ = (
        "_duration",
        "_position_t",
        "_position_xyz",
        "_angles",
        "_description",
        "_ik_branch",
        "_provenance",
        "_breaks",
        "_break_list",
        "_coef",
        "_start",
        "_end",
        "_frozen",
    )

    def __init__(
        self,
        duration: float,
        position_t: ArrayLike,
        position_xyz: ArrayLike,
        alpha: tuple[ArrayLike, ArrayLike],
        beta: tuple[ArrayLike, ArrayLike],
        gamma: tuple[ArrayLike, ArrayLike],
        description: str = "",
        ik_branch: str | None = None,
        provenance: Mapping[str, Any] | None = None,
    ) -> None:
        dur = _finite_number(duration, "duration")
        if dur <= 0.0 or dur > MAX_DURATION:
            raise ValueError(
                f"duration must be > 0 s and at most MAX_DURATION = {MAX_DURATION} s, "
                f"got {duration!r}"
            )
        pt = _knot_times(_listify(position_t), "position.t", dur)
        pxyz = _number_array(_listify(position_xyz), "position.xyz", (3,))
        if pxyz.shape[0] != pt.shape[0]:
            raise ValueError(
                f"position.xyz has {pxyz.shape[0]} points but position.t has {pt.shape[0]} times"
            )
        angles: dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
        for name, knots in (("alpha", alpha), ("beta", beta), ("gamma", gamma)):
            try:
                kt, kv = knots
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a (times, values) pair") from None
            t = _knot_times(_listify(kt), f"{name}.t", dur)
            v = _number_array(_listify(kv), f"{name}.value", ())
            if v.shape[0] != t.shape[0]:
                raise ValueError(
                    f"{name}.value has {v.shape[0]} values but {name}.t has {t.shape[0]} times"
                )
            angles[name] = (t, v)
        if not isinstance(description, str):
            raise ValueError(f"description must be a string, got {description!r}")
        if ik_branch is not None:
            from puma_gym.robot.ik import IKBranch  # local: ik is optional metadata here

            try:
                ik_branch = IKBranch.coerce(ik_branch).code
            except ValueError as exc:
                raise ValueError(f"ik_branch: {exc}") from None
        prov = dict(provenance) if provenance is not None else {}
        try:
            json.dumps(prov)
        except (TypeError, ValueError):
            raise ValueError("provenance must be JSON-serialisable") from None

        for arr in (pt, pxyz, *(a for tv in angles.values() for a in tv)):
            arr.setflags(write=False)
        self._duration = dur
        self._position_t = pt
        self._position_xyz = pxyz
        self._angles = angles
        self._description = description
        self._ik_branch = ik_branch
        self._provenance = prov
        self._build()
        self._frozen = True

    # --- immutability --------------------------------------------------------------------
    def __setattr__(self, name: str, value: Any) -> None:
        if getattr(self, "_frozen", False):
            raise AttributeError(f"Trajectory is immutable (cannot set {name!r})")
        object.__setattr__(self, name, value)

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"Trajectory is immutable (cannot delete {name!r})")

    # --- construction of the merged piecewise polynomial ---------------------------------
    def _coordinate_pieces(self) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Per scalar coordinate: (knot times (n,), segment coefficients (n-1, 6))."""
        out = []
        pos_coef = (
            _clamped_quintic_spline(self._position_t, self._position_xyz)
            if self._position_t.size > 1
            else np.zeros((0, 6, 3))
        )
        for j in range(3):
            out.append((self._position_t, pos_coef[:, :, j]))
        for name in _ANGLES:
            t, v = self._angles[name]
            coef = (
                _clamped_quintic_spline(t, v[:, None])[:, :, 0] if t.size > 1 else np.zeros((0, 6))
            )
            out.append((t, coef))
        return out

    def _build(self) -> None:
        pieces = self._coordinate_pieces()
        start_vals = [float(self._position_xyz[0, j]) for j in range(3)] + [
            float(self._angles[n][1][0]) for n in _ANGLES
        ]
        end_vals = [float(self._position_xyz[-1, j]) for j in range(3)] + [
            float(self._angles[n][1][-1]) for n in _ANGLES
        ]
        breaks = sorted({0.0, *(float(t) for tk, _ in pieces for t in tk)} - {self._duration})
        breaks = [b for b in breaks if b < self._duration]
        coef = np.zeros((len(breaks), 6, 6))
        for i, b in enumerate(breaks):
            for j, (tk, ck) in enumerate(pieces):
                if ck.shape[0] == 0 or b < tk[0]:
                    coef[i, 0, j] = start_vals[j]
                elif b >= tk[-1]:
                    coef[i, 0, j] = end_vals[j]
                else:
                    k = int(np.searchsorted(tk, b, side="right")) - 1
                    coef[i, :, j] = _taylor_at(ck[k][:, None], b - float(tk[k]))[:, 0]
        coef.setflags(write=False)
        self._breaks = np.array(breaks)
        self._breaks.setflags(write=False)
        self._break_list = breaks
        self._coef = coef
        zero = np.zeros(6)
        self._start = (np.array(start_vals), zero, zero)
        self._end = (np.array(end_vals), zero, zero)

    # --- public API ----------------------------------------------------------------------
    @property
    def duration(self) -> float:
        """Duration (s); the trajectory holds its final value afterwards."""
        return self._duration

    @property
    def description(self) -> str:
        """Free-text description (from the file)."""
        return self._description

    @property
    def ik_branch(self) -> str | None:
        """IK branch code the trajectory was calibrated on (e.g. "ldn"), or None."""
        return self._ik_branch

    @property
    def provenance(self) -> dict[str, Any]:
        """Provenance metadata (a copy)."""
        return json.loads(json.dumps(self._provenance))

    @property
    def position_knots(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Waypoint times (n,) in s and positions (n, 3) in m (read-only arrays)."""
        return self._position_t, self._position_xyz

    def angle_knots(self, name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Knot times (s) and values (rad) of ``name`` in {"alpha", "beta", "gamma"}."""
        if name not in self._angles:
            raise ValueError(f"name must be one of {_ANGLES}, got {name!r}")
        return self._angles[name]

    @property
    def breakpoints(self) -> NDArray[np.float64]:
        """Start times (s) of the polynomial pieces (union of all knots, read-only)."""
        return self._breaks

    def sample(
        self, t: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(X_d, Xd_dot, Xdd_d)`` at time ``t`` (s): three fresh arrays of shape (6,).

        Units: (m, m, m, rad, rad, rad), per s, per s^2. Before 0 the initial value is held,
        after ``duration`` the final value (zero velocity and acceleration). Raises
        ValueError for a non-finite ``t``.
        """
        tf = float(t)
        if not tf < self._duration:
            if tf >= self._duration:
                x, v, a = self._end
                return x.copy(), v.copy(), a.copy()
            raise ValueError(f"t must be a finite time in s, got {t!r}")
        if tf <= 0.0:
            if tf != tf:  # pragma: no cover - NaN fails both comparisons above
                raise ValueError(f"t must be a finite time in s, got {t!r}")
            x, v, a = self._start
            return x.copy(), v.copy(), a.copy()
        k = bisect.bisect_right(self._break_list, tf) - 1
        s = tf - self._break_list[k]
        s2 = s * s
        s3 = s2 * s
        out = (
            np.array(
                [
                    [1.0, s, s2, s3, s3 * s, s3 * s2],
                    [0.0, 1.0, 2.0 * s, 3.0 * s2, 4.0 * s3, 5.0 * s3 * s],
                    [0.0, 0.0, 2.0, 6.0 * s, 12.0 * s2, 20.0 * s3],
                ]
            )
            @ self._coef[k]
        )
        return out[0], out[1], out[2]

    def extents(
        self, subdivisions: int = 32
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Upper bounds of ``|X_d(t)|`` and ``|Xd_dot(t)|`` (6,) over all t (m, rad; per s).

        Rigorous, from the polynomial pieces: each piece is cut into ``subdivisions`` equal
        intervals, the quintic is re-expanded about each interval's start (exact Taylor
        shift), and on an interval of length h, sum_k c_k s^k satisfies |x(s)| <= sum_k
        |c_k| h^k and |x'(s)| <= sum_k k |c_k| h^(k-1) (triangle inequality); the held
        start and end values are included. The bound tends to the true maximum as the
        intervals shrink (tested against dense sampling: never below a sample, within a
        few per cent of the sampled maximum).
        """
        ends = np.append(self._breaks[1:], self._duration)
        n = int(subdivisions)
        k = np.arange(6)
        binom = np.array([[math.comb(i, m) for i in range(6)] for m in range(6)], float)
        x = np.maximum(np.abs(self._start[0]), np.abs(self._end[0]))
        v = np.zeros(6)
        for b, e, coef in zip(self._breaks, ends, self._coef, strict=True):
            h = (e - b) / n
            s0 = h * np.arange(n)  # interval starts on this piece
            # shift[j, m, i] = C(i, m) s0_j^(i - m) for i >= m: Taylor coefficients at s0_j
            expo = k[None, :] - k[:, None]  # i - m
            shift = np.where(expo >= 0, binom * s0[:, None, None] ** np.maximum(expo, 0), 0.0)
            c = np.abs(shift @ coef)  # (n, 6 powers, 6 coordinates)
            x = np.maximum(x, (h**k @ c).max(axis=0))
            v = np.maximum(v, ((k * h ** np.maximum(k - 1, 0)) @ c).max(axis=0))
        return x, v

    def sample_many(
        self, times: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Vectorised :meth:`sample`: arrays of shape (n, 6) for ``times`` of shape (n,)."""
        ts = np.asarray(times, dtype=np.float64).reshape(-1)
        if not np.all(np.isfinite(ts)):
            raise ValueError("times must be finite")
        tc = np.clip(ts, 0.0, self._duration)
        k = np.clip(np.searchsorted(self._breaks, tc, side="right") - 1, 0, len(self._breaks) - 1)
        s = tc - self._breaks[k]
        c = self._coef[k]  # (n, 6, 6)
        pw = np.stack([s**i for i in range(6)], axis=1)  # (n, 6)
        dpw = np.stack([i * s ** max(i - 1, 0) for i in range(6)], axis=1)
        ddpw = np.stack([i * (i - 1) * s ** max(i - 2, 0) for i in range(6)], axis=1)
        x = np.einsum("np,npc->nc", pw, c)
        v = np.einsum("np,npc->nc", dpw, c)
        a = np.einsum("np,npc->nc", ddpw, c)
        done = ts >= self._duration
        x[done] = self._end[0]
        v[done] = 0.0
        a[done] = 0.0
        before = ts <= 0.0
        x[before] = self._start[0]
        v[before] = 0.0
        a[before] = 0.0
        return x, v, a

    # --- serialisation -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The trajectory as a file-format dict (angles in rad)."""
        d: dict[str, Any] = {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "units": {"time": "s", "position": "m", "angle": "rad"},
            "duration": self._duration,
            "position": {
                "t": self._position_t.tolist(),
                "xyz": self._position_xyz.tolist(),
            },
        }
        for name in _ANGLES:
            t, v = self._angles[name]
            d[name] = {"t": t.tolist(), "value": v.tolist()}
        if self._description:
            d["description"] = self._description
        if self._ik_branch is not None:
            d["ik_branch"] = self._ik_branch
        if self._provenance:
            d["provenance"] = self.provenance
        return d

    def to_json(self, indent: int | None = 2) -> str:
        """The trajectory as JSON text (file format, angles in rad).

        With ``indent``, lists of numbers are kept on one line (one waypoint per line).
        """
        text = json.dumps(self.to_dict(), indent=indent)
        if indent is not None:
            text = _NUMBER_LIST.sub(_one_line, text)
        return text + "\n"

    def save(self, path: str | Path) -> None:
        """Write the trajectory to ``path`` as JSON (readable by :func:`load_trajectory`)."""
        Path(path).write_text(self.to_json())

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Trajectory):
            return NotImplemented
        return self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(self.to_json(indent=None))

    def __repr__(self) -> str:
        return (
            f"Trajectory(duration={self._duration} s, {self._position_t.size} waypoints, "
            f"alpha/beta/gamma knots {[self._angles[n][0].size for n in _ANGLES]})"
        )


class DelayedTrajectory(Trajectory):
    """``trajectory`` seen ``delay`` seconds late: ``sample(t)`` is ``trajectory.sample(t -
    delay)`` (the start held for the first ``delay`` s), same duration, knots and metadata.

    The thesis reading ``reference_timing="one_period_late"`` (:mod:`puma_gym.readings`)
    gives it to a control stack's reference generator, so the laws track the reference of
    the previous control period while the env measures the error against the true one.
    :meth:`sample` and :meth:`sample_many` call the wrapped object's own, so a subclass's
    override (or another delay) is kept; the other methods are the knots' polynomial. Not
    a file format: :meth:`to_dict` (and so ``save``) raises; equality and the hash are the
    wrapped trajectory's and the delay. A subclass, so the compiled samplers (which read
    only a plain :class:`Trajectory`'s polynomial) fall back to :meth:`sample`.
    """

    __slots__ = ("_delay", "_inner")
    _delay: float
    _inner: Trajectory

    def __init__(self, trajectory: Trajectory, delay: float) -> None:
        if not isinstance(trajectory, Trajectory):
            raise ValueError(
                "trajectory must be a puma_gym.task.trajectory.Trajectory (or a subclass), "
                f"got {type(trajectory).__name__}"
            )
        d = _finite_number(delay, "delay")
        if not 0.0 < d <= 0.1:
            raise ValueError(f"delay must be in (0, 0.1] s, got {delay!r}")
        object.__setattr__(self, "_delay", d)
        object.__setattr__(self, "_inner", trajectory)
        src = trajectory
        super().__init__(
            src._duration,
            src._position_t,
            src._position_xyz,
            alpha=src._angles["alpha"],
            beta=src._angles["beta"],
            gamma=src._angles["gamma"],
            description=src._description,
            ik_branch=src._ik_branch,
            provenance=src._provenance,
        )

    @property
    def delay(self) -> float:
        """s: how late the wrapped trajectory is seen."""
        return self._delay

    @property
    def wrapped(self) -> Trajectory:
        """The trajectory seen late."""
        return self._inner

    def sample(
        self, t: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The wrapped trajectory's ``(X_d, Xd_dot, Xdd_d)`` at ``t - delay``."""
        return self._inner.sample(float(t) - self._delay)

    def sample_many(  # type: ignore[override]
        self, times: ArrayLike
    ) -> tuple[NDArray[np.float64], ...]:
        """The wrapped trajectory's :meth:`~Trajectory.sample_many` at ``times - delay``."""
        return self._inner.sample_many(np.asarray(times, dtype=np.float64) - self._delay)

    def to_dict(self) -> dict[str, Any]:
        raise TypeError("a DelayedTrajectory is a view for a control stack, not a file format")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DelayedTrajectory):
            return False if isinstance(other, Trajectory) else NotImplemented
        return self._delay == other._delay and self._inner == other._inner

    def __hash__(self) -> int:
        return hash((self._delay, hash(self._inner)))

    def __repr__(self) -> str:
        return f"DelayedTrajectory({self._inner!r}, delay={self._delay} s)"


_NUMBER_LIST = re.compile(r"\[\s*((?:-?[0-9][0-9.eE+-]*,?\s*)+)\]")
"""A JSON list of numbers spread over lines by json.dumps(indent=...)."""


def _one_line(match: re.Match[str]) -> str:
    items = (v.strip() for v in match.group(1).split(","))
    return "[" + ", ".join(v for v in items if v) + "]"


def _listify(x: Any) -> Any:
    return x.tolist() if isinstance(x, np.ndarray) else x


# =========================================================================================
# Loading
# =========================================================================================


def trajectory_from_dict(spec: Mapping[str, Any]) -> Trajectory:
    """A :class:`Trajectory` from a file-format dict (validated; ValueError names the field)."""
    _check_keys(spec, "trajectory", _TOP_REQUIRED, _TOP_OPTIONAL)
    if spec["format"] != FORMAT:
        raise ValueError(f"format must be {FORMAT!r}, got {spec['format']!r}")
    version = spec["format_version"]
    if isinstance(version, bool) or version != FORMAT_VERSION:
        raise ValueError(f"format_version must be {FORMAT_VERSION}, got {version!r}")
    units = spec["units"]
    _check_keys(units, "units", tuple(_UNITS_REQUIRED))
    for key, allowed in _UNITS_REQUIRED.items():
        if units[key] not in allowed:
            raise ValueError(f"units.{key} must be one of {allowed}, got {units[key]!r}")
    angle_scale = _ANGLE_UNITS[units["angle"]]
    duration = _finite_number(spec["duration"], "duration")
    pos = spec["position"]
    _check_keys(pos, "position", ("t", "xyz"))
    angles = {}
    for name in _ANGLES:
        block = spec[name]
        _check_keys(block, name, ("t", "value"))
        values = _number_array(block["value"], f"{name}.value", ())
        angles[name] = (block["t"], (values * angle_scale).tolist())
    return Trajectory(
        duration,
        pos["t"],
        pos["xyz"],
        angles["alpha"],
        angles["beta"],
        angles["gamma"],
        description=spec.get("description", ""),
        ik_branch=spec.get("ik_branch"),
        provenance=spec.get("provenance"),
    )


def load_trajectory(path: str | Path) -> Trajectory:
    """Load a trajectory file (JSON, module docstring). ValueError names the file and the
    bad field. The file must be a regular file of at most :data:`MAX_FILE_BYTES` bytes,
    UTF-8 JSON nested at most ``puma_gym.userfiles.MAX_JSON_DEPTH`` deep (a FIFO, a device
    such as ``/dev/zero`` or a huge file is refused before it is read)."""
    p = Path(path)
    spec = read_user_json(p, what="trajectory file", max_bytes=MAX_FILE_BYTES, error=ValueError)
    try:
        return trajectory_from_dict(spec)
    except ValueError as exc:
        raise ValueError(f"trajectory file {str(p)!r}: {exc}") from None


@cache
def thesis_trajectory() -> Trajectory:
    """The reconstructed thesis trajectory (``puma_gym/data/thesis_trajectory.json``)."""
    text = resources.files("puma_gym.data").joinpath(THESIS_TRAJECTORY_FILE).read_text()
    return trajectory_from_dict(json.loads(text))


# =========================================================================================
# Joint-space path and reachability
# =========================================================================================

_A3: Final[float] = float(MDH_A_PREV[3])
_D4: Final[float] = float(MDH_D[3])
_PSI: Final[float] = math.atan2(_A3, _D4)
_A2: Final[float] = float(MDH_A_PREV[2])


def singularity_margins(q: ArrayLike) -> tuple[float, float, float]:
    """``(|sin q5|, |cos(q3 + psi)|, |K| in m)``: distances from the wrist, elbow, shoulder
    singularities (see :data:`WRIST_MARGIN`, :data:`ELBOW_MARGIN`, :data:`SHOULDER_MARGIN`)."""
    qv = np.asarray(q, dtype=np.float64)
    c2 = math.cos(qv[1])
    c23, s23 = math.cos(qv[1] + qv[2]), math.sin(qv[1] + qv[2])
    reach = _A2 * c2 + _A3 * c23 + _D4 * s23
    return abs(math.sin(qv[4])), abs(math.cos(qv[2] + _PSI)), abs(reach)


def segment_distance(a: ArrayLike, b: ArrayLike, c: ArrayLike) -> float:
    """Distance (m) from point ``c`` to segment [a, b] (thesis 3.1-3.8, lambda clipped)."""
    av, bv, cv = (np.asarray(v, dtype=np.float64) for v in (a, b, c))
    ab = bv - av
    den = float(ab @ ab)
    lam = 0.0 if den == 0.0 else min(1.0, max(0.0, float(-(av - cv) @ ab) / den))
    return float(np.linalg.norm(av + lam * ab - cv))


@dataclass(frozen=True)
class JointPath:
    """Joint motion realising a trajectory on one IK branch.

    ``t`` (n,) s; ``q``, ``qd``, ``qdd`` (n, 6) rad, rad/s, rad/s^2, computed from the full
    tool pose (including gamma_d) by ``ik_nearest`` continuation and the 6x6 geometric
    Jacobian (exact rates, no finite differences).
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    qd: NDArray[np.float64]
    qdd: NDArray[np.float64]
    branch: str


def _euler_rates_to_omega(
    phi: NDArray[np.float64], phid: NDArray[np.float64], phidd: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Base-frame angular velocity and acceleration of R = Rz(a) Ry(b) Rz(g)."""
    a, b = float(phi[0]), float(phi[1])
    ad, bd = float(phid[0]), float(phid[1])
    ca, sa, cb, sb = math.cos(a), math.sin(a), math.cos(b), math.sin(b)
    E = np.array([[0.0, -sa, ca * sb], [0.0, ca, sa * sb], [1.0, 0.0, cb]])
    Edot = np.array(
        [
            [0.0, -ca * ad, -sa * sb * ad + ca * cb * bd],
            [0.0, -sa * ad, ca * sb * ad + sa * cb * bd],
            [0.0, 0.0, -sb * bd],
        ]
    )
    return E @ phid, E @ phidd + Edot @ phid


def _pose(x: NDArray[np.float64]) -> NDArray[np.float64]:
    from puma_gym.robot.kinematics import euler_to_rotation

    T = np.eye(4)
    T[:3, :3] = euler_to_rotation(float(x[3]), float(x[4]), float(x[5]))
    T[:3, 3] = x[:3]
    return T


def joint_path(
    traj: Trajectory,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    branch: str | None = None,
    times: ArrayLike | None = None,
    dt: float = 0.01,
) -> JointPath:
    """Joint motion of ``traj`` on IK ``branch`` (default: ``traj.ik_branch``).

    ``times`` (s, increasing) default to ``0, dt, ..., duration``. The first sample is solved
    on ``branch``, the next ones by :func:`puma_gym.robot.ik.ik_nearest` from the previous
    sample (continuity). Raises ValueError naming the time if the pose is unreachable or
    the Jacobian is singular there.
    """
    from puma_gym.robot.ik import IKBranch, IKUnreachable, ik_nearest, ik_pose
    from puma_gym.robot.kinematics import frames, geometric_jacobian_from_frames
    from puma_gym.robot.kinematics import tool_twist_and_bias_from_frames as twist_bias

    l6 = validate_tool_length(tool_length)
    code = branch if branch is not None else traj.ik_branch
    if code is None:
        raise ValueError("branch must be given (the trajectory has no ik_branch)")
    br = IKBranch.coerce(code)
    if times is None:
        n = int(round(traj.duration / dt))
        ts = np.linspace(0.0, traj.duration, n + 1)
    else:
        ts = np.asarray(times, dtype=np.float64).reshape(-1)
    X, Xd, Xdd = traj.sample_many(ts)
    q = np.zeros((ts.size, 6))
    qd = np.zeros_like(q)
    qdd = np.zeros_like(q)
    prev: NDArray[np.float64] | None = None
    for i, t in enumerate(ts):
        T = _pose(X[i])
        try:
            qi = ik_pose(T, l6, br) if prev is None else ik_nearest(T, l6, prev)
        except IKUnreachable as exc:
            raise ValueError(f"trajectory unreachable at t = {t:.4f} s: {exc}") from None
        fr = frames(qi, l6)
        J = geometric_jacobian_from_frames(fr)
        if abs(np.linalg.det(J)) < 1e-9:
            raise ValueError(f"trajectory meets a singular configuration at t = {t:.4f} s")
        w, wdot = _euler_rates_to_omega(X[i, 3:], Xd[i, 3:], Xdd[i, 3:])
        qdi = np.linalg.solve(J, np.concatenate([Xd[i, :3], w]))
        _, bias = twist_bias(fr, qdi)
        qddi = np.linalg.solve(J, np.concatenate([Xdd[i, :3], wdot]) - bias)
        q[i], qd[i], qdd[i] = qi, qdi, qddi
        prev = qi
    for arr in (ts, q, qd, qdd):
        arr.setflags(write=False)
    return JointPath(ts, q, qd, qdd, br.code)


@dataclass(frozen=True)
class ReachabilityReport:
    """Margins of a reachable trajectory (see :func:`check_reachable`).

    (value, time in s) of the minimum |sin q5|, |cos(q3 + psi)|, shoulder reach |K| (m) and
    |sin beta_d|; the largest joint step between samples (rad); the maximum static
    (gravity + payload) torque per joint (N m) and its largest ratio to the limits.
    """

    branch: str
    euler: tuple[float, float]
    wrist: tuple[float, float]
    elbow: tuple[float, float]
    shoulder: tuple[float, float]
    max_joint_step: float
    max_static_torque: tuple[float, ...]
    static_torque_ratio: float


@lru_cache(maxsize=64)
def _joint_path_on_grid(traj: Trajectory, l6: float, branch: str, n: int) -> JointPath:
    """:func:`joint_path` on the grid ``linspace(0, duration, n + 1)`` (s), cached, arrays
    read-only. :func:`check_reachable` asks for the same path once per payload and per caller
    (the tier loader, the leaderboard's cell plan, every env built on a random tool path:
    about 0.25 s each); the path does not depend on the payload."""
    return joint_path(traj, l6, branch, np.linspace(0.0, traj.duration, n + 1))


def check_reachable(
    traj: Trajectory,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    payload: float = 0.0,
    branch: str | None = None,
    dt: float = 0.01,
    wrist_margin: float = WRIST_MARGIN,
    elbow_margin: float = ELBOW_MARGIN,
    shoulder_margin: float = SHOULDER_MARGIN,
    torque_limits: ArrayLike | None = TORQUE_LIMITS,
    euler_margin: float = EULER_MARGIN,
    joint_limits: ArrayLike | None = None,
) -> ReachabilityReport:
    """Check that ``traj`` is reachable on one IK branch with margins; return the margins.

    Samples every ``dt`` s. Fails (ValueError naming the time t in s and the reason) if the
    pose is unreachable, a singularity margin is violated (including |sin beta_d| below
    ``euler_margin``, the task's representation singularity), the joint motion jumps (more
    than :data:`MAX_JOINT_STEP` rad between samples), or the static holding torque
    (closed-form gravity + ``payload`` N at the tool point) exceeds ``torque_limits``
    (N m; None skips that check), or a joint leaves ``joint_limits`` ((6, 2) array of
    (min, max) in rad, applied to the continuous joint path; None, the default, skips it:
    the thesis gives no joint ranges). ``branch`` defaults to ``traj.ik_branch``; if both are
    None every branch is tried and the first that passes is used (the error then reports
    the branch that stayed feasible longest).
    """
    from puma_gym.robot.dynamics import gravity_torque, payload_torque
    from puma_gym.robot.ik import ALL_BRANCHES

    l6 = validate_tool_length(tool_length)
    w = _finite_number(payload, "payload")
    code = branch if branch is not None else traj.ik_branch
    candidates = [code] if code is not None else [b.code for b in ALL_BRANCHES]
    lim = None if torque_limits is None else np.asarray(torque_limits, dtype=np.float64)
    jlim = None if joint_limits is None else np.asarray(joint_limits, dtype=np.float64)
    if jlim is not None and jlim.shape != (6, 2):
        raise ValueError(f"joint_limits must have shape (6, 2) (rad), got {jlim.shape}")
    n = int(round(traj.duration / dt))
    ts = np.linspace(0.0, traj.duration, n + 1)
    sin_beta = np.abs(np.sin(traj.sample_many(ts)[0][:, 4]))
    k = int(np.argmin(sin_beta))
    euler = (float(sin_beta[k]), float(ts[k]))
    if euler[0] < euler_margin:
        raise ValueError(
            f"trajectory fails at t = {euler[1]:.4f} s: |sin beta_d| = {euler[0]:.4g} < "
            f"{euler_margin} (ZYZ Euler singularity of the task)"
        )
    best_err: tuple[float, str] | None = None
    for cand in candidates:
        try:
            path = _joint_path_on_grid(traj, l6, cand, n)
        except ValueError as exc:
            best_err = _keep_latest(best_err, _time_of(str(exc)), str(exc))
            continue
        worst = {"wrist": (math.inf, 0.0), "elbow": (math.inf, 0.0), "shoulder": (math.inf, 0.0)}
        margins = {"wrist": wrist_margin, "elbow": elbow_margin, "shoulder": shoulder_margin}
        tau_max = np.zeros(6)
        failure: tuple[float, str] | None = None
        steps = np.max(np.abs(np.diff(path.q, axis=0)), axis=1) if ts.size > 1 else np.zeros(1)
        for i, t in enumerate(ts):
            qi = path.q[i]
            for key, val in zip(
                ("wrist", "elbow", "shoulder"), singularity_margins(qi), strict=True
            ):
                if val < worst[key][0]:
                    worst[key] = (val, float(t))
                if val < margins[key]:
                    failure = (float(t), f"{key} singularity margin {val:.4g} < {margins[key]}")
                    break
            if failure is None and i > 0 and steps[i - 1] > MAX_JOINT_STEP:
                failure = (float(t), f"joint motion jumps by {steps[i - 1]:.3g} rad")
            if failure is None and jlim is not None:
                out = np.flatnonzero((qi < jlim[:, 0]) | (qi > jlim[:, 1]))
                if out.size:
                    j = int(out[0])
                    failure = (
                        float(t),
                        f"joint {j + 1} at {qi[j]:.4g} rad is outside [{jlim[j, 0]:.4g}, "
                        f"{jlim[j, 1]:.4g}] rad",
                    )
            if failure is None:
                tau = gravity_torque(qi) + payload_torque(qi, w, l6)
                tau_max = np.maximum(tau_max, np.abs(tau))
                if lim is not None and np.any(np.abs(tau) > lim):
                    j = int(np.argmax(np.abs(tau) / lim))
                    failure = (
                        float(t),
                        f"static torque of joint {j + 1} is {abs(tau[j]):.4g} N m "
                        f"> limit {lim[j]} N m (payload {w} N)",
                    )
            if failure is not None:
                break
        if failure is None:
            ratio = float(np.max(tau_max / lim)) if lim is not None else math.nan
            return ReachabilityReport(
                path.branch,
                euler,
                worst["wrist"],
                worst["elbow"],
                worst["shoulder"],
                float(np.max(steps)),
                tuple(float(v) for v in tau_max),
                ratio,
            )
        msg = f"trajectory fails at t = {failure[0]:.4f} s on branch {cand!r}: {failure[1]}"
        best_err = _keep_latest(best_err, failure[0], msg)
    assert best_err is not None
    raise ValueError(best_err[1])


def _time_of(message: str) -> float:
    try:
        return float(message.split("t = ")[1].split(" ")[0])
    except (IndexError, ValueError):
        return 0.0


def _keep_latest(current: tuple[float, str] | None, t: float, msg: str) -> tuple[float, str]:
    if current is None or t > current[0]:
        return (t, msg)
    return current


FIGURE_2_4_BOX = ((-0.4, 0.3), (-0.4, -0.15), (-0.1, 0.6))
"""m: the axis ranges of the thesis's Fig. 2.4 (x, y, z; base frame), the box its tool path
spans (SPEC section 4). ``Reading.trajectory_extent="figure_2_4"`` (issue 15, H5)."""


def stretch_to_box(
    traj: Trajectory, box: Sequence[tuple[float, float]] = FIGURE_2_4_BOX
) -> Trajectory:
    """``traj`` with its position knots mapped affinely, axis by axis, so that the knots'
    bounding box becomes ``box`` (m, ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi))); timing,
    angles, gamma and the IK branch unchanged. The experiment of H5 (issue 15): the thesis's
    path extent with the reconstruction's shape. ValueError if ``box`` is malformed.
    """
    b = np.asarray(box, dtype=np.float64)
    if b.shape != (3, 2) or not np.all(np.isfinite(b)) or np.any(b[:, 1] <= b[:, 0]):
        raise ValueError(f"box must be 3 finite (lo, hi) pairs with lo < hi (m), got {box!r}")
    d = traj.to_dict()
    xyz = np.asarray(d["position"]["xyz"], dtype=np.float64)
    lo, hi = xyz.min(axis=0), xyz.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    d["position"]["xyz"] = (b[:, 0] + (xyz - lo) / span * (b[:, 1] - b[:, 0])).tolist()
    d["description"] = (d.get("description", "") + " [stretched to Fig. 2.4's box]").strip()
    return trajectory_from_dict(d)
