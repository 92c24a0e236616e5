"""One compiled env step for N environments (``numba.prange`` over envs), on either plant.

Per env and inner step, the same sequence as ``Puma560AvoidEnv.step``: the command (torque
mode: ``a * torque_limits``; self-motion mode: the fused control stack
:func:`puma_gym.fast._stack.stack_step_packed_w` with the action as extra self-motion),
clipping, the plant step (analytic: :func:`rk4`, the closed-form model of
:func:`puma_gym.fast._ctrl.mass_and_bias` solved by :func:`~puma_gym.fast._ctrl.mass_solve`;
MuJoCo: :func:`puma_gym.fast._mujoco.mujoco_step`, ``mj_step`` on the env's own mjData),
divergence, the measurement (:func:`puma_gym.fast.measure.measure_core`: task error, D2,
D3; capsule clearances), the reward terms, the cost, the inner-step extrema and the
collision / tracking terminations; after the inner steps, the averaged reward, the
divergence penalty, the measurement with the error rate and the scaled observation.

Buffers (all named by a :class:`~puma_gym.fast.layout.Layout`; env i is row i):

* ``icfg`` int64 :data:`ICFG_LAYOUT`, ``cfg`` float64 :data:`CFG_LAYOUT`: the shared
  configuration; ``div`` (obs,): the observation divisors; ``xd_tab``, ``xdd_tab``
  (K, m): X_d and Xd_dot at t = k dt (the env's trajectory table);
* per env: ``state`` (N, 12) q, qd (MuJoCo: read from the env's mjData first); ``k`` (N,) step counter; ``tau_prev``, ``z_prev``
  (N, 6); ``envp`` (N, :data:`ENV_LAYOUT`) obstacle, payload and the plant's model
  parameters, and with a moving obstacle its path (``_path.PATH_LAYOUT``) and current
  velocity (the centre and velocity are evaluated at t = k dt after every plant step, so
  the measurement and the next inner step's command use the obstacle where it is at the
  state's plant time); the stack packs ``ii`` (N, ``_stack.II_LAYOUT``), ``ff`` (N,
  ``_stack.FF_LAYOUT``), the reference state ``rs`` (N, ``_ref.STATE``) and buffer
  ``buf`` (N, ``_ref.BUF``), ``sst`` (N, 2): [started, t_prev (s)]; ``theta`` (N, 6, W):
  the controller's adaptive state (CASIF: ``kernel_state`` rows, reset with the env);
* MuJoCo plant: ``mj`` (N, ``_mujoco.MJ_LAYOUT``) int64 addresses of each env's mjData
  buffers and ``mjf`` (N, ``_mujoco.FRICTION_SIZE``) its friction law (unused, zeros, on
  the analytic plant);
* out: ``rec`` (N, :data:`REC_LAYOUT`) and ``obs`` (N, obs);
* ``scr`` (N, :data:`ENV_WS`): each env step's scratch. No piece of the step allocates: each
  has a ``*_w`` variant taking its temporaries from the caller's scratch (the allocating
  names stay for the single calls), so an inner step makes no heap allocation (there were
  31, ~30 ns each, and allocations capped the threads' scaling).
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit, prange

# The parallel driver's threads wait at the end of every step. GNU OpenMP (numba's default
# threading layer here) spins while waiting; on a machine whose cores are shared with other
# jobs a spinning thread holds a core the other one needs, and a step of 64 envs measured
# 30x slower (390 us instead of 13 us per env step at load 20 on 2 cores). Passive waiting
# costs a thread wake-up per step instead. Set before the OpenMP runtime starts (the first
# parallel call); an explicit OMP_WAIT_POLICY (e.g. "active" on a dedicated machine) wins.
# Measured again in session 8 (docs/notes/bench_results.txt): a bounded spin
# (GOMP_SPINCOUNT=100000) takes one N = 64 batched env from 259k to 368k inner steps/s on
# the idle 2-core VM, but `make leaderboard` (2 worker processes, 2 numba threads each)
# from 246 s to 635 s: passive stays the default; a single batched env on an otherwise idle
# machine can set OMP_WAIT_POLICY=active.
# Session 12: passive waiting alone puts a wake-up of the worker thread in every step, and on
# this VM a wake-up is most of a 64-env step (a bare prange fork/join: 2 us when the worker
# spins, ~60 us when it sleeps). GOMP_SPINCOUNT bounds a spin before the passive wait: 1,000
# turns (tens of us; 1/300 of GNU OpenMP's own default) cover the gap between two env.step calls
# of a vector loop, then the thread sleeps as before. Measured (N = 64 batched env, inner
# steps/s, runs alternated): idle 280-380k passive, 450-475k with 1,000 turns; beside two
# CPU hogs 120-220k passive, 140-200k with 1,000 turns, 75-200k with 10,000 (longer spins
# hold a core the other jobs need). `make leaderboard` runs one numba thread per worker
# (leaderboard.runner), so no team waits there. An explicit GOMP_SPINCOUNT (0: passive at
# once) wins; docs/notes/bench_results.txt "Session 12" has the runs. Both settings act only if
# GNU OpenMP starts after this import: torch loads its own libgomp at `import torch` (which
# numba then shares), so a process that imports torch first, as agents.train does, keeps
# OpenMP's defaults (active spin) unless the variables are set in its environment.
# Session 13: the batched env's own Python between two steps is now ~14 us with the full info
# dict (it was 28-45 us), inside the spin window; bench_results "Session 13".
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
os.environ.setdefault("GOMP_SPINCOUNT", "1000")

from puma_gym.fast import _stack
from puma_gym.fast._ctrl import MP_SIZE, mass_and_bias, mass_solve
from puma_gym.fast._kin import OK
from puma_gym.fast._mujoco import mujoco_step, read_state, set_obstacle_centre, warning_count
from puma_gym.fast._path import PATH_LAYOUT, path_position, path_velocity
from puma_gym.fast._ref import RS
from puma_gym.fast.layout import Layout
from puma_gym.fast.measure import MEASURE_LAYOUT, MEASURE_WS, measure_core_w

__all__ = [
    "CFG_LAYOUT", "ENV_LAYOUT", "ICFG_LAYOUT", "REC_LAYOUT", "action_status", "batch_observe",
    "batch_plant_step", "batch_step", "batch_step_serial", "rk4",
]

MODE_TORQUE = 0
MODE_SELF_MOTION = 1
PLANT_ANALYTIC = 0
PLANT_MUJOCO = 1
COLLISION, DIVERGED, TRACKING = 1, 2, 3  # termination codes (0: none)
TERMINATION_NAMES: tuple[str | None, ...] = (None, "collision", "diverged", "tracking")
"""``info["termination"]`` of each termination code (indexed by the code)."""
ERR_STACK = 100  # rec STATUS = ERR_STACK + the stack's status: the stack step failed
ERR_RATE = 200  # rec STATUS = ERR_RATE + status: the task Jacobian of the error rate failed

ICFG_LAYOUT = Layout("ICfg", [
    ("MODE", 1), ("REPEAT", 1), ("TASK", 1), ("M", 1), ("SUBSTEPS", 1),
    ("RAMP", 1),  # self-motion hold "first_order": the action is ramped over the step
    ("K_LAST", 1),  # the last row of the trajectory tables
    ("MOVING", 1),  # moving obstacle: follow envp PATH, observe its velocity
    ("PLANT", 1),  # PLANT_ANALYTIC (the closed-form RK4) or PLANT_MUJOCO (mj_step, _mujoco)
])
CFG_LAYOUT = Layout("Cfg", [
    ("DT", 1), ("T_END", 1),  # control step (s); truncation at k dt >= T_END
    ("W", 3),  # reward weights: tracking, effort, clearance
    ("SM_SCALE", 1), ("STACK_L6", 1), ("L6", 1),  # rad/s per action unit; tool lengths (m)
    ("POS_ERR_SCALE", 1), ("ANG_ERR_SCALE", 1), ("CLEAR_MARGIN", 1), ("COST_MARGIN", 1),
    ("MAX_POS_ERR", 1), ("MAX_ANG_ERR", 1), ("DIV_PENALTY", 1), ("DIV_BOUND", 1),
    ("TL", 6),  # torque limits (N m)
    ("CAPSULE", 2),  # capsule radii of links 2, 3 (m)
    ("ANG_RATE_OBS", 1),  # the observed Euler-angle error rates' saturation (scaled units)
    ("SAT", 6),  # |tau| at or beyond this is reported as saturated (N m; envs.measure)
])
ENV_LAYOUT = Layout("Env", [
    ("CENTRE", 3), ("RADIUS", 1),  # this episode's obstacle (m)
    ("PAYLOAD", 1),  # nominal payload (N), observed
    ("PLANT", MP_SIZE),  # the plant's model parameters (_ctrl mp: ks, gs, fs, friction, wrist,
    # weight, l6, load6)
    ("VELOCITY", 3),  # the obstacle's velocity now (m/s; moving obstacle)
    ("PATH", PATH_LAYOUT.size),  # the obstacle's path (moving obstacle; _path.PATH_LAYOUT)
])
REC_LAYOUT = Layout("Rec", [
    ("TAU", 6), ("TAU_CMD", 6), ("TERMS", 3), ("REWARD", 1), ("COST", 1), ("CODE", 1),
    ("N_DONE", 1),  # inner steps completed
    ("EX_TAU", 6), ("EX_ERR", 5), ("EX_D", 3), ("EX_DTAU", 6),  # inner-step extrema
    ("SELF_MOTION", 6),  # (I - J+ J) z at the final q_d (self-motion mode)
    ("MEAS", MEASURE_LAYOUT.size),  # measurement of the current state
    ("CLEAR", 2), ("CLEARANCE", 1), ("POS_ERR", 1),
    ("STATUS", 1),  # 0, or ERR_STACK / ERR_RATE + a kernel status
    ("MJ_WARN", 1),  # MuJoCo plant: the sum of mjData's warning counters since reset
    # what the env's step reports besides (computed here so that the env's Python does
    # not: each numpy call on a 64-row array costs ~1 us, as long as a tenth of the step)
    ("T", 1),  # the clock after the step, k dt (s)
    ("TRUNC", 1),  # 1.0: truncated (not terminated and k dt >= T_END)
    ("SAT", 6),  # 1.0 per joint whose |TAU| >= the SAT limit
])
SUMMARY_STATUS = 1
"""Bit of :func:`batch_step`'s result: some env's STATUS is not 0 (a compiled piece failed)."""
SUMMARY_DONE = 2
"""Bit of :func:`batch_step`'s result: some env terminated or truncated."""
IC = ICFG_LAYOUT.at
C = CFG_LAYOUT.at
E = ENV_LAYOUT.at
R = REC_LAYOUT.at
M = MEASURE_LAYOUT.at
II = _stack.II
SO = _stack.O
FFA = _stack.FF.AP
PATH_SIZE = PATH_LAYOUT.size


