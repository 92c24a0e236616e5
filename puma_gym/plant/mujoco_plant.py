"""MuJoCo backend of the plant: the MJCF PUMA 560 of ``puma_gym/assets`` (scene.xml).

What the MuJoCo model contributes and what this module adds
-----------------------------------------------------------
* Rigid-body dynamics, gravity and motor (armature) inertia come from the MJCF
  (Armstrong 1986 link data, see ``puma_gym/assets/README.md``); ``qpos`` equals the thesis
  joint angles exactly.
* **Friction** (thesis Annex 4, asymmetric Coulomb + viscous, ``params.FRICTION_*``) is applied
  exactly as a joint force, ``qfrc_applied = -F(qd)``, with ``F`` evaluated **once at the
  start of each step** from the current ``qd`` and held over the step (explicit, zero-order
  hold). Why: the Coulomb term is discontinuous at ``qd = 0``; re-evaluating it inside the
  RK4 stages would make the stages straddle the discontinuity (order loss, stage-to-stage
  sign flips) for no accuracy gain, and MuJoCo holds ``qfrc_applied`` constant over the RK4
  stages anyway. The viscous part is far from explicit instability (``b dt / A_ii`` <= 0.01).
  The error is O(dt) in the friction impulse near velocity reversals.
* **Payload**: a vertical force of ``payload`` newtons at the tool point, applied as the
  constant ``xfrc_applied = (0, 0, -W, 0, 0, 0)`` on the massless body ``payload`` whose
  inertial frame is the tool point. MuJoCo maps it to the joint torque ``Jv^T (0, 0, -W)``
  with ``Jv`` the tool-point Jacobian: exact, and free at run time (no per-step work).
* **Torque input**: ``tau`` goes to ``data.ctrl`` of six ``motor`` actuators (gear 1) whose
  ``ctrlrange`` is ``+-params.TORQUE_LIMITS``; MuJoCo clamps to that range. The Plant contract
  says the caller saturates, so for a compliant caller the clamp is a no-op; a torque beyond
  the limits is silently clamped (unlike the analytic plant).
* **Divergence**: MuJoCo's auto-reset is disabled in the MJCF. After each step the state is
  checked (finite and within ``DIVERGENCE_BOUND``); on failure the last finite state is
  restored, ``diverged`` is set and :class:`~puma_gym.plant.base.PlantDiverged` is raised with
  the MuJoCo warnings (e.g. ``mjWARN_BADQACC``) of :meth:`MujocoPlant.warnings`.
* **MuJoCo's warning text**: MuJoCo's default handler prints each warning to stdout and
  appends it to ``MUJOCO_LOG.TXT`` in the working directory. The first plant installs a
  handler (:func:`install_warning_handler`, unless the process already has one) that sends
  the text to the ``puma_gym.plant.mujoco`` logger (level INFO: silent unless logging is
  configured) instead; the counts are in :meth:`MujocoPlant.warnings` (and the env's
  ``info["mujoco_warnings"]``), and a divergence raises PlantDiverged naming them.
* **Obstacle and clearance**: the obstacle is the mocap body ``obstacle_body`` with the sphere
  geom ``obstacle``; :meth:`MujocoPlant.set_obstacle` moves/resizes it and
  :meth:`MujocoPlant.clearance` returns the signed distance (m) between the link-2 / link-3
  collision capsules and the sphere surface (``mj_geomDistance``; negative = penetration).

After :meth:`step`, MuJoCo's derived quantities in ``data`` (``xpos``, ``site_xpos``, ...)
describe the state at the *start* of the step (``mj_step`` computes them before integrating).
Call :meth:`MujocoPlant.forward` before reading them or rendering; :meth:`clearance` refreshes
the kinematics itself. Neither changes the trajectory.
"""

from __future__ import annotations

import logging
import math
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from puma_gym.plant.base import Plant, PlantDiverged, validate_dt, validate_payload
from puma_gym.robot.dynamics import (
    WRIST_FRICTION_COULOMB_NEG,
    WRIST_FRICTION_COULOMB_POS,
    WRIST_FRICTION_VISCOUS,
    check_payload_jacobian,
)
from puma_gym.robot.kinematics import as_joint_vector
from puma_gym.robot.params import (
    DEFAULT_TOOL_LENGTH,
    FLANGE_TOOL_LENGTH,
    FRICTION_COULOMB_NEG,
    FRICTION_COULOMB_POS,
    FRICTION_VISCOUS_NEG,
    FRICTION_VISCOUS_POS,
    LINK_CAPSULE_RADIUS,
    N_JOINTS,
    OBSTACLE_CENTRE,
    OBSTACLE_RADIUS,
    validate_tool_length,
)

