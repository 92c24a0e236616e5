"""Method 2: repulsive torques from link and obstacle ellipsoids (thesis 3.32-3.88, SPEC 6).

Geometry (see :mod:`puma_gym.task.obstacle`): link i in (2, 3) is enveloped by the
thesis's printed ellipsoid A_e,i centred at its midpoint, the obstacle by the sphere
A_b = I / r_b^2. The thesis's two steps give the critical points: I^i on the link
ellipsoid closest to the obstacle centre, I^b on the obstacle closest to I^i (3.56-3.67).
The angular margin of link i is dphi_i = angle(O_i I^i, O_i I^b) (3.68, 3.85).

Two readings of the torque (parameter ``reading``):

* ``"consistent"`` (default; SPEC's physically consistent reading). For every joint
  j = 1..i that moves link i, ``u_j = z_j x (I^i - O_j) / |...|`` is the direction in which
  the critical point moves when joint j turns, and

      tau_j += -k_i g_i (u_j . n_i) / max(dphi_i, dphi_min)

  with n_i the unit vector from I^i to I^b. The torque opposes every joint motion that
  brings the critical point toward the obstacle, in the plane of rotation of that joint.
  For a small margin, (u_j . n_i) / dphi_i ~ rho_i / delta_i (rho_i = |O_i I^i|, delta_i
  the ellipsoid clearance), so the law behaves like k rho / delta. When the ellipsoids
  overlap (delta_i < 0), dphi_i is taken as 0 (the torque saturates at k / dphi_min) and
  n_i is the outward normal of the link ellipsoid at I^i (equal to (I^b - I^i)/|.| just
  before contact, and with the right sign after it).
* ``"literal"`` (3.85-3.88 as printed). Only joint i, ``tau_i = k_lit g_i (n_i . u_r) /
  max(dphi_i, dphi_min)``, with X^i = I^i and X^b = I^b base-frame position vectors,
  dphi_i = angle(X^i, X^b) at the base origin (3.85), n_i = (X^b - X^i)/|.| and the
  printed choice u_r = (-(X^i_2 + X^i_3)/X^i_1, 1, 1)/|.| among the vectors perpendicular
  to X^i (3.87-3.88), which is not in the link's plane of rotation: its sign and size
  depend on the base coordinates. The thesis prints no gain (k_lit = 1 N m rad).

Both are multiplied by the influence gate g_i (:func:`puma_gym.avoidance.base.influence_gate`,
the thesis segment distance D_i < D0_i = 0.4 m, smooth over the last 5 cm) so they are
exactly zero outside the influence zone. Units: k in N m rad, angles rad, torques N m.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.avoidance.base import (
    INFLUENCE_GATE_WIDTH,
    AvoidanceKind,
    AvoidanceMethod,
    _per_link,
    _positive,
    influence_gate,
)
from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, INFLUENCE_DISTANCE
from puma_gym.task.obstacle import (
    AVOIDANCE_LINKS,
    THESIS_LINK_ELLIPSOID_AXES,
    ArmGeometry,
    Obstacle,
    Vec3,
    _add,
    _arm_geometry,
    _cross3,
    _dot,
    _link_ellipsoid_frames,
    _link_segments,
    _mul,
    _norm,
    _pairs_with_sphere,
    _sub,
)

__all__ = [
    "TORQUE_GAIN",
    "LITERAL_TORQUE_GAIN",
    "MIN_ANGULAR_MARGIN",
    "READINGS",
    "RepulsiveTorques",
    "gain_calibration",
]

READINGS: tuple[str, str] = ("consistent", "literal")
"""Accepted values of ``reading``."""

TORQUE_GAIN: dict[int, float] = {2: 9.0, 3: 15.0}
"""k_i (N m rad) of the consistent reading: k2 = 9, k3 = 15.