@njit(cache=True)
def move_obstacle(envp, t, ff, sm_mode):
    """The obstacle of one env at plant time t (s): centre and velocity from its path into
    envp (CENTRE, VELOCITY) and, in self-motion mode, the centre into the stack's packed
    avoidance parameters (the next inner step's command uses it)."""
    pp = envp[E.PATH:E.PATH + PATH_SIZE]
    path_position(pp, t, envp[E.CENTRE:E.CENTRE + 3])
    path_velocity(pp, t, envp[E.VELOCITY:E.VELOCITY + 3])
    if sm_mode:
        for j in range(3):
            ff[FFA + j] = envp[E.CENTRE + j]


RK4_WS = 11 + 13 * 6
"""Scratch floats :func:`rk4_w` needs."""
_OWN_WS = 57 + _stack.OUT  # _env_step's own temporaries (cmd ... out)
ENV_WS = _OWN_WS + max(_stack.STACK_WS, RK4_WS, MEASURE_WS, _stack.NULL_VELOCITY_WS)
"""Scratch floats of one env step (:func:`_env_step`; the (N, ENV_WS) ``scr`` buffer)."""


@njit(cache=True)
def rk4(x, tau, h, substeps, mp, out):
    """``substeps`` classical RK4 steps of size h of the closed-form model ``mp`` (state x =
    (q, qd), torque held), as ``AnalyticPlant._rk4`` (same expressions); False if A(q) was not
    positive definite at a stage (the plant's arithmetic failure: divergence)."""
    return rk4_w(x, tau, h, substeps, mp, out, np.empty(RK4_WS))