__all__ = [
    "MujocoPlant",
    "load_model",
    "scene_path",
    "install_warning_handler",
    "LINK_BODIES",
    "CAPSULE_GEOMS",
]

#: Body names of links 1..6 (body ``linkI`` is the modified-DH frame I).
LINK_BODIES: tuple[str, ...] = tuple(f"link{i}" for i in range(1, N_JOINTS + 1))
#: Collision capsule geom of each thesis link (2: segment O2-O3, 3: segment O3-O4).
CAPSULE_GEOMS: dict[int, str] = {2: "link2_capsule", 3: "link3_capsule"}

_DISTMAX: float = 10.0
"""Upper bound (m) passed to mj_geomDistance; far beyond any distance in the 2 m workspace."""

_SHAPE6 = (N_JOINTS,)


def scene_path() -> Traversable:
    """The packaged ``scene.xml`` (it includes ``puma560.xml`` from the same folder)."""
    try:
        root: Traversable = resources.files("puma_gym")
    except NotADirectoryError:
        # Python 3.11 cannot resolve a namespace package (no __init__.py) whose path holds
        # the editable-install placeholder; the package folder is then this file's parent's.
        root = Path(__file__).resolve().parents[1]
    return root.joinpath("assets", "scene.xml")


def load_model() -> mujoco.MjModel:
    """Compile the packaged scene (robot + floor + obstacle) into a fresh MjModel."""
    with resources.as_file(scene_path()) as path:
        return mujoco.MjModel.from_xml_path(str(path))


def _friction_terms(wrist: bool) -> list[tuple[int, float, float, float, float]]:
    """(joint, -c_pos, -k_pos, -c_neg, -k_neg) of every joint with non-zero friction.

    Joints 1-3: the thesis law (params.FRICTION_*). Joints 4-6: zero (thesis), or with
    ``wrist`` the optional non-thesis wrist friction of :mod:`puma_gym.robot.dynamics`
    (same constants as the analytic plant's ``wrist_friction``).
    """
    c_pos = [float(c) for c in FRICTION_COULOMB_POS]
    k_pos = [float(c) for c in FRICTION_VISCOUS_POS]
    c_neg = [float(c) for c in FRICTION_COULOMB_NEG]
    k_neg = [float(c) for c in FRICTION_VISCOUS_NEG]
    if wrist:
        c_pos[3:] = WRIST_FRICTION_COULOMB_POS
        c_neg[3:] = WRIST_FRICTION_COULOMB_NEG
        k_pos[3:] = k_neg[3:] = WRIST_FRICTION_VISCOUS
    terms = []
    for j in range(N_JOINTS):
        if c_pos[j] or k_pos[j] or c_neg[j] or k_neg[j]:
            terms.append((j, -c_pos[j], -k_pos[j], -c_neg[j], -k_neg[j]))
    return terms


_LOG = logging.getLogger("puma_gym.plant.mujoco")


def _log_mujoco_warning(message: str) -> None:
    _LOG.info("MuJoCo: %s", message)


def install_warning_handler() -> None:
    """Route MuJoCo's warning text (``mju_warning``) to the ``puma_gym.plant.mujoco`` logger
    (level INFO), unless a handler is already installed (by the user, or by an earlier call).

    MuJoCo's default prints to stdout and appends to ``MUJOCO_LOG.TXT`` in the working
    directory: output nobody asked for (the warnings are counted in ``data.warning``, see
    :meth:`MujocoPlant.warnings`). The handler is process-wide, as MuJoCo's is.
    """
    if mujoco.get_mju_user_warning() is None:
        mujoco.set_mju_user_warning(_log_mujoco_warning)


