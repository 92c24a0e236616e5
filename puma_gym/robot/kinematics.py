"""Forward kinematics, Jacobians, ZYZ Euler angles and task definitions of the PUMA 560.

Pure numpy (no simulator).

Frames (modified DH, see :mod:`puma_gym.robot.params`): index 0 is the base frame, index
i = 1..6 is link i's frame (origin O_i on joint axis i, z_i = joint axis i), index 7 is the
tool frame T (frame 6 translated by ``tool_length`` along z6). All positions are in metres
in the base frame 0 unless stated otherwise; all angles in radians, angular rates in rad/s.

Orientation (SPEC section 1, thesis Annex 1): ZYZ Euler angles of the tool rotation
``R = Rz(alpha) Ry(beta) Rz(gamma)``, ``alpha = atan2(R23, R13)``,
``beta = atan2(sqrt(R31^2 + R32^2), R33)`` in [0, pi], ``gamma = atan2(R32, -R31)``.
alpha and beta depend only on the approach vector (third column of R); gamma is the roll
about it. Euler rates: ``omega = E(alpha, beta) phi_dot`` (base-frame angular velocity),
singular at sin(beta) = 0.

Tasks (``TASKS``; SPEC section 3, docs/DESIGN.md):

* ``"thesis"``: X = (x, y, z, alpha, beta) of the tool point; gamma free. The null space of
  the 5 x 6 task Jacobian is joint 6 alone (alpha, beta fix the approach vector, hence the
  wrist centre, hence joints 1-3; joint 6 turns about the approach vector, through the
  tool point).
* ``"vertical_free"``: X = (x, y, z, beta, gamma); alpha free. Left-multiplying R by
  Rz(theta) changes alpha only, so the free motion is a rotation of the whole tool about
  the world vertical through the tool point; the wrist centre moves on a circle of radius
  ``tool_length * sin(beta)`` and joints 1-3 move.
* ``"position"``: X = (x, y, z); three redundant DOF (the wrist centre moves on a sphere of
  radius ``tool_length`` about the tool point).

Speed: the environment calls these at 1 kHz. Every task function has a ``*_from_frames``
variant taking the array returned by :func:`frames`, and :func:`task_state` computes
X, X_dot, J and J_dot qd from one FK evaluation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Final, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.params import (
    DEFAULT_TOOL_LENGTH,
    MDH_A_PREV,
    MDH_ALPHA_PREV,
    MDH_D,
    N_JOINTS,
    validate_tool_length,
)

__all__ = [
    "axis_rotations",
    "TOOL_FRAME",
    "TASKS",
    "EULER_SINGULARITY_TOL",
    "EulerSingularityError",
    "TaskState",
    "as_joint_vector",
    "mdh_transform",
    "reach_bound",
    "frames",
    "joint_origins",
    "tool_pose",
    "geometric_jacobian",
    "geometric_jacobian_from_frames",
    "point_jacobian",
    "wrap_angle",
    "rotation_z",
    "rotation_y",
    "euler_zyz",
    "euler_to_rotation",
    "euler_rate_matrix",
    "euler_rate_matrix_inverse",
    "check_task",
    "task_dim",
    "task_angle_indices",
    "task_coordinates",
    "task_coordinates_from_frames",
    "task_jacobian",
    "task_jacobian_from_frames",
    "task_jacobian_dot_qd",
    "task_jacobian_dot_qd_from_frames",
    "task_error",
    "task_state",
    "tool_twist_and_bias_from_frames",
]

TOOL_FRAME: Final[int] = 7
"""Index of the tool frame in the array returned by :func:`frames`."""

TASKS: Final[tuple[str, ...]] = ("thesis", "vertical_free", "position")
"""Names of the task definitions (see the module docstring)."""

_TASK_DIM: Final[dict[str, int]] = {"thesis": 5, "vertical_free": 5, "position": 3}

_TASK_EULER: Final[dict[str, tuple[int, ...]]] = {
    "thesis": (0, 1),  # (alpha, beta)
    "vertical_free": (1, 2),  # (beta, gamma)
    "position": (),
}
"""Which ZYZ Euler angles (0 = alpha, 1 = beta, 2 = gamma) follow the position rows."""

EULER_SINGULARITY_TOL: Final[float] = 1e-9
"""|sin(beta)| below which the Euler-rate matrix E is treated as singular (task Jacobians
with angle rows are then undefined and raise :class:`EulerSingularityError`). 1e-9 is far
below any usable configuration (beta = 1e-9 rad) and far above rounding (1e-16)."""


class EulerSingularityError(ValueError):
    """The ZYZ Euler-rate matrix is singular (sin(beta) = 0): angle rates are undefined."""


# ----------------------------------------------------------------------------------------
# Validation helpers
# ----------------------------------------------------------------------------------------


def as_joint_vector(q: ArrayLike, name: str = "q") -> NDArray[np.float64]:
    """Return ``q`` as a finite float64 array of shape (6,), or raise ValueError naming ``name``."""
    try:
        arr = np.asarray(q, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of 6 finite numbers, got {q!r}") from None
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"{name} must have shape (6,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def _as_vector(x: ArrayLike, n: int, name: str) -> NDArray[np.float64]:
    """Return ``x`` as a finite float64 array of shape (n,), or raise ValueError naming it."""
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of {n} finite numbers, got {x!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def _as_rotation(R: ArrayLike, name: str = "R") -> NDArray[np.float64]:
    """Return the 3x3 rotation part of ``R`` ((3,3) or homogeneous (4,4)), finite, float64."""
    try:
        arr = np.asarray(R, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a 3x3 rotation matrix, got {R!r}") from None
    if arr.shape == (4, 4):
        arr = arr[:3, :3]
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3) (or (4, 4)), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def _as_finite_float(x: float, name: str) -> float:
    try:
        value = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number, got {x!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {x!r}")
    return value


def check_task(task: str) -> str:
    """Return ``task`` if it is one of :data:`TASKS`, else raise ValueError naming ``task``."""
    if not isinstance(task, str) or task not in _TASK_DIM:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    return task


def task_dim(task: str) -> int:
    """Dimension m of the task vector X: 5 for "thesis" and "vertical_free", 3 for "position"."""
    return _TASK_DIM[check_task(task)]


def task_angle_indices(task: str) -> tuple[int, ...]:
    """Indices, in the task vector X, of its angle coordinates (wrapped in errors)."""
    n_ang = len(_TASK_EULER[check_task(task)])
    return tuple(range(3, 3 + n_ang))


# ----------------------------------------------------------------------------------------
# Forward kinematics and geometric Jacobians
# ----------------------------------------------------------------------------------------


def mdh_transform(alpha_prev: float, a_prev: float, theta: float, d: float) -> NDArray[np.float64]:
    """Homogeneous transform ``Rx(alpha_prev) Tx(a_prev) Rz(theta) Tz(d)`` (4x4)."""
    ca, sa = np.cos(alpha_prev), np.sin(alpha_prev)
    ct, st = np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a_prev],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _constant_parts() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Constant factors of each link transform: ``Rx(alpha_{i-1}) Tx(a_{i-1})`` and ``Tz(d_i)``.

    cos/sin of the twists are rounded to 15 decimals so that cos(+-pi/2) is exactly 0
    (``mdh_transform`` gives 6e-17; the difference is far below every tolerance used).
    """
    fixed = np.array(
        [mdh_transform(MDH_ALPHA_PREV[i], MDH_A_PREV[i], 0.0, 0.0) for i in range(N_JOINTS)]
    )
    fixed = np.round(fixed, 15)
    moving = np.tile(np.eye(4), (N_JOINTS, 1, 1))
    moving[:, 2, 3] = MDH_D
    fixed.setflags(write=False)
    moving.setflags(write=False)
    return fixed, moving


