"""Analytic inverse kinematics of the PUMA 560 and redundancy tools, pure numpy.

Derivation (modified-DH frames of :mod:`puma_gym.robot.params`; the thesis's Annex 2 is
OCR-garbled, so this is derived from the frames and verified by FK round trips in
``tests/robot/test_ik.py``). Notation: ``a2 = 0.4318``, ``a3 = -0.0203`` (thesis a3),
``d4 = 0.4331``, ``D = d2 + d3 = 0.1501`` m (shoulder offset along the joint-2 axis).

1. Wrist centre (origin of frames 4-6): ``P_w = P_T - l6 * z_T`` (the tool frame is frame 6
   translated by ``l6`` along z6).
2. Joints 1-3 place the wrist centre (SPEC 3.18):
   ``P_w = (C1 K - S1 D, S1 K + C1 D, Z)`` with ``K = C2 a2 + C23 a3 + S23 d4`` and
   ``Z = -S2 a2 + C23 d4 - S23 a3``.
   K is the wrist centre's horizontal reach along x1 = (C1, S1, 0):
   ``K = +-sqrt(px^2 + py^2 - D^2)`` (shoulder branch), then
   ``q1 = atan2(K py - D px, K px + D py)``.
   ``K^2 + Z^2 = a2^2 + a3^2 + d4^2 + 2 a2 (a3 C3 + d4 S3)``, so with
   ``rho = sqrt(a3^2 + d4^2)``, ``psi = atan2(a3, d4)``:
   ``sin(q3 + psi) = (K^2 + Z^2 - a2^2 - a3^2 - d4^2) / (2 a2 rho)`` (elbow branch picks
   ``q3 + psi = t`` or ``pi - t``, ``t = asin(...)``). Then with ``A = a2 + a3 C3 + d4 S3``,
   ``B = d4 C3 - a3 S3``: ``K = A C2 + B S2``, ``Z = B C2 - A S2``, so
   ``q2 = atan2(B K - A Z, A K + B Z)``.
3. Wrist: ``R36 = R03^T R_T = Ry(-q4) Rz(q5) Rx(pi/2) Rz(q6)``, whose third column is
   ``(C4 S5, -C5, S4 S5)`` and second row ``(S5 C6, -S5 S6, -C5)``:
   ``q5 = atan2(w sqrt(r13^2 + r33^2), -r23)``, ``q4 = atan2(w r33, w r13)``,
   ``q6 = atan2(-w r22, w r21)`` with ``w = +1`` (no flip) or ``-1`` (flip); the flipped
   solution is ``(q4 + pi, -q5, q6 + pi)``.

Branches (:class:`IKBranch`), defined by sign conditions on the configuration:

* shoulder ``"left"``  iff ``K >= 0``; ``"right"`` iff ``K < 0``. With ``D > 0`` the arm
  plane is offset by D to the left of x1 (seen from above, (-S1, C1) is x1 turned +90 deg):
  for ``K > 0`` the arm reaches forward along x1 with the upper arm on the left of the
  column, as a left human arm seen from behind; for ``K < 0`` it reaches backwards over
  the shoulder and the offset is on its right. (The thesis zero pose is "left".)
* elbow ``"up"`` iff ``sign(K) cos(q3 + psi) < 0`` (else ``"down"``): the elbow O3 lies
  above the straight line from the shoulder O2 to the wrist centre, in the vertical arm
  plane. (Derivation: the cross product of O2->P_w with O2->O3 in the arm plane is
  ``-a2 rho cos(q3 + psi)``.) The thesis zero pose is "down" (forearm vertical, elbow at
  shoulder height).
* wrist ``"noflip"`` iff ``sin(q5) >= 0``; ``"flip"`` iff ``sin(q5) < 0``.

Boundaries between branches are the singularities: shoulder ``K = 0`` (wrist centre on the
vertical cylinder of radius ``D`` about axis 1: with the shoulder offset the wrist centre
never reaches axis 1 itself), elbow ``cos(q3 + psi) = 0`` (``q3 = pi/2 - psi ~ 1.6176`` rad
stretched, ``q3 = -pi/2 - psi ~ -1.5240`` rad folded; workspace boundary), wrist
``sin(q5) = 0``.

Joint limits are not modelled here (the thesis gives none); IK angles are in (-pi, pi].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.kinematics import (
    _as_finite_float,
    _as_vector,
    as_joint_vector,
    check_task,
    euler_to_rotation,
    euler_zyz,
    frames,
    joint_origins,
    task_coordinates_from_frames,
    task_dim,
    task_error,
    task_jacobian_from_frames,
    wrap_angle,
)
from puma_gym.robot.params import (
    DEFAULT_TOOL_LENGTH,
    MDH_A_PREV,
    MDH_ALPHA_PREV,
    MDH_D,
    validate_tool_length,
)

__all__ = [
    "IKBranch",
    "ALL_BRANCHES",
    "IKUnreachable",
    "SelfMotionReach",
    "A2",
    "A3",
    "D4",
    "SHOULDER_OFFSET",
    "ELBOW_PSI",
    "branch_of",
    "wrist_centre",
    "ik_solutions",
    "ik_all",
    "ik_pose",
    "ik_nearest",
    "arm_ik_batch",
    "wrist_ik_batch",
    "unwrap_to",
    "ik_task",
    "task_pose",
    "pseudo_inverse",
    "null_space_projector",
    "clik_step",
    "self_motion_reach",
]

# --- Geometry used by the closed form (from params, checked at import) -------------------
_EXPECTED_ALPHA = (0.0, -np.pi / 2, 0.0, np.pi / 2, -np.pi / 2, np.pi / 2)
if not (
    np.allclose(MDH_ALPHA_PREV, _EXPECTED_ALPHA, atol=1e-12)
    and MDH_A_PREV[0] == MDH_A_PREV[1] == MDH_A_PREV[4] == MDH_A_PREV[5] == 0.0
    and MDH_D[0] == MDH_D[4] == MDH_D[5] == 0.0
):  # pragma: no cover - guards the derivation against a change of params
    raise ImportError("puma_gym.robot.ik: the closed-form IK assumes the PUMA 560 MDH layout")

A2: Final[float] = float(MDH_A_PREV[2])
"""a2 (m), upper-arm length (params.MDH_A_PREV[2], Armstrong 1986)."""
A3: Final[float] = float(MDH_A_PREV[3])
"""Thesis a3 (m, negative), forearm offset (params.MDH_A_PREV[3], Armstrong 1986)."""
D4: Final[float] = float(MDH_D[3])
"""d4 (m), forearm length to the wrist centre (params.MDH_D[3], Armstrong 1986)."""
SHOULDER_OFFSET: Final[float] = float(MDH_D[1] + MDH_D[2])
"""D = d2 + d3 (m): offset of the arm plane from axis 1, along the joint-2 axis (params)."""
_RHO: Final[float] = math.hypot(A3, D4)
ELBOW_PSI: Final[float] = math.atan2(A3, D4)
"""psi = atan2(a3, d4) (rad, about -0.0468): the elbow is stretched at q3 = pi/2 - psi."""
_REACH_CONST: Final[float] = A2 * A2 + A3 * A3 + D4 * D4

_REACH_TOL: Final[float] = 1e-10
"""Slack (dimensionless, on sin(q3 + psi) and on (r^2 - D^2) in m^2) within which a target
on the workspace boundary is accepted and clipped; targets computed by FK of a boundary
configuration are off by rounding only (1e-16), so 1e-10 accepts them and nothing else."""
_WRIST_SINGULAR_TOL: Final[float] = 1e-12
"""|sin(q5)| below which q4 is taken from a hint (q4 and q6 are then only defined via
q4 + q6 or q4 - q6); above it q4 = atan2(S4 S5, C4 S5), whose error near the singularity
is absorbed by q6 (see ``_wrist``)."""
_ORTHONORMAL_TOL: Final[float] = 1e-6
"""Max |R^T R - I| accepted for a target rotation (allows float32-like noise, rejects
non-rotations)."""

Shoulder = Literal["left", "right"]
Elbow = Literal["up", "down"]
Wrist = Literal["noflip", "flip"]
_SHOULDERS: Final = ("left", "right")
_ELBOWS: Final = ("up", "down")
_WRISTS: Final = ("noflip", "flip")


class IKUnreachable(ValueError):
    """The target pose (or task vector) cannot be reached by the arm."""


@dataclass(frozen=True, slots=True)
class IKBranch:
    """One of the 8 IK solution branches; see the module docstring for the sign conditions.

    ``shoulder`` in {"left", "right"} (sign of the reach K), ``elbow`` in {"up", "down"}
    (elbow above/below the shoulder-wrist line), ``wrist`` in {"noflip", "flip"} (sign of
    sin q5). Construct directly, or with :meth:`coerce` from a tuple or a code like "lun".
    """

    shoulder: Shoulder = "left"
    elbow: Elbow = "up"
    wrist: Wrist = "noflip"

    def __post_init__(self) -> None:
        if self.shoulder not in _SHOULDERS:
            raise ValueError(f"branch shoulder must be one of {_SHOULDERS}, got {self.shoulder!r}")
        if self.elbow not in _ELBOWS:
            raise ValueError(f"branch elbow must be one of {_ELBOWS}, got {self.elbow!r}")
        if self.wrist not in _WRISTS:
            raise ValueError(f"branch wrist must be one of {_WRISTS}, got {self.wrist!r}")

    @classmethod
    def coerce(cls, branch: IKBranch | Sequence[str] | str) -> IKBranch:
        """An :class:`IKBranch` from itself, a 3-tuple of names, or a code such as "lun"/"rdf"."""
        if isinstance(branch, IKBranch):
            return branch
        if isinstance(branch, str):
            codes = {"l": "left", "r": "right", "u": "up", "d": "down", "n": "noflip", "f": "flip"}
            if len(branch) != 3 or any(c not in codes for c in branch.lower()):
                raise ValueError(
                    f"branch code must be 3 letters in (l|r)(u|d)(n|f), got {branch!r}"
                )
            s, e, w = (codes[c] for c in branch.lower())
            return cls(s, e, w)  # type: ignore[arg-type]
        try:
            s, e, w = branch
        except (TypeError, ValueError):
            raise ValueError(
                f"branch must be an IKBranch, a (shoulder, elbow, wrist) tuple or a code like "
                f"'lun', got {branch!r}"
            ) from None
        return cls(s, e, w)  # type: ignore[arg-type]

    @property
    def code(self) -> str:
        """Three-letter code, e.g. "lun" for (left, up, noflip)."""
        return self.shoulder[0] + self.elbow[0] + self.wrist[0]


ALL_BRANCHES: Final[tuple[IKBranch, ...]] = tuple(
    IKBranch(s, e, w) for s in _SHOULDERS for e in _ELBOWS for w in _WRISTS
)
"""The 8 branches, in the order of :func:`ik_all`'s result."""

