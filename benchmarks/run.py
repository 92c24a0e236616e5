"""The benchmark cases of ``python -m benchmarks`` (see the package docstring)."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import statistics
import sys
import time
import types
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.core import Row, Settings, Table, machine_lines, time_blocks, time_calls

DT = 1.0e-3
CONTROLLERS = (
    "computed_torque", "smc_mdi1", "smc_mdi2", "smc_mdd1", "smc_mdd2", "casif1", "casif2"
)
AVOIDANCE = ("none", "repulsive_forces", "repulsive_torques", "repulsive_velocity")
THESIS_STACK = ("smc_mdi1", "repulsive_velocity")
SECTIONS = ("mujoco", "plant", "pieces", "inner", "env", "vector", "peer", "render")


# ------------------------------------------------------------------------------ scenario
def _payload(controller: str) -> float:
    from puma_gym.robot.params import PAYLOAD_N

    key = {"computed_torque": "computed_torque"}.get(controller)
    if key is None:
        key = "casif" if controller.startswith("casif") else "smc"
    return float(PAYLOAD_N[key])


def _q0() -> np.ndarray:
    from puma_gym.envs.puma560_avoid import start_configuration
    from puma_gym.robot.params import DEFAULT_TOOL_LENGTH
    from puma_gym.task.trajectory import thesis_trajectory

    return start_configuration(thesis_trajectory(), DEFAULT_TOOL_LENGTH)


def _stack(controller: str, avoidance: str, mode: str, fast: bool) -> Any:
    from baselines import make_stack

    return make_stack(
        controller, avoidance, reference_mode=mode, backend="compiled" if fast else "numpy"
    )


class ClosedLoop:
    """A control stack closing the loop on the MuJoCo plant, stepped like the env does."""

    def __init__(
        self, controller: str, avoidance: str, mode: str = "thesis", fast: bool = False,
        lean: bool = False,
    ):
        from puma_gym.plant import make_plant
        from puma_gym.robot.params import TORQUE_LIMITS

        self.stack = _stack(controller, avoidance, mode, fast)
        self.lean = lean  # stack.torque(...) instead of stack.step(...).tau_cmd
        self.plant = make_plant("mujoco", dt=DT, payload=_payload(controller))
        self.limits = np.asarray(TORQUE_LIMITS, dtype=np.float64)
        self.q0 = _q0()
        self.duration = float(self.stack.reference.trajectory.duration)
        self.reset()

    def reset(self) -> None:
        self.plant.reset(self.q0)
        self.stack.reset(self.q0)

    def run(self, n: int, record: list[Any] | None = None, every: int = 1) -> None:
        from puma_gym.plant.base import PlantDiverged

        plant, stack, lim = self.plant, self.stack, self.limits
        if self.lean and record is None:
            torque = stack.torque
            for _ in range(n):
                if plant.t >= self.duration - 0.5 * DT:
                    self.reset()
                tau = np.clip(torque(plant.t, plant.q, plant.qd, DT), -lim, lim)
                try:
                    plant.step(tau)
                except PlantDiverged:
                    self.reset()
            return
        for k in range(n):
            if plant.t >= self.duration - 0.5 * DT:
                self.reset()
            q, qd = plant.q, plant.qd
            out = stack.step(plant.t, q, qd, DT)
            tau = np.clip(out.tau_cmd, -lim, lim)
            if record is not None and k % every == 0:
                record.append((q, qd, out.reference, tau))
            try:
                plant.step(tau)
            except PlantDiverged:
                self.reset()


_RECORD: dict[str, list[Any]] = {}


def _HOLD() -> np.ndarray:  # noqa: N802 - a constant, computed once
    from puma_gym.robot.dynamics import ClosedFormModel

    if "hold" not in _RECORD:
        _RECORD["hold"] = [ClosedFormModel().gravity(_q0())]
    return _RECORD["hold"][0]


def recorded_states() -> list[Any]:
    """(q, qd, reference, tau) every 8 ms along one closed-loop thesis episode (SMC-MDI1 +
    repulsive velocity, thesis reference), so pieces are timed on realistic states,
    avoidance zone included."""
    if "thesis" not in _RECORD:
        loop = ClosedLoop(*THESIS_STACK, mode="thesis", fast=False)
        rec: list[Any] = []
        loop.run(int(round(loop.duration / DT)), record=rec, every=8)
        _RECORD["thesis"] = rec
    return _RECORD["thesis"]


def _cycle(seq: list[Any], fn: Callable[[Any], object]) -> Callable[[int], None]:
    state = {"i": 0}
    n_seq = len(seq)

    def run(n: int) -> None:
        i = state["i"]
        for _ in range(n):
            fn(seq[i])
            i = (i + 1) % n_seq
        state["i"] = i

    return run


# ------------------------------------------------------------------------------ sections
def bench_mujoco(t: Table, s: Settings) -> None:
    import mujoco

    from puma_gym.plant.mujoco_plant import load_model

    q0 = _q0()

    def bare(integrator: str | None) -> Row:
        m = load_model()
        if integrator is not None:
            m.opt.integrator = getattr(mujoco.mjtIntegrator, integrator)
        d = mujoco.MjData(m)
        _held_at_start(m, d)
        step = mujoco.mj_step

        def run(n: int) -> None:
            for _ in range(n):
                step(m, d)
            d.qpos[:6] = q0  # back to the start pose for the next block
            d.qvel[:] = 0.0

        row = time_blocks(run, Settings(s.block, max(s.repeats, 15), s.warmup))
        name = mujoco.mjtIntegrator(m.opt.integrator).name
        row.note = (
            f"project MJCF, opt.integrator = {name}, dt = {m.opt.timestep:g} s, at the "
            "start pose, held by the closed-form gravity torque (qfrc_applied)"
        )
        return row

    base = t.guarded("MuJoCo", "bare mj_step (project model)", lambda: bare(None))
    if base.us is not None:
        t.base_us = base.us
        t.base_name = "bare mj_step"
        m = load_model()
        d = mujoco.MjData(m)
        _held_at_start(m, d)

        def probe() -> None:
            laps = []
            for _ in range(20):
                t0 = time.perf_counter()
                for _ in range(10):
                    mujoco.mj_step(m, d)
                laps.append(time.perf_counter() - t0)
            t.probes.append(statistics.median(laps) / 10 * 1e6)
            d.qpos[:6] = q0
            d.qvel[:] = 0.0

        t.probe = probe
    t.guarded("MuJoCo", "bare mj_step, Euler", lambda: bare("mjINT_EULER"))
    t.guarded("MuJoCo", "bare mj_step, implicitfast", lambda: bare("mjINT_IMPLICITFAST"))


def bench_plant(t: Table, s: Settings) -> None:
    from puma_gym.plant import make_plant
    from puma_gym.robot.dynamics import ClosedFormModel

    q0 = _q0()
    hold = ClosedFormModel(payload=315.0).gravity(q0)

    def plant_row(backend: str) -> Row:
        pl = make_plant(backend, dt=DT, payload=315.0)
        pl.reset(q0)

        def run(n: int) -> None:
            for _ in range(n):
                pl.step(hold)
            pl.reset(q0)

        row = time_blocks(run, s)
        row.note = f"friction on, payload 315 N, holding torque, dt = {DT:g} s"
        return row

    t.guarded("Plant", "MujocoPlant.step", lambda: plant_row("mujoco"))
    t.guarded("Plant", "AnalyticPlant.step (RK4)", lambda: plant_row("analytic"))


def bench_pieces(t: Table, s: Settings) -> None:
    from baselines import make_controller
    from puma_gym.avoidance import make_avoidance
    from puma_gym.control.reference import JointReferenceGenerator
    from puma_gym.robot.kinematics import task_jacobian
    from puma_gym.task.trajectory import thesis_trajectory

    sec = "Pieces (one call, states along a closed-loop thesis episode)"
    traj = thesis_trajectory()
    n_ep = int(round(traj.duration / DT))

    def reference_row(mode: str, fast: bool) -> Row:
        kw = {"fast": True} if fast else {}
        gen = JointReferenceGenerator(traj, mode=mode, **kw)
        gen.reset()
        state = {"k": 0}

        def run(n: int) -> None:
            k = state["k"]
            for _ in range(n):
                k += 1
                if k >= n_ep:
                    gen.reset()
                    k = 0
                gen.step(k * DT, DT)
            state["k"] = k

        row = time_blocks(run, s)
        row.note = "JointReferenceGenerator.step, no self-motion"
        return row

    for mode in ("thesis", "clik"):
        t.guarded(sec, f"reference {mode} mode, numpy", lambda m=mode: reference_row(m, False))
        t.guarded(sec, f"reference {mode} mode, fast", lambda m=mode: reference_row(m, True))

    def controller_row(name: str, fast: bool) -> Row:
        rec = recorded_states()
        ctrl = make_controller(name, payload=_payload(name))
        if fast:
            from puma_gym.fast import fast_controller

            ctrl = fast_controller(ctrl)
        ctrl.reset()
        row = time_blocks(_cycle(rec, lambda r: ctrl.compute(r[0], r[1], r[2], DT)), s)
        row.note = "compute(q, qd, ref, dt)"
        return row

    for name in CONTROLLERS:
        t.guarded(sec, f"controller {name}, numpy", lambda n=name: controller_row(n, False))
        t.guarded(sec, f"controller {name}, fast", lambda n=name: controller_row(n, True))
    for name in CONTROLLERS[1:]:  # issue 16 goal 3: the CASIF law beside the SMC laws
        t.guarded(sec, f"compiled law {name} alone", lambda n=name: _law_kernel_row(n, s))

    def avoidance_row(name: str, fast: bool) -> Row:
        rec = recorded_states()
        av = make_avoidance(name)
        if fast:
            from puma_gym.fast import fast_avoidance

            av = fast_avoidance(av)
        if av.kind == "velocity":
            items = [(r[2].q_d, task_jacobian(r[2].q_d, "thesis")) for r in rec]
            row = time_blocks(_cycle(items, lambda x: av.velocity(x[0], x[1])), s)
            row.note = "velocity(q, J_task)"
        else:
            row = time_blocks(_cycle(rec, lambda r: av.torque(r[0], r[1])), s)
            row.note = "torque(q, qd)"
        return row

    for name in AVOIDANCE:
        t.guarded(sec, f"avoidance {name}, numpy", lambda n=name: avoidance_row(n, False))
        t.guarded(sec, f"avoidance {name}, fast", lambda n=name: avoidance_row(n, True))


def _law_kernel_row(name: str, s: Settings) -> Row:
    """One compiled law (an SMC or CASIF kernel) called from a compiled loop over the recorded
    states: the law's own cost, without the Python call that the "fast" controller rows pay.
    The loop's own overhead (slicing the state, the call) is in every row alike."""
    from numba import njit

    from baselines import make_controller
    from puma_gym.fast import _casif, _ctrl
    from puma_gym.fast.pieces import CTRL_CASIF, CTRL_SMC, ControllerPack
    from puma_gym.fast.stack import _adaptive_state

    rec = recorded_states()
    states = np.array([
        np.concatenate([q, qd, ref.q_d, ref.qd_d, ref.qdd_d]) for q, qd, ref, _ in rec
    ])
    ctrl = make_controller(name, payload=_payload(name))
    ctrl.reset()
    pack = ControllerPack(ctrl)
    if pack.kind not in (CTRL_SMC, CTRL_CASIF):
        raise RuntimeError(f"{name} has no SMC or CASIF kernel")
    casif = pack.kind == CTRL_CASIF
    theta = _adaptive_state(ctrl, pack.kind)
    ws = np.empty(_casif.CASIF_WS if casif else _ctrl.SMC_WS)
    tau, s_out = np.empty(6), np.empty(6)

    @njit
    def smc_loop(x, k0, n, cp, ci, mp, theta, tau, s_out, ws):  # pragma: no cover - compiled
        for j in range(n):
            r = x[(k0 + j) % x.shape[0]]
            _ctrl.smc_compute_w(r[0:6], r[6:12], r[12:18], r[18:24], r[24:30], DT, cp, ci, mp,
                                theta, tau, s_out, ws)

    @njit
    def casif_loop(x, k0, n, ci, st, tau, s_out, ws):  # pragma: no cover - compiled
        for j in range(n):
            r = x[(k0 + j) % x.shape[0]]
            _casif.casif_compute_w(r[0:6], r[6:12], r[12:18], r[18:24], DT, ci, st, tau, s_out,
                                   ws)

    pos = {"k": 0}

    def run(n: int) -> None:
        if casif:
            casif_loop(states, pos["k"], n, pack.ci, theta, tau, s_out, ws)
        else:
            smc_loop(states, pos["k"], n, pack.cp, pack.ci, pack.mp, theta, tau, s_out, ws)
        pos["k"] = (pos["k"] + n) % states.shape[0]

    run(2)  # compiles
    row = time_blocks(run, s)
    row.note = "the compiled law called from a compiled loop over recorded states (goal 3)"
    return row