@njit(cache=True)
def rk4_w(x, tau, h, substeps, mp, out, scratch):
    """:func:`rk4` with its temporaries in ``scratch`` (>= RK4_WS floats)."""
    w = scratch  # every temporary (views below)
    a = w[0:11]
    bias = w[11:17]
    b = w[17:23]
    k1 = w[23:29]
    k2 = w[29:35]
    k3 = w[35:41]
    k4 = w[41:47]
    q = w[47:53]
    v = w[53:59]
    qs = w[59:65]
    vs = w[65:71]
    v2 = w[71:77]
    v3 = w[77:83]
    v4 = w[83:89]
    for j in range(6):
        q[j] = x[j]
        v[j] = x[6 + j]
    hh = 0.5 * h
    h6 = h / 6.0
    for _ in range(substeps):
        mass_and_bias(q, v, mp, a, bias)
        for j in range(6):
            b[j] = tau[j] - bias[j]
        if not mass_solve(a, b, k1):
            return False
        for j in range(6):
            qs[j] = q[j] + hh * v[j]
            v2[j] = v[j] + hh * k1[j]
        mass_and_bias(qs, v2, mp, a, bias)
        for j in range(6):
            b[j] = tau[j] - bias[j]
        if not mass_solve(a, b, k2):
            return False
        for j in range(6):
            qs[j] = q[j] + hh * v2[j]
            v3[j] = v[j] + hh * k2[j]
        mass_and_bias(qs, v3, mp, a, bias)
        for j in range(6):
            b[j] = tau[j] - bias[j]
        if not mass_solve(a, b, k3):
            return False
        for j in range(6):
            qs[j] = q[j] + h * v3[j]
            v4[j] = v[j] + h * k3[j]
        mass_and_bias(qs, v4, mp, a, bias)
        for j in range(6):
            b[j] = tau[j] - bias[j]
        if not mass_solve(a, b, k4):
            return False
        for j in range(6):
            qn = q[j] + h6 * (v[j] + 2.0 * (v2[j] + v3[j]) + v4[j])
            vs[j] = v[j] + h6 * (k1[j] + 2.0 * (k2[j] + k3[j]) + k4[j])
            q[j] = qn
        for j in range(6):
            v[j] = vs[j]
    for j in range(6):
        out[j] = q[j]
        out[6 + j] = v[j]
    return True


