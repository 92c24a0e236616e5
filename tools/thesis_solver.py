"""Issue 15, hypothesis 2: the thesis's laws in continuous time inside a variable-step solver.

``python tools/thesis_solver.py [--laws smc_mdi1,smc_mdd1,computed_torque] [--rtol 1e-3]
[--atol 1e-6] [--duration 8] [--time-limit 300] [--out results/readings/solver.csv]``

The analytic plant (Annex 4 model, thesis friction, the payload of the law's test, 315 /
310 N) and the law are one ODE ``x = (q, qd)``, ``qdd = A^-1 (tau(t, q, qd) - H)``, integrated
by scipy's ``solve_ivp`` (RK45 = Dormand-Prince, MATLAB ode45's method; default rtol/atol
1e-3 / 1e-6 are ode45's defaults) with the thesis's ``sign()`` switching (no boundary layer)
and the thesis's discontinuous Coulomb friction: the "variable_step" value of
``Reading.solver``. The laws are the project's own (``baselines``, ``switching="sign"``),
evaluated at every solver stage; their nominal model is the plant's (payload known, D6).

The joint reference (thesis mode, Remark 4.1: q_d = IK(X_d), qd_d = J+ Xd_dot) is
precomputed on a 1 ms grid by ``JointReferenceGenerator`` and interpolated (cubic Hermite
for q_d and qd_d, linear for qdd_d; interpolation error ~h^3/ qdd_dot: < 1e-9 rad, far below
the errors measured). Task errors are sampled every 1 ms from the dense output, with the
env's error definition (``kinematics.task_error``). Only the non-adaptive laws (MDI1, MDD1)
and computed torque are run: the adaptive ones carry an integrator state inside the
controller object, which a solver's rejected steps would corrupt.

Cost is bounded: ``max_step`` (default 10 ms) and a wall-clock ``--time-limit`` per run
(the RHS raises once it is exceeded; the run is reported as stopped at the last accepted
time). Output: one row per law and tolerance with the maximum errors (mm, deg), maximum
torques (N m), the number of RHS calls, the reached time and the wall time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines import make_controller  # noqa: E402
from puma_gym.control.base import Reference  # noqa: E402
from puma_gym.control.reference import JointReferenceGenerator  # noqa: E402
from puma_gym.robot.dynamics import ClosedFormModel  # noqa: E402
from puma_gym.robot.kinematics import task_coordinates, task_error  # noqa: E402
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH  # noqa: E402
from puma_gym.task.trajectory import thesis_trajectory  # noqa: E402

PAYLOAD = {"computed_torque": 310.0, "smc_mdi1": 315.0, "smc_mdd1": 315.0}
"""N: the payload of each law's thesis test (Tab. 2.x: 310 N, Tab. 4.x: 315 N)."""


class _Timeout(RuntimeError):
    pass


class ReferenceTable:
    """Thesis-mode joint reference and task reference on a grid, interpolated in t."""

    def __init__(self, duration: float, h: float = 1e-3) -> None:
        self.traj = thesis_trajectory()
        gen = JointReferenceGenerator(self.traj, task="thesis", mode="thesis")
        n = int(round(duration / h))
        self.h = h
        self.t = np.arange(n + 1) * h
        q, qd, qdd = [], [], []
        r = gen.reset()
        for k in range(n + 1):
            if k:
                r = gen.step(self.t[k], h)
            q.append(r.q_d)
            qd.append(r.qd_d)
            qdd.append(r.qdd_d)
        self.q, self.qd, self.qdd = np.array(q), np.array(qd), np.array(qdd)
        self.n = n

    def __call__(self, t: float) -> Reference:
        k = min(max(int(t / self.h), 0), self.n - 1)
        s = (t - self.t[k]) / self.h
        h = self.h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        q = h00 * self.q[k] + h10 * h * self.qd[k] + h01 * self.q[k + 1] + h11 * h * self.qd[k + 1]
        qd = h00 * self.qd[k] + h10 * h * self.qdd[k] + h01 * self.qd[k + 1] + h11 * h * self.qdd[k + 1]
        qdd = (1 - s) * self.qdd[k] + s * self.qdd[k + 1]
        x_d, xd, xdd = (np.asarray(v)[:5] for v in self.traj.sample(t))
        return Reference(t, x_d, xd, xdd, q, qd, qdd)