def _paired(sec: str, name: str, ours: Callable[[int], float], peer: Callable[[int], float],
            what: str, goal: str, s: Settings) -> Row:
    """A goal as a paired ratio: alternating blocks of the two loops (each callable runs n
    steps and returns its seconds), the ratio per pair of blocks, its median (a shared
    machine's load drifts between separate rows; within a pair of adjacent 200-step blocks
    it is nearly the same for both)."""
    block, rounds = (50, 20) if s.quick else (200, 60)
    ours(block), peer(block)  # warm-up
    ratios, ours_us = [], []
    for _ in range(rounds):
        a, b = ours(block), peer(block)
        ratios.append(a / b)
        ours_us.append(a / block * 1e6)
    qs = statistics.quantiles(ratios, n=4)
    return Row(sec, name, us=statistics.median(ours_us), note=(
        f"{statistics.median(ratios):.2f}x {what} (median of {rounds} pairs of alternating "
        f"{block}-step blocks; quartiles {qs[0]:.2f}-{qs[2]:.2f}); goal: {goal}"))


def bench_inner(t: Table, s: Settings) -> None:
    sec = "Inner step: plant + reference + controller + avoidance (MuJoCo plant, closed loop)"

    def inner_row(ctrl: str, av: str, mode: str, fast: bool, lean: bool = False) -> Row:
        loop = ClosedLoop(ctrl, av, mode=mode, fast=fast, lean=lean)
        row = time_blocks(loop.run, s)
        row.note = f"{mode} reference; repeats of {s.block} steps along the episode" + (
            "; stack.torque(): the commanded torque only, as the env's self-motion mode calls it"
            if lean else "; stack.step(...).tau_cmd (the full StackOutput, as a BaselinePolicy)"
        )
        return row

    for mode in ("thesis", "clik"):
        for fast in (False, True):
            tag = "fast" if fast else "numpy"
            t.guarded(
                sec,
                f"THESIS STACK smc_mdi1/repulsive_velocity, {mode} ref, {tag}",
                lambda m=mode, f=fast: inner_row(*THESIS_STACK, m, f),
            )
        t.guarded(
            sec,
            f"THESIS STACK smc_mdi1/repulsive_velocity, {mode} ref, fast, torque()",
            lambda m=mode: inner_row(*THESIS_STACK, m, True, True),
        )
    for ctrl in ("casif1", "casif2"):  # issue 16 goal 3: at most the SMC stack's cost
        for fast, lean in ((False, False), (True, False), (True, True)):
            tag = ("fast, torque()" if lean else "fast") if fast else "numpy"
            t.guarded(
                sec,
                f"CASIF STACK {ctrl}/repulsive_velocity, thesis ref, {tag}",
                lambda c=ctrl, f=fast, ln=lean: inner_row(c, "repulsive_velocity", "thesis", f, ln),
            )
    for ctrl in CONTROLLERS:
        for av in AVOIDANCE:
            for fast in (False, True):
                tag = "fast" if fast else "numpy"
                t.guarded(
                    sec,
                    f"{ctrl}/{av}, {tag}",
                    lambda c=ctrl, a=av, f=fast: inner_row(c, a, "thesis", f),
                )

    def timed(ctrl: str) -> Callable[[int], float]:
        loop = ClosedLoop(ctrl, "repulsive_velocity", mode="thesis", fast=True, lean=True)

        def run(n: int) -> float:
            t0 = time.perf_counter()
            loop.run(n)
            return time.perf_counter() - t0

        return run

    # goal 3 as paired ratios (single rows drift here), against the cheapest SMC stack and
    # the dearest: "at most the SMC stacks' cost" read strictly and leniently
    for ctrl in ("casif1", "casif2"):
        for smc in ("smc_mdi1", "smc_mdd2"):
            name = f"CASIF STACK {ctrl} / SMC STACK {smc}, paired"
            t.guarded(sec, name, lambda c=ctrl, sm=smc, nm=name: _paired(
                sec, nm, timed(c), timed(sm),
                f"the {sm} stack's inner step (repulsive_velocity, thesis ref, fast, torque())",
                "at most 1x (issue 16)", s))


