"""MuJoCo's ``mj_step`` called from compiled code: the MuJoCo plant inside the N-env kernel.

:func:`mujoco_step` is :meth:`puma_gym.plant.mujoco_plant.MujocoPlant.step` in numba: the
friction law into ``qfrc_applied`` (same expressions, evaluated once from the current
``qvel``), the torque into ``ctrl``, one ``mj_step`` of MuJoCo's C library on the env's own
``mjModel`` / ``mjData``, and the divergence check that restores the last finite state.
It reads and writes the ``MjData`` buffers in place through their addresses, so the Python
``MujocoPlant`` that owns them sees every step (rendering, ``warnings()``, ``clearance()``).

Why through addresses: ``mujoco.mj_step`` from Python costs a call and a GIL round trip per
inner step; from the kernel the same C function runs on the same data (bit for bit: tested
against ``MujocoPlant.step``) with the control stack and the measurement around it in one
compiled loop, and the kernel's ``prange`` threads each step their own envs' ``mjData``
(MuJoCo is thread-safe across distinct ``mjData``).

The addresses of one env are a row of :data:`MJ_LAYOUT` (int64), made by
:func:`puma_gym.fast.batch.mujoco_row` from a live ``MujocoPlant``; the C functions'
addresses come from the ``libmujoco`` the ``mujoco`` package loaded
(:func:`mujoco_functions`). Every address is an argument, never a constant frozen into the
machine code, so numba's on-disk cache stays valid across processes.

MuJoCo's warnings: the counts are in ``mjData.warning`` (:func:`warning_count`); their
text goes to the process's handler from the serial kernel, and is dropped in a parallel
step (:func:`quiet_mujoco_warnings` says why). Not implemented: the ``annex3_indexing``
payload reading (the batched env runs the consistent reading only, as on the analytic
plant).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numba
import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from puma_gym.fast.layout import Layout

__all__ = [
    "MJ_LAYOUT", "FRICTION_SIZE", "mujoco_functions", "mujoco_row", "mujoco_step",
    "quiet_mujoco_warnings", "read_state", "set_obstacle_centre", "warning_count",
]

MJ_LAYOUT = Layout("Mj", [
    ("STEP", 1), ("FORWARD", 1),  # addresses of mj_step, mj_forward (libmujoco)
    ("MODEL", 1), ("DATA", 1),  # mjModel*, mjData*
    ("QPOS", 1), ("QVEL", 1), ("CTRL", 1), ("QFRC", 1),  # double[6] each (the arm's dofs)
    ("MOCAP", 1), ("BODY_POS", 1),  # double[3]: the obstacle's mocap_pos and body_pos
    ("WARN", 1), ("NWARN", 1),  # &mjData.warning[0].number (int32, stride 2), count
])  # fmt: skip
FRICTION_SIZE = 24
"""Per env: (-c_pos, -k_pos, -c_neg, -k_neg) for each of the 6 joints, the plant's
``_friction_terms`` (already times the mismatch's friction scale); a joint without
friction has four zeros and its ``qfrc_applied`` entry is left alone, as the Python plant
does (so ``friction=False`` is all zeros)."""

J = MJ_LAYOUT.at


@intrinsic
def _f64_ptr(typingctx, addr):
    """A ``double*`` from an int64 address."""
    sig = types.CPointer(types.float64)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.DoubleType().as_pointer())

    return sig, codegen


@intrinsic
def _i32_ptr(typingctx, addr):
    """An ``int*`` from an int64 address."""
    sig = types.CPointer(types.int32)(types.int64)

    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], ir.IntType(32).as_pointer())

    return sig, codegen


@intrinsic
def _call_model_data(typingctx, fn, model, data):
    """``fn(model, data)`` for a C function ``void fn(const mjModel*, mjData*)`` at address
    ``fn`` (mj_step, mj_forward)."""
    sig = types.void(types.int64, types.int64, types.int64)

    def codegen(context, builder, signature, args):
        vp = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [vp, vp])
        f = builder.inttoptr(args[0], fnty.as_pointer())
        builder.call(f, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True)
def _view(addr, n):
    return numba.carray(_f64_ptr(addr), (n,))


@njit(cache=True)
def mujoco_step(row, fric, tau, bound, out):
    """One ``MujocoPlant.step(tau)`` of the env whose ``MJ_LAYOUT`` row is ``row``
    (``fric``: its :data:`FRICTION_SIZE` coefficients; ``bound``: the divergence bound).
    On success the new (q, qd) is in ``out`` (12,) and True is returned; on divergence
    (non-finite or |x| >= bound) the last state is restored in mjData (derived quantities
    recomputed by mj_forward, as the Python plant; ``mjData.time`` is left one step on,
    which nothing reads before the env's reset: the kernel keeps its own clock) and False
    is returned."""
    qpos = _view(row[J.QPOS], 6)
    qvel = _view(row[J.QVEL], 6)
    ctrl = _view(row[J.CTRL], 6)
    qf = _view(row[J.QFRC], 6)
    prev = np.empty(12)
    for j in range(6):
        prev[j] = qpos[j]
        prev[6 + j] = qvel[j]
        ctrl[j] = tau[j]
    for j in range(6):
        cp = fric[4 * j]
        if cp != 0.0 or fric[4 * j + 1] != 0.0 or fric[4 * j + 2] != 0.0 or fric[4 * j + 3] != 0.0:
            v = qvel[j]
            if v > 0.0:
                qf[j] = cp + fric[4 * j + 1] * v
            elif v < 0.0:
                qf[j] = fric[4 * j + 2] + fric[4 * j + 3] * v
            else:
                qf[j] = 0.0
    _call_model_data(row[J.STEP], row[J.MODEL], row[J.DATA])
    ok = True
    for j in range(6):
        if not (abs(qpos[j]) < bound and abs(qvel[j]) < bound):  # False for NaN too
            ok = False
    if not ok:
        for j in range(6):
            qpos[j] = prev[j]
            qvel[j] = prev[6 + j]
        _call_model_data(row[J.FORWARD], row[J.MODEL], row[J.DATA])
        return False
    for j in range(6):
        out[j] = qpos[j]
        out[6 + j] = qvel[j]
    return True


@njit(cache=True)
def read_state(row, x):
    """The env's joint state from its mjData: ``x[:6] = qpos``, ``x[6:12] = qvel`` (the
    plant's state is the truth: a caller may move the plant between steps)."""
    qpos = _view(row[J.QPOS], 6)
    qvel = _view(row[J.QVEL], 6)
    for j in range(6):
        x[j] = qpos[j]
        x[6 + j] = qvel[j]


@njit(cache=True)
def set_obstacle_centre(row, centre):
    """The obstacle's mocap position and body position (m, base frame), as
    ``MujocoPlant.set_obstacle(centre)``."""
    mocap = _view(row[J.MOCAP], 3)
    body = _view(row[J.BODY_POS], 3)
    for j in range(3):
        mocap[j] = centre[j]
        body[j] = centre[j]


@njit(cache=True)
def warning_count(row):
    """The sum of MuJoCo's warning counters of the env (``mjData.warning[k].number``)."""
    w = numba.carray(_i32_ptr(row[J.WARN]), (2 * row[J.NWARN],))
    s = 0
    for k in range(row[J.NWARN]):
        s += w[2 * k]
    return s


@functools.cache
def mujoco_functions() -> tuple[int, int]:
    """Addresses of ``mj_step`` and ``mj_forward`` in the libmujoco the ``mujoco`` package
    loaded (the same library, so the same global state: warning handler, plugins).
    Raises RuntimeError if the library cannot be found next to the package."""
    import mujoco

    folder = Path(mujoco.__file__).parent
    names = sorted(p.name for p in folder.glob("libmujoco*"))
    if not names:
        raise RuntimeError(f"no libmujoco shared library in {folder}")
    mode = getattr(os, "RTLD_NOLOAD", 0) | getattr(os, "RTLD_GLOBAL", 0)
    try:  # the already-loaded copy (RTLD_NOLOAD); else load it by path
        lib = ctypes.CDLL(str(folder / names[0]), mode=mode)
    except OSError:
        lib = ctypes.CDLL(str(folder / names[0]))
    step = ctypes.cast(lib.mj_step, ctypes.c_void_p).value
    forward = ctypes.cast(lib.mj_forward, ctypes.c_void_p).value
    if not step or not forward:
        raise RuntimeError(f"mj_step / mj_forward not found in {folder / names[0]}")
    return int(step), int(forward)


def mujoco_row(plant: object) -> tuple[np.ndarray, np.ndarray]:
    """The :data:`MJ_LAYOUT` row (addresses) and the :data:`FRICTION_SIZE` coefficients of a
    live :class:`~puma_gym.plant.mujoco_plant.MujocoPlant` (its current mismatch and
    friction switch). The addresses stay valid for the plant's life: MuJoCo never moves an
    ``mjData`` buffer, and the plant keeps its model and data."""
    m, d = plant.model, plant.data  # type: ignore[attr-defined]
    step, forward = mujoco_functions()
    row = MJ_LAYOUT.zeros(np.int64)
    body = int(plant._obstacle_body)  # type: ignore[attr-defined]
    mocap = int(plant._obstacle_mocap)  # type: ignore[attr-defined]
    for name, arr in (("QPOS", d.qpos), ("QVEL", d.qvel), ("CTRL", d.ctrl), ("QFRC", d.qfrc_applied)):
        if arr.shape[0] != 6 or arr.dtype != np.float64 or not arr.flags.c_contiguous:
            raise RuntimeError(f"mjData.{name.lower()} is not 6 contiguous doubles: {arr.shape}")
        row[getattr(J, name)] = arr.ctypes.data
    row[J.STEP], row[J.FORWARD] = step, forward
    row[J.MODEL], row[J.DATA] = m._address, d._address
    row[J.MOCAP] = d.mocap_pos[mocap:].ctypes.data
    row[J.BODY_POS] = m.body_pos[body:].ctypes.data
    number = d.warning.number
    if number.dtype != np.int32 or number.strides != (8,):
        raise RuntimeError(f"mjData.warning.number has an unexpected layout: {number.strides}")
    row[J.WARN], row[J.NWARN] = number.ctypes.data, number.shape[0]
    fric = np.zeros(FRICTION_SIZE)
    if plant.friction:  # type: ignore[attr-defined]
        for j, cp, kp, cn, kn in plant._friction_terms:  # type: ignore[attr-defined]
            fric[4 * j : 4 * j + 4] = (cp, kp, cn, kn)
    return row, fric



_QUIET_LOCK = threading.Lock()
_QUIET_STATE: dict[str, Any] = {"depth": 0, "saved": None}


@functools.cache
def _silent_handler() -> object:
    """A C warning handler (a numba ``cfunc``) that drops the text: the counts stay in
    ``mjData.warning``."""
    from numba import cfunc

    @cfunc(types.void(types.voidptr), cache=True)
    def noop(message):
        return None

    address = noop.address
    assert address is not None  # a compiled cfunc has an entry point
    return ctypes.cast(address, ctypes.CFUNCTYPE(None, ctypes.c_char_p))


@contextlib.contextmanager
def quiet_mujoco_warnings(active: bool = True) -> Iterator[None]:
    """While the kernel steps envs on its worker threads, MuJoCo's warning handler is a C
    function that drops the text; the process's handler is put back after. Why: the
    project's handler (``install_warning_handler``) is a Python function, and MuJoCo
    calling it from a numba worker thread aborts the process ("libc++abi: terminating":
    measured, ``tests/fast/test_mujoco_kernel.py``). The counts are kept (``mjData.warning``,
    the record's ``MJ_WARN``, ``info["mujoco_warnings"]``); only the text of a warning
    raised in a parallel step is lost (the serial kernel, N < 16, keeps it)."""
    if not active:
        yield
        return
    import mujoco

    # the handler is process-wide: with several threads stepping parallel batches, the
    # first one in installs the silent handler and the last one out restores the saved one
    # (one thread restoring it while another's workers still run would abort the process)
    with _QUIET_LOCK:
        if _QUIET_STATE["depth"] == 0:
            _QUIET_STATE["saved"] = mujoco.get_mju_user_warning()
            mujoco.set_mju_user_warning(_silent_handler())
        _QUIET_STATE["depth"] += 1
    try:
        yield
    finally:
        with _QUIET_LOCK:
            _QUIET_STATE["depth"] -= 1
            if _QUIET_STATE["depth"] == 0:
                mujoco.set_mju_user_warning(_QUIET_STATE["saved"])
                _QUIET_STATE["saved"] = None
