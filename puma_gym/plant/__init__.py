"""Plants: the simulated PUMA 560, one interface (:class:`~puma_gym.plant.base.Plant`), two backends."""

from __future__ import annotations

from typing import Any

from puma_gym.plant.base import Plant, PlantDiverged

__all__ = ["BACKENDS", "Plant", "PlantDiverged", "make_plant"]

BACKENDS = ("mujoco", "analytic")
"""Names accepted by :func:`make_plant`."""


def make_plant(backend: str = "mujoco", reading: Any = None, **kwargs: Any) -> Plant:
    """Build a plant: ``"mujoco"`` (MJCF from the Armstrong link data, the default) or
    ``"analytic"`` (the thesis's closed-form model integrated by RK4).

    Keyword arguments go to the backend's constructor (``dt``, ``payload``,
    ``tool_length``, ``friction``, ...). ``reading`` (:mod:`puma_gym.readings`, a name or a
    ``Reading``; default ``"consistent"``) sets the plant's ``payload_jacobian``.
    """
    if reading is not None:
        from puma_gym.readings import coerce_reading

        rd = coerce_reading(reading).check_runtime("make_plant")
        if rd.payload_jacobian != "geometric":
            if "payload_jacobian" in kwargs or "model" in kwargs:
                raise ValueError("give either reading or payload_jacobian/model, not both")
            if backend == "analytic":
                from puma_gym.robot.dynamics import ClosedFormModel
                from puma_gym.robot.params import DEFAULT_TOOL_LENGTH

                kw = {k: kwargs.pop(k) for k in ("payload", "tool_length", "friction",
                                                  "wrist_friction") if k in kwargs}
                kwargs["model"] = ClosedFormModel(
                    payload=kw.get("payload", 0.0) or 0.0,
                    tool_length=kw.get("tool_length", DEFAULT_TOOL_LENGTH),
                    friction=kw.get("friction", True),
                    wrist_friction=kw.get("wrist_friction", False),
                    payload_jacobian=rd.payload_jacobian,
                )
            else:
                kwargs["payload_jacobian"] = rd.payload_jacobian
    if backend == "mujoco":
        from puma_gym.plant.mujoco_plant import MujocoPlant

        return MujocoPlant(**kwargs)
    if backend == "analytic":
        from puma_gym.plant.analytic_plant import AnalyticPlant

        return AnalyticPlant(**kwargs)
    raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
