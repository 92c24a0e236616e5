"""Residual self-motion agents (Stable-Baselines3) for the puma-gym self-motion env.

* :mod:`agents.train`: ``python -m agents.train --algo sac --task redundant --timesteps N --seed S``
* :mod:`agents.evaluate`: ``python -m agents.evaluate MODEL`` (the leaderboard's metrics table)
* :mod:`agents.residual`: task presets, the training reward, zero-initialised residual
* :mod:`agents.loading`: :func:`~agents.loading.load_agent`, checkpoint loading without unpickling
* :mod:`agents.sweep`: ``python -m agents.sweep --algos sac,ppo --seeds 0-4 --out DIR`` (local or Ray)
* ``agents/hyperparams/{sac,ppo}.yml``: hyperparameters per env id (rl-baselines3-zoo format)
* ``agents/checkpoints/<name>/``: shipped models (``model.zip`` + ``config.json``)

Importing this package imports neither torch nor Stable-Baselines3 (the leaderboard imports
it lazily); see ``agents/README.md``.
"""

from __future__ import annotations

from pathlib import Path

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
"""Shipped checkpoints, one folder each (``model.zip`` + ``config.json``)."""

__all__ = ["CHECKPOINT_DIR", "load_agent"]


def load_agent(path, **kwargs):  # noqa: ANN001, ANN201 - thin lazy re-export
    """:func:`agents.loading.load_agent` (imported lazily: it needs torch)."""
    from agents.loading import load_agent as _load

    return _load(path, **kwargs)