def _held_at_start(m: Any, d: Any) -> None:
    """Put MjData ``d`` of model ``m`` at the start pose, at rest, held by the closed-form
    gravity torque (not MuJoCo's exact bias, which would leave the state at rest with
    denormal velocities, slow arithmetic that no episode has)."""
    import mujoco

    d.qpos[:6] = _q0()
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    d.qfrc_applied[:6] = _HOLD()


def _recorded_actions() -> np.ndarray:
    from puma_gym.robot.params import TORQUE_LIMITS

    rec = recorded_states()
    # torques recorded every 8 ms; hold each for 8 steps (an open-loop replay: the env
    # follows the thesis motion closely, and resets if it drifts out of the tracking bound)
    tau = np.array([r[3] for r in rec])
    return np.repeat(tau / np.asarray(TORQUE_LIMITS), 8, axis=0)


def _env_steps(env: Any, actions: np.ndarray) -> Callable[[int], float]:
    """``run(n)``: n ``env.step`` calls replaying ``actions`` cyclically (from a reset with
    seed 0; an episode's end resets and restarts the actions); returns their seconds, the
    resets excluded."""
    state = {"k": 0}
    env.reset(seed=0)
    n_act = len(actions)

    def run(n: int) -> float:
        k = state["k"]
        spent = 0.0
        for _ in range(n):
            a = actions[k % n_act]
            k += 1
            t0 = time.perf_counter()
            _, _, term, trunc, _ = env.step(a)
            spent += time.perf_counter() - t0
            if term or trunc:
                env.reset()
                k = 0
        state["k"] = k
        return spent

    return run


