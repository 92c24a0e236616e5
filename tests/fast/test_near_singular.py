"""The compiled kernels near singularities, with tolerances from the conditioning.

``tests/fast/test_kernels.py`` compares the kernels on well-conditioned states (cond(J) <=
100) to a fixed 1e-9. Here the states are chosen *near* the singularities the arm meets
(wrist: q5 -> 0; elbow stretched; the ZYZ Euler singularity sin(beta) -> 0) and each
comparison's tolerance follows the perturbation bound of the operation:

* ``J+ b = J^T (J J^T)^-1 b`` by Cholesky of J J^T (the kernels' pinv_apply, null_project):
  relative error <= c cond(J)^2 eps (the normal equations square the condition number);
  the reference is numpy's SVD pseudo-inverse (error ~cond(J) eps), so the difference is
  bounded by the kernel's;
* the task Jacobian's Euler rows (E^-1 J_omega): E^-1 has entries ~1/sin(beta), rounding of
  sin(beta) itself is relative, so the rows agree to ~eps / sin(beta) relative.

The constant c = 50 leaves an order of magnitude over the worst ratio measured on these
states (printed by ``pytest -s``), while an error in the kernel (a wrong sign or row) shows
as O(1) relative.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from puma_gym.fast import _kin  # noqa: E402
from puma_gym.robot import ik, kinematics  # noqa: E402
from tests.fast.test_kernels import L6  # noqa: E402

EPS = np.finfo(np.float64).eps
C = 50.0


def near_singular_q(rng: np.random.Generator, task: str, n: int) -> list[np.ndarray]:
    """Configurations with 1e2 < cond(J_task) < 1e5 (wrist or elbow nearly singular), off
    the Euler singularity (sin(beta) > 0.05) so that only J's conditioning is tested."""
    out: list[np.ndarray] = []
    tries = 0
    while len(out) < n:
        tries += 1
        assert tries < 200_000, "no near-singular states found"
        q = rng.uniform(-np.pi, np.pi, 6)
        kind = rng.integers(0, 2)
        if kind == 0:  # wrist: z4 and z6 nearly aligned
            q[4] = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-4.5, -2.0)
        else:  # elbow: the arm nearly stretched (q3 at the boundary of the workspace)
            q[2] = _stretched_q3() + rng.normal() * 10.0 ** rng.uniform(-4.5, -2.0)
        fr = kinematics.frames(q, L6)
        if task != "position" and np.hypot(fr[7, 2, 0], fr[7, 2, 1]) < 0.05:
            continue
        c = np.linalg.cond(kinematics.task_jacobian(q, task, L6))
        if 1e2 < c < 1e5:
            out.append(q)
    return out


def _stretched_q3() -> float:
    """q3 (rad) of the stretched elbow: the wrist centre farthest from the shoulder axis."""
    from puma_gym.robot.params import MDH_A_PREV, MDH_D

    a3, d4 = float(MDH_A_PREV[3]), float(MDH_D[3])
    return float(np.arctan2(a3, d4))


@pytest.mark.parametrize("task", ["thesis", "position"])
def test_pseudo_inverse_and_null_projection_near_singular(task):
    rng = np.random.default_rng(11)
    tid = _kin.TASK_IDS[task]
    m = kinematics.task_dim(task)
    fr = np.empty((8, 4, 4))
    J = np.empty((m, 6))
    L = np.empty((m, m))
    out = np.empty(6)
    worst = 0.0
    conds = []
    for q in near_singular_q(rng, task, 40):
        _kin.fk(q, L6, fr)
        assert _kin.task_jacobian(fr, tid, J) == 0
        cond = float(np.linalg.cond(J))
        conds.append(cond)
        assert _kin.jjt_chol(J, m, L) == 0
        pinv = np.linalg.pinv(J)
        b = rng.normal(size=m)
        _kin.pinv_apply(J, L, m, b, out)
        ref = pinv @ b
        tol = C * cond**2 * EPS
        err = np.max(np.abs(out - ref)) / np.max(np.abs(ref))
        assert err <= tol, (cond, err)
        worst = max(worst, err / (cond**2 * EPS))
        z = rng.normal(size=6)
        _kin.null_project(J, L, m, z, out)
        ref = z - pinv @ (J @ z)
        err = np.max(np.abs(out - ref)) / np.max(np.abs(z))
        assert err <= tol, (cond, err)
        worst = max(worst, err / (cond**2 * EPS))
    assert max(conds) > 1e3  # the set reaches well beyond test_kernels' cond <= 100
    print(f"{task}: cond(J) {min(conds):.3g}..{max(conds):.3g}, worst err / (cond^2 eps) "
          f"{worst:.3g} (bound {C})")


def test_euler_rows_near_the_euler_singularity():
    """sin(beta) in [1e-5, 1e-2] (beyond kinematics.EULER_SINGULARITY_TOL): the compiled
    thesis-task Jacobian equals the numpy one to ~eps / sin(beta) relative."""
    rng = np.random.default_rng(5)
    fr = np.empty((8, 4, 4))
    J = np.empty((5, 6))
    n = 0
    worst = 0.0
    while n < 30:
        # a reachable tool position, orientation with the chosen beta (IK solves for q)
        q_ref = rng.uniform(-np.pi, np.pi, 6)
        target = 10.0 ** rng.uniform(-5.0, -2.0)
        T = np.eye(4)
        T[:3, :3] = kinematics.euler_to_rotation(
            rng.uniform(-np.pi, np.pi), target, rng.uniform(-np.pi, np.pi)
        )
        T[:3, 3] = kinematics.frames(q_ref, L6)[7, :3, 3]
        try:
            q = ik.ik_nearest(T, L6, q_ref)
        except ik.IKUnreachable:  # not reachable with this orientation
            continue
        z = kinematics.frames(q, L6)[7, :3, 2]
        s = float(np.hypot(z[0], z[1]))
        if not (kinematics.EULER_SINGULARITY_TOL < s < 2e-2):
            continue
        n += 1
        _kin.fk(q, L6, fr)
        assert _kin.task_jacobian(fr, 0, J) == 0
        ref = kinematics.task_jacobian(q, "thesis", L6)
        err = np.max(np.abs(J - ref)) / np.max(np.abs(ref))
        tol = C * EPS / s
        assert err <= tol, (s, err)
        worst = max(worst, err * s / EPS)
    print(f"Euler rows: worst err / (eps / sin(beta)) {worst:.3g} (bound {C})")
