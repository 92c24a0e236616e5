"""Joint reference generation for the joint-space controllers (thesis Remark 4.1, SPEC 7).

The task reference ``X_d(t), Xd_dot(t), Xdd_d(t)`` (m, rad; task of
:data:`puma_gym.robot.kinematics.TASKS`) is turned into a joint reference
``q_d, qd_d, qdd_d`` (rad, rad/s, rad/s^2) at each control step. Two modes:

``mode="thesis"`` (Remark 4.1, R4.1.3-R4.1.5), the default::

    q_d   = IK(X_d)                       analytic IK, nearest solution (branch continuity)
    qd_d  = J+(q_d) Xd_dot + qs_dot       qs_dot: self-motion (avoidance method 3, residual)
    qdd_d = J+ (Xdd_d - Jdot qd0) + N Jdot^T (J J^T)^-1 Xd_dot,   qd0 = J+ Xd_dot

``qdd_d`` is the exact time derivative of ``qd0 = J+(q_d(t)) Xd_dot(t)`` along the reference
(``d(J+)/dt = N Jdot^T (J J^T)^-1 - J+ Jdot J+``, N = I - J+ J, Jdot at (q_d, qd0)); it is
chosen over a finite difference of qd_d because a backward difference lags by half a step
and a central one needs the future. Two consequences, both documented choices:

* The self-motion ``qs_dot`` enters only the velocity reference: it is not integrated
  into q_d, so the controller's ``lambda e`` pulls it back (net offset ~ qs_dot / lambda)
  *provided the sliding mode holds*, i.e. ``K_i >= m_i lambda_i |qs_i|``; otherwise the
  joint drifts at ``qs_i - K_i / (m_i lambda_i)`` (see ``tests/baselines/test_smc.py``);
  its own derivative is not added to qdd_d (a learned residual may change step to step;
  differentiating it would inject its noise into the torques).
* For the "thesis" task the null-space term ``N Jdot^T (J J^T)^-1 Xd_dot`` is identically
  zero (the 6th column of J is identically zero: X does not depend on q6, and N = e6 e6^T),
  and it is skipped; for the other tasks it is computed with a central difference of J.

IK and the free coordinate (``free_coordinate``, **decide**). The task leaves gamma
("thesis"), alpha ("vertical_free") or (alpha, beta, gamma) ("position") free; the IK needs a
value. Options:

* ``"min_norm"`` (default): the free coordinate of the configuration predicted by the
  minimum-norm velocity, ``q_pred = q_d(t - h) + h qd0 + h^2 / 2 qdd0``. Then q_d follows the
  minimum-norm (J+) joint path exactly on the task manifold and ``dq_d/dt = qd0``: the
  position and velocity references agree. For the "thesis" task this keeps q6 at its
  initial value exactly (J+ Xd_dot has no joint-6 component).
* ``"hold"``: the free coordinate keeps its initial value (gamma of the initial
  configuration). Literal, but inconsistent with ``qd_d = J+ Xd_dot``: the tool roll gamma
  is a world angle, so holding it while alpha and beta move turns q6, whose reference
  velocity is zero; a joint-space controller then carries a joint-6 error of about
  ``(dq6/dt) / lambda_6``.
* ``"trajectory"``: the trajectory's own free coordinate when it provides one: the extra
  coordinates of full-pose samples (x, y, z, alpha, beta, gamma), else
  ``trajectory.free(t)`` (or ``trajectory.gamma_d(t)`` for the "thesis" task); same caveat
  unless the trajectory's free coordinate was designed along the J+ path (the
  reconstructed thesis trajectory's gamma_d keeps q6 within 3e-4 rad of constant).

``mode="clik"`` (closed-loop inverse kinematics; consistent mode, self-motion accumulates)::

    q_d(0) = IK(X_d(0));   q_d(t + h) = q_d + h qd_d + h^2 / 2 qdd_d   (2nd-order Taylor)
    qd_d   = J+ (Xd_dot + K e) + N qs_dot,   e = X_d - X(q_d)   (angles wrapped)
    qdd_d  = J+ (r_dot - Jdot qd_d) + N Jdot^T (J J^T)^-1 (r - J qs_dot) + N qs_ddot,
             r = Xd_dot + K e,   r_dot = Xdd_d + K (Xd_dot - J qd_d)

This ``qdd_d`` is the exact time derivative of ``qd_d`` (``tests/baselines/
test_reference.py`` checks it against a central difference): the row-space part because
J qd_d = r; ``N Jdot^T (J J^T)^-1 (r - J qs_dot)`` is ``d(J+)/dt r + d(N)/dt qs_dot``
(``d(J+)/dt = N Jdot^T (J J^T)^-1 - J+ Jdot J+``, ``d(N)/dt = -d(J+)/dt J - J+ Jdot``, their
``J+ Jdot`` parts folded into ``J+ Jdot qd_d``); ``N qs_ddot`` needs the input's derivative,
which only the caller knows: ``qs_ddot`` (e.g. the slope of the env's ramped self-motion
input), else it is taken as 0 (a held input). Without it a joint-space controller is fed
an acceleration short by ``N qs_ddot`` and lags the reference in the wrist joints (the
residual agent's tracking error, docs/notes/agents_results.md). ``clik_gain`` K (1/s,
default 100: a 10 ms time constant, K h = 0.1 at 1 kHz) removes the integration drift and
the second-order task drift of the self-motion.

Time: :meth:`JointReferenceGenerator.reset` returns the reference at the trajectory's start
(t = 0 s); each later :meth:`~JointReferenceGenerator.step` advances
the internal state over ``h = t - t_prev`` (normally the control period ``dt``). A call at the
same t again recomputes the reference (e.g. with another qs_dot) without advancing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.control.base import Reference
from puma_gym.robot.ik import IKBranch, branch_of, ik_nearest, ik_pose, ik_task, task_pose
from puma_gym.robot.kinematics import (
    as_joint_vector,
    check_task,
    euler_zyz,
    frames,
    geometric_jacobian_from_frames,
    task_coordinates_from_frames,
    task_dim,
    task_error,
    task_jacobian_from_frames,
    task_state_from_frames,
    wrap_angle,
)
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, validate_tool_length

__all__ = ["TrajectoryLike", "JointReferenceGenerator", "MODES", "FREE_COORDINATE_MODES"]

Vec = NDArray[np.float64]

MODES = ("thesis", "clik")
"""Reference-generation modes (see module docstring)."""

FREE_COORDINATE_MODES = ("min_norm", "hold", "trajectory")
"""How the thesis-mode IK fixes the task's free coordinate(s) (see module docstring)."""

