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

:class:`ForesightGate` predicts further ahead and along the path the arm will actually
follow (docs/notes/agents_results.md, section 0.7): on the thesis path, the base
controller's nominal run (:func:`baselines.nominal.nominal_run`) is where the arm goes with
a zero input, and a self-motion so far shows as a tilt of the tool's approach axis about
the tool point, which a zero input roughly keeps. The predicted wrist centres are the
nominal future tool points minus l6 times the nominal future approach axes turned by the
current tilt (the planner's orientation offset, rotations about base x then y), links 2-3
follow by the closed-form arm IK on the nominal run's branch, and the obstacle moves on at
its observed velocity. Off the thesis path (the observed X_d is not the thesis path's at
the observed phase: a ``random_trajectory`` scenario) nothing is predicted and the gate
stays closed: the base controller's episode.

The geometry is the core's vectorised capsule clearance
(:func:`puma_gym.task.obstacle.link_points`, :func:`~puma_gym.task.obstacle.segment_distances`:
links 2-3 as segments O2-O3 and O3-O4) over envs and instants; tested against
:func:`puma_gym.task.obstacle.capsule_clearance`.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from puma_gym import SELF_MOTION_INTERFACE
from puma_gym.envs.observation import ObservationLayout, observation_divisor
from puma_gym.robot.kinematics import axis_rotations, task_dim, wrap_angle
from puma_gym.robot.params import DEFAULT_TOOL_LENGTH, LINK_CAPSULE_RADIUS
from puma_gym.task.obstacle import link_points, segment_distances

__all__ = [
    "ForesightGate", "ProximityGate", "gate_action", "gate_from_dict", "predicted_clearance",
    "repulsion_prior",
]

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
    kind: ClassVar[str] = "proximity"

    def __post_init__(self) -> None:
        _check_gate(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ProximityGate:
        """From a ``config.json`` / hyperparameter mapping (unknown keys refused by name)."""
        return cls(**_gate_fields(cls, data))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)  # no "kind": the format of the checkpoints gated so far

    def __call__(self, obs: Any) -> Arr:
        """g (N,) in [0, 1] for observations (N, D) or (D,) (then shape (1,)) of the
        ``moving_obstacle=True`` layout (the obstacle velocity observed) or the static one."""
        raw, s, vel, radius = _decoded(self.task, obs)
        q, qd = raw[:, s["q"]], raw[:, s["qd"]]
        taus = np.linspace(0.0, self.horizon_s, self.samples)
        c = predicted_clearance(q, qd, raw[:, s["obstacle_centre"]], vel, radius, taus)
        return _ramp(self, c)


def _check_gate(gate: Any) -> None:
    """The checks both gates share (their lengths, horizon, samples and task), by name."""
    for name in ("open_m", "full_m", "horizon_s"):
        v = getattr(gate, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
            raise ValueError(f"gate {name} must be a finite number, got {v!r}")
    if not gate.open_m > gate.full_m:
        raise ValueError(f"gate open_m must be above full_m (m), got {gate.open_m!r} <= {gate.full_m!r}")
    if gate.horizon_s < 0.0:
        raise ValueError(f"gate horizon_s must be >= 0 (s), got {gate.horizon_s!r}")
    if isinstance(gate.samples, bool) or not isinstance(gate.samples, int) or not 1 <= gate.samples <= 50:
        raise ValueError(f"gate samples must be an integer in 1..50, got {gate.samples!r}")
    task_dim(gate.task)  # raises on an unknown task


def _gate_fields(cls: Any, data: Any) -> dict[str, Any]:
    """``data`` as keyword arguments of gate class ``cls`` (unknown keys refused by name)."""
    allowed = sorted(asdict(cls()))
    if not isinstance(data, Mapping):
        raise ValueError(f"gate must be a mapping of {allowed}, got {data!r}")
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ValueError(f"gate: unknown keys {unknown}; allowed {allowed}")
    return dict(data)


def _decoded(task: str, obs: Any) -> tuple[Arr, dict[str, slice], Arr, Arr]:
    """(raw observations (N, D) in SI units (the phase block: t / duration), the layout's
    slices, the obstacle velocity (N, 3) (zeros in the static layout), the obstacle radius
    (N,) m recovered from the observed distance and clearance of link 3)."""
    o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
    plans = _layouts(task)
    plan = plans.get(o.shape[1]) if o.ndim == 2 else None
    if plan is None:
        raise ValueError(f"gate: observations must have {sorted(plans)} entries, got shape {np.shape(obs)}")
    moving, s, divisor = plan
    raw = o * divisor
    vel = raw[:, s["obstacle_velocity"]] if moving else np.zeros((len(raw), 3))
    radius = raw[:, s["distances"]][:, 1] - raw[:, s["clearance"]][:, 1] - LINK_CAPSULE_RADIUS[3]
    return raw, s, vel, radius


def _ramp(gate: Any, c: Arr) -> Arr:
    """g = clip((open_m - c) / (open_m - full_m), 0, 1) of predicted clearances c (m)."""
    return np.clip((gate.open_m - c) / (gate.open_m - gate.full_m), 0.0, 1.0)


@functools.cache
def _thesis_future(tool_length: float) -> tuple[Any, Any, Arr, Any]:
    """(thesis trajectory, its nominal run, the nominal approach axes (n, 3), the run's IK
    branch) for the foresight gate, computed once per tool length."""
    from baselines.nominal import nominal_run
    from puma_gym.robot.ik import branch_of
    from puma_gym.task.trajectory import thesis_trajectory

    nom = nominal_run("position", float(tool_length))
    approach = np.ascontiguousarray(nom.tool[:, :3, 2])
    return thesis_trajectory(), nom, approach, branch_of(nom.q_d[0])


def approach_tilt(n: Arr, m: Arr) -> tuple[Arr, Arr]:
    """Angles (a, b) (N,) rad with ``Rx(a) Ry(b) n = m`` for unit vectors n, m (N, 3): the
    planner's orientation offset (rotations about base x then y) that turns the nominal
    approach axis n into the measured one m; the root with b nearest 0 (b = a = 0 for
    m = n). Where no rotation of this form reaches m (|m_x| > |(n_x, n_z)|), b is the
    nearest (m_x clipped)."""
    rho = np.hypot(n[:, 0], n[:, 2])
    phi = np.arctan2(n[:, 2], n[:, 0])
    ac = np.arccos(np.clip(m[:, 0] / np.maximum(rho, 1e-12), -1.0, 1.0))
    b1, b2 = np.asarray(wrap_angle(phi + ac)), np.asarray(wrap_angle(phi - ac))
    b = np.where(np.abs(b1) <= np.abs(b2), b1, b2)
    wy = n[:, 1]
    wz = -n[:, 0] * np.sin(b) + n[:, 2] * np.cos(b)
    a = np.arctan2(wy * m[:, 2] - wz * m[:, 1], wy * m[:, 1] + wz * m[:, 2])
    return a, b


@dataclass(frozen=True)
class ForesightGate:
    """The gate along the thesis path's nominal future (module docstring): closed (exactly
    0) while the predicted clearance over ``horizon_s`` s (``samples`` instants) stays above
    ``open_m``, fully open at or below ``full_m``, linear between; closed off the thesis
    path (observed X_d more than ``path_tolerance_m`` from the thesis path's at the
    observed phase). Lengths in m; position task only (its self-motion moves the wrist
    centre on its sphere about the tool point).

    ``prior_gain`` > 0 adds a scripted prior to the residual before gating:
    :func:`repulsion_prior` (method 3's null-space direction times ``prior_gain``, in
    action units of ``self_motion_scale`` rad/s), so that a gated agent's action is
    ``g * clip(prior + residual, -1, 1)`` (:func:`gate_action`); 0 (default): no prior."""

    open_m: float = 0.08
    full_m: float = 0.02
    horizon_s: float = 1.5
    samples: int = 31
    path_tolerance_m: float = 1.0e-3
    tool_length: float = DEFAULT_TOOL_LENGTH
    prior_gain: float = 0.0
    self_motion_scale: float = float(SELF_MOTION_INTERFACE["self_motion_scale"])  # the agents' interface
    task: str = "position"
    kind: ClassVar[str] = "foresight"

    def __post_init__(self) -> None:
        _check_gate(self)
        if self.task != "position":
            raise ValueError(f"foresight gate task must be 'position' (the thesis path's self-motion model), got {self.task!r}")
        for name, unit in (("path_tolerance_m", "m"), ("tool_length", "m"), ("self_motion_scale", "rad/s")):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v > 0):
                raise ValueError(f"gate {name} must be a positive finite number ({unit}), got {v!r}")
        v = self.prior_gain
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (np.isfinite(v) and v >= 0):
            raise ValueError(f"gate prior_gain must be a finite number >= 0, got {v!r}")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ForesightGate:
        """From a ``config.json`` / hyperparameter mapping, :meth:`to_dict`'s included (its
        ``kind`` must be ``"foresight"``; unknown keys refused by name)."""
        if isinstance(data, Mapping) and "kind" in data:
            if data["kind"] != cls.kind:
                raise ValueError(f"gate kind must be {cls.kind!r} here, got {data['kind']!r}")
            data = {k: v for k, v in data.items() if k != "kind"}
        return cls(**_gate_fields(cls, data))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, **asdict(self)}

    def predicted_clearance(self, obs: Any) -> tuple[Arr, NDArray[np.bool_]]:
        """(the smallest predicted capsule clearance (N,) m of links 2-3 over the horizon,
        on-path mask (N,)) for observations (N, D) or (D,); off the path, or for an
        observation with a non-finite entry, the clearance is +inf (the gate stays closed).
        Instants whose predicted wrist centre is out of reach are left out of the minimum."""
        from baselines.nominal import STEP_DT
        from puma_gym.robot.ik import arm_ik_batch

        raw, s, vel, radius = _decoded(self.task, obs)
        traj, nom, approach, branch = _thesis_future(self.tool_length)
        n_env = len(raw)
        # an observation with a non-finite entry predicts nothing: closed, as off the path
        finite = np.all(np.isfinite(raw), axis=1) & np.isfinite(radius) & np.all(np.isfinite(vel), axis=1)
        t = np.where(finite, raw[:, s["phase"]][:, 0] * traj.duration, 0.0)
        x_thesis = traj.sample_many(np.clip(t, 0.0, traj.duration))[0][:, :3]
        x_d = raw[:, s["task_desired"]]
        on_path = finite & (np.linalg.norm(np.where(finite[:, None], x_d, np.inf) - x_thesis, axis=1)
                            <= self.path_tolerance_m)
        out = np.full(n_env, np.inf)
        if not on_path.any():
            return out, on_path
        i = np.flatnonzero(on_path)
        q = raw[i][:, s["q"]]
        last = len(nom.t) - 1
        k0 = np.clip(np.rint(t[i] / STEP_DT).astype(np.int64), 0, last)
        _, _, o4 = link_points(q)
        m = (x_d[i] - raw[i][:, s["task_error"]]) - o4  # the tool point X = X_d - e
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        a, b = approach_tilt(approach[k0], m)
        taus = np.linspace(0.0, self.horizon_s, self.samples)
        tt = np.clip(t[i][:, None] + taus[None, :], 0.0, traj.duration)  # (n, J)
        kk = np.clip(np.rint(tt / STEP_DT).astype(np.int64), 0, last)
        p_future = traj.sample_many(tt.ravel())[0][:, :3].reshape(len(i), len(taus), 3)
        rot = axis_rotations("x", a) @ axis_rotations("y", b)  # (n, 3, 3)
        ax = np.einsum("nij,nkj->nki", rot, approach[kk])  # turned nominal approach axes
        pw = p_future - self.tool_length * ax
        arm = arm_ik_batch(pw.reshape(-1, 3), branch.shoulder, branch.elbow)
        qp = np.concatenate([arm, np.zeros_like(arm)], axis=1).reshape(len(i), len(taus), 6)
        o2, o3, o4f = link_points(qp)
        cs = raw[i][:, None, s["obstacle_centre"]] + vel[i][:, None, :] * taus[None, :, None]
        c2 = segment_distances(o2, o3, cs) - LINK_CAPSULE_RADIUS[2]
        c3 = segment_distances(o3, o4f, cs) - LINK_CAPSULE_RADIUS[3]
        c = np.minimum(c2, c3) - radius[i][:, None]
        # an instant whose predicted wrist centre is out of reach (NaN from the IK) is left
        # out: the held-tilt model has no arm there; every instant out of reach: +inf (closed)
        out[i] = np.where(np.isfinite(c), c, np.inf).min(axis=1)
        return out, on_path

    def __call__(self, obs: Any) -> Arr:
        """g (N,) in [0, 1] for observations (N, D) or (D,) (then shape (1,)), either
        layout (a static obstacle: zero velocity)."""
        c, _ = self.predicted_clearance(obs)
        return _ramp(self, c)

    def prior_action(self, obs: Any, active: NDArray[np.bool_]) -> Arr:
        """The scripted prior (N, 6) in action units where ``active`` (zeros elsewhere and
        for ``prior_gain`` 0)."""
        o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        if self.prior_gain == 0.0:
            return np.zeros((len(o), 6))
        return repulsion_prior(o, self.task, self.prior_gain, self.self_motion_scale, active)