@njit(cache=True)
def _measure_env(icfg, cfg, xd_tab, xdd_tab, x, k, envp, rate, rec, ws):
    """Measurement of state x at step k into rec (MEAS, CLEAR, CLEARANCE, POS_ERR); status.
    ``ws``: scratch (>= MEASURE_WS floats)."""
    m = icfg[IC.M]
    row = min(k, icfg[IC.K_LAST])
    meas = rec[R.MEAS:R.MEAS + M.SIZE]
    st = measure_core_w(
        x[0:6], x[6:12], xd_tab[row], xdd_tab[row], icfg[IC.TASK], m, cfg[C.L6],
        envp[E.CENTRE:E.CENTRE + 3], rate, meas, ws,
    )
    r = envp[E.RADIUS]
    c2 = meas[M.D2] - cfg[C.CAPSULE] - r
    c3 = meas[M.D3] - cfg[C.CAPSULE + 1] - r
    rec[R.CLEAR] = c2
    rec[R.CLEAR + 1] = c3
    rec[R.CLEARANCE] = min(c2, c3)
    e0 = meas[M.E]
    e1 = meas[M.E + 1]
    e2 = meas[M.E + 2]
    rec[R.POS_ERR] = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    return st


@njit(cache=True)
def _observe_env(icfg, cfg, div, x, k, envp, rec, obs):
    """The scaled observation of env (q, qd, e, e_rate, X_d, centre, D2, D3, clearances,
    t, payload) / div, from rec's measurement (the single env's order)."""
    m = icfg[IC.M]
    p = 0
    for j in range(12):
        obs[p] = x[j] / div[p]
        p += 1
    sat = cfg[C.ANG_RATE_OBS]
    for off in (R.MEAS + M.E, R.MEAS + M.E_RATE, R.MEAS + M.X_D):
        for j in range(m):
            obs[p] = rec[off + j] / div[p]
            if off == R.MEAS + M.E_RATE and j >= 3:  # observation.ANGLE_RATE_BOUND
                obs[p] = min(max(obs[p], -sat), sat)
            p += 1
    for j in range(3):
        obs[p] = envp[E.CENTRE + j] / div[p]
        p += 1
    if icfg[IC.MOVING] != 0:
        for j in range(3):
            obs[p] = envp[E.VELOCITY + j] / div[p]
            p += 1
    last = (rec[R.MEAS + M.D2], rec[R.MEAS + M.D3], rec[R.CLEAR], rec[R.CLEAR + 1],
            k * cfg[C.DT], envp[E.PAYLOAD])
    for v in last:
        obs[p] = v / div[p]
        p += 1