_FREE_EULER: dict[str, tuple[int, ...]] = {
    "thesis": (2,),
    "vertical_free": (0,),
    "position": (0, 1, 2),
}
"""Indices of the ZYZ Euler angles (alpha, beta, gamma) left free by each task."""

_POSE_INDEX: dict[str, list[int]] = {
    "thesis": [0, 1, 2, 3, 4],
    "vertical_free": [0, 1, 2, 4, 5],
    "position": [0, 1, 2],
}
"""Task coordinates within a full-pose sample (x, y, z, alpha, beta, gamma)."""

_JDOT_FD_STEP = 1e-6
"""Joint displacement (rad) of the central difference giving Jdot^T y (null-space term)."""


@runtime_checkable
class TrajectoryLike(Protocol):
    """A task reference: ``sample(t) -> (X_d, Xd_dot, Xdd_d)`` (m, m/s, m/s^2 / rad...)."""

    def sample(self, t: float) -> tuple[ArrayLike, ArrayLike, ArrayLike]: ...


def free_coordinates(fr: Vec, task: str) -> Vec:
    """The free coordinate(s) (rad) of the tool frame in ``fr`` (from :func:`frames`)."""
    phi = euler_zyz(fr[7, :3, :3])
    return phi[list(_FREE_EULER[task])]


def _free_arg(free: Vec, task: str) -> float | Vec:
    return free if task == "position" else float(free[0])


