"""Start (or join) the Ray instance a ``--executor ray`` run uses: one place for the settings
the leaderboard and the training sweeps share. Ray is the ``ray`` extra, imported here only
when called."""

from __future__ import annotations

import logging
from typing import Any

__all__ = ["init_ray"]


def init_ray(address: str | None, num_cpus: int) -> bool:
    """Connect to the cluster at ``address``, or start a local instance with ``num_cpus``
    CPUs (None: use the running one if Ray is already initialised). Quiet: no dashboard, no
    worker logs on the driver. Returns True if this call started or connected Ray (the caller
    then shuts it down), False if it was already initialised."""
    import ray

    if ray.is_initialized():
        return False
    kwargs: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": logging.WARNING,
        "configure_logging": True,
    }
    if address:
        kwargs["address"] = address
    else:
        kwargs["num_cpus"] = num_cpus
    ray.init(**kwargs)
    return True