@njit(cache=True)
def _reward_terms(icfg, cfg, rec, tau, terms):
    """Tracking, effort and clearance terms of one inner step (the single env's formulas)."""
    m = icfg[IC.M]
    e_pos = rec[R.POS_ERR] / cfg[C.POS_ERR_SCALE]
    e_ang = 0.0
    if m > 3:
        s = 0.0
        for j in range(3, m):
            v = rec[R.MEAS + M.E + j]
            s += v * v
        e_ang = math.sqrt(s) / cfg[C.ANG_ERR_SCALE]
    effort = 0.0
    for j in range(6):
        u = tau[j] / cfg[C.TL + j]
        effort += u * u
    pen = 0.0
    for j in range(2):
        y = 1.0 - rec[R.CLEAR + j] / cfg[C.CLEAR_MARGIN]
        if y > 0.0:
            pen += y * y
    terms[0] = -cfg[C.W] * (e_pos + e_ang) / 10.0
    terms[1] = -cfg[C.W + 1] * (effort / 6.0)
    terms[2] = -cfg[C.W + 2] * pen


@njit(cache=True)
def _env_step(i, icfg, cfg, div, xd_tab, xdd_tab, actions, skip, state, kk, tau_prev, z_prev,
              envp, mj, mjf, ii, ff, rs, buf, sst, tb, tc, tse, theta, rec, obs, scr):
    """One env step of env i (see the module docstring); ``scr``: its scratch (>= ENV_WS
    floats)."""
    r = rec[i]
    for j in range(R.SIZE):
        r[j] = 0.0
    for j in range(3):
        r[R.EX_D + j] = np.inf
    x = state[i]
    if icfg[IC.PLANT] == PLANT_MUJOCO:  # the plant's state is the truth (a caller may move
        read_state(mj[i], x)  # it between steps): its mjData's, equal to x unless moved
    m = icfg[IC.M]
    dt = cfg[C.DT]
    t_end = cfg[C.T_END]
    repeat = icfg[IC.REPEAT]
    sm_mode = icfg[IC.MODE] == MODE_SELF_MOTION
    tl = cfg[C.TL:C.TL + 6]
    code = 0
    n_done = 0
    fresh = False  # rec holds the measurement (with the rate) of the current state
    # the step's scratch (the caller's, kept between calls): this function's temporaries,
    # then the pieces' (the stack, the plant, the measurement run one after the other from
    # ``sub``); an allocation in every piece cost ~30 ns x 31 per inner step, and
    # allocations limit the threads' scaling
    sub = scr[_OWN_WS:]
    if not skip[i]:
        a = actions[i]
        cmd = scr[0:6]
        tau = scr[6:12]
        z = scr[12:18]
        z_target = scr[18:24]
        z_from = scr[24:30]
        ex = scr[30:42]
        ex[:] = 0.0
        new = scr[42:54]
        terms = scr[54:57]
        out = scr[57 : 57 + _stack.OUT]
        if sm_mode:
            for j in range(6):
                z_target[j] = a[j] * cfg[C.SM_SCALE]
                z[j] = z_target[j]
                z_from[j] = z_prev[i, j]
                z_prev[i, j] = z_target[j]
                if icfg[IC.RAMP] != 0:  # the ramp's slope (rad/s^2): N z_dot in qdd_d
                    ex[6 + j] = (z_target[j] - z_from[j]) / (repeat * dt)
        for rr in range(repeat):
            if n_done > 0 and kk[i] * dt >= t_end:
                break
            if sm_mode:
                if icfg[IC.RAMP] != 0:
                    for j in range(6):
                        z[j] = z_from[j] + (z_target[j] - z_from[j]) * ((rr + 1) / repeat)
                for j in range(6):
                    ex[j] = z[j]
                t = kk[i] * dt
                h = t - sst[i, 1] if sst[i, 0] != 0.0 else 0.0
                if h < 0.0:
                    h = 0.0
                ii[i, II.SFLAGS] = 1 if sst[i, 0] != 0.0 else 0
                ii[i, II.SFLAGS + 1] = 1
                st = _stack.stack_step_packed_w(
                    t, h, dt, x[0:6], x[6:12], ex, ii[i], ff[i], rs[i], buf[i], theta[i],
                    tb, tc, tse, out, sub,
                )
                if st != OK:
                    r[R.STATUS] = ERR_STACK + st
                    break
                sst[i, 0] = 1.0
                sst[i, 1] = t
                fin = 0.0
                for j in range(6):
                    cmd[j] = out[SO.TAU_CMD + j]
                    fin += cmd[j]
            else:
                for j in range(6):
                    cmd[j] = a[j] * tl[j]
                fin = 0.0
            for j in range(6):
                tau[j] = min(max(cmd[j], -tl[j]), tl[j])
                r[R.TAU_CMD + j] = cmd[j]
            if not math.isfinite(fin):  # a non-finite command: diverged, no torque applied
                code = DIVERGED
                for j in range(6):
                    r[R.TAU + j] = 0.0
                break
            for j in range(6):
                r[R.TAU + j] = tau[j]
            if icfg[IC.PLANT] == PLANT_MUJOCO:  # mj_step on env i's own mjData
                ok = mujoco_step(mj[i], mjf[i], tau, cfg[C.DIV_BOUND], new)
            else:
                ok = rk4_w(x, tau, dt / icfg[IC.SUBSTEPS], icfg[IC.SUBSTEPS],
                           envp[i, E.PLANT:E.PLANT + MP_SIZE], new, sub)
            if ok:
                bound = cfg[C.DIV_BOUND]
                for j in range(12):
                    if not abs(new[j]) < bound:  # also False for NaN
                        ok = False
            if not ok:
                code = DIVERGED
                break
            fresh = False
            for j in range(12):
                x[j] = new[j]
            kk[i] += 1
            if icfg[IC.MOVING] != 0:
                move_obstacle(envp[i], kk[i] * dt, ff[i], sm_mode)
                if icfg[IC.PLANT] == PLANT_MUJOCO:  # the MuJoCo scene follows (mocap body)
                    set_obstacle_centre(mj[i], envp[i, E.CENTRE:E.CENTRE + 3])
            last = rr == repeat - 1  # the last planned inner step: measure the rate too
            st = _measure_env(icfg, cfg, xd_tab, xdd_tab, x, kk[i], envp[i], last, r, sub)
            fresh = last and st == OK
            _reward_terms(icfg, cfg, r, tau, terms)
            for j in range(3):
                r[R.TERMS + j] += terms[j]
            if r[R.CLEARANCE] < cfg[C.COST_MARGIN]:
                r[R.COST] = 1.0
            for j in range(6):
                r[R.EX_TAU + j] = max(r[R.EX_TAU + j], abs(tau[j]))
                r[R.EX_DTAU + j] += abs(tau[j] - tau_prev[i, j])
                tau_prev[i, j] = tau[j]
            for j in range(m):
                r[R.EX_ERR + j] = max(r[R.EX_ERR + j], abs(r[R.MEAS + M.E + j]))
            r[R.EX_D] = min(r[R.EX_D], r[R.MEAS + M.D2])
            r[R.EX_D + 1] = min(r[R.EX_D + 1], r[R.MEAS + M.D3])
            r[R.EX_D + 2] = min(r[R.EX_D + 2], r[R.CLEARANCE])
            n_done += 1
            if r[R.CLEARANCE] < 0.0:
                code = COLLISION
                break
            track = r[R.POS_ERR] > cfg[C.MAX_POS_ERR]
            for j in range(3, m):
                if abs(r[R.MEAS + M.E + j]) > cfg[C.MAX_ANG_ERR]:
                    track = True
            if track:
                code = TRACKING
                break
        if sm_mode and r[R.STATUS] == 0.0:
            moving = False
            for j in range(6):
                if z[j] != 0.0:
                    moving = True
            if moving:  # info: the projection of the action at the final q_d
                st = _stack.null_space_velocity_w(
                    rs[i, RS.Q:RS.Q + 6], cfg[C.STACK_L6], ii[i, II.STASK], ii[i, II.SM], z,
                    r[R.SELF_MOTION:R.SELF_MOTION + 6], sub,
                )
                if st != OK:
                    r[R.STATUS] = ERR_STACK + st
        if n_done > 0:
            for j in range(3):
                r[R.TERMS + j] /= n_done
        if code == DIVERGED:  # a fixed, finite penalty: the state is not trustworthy
            r[R.TERMS] = -cfg[C.W] * cfg[C.DIV_PENALTY]
            r[R.TERMS + 1] = 0.0
            r[R.TERMS + 2] = 0.0
        r[R.REWARD] = r[R.TERMS] + r[R.TERMS + 1] + r[R.TERMS + 2]
    r[R.CODE] = code
    r[R.N_DONE] = n_done
    if icfg[IC.PLANT] == PLANT_MUJOCO:
        r[R.MJ_WARN] = warning_count(mj[i])
    if not fresh:
        st = _measure_env(icfg, cfg, xd_tab, xdd_tab, x, kk[i], envp[i], True, r, sub)
        if st != OK and r[R.STATUS] == 0.0:
            r[R.STATUS] = ERR_RATE + st
    if n_done == 0:  # no inner step: the extrema of the current measurement
        for j in range(m):
            r[R.EX_ERR + j] = abs(r[R.MEAS + M.E + j])
        r[R.EX_D] = r[R.MEAS + M.D2]
        r[R.EX_D + 1] = r[R.MEAS + M.D3]
        r[R.EX_D + 2] = r[R.CLEARANCE]
    if skip[i]:  # reset this step: the reset's cost
        r[R.COST] = 1.0 if r[R.CLEARANCE] < cfg[C.COST_MARGIN] else 0.0
    r[R.T] = kk[i] * dt
    r[R.TRUNC] = 1.0 if code == 0 and kk[i] * dt >= t_end else 0.0
    for j in range(6):
        r[R.SAT + j] = 1.0 if abs(r[R.TAU + j]) >= cfg[C.SAT + j] else 0.0
    _observe_env(icfg, cfg, div, x, kk[i], envp[i], r, obs[i])


