"""Plants: the simulated PUMA 560, one interface (:class:`~puma_gym.plant.base.Plant`), two backends."""

from __future__ import annotations

from typing import Any

from puma_gym.plant.base import Plant, PlantDiverged

__all__ = ["BACKENDS", "Plant", "PlantDiverged", "make_plant"]

BACKENDS = ("mujoco", "analytic")
"""Names accepted by :func:`make_plant`."""


def make_plant(backend: str = "mujoco", **kwargs: Any) -> Plant:
    """Build a plant: ``"mujoco"`` (MJCF from the Armstrong link data, the default) or
    ``"analytic"`` (the thesis's closed-form model integrated by RK4).

    Keyword arguments go to the backend's constructor (``dt``, ``payload``,
    ``tool_length``, ``friction``, ...).
    """
    if backend == "mujoco":
        from puma_gym.plant.mujoco_plant import MujocoPlant

        return MujocoPlant(**kwargs)
    if backend == "analytic":
        from puma_gym.plant.analytic_plant import AnalyticPlant

        return AnalyticPlant(**kwargs)
    raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