def repulsion_prior(obs: Any, task: str, gain: float, scale: float, active: NDArray[np.bool_]) -> Arr:
    """Method 3's self-motion direction from the observation, as an action (N, 6): the
    thesis's repulsive velocity (:class:`puma_gym.avoidance.repulsive_velocity.RepulsiveVelocity`,
    without its energy term) at the observed q and obstacle (its radius recovered from the
    observed distance and clearance of link 3), with the position-task Jacobian, times
    ``gain``, over ``scale`` (rad/s per action unit), not clipped (the caller clips the
    action it makes of it); rows not ``active`` are zero. The scripted policies of
    docs/notes/agents_results.md 0.6-0.7."""
    from puma_gym.avoidance.repulsive_velocity import RepulsiveVelocity
    from puma_gym.robot.kinematics import geometric_jacobian
    from puma_gym.task.obstacle import Obstacle

    raw, s, _, radius = _decoded(task, obs)
    out = np.zeros((len(raw), 6))
    for i in np.flatnonzero(active):
        q = raw[i, s["q"]]
        method = RepulsiveVelocity(Obstacle(raw[i, s["obstacle_centre"]], float(radius[i])), energy_term=False)
        out[i] = method.velocity(q, geometric_jacobian(q)[:3]) * gain / scale
    return out


