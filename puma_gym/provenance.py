"""Provenance of a result: git commit and dirty flag, package versions, machine, command.

The one home of this code (issue 13 item 5): ``agents.train`` (``config.json``), the
leaderboard (``leaderboard.json``) and the benchmarks (the machine lines of the table) all
call it. It imports nothing from the other project packages.

It writes nothing (issue 18 R11). ``git status`` refreshes the stat data of the index and
rewrites ``.git/index`` when the work tree's timestamps changed, a write outside the results
folder; every git call here runs with ``--no-optional-locks`` and ``GIT_OPTIONAL_LOCKS=0``,
which tell git to skip that refresh (it still compares contents, so the dirty flag is
right). ``tests/reliability/test_results_folder.py`` checks that ``.git/index`` is left
untouched.
"""

from __future__ import annotations

import os
import platform
import subprocess
from collections.abc import Iterable, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = [
    "DEFAULT_LIBRARIES",
    "REPO_ROOT",
    "command_line",
    "git_state",
    "machine",
    "package_version",
    "versions",
]

REPO_ROOT = Path(__file__).resolve().parent.parent
"""The source tree this module belongs to (a git work tree in a development install)."""

DEFAULT_LIBRARIES: tuple[str, ...] = (
    "numpy",
    "mujoco",
    "gymnasium",
    "pandas",
    "rliable",
    "stable_baselines3",
    "torch",
    "ray",
    "matplotlib",
)
"""Distributions whose versions the leaderboard records."""

GIT_TIMEOUT_S = 10.0
"""A git call that takes longer (a network file system, a huge tree) gives ``None``."""


def _git(repo: Path, *args: str) -> str | None:
    """Output of ``git --no-optional-locks <args>`` in ``repo``, or ``None`` if git is
    missing, ``repo`` is not a work tree or the call fails."""
    env = dict(os.environ, GIT_OPTIONAL_LOCKS="0")
    try:
        out = subprocess.run(
            ["git", "--no-optional-locks", *args],
            cwd=repo,
            capture_output=True,
            text=True,
            timeout=GIT_TIMEOUT_S,
            check=True,
            env=env,
            stdin=subprocess.DEVNULL,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def git_state(repo: str | Path | None = None) -> dict[str, Any]:
    """``{"commit": sha or None, "dirty": bool or None}`` of the work tree at ``repo``
    (default: this source tree). ``dirty`` is True if a tracked file differs from the
    commit (untracked files do not count); ``None`` when git cannot tell. Writes nothing."""
    root = Path(repo) if repo is not None else REPO_ROOT
    commit = _git(root, "rev-parse", "HEAD")
    status = _git(root, "status", "--porcelain", "--untracked-files=no")
    return {
        "commit": commit,
        "dirty": bool(status) if status is not None and commit is not None else None,
    }


def package_version(dist: str) -> str | None:
    """The installed version of distribution ``dist`` (``None`` if not installed)."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def versions(dists: Iterable[str] = DEFAULT_LIBRARIES) -> dict[str, str | None]:
    """``{dist: version or None}`` for each distribution, in the order given."""
    return {d: package_version(d) for d in dists}


def machine() -> dict[str, Any]:
    """Host name, platform, CPU count and Python version of this machine."""
    return {
        "hostname": platform.node(),
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
    }


def command_line(module: str, argv: Sequence[str]) -> list[str]:
    """The command that reproduces a run: ``["python", "-m", module, *argv]``."""
    return ["python", "-m", module, *(str(a) for a in argv)]
