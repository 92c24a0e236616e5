"""Soak (issue 8, part 4): many episodes with random actions and resets, rendering now and
then, with bounded memory and open file handles.

``python -m pytest -m slow tests/reliability/test_soak.py -s`` runs 1,000 episodes of at
most 0.5 s of the thesis start (the reachable 5 mm move of ``short_trajectory``) on the
MuJoCo plant; random torques end most torque-mode episodes earlier (the arm falls or
leaves the tracking bound), self-motion episodes run to the end. Knobs (environment
variables): ``PUMA_SOAK_EPISODES`` (default 1000), ``PUMA_SOAK_DURATION`` (s, episode
length, default 0.5; ``thesis`` for the 8 s thesis trajectory: self-motion episodes then
last 800 steps of 10 inner steps, about 3 s of wall time each), ``PUMA_SOAK_REPORT`` (a
path: the figures as JSON). docs/RELIABILITY.md records the figures of a run.

What every episode varies: the seed (every 10th episode; the others continue the RNG
stream), reset options (payload, obstacle offset, mismatch), the action distribution
(small Gaussian torques, uniform bang-bang, or the self-motion env's null-space input).
Every 50th episode renders a frame (``rgb_array``, EGL). The run is cut in blocks of 100
episodes: fresh envs at the start of each (construction, renderer and close paths), and
at its end both envs render and RSS, open file descriptors and the Python heap
(``sys.getallocatedblocks``) are measured after ``gc.collect`` and ``malloc_trim``.

From the end of the warm-up (:data:`WARMUP_BLOCKS` blocks: caches, lazy imports, the GL
driver, which alone costs about 300 MB of RSS on Mesa EGL, the allocator settling) to the
last block, RSS may grow by at most :data:`RSS_GROWTH_BOUND_MB`, the Python heap by at
most :data:`BLOCKS_GROWTH_BOUND` blocks, and the number of open file descriptors not at
all.
"""

from __future__ import annotations

import gc
import json
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.reliability._helpers import make, short_trajectory

psutil = pytest.importorskip("psutil")

RSS_GROWTH_BOUND_MB = 25.0
"""Allowed RSS growth (MiB) from the end of the warm-up to the end of the soak."""
BLOCKS_GROWTH_BOUND = 20_000
"""Allowed growth of the Python heap (``sys.getallocatedblocks``) over the same span: far
below one leaked object per env step (about 90,000 steps)."""
BLOCK = 100
"""Episodes per block: fresh envs at the start of a block, a measurement at its end."""
WARMUP_BLOCKS = 2
"""Blocks of warm-up (caches, lazy imports, the GL driver: about 300 MB on Mesa EGL, and
the allocator settling); the bounds apply from the end of the last one."""
RENDER_EVERY = 50


def _trim() -> None:
    """Return freed heap pages to the OS (glibc), so RSS shows what is live."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        pass


def _figures() -> dict[str, float]:
    gc.collect()
    _trim()
    p = psutil.Process()
    return {
        "rss_mb": round(p.memory_info().rss / 2**20, 1),
        "fds": float(p.num_fds()),
        "open_files": float(len(p.open_files())),
        "py_blocks": float(sys.getallocatedblocks()),
    }


@pytest.mark.slow
def test_soak_memory_and_file_handles_stay_bounded() -> None:
    episodes = int(os.environ.get("PUMA_SOAK_EPISODES", "1000"))
    duration = os.environ.get("PUMA_SOAK_DURATION", "0.5")
    kwargs = {
        "plant": "mujoco",
        "render_mode": "rgb_array",
        "width": 160,
        "height": 120,
        "obstacle_offset_range": (0.04, 0.04, 0.02),
        "payload_range": (150.0, 300.0),
        "mismatch": 0.2,
        "trajectory": None if duration == "thesis" else short_trajectory(float(duration)),
    }

    def make_envs():  # noqa: ANN202
        return make(**kwargs), make("Puma560AvoidSelfMotion-v0", **kwargs)

    def check_frame(frame) -> None:  # noqa: ANN001
        assert frame is not None and frame.shape == (120, 160, 3) and frame.any()

    rng = np.random.default_rng(2024)
    start = _figures()
    torque_env, sm_env = make_envs()
    samples: list[dict[str, float]] = []
    steps = frames = 0
    ends: dict[str, int] = {}
    t0 = time.perf_counter()
    for ep in range(episodes):
        if ep and ep % BLOCK == 0:
            torque_env.close()
            sm_env.close()
            torque_env, sm_env = make_envs()
        kind = ep % 3
        env = sm_env if kind == 2 else torque_env
        options = {}
        if rng.random() < 0.3:
            options["payload"] = float(rng.uniform(0.0, 300.0))
        if rng.random() < 0.3:
            options["mismatch"] = {"mass": float(rng.uniform(0.8, 1.2))}
        obs, _ = env.reset(seed=ep if ep % 10 == 0 else None, options=options or None)
        while True:
            if kind == 0:
                a = 0.05 * rng.standard_normal(6)
            else:
                a = rng.uniform(-1.0, 1.0, 6)
            obs, r, term, trunc, info = env.step(a.astype(np.float32))
            steps += 1
            assert np.all(np.isfinite(obs)) and np.isfinite(r)
            if term or trunc:
                key = info["termination"] or "truncated"
                ends[key] = ends.get(key, 0) + 1
                break
        if ep % RENDER_EVERY == 0:
            check_frame(env.render())
            frames += 1
        if (ep + 1) % BLOCK == 0:  # the same live state at every measurement
            for e in (torque_env, sm_env):
                check_frame(e.render())
                frames += 1
            samples.append({"episode": ep + 1, **_figures()})
    torque_env.close()
    sm_env.close()
    end = _figures()
    wall = time.perf_counter() - t0
    warm = samples[WARMUP_BLOCKS - 1] if len(samples) >= WARMUP_BLOCKS else None
    last = samples[-1] if samples else end
    report = {
        "episodes": episodes,
        "steps": steps,
        "frames": frames,
        "ends": ends,
        "wall_s": round(wall, 1),
        "trajectory_s": 8.0 if duration == "thesis" else float(duration),
        "start": start,
        "after_warmup": warm,
        "last_block": last,
        "end_after_close": end,
        # the process's high-water mark (getrusage: KiB on Linux)
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "samples": samples,
        "rss_growth_after_warmup_mb": round(last["rss_mb"] - warm["rss_mb"], 1) if warm else 0.0,
        "fd_growth_after_warmup": last["fds"] - warm["fds"] if warm else 0.0,
        "py_blocks_growth_after_warmup": last["py_blocks"] - warm["py_blocks"] if warm else 0.0,
    }
    print("\nsoak:", json.dumps(report))
    if os.environ.get("PUMA_SOAK_REPORT"):
        Path(os.environ["PUMA_SOAK_REPORT"]).write_text(json.dumps(report, indent=2))
    assert report["rss_growth_after_warmup_mb"] <= RSS_GROWTH_BOUND_MB, report
    assert report["fd_growth_after_warmup"] <= 0, report
    assert report["py_blocks_growth_after_warmup"] <= BLOCKS_GROWTH_BOUND, report