class MujocoPlant(Plant):
    """The PUMA 560 simulated by MuJoCo (see the module docstring for the physics).

    Parameters
    ----------
    dt : float
        Step (s); sets ``model.opt.timestep`` (the MJCF default is 1e-3 s).
    payload : float
        Weight (N) hung at the tool point, a force (0, 0, -payload) in the base frame.
    tool_length : float
        l6 (m), the tool point on z6; moves the ``tool`` site and the ``payload`` body.
    friction : bool
        Apply the thesis joint friction.
    wrist_friction : bool
        Also apply the (non-thesis) wrist friction of joints 4-6, as the analytic plant's
        ``wrist_friction`` (constants in :mod:`puma_gym.robot.dynamics`). Default off.
    integrator : str or None
        Override the MJCF integrator (``"RK4"``, default in the MJCF, or ``"implicitfast"``,
        ``"Euler"``); for benchmarking.
    payload_jacobian : str
        ``"geometric"`` (default: the payload is the physical force at the tool point) or
        ``"annex3_indexing"`` (the thesis reading, :mod:`puma_gym.readings`: joint 6 also
        receives joint 5's payload moment, applied as ``qfrc_applied`` at the start of each
        step like the friction, D21; it equals the analytic plant's ``G_load`` term).

    Attributes ``model`` and ``data`` are the live ``mujoco.MjModel`` / ``mujoco.MjData``
    (read them freely; writing state behind the plant's back voids its guarantees).
    ``payload``, ``tool_length`` and ``friction`` may be reassigned at any time, ``dt``
    between episodes (``t`` is ``n_steps * dt``).
    """

    backend = "mujoco"

    def __init__(
        self,
        dt: float = 1.0e-3,
        payload: float = 0.0,
        tool_length: float = DEFAULT_TOOL_LENGTH,
        friction: bool = True,
        integrator: str | None = None,
        wrist_friction: bool = False,
        payload_jacobian: str = "geometric",
    ) -> None:
        self.check_payload_jacobian = check_payload_jacobian(payload_jacobian)  # validates; names payload_jacobian
        self.payload_jacobian = payload_jacobian
        install_warning_handler()
        self.model: mujoco.MjModel = load_model()
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        m, d = self.model, self.data
        if integrator is not None:
            name = f"mjINT_{str(integrator).upper()}"
            if not hasattr(mujoco.mjtIntegrator, name):
                raise ValueError(
                    "integrator must be one of RK4, implicitfast, implicit, Euler; "
                    f"got {integrator!r}"
                )
            m.opt.integrator = getattr(mujoco.mjtIntegrator, name)

        self._tool_site = m.site("tool").id
        self._payload_body = m.body("payload").id
        self._tool_shaft = m.geom("tool_shaft").id
        self._obstacle_body = m.body("obstacle_body").id
        self._obstacle_mocap = int(m.body_mocapid[self._obstacle_body])
        self._obstacle_geom = m.geom("obstacle").id
        self._capsules = {link: m.geom(name).id for link, name in CAPSULE_GEOMS.items()}
        for link, gid in self._capsules.items():  # one source of truth: fail loudly
            if abs(m.geom_size[gid, 0] - LINK_CAPSULE_RADIUS[link]) > 1e-12:
                raise RuntimeError(
                    f"{CAPSULE_GEOMS[link]} radius {m.geom_size[gid, 0]} in puma560.xml differs "
                    f"from params.LINK_CAPSULE_RADIUS[{link}] = {LINK_CAPSULE_RADIUS[link]}"
                )
        self.wrist_friction = bool(wrist_friction)
        self._friction_terms = _friction_terms(self.wrist_friction)
        self._nominal_mass = m.body_mass.copy()
        self._nominal_inertia = m.body_inertia.copy()
        self._nominal_armature = m.dof_armature.copy()
        self.mass_scale = 1.0
        self.friction_scale = 1.0

        # cached views into the MjData buffers (valid for the life of ``data``)
        self._qpos = d.qpos
        self._qvel = d.qvel
        self._ctrl = d.ctrl
        self._qfrc_applied = d.qfrc_applied
        self._q_prev = np.zeros(N_JOINTS)
        self._qd_prev = np.zeros(N_JOINTS)
        self._bound2 = self.DIVERGENCE_BOUND**2
        self._steps = 0

        self._payload = 0.0
        self._friction = True
        self._tool_length = DEFAULT_TOOL_LENGTH
        super().__init__(dt=dt, payload=payload, tool_length=tool_length, friction=friction)
        self.set_obstacle(OBSTACLE_CENTRE, OBSTACLE_RADIUS)
        self.reset(np.zeros(N_JOINTS))

    # ---------------------------------------------------------------- settable knobs
    @property
    def dt(self) -> float:
        """Step (s), ``model.opt.timestep``."""
        return float(self.model.opt.timestep)

    @dt.setter
    def dt(self, value: float) -> None:
        self.model.opt.timestep = validate_dt(value)

    @property
    def payload(self) -> float:
        """Weight (N) at the tool point (a constant ``xfrc_applied`` on body ``payload``)."""
        return self._payload

    @payload.setter
    def payload(self, value: float) -> None:
        self._payload = validate_payload(value)
        self._apply_payload()

    @property
    def tool_length(self) -> float:
        """l6 (m): moves the ``tool`` site, the ``payload`` body and the tool shaft geom."""
        return self._tool_length

    @tool_length.setter
    def tool_length(self, value: float) -> None:
        length = validate_tool_length(value)
        m = self.model
        m.site_pos[self._tool_site] = (0.0, 0.0, length)
        m.body_pos[self._payload_body] = (0.0, 0.0, length)
        shaft = self._tool_shaft
        half = 0.5 * (length - FLANGE_TOOL_LENGTH)
        if half > 1.0e-4:
            m.geom_pos[shaft] = (0.0, 0.0, FLANGE_TOOL_LENGTH + half)
            m.geom_size[shaft, 1] = half
            m.geom_rbound[shaft] = math.hypot(m.geom_size[shaft, 0], half)
            m.geom_rgba[shaft, 3] = 1.0
        else:  # no shaft beyond the flange: hide it
            m.geom_rgba[shaft, 3] = 0.0
        self._tool_length = length

    @property
    def friction(self) -> bool:
        """Apply the thesis joint friction (``qfrc_applied``) at each step."""
        return self._friction

    @friction.setter
    def friction(self, value: bool) -> None:
        self._friction = bool(value)
        if not self._friction:
            self._qfrc_applied[:] = 0.0

    _DATA_VIEWS = ("_qpos", "_qvel", "_ctrl", "_qfrc_applied")

    def __getstate__(self) -> dict[str, object]:
        # the cached views alias MjData buffers; pickling would turn them into copies
        state = self.__dict__.copy()
        for name in self._DATA_VIEWS:
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        d = self.data
        self._qpos, self._qvel, self._ctrl, self._qfrc_applied = (
            d.qpos, d.qvel, d.ctrl, d.qfrc_applied
        )

    def set_mismatch(self, mass_scale: float = 1.0, friction_scale: float = 1.0) -> None:
        """Scale body masses, body inertias and joint armatures by ``mass_scale`` (so M and
        gravity scale together, the payload is set separately) and the friction law by
        ``friction_scale``, relative to the nominal MJCF."""
        ms = self._check_scale(mass_scale, "mass_scale")
        fs = self._check_scale(friction_scale, "friction_scale")
        m = self.model
        m.body_mass[:] = self._nominal_mass * ms
        m.body_inertia[:] = self._nominal_inertia * ms
        m.dof_armature[:] = self._nominal_armature * ms
        mujoco.mj_setConst(m, self.data)
        self._friction_terms = [
            (j, cp * fs, kp * fs, cn * fs, kn * fs)
            for j, cp, kp, cn, kn in _friction_terms(self.wrist_friction)
        ]
        self.mass_scale, self.friction_scale = ms, fs

    # ---------------------------------------------------------------- Plant API
    def reset(self, q: ArrayLike, qd: ArrayLike | None = None) -> None:
        """Set the joint state (rad, rad/s; qd defaults to zero), the clock to 0, clear warnings."""
        qv, qdv = self._check_state(q, qd)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)  # clears time, ctrl, applied forces and warnings
        d.qpos[:] = qv
        d.qvel[:] = qdv
        d.mocap_pos[self._obstacle_mocap] = m.body_pos[self._obstacle_body]
        self._apply_payload()
        mujoco.mj_forward(m, d)
        self._steps = 0
        self.diverged = False

    def step(self, tau: ArrayLike) -> None:
        """Advance one step of ``dt`` under joint torques ``tau`` (N m, shape (6,), finite).

        Raises ValueError naming ``tau`` on a bad input and PlantDiverged if the state
        becomes non-finite or exceeds ``DIVERGENCE_BOUND`` (the last finite state is kept).
        """
        if self.diverged:
            raise PlantDiverged("the MuJoCo plant has diverged; call reset() first")
        arr = np.asarray(tau, dtype=np.float64)
        # fast validation of the shape and of every entry's finiteness (math.isfinite per
        # entry: no overflow, unlike a dot product for |tau| > ~1e154, and faster than
        # np.isfinite on 6 entries); otherwise the exact check raises ValueError naming tau
        if arr.shape != _SHAPE6 or not all(map(math.isfinite, arr.tolist())):
            arr = as_joint_vector(tau, "tau")
        qpos, qvel = self._qpos, self._qvel
        np.copyto(self._q_prev, qpos)
        np.copyto(self._qd_prev, qvel)
        np.copyto(self._ctrl, arr)
        if self._friction:
            qf = self._qfrc_applied
            vs = qvel.tolist()
            for j, cp, kp, cn, kn in self._friction_terms:
                v = vs[j]
                qf[j] = (cp + kp * v) if v > 0.0 else ((cn + kn * v) if v < 0.0 else 0.0)
        if self.check_payload_jacobian:
            self._apply_load6()
        mujoco.mj_step(self.model, self.data)
        self._steps += 1
        # NaN fails the comparison; the dot bound implies the per-entry bound (ndarray.dot: the
        # fastest scalar reduction here, about 2x faster than the @ operator on 6-vectors)
        if not (qpos.dot(qpos) < self._bound2 and qvel.dot(qvel) < self._bound2):
            self._check_divergence()

    def _apply_load6(self) -> None:
        """Joint 6's payload moment of the ``annex3_indexing`` reading, ``W dz_T/dq5``
        (N m; the applied force is minus the holding torque), at the current state."""
        q = self._qpos.tolist()
        s23, c23 = math.sin(q[1] + q[2]), math.cos(q[1] + q[2])
        s5, c5, c4 = math.sin(q[4]), math.cos(q[4]), math.cos(q[3])
        load = self._payload * self._tool_length * (c23 * s5 + s23 * c4 * c5)
        qf = self._qfrc_applied
        own = qf[5] if (self._friction and self.wrist_friction) else 0.0
        qf[5] = own + load

    @property
    def q(self) -> NDArray[np.float64]:
        """Joint angles (rad), a copy."""
        return self._qpos.copy()

    @property
    def qd(self) -> NDArray[np.float64]:
        """Joint velocities (rad/s), a copy."""
        return self._qvel.copy()

    @property
    def t(self) -> float:
        """Simulated time since reset (s), ``n_steps * dt`` (as the analytic plant; MuJoCo's
        own ``data.time`` accumulates ``dt`` and may differ in the last bits)."""
        return self._steps * self.dt

    @property
    def steps(self) -> int:
        """Steps since the last :meth:`reset` (``t = steps * dt``)."""
        return self._steps

    def advance_clock(self, steps: int) -> None:
        """Count ``steps`` steps that a caller made on :attr:`data` itself (the compiled
        kernel, :func:`puma_gym.fast._mujoco.mujoco_step`, runs this plant's step there):
        :attr:`t` follows them."""
        self._steps += int(steps)

    def note_divergence(self) -> None:
        """Record a divergence that a caller stepping :attr:`data` itself detected and
        undid (the compiled kernel restores the last state, as :meth:`step` does): the
        ``diverged`` flag, and MuJoCo's clock one step back as :meth:`step` leaves it."""
        self.diverged = True
        self.data.time = float(self.data.time) - self.dt

    # ---------------------------------------------------------------- MuJoCo extras
    def forward(self) -> None:
        """Recompute MuJoCo's derived quantities (poses, M, bias, ...) at the current state.

        Does not change the state or the trajectory; use before reading ``data.xpos`` etc. or
        rendering after :meth:`step`.
        """
        mujoco.mj_forward(self.model, self.data)

    def warnings(self) -> dict[str, int]:
        """MuJoCo warnings raised since the last reset: ``{"mjWARN_BADQACC": count, ...}``."""
        out = {}
        for w in mujoco.mjtWarning.__members__.values():
            if w == mujoco.mjtWarning.mjNWARNING:
                continue
            n = int(self.data.warning[int(w)].number)
            if n:
                out[w.name] = n
        return out

    def friction_torque(self) -> NDArray[np.float64]:
        """The friction law F(qd) (N m) at the current velocity (what the next step opposes)."""
        f = np.zeros(N_JOINTS)
        qvel = self._qvel
        for j, cp, kp, cn, kn in self._friction_terms:
            v = float(qvel[j])
            f[j] = -((cp + kp * v) if v > 0.0 else ((cn + kn * v) if v < 0.0 else 0.0))
        return f

    @property
    def obstacle_centre(self) -> NDArray[np.float64]:
        """Obstacle centre (m, base frame), a copy."""
        return self.model.body_pos[self._obstacle_body].copy()

    @property
    def obstacle_radius(self) -> float:
        """Obstacle radius (m)."""
        return float(self.model.geom_size[self._obstacle_geom, 0])

    def set_obstacle(self, centre: ArrayLike, radius: float | None = None) -> None:
        """Move the obstacle sphere to ``centre`` (m, base frame) and optionally resize it.

        Persists across :meth:`reset`. Raises ValueError naming ``centre`` / ``radius``.
        """
        c = np.asarray(centre, dtype=np.float64)
        if c.shape != (3,):
            raise ValueError(f"centre must have shape (3,), got shape {c.shape}")
        if not np.all(np.isfinite(c)):
            raise ValueError(f"centre must be finite, got {c}")
        m = self.model
        if radius is not None:
            msg = f"radius must be a positive finite length in metres, got {radius!r}"
            try:
                r = float(radius)
            except (TypeError, ValueError):
                raise ValueError(msg) from None
            if not math.isfinite(r) or r <= 0.0:
                raise ValueError(msg)
            g = self._obstacle_geom
            m.geom_size[g, 0] = r
            m.geom_rbound[g] = r
            m.geom_aabb[g] = (0.0, 0.0, 0.0, r, r, r)
        m.body_pos[self._obstacle_body] = c
        self.data.mocap_pos[self._obstacle_mocap] = c

    def clearance(self) -> dict[int, float]:
        """Signed distance (m) from each link capsule (2, 3) to the obstacle sphere surface.

        ``mj_geomDistance`` between the collision capsules (radii params.LINK_CAPSULE_RADIUS,
        axes O2-O3 and O3-O4) and the sphere; negative when they overlap. Refreshes the
        kinematics at the current state first (does not change the trajectory).
        """
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        og = self._obstacle_geom
        return {
            link: float(mujoco.mj_geomDistance(m, d, gid, og, _DISTMAX, None))
            for link, gid in self._capsules.items()
        }

    def closest_points(self) -> dict[int, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """For each link capsule (2, 3): (point on the capsule, point on the sphere), base frame."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        og = self._obstacle_geom
        out = {}
        fromto = np.zeros(6)
        for link, gid in self._capsules.items():
            mujoco.mj_geomDistance(m, d, gid, og, _DISTMAX, fromto)
            out[link] = (fromto[:3].copy(), fromto[3:].copy())
        return out

    @property
    def capsule_radius(self) -> dict[int, float]:
        """Radii (m) of the link collision capsules as compiled (equal to params, tested)."""
        return {link: float(self.model.geom_size[g, 0]) for link, g in self._capsules.items()}

    # ---------------------------------------------------------------- internals
    def _apply_payload(self) -> None:
        xfrc = self.data.xfrc_applied[self._payload_body]
        xfrc[:] = 0.0
        xfrc[2] = -self._payload

    def _check_divergence(self) -> None:
        qpos, qvel = self._qpos, self._qvel
        if not self._state_is_bad(qpos, qvel):
            return  # the dot-product bound was conservative
        bad_q, bad_qd = qpos.copy(), qvel.copy()
        t_bad = float(self.data.time)  # MuJoCo's clock, restored with the state
        self.diverged = True
        # keep the last finite state (MuJoCo's own auto-reset is disabled in the MJCF)
        qpos[:] = self._q_prev
        qvel[:] = self._qd_prev
        self.data.time = t_bad - self.dt
        self._steps -= 1
        mujoco.mj_forward(self.model, self.data)
        raise PlantDiverged(
            f"MuJoCo plant diverged in the step to t = {self.t + self.dt:.6g} s "
            f"(q = {bad_q}, qd = {bad_qd}); MuJoCo warnings since reset: "
            f"{self.warnings() or 'none'}; state kept at t = {self.t:.6g} s, call reset()"
        )