BranchLike = IKBranch | Sequence[str] | str


# ----------------------------------------------------------------------------------------
# Branch classification and wrist centre
# ----------------------------------------------------------------------------------------


def branch_of(q: ArrayLike) -> IKBranch:
    """The branch of configuration ``q`` (rad), by the sign conditions of the module docstring."""
    qv = as_joint_vector(q)
    c2 = math.cos(qv[1])
    c23, s23 = math.cos(qv[1] + qv[2]), math.sin(qv[1] + qv[2])
    reach = c2 * A2 + c23 * A3 + s23 * D4
    shoulder: Shoulder = "left" if reach >= 0.0 else "right"
    sk = 1.0 if reach >= 0.0 else -1.0
    elbow: Elbow = "up" if sk * math.cos(qv[2] + ELBOW_PSI) < 0.0 else "down"
    wrist: Wrist = "noflip" if math.sin(qv[4]) >= 0.0 else "flip"
    return IKBranch(shoulder, elbow, wrist)


def _as_pose(T: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        arr = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 4x4 homogeneous transform, got {T!r}") from None
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    R = arr[:3, :3]
    if (
        np.max(np.abs(R.T @ R - np.eye(3))) > _ORTHONORMAL_TOL
        or np.linalg.det(R) < 0.0
        or np.max(np.abs(arr[3] - (0.0, 0.0, 0.0, 1.0))) > _ORTHONORMAL_TOL
    ):
        raise ValueError(f"{name} must be a homogeneous transform with a rotation part, got {arr}")
    return arr


def wrist_centre(
    T_tool: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH
) -> NDArray[np.float64]:
    """Wrist centre ``P_T - l6 z_T`` (m, base frame) of a tool pose ``T_tool`` (4x4)."""
    T = _as_pose(T_tool, "T_tool")
    l6 = validate_tool_length(tool_length)
    return T[:3, 3] - l6 * T[:3, 2]


# ----------------------------------------------------------------------------------------
# Closed-form solution
# ----------------------------------------------------------------------------------------


def _arm(
    pw: NDArray[np.float64], shoulder: str, elbow: str, name: str
) -> tuple[float, float, float]:
    """q1, q2, q3 placing the wrist centre at ``pw`` on the given shoulder/elbow branch."""
    px, py, pz = float(pw[0]), float(pw[1]), float(pw[2])
    D = SHOULDER_OFFSET
    k2 = px * px + py * py - D * D
    if k2 < -_REACH_TOL:
        raise IKUnreachable(
            f"{name} is unreachable: its wrist centre {pw.tolist()} is {math.hypot(px, py):.6g} m "
            f"from axis 1, inside the shoulder-offset cylinder of radius {D} m"
        )
    sk = 1.0 if shoulder == "left" else -1.0
    K = sk * math.sqrt(max(k2, 0.0))
    q1 = math.atan2(K * py - D * px, K * px + D * py)
    sin_e = (K * K + pz * pz - _REACH_CONST) / (2.0 * A2 * _RHO)
    if abs(sin_e) > 1.0 + _REACH_TOL:
        dist = math.hypot(K, pz)
        raise IKUnreachable(
            f"{name} is unreachable: its wrist centre {pw.tolist()} is {dist:.6g} m from the "
            f"shoulder in the arm plane, outside the reach annulus "
            f"[{abs(A2 - _RHO):.6g}, {A2 + _RHO:.6g}] m"
        )
    t = math.asin(min(1.0, max(-1.0, sin_e)))
    # up <=> sk cos(q3 + psi) < 0; cos(t) >= 0, cos(pi - t) <= 0.
    want_negative_cos = (elbow == "up") == (sk > 0.0)
    e = math.pi - t if want_negative_cos else t
    q3 = e - ELBOW_PSI
    c3, s3 = math.cos(q3), math.sin(q3)
    A = A2 + A3 * c3 + D4 * s3
    B = D4 * c3 - A3 * s3
    q2 = math.atan2(B * K - A * pz, A * K + B * pz)
    return q1, q2, q3


def _wrist(
    R: NDArray[np.float64], q1: float, q2: float, q3: float, q4_hint: float
) -> tuple[float, float, float]:
    """No-flip (sin q5 >= 0) wrist angles q4, q5, q6 for tool rotation ``R`` given q1..q3.

    q5 and q4 come from the approach vector in frame 3, ``(C4 S5, -C5, S4 S5)``; q6 is then
    solved from the full first column of ``R36`` (entries of size 1), not from
    ``(S5 C6, -S5 S6)``: near the wrist singularity those are tiny and q4 is ill
    conditioned, and this way any error in q4 is compensated in q6 (only q4 + q6 matters
    there). With ``B = Ry(-q4) Rz(q5) Rx(pi/2) = [[C4 C5, -S4, C4 S5], [S5, 0, -C5],
    [S4 C5, C4, S4 S5]]``, ``Rz(q6) = B^T R36``.
    """
    c1, s1 = math.cos(q1), math.sin(q1)
    c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
    # columns of R03 (axes of frame 3 in the base frame)
    x3 = (c1 * c23, s1 * c23, -s23)
    y3 = (-c1 * s23, -s1 * s23, -c23)
    z3 = (-s1, c1, 0.0)

    def dot(u: tuple[float, float, float], col: int) -> float:
        return u[0] * R[0, col] + u[1] * R[1, col] + u[2] * R[2, col]

    r13, r23, r33 = dot(x3, 2), dot(y3, 2), dot(z3, 2)
    n1, n2, n3 = dot(x3, 0), dot(y3, 0), dot(z3, 0)
    s5 = math.hypot(r13, r33)
    q5 = math.atan2(s5, -r23)
    q4 = math.atan2(r33, r13) if s5 > _WRIST_SINGULAR_TOL else q4_hint
    c4, s4 = math.cos(q4), math.sin(q4)
    c5, sn5 = math.cos(q5), math.sin(q5)
    cos6 = c4 * c5 * n1 + sn5 * n2 + s4 * c5 * n3
    sin6 = -s4 * n1 + c4 * n3
    q6 = math.atan2(sin6, cos6)
    return q4, q5, q6


def _solve(
    T: NDArray[np.float64], l6: float, b: IKBranch, q4_hint: float, name: str
) -> NDArray[np.float64]:
    pw = T[:3, 3] - l6 * T[:3, 2]
    q1, q2, q3 = _arm(pw, b.shoulder, b.elbow, name)
    q4, q5, q6 = _wrist(T[:3, :3], q1, q2, q3, q4_hint)
    if b.wrist == "flip":
        q4, q5, q6 = q4 + math.pi, -q5, q6 + math.pi
    return wrap_angle(np.array([q1, q2, q3, q4, q5, q6]))


def ik_pose(
    T_tool: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH, branch: BranchLike = IKBranch()
) -> NDArray[np.float64]:
    """Joint angles (6,) (rad, in (-pi, pi]) placing the tool frame at ``T_tool`` (4x4).

    ``branch``: an :class:`IKBranch`, a (shoulder, elbow, wrist) tuple or a code like
    "lun". Raises :class:`IKUnreachable` (a ValueError naming the target) if the pose is
    out of the workspace. At the wrist singularity (sin q5 = 0) q4 = 0 is chosen.
    """
    T = _as_pose(T_tool, "T_tool")
    l6 = validate_tool_length(tool_length)
    return _solve(T, l6, IKBranch.coerce(branch), 0.0, "target T_tool")


def ik_solutions(
    T_tool: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH, q4_hint: float = 0.0
) -> dict[IKBranch, NDArray[np.float64]]:
    """All 8 solutions keyed by branch (empty dict if the pose is unreachable).

    Reachability does not depend on the branch (both shoulder solutions have the same
    ``K^2``), so there are 8 solutions or none; at singularities some coincide.
    ``q4_hint`` (rad) is used for q4 at the wrist singularity.
    """
    T = _as_pose(T_tool, "T_tool")
    l6 = validate_tool_length(tool_length)
    hint = _as_finite_float(q4_hint, "q4_hint")
    try:
        return {b: _solve(T, l6, b, hint, "target T_tool") for b in ALL_BRANCHES}
    except IKUnreachable:
        return {}


def ik_all(
    T_tool: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH
) -> list[NDArray[np.float64]]:
    """All IK solutions (list of (6,) arrays, rad) in :data:`ALL_BRANCHES` order; [] if none."""
    return list(ik_solutions(T_tool, tool_length).values())


def ik_nearest(T_tool: ArrayLike, tool_length: float, q_ref: ArrayLike) -> NDArray[np.float64]:
    """The IK solution closest to ``q_ref`` (branch continuity along a trajectory).

    Distance: Euclidean norm of the wrapped joint difference. The result is unwrapped
    about ``q_ref`` (``q_ref + wrap(q - q_ref)``), so it is continuous along a path even when
    an angle crosses +-pi (it may lie outside (-pi, pi]). At the wrist singularity q4 is
    taken from ``q_ref``. Raises :class:`IKUnreachable` if the pose is unreachable.
    """
    ref = as_joint_vector(q_ref, "q_ref")
    sols = ik_solutions(T_tool, tool_length, q4_hint=float(ref[3]))
    if not sols:
        raise IKUnreachable(f"target T_tool is unreachable:\n{np.asarray(T_tool)}")
    best: NDArray[np.float64] | None = None
    best_d = math.inf
    for q in sols.values():
        dq = wrap_angle(q - ref)
        d = float(dq @ dq)
        if d < best_d:
            best, best_d = ref + dq, d
    assert best is not None
    return best


# ----------------------------------------------------------------------------------------
# Vectorised closed form (many poses at once, one branch)
# ----------------------------------------------------------------------------------------


def arm_ik_batch(pw: NDArray[np.float64], shoulder: str, elbow: str) -> NDArray[np.float64]:
    """q1..q3 (n, 3) rad placing the wrist centre at ``pw`` (n, 3) m on one shoulder/elbow
    branch: the closed form of :func:`_arm`, vectorised (the planner's and the foresight gate's;
    tested against :func:`ik_pose`). Unreachable points give NaN."""
    a2, a3, d4 = float(MDH_A_PREV[2]), float(MDH_A_PREV[3]), float(MDH_D[3])
    d = float(MDH_D[1] + MDH_D[2])
    rho = math.hypot(a3, d4)
    psi = math.atan2(a3, d4)
    px, py, pz = pw[:, 0], pw[:, 1], pw[:, 2]
    sk = 1.0 if shoulder == "left" else -1.0
    with np.errstate(invalid="ignore"):
        k = sk * np.sqrt(px * px + py * py - d * d)
        q1 = np.arctan2(k * py - d * px, k * px + d * py)
        sin_e = (k * k + pz * pz - (a2 * a2 + a3 * a3 + d4 * d4)) / (2.0 * a2 * rho)
        t = np.arcsin(np.where(np.abs(sin_e) <= 1.0, sin_e, np.nan))
    e = math.pi - t if (elbow == "up") == (sk > 0.0) else t
    q3 = e - psi
    c3, s3 = np.cos(q3), np.sin(q3)
    big_a = a2 + a3 * c3 + d4 * s3
    big_b = d4 * c3 - a3 * s3
    q2 = np.arctan2(big_b * k - big_a * pz, big_a * k + big_b * pz)
    return np.stack([q1, q2, q3], axis=1)


def unwrap_to(q: NDArray[np.float64], ref: NDArray[np.float64]) -> NDArray[np.float64]:
    """``q`` (rad) shifted by multiples of 2 pi to within pi of ``ref`` (same shape)."""
    return ref + (q - ref + np.pi) % (2.0 * np.pi) - np.pi


def wrist_ik_batch(rot: NDArray[np.float64], arm: NDArray[np.float64], flip: bool) -> NDArray[np.float64]:
    """q4..q6 (n, 3) rad for tool rotations ``rot`` (n, 3, 3) given q1..q3 ``arm`` (n, 3):
    the closed form of :func:`_wrist` (no-flip, then the flip identity q4 + pi, -q5,
    q6 + pi), vectorised (tested against :func:`ik_pose`)."""
    c1, s1 = np.cos(arm[:, 0]), np.sin(arm[:, 0])
    c23, s23 = np.cos(arm[:, 1] + arm[:, 2]), np.sin(arm[:, 1] + arm[:, 2])
    x3 = np.stack([c1 * c23, s1 * c23, -s23], axis=1)
    y3 = np.stack([-c1 * s23, -s1 * s23, -c23], axis=1)
    z3 = np.stack([-s1, c1, np.zeros_like(c1)], axis=1)
    r13, r23, r33 = (np.einsum("ij,ij->i", u, rot[:, :, 2]) for u in (x3, y3, z3))
    n1, n2, n3 = (np.einsum("ij,ij->i", u, rot[:, :, 0]) for u in (x3, y3, z3))
    s5 = np.hypot(r13, r33)
    q5 = np.arctan2(s5, -r23)
    q4 = np.arctan2(r33, r13)
    c4, s4, c5, sn5 = np.cos(q4), np.sin(q4), np.cos(q5), np.sin(q5)
    q6 = np.arctan2(-s4 * n1 + c4 * n3, c4 * c5 * n1 + sn5 * n2 + s4 * c5 * n3)
    if flip:
        q4, q5, q6 = q4 + np.pi, -q5, q6 + np.pi
    return np.stack([q4, q5, q6], axis=1)


# ----------------------------------------------------------------------------------------
# Task-level IK
# ----------------------------------------------------------------------------------------


def _free_dim(task: str) -> int:
    return {"thesis": 1, "vertical_free": 1, "position": 3}[task]


def task_pose(X: ArrayLike, task: str, free: float | ArrayLike) -> NDArray[np.float64]:
    """Tool pose (4x4) of task vector ``X`` completed by the free coordinate(s) ``free``.

    "thesis": X = (x, y, z, alpha, beta), free = gamma; "vertical_free":
    X = (x, y, z, beta, gamma), free = alpha; "position": X = (x, y, z), free =
    (alpha, beta, gamma). Metres and radians, ZYZ Euler angles.
    """
    check_task(task)
    x = _as_vector(X, task_dim(task), "X")
    if task == "position":
        a, b, g = (float(v) for v in _as_vector(free, 3, "free"))
    else:
        f = np.asarray(free, dtype=np.float64).reshape(-1)
        if f.shape != (1,) or not np.isfinite(f[0]):
            raise ValueError(f"free must be one finite angle (rad) for task {task!r}, got {free!r}")
        if task == "thesis":
            a, b, g = float(x[3]), float(x[4]), float(f[0])
        else:
            a, b, g = float(f[0]), float(x[3]), float(x[4])
    T = np.eye(4)
    T[:3, :3] = euler_to_rotation(a, b, g)
    T[:3, 3] = x[:3]
    return T


def ik_task(
    X: ArrayLike,
    task: str,
    tool_length: float,
    branch: BranchLike,
    free: float | ArrayLike,
) -> NDArray[np.float64]:
    """Joint angles (6,) realising task vector ``X`` with the free coordinate(s) ``free``.

    See :func:`task_pose` for ``free`` (gamma for "thesis", alpha for "vertical_free",
    (alpha, beta, gamma) for "position"). Raises :class:`IKUnreachable` naming ``X``.
    """
    T = task_pose(X, task, free)
    l6 = validate_tool_length(tool_length)
    return _solve(T, l6, IKBranch.coerce(branch), 0.0, f"target X = {np.asarray(X).tolist()}")


# ----------------------------------------------------------------------------------------
# Generalised inverse, null space, CLIK
# ----------------------------------------------------------------------------------------


def _as_jacobian(J: ArrayLike) -> NDArray[np.float64]:
    try:
        arr = np.asarray(J, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"J must be an (m, n) matrix, got {J!r}") from None
    if arr.ndim != 2 or arr.shape[0] > arr.shape[1] or arr.shape[0] == 0:
        raise ValueError(f"J must be an (m, n) matrix with 1 <= m <= n, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"J must be finite, got {arr}")
    return arr


def pseudo_inverse(J: ArrayLike, damping: float = 0.0) -> NDArray[np.float64]:
    """Right generalised inverse ``J+ = J^T (J J^T + damping^2 I)^-1`` (n, m) of an (m, n) J.

    ``damping = 0`` (default) is the thesis's exact pseudo-inverse (1.9-1.11), valid for a
    full-row-rank J. ``damping > 0`` (units of J's entries, e.g. 0.01) is the damped
    least-squares inverse: it bounds ``|J+|`` by ``1 / (2 damping)`` near singularities at
    the price of a task-space error of order ``damping^2 / sigma_min^2``, and then
    ``I - J+ J`` is no longer an exact projector. Raises ValueError if ``J J^T`` is
    singular with ``damping = 0``.
    """
    jac = _as_jacobian(J)
    lam = _as_finite_float(damping, "damping")
    if lam < 0.0:
        raise ValueError(f"damping must be >= 0, got {damping!r}")
    jjt = jac @ jac.T
    if lam > 0.0:
        jjt = jjt + lam * lam * np.eye(jac.shape[0])
    try:
        sol = np.linalg.solve(jjt, jac)  # (J J^T)^-1 J, J J^T symmetric
    except np.linalg.LinAlgError:
        raise ValueError("J is rank deficient (J J^T singular): use damping > 0") from None
    if not np.all(np.isfinite(sol)):
        raise ValueError("J is numerically rank deficient (J+ not finite): use damping > 0")
    return np.asarray(sol.T, dtype=np.float64)


def null_space_projector(J: ArrayLike, damping: float = 0.0) -> NDArray[np.float64]:
    """``I - J+ J`` (n, n): projector onto the null space of J (exact for damping = 0)."""
    jac = _as_jacobian(J)
    return np.eye(jac.shape[1]) - pseudo_inverse(jac, damping) @ jac


def clik_step(
    q: ArrayLike,
    X_d: ArrayLike,
    Xd_dot: ArrayLike,
    task: str,
    tool_length: float,
    dt: float,
    gain: float | ArrayLike,
    qs_dot: ArrayLike | None = None,
    damping: float = 0.0,
) -> NDArray[np.float64]:
    """One explicit-Euler step of closed-loop IK: ``q_next = q + dt * qd``.

    ``q`` is the configuration at time t, ``X_d`` and ``Xd_dot`` the reference at the same
    time t; the result is the configuration at t + dt.

    ``qd = J+ (Xd_dot + gain * e) + (I - J+ J) qs_dot`` with ``e = task_error(X_d, X(q))``
    (m, rad), ``Xd_dot`` (m/s, rad/s), ``gain`` (1/s; scalar or (m,)), ``dt`` (s, in
    (0, 0.1]), ``qs_dot`` (rad/s, (6,), optional self-motion velocity projected on the null
    space), ``damping`` as in :func:`pseudo_inverse`. The error decays as exp(-gain t)
    for ``gain * dt << 1``.
    """
    qv = as_joint_vector(q)
    check_task(task)
    m = task_dim(task)
    l6 = validate_tool_length(tool_length)
    step = _as_finite_float(dt, "dt")
    if not 0.0 < step <= 0.1:
        raise ValueError(f"dt must be a time step in seconds in (0, 0.1], got {dt!r}")
    xd = _as_vector(X_d, m, "X_d")
    xdd = _as_vector(Xd_dot, m, "Xd_dot")
    g = np.asarray(gain, dtype=np.float64)
    if g.shape not in ((), (m,)) or not np.all(np.isfinite(g)) or np.any(g < 0.0):
        raise ValueError(f"gain must be a finite non-negative scalar or ({m},) array, got {gain!r}")
    fr = frames(qv, l6)
    J = task_jacobian_from_frames(fr, task)
    e = task_error(xd, task_coordinates_from_frames(fr, task), task)
    Jp = pseudo_inverse(J, damping)
    qd = Jp @ (xdd + g * e)
    if qs_dot is not None:
        qs = as_joint_vector(qs_dot, "qs_dot")
        qd = qd + qs - Jp @ (J @ qs)
    return qv + step * qd


# ----------------------------------------------------------------------------------------
# Self-motion reach
# ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SelfMotionReach:
    """How far the links can move under pure self-motion (task fixed) from a configuration.

    ``o2``, ``o3``, ``o4``: maximum displacement (m) of joint origins O2, O3, O4 over the
    sampled self-motion manifold (same IK branch, connected to the start). ``link2`` /
    ``link3`` (properties): the max over the segment ends O2-O3 / O3-O4 (a rigid segment's
    points move at most as much as its farther end, since the displacement of a point on
    a segment is the interpolation of the ends' displacements for the thesis's
    straight-line links). ``wrist_circle_radius``: theoretical radius (m) of the wrist
    centre's locus (0, l6 sin(beta), l6 for thesis / vertical_free / position).
    ``n_samples`` sampled free-coordinate values, ``n_reachable`` of them reachable and
    connected to the start.
    """

    task: str
    o2: float
    o3: float
    o4: float
    wrist_circle_radius: float
    n_samples: int
    n_reachable: int

    @property
    def link2(self) -> float:
        """Max displacement (m) of link 2 (segment O2-O3)."""
        return max(self.o2, self.o3)

    @property
    def link3(self) -> float:
        """Max displacement (m) of link 3 (segment O3-O4)."""
        return max(self.o3, self.o4)


def _origins234(q: NDArray[np.float64], l6: float) -> NDArray[np.float64]:
    return joint_origins(q, l6)[2:5]


def self_motion_reach(
    q: ArrayLike,
    task: str,
    tool_length: float = DEFAULT_TOOL_LENGTH,
    n_samples: int = 72,
) -> SelfMotionReach:
    """Sweep the free coordinate(s) of ``task`` at fixed X(q) with the analytic IK on q's branch.

    "thesis": gamma over n_samples values in (-pi, pi] (only joint 6 moves: reach 0);
    "vertical_free": alpha over n_samples values, walking both ways from alpha(q) until
    the first unreachable sample (the wrist centre moves on a circle of radius
    l6 sin(beta)); "position": approach directions (alpha, beta) on an n_samples x
    n_samples/2 grid, the 4-connected reachable component containing q (gamma does not
    move O2-O4; the wrist centre moves on a sphere of radius l6). Displacements in m.
    """
    qv = as_joint_vector(q)
    check_task(task)
    l6 = validate_tool_length(tool_length)
    n = int(n_samples)
    if n != n_samples or n < 4:
        raise ValueError(f"n_samples must be an integer >= 4, got {n_samples!r}")
    branch = branch_of(qv)
    T0 = frames(qv, l6)[7]
    P = T0[:3, 3]
    a0, b0, g0 = (float(v) for v in euler_zyz(T0[:3, :3]))
    ref = _origins234(qv, l6)

    def disp(Rm: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Displacements of O2, O3, O4 at tool rotation Rm (tool point fixed), or None."""
        T = np.eye(4)
        T[:3, :3] = Rm
        T[:3, 3] = P
        try:
            qs = _solve(T, l6, branch, float(qv[3]), "self-motion sample")
        except IKUnreachable:
            return None
        return np.linalg.norm(_origins234(qs, l6) - ref, axis=1)

    if task in ("thesis", "vertical_free"):
        offsets = 2.0 * math.pi * np.arange(n) / n
        if task == "thesis":
            radius = 0.0
            samples = [disp(euler_to_rotation(a0, b0, g0 + float(o))) for o in offsets]
        else:
            radius = l6 * abs(math.sin(b0))
            samples = [disp(euler_to_rotation(a0 + float(o), b0, g0)) for o in offsets]
        # connected arc of the circle containing the start sample (index 0)
        keep = {0} if samples[0] is not None else set()
        for step in (1, -1):
            k = step
            while samples[k % n] is not None and (k % n) not in keep:
                keep.add(k % n)
                k += step
        cells: list[NDArray[np.float64] | None] = [samples[k] for k in keep]
        n_total = n
    else:
        radius = l6
        nb = max(2, n // 2)
        alphas = a0 + 2.0 * math.pi * np.arange(n) / n
        betas = math.pi * (np.arange(nb) + 0.5) / nb
        grid = {
            (i, j): disp(euler_to_rotation(float(a), float(b), g0))
            for i, a in enumerate(alphas)
            for j, b in enumerate(betas)
        }
        # 4-connected reachable component (alpha periodic) of the cell nearest q's approach
        j0 = int(np.argmin(np.abs(betas - b0)))
        seen = {(0, j0)} if grid[(0, j0)] is not None else set()
        stack = list(seen)
        while stack:
            i, j = stack.pop()
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                c = ((i + di) % n, j + dj)
                if 0 <= c[1] < nb and c not in seen and grid[c] is not None:
                    seen.add(c)
                    stack.append(c)
        cells = [grid[c] for c in seen]
        n_total = n * nb
    best = np.zeros(3)
    for d in cells:
        assert d is not None
        best = np.maximum(best, d)
    return SelfMotionReach(
        task=task,
        o2=float(best[0]),
        o3=float(best[1]),
        o4=float(best[2]),
        wrist_circle_radius=float(radius),
        n_samples=n_total,
        n_reachable=len(cells),
    )
