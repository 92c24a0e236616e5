"""Forward kinematics and Jacobians of the PUMA 560, pure numpy (no simulator).

Frames (modified DH, see :mod:`puma_gym.robot.params`): index 0 is the base frame, index
i = 1..6 is link i's frame (origin O_i on joint axis i, z_i = joint axis i), index 7 is the
tool frame T (frame 6 translated by ``tool_length`` along z6). All positions are in metres
in the base frame 0 unless stated otherwise; all angles in radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.robot.params import (
    DEFAULT_TOOL_LENGTH,
    MDH_A_PREV,
    MDH_ALPHA_PREV,
    MDH_D,
    N_JOINTS,
)

__all__ = [
    "as_joint_vector",
    "mdh_transform",
    "frames",
    "joint_origins",
    "tool_pose",
    "geometric_jacobian",
    "point_jacobian",
]

TOOL_FRAME: int = 7
"""Index of the tool frame in the array returned by :func:`frames`."""


def as_joint_vector(q: ArrayLike, name: str = "q") -> NDArray[np.float64]:
    """Return ``q`` as a finite float64 array of shape (6,), or raise ValueError naming ``name``."""
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"{name} must have shape (6,), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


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


def frames(q: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH) -> NDArray[np.float64]:
    """World (base-frame) poses of frames 0..6 and the tool frame, shape (8, 4, 4).

    ``frames(q)[i]`` maps coordinates in frame i to base coordinates; i = 7 is the tool.
    """
    qv = as_joint_vector(q)
    out = np.empty((8, 4, 4))
    out[0] = np.eye(4)
    for i in range(N_JOINTS):
        out[i + 1] = out[i] @ mdh_transform(MDH_ALPHA_PREV[i], MDH_A_PREV[i], qv[i], MDH_D[i])
    tool = np.eye(4)
    tool[2, 3] = tool_length
    out[TOOL_FRAME] = out[6] @ tool
    return out


def joint_origins(q: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH) -> NDArray[np.float64]:
    """Origins O_0..O_6 and the tool point O_T in the base frame (m), shape (8, 3)."""
    return frames(q, tool_length)[:, :3, 3].copy()


def tool_pose(q: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH) -> NDArray[np.float64]:
    """Pose of the tool frame in the base frame, 4x4 homogeneous matrix."""
    return frames(q, tool_length)[TOOL_FRAME].copy()


def _jacobian_from_frames(
    fr: NDArray[np.float64], link: int, point: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Geometric Jacobian (6x6) of a point rigidly attached to frame ``link`` (1..7)."""
    jac = np.zeros((6, N_JOINTS))
    n_moving = min(link, N_JOINTS)
    for j in range(n_moving):
        z = fr[j + 1, :3, 2]
        o = fr[j + 1, :3, 3]
        jac[:3, j] = np.cross(z, point - o)
        jac[3:, j] = z
    return jac


def geometric_jacobian(
    q: ArrayLike, tool_length: float = DEFAULT_TOOL_LENGTH
) -> NDArray[np.float64]:
    """Geometric Jacobian of the tool point, base frame, shape (6, 6).

    Rows: (vx, vy, vz, wx, wy, wz); column j is ``[z_j x (P_T - O_j); z_j]`` with z_j and
    O_j joint j's own axis and origin (modified DH, frame j).
    """
    fr = frames(q, tool_length)
    return _jacobian_from_frames(fr, TOOL_FRAME, fr[TOOL_FRAME, :3, 3])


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