_IK_CONTINUITY_TOL = 0.2
"""Largest joint jump (rad) accepted from the one-branch IK between two control steps;
beyond it (a branch change near a singularity) the 8-solution :func:`ik_nearest` is used."""


def ik_continuous(T_tool: Vec, tool_length: float, q_ref: Vec) -> Vec:
    """IK solution continuous with ``q_ref`` (rad): ``q_ref``'s branch, unwrapped about it.

    Same result as :func:`puma_gym.robot.ik.ik_nearest` away from branch boundaries, at a
    quarter of the cost (one branch instead of eight); falls back to it if the one-branch
    solution jumps by more than ``_IK_CONTINUITY_TOL``.
    """
    q = ik_pose(T_tool, tool_length, branch_of(q_ref))
    dq = wrap_angle(q - q_ref)
    if float(np.max(np.abs(dq))) > _IK_CONTINUITY_TOL:
        return ik_nearest(T_tool, tool_length, q_ref)
    return q_ref + dq


class JointReferenceGenerator:
    """Joint reference ``q_d, qd_d, qdd_d`` from a task trajectory (see module docstring).

    Args:
        trajectory: object with ``sample(t) -> (X_d, Xd_dot, Xdd_d)``, either of the task's
            dimension m or full poses (x, y, z, alpha, beta, gamma) as
            :class:`puma_gym.task.trajectory.Trajectory` gives (the task's coordinates are
            then selected and the others are the trajectory's free coordinates).
        task: task name (``kinematics.TASKS``), default "thesis".
        tool_length: l6 (m).
        mode: ``"thesis"`` (IK each step, Remark 4.1) or ``"clik"`` (integrated CLIK).
        branch: IK branch used at reset when no ``q0`` is given (an ``IKBranch``, a tuple,
            or a code like "ldn"); default the trajectory's ``ik_branch``, else "lun".
        clik_gain: K (1/s) of the CLIK task-error feedback, > 0, scalar or m entries.
        free_coordinate: thesis-mode IK free coordinate: "min_norm" (default), "hold" or
            "trajectory".
        free0: initial free coordinate(s) (rad) when ``reset`` gets no ``q0``; ``None`` = the
            trajectory's (its gamma_d(0) for the thesis task) if it has one, else 0.
        fast: use the compiled path (:mod:`puma_gym.fast.reference`, numba): same
            reference to rounding, several times cheaper. The numpy path stays the ground
            truth (``tests/fast``); any error the compiled step reports (unreachable
            target, Euler singularity) is re-run on the numpy path, which raises it.
            Settable later (``gen.fast = True``). The parameters above are read when the
            compiled path is built: change them only with ``fast`` off.
    """

    def __init__(
        self,
        trajectory: TrajectoryLike,
        task: str = "thesis",
        tool_length: float = DEFAULT_TOOL_LENGTH,
        mode: Literal["thesis", "clik"] = "thesis",
        branch: IKBranch | Sequence[str] | str | None = None,
        clik_gain: float | Sequence[float] | ArrayLike = 100.0,
        free_coordinate: Literal["min_norm", "hold", "trajectory"] = "min_norm",
        free0: float | Sequence[float] | None = None,
        fast: bool = False,
        velocity_jacobian: Literal["euler_task", "geometric_rows"] = "euler_task",
    ) -> None:
        if not callable(getattr(trajectory, "sample", None)):
            raise TypeError("trajectory must have a sample(t) -> (X_d, Xd_dot, Xdd_d) method")
        self.trajectory = trajectory
        self.task = check_task(task)
        self.m = task_dim(task)
        self.tool_length = validate_tool_length(tool_length)
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        self.mode = mode
        if branch is None:
            branch = getattr(trajectory, "ik_branch", None) or IKBranch()
        self.branch = IKBranch.coerce(branch)
        k = np.asarray(clik_gain, dtype=np.float64)
        if k.ndim == 0:
            k = np.full(self.m, float(k))
        if k.shape != (self.m,) or not np.all(np.isfinite(k)) or np.any(k <= 0.0):
            raise ValueError(
                f"clik_gain must be a positive finite scalar or have {self.m} entries, got "
                f"{np.asarray(clik_gain).tolist()}"
            )
        self.clik_gain = k
        if free_coordinate not in FREE_COORDINATE_MODES:
            raise ValueError(
                f"free_coordinate must be one of {FREE_COORDINATE_MODES}, got {free_coordinate!r}"
            )
        if free_coordinate == "trajectory" and self._trajectory_free(0.0) is None:
            raise ValueError(
                "free_coordinate='trajectory' needs a trajectory with full poses, or free(t) "
                "(or gamma_d(t) for the thesis task)"
            )
        self.free_coordinate = free_coordinate
        # issue 15, hypothesis 3 (puma_gym.readings, field reference_jacobian): the J of
        # qd_d = J+ Xd_dot is the exact task Jacobian, or the thesis's geometric rows
        # (vx, vy, vz, wx, wy) applied to the (alpha, beta) rates (thesis mode and task only)
        if velocity_jacobian not in ("euler_task", "geometric_rows"):
            raise ValueError(
                "velocity_jacobian must be 'euler_task' or 'geometric_rows', "
                f"got {velocity_jacobian!r}"
            )
        if velocity_jacobian == "geometric_rows" and (mode != "thesis" or self.task != "thesis"):
            raise ValueError("velocity_jacobian='geometric_rows' needs mode='thesis', task='thesis'")
        self.velocity_jacobian = velocity_jacobian
        n_free = len(_FREE_EULER[self.task])
        if free0 is None:
            self.free0: Vec | None = None
        else:
            f0 = np.atleast_1d(np.asarray(free0, dtype=np.float64))
            if f0.shape != (n_free,) or not np.all(np.isfinite(f0)):
                raise ValueError(f"free0 must have {n_free} finite angle(s) in rad, got {free0!r}")
            self.free0 = f0
        self._t: float | None = None
        self._q: Vec = np.zeros(6)
        self._qd0: Vec = np.zeros(6)
        self._qdd0: Vec = np.zeros(6)
        self._qd: Vec = np.zeros(6)
        self._qdd: Vec = np.zeros(6)
        self._free_hold: Vec = np.zeros(n_free)
        self._free_prev: Vec = np.zeros(n_free)
        self._ready = False
        self._fast: Any = None
        self.fast = fast

    # --- compiled path -----------------------------------------------------------------
    @property
    def fast(self) -> bool:
        """Whether :meth:`step` runs the compiled path (see the class docstring)."""
        return self._fast is not None

    @fast.setter
    def fast(self, value: bool) -> None:
        if value and self.velocity_jacobian != "euler_task":
            raise ValueError("fast=True has no compiled velocity_jacobian='geometric_rows'")
        if value and self._fast is None:
            from puma_gym.fast.reference import ReferenceKernel

            self._fast = ReferenceKernel(self)
        elif not value and self._fast is not None:
            self._fast.unpack()
            self._fast = None

    def _sync(self) -> None:
        """Bring the numpy attributes up to date with the compiled path's state."""
        if self._fast is not None:
            self._fast.unpack()

    # --- trajectory helpers ------------------------------------------------------------
    def _sample_full(self, t: float) -> tuple[Vec, Vec, Vec, Vec | None]:
        """``(X_d, Xd_dot, Xdd_d, free)`` at t: the task's coordinates and, if the
        trajectory gives them, the free coordinate(s) (rad) of its full pose."""
        raw = self.trajectory.sample(t)
        x, xd, xdd = (np.asarray(v, dtype=np.float64).reshape(-1) for v in raw)
        free: Vec | None = None
        if x.shape == (6,) and xd.shape == (6,) and xdd.shape == (6,):
            idx = _POSE_INDEX[self.task]
            free = x[[3 + k for k in _FREE_EULER[self.task]]]
            x, xd, xdd = x[idx], xd[idx], xdd[idx]
        else:
            free = self._attribute_free(t)
        for name, v in (("X_d", x), ("Xd_dot", xd), ("Xdd_d", xdd)):
            if v.shape != (self.m,) or not np.all(np.isfinite(v)):
                raise ValueError(
                    f"trajectory.sample({t}) {name} must be {self.m} (task) or 6 (pose) "
                    f"finite values, got {v}"
                )
        return x, xd, xdd, free

    def _attribute_free(self, t: float) -> Vec | None:
        for attr in ("free", "gamma_d") if self.task == "thesis" else ("free",):
            f = getattr(self.trajectory, attr, None)
            if f is None:
                continue
            value = f(t) if callable(f) else f
            return np.atleast_1d(np.asarray(value, dtype=np.float64))
        return None

    def _trajectory_free(self, t: float) -> Vec | None:
        return self._sample_full(t)[3]

    def _sample(self, t: float) -> tuple[Vec, Vec, Vec]:
        x, xd, xdd, _ = self._sample_full(t)
        return x, xd, xdd

    # --- kinematic pieces --------------------------------------------------------------
    def _jdot_t_y(self, q: Vec, qdot: Vec, y: Vec) -> Vec:
        """``Jdot(q, qdot)^T y`` by a central difference of J along qdot (rad, rad/s)."""
        speed = float(np.linalg.norm(qdot))
        if speed == 0.0:
            return np.zeros(6)
        h = _JDOT_FD_STEP / speed
        jp = task_jacobian_from_frames(frames(q + h * qdot, self.tool_length), self.task)
        jm = task_jacobian_from_frames(frames(q - h * qdot, self.tool_length), self.task)
        return ((jp - jm) / (2.0 * h)).T @ y

    # --- public API --------------------------------------------------------------------
    def reset(self, q0: ArrayLike | None = None) -> Reference:
        """Start at the trajectory start (t = 0) and return the initial reference.

        ``q0`` (rad, optional): the IK solution nearest to it is taken (its free
        coordinate too, so a q0 on the task gives q_d(0) = q0); otherwise the branch
        ``branch`` with the free coordinate ``free0`` (or the trajectory's, or 0).
        """
        self._sync()
        x_d, _, _ = self._sample(0.0)
        if q0 is not None:
            qref = as_joint_vector(q0, "q0")
            free = free_coordinates(frames(qref, self.tool_length), self.task)
            q_init = ik_nearest(
                task_pose(x_d, self.task, _free_arg(free, self.task)), self.tool_length, qref
            )
        else:
            given = self.free0 if self.free0 is not None else self._trajectory_free(0.0)
            free0 = np.zeros(len(_FREE_EULER[self.task])) if given is None else given
            q_init = ik_task(
                x_d, self.task, self.tool_length, self.branch, _free_arg(free0, self.task)
            )
        if self.free_coordinate == "trajectory":
            traj_free = self._trajectory_free(0.0)
            assert traj_free is not None
            q_init = ik_nearest(
                task_pose(x_d, self.task, _free_arg(traj_free, self.task)), self.tool_length,
                q_init,
            )
        self._free_hold = free_coordinates(frames(q_init, self.tool_length), self.task)
        self._q = q_init
        self._t = None
        self._ready = True
        return self.step(0.0, 1.0e-3)

    @property
    def q_d(self) -> Vec:
        """Current joint position reference (rad), a copy."""
        if self._fast is not None and self._fast.owned:
            return self._fast.q_copy()
        return self._q.copy()

    def step(
        self,
        t: float,
        dt: float,
        qs_dot: ArrayLike | None = None,
        qs_ddot: ArrayLike | None = None,
    ) -> Reference:
        """The reference at time ``t`` (s), advancing the state from the previous call.

        ``dt`` (s, > 0) is the control period (validated; the state advances over
        ``t - t_prev``). ``qs_dot`` (rad/s, (6,), optional): self-motion joint velocity,
        added to qd_d (thesis mode) or projected on the null space and integrated (clik).
        ``qs_ddot`` (rad/s^2, (6,), optional, clik mode only): the time derivative of
        ``qs_dot`` when the caller knows it (e.g. a ramped input); its projection
        ``N qs_ddot`` is added to qdd_d, which is then the exact derivative of qd_d.
        """
        if not self._ready:
            raise RuntimeError("JointReferenceGenerator.step called before reset()")
        t = float(t)
        step_dt = float(dt)
        if not (math.isfinite(t) and math.isfinite(step_dt) and step_dt > 0.0):
            raise ValueError(f"t must be finite and dt a positive period (s), got t={t}, dt={dt}")
        qs = None if qs_dot is None else as_joint_vector(qs_dot, "qs_dot")
        qsd = None if qs_ddot is None else as_joint_vector(qs_ddot, "qs_ddot")
        if qsd is not None and self.mode != "clik":
            raise ValueError(
                f"qs_ddot is used by mode='clik' only (this generator has mode={self.mode!r}); "
                "the thesis mode adds qs_dot to qd_d without its derivative"
            )
        if self._t is None:
            if abs(t) > 1e-12:
                raise ValueError(f"the first step after reset must be at t = 0, got t = {t}")
            h = 0.0
        else:
            h = t - self._t
            if h < -1e-12:
                raise ValueError(f"time went backwards: t = {t} after t = {self._t}")
            h = max(h, 0.0)
        fk = self._fast
        if fk is not None:
            fk.prepare(t, qs, qsd)
            if fk.step(t, h) == 0:
                self._t = t
                x_d, xd_dot, xdd_d, q, qd, qdd = fk.outputs()
                return Reference(t, x_d, xd_dot, xdd_d, q, qd, qdd)
            fk.unpack()  # the numpy path raises the error (or, if it succeeds, is used)
        x_d, xd_dot, xdd_d, traj_free = self._sample_full(t)
        if self.mode == "thesis":
            ref = self._step_thesis(t, h, x_d, xd_dot, xdd_d, qs, traj_free)
        else:
            ref = self._step_clik(t, h, x_d, xd_dot, xdd_d, qs, qsd)
        self._t = t
        return ref

    def jacobian(self, q: Vec) -> Vec:
        """The (m, 6) Jacobian whose J+ and null space this reference uses at ``q``."""
        if self.velocity_jacobian == "geometric_rows":
            return _geometric_rows(q, self.tool_length)
        return task_jacobian_from_frames(frames(q, self.tool_length), self.task)

    # --- modes -------------------------------------------------------------------------
    def _null_term(self, q: Vec, qdot: Vec, jac: Vec, jjt: Vec, r: Vec) -> Vec:
        """``N Jdot^T (J J^T)^-1 r`` (zero for the "thesis" task, see module docstring)."""
        if self.task == "thesis":
            return np.zeros(6)
        y = np.asarray(np.linalg.solve(jjt, r), dtype=np.float64)
        z = self._jdot_t_y(q, qdot, y)
        return z - jac.T @ np.linalg.solve(jjt, jac @ z)

    def _step_thesis(
        self, t: float, h: float, x_d: Vec, xd_dot: Vec, xdd_d: Vec, qs: Vec | None,
        traj_free: Vec | None,
    ) -> Reference:
        if h > 0.0:
            q_prev = self._q
            if self.free_coordinate == "min_norm":
                q_pred = q_prev + h * self._qd0 + 0.5 * h * h * self._qdd0
                if self.task == "thesis":
                    # q1..q5 do not depend on gamma and q6 is set below: the previous
                    # step's gamma (within O(h)) saves the predictor's forward kinematics.
                    free = self._free_prev
                else:
                    free = free_coordinates(frames(q_pred, self.tool_length), self.task)
            elif self.free_coordinate == "hold":
                q_pred, free = q_prev, self._free_hold
            else:
                assert traj_free is not None
                q_pred, free = q_prev, traj_free
            q_new = ik_continuous(
                task_pose(x_d, self.task, _free_arg(free, self.task)), self.tool_length, q_pred
            )
            if self.task == "thesis" and self.free_coordinate == "min_norm":
                # X does not depend on q6: the min-norm path keeps q6 exactly (qd0_6 = 0).
                q_new[5] = q_pred[5]
            self._q = q_new
        q = self._q
        fr = frames(q, self.tool_length)
        if self.task == "thesis":
            self._free_prev = free_coordinates(fr, self.task)
        if self.velocity_jacobian == "geometric_rows":
            qd0, qdd0 = _geometric_rows_rates(q, self.tool_length, xd_dot, xdd_d)
        else:
            jac = task_jacobian_from_frames(fr, self.task)
            jjt = jac @ jac.T
            qd0 = jac.T @ np.linalg.solve(jjt, xd_dot)
            st = task_state_from_frames(fr, qd0, self.task)
            qdd0 = jac.T @ np.linalg.solve(jjt, xdd_d - st.Jdot_qd)
            qdd0 = qdd0 + self._null_term(q, qd0, jac, jjt, xd_dot)
        self._qd0, self._qdd0 = qd0, qdd0
        qd = qd0 if qs is None else qd0 + qs
        return Reference(t, x_d, xd_dot, xdd_d, q.copy(), qd, qdd0.copy())

    def _step_clik(
        self, t: float, h: float, x_d: Vec, xd_dot: Vec, xdd_d: Vec, qs: Vec | None,
        qs_ddot: Vec | None,
    ) -> Reference:
        if h > 0.0:
            self._q = self._q + h * self._qd + 0.5 * h * h * self._qdd
        q = self._q
        fr = frames(q, self.tool_length)
        jac = task_jacobian_from_frames(fr, self.task)
        jjt = jac @ jac.T
        e = task_error(x_d, task_coordinates_from_frames(fr, self.task), self.task)
        r = xd_dot + self.clik_gain * e
        qd = jac.T @ np.linalg.solve(jjt, r)
        r_null = r
        if qs is not None:
            jqs = jac @ qs
            qd = qd + qs - jac.T @ np.linalg.solve(jjt, jqs)
            r_null = r - jqs  # d(N)/dt qs_dot: the null-space term sees r - J qs_dot
        st = task_state_from_frames(fr, qd, self.task)
        r_dot = xdd_d + self.clik_gain * (xd_dot - jac @ qd)
        qdd = jac.T @ np.linalg.solve(jjt, r_dot - st.Jdot_qd)
        qdd = qdd + self._null_term(q, qd, jac, jjt, r_null)
        if qs_ddot is not None:
            qdd = qdd + qs_ddot - jac.T @ np.linalg.solve(jjt, jac @ qs_ddot)
        self._qd, self._qdd = qd, qdd
        return Reference(t, x_d, xd_dot, xdd_d, q.copy(), qd.copy(), qdd.copy())