_FIXED, _MOVING = _constant_parts()


def frames(q: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH) -> NDArray[np.float64]:
    """World (base-frame) poses of frames 0..6 and the tool frame, shape (8, 4, 4).

    ``frames(q)[i]`` maps coordinates in frame i to base coordinates; i = 7 is the tool.
    ``q`` (rad) is validated with :func:`as_joint_vector`, ``tool_length`` (m) with
    :func:`puma_gym.robot.params.validate_tool_length`.
    """
    qv = as_joint_vector(q)
    l6 = validate_tool_length(tool_length)
    ct, st = np.cos(qv), np.sin(qv)
    rz = _MOVING.copy()  # Rz(q_i) Tz(d_i)
    rz[:, 0, 0] = ct
    rz[:, 1, 1] = ct
    rz[:, 0, 1] = -st
    rz[:, 1, 0] = st
    loc = _FIXED @ rz
    out = np.empty((8, 4, 4))
    out[0] = np.eye(4)
    out[1] = loc[0]
    for i in range(1, N_JOINTS):
        np.matmul(out[i], loc[i], out=out[i + 1])
    out[TOOL_FRAME] = out[6]
    out[TOOL_FRAME, :3, 3] += l6 * out[6, :3, 2]
    return out


def joint_origins(q: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH) -> NDArray[np.float64]:
    """Origins O_0..O_6 and the tool point O_T in the base frame (m), shape (8, 3)."""
    return frames(q, tool_length)[:, :3, 3].copy()


