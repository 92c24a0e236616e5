"""The core package never imports torch (it belongs to the ``rl`` extra)."""

import subprocess
import sys


def test_core_imports_do_not_import_torch() -> None:
    code = (
        "import sys, gymnasium as gym, puma_gym, baselines, leaderboard\n"
        "import puma_gym.envs.batched, puma_gym.envs.puma560_avoid, puma_gym.metrics\n"
        "import puma_gym.control, puma_gym.rollout, puma_gym.stats, puma_gym.fast.stack\n"
        "import leaderboard.evaluate, leaderboard.cells  # imports agents.evaluate\n"
        "env = gym.make('Puma560Avoid-v0', plant='analytic'); env.reset(seed=0)\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
        "assert 'stable_baselines3' not in sys.modules, 'stable_baselines3 was imported'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
