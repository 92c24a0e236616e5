"""Every physical constant of the PUMA 560 model, once, with its source.

Sources
-------
* ``THESIS``: the source thesis (``seed/thesis-fr.txt``), restated in ``SPEC.md``; the
  printed values are copied verbatim into ``puma_gym/data/thesis_parameters.json`` which
  this module loads, so the JSON file is the single source of truth for thesis numbers.
* ``ARMSTRONG``: Armstrong, Khatib & Burdick (1986), "The explicit dynamic model and
  inertial parameters of the PUMA 560 arm", as transcribed in Corke's
  ``mdl_puma560akb.m`` (same JSON file, key ``armstrong_1986_links``).

Conventions
-----------
* Modified Denavit-Hartenberg (Craig): ``T_{i-1,i} = Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(q_i) Tz(d_i)``.
* Base frame 0 at the intersection of joint axes 1 and 2 (shoulder height), z0 up.
* Joint angles are the thesis's (no offset w.r.t. the Armstrong data).
* SI units throughout: m, kg, s, rad, N, N m.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "N_JOINTS",
    "GRAVITY",
    "MDH_ALPHA_PREV",
    "MDH_A_PREV",
    "MDH_D",
    "FLANGE_TOOL_LENGTH",
    "DEFAULT_TOOL_LENGTH",
    "TORQUE_LIMITS",
    "LINK_MASS",
    "LINK_COM",
    "LINK_INERTIA_DIAG",
    "MOTOR_INERTIA",
    "FRICTION_COULOMB_POS",
    "FRICTION_VISCOUS_POS",
    "FRICTION_COULOMB_NEG",
    "FRICTION_VISCOUS_NEG",
    "OBSTACLE_CENTRE",
    "PAYLOAD_N",
    "TRAJECTORY_DURATION",
    "thesis_parameters",
    "is_real_number",
    "validate_tool_length",
    "OBSTACLE_RADIUS",
    "LINK_CAPSULE_RADIUS",
    "INFLUENCE_DISTANCE",
]


@cache
def thesis_parameters() -> dict[str, Any]:
    """The thesis's printed parameters (gains, limits, payloads) as a dict (read-only use)."""
    text = resources.files("puma_gym.data").joinpath("thesis_parameters.json").read_text()
    return json.loads(text)


def _frozen(values: Any) -> NDArray[np.float64]:
    arr = np.array(values, dtype=np.float64)
    arr.setflags(write=False)
    return arr


_P = thesis_parameters()
_KIN = _P["armstrong_1986_kinematics_mdh"]
_LINKS = _P["armstrong_1986_links"]

N_JOINTS: int = 6
"""Number of joints of the arm."""

GRAVITY: float = 9.81
"""Gravitational acceleration (m/s^2), along -z0 (THESIS)."""

MDH_ALPHA_PREV = _frozen([0.0, -np.pi / 2, 0.0, np.pi / 2, -np.pi / 2, np.pi / 2])
"""alpha_{i-1} (rad), i = 1..6 (ARMSTRONG, THESIS Annex 1)."""
assert _KIN["alpha_prev"] == ["0", "-pi/2", "0", "pi/2", "-pi/2", "pi/2"]

MDH_A_PREV = _frozen(_KIN["a_prev_m"])
"""a_{i-1} (m), i = 1..6: a2 = 0.4318, thesis a3 = -0.0203 (ARMSTRONG)."""

MDH_D = _frozen(_KIN["d_m"])
"""d_i (m), i = 1..6: thesis d2 = 0.2435, d3 = -0.0934, d4 = 0.4331 (ARMSTRONG)."""

FLANGE_TOOL_LENGTH: float = 0.05625
"""Distance (m) from the wrist centre (origin of frames 4-6) to the PUMA tool flange along z6."""

DEFAULT_TOOL_LENGTH: float = FLANGE_TOOL_LENGTH
"""l6 (m), the tool point on z6. Not given by the thesis (SPEC **decide**): the flange."""

TORQUE_LIMITS = _frozen(_P["torque_limits_Nm"])
"""Maximum tolerated joint torques (N m), "couples max toleres" (THESIS)."""

LINK_MASS = _frozen(_LINKS["mass_kg"])
"""Link masses (kg) (ARMSTRONG). Link 1's mass does not matter (it rotates about its own axis)."""