SPEC **decide** (the thesis gives no gain). Calibrated so that method 2 has the torque
scale of method 1 at the same distance: over 300 random configurations (q uniform in
[-pi, pi]^6, seed 1) with the thesis distance D_i in [0.28, 0.32] m (the middle of the
influence zone), the median of |tau_method1,i| / |tau_method2,i(k=1)| (norms of the
torque due to link i alone) is 8.9 for link 2 (quartiles 2.9-14.9) and 15.5 for link 3
(8.2-23.0); see :func:`gain_calibration` (which reproduces these numbers). The spread
reflects the different shapes of the two laws (1/D^3-like against 1/dphi).
"""

LITERAL_TORQUE_GAIN: float = 1.0
"""k_lit (N m rad) of the literal reading: the thesis's 3.86 has no gain (tau = 1/dphi ...)."""

MIN_ANGULAR_MARGIN: float = 0.01
"""dphi_min (rad): the margin below which 1/dphi saturates (and its value on overlap).

SPEC **decide**: the law k / dphi diverges at contact. 0.01 rad (0.57 deg) is below the
5 % quantile of the margins met in the calibration set (0.015 rad for link 2, 0.08 rad for
link 3), so it does not change the law where it is used; it caps each joint's torque at
k_i / 0.01 (900 N m for link 2, 1500 N m for link 3), i.e. beyond the joint limits, which
the plant's torque saturation then applies (method 1 has the same behaviour at contact).
"""