@njit(cache=True)
def _summary(rec):
    """:data:`SUMMARY_STATUS` | :data:`SUMMARY_DONE` bits of a step's records (N, R.SIZE)."""
    out = 0
    for i in range(rec.shape[0]):
        if rec[i, R.STATUS] != 0.0:
            out |= SUMMARY_STATUS
        if rec[i, R.CODE] != 0.0 or rec[i, R.TRUNC] != 0.0:
            out |= SUMMARY_DONE
    return out


@njit(cache=True, parallel=True)
def batch_step(icfg, cfg, div, xd_tab, xdd_tab, actions, skip, state, kk, tau_prev, z_prev,
               envp, mj, mjf, ii, ff, rs, buf, sst, tb, tc, tse, theta, rec, obs, scr):
    """One env step of every env (``skip[i]``: env i was reset for this step and only
    reports its observation); see the module docstring for the buffers (``scr`` (N,
    ENV_WS): each env step's scratch). Returns the :func:`_summary` bits of ``rec``."""
    for i in prange(state.shape[0]):
        _env_step(i, icfg, cfg, div, xd_tab, xdd_tab, actions, skip, state, kk, tau_prev,
                  z_prev, envp, mj, mjf, ii, ff, rs, buf, sst, tb, tc, tse, theta, rec, obs,
                  scr[i])
    return _summary(rec)