def _env_row(env: Any, actions: np.ndarray, s: Settings, inner: int) -> Row:
    return time_calls(_env_steps(env, actions), s, steps_per_call=inner)


def _readme_loop() -> Callable[[int], float]:
    """``run(n)``: n iterations of the README's loop as written (default arguments,
    ``policy.predict`` + ``env.step``); returns their seconds (resets excluded)."""
    import gymnasium as gym

    import baselines
    import puma_gym  # noqa: F401 - registers the ids

    env = gym.make("Puma560Avoid-v0")
    policy = baselines.make("smc_mdi1", avoidance="repulsive_velocity")
    state: dict[str, Any] = {}

    def restart() -> None:
        state["obs"], _ = env.reset(seed=0)
        policy.reset()

    restart()

    def run(n: int) -> float:
        spent = 0.0
        for _ in range(n):
            t0 = time.perf_counter()
            action, _ = policy.predict(state["obs"])
            state["obs"], _, term, trunc, _ = env.step(action)
            spent += time.perf_counter() - t0
            if term or trunc:
                restart()
        return spent

    return run


def _numpy_paths(env: Any) -> None:
    """Put an env on its pure-numpy paths (the tested ground truth): numpy measurement and,
    in self-motion mode, the numpy control stack."""
    env._fast_measure = None
    if env._stack is not None:
        env._stack.fast = False