class RepulsiveTorques(AvoidanceMethod):
    """Method 2, repulsive torques from ellipsoids. ``kind == "torque"``.

    Parameters: ``reading`` ("consistent" | "literal"), ``gain`` (N m rad; scalar or
    ``{2: .., 3: ..}``; default :data:`TORQUE_GAIN` for "consistent",
    :data:`LITERAL_TORQUE_GAIN` for "literal"), ``d0`` (m, influence distance on the thesis
    segment distance, default 0.4 m), ``gate_width`` (m, default
    :data:`~puma_gym.avoidance.base.INFLUENCE_GATE_WIDTH`; 0 = step), ``min_angle``
    (rad, dphi_min, default :data:`MIN_ANGULAR_MARGIN`), ``link_axes`` (``{2: (a,a,a),
    3: (a,a,a)}`` in m^-2, default the printed Ae2, Ae3), ``solver`` ("secular", default:
    Newton root of the secular equation 3.45; or "eigen": the thesis's smallest real
    eigenvalue of the 6x6 H (3.58)). Both give the same multiplier (tested to 1e-9
    relative); "secular" is the default because it costs about 40 us per call against
    about 90 us for the LAPACK eigenvalue route.
    """

    name: ClassVar[str] = "repulsive_torques"
    kind: ClassVar[AvoidanceKind] = "torque"

    def __init__(
        self,
        obstacle: Obstacle | None = None,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        *,
        reading: Literal["consistent", "literal"] = "consistent",
        gain: float | dict[int, float] | None = None,
        d0: float | dict[int, float] | None = None,
        gate_width: float = INFLUENCE_GATE_WIDTH,
        min_angle: float = MIN_ANGULAR_MARGIN,
        link_axes: dict[int, ArrayLike] | None = None,
        solver: Literal["eigen", "secular"] = "secular",
    ):
        super().__init__(obstacle, tool_length)
        if reading not in READINGS:
            raise ValueError(f"reading must be one of {READINGS}, got {reading!r}")
        if solver not in ("eigen", "secular"):
            raise ValueError(f"solver must be 'eigen' or 'secular', got {solver!r}")
        self.reading: str = reading
        self.solver: Literal["eigen", "secular"] = solver
        if gain is None:
            gain = dict(TORQUE_GAIN) if reading == "consistent" else LITERAL_TORQUE_GAIN
        self.gain = _per_link(gain, "gain", allow_zero=True)
        self.d0 = _per_link(INFLUENCE_DISTANCE if d0 is None else d0, "d0")
        self.gate_width = _positive(gate_width, "gate_width", allow_zero=True)
        self.min_angle = _positive(min_angle, "min_angle")
        axes = THESIS_LINK_ELLIPSOID_AXES if link_axes is None else link_axes
        if not isinstance(axes, dict) or set(axes) != {2, 3}:
            raise ValueError(
                f"link_axes must map links 2 and 3 to 3 values (m^-2), got {link_axes!r}"
            )
        arr = np.array([np.asarray(axes[i], dtype=np.float64) for i in AVOIDANCE_LINKS])
        if arr.shape != (2, 3) or not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
            raise ValueError(f"link_axes must be positive finite (m^-2), got {link_axes!r}")
        self.link_axes: dict[int, tuple[float, ...]] = {
            i: tuple(float(x) for x in arr[k]) for k, i in enumerate(AVOIDANCE_LINKS)
        }
        self._axes: tuple[Vec3, Vec3] = (
            (float(arr[0, 0]), float(arr[0, 1]), float(arr[0, 2])),
            (float(arr[1, 0]), float(arr[1, 1]), float(arr[1, 2])),
        )
        self._gain = tuple(self.gain[i] for i in AVOIDANCE_LINKS)
        self._d0 = tuple(self.d0[i] for i in AVOIDANCE_LINKS)

    def params(self) -> dict[str, Any]:
        """All parameters (plain values) for provenance."""
        return {
            "obstacle": self.obstacle,
            "tool_length": self.tool_length,
            "reading": self.reading,
            "gain": dict(self.gain),
            "d0": dict(self.d0),
            "gate_width": self.gate_width,
            "min_angle": self.min_angle,
            "link_axes": dict(self.link_axes),
            "solver": self.solver,
        }

    def terms(self, q: ArrayLike) -> dict[str, Any]:
        """Diagnostics, as arrays with rows for links 2, 3: ``gate``, ``segment_distance``
        (m), ``link_point`` I^i (m), ``obstacle_point`` I^b (m), ``clearance`` (m, signed
        ellipsoid-pair distance), ``margin`` dphi (rad); and ``torque`` (N m, (6,))."""
        geo = _arm_geometry(as_joint_vector(q, "q").tolist())
        tau, diag = self._evaluate(geo, full=True)
        out: dict[str, Any] = {k: np.array(v) for k, v in diag.items()}
        out["torque"] = np.array(tau)
        return out

    def torque(self, q: ArrayLike, qd: ArrayLike | None = None) -> NDArray[np.float64]:
        """tau_s (N m, (6,)); exactly zero when D2 >= D02 and D3 >= D03."""
        geo = _arm_geometry(as_joint_vector(q, "q").tolist())
        return np.array(self._evaluate(geo, full=False)[0])

    def _evaluate(self, geo: ArmGeometry, full: bool) -> tuple[list[float], dict[str, list[Any]]]:
        c = self.obstacle._c
        o, z = geo.origins, geo.axes
        segs = _link_segments(geo, c)
        gates = [
            influence_gate(seg[0], self._d0[k], self.gate_width) for k, seg in enumerate(segs)
        ]
        tau = [0.0] * 6
        diag: dict[str, list[Any]] = {}
        if not full and gates[0] == 0.0 and gates[1] == 0.0:
            return tau, diag
        centres, rots = _link_ellipsoid_frames(geo)
        if full:
            links = [0, 1]
        else:
            links = [k for k in (0, 1) if gates[k] > 0.0]
        pairs = _pairs_with_sphere(
            [centres[k] for k in links],
            [self._axes[k] for k in links],
            [rots[k] for k in links],
            c,
            self.obstacle.radius,
            self.solver,
        )
        margins = [0.0, 0.0]
        for k, (il, ib, delta) in zip(links, pairs, strict=True):
            i = AVOIDANCE_LINKS[k]
            if self.reading == "consistent":
                oi = o[i - 1]
                if delta > 0.0:
                    gap = _sub(ib, il)
                    n = _mul(1.0 / _norm(gap), gap)
                    margins[k] = _angle(_sub(il, oi), _sub(ib, oi))
                else:
                    # Overlap: outward normal of the link ellipsoid at I^i, margin 0.
                    ex, ey, ez = rots[k]
                    w = _sub(il, centres[k])
                    ax = self._axes[k]
                    n = _add(
                        _add(_mul(ax[0] * _dot(ex, w), ex), _mul(ax[1] * _dot(ey, w), ey)),
                        _mul(ax[2] * _dot(ez, w), ez),
                    )
                    n = _mul(1.0 / _norm(n), n)
                if gates[k] == 0.0:
                    continue
                scale = -self._gain[k] * gates[k] / max(margins[k], self.min_angle)
                for j in range(i):
                    w = _cross3(z[j], _sub(il, o[j]))
                    wn = _norm(w)
                    if wn > 1e-12:
                        tau[j] += scale * _dot(w, n) / wn
            else:
                margins[k] = _angle(il, ib) if delta > 0.0 else 0.0
                if gates[k] == 0.0:
                    continue
                gap = _sub(ib, il)
                gn = _norm(gap)
                n = _mul(1.0 / gn, gap) if gn > 0.0 else (0.0, 0.0, 0.0)
                if abs(il[0]) > 1e-12:
                    ur = (-(il[1] + il[2]) / il[0], 1.0, 1.0)
                else:
                    ur = (1.0, 0.0, 0.0)
                ur = _mul(1.0 / _norm(ur), ur)
                tau[i - 1] += self._gain[k] * gates[k] * _dot(n, ur) / max(
                    margins[k], self.min_angle
                )
        if full:
            diag = {
                "gate": gates,
                "segment_distance": [seg[0] for seg in segs],
                "link_point": [p[0] for p in pairs],
                "obstacle_point": [p[1] for p in pairs],
                "clearance": [p[2] for p in pairs],
                "margin": margins,
            }
        return tau, diag