GATES: dict[str, Any] = {"proximity": ProximityGate, "foresight": ForesightGate}
"""The gate kinds of ``action_gate`` (``config.json``, ``--hp``): its ``kind`` key, default
``"proximity"`` (the format of the checkpoints gated before the foresight gate)."""


def gate_from_dict(data: Mapping[str, Any]) -> ProximityGate | ForesightGate:
    """The gate of an ``action_gate`` mapping: ``kind`` (default ``"proximity"``) picks the
    class, the other keys are its fields (unknown kinds and keys refused by name)."""
    if not isinstance(data, Mapping):
        raise ValueError(f"gate must be a mapping with a 'kind' in {sorted(GATES)}, got {data!r}")
    kind = data.get("kind", "proximity")
    if not isinstance(kind, str) or kind not in GATES:
        raise ValueError(f"gate kind must be one of {sorted(GATES)}, got {kind!r}")
    gate: ProximityGate | ForesightGate = GATES[kind].from_dict({k: v for k, v in data.items() if k != "kind"})
    return gate


def gate_action(gate: ProximityGate | ForesightGate, obs: Any, action: Any) -> NDArray[np.float32]:
    """``action`` (6,) or (N, 6), clipped to [-1, 1], times ``gate(obs)`` (float32, the
    shape of ``action``): what a gated agent's ``predict`` returns and the batched training
    env runs. A gate with a prior (``ForesightGate.prior_gain`` > 0) adds it first:
    ``g * clip(prior + action, -1, 1)``."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    g = gate(obs)
    a2 = np.atleast_2d(a)
    if isinstance(gate, ForesightGate) and gate.prior_gain:
        a2 = np.clip(a2 + gate.prior_action(obs, g > 0.0), -1.0, 1.0)
    out = g[:, None] * a2
    return out.reshape(a.shape).astype(np.float32)