def bench_env(t: Table, s: Settings) -> None:
    import gymnasium as gym

    import puma_gym  # noqa: F401 - registers the ids

    sec = "env.step (gym.make, MuJoCo plant, default rates; resets excluded)"

    def torque_row(numpy_paths: bool) -> Row:
        env = gym.make("Puma560Avoid-v0", step_kernel=not numpy_paths)
        if numpy_paths:
            _numpy_paths(env.unwrapped)
        row = _env_row(env, _recorded_actions(), s, 1)
        row.note = "torque mode, action_repeat 1: per env.step = per inner step" + (
            "; numpy measurement in the Python step loop (reference)" if numpy_paths
            else "; default (one compiled call per env.step: step_kernel)"
        )
        return row

    def self_motion_row(avoidance: str, numpy_paths: bool, python_loop: bool = False) -> Row:
        kernel = not (numpy_paths or python_loop)
        env = gym.make("Puma560AvoidSelfMotion-v0", avoidance=avoidance, step_kernel=kernel)
        if numpy_paths:
            _numpy_paths(env.unwrapped)
        rep = int(env.unwrapped.action_repeat)
        actions = np.zeros((1, 6))
        row = _env_row(env, actions, Settings(max(s.block // rep, 20), s.repeats, 5), rep)
        per_call = row.us * rep
        row.note = (
            f"self-motion mode, smc_mdi1/{avoidance}, clik ref, zero action; per inner step "
            f"(env.step = {rep} inner steps = {per_call:.0f} us)"
            + ("; numpy stack and measurement in the Python step loop (reference)"
               if numpy_paths
               else "; compiled stack and measurement in the Python step loop "
               "(step_kernel=False)" if python_loop
               else "; default: " + ("one compiled call per env.step (step_kernel)"
                                     if env.unwrapped._kernel is not None
                                     else "compiled stack and measurement, Python step loop"))
        )
        return row

    def readme_loop_row() -> Row:
        """The README's loop as written: default arguments, policy.predict + env.step."""
        row = time_calls(_readme_loop(), s)
        row.note = (
            "README loop: gym.make('Puma560Avoid-v0') + baselines.make('smc_mdi1', "
            "avoidance='repulsive_velocity'), policy.predict + env.step, default arguments "
            "(goal of issue 16: at most 4x a bare mj_step)"
        )
        return row

    t.guarded(sec, "README loop (predict + env.step)", readme_loop_row)
    t.guarded(sec, "Puma560Avoid-v0 torque mode", lambda: torque_row(False))
    t.guarded(sec, "Puma560Avoid-v0 torque mode, numpy paths", lambda: torque_row(True))
    for av in ("none", "repulsive_velocity"):
        t.guarded(
            sec, f"Puma560AvoidSelfMotion-v0 {av}", lambda a=av: self_motion_row(a, False)
        )
        t.guarded(
            sec,
            f"Puma560AvoidSelfMotion-v0 {av}, numpy paths",
            lambda a=av: self_motion_row(a, True),
        )
    t.guarded(
        sec, "Puma560AvoidSelfMotion-v0 none, Python step loop",
        lambda: self_motion_row("none", False, python_loop=True),
    )


def bench_vector(t: Table, s: Settings) -> None:
    import gymnasium as gym

    from puma_gym.envs.puma560_avoid import make_env

    sec = "Vector env, torque mode (aggregate inner steps per second)"
    actions = _recorded_actions()

    def vector_row(venv: Any, n_envs: int, note: str) -> Row:
        venv.reset(seed=0)
        state = {"k": 0}

        def run(n: int) -> None:
            k = state["k"]
            for _ in range(n):
                venv.step(np.tile(actions[k % len(actions)], (n_envs, 1)))
                k += 1
            state["k"] = k

        steps = max(20, s.block // n_envs)
        row = time_blocks(run, Settings(steps, max(3, s.repeats // 2), 5), steps_per_call=n_envs)
        row.rate = 1e6 / row.us
        row.note = note
        venv.close()
        return row

    def sync_row(n_envs: int) -> Row:
        venv = gym.vector.SyncVectorEnv([make_env for _ in range(n_envs)])
        note = f"gymnasium.vector.SyncVectorEnv, N = {n_envs} (autoreset included)"
        return vector_row(venv, n_envs, note)

    for n in (1, 8, 64):
        t.guarded(sec, f"SyncVectorEnv N={n}", lambda n=n: sync_row(n))

    floor: dict[int, float] = {}

    def floor_row(n_envs: int) -> Row:
        """N bare compiled plant steps (RK4 of the closed-form model, prange over envs): the
        floor of the batched env's inner step, measured in this run."""
        import numba

        from puma_gym.fast._batch import ENV_LAYOUT, batch_plant_step
        from puma_gym.fast.pieces import _model_params
        from puma_gym.robot.dynamics import ClosedFormModel
        from puma_gym.robot.params import TORQUE_LIMITS

        mp0 = _model_params(ClosedFormModel(payload=0.0))
        assert mp0 is not None and mp0.size == ENV_LAYOUT.widths["PLANT"]
        mp = np.tile(mp0, (n_envs, 1))
        q0 = np.array([0.0, -0.5, 0.3, 0.3, 0.9, 0.2])
        state = np.tile(np.concatenate([q0, np.zeros(6)]), (n_envs, 1))
        ok = np.zeros(n_envs, dtype=np.bool_)
        tl = np.asarray(TORQUE_LIMITS, dtype=np.float64)
        state0 = state.copy()
        k = {"k": 0}

        def run(n: int) -> None:
            j = k["k"]
            for _ in range(n):
                tau = np.ascontiguousarray(np.tile(actions[j % len(actions)] * tl, (n_envs, 1)))
                batch_plant_step(state, tau, 1e-3, 1, mp, ok)
                j += 1
                if j % 500 == 0:
                    state[:] = state0
            k["k"] = j

        steps = max(20, s.block // n_envs)
        row = time_blocks(run, Settings(steps, max(3, s.repeats // 2), 5), steps_per_call=n_envs)
        row.rate = 1e6 / row.us
        floor[n_envs] = row.rate
        row.note = (
            f"floor: {n_envs} bare compiled RK4 plant steps per call (numba prange, "
            f"{numba.get_num_threads()} threads), no control/measurement/reward"
        )
        return row

    def mj_floor_row(n_envs: int) -> Row:
        """N bare ``mujoco.mj_step`` calls from Python on N mjData of the project model, one
        after the other: the reference of the MuJoCo batched rows (issue 16: at least 0.8x
        its rate)."""
        import mujoco

        from puma_gym.plant.mujoco_plant import MujocoPlant
        from puma_gym.robot.params import TORQUE_LIMITS

        plants = [MujocoPlant() for _ in range(n_envs)]
        pairs = [(p.model, p.data) for p in plants]
        tl = np.asarray(TORQUE_LIMITS, dtype=np.float64)
        k = {"k": 0}
        step = mujoco.mj_step

        def run(n: int) -> None:
            j = k["k"]
            for _ in range(n):
                tau = actions[j % len(actions)] * tl
                for m, d in pairs:
                    d.ctrl[:] = tau
                    step(m, d)
                j += 1
                if j % 500 == 0:
                    for p in plants:
                        p.reset(np.zeros(6))
            k["k"] = j

        steps = max(20, s.block // n_envs)
        row = time_blocks(run, Settings(steps, max(3, s.repeats // 2), 5), steps_per_call=n_envs)
        row.rate = 1e6 / row.us
        floor[-n_envs] = row.rate
        row.note = f"reference: {n_envs} bare mujoco.mj_step calls from Python (one thread)"
        return row

    def batched_row(
        n_envs: int, mode: str = "torque", plant: str = "analytic", full_info: bool = True
    ) -> Row:
        import numba

        from puma_gym.envs.batched import make_batched_env

        kw: dict[str, Any] = {"num_envs": n_envs}
        if plant != "analytic":
            kw["plant"] = plant
        if not full_info:
            kw["full_info"] = False
        if mode == "self_motion":
            kw["action_mode"] = "self_motion"
        venv = make_batched_env(**kw)
        rep = int(venv.action_repeat)
        args = ", ".join(f"{k}={v!r}" for k, v in kw.items())
        note = (
            f"puma_gym.envs.batched.make_batched_env({args}), compiled N-env kernel, "
            f"{numba.get_num_threads()} threads"
        )
        row = vector_row(venv, n_envs, note)
        if rep > 1 and row.us is not None and row.rate is not None:  # per inner step
            row.us /= rep
            row.rate *= rep
            if row.spread is not None:
                row.spread = (row.spread[0] / rep, row.spread[1] / rep)
            row.note += f"; smc_mdi1 + clik stack, {rep} inner steps per env.step"
        ref = -n_envs if plant == "mujoco" else n_envs
        if ref in floor and row.rate:
            what = "N bare mj_step calls'" if plant == "mujoco" else "the floor's"
            row.note += f"; {row.rate / floor[ref]:.2f}x {what} rate"
        return row

    t.guarded(sec, "compiled plant floor N=64", lambda: floor_row(64))
    for n in (1, 8, 64):
        t.guarded(sec, f"batched env N={n}", lambda n=n: batched_row(n))
    t.guarded(  # the same step without the per-env info dict (a training loop's choice)
        sec, "batched env N=64 full_info=False", lambda: batched_row(64, full_info=False)
    )
    t.guarded(
        sec, "batched env N=64 self-motion", lambda: batched_row(64, "self_motion")
    )
    t.guarded(sec, "N=64 bare mj_step calls", lambda: mj_floor_row(64))
    t.guarded(sec, "batched env N=64 MuJoCo", lambda: batched_row(64, plant="mujoco"))
    t.guarded(
        sec, "batched env N=64 MuJoCo self-motion",
        lambda: batched_row(64, "self_motion", "mujoco"),
    )


def bench_peer(t: Table, s: Settings) -> None:
    import gymnasium as gym

    sec = "Peer reference"
    note = ""
    if importlib.util.find_spec("imageio") is None:
        # gymnasium.envs.mujoco imports imageio at module level for video rendering only;
        # the bench never renders, so a stand-in lets Reacher-v5 construct without it.
        sys.modules.setdefault("imageio", types.ModuleType("imageio"))
        note = " (imageio not installed: a stand-in module was used; rendering unused)"

    def reacher() -> Row:
        env = gym.make("Reacher-v5")
        env.action_space.seed(0)
        actions = np.array([env.action_space.sample() for _ in range(1000)])
        row = _env_row(env, actions, s, 1)
        row.note = "gymnasium Reacher-v5 env.step (gym.make, frame_skip 2, resets excluded)" + note
        return row

    t.guarded(sec, "Reacher-v5 env.step", reacher)

    def paired(name: str, ours: Callable[[int], float], peer: Callable[[int], float],
               what: str, goal: str) -> Row:
        return _paired(sec, name, ours, peer, what, goal, s)

    def bare_mj_step() -> Callable[[int], float]:
        import mujoco

        from puma_gym.plant.mujoco_plant import load_model

        m = load_model()
        d = mujoco.MjData(m)

        def run(n: int) -> float:
            _held_at_start(m, d)
            t0 = time.perf_counter()
            for _ in range(n):
                mujoco.mj_step(m, d)
            return time.perf_counter() - t0

        return run

    def reacher_steps() -> Callable[[int], float]:
        env = gym.make("Reacher-v5")
        env.action_space.seed(0)
        return _env_steps(env, np.array([env.action_space.sample() for _ in range(1000)]))

    import puma_gym  # noqa: F401 - registers the ids

    t.guarded(sec, "README loop / bare mj_step, paired", lambda: paired(
        "README loop / bare mj_step, paired", _readme_loop(), bare_mj_step(),
        "a bare mj_step (project model, RK4)", "at most 4x (issue 16)"))
    t.guarded(sec, "torque env.step / Reacher-v5 env.step, paired", lambda: paired(
        "torque env.step / Reacher-v5 env.step, paired",
        _env_steps(gym.make("Puma560Avoid-v0"), _recorded_actions()), reacher_steps(),
        "a Reacher-v5 env.step", "below 1x (issue 16)"))


# ------------------------------------------------------------------------------ rendering
def _frame_seconds(make: Callable[[], Any], frames: int) -> float:
    """Median seconds of one ``env.render()`` (rgb_array), a fresh env, first frame excluded."""
    env = make()
    env.reset(seed=0)
    env.render()  # GL context, shaders and textures
    times = []
    for _ in range(frames):
        t0 = time.perf_counter()
        env.render()
        times.append(time.perf_counter() - t0)
    env.close()
    return statistics.median(times)


def bench_render(t: Table, s: Settings) -> None:
    """One rgb_array frame vs one Reacher-v5 frame (same run), and an 8 s recorded episode.

    The two envs are measured in turns (three rounds, each a fresh env whose context is
    closed before the other's is made: GL contexts of one process are not shared), the
    median of each; ``us`` is microseconds per frame. The recording row is the wall time of
    a whole torque-mode thesis episode (smc_mdi1 policy) under
    ``puma_gym.envs.video.RecordVideo``: stepping, the frames and the MP4 encoding.
    """
    import gymnasium as gym

    import puma_gym  # noqa: F401 - registers the ids

    sec = "Rendering (rgb_array, MUJOCO_GL=" + (os.environ.get("MUJOCO_GL") or "unset") + ")"
    frames = 5 if s.repeats <= 3 else 15
    qualities = ("fast", "pretty")
    cache: dict[str, Any] = {}

    def measure() -> dict[str, float]:
        """Median frame seconds per env, measured once for the three rows."""
        if "error" in cache:
            raise cache["error"]
        if "s" not in cache:
            try:
                times: dict[str, list[float]] = {q: [] for q in ("peer", *qualities)}
                for _ in range(3):
                    times["peer"].append(
                        _frame_seconds(
                            lambda: gym.make("Reacher-v5", render_mode="rgb_array"), frames
                        )
                    )
                    for quality in qualities:
                        times[quality].append(
                            _frame_seconds(
                                lambda q=quality: gym.make(
                                    "Puma560Avoid-v0", render_mode="rgb_array",
                                    render_quality=q,
                                ),
                                frames,
                            )
                        )
            except Exception as exc:
                cache["error"] = exc
                raise
            cache["s"] = {k: statistics.median(v) for k, v in times.items()}
        return dict(cache["s"])

    def peer_row() -> Row:
        us = measure()["peer"] * 1e6
        return Row(sec, "Reacher-v5 frame (480x480)", us=us, note="gymnasium defaults")

    def our_row(quality: str) -> Row:
        m = measure()
        return Row(
            sec,
            f"Puma560Avoid-v0 frame (640x480, {quality})",
            us=m[quality] * 1e6,
            note=f"{m[quality] / m['peer']:.2f}x a Reacher-v5 frame (goal for the default "
            "'fast': at most 2x)",
        )

    t.guarded(sec, "Reacher-v5 frame (480x480)", peer_row)
    for quality in qualities:
        t.guarded(sec, f"Puma560Avoid-v0 frame (640x480, {quality})", lambda q=quality: our_row(q))

    def recording() -> Row:
        import tempfile
        from pathlib import Path

        import imageio.v2 as imageio

        import baselines
        from puma_gym.envs.video import RecordVideo

        with tempfile.TemporaryDirectory() as folder:
            t0 = time.perf_counter()
            env = RecordVideo(
                gym.make("Puma560Avoid-v0", render_mode="rgb_array"), f"{folder}/videos",
                episode_trigger=lambda _: True,
            )
            policy = baselines.make("smc_mdi1")
            obs, _ = env.reset(seed=0)
            policy.reset()
            done, steps = False, 0
            while not done:
                obs, _, terminated, truncated, _ = env.step(policy.predict(obs)[0])
                done, steps = terminated or truncated, steps + 1
            env.close()
            wall = time.perf_counter() - t0
            (clip,) = Path(folder, "videos").glob("*.mp4")
            reader = imageio.get_reader(str(clip))
            n_frames, fps = reader.count_frames(), float(reader.get_meta_data()["fps"])
            reader.close()
        return Row(
            sec,
            "8 s torque episode recorded (RecordVideo)",
            us=wall * 1e6,
            note=f"{wall:.1f} s wall for {steps} steps (goal < 60 s): clip of {n_frames} "
            f"frames at {fps:g} fps = {n_frames / fps:.2f} s",
        )

    t.guarded(sec, "8 s torque episode recorded (RecordVideo)", recording)


_BENCHES: dict[str, Callable[[Table, Settings], None]] = {
    "mujoco": bench_mujoco,
    "plant": bench_plant,
    "pieces": bench_pieces,
    "inner": bench_inner,
    "env": bench_env,
    "vector": bench_vector,
    "peer": bench_peer,
    "render": bench_render,
}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    p.add_argument("--quick", action="store_true", help="short blocks (a smoke run)")
    p.add_argument("--only", nargs="+", choices=SECTIONS, help="run only these sections")
    args = p.parse_args(argv)
    s = Settings.make(args.quick)
    t = Table()
    header = machine_lines()
    t0 = time.perf_counter()
    sections = args.only or list(SECTIONS)
    if "mujoco" not in sections:
        sections = ["mujoco", *sections]  # the ratio denominator is always measured
    for name in SECTIONS:
        if name in sections:
            _BENCHES[name](t, s)
            if name == "mujoco" and t.base_us is not None:
                t.probes.append(t.base_us)
            print(f"[bench] {name} done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    print("puma-gym benchmark: one inner step and its pieces (all figures from this run)")
    for line in header:
        print(line)
    if t.probes:
        t.base_us = statistics.median(t.probes)
    print(
        f"timing: median over {s.repeats} repeats of {s.block} consecutive steps "
        f"(min-max shown), after {s.warmup} warm-up steps; each repeat timed in mini-blocks "
        f"of 10 steps, those longer than 3x the repeat's median and > 1 ms above it (OS "
        f"preemption on this shared machine) dropped and counted. Ratio = figure / bare mj_step of "
        f"the project model = {t.base_us:.2f} us: the median of {len(t.probes)} mj_step "
        f"probes (median of 20 x 10 steps) interleaved with the rows of this run (min "
        f"{min(t.probes):.2f}, max {max(t.probes):.2f} us), so that load changes during the "
        f"run affect numerator and denominator alike" if t.base_us else "timing: n/a"
    )
    print(t.render())
    print(f"\n(total bench time {time.perf_counter() - t0:.0f} s)")
    return 0