@njit(cache=True)
def batch_step_serial(icfg, cfg, div, xd_tab, xdd_tab, actions, skip, state, kk, tau_prev,
                      z_prev, envp, mj, mjf, ii, ff, rs, buf, sst, tb, tc, tse, theta, rec, obs,
                      scr):
    """:func:`batch_step` on the calling thread (small N: a parallel region's fork and
    join cost more than the envs' work, and far more on a machine shared with other jobs)."""
    for i in range(state.shape[0]):
        _env_step(i, icfg, cfg, div, xd_tab, xdd_tab, actions, skip, state, kk, tau_prev,
                  z_prev, envp, mj, mjf, ii, ff, rs, buf, sst, tb, tc, tse, theta, rec, obs,
                  scr[i])
    return _summary(rec)


ACTIONS_IN_RANGE, ACTIONS_BEYOND, ACTIONS_NOT_FINITE = 0, 1, 2
"""Results of :func:`action_status`."""


@njit(cache=True)
def action_status(actions):
    """Whether the (N, 6) actions are all in [-1, 1] (:data:`ACTIONS_IN_RANGE`), some finite
    ones beyond it (:data:`ACTIONS_BEYOND`) or some not finite (:data:`ACTIONS_NOT_FINITE`):
    the env's validation in one pass (numpy's min, max and isfinite take ~1.5 us each)."""
    out = ACTIONS_IN_RANGE
    for i in range(actions.shape[0]):
        for j in range(actions.shape[1]):
            v = actions[i, j]
            if not -1.0 <= v <= 1.0:  # also True for NaN
                if not math.isfinite(v):
                    return ACTIONS_NOT_FINITE
                out = ACTIONS_BEYOND
    return out