def run(law: str, table: ReferenceTable, duration: float, rtol: float, atol: float,
        max_step: float, time_limit: float) -> dict[str, float | str]:
    """One continuous-time run of ``law`` (see the module docstring)."""
    payload = PAYLOAD[law]
    plant = ClosedFormModel(payload=payload, tool_length=DEFAULT_TOOL_LENGTH, friction=True)
    params = {} if law == "computed_torque" else {"switching": "sign"}
    ctrl = make_controller(law, payload=payload, **params)
    ctrl.reset()
    calls = 0
    t_wall = time.perf_counter()

    def tau_of(t: float, x: np.ndarray) -> np.ndarray:
        return np.asarray(ctrl.compute(x[:6], x[6:], table(t), 1e-3), dtype=np.float64)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        nonlocal calls
        calls += 1
        if calls % 2000 == 0 and time.perf_counter() - t_wall > time_limit:
            raise _Timeout(t)
        qdd = plant.forward_dynamics_fast(x[:6].tolist(), x[6:].tolist(), tau_of(t, x).tolist())
        return np.concatenate([x[6:], qdd])

    x0 = np.concatenate([table.q[0], np.zeros(6)])
    status = "finished"
    # integrate in 10 ms chunks so a timeout keeps what was reached
    ts, xs = [0.0], [x0]
    t0 = 0.0
    while t0 < duration - 1e-12:
        t1 = min(t0 + 0.01, duration)
        try:
            sol = solve_ivp(rhs, (t0, t1), xs[-1], method="RK45", rtol=rtol, atol=atol,
                            max_step=max_step, dense_output=True)
        except _Timeout:
            status = f"time limit ({time_limit:.0f} s)"
            break
        if sol.status != 0:
            status = f"solver: {sol.message}"
            break
        grid = np.arange(np.ceil(t0 / 1e-3 + 1e-9), np.floor(t1 / 1e-3 + 1e-9) + 1) * 1e-3
        grid = grid[grid > t0]
        ts.extend(grid.tolist())
        xs.extend(sol.sol(grid).T)
        t0 = t1
    ts_arr, xs_arr = np.array(ts), np.array(xs)
    errs, taus = [], []
    for t, x in zip(ts_arr, xs_arr, strict=True):
        ref = table(t)
        errs.append(task_error(ref.X_d, task_coordinates(x[:6], "thesis"), "thesis"))
        taus.append(tau_of(t, x))
    e, tq = np.abs(np.array(errs)), np.abs(np.array(taus))
    row: dict[str, float | str] = {
        "law": law, "rtol": rtol, "atol": atol, "max_step_s": max_step, "status": status,
        "t_reached_s": float(ts_arr[-1]), "rhs_calls": calls,
        "wall_s": time.perf_counter() - t_wall,
    }
    for k, axis in enumerate(("x", "y", "z")):
        row[f"max_e_{axis}_mm"] = float(e[:, k].max() * 1e3)
    for k, axis in ((3, "alpha"), (4, "beta")):
        row[f"max_e_{axis}_deg"] = float(np.degrees(e[:, k].max()))
    for j in range(6):
        row[f"max_tau_{j + 1}"] = float(tq[:, j].max())
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--laws", default="smc_mdi1,smc_mdd1,computed_torque")
    ap.add_argument("--rtol", type=float, nargs="+", default=[1e-3])
    ap.add_argument("--atol", type=float, default=1e-6)
    ap.add_argument("--max-step", type=float, default=1e-2)
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--time-limit", type=float, default=300.0)
    ap.add_argument("--out", type=Path, default=Path("results/readings/solver.csv"))
    args = ap.parse_args(argv)
    laws = [s.strip() for s in args.laws.split(",") if s.strip()]
    for law in laws:
        if law not in PAYLOAD:
            ap.error(f"--laws: {law!r} not in {sorted(PAYLOAD)}")
    table = ReferenceTable(args.duration)
    rows = []
    for rtol in args.rtol:
        for law in laws:
            row = run(law, table, args.duration, rtol, args.atol, args.max_step, args.time_limit)
            print({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items()}, flush=True)
            rows.append(row)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    pd.DataFrame(rows).to_csv(args.out, index=False)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