def _geometric_rows(q: Vec, tool_length: float) -> Vec:
    """Rows (vx, vy, vz, wx, wy) of the geometric Jacobian at ``q`` (issue 15, H3)."""
    return geometric_jacobian_from_frames(frames(q, tool_length))[:5]


def _geometric_rows_rates(q: Vec, tool_length: float, xd: Vec, xdd: Vec) -> tuple[Vec, Vec]:
    """``qd0 = Jg+ Xd_dot`` and its exact time derivative for the geometric rows Jg (H3).

    ``d/dt (Jg+ r) = Jg+ (r_dot - Jg_dot qd0) + N Jg_dot^T (Jg Jg^T)^-1 r``, with the
    Jacobian's rate along qd0 by a central difference (step ``_JDOT_FD_STEP`` rad; truncation
    ~1e-12 relative, far below the effects measured with this reading).
    """
    jac = _geometric_rows(q, tool_length)
    jjt = jac @ jac.T
    y = np.linalg.solve(jjt, xd)
    qd0 = jac.T @ y
    h = _JDOT_FD_STEP
    jdot = (_geometric_rows(q + h * qd0, tool_length) - _geometric_rows(q - h * qd0, tool_length)) / (2 * h)
    qdd0 = jac.T @ np.linalg.solve(jjt, xdd - jdot @ qd0)
    z = jdot.T @ y
    qdd0 = qdd0 + z - jac.T @ np.linalg.solve(jjt, jac @ z)
    return qd0, qdd0