LINK_COM = _frozen(_LINKS["com_m"])
"""Centre of mass of each link (m), in the link's own modified-DH frame (ARMSTRONG), shape (6, 3)."""

LINK_INERTIA_DIAG = _frozen(_LINKS["inertia_diag_kgm2"])
"""Principal inertias about the COM, axes of the link frame (kg m^2) (ARMSTRONG), shape (6, 3)."""

MOTOR_INERTIA = _frozen(_LINKS["motor_inertia_at_joint_kgm2"])
"""Motor rotor inertia reflected to the joint (kg m^2) (ARMSTRONG; THESIS diagonal)."""

# Joint-side friction (THESIS Annex 4): F_i = c_pos + k_pos * qd if qd > 0,
# F_i = c_neg + k_neg * qd if qd < 0, and 0 at qd == 0. Wrist friction is not given:
# SPEC **decide**, zero by default (see docs/REPRODUCTION.md).
FRICTION_COULOMB_POS = _frozen([8.43, 12.77, 5.93, 0.0, 0.0, 0.0])
"""Coulomb friction for qd > 0 (N m)."""
FRICTION_VISCOUS_POS = _frozen([4.94, 7.67, 3.27, 0.0, 0.0, 0.0])
"""Viscous friction for qd > 0 (N m s/rad)."""
FRICTION_COULOMB_NEG = _frozen([-8.26, -11.34, -5.57, 0.0, 0.0, 0.0])
"""Coulomb friction for qd < 0 (N m), negative."""
FRICTION_VISCOUS_NEG = _frozen([3.45, 8.53, 3.02, 0.0, 0.0, 0.0])
"""Viscous friction for qd < 0 (N m s/rad)."""

OBSTACLE_CENTRE = _frozen(_P["obstacle_centre_m"])
"""Centre of the fixed spherical obstacle in the base frame (m) (THESIS)."""

PAYLOAD_N: dict[str, float] = {
    "computed_torque": 310.0,
    "smc": 315.0,
    "casif": 250.0,
}
"""Payload weight (N) at the tool point in each family's test (THESIS ch. 2, 4, 5).

CASIF2's payload is not restated in the thesis: the CASIF1 value is used.
"""

TRAJECTORY_DURATION: float = float(_P["trajectory_duration_s"])
"""Duration of the thesis's desired trajectory (s)."""

def is_real_number(value: Any) -> bool:
    """True for a real number (Python or numpy int/float), False for bool, str and the rest.

    ``float()`` alone would accept ``True`` (1.0) and ``"0.3"``; inputs are numbers, so both
    are refused by the validators built on this.
    """
    if isinstance(value, (bool, np.bool_)):
        return False
    return isinstance(value, (int, float, np.integer, np.floating)) or (
        isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"
    )


def validate_tool_length(tool_length: float) -> float:
    """Return ``tool_length`` (m) as float if it is a finite length in [0, 1] m, else raise
    ValueError naming ``tool_length`` (a bool or a string is not a length)."""
    if not is_real_number(tool_length):
        raise ValueError(
            f"tool_length must be a number of metres in [0, 1], got {tool_length!r}"
        )
    value = float(tool_length)
    if not np.isfinite(value) or value < 0.0 or value > 1.0:
        raise ValueError(f"tool_length must be a finite length in [0, 1] m, got {tool_length!r}")
    return value


# --- Collision geometry (not in the thesis; SPEC **decide**, see docs/REPRODUCTION.md) ---
OBSTACLE_RADIUS: float = 0.10
"""Radius (m) of the spherical obstacle. The thesis prints the obstacle ellipsoid as
diag(0.1, 0.1, 0.1); read as semi-axes of 0.1 m (the only reading compatible with the
reported link-obstacle distances, see docs/REPRODUCTION.md)."""

LINK_CAPSULE_RADIUS: dict[int, float] = {2: 0.075, 3: 0.05}
"""Collision-capsule radii (m) of link 2 (upper arm, segment O2-O3) and link 3 (forearm,
segment O3-O4), sized on the PUMA 560's castings (upper arm about 15 cm across, forearm
about 10 cm). The MJCF's collision capsules use these values (tested)."""

INFLUENCE_DISTANCE: dict[int, float] = {
    2: float(_P["repulsive_forces"]["D0_m"]["2"]),
    3: float(_P["repulsive_forces"]["D0_m"]["3"]),
}
"""D0_i (m): influence distance of the repulsive methods (THESIS: 0.4 m for links 2 and 3)."""