def reach_bound(tool_length: float = DEFAULT_TOOL_LENGTH) -> float:
    """An upper bound (m) of the distance from the base origin to any joint origin, to
    any point of a link and to the tool point, over every q: frame i's origin is frame
    i-1's plus ``a_{i-1}`` along one unit axis and ``d_i`` along another, and the tool point
    is O_6 plus ``tool_length`` along z6, so the triangle inequality gives sum |a| + sum |d|
    + tool_length (tested against random configurations)."""
    return float(np.abs(MDH_A_PREV).sum() + np.abs(MDH_D).sum() + abs(float(tool_length)))


def tool_pose(q: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH) -> NDArray[np.float64]:
    """Pose of the tool frame in the base frame, 4x4 homogeneous matrix."""
    return frames(q, tool_length)[TOOL_FRAME].copy()


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise cross product of two (n, 3) arrays (faster than np.cross for small n)."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=1)


def _jacobian_from_frames(
    fr: NDArray[np.float64], link: int, point: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Geometric Jacobian (6x6) of a point rigidly attached to frame ``link`` (1..7)."""
    jac = np.zeros((6, N_JOINTS))
    n_moving = min(link, N_JOINTS)
    z = fr[1 : n_moving + 1, :3, 2]
    o = fr[1 : n_moving + 1, :3, 3]
    jac[:3, :n_moving] = _cross(z, point - o).T
    jac[3:, :n_moving] = z.T
    return jac


def geometric_jacobian_from_frames(fr: NDArray[np.float64]) -> NDArray[np.float64]:
    """Geometric Jacobian (6, 6) of the tool point from precomputed :func:`frames`."""
    return _jacobian_from_frames(fr, TOOL_FRAME, fr[TOOL_FRAME, :3, 3])


def geometric_jacobian(
    q: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH
) -> NDArray[np.float64]:
    """Geometric Jacobian of the tool point, base frame, shape (6, 6).

    Rows: (vx, vy, vz, wx, wy, wz) (m/s and rad/s per rad/s); column j is
    ``[z_j x (P_T - O_j); z_j]`` with z_j and O_j joint j's own axis and origin (modified
    DH, frame j).
    """
    return geometric_jacobian_from_frames(frames(q, tool_length))


def point_jacobian(
    q: ArrayLike, link: int, point: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH
) -> NDArray[np.float64]:
    """Linear-velocity Jacobian (3, 6) of a world point rigidly attached to link ``link``.

    ``link`` in 1..6 (or 7 for the tool frame, same as 6). ``point`` is given in the base
    frame at configuration ``q``. Columns of joints beyond ``link`` are zero.
    """
    if not 1 <= int(link) <= TOOL_FRAME:
        raise ValueError(f"link must be in 1..7, got {link!r}")
    p = np.asarray(point, dtype=np.float64)
    if p.shape != (3,):
        raise ValueError(f"point must have shape (3,), got {p.shape}")
    fr = frames(q, tool_length)
    return _jacobian_from_frames(fr, int(link), p)[:3]


def tool_twist_and_bias_from_frames(
    fr: NDArray[np.float64], qd: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Tool-point twist ``J qd`` and bias acceleration ``Jdot qd`` (both (6,), base frame).

    ``fr`` from :func:`frames`, ``qd`` (rad/s). Returns ``(twist, bias)`` with
    ``twist = (v_T, omega)`` (m/s, rad/s) and ``bias = (a_T, omega_dot)`` at ``qdd = 0``
    (m/s^2, rad/s^2), i.e. the exact time derivative of the geometric Jacobian along the
    motion, times ``qd``. Exact formula (no finite differences):

    * ``omega_j = sum_{k <= j} qd_k z_k`` (angular velocity of frame j), ``zdot_j = omega_j x z_j``;
    * ``r_j = P_T - O_j``, ``rdot_j = v_T - v_{O_j} = omega_j x r_j + sum_{k > j} qd_k z_k x r_k``;
    * ``Jv_dot qd = sum_j qd_j (zdot_j x r_j + z_j x rdot_j)``, ``Jw_dot qd = sum_j qd_j zdot_j``.
    """
    _, twist, bias = _tool_kinematics(fr, as_joint_vector(qd, "qd"))
    return twist, bias