PARALLEL_MIN_ENVS = 16
"""From this many envs on, :class:`puma_gym.fast.batch.BatchKernel` steps them in parallel
(``numba.prange``); below, on one thread (:func:`batch_step_serial`)."""


@njit(cache=True)
def batch_observe(icfg, cfg, div, xd_tab, xdd_tab, sel, state, kk, envp, rec, obs):
    """The measurement (with the rate) and observation of the envs in ``sel`` (after a
    reset or ``set_state``); rec's step fields are left as they are except STATUS."""
    ws = np.empty(MEASURE_WS)
    for i in range(state.shape[0]):
        if sel[i]:
            r = rec[i]
            st = _measure_env(icfg, cfg, xd_tab, xdd_tab, state[i], kk[i], envp[i], True, r, ws)
            r[R.STATUS] = 0.0 if st == OK else ERR_RATE + st
            _observe_env(icfg, cfg, div, state[i], kk[i], envp[i], r, obs[i])


@njit(cache=True, parallel=True)
def batch_plant_step(state, tau, h, substeps, mp, ok):
    """The floor of :func:`batch_step`: one bare RK4 step of each env's plant (state (N, 12)
    advanced in place, torques (N, 6), model parameters mp (N, MP_SIZE)); ok[i]: A stayed SPD.
    No control, measurement or reward: the benchmark's lower bound per inner step."""
    for i in prange(state.shape[0]):
        w = np.empty(12 + RK4_WS)  # one allocation per env step, as batch_step makes
        new = w[0:12]
        ok[i] = rk4_w(state[i], tau[i], h, substeps, mp[i], new, w[12:])
        if ok[i]:
            for j in range(12):
                state[i, j] = new[j]
