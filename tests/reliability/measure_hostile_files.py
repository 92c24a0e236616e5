"""Peak memory and time of the CLIs on the hostile files of issue 18 (R1, R2), for
docs/RELIABILITY.md ("Files read from users").

    python -m tests.reliability.measure_hostile_files [--code /work/main] [--timeout 30]

Each case builds its hostile model folder (the builders of ``test_bad_input``) and runs
``python -m leaderboard`` or ``python -m agents.evaluate`` on it in a fresh process under
``prlimit --as=4000000000`` (a runaway stops at 4 GB of address space instead of hurting
the machine), with ``PYTHONPATH`` the code to measure (default: this checkout). Prints one
Markdown row per case: exit status, wall time, peak RSS, the last line of stderr.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tests.reliability import test_bad_input as t

CASES = [
    ("R1", "leaderboard", "zip bomb: model.zip 1 MB, data inflates to 1 GiB", t.zip_bomb()),
    ("R1", "agents.evaluate", "zip bomb: model.zip 1 MB, data inflates to 1 GiB", t.zip_bomb()),
    ("R2", "leaderboard", "config.json -> /dev/zero",
     t.ckpt_config_file("zero", t.link_to(t.DEV_ZERO))),
    ("R2", "agents.evaluate", "config.json -> /dev/zero",
     t.ckpt_config_file("zero", t.link_to(t.DEV_ZERO))),
    ("R2", "leaderboard", "config.json a FIFO", t.ckpt_config_file("fifo", os.mkfifo)),
    ("R2", "leaderboard", "config.json a 4 GiB sparse file",
     t.ckpt_config_file("sparse", t.sparse_file)),
    ("R2", "leaderboard", "env_kwargs.trajectory '/dev/zero'",
     t.ckpt_config("trajzero", env_kwargs={"task": "thesis", "trajectory": t.DEV_ZERO})),
    ("R2", "agents.evaluate", "env_kwargs.trajectory '/dev/zero'",
     t.ckpt_config("trajzero", env_kwargs={"task": "thesis", "trajectory": t.DEV_ZERO})),
    ("R2", "agents.evaluate", "policy_kwargs.net_arch [40000, 40000]",
     t.ckpt_config("bignet", policy_kwargs={"net_arch": [40000, 40000]})),
    ("R2", "agents.evaluate", "observation_space._shape [1000000000]",
     t.ckpt_data("hugeobs", "observation_space", [1_000_000_000])),
]


def run_case(code: Path, module: str, folder: Path, tmp: Path, timeout: float) -> str:
    if module == "leaderboard":
        argv = [*t.QUICK, "--agent", str(folder / "model.zip"), "--out", str(tmp / "out")]
    else:
        argv = [str(folder), "--plant", "analytic", "--no-progress"]
    cmd = [sys.executable, "-c", t._MEASURE, module, *argv]
    if shutil.which("prlimit"):
        cmd = ["prlimit", "--as=4000000000", "--", *cmd]
    env = {**os.environ, "PYTHONPATH": str(code), "MUJOCO_GL": "egl"}
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=tmp, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    hwm = 0  # sampled too, so a process killed at the timeout still has a figure
    while proc.poll() is None and time.perf_counter() - t0 < timeout:
        hwm = max(hwm, _vm_hwm_mb(proc.pid))
        time.sleep(0.1)
    if proc.poll() is None:
        hwm = max(hwm, _vm_hwm_mb(proc.pid))
        proc.kill()
        proc.communicate()
        return f"hang or runaway (killed after {timeout:.0f} s) | - | >= {hwm} MB | -"
    wall = time.perf_counter() - t0
    err = proc.communicate()[1]
    m = re.search(r"PEAK_RSS_MB (\d+)", err)
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("PEAK_RSS")]
    last = (lines[-1] if lines else "").replace("|", "\\|")[:110]
    traceback = " (traceback)" if "Traceback" in err else ""
    peak = f"{m.group(1)} MB" if m else f">= {hwm} MB"
    return f"exit {proc.returncode}{traceback} | {wall:.1f} s | {peak} | {last}"


def _vm_hwm_mb(pid: int) -> int:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return 0
    m = re.search(r"VmHWM:\s+(\d+)", status)
    return int(m.group(1)) // 1024 if m else 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--code", type=Path, default=t.REPO, help="checkout whose code is run")
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    print(f"code: {args.code}")
    print("| row | CLI | hostile file | result | time | peak RSS | last stderr line |")
    print("|---|---|---|---|---|---|---|")
    for row, module, what, build in CASES:
        with tempfile.TemporaryDirectory(prefix="puma_hostile_") as d:
            tmp = Path(d)
            folder = build(tmp)
            res = run_case(args.code, module, folder, tmp, args.timeout)
        print(f"| {row} | {module} | {what} | {res} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