def _tool_kinematics(
    fr: NDArray[np.float64], qdv: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Geometric Jacobian (6, 6), twist (6,) and bias (6,) of the tool point, batched crosses."""
    z = fr[1:7, :3, 2]
    r = fr[TOOL_FRAME, :3, 3] - fr[1:7, :3, 3]
    w = qdv[:, None] * z  # qd_j z_j
    omega = np.cumsum(w, axis=0)  # omega_j, angular velocity of frame j
    first = _cross(np.vstack([z, omega, omega]), np.vstack([r, r, z]))
    zxr, wxr, zdot = first[:6], first[6:12], first[12:]
    c = zxr * qdv[:, None]  # qd_j z_j x r_j: contribution of joint j to v_T
    v_tool = c.sum(axis=0)
    tail = v_tool - np.cumsum(c, axis=0)  # sum_{k > j} c_k
    rdot = wxr + tail
    second = _cross(np.vstack([zdot, w]), np.vstack([r, rdot]))
    a_bias = (second[:6] * qdv[:, None]).sum(axis=0) + second[6:].sum(axis=0)
    wdot_bias = (zdot * qdv[:, None]).sum(axis=0)
    jac = np.empty((6, N_JOINTS))
    jac[:3] = zxr.T
    jac[3:] = z.T
    twist = np.concatenate([v_tool, omega[-1]])
    bias = np.concatenate([a_bias, wdot_bias])
    return jac, twist, bias


# ----------------------------------------------------------------------------------------
# Angles and ZYZ Euler angles
# ----------------------------------------------------------------------------------------


@overload
def wrap_angle(x: float) -> float: ...
@overload
def wrap_angle(x: NDArray[np.float64]) -> NDArray[np.float64]: ...
def wrap_angle(x: float | ArrayLike) -> float | NDArray[np.float64]:
    """Wrap angle(s) ``x`` (rad) to (-pi, pi]. Scalars give a float, arrays an array."""
    arr = np.asarray(x, dtype=np.float64)
    out = np.pi - np.mod(np.pi - arr, 2.0 * np.pi)
    # np.mod(-tiny, 2 pi) rounds to 2 pi, which would give -pi: map it back to +pi
    out = np.where(out <= -np.pi, out + 2.0 * np.pi, out)
    if out.ndim == 0:
        return float(out)
    return out


def rotation_z(theta: float) -> NDArray[np.float64]:
    """Rotation matrix Rz(theta) (3x3), theta in rad."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_y(theta: float) -> NDArray[np.float64]:
    """Rotation matrix Ry(theta) (3x3), theta in rad."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def axis_rotations(axis: str, a: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotations (n, 3, 3) by the angles ``a`` (n,) rad about the base axis ``axis``
    (``"x"``, ``"y"`` or ``"z"``): the vectorised :func:`rotation_z` / :func:`rotation_y`
    and their x twin (the planner's orientation offsets, the foresight gate's)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    rows = {
        "x": [[o, z, z], [z, c, -s], [z, s, c]],
        "y": [[c, z, s], [z, o, z], [-s, z, c]],
        "z": [[c, -s, z], [s, c, z], [z, z, o]],
    }[axis]
    return np.moveaxis(np.array(rows), -1, 0)  # (n, 3, 3)


def _euler_unchecked(R: NDArray[np.float64]) -> NDArray[np.float64]:
    sb = math.hypot(R[2, 0], R[2, 1])
    beta = math.atan2(sb, R[2, 2])
    if sb > 1e-12:
        alpha = math.atan2(R[1, 2], R[0, 2])
        gamma = math.atan2(R[2, 1], -R[2, 0])
    elif R[2, 2] > 0.0:  # beta = 0: R = Rz(alpha + gamma); convention alpha = 0
        alpha, gamma = 0.0, math.atan2(R[1, 0], R[0, 0])
    else:  # beta = pi: R = Rz(alpha - gamma) Ry(pi); convention alpha = 0
        alpha, gamma = 0.0, math.atan2(R[0, 1], R[1, 1])
    return np.array([alpha, beta, gamma])


def euler_zyz(R: ArrayLike) -> NDArray[np.float64]:
    """ZYZ Euler angles (alpha, beta, gamma) (rad) of a rotation ``R = Rz(a) Ry(b) Rz(g)``.

    Thesis formulas (Annex 1): ``alpha = atan2(R23, R13)``,
    ``beta = atan2(sqrt(R31^2 + R32^2), R33)`` in [0, pi], ``gamma = atan2(R32, -R31)``;
    alpha, gamma in (-pi, pi]. ``R`` is (3, 3), or (4, 4) homogeneous (its rotation part).
    At the representation singularity sin(beta) < 1e-12 only alpha + gamma (beta = 0) or
    alpha - gamma (beta = pi) is defined: alpha = 0 is returned.

    ``atan2(-0.0, x < 0)`` is -pi; that angle is returned as pi (the same rotation), so
    alpha and gamma are always in (-pi, pi]. (The task coordinates, computed by the same
    formulas bit for bit as the compiled kernels of ``puma_gym.fast``, keep atan2's -pi
    there: the task error wraps angle differences to (-pi, pi], so it does not matter.)
    """
    phi = _euler_unchecked(_as_rotation(R))
    for i in (0, 2):
        if phi[i] == -math.pi:
            phi[i] = math.pi
    return phi


def euler_to_rotation(alpha: float, beta: float, gamma: float) -> NDArray[np.float64]:
    """Rotation ``Rz(alpha) Ry(beta) Rz(gamma)`` (3x3), angles in rad (inverse of euler_zyz)."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    cg, sg = math.cos(gamma), math.sin(gamma)
    return np.array(
        [
            [ca * cb * cg - sa * sg, -ca * cb * sg - sa * cg, ca * sb],
            [sa * cb * cg + ca * sg, -sa * cb * sg + ca * cg, sa * sb],
            [-sb * cg, sb * sg, cb],
        ]
    )


def euler_rate_matrix(alpha: float, beta: float) -> NDArray[np.float64]:
    """E(alpha, beta) (3x3) with ``omega = E (alpha_dot, beta_dot, gamma_dot)``.

    omega is the base-frame angular velocity (rad/s). Columns: z0, Rz(alpha) y0 and the
    approach vector: ``E = [[0, -Sa, Ca Sb], [0, Ca, Sa Sb], [1, 0, Cb]]``;
    ``det E = -sin(beta)`` (singular at sin(beta) = 0).
    """
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    return np.array([[0.0, -sa, ca * sb], [0.0, ca, sa * sb], [1.0, 0.0, cb]])


def euler_rate_matrix_inverse(alpha: float, beta: float) -> NDArray[np.float64]:
    """E^-1(alpha, beta) (3x3), closed form: ``phi_dot = E^-1 omega``.

    Rows: alpha_dot = (-Ca Cb/Sb, -Sa Cb/Sb, 1) . omega, beta_dot = (-Sa, Ca, 0) . omega,
    gamma_dot = (Ca/Sb, Sa/Sb, 0) . omega. Raises :class:`EulerSingularityError` if
    |sin(beta)| < :data:`EULER_SINGULARITY_TOL`.
    """
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    if abs(sb) < EULER_SINGULARITY_TOL:
        raise EulerSingularityError(
            f"beta = {beta!r} rad: sin(beta) = {sb:.3g}, the ZYZ Euler-rate matrix is singular"
        )
    return np.array([[-ca * cb / sb, -sa * cb / sb, 1.0], [-sa, ca, 0.0], [ca / sb, sa / sb, 0.0]])


def _euler_rate_derivative_times(
    alpha: float, beta: float, phid: NDArray[np.float64]
) -> NDArray[np.float64]:
    """``Edot phi_dot`` (3,) where ``Edot = dE/dt`` along ``phi_dot = (ad, bd, gd)``."""
    ca, sa = math.cos(alpha), math.sin(alpha)
    cb, sb = math.cos(beta), math.sin(beta)
    ad, bd, gd = float(phid[0]), float(phid[1]), float(phid[2])
    return np.array(
        [
            -ca * ad * bd + (-sa * sb * ad + ca * cb * bd) * gd,
            -sa * ad * bd + (ca * sb * ad + sa * cb * bd) * gd,
            -sb * bd * gd,
        ]
    )


# ----------------------------------------------------------------------------------------
# Tasks
# ----------------------------------------------------------------------------------------


def _check_frames(fr: NDArray[np.float64]) -> NDArray[np.float64]:
    if not isinstance(fr, np.ndarray) or fr.shape != (8, 4, 4):
        shape = getattr(fr, "shape", None)
        raise ValueError(f"fr must be the (8, 4, 4) array returned by frames(), got shape {shape}")
    return fr


def task_coordinates_from_frames(fr: NDArray[np.float64], task: str) -> NDArray[np.float64]:
    """Task vector X (m,) from precomputed :func:`frames` (see :func:`task_coordinates`)."""
    idx = _TASK_EULER[check_task(task)]
    _check_frames(fr)
    pos = fr[TOOL_FRAME, :3, 3]
    if not idx:
        return pos.copy()
    phi = _euler_unchecked(fr[TOOL_FRAME, :3, :3])
    return np.concatenate([pos, phi[list(idx)]])


def task_coordinates(
    q: ArrayLike, task: str, tool_length: float = DEFAULT_TOOL_LENGTH
) -> NDArray[np.float64]:
    """Task vector X of configuration ``q``: shape (5,) or (3,).

    "thesis": (x, y, z, alpha, beta); "vertical_free": (x, y, z, beta, gamma);
    "position": (x, y, z). Position of the tool point in the base frame (m), ZYZ Euler
    angles of the tool frame (rad, see :func:`euler_zyz`).
    """
    check_task(task)
    return task_coordinates_from_frames(frames(q, tool_length), task)


def _angle_rows(
    fr: NDArray[np.float64], idx: tuple[int, ...]
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, float]:
    """Selected rows of E^-1 at the tool orientation, and (alpha, beta)."""
    phi = _euler_unchecked(fr[TOOL_FRAME, :3, :3])
    alpha, beta = float(phi[0]), float(phi[1])
    einv = euler_rate_matrix_inverse(alpha, beta)
    return einv, einv[list(idx)], alpha, beta


def task_jacobian_from_frames(fr: NDArray[np.float64], task: str) -> NDArray[np.float64]:
    """Task Jacobian (m, 6) from precomputed :func:`frames` (see :func:`task_jacobian`)."""
    idx = _TASK_EULER[check_task(task)]
    _check_frames(fr)
    jg = geometric_jacobian_from_frames(fr)
    if not idx:
        return jg[:3].copy()
    _, rows, _, _ = _angle_rows(fr, idx)
    return np.vstack([jg[:3], rows @ jg[3:]])


def task_jacobian(
    q: ArrayLike, task: str, tool_length: float = DEFAULT_TOOL_LENGTH
) -> NDArray[np.float64]:
    """Analytic task Jacobian dX/dq, shape (m, 6) (m/rad and rad/rad).

    Position rows are the linear rows of the geometric Jacobian; angle rows are the
    corresponding rows of ``E^-1 Jw`` (Euler rates from the angular velocity). Raises
    :class:`EulerSingularityError` (a ValueError) at sin(beta) = 0 for tasks with angles.
    """
    check_task(task)
    return task_jacobian_from_frames(frames(q, tool_length), task)


def task_jacobian_dot_qd_from_frames(
    fr: NDArray[np.float64], qd: ArrayLike, task: str
) -> NDArray[np.float64]:
    """``Jdot qd`` (m,) from precomputed :func:`frames` (see :func:`task_jacobian_dot_qd`)."""
    return task_state_from_frames(fr, qd, task).Jdot_qd


def task_jacobian_dot_qd(
    q: ArrayLike, qd: ArrayLike, task: str, tool_length: float = DEFAULT_TOOL_LENGTH
) -> NDArray[np.float64]:
    """Task bias acceleration ``Jdot(q, qd) qd`` (m,), i.e. ``Xdd`` when ``qdd = 0``.

    Exact (no finite differences): position rows are the tool point's bias acceleration
    (:func:`tool_twist_and_bias_from_frames`); angle rows are selected from
    ``phi_dd = E^-1 (omega_dot_bias - Edot phi_dot)`` with ``phi_dot = E^-1 omega``.
    Units m/s^2 and rad/s^2 for ``qd`` in rad/s.
    """
    check_task(task)
    return task_state_from_frames(frames(q, tool_length), qd, task).Jdot_qd


@dataclass(frozen=True)
class TaskState:
    """Task kinematics at (q, qd) from one FK evaluation.

    Attributes: ``X`` (m,) task coordinates; ``X_dot`` (m,) = J qd; ``J`` (m, 6);
    ``Jdot_qd`` (m,); ``frames`` (8, 4, 4) from :func:`frames`; ``J_geometric`` (6, 6).
    """

    task: str
    X: NDArray[np.float64]
    X_dot: NDArray[np.float64]
    J: NDArray[np.float64]
    Jdot_qd: NDArray[np.float64]
    frames: NDArray[np.float64]
    J_geometric: NDArray[np.float64]


def task_state_from_frames(fr: NDArray[np.float64], qd: ArrayLike, task: str) -> TaskState:
    """:class:`TaskState` from precomputed :func:`frames` and joint velocities ``qd`` (rad/s)."""
    idx = _TASK_EULER[check_task(task)]
    _check_frames(fr)
    qdv = as_joint_vector(qd, "qd")
    jg, twist, bias = _tool_kinematics(fr, qdv)
    pos = fr[TOOL_FRAME, :3, 3].copy()
    if not idx:
        return TaskState(task, pos, twist[:3], jg[:3].copy(), bias[:3], fr, jg)
    sel = list(idx)
    phi = _euler_unchecked(fr[TOOL_FRAME, :3, :3])
    alpha, beta = float(phi[0]), float(phi[1])
    einv = euler_rate_matrix_inverse(alpha, beta)
    phid = einv @ twist[3:]
    phidd = einv @ (bias[3:] - _euler_rate_derivative_times(alpha, beta, phid))
    J = np.vstack([jg[:3], einv[sel] @ jg[3:]])
    return TaskState(
        task,
        np.concatenate([pos, phi[sel]]),
        np.concatenate([twist[:3], phid[sel]]),
        J,
        np.concatenate([bias[:3], phidd[sel]]),
        fr,
        jg,
    )


def task_state(
    q: ArrayLike, qd: ArrayLike, task: str, tool_length: float = DEFAULT_TOOL_LENGTH
) -> TaskState:
    """X, X_dot, J, Jdot qd (and the frames) at (q, qd) from a single FK evaluation."""
    check_task(task)
    return task_state_from_frames(frames(q, tool_length), qd, task)


def task_error(X_d: ArrayLike, X: ArrayLike, task: str) -> NDArray[np.float64]:
    """Task error ``X_d - X`` (m,), angle coordinates wrapped to (-pi, pi] (m and rad)."""
    m = task_dim(task)
    xd = _as_vector(X_d, m, "X_d")
    x = _as_vector(X, m, "X")
    e = xd - x
    if m > 3:
        e[3:] = wrap_angle(e[3:])
    return e