def gain_calibration(
    link: int,
    band: tuple[float, float] = (0.28, 0.32),
    samples: int = 300,
    seed: int = 1,
    obstacle: Obstacle | None = None,
) -> dict[str, float]:
    """Ratio |tau_1| / |tau_2(k=1)| of method 1 to method 2 (consistent) torques for ``link``.

    Configurations q ~ U[-pi, pi]^6 (``seed``) are kept while the thesis distance of
    ``link`` is within ``band`` (m) until ``samples`` are found; only pairs whose
    ellipsoids do not overlap enter the statistics. Both methods see only ``link`` (the
    other link's gain is 0). Returns the median and quartiles of the ratio (N m rad): the
    calibrated k_i. Used to set :data:`TORQUE_GAIN`.
    """
    from puma_gym.avoidance.repulsive_forces import THESIS_NU, RepulsiveForces

    if link not in AVOIDANCE_LINKS:
        raise ValueError(f"link must be 2 or 3, got {link!r}")
    other = 5 - link
    m1 = RepulsiveForces(obstacle, nu={link: THESIS_NU[link], other: 0.0})
    m2 = RepulsiveTorques(obstacle, gain={link: 1.0, other: 0.0}, min_angle=1e-6)
    rng = np.random.default_rng(seed)
    k = link - 2
    ratios = []
    found = 0
    while found < samples:
        q = rng.uniform(-np.pi, np.pi, 6)
        geo = _arm_geometry(q.tolist())
        d = _link_segments(geo, m2.obstacle._c)[k][0]
        if not band[0] <= d <= band[1]:
            continue
        found += 1
        tau2, diag = m2._evaluate(geo, full=True)
        if diag["clearance"][k] <= 0.0:
            continue
        ratios.append(float(np.linalg.norm(m1.torque(q)) / np.linalg.norm(tau2)))
    q25, med, q75 = np.quantile(ratios, [0.25, 0.5, 0.75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75), "n": len(ratios)}


def _angle(a: Vec3, b: Vec3) -> float:
    """Angle (rad) between two 3-vectors, robust near 0 and pi (atan2 form of 3.68)."""
    return math.atan2(_norm(_cross3(a, b)), _dot(a, b))
