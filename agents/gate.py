"""A proximity gate for the residual self-motion: the learned action acts only near the obstacle.

The residual agents' tracking criterion compares them with the base controller cell by
cell, at the micrometre level where the obstacle is far (the base controller tracks the
thesis path to ~5 um): any self-motion there costs tracking and buys nothing. The gate
multiplies the policy's action by ``g`` in [0, 1], a function of the observation alone (so
a gated agent stays a policy: observation in, action out):

* the **predicted clearance** ``c_pred``: the smallest capsule-sphere clearance of links
  2-3 over ``samples`` instants tau in [0, ``horizon_s``], with the joints extrapolated at
  their observed velocity (q + qd tau) and the obstacle at its observed velocity
  (c + v tau); the obstacle radius is recovered from the observed distance and clearance
  (radius = D_i - clearance_i - capsule radius_i);
* ``g = clip((open_m - c_pred) / (open_m - full_m), 0, 1)``: closed (exactly 0: the base
  controller's episode, bit for bit) while every predicted clearance is above ``open_m``,
  fully open at or below ``full_m``, linear between.

The geometry is the core's vectorised capsule clearance
(:func:`puma_gym.task.obstacle.link_points`, :func:`~puma_gym.task.obstacle.segment_distances`:
links 2-3 as segments O2-O3 and O3-O4) over envs and instants; tested against
:func:`puma_gym.task.obstacle.capsule_clearance`.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.envs.observation import ObservationLayout, observation_divisor
from puma_gym.robot.kinematics import task_dim
from puma_gym.robot.params import LINK_CAPSULE_RADIUS
from puma_gym.task.obstacle import link_points, segment_distances

__all__ = ["ProximityGate", "gate_action", "predicted_clearance"]

Arr = NDArray[np.float64]

def predicted_clearance(
    q: Arr, qd: Arr, centre: Arr, velocity: Arr, radius: Arr, taus: Arr
) -> Arr:
    """Smallest capsule-sphere clearance (m) of links 2-3 over the instants ``taus`` (s),
    joints at ``q + qd tau`` (rad), obstacle centre at ``centre + velocity tau`` (m), radius
    ``radius`` (m); ``q``, ``qd`` (N, 6), ``centre``, ``velocity`` (N, 3), ``radius`` (N,):
    returns (N,)."""
    t = np.asarray(taus, dtype=np.float64)[None, :, None]  # (1, K, 1)
    qs = q[:, None, :] + qd[:, None, :] * t  # (N, K, 6)
    cs = centre[:, None, :] + velocity[:, None, :] * t  # (N, K, 3)
    o2, o3, o4 = link_points(qs)
    c2 = segment_distances(o2, o3, cs) - LINK_CAPSULE_RADIUS[2]
    c3 = segment_distances(o3, o4, cs) - LINK_CAPSULE_RADIUS[3]
    return np.min(np.minimum(c2, c3), axis=1) - radius


@functools.cache
def _layouts(task: str) -> dict[int, tuple[bool, dict[str, slice], Arr]]:
    """Observation size -> (moving layout?, block slices, divisors) of ``task``'s two
    layouts (looked up once: the gate runs at every env step)."""
    m = task_dim(task)
    return {
        ObservationLayout(m, mv).size: (mv, ObservationLayout(m, mv).slices(),
                                        observation_divisor(task, 1.0, mv))
        for mv in (False, True)
    }


@dataclass(frozen=True)
class ProximityGate:
    """The gate (module docstring). Lengths in m, ``horizon_s`` in s; ``task`` is the
    agents' task variant (it fixes the observation layout)."""

    open_m: float = 0.05
    full_m: float = 0.02
    horizon_s: float = 0.3
    samples: int = 4
    task: str = "position"

    def __post_init__(self) -> None:
        for name in ("open_m", "full_m", "horizon_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise ValueError(f"gate {name} must be a finite number, got {v!r}")
        if not self.open_m > self.full_m:
            raise ValueError(f"gate open_m must be above full_m (m), got {self.open_m!r} <= {self.full_m!r}")
        if self.horizon_s < 0.0:
            raise ValueError(f"gate horizon_s must be >= 0 (s), got {self.horizon_s!r}")
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) or not 1 <= self.samples <= 50:
            raise ValueError(f"gate samples must be an integer in 1..50, got {self.samples!r}")
        task_dim(self.task)  # raises on an unknown task

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ProximityGate:
        """From a ``config.json`` / hyperparameter mapping (unknown keys refused by name)."""
        if not isinstance(data, Mapping):
            raise ValueError(f"gate must be a mapping of {sorted(asdict(cls()))}, got {data!r}")
        unknown = sorted(set(data) - set(asdict(cls())))
        if unknown:
            raise ValueError(f"gate: unknown keys {unknown}; allowed {sorted(asdict(cls()))}")
        return cls(**dict(data))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def __call__(self, obs: Any) -> Arr:
        """g (N,) in [0, 1] for observations (N, D) or (D,) (then shape (1,)) of the
        ``moving_obstacle=True`` layout (the obstacle velocity observed) or the static one."""
        o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        plans = _layouts(self.task)
        plan = plans.get(o.shape[1]) if o.ndim == 2 else None
        if plan is None:
            raise ValueError(f"gate: observations must have {sorted(plans)} entries, got shape {np.shape(obs)}")
        moving, s, divisor = plan
        raw = o * divisor
        q, qd = raw[:, s["q"]], raw[:, s["qd"]]
        centre = raw[:, s["obstacle_centre"]]
        vel = raw[:, s["obstacle_velocity"]] if moving else np.zeros_like(centre)
        d3 = raw[:, s["distances"]][:, 1]
        clear3 = raw[:, s["clearance"]][:, 1]
        radius = d3 - clear3 - LINK_CAPSULE_RADIUS[3]
        taus = np.linspace(0.0, self.horizon_s, self.samples)
        c = predicted_clearance(q, qd, centre, vel, radius, taus)
        return np.clip((self.open_m - c) / (self.open_m - self.full_m), 0.0, 1.0)


def gate_action(gate: ProximityGate, obs: Any, action: Any) -> NDArray[np.float32]:
    """``action`` (6,) or (N, 6), clipped to [-1, 1], times ``gate(obs)`` (float32, the
    shape of ``action``): what a gated agent's ``predict`` returns and the batched training
    env runs."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    g = gate(obs)
    out = g[:, None] * np.atleast_2d(a)
    return out.reshape(a.shape).astype(np.float32)
