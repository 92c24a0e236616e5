"""``Puma560Avoid-v0``: PUMA 560 task tracking with fixed-obstacle avoidance.

The environment is thin glue: a plant (:mod:`puma_gym.plant`), the reference trajectory
(:mod:`puma_gym.task.trajectory`), the obstacle and its distances
(:mod:`puma_gym.task.obstacle`) and, in self-motion mode, a thesis control stack
(:mod:`baselines.stack`). See :class:`Puma560AvoidEnv` for the documentation page.
"""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from puma_gym.plant import make_plant
from puma_gym.plant.base import Plant, PlantDiverged, validate_dt, validate_payload
from puma_gym.robot import params
from puma_gym.robot.ik import IKBranch, ik_pose
from puma_gym.robot.kinematics import (
    TASKS,
    euler_to_rotation,
    frames,
    task_coordinates_from_frames,
    task_dim,
    task_error,
    task_jacobian_from_frames,
)
from puma_gym.robot.params import TORQUE_LIMITS, validate_tool_length
from puma_gym.task.obstacle import Obstacle, capsule_clearance, link_distances
from puma_gym.task.trajectory import Trajectory, load_trajectory, thesis_trajectory

__all__ = ["Puma560AvoidEnv", "make_env", "ACTION_MODES", "PLANTS", "DEFAULT_REWARD_WEIGHTS"]

ACTION_MODES = ("torque", "self_motion")
PLANTS = ("mujoco", "analytic")
REFERENCE_MODES = ("thesis", "clik")

DEFAULT_REWARD_WEIGHTS: dict[str, float] = {"tracking": 1.0, "effort": 0.1, "clearance": 1.0}
"""Weights of the reward terms (see the class docstring for the formula)."""

# Observation scales: each block is divided by its scale so that typical values are O(1).
Q_SCALE = np.pi  # rad
QD_SCALE = 2.0  # rad/s, PUMA joint speeds are at most ~2-4 rad/s
POS_ERROR_SCALE = 1.0e-3  # m: errors are reported in mm
ANGLE_ERROR_SCALE = 1.0e-2  # rad (~0.57 deg)
POS_ERROR_RATE_SCALE = 1.0e-2  # m/s
ANGLE_ERROR_RATE_SCALE = 1.0e-1  # rad/s
POSITION_SCALE = 1.0  # m, desired positions and the obstacle centre
ANGLE_SCALE = np.pi  # rad, desired angles
DISTANCE_SCALE = 0.4  # m, D2, D3 (= the thesis influence distance D0) and clearances
PAYLOAD_SCALE = 300.0  # N

CLEARANCE_MARGIN = 0.10
"""Clearance (m) below which the clearance reward term becomes negative."""
COST_MARGIN = 0.05
"""Clearance (m) below which ``info["cost"]`` is 1 (a safety-gymnasium style cost)."""
MAX_POSITION_ERROR = 0.05
"""Tracking bound (m): a position error beyond it terminates the episode."""
MAX_ANGLE_ERROR = 0.5
"""Tracking bound (rad): an orientation error beyond it terminates the episode."""

_THESIS_PAYLOAD_BY_CONTROLLER = {
    "computed_torque": params.PAYLOAD_N["computed_torque"],
    "smc_mdi1": params.PAYLOAD_N["smc"],
    "smc_mdi2": params.PAYLOAD_N["smc"],
    "smc_mdd1": params.PAYLOAD_N["smc"],
    "smc_mdd2": params.PAYLOAD_N["smc"],
    "casif1": params.PAYLOAD_N["casif"],
    "casif2": params.PAYLOAD_N["casif"],
}


def thesis_payload(controller: str) -> float:
    """The thesis's payload weight (N) for the test of ``controller``."""
    try:
        return _THESIS_PAYLOAD_BY_CONTROLLER[controller]
    except KeyError:
        raise ValueError(
            f"controller must be one of {sorted(_THESIS_PAYLOAD_BY_CONTROLLER)}, got {controller!r}"
        ) from None


@dataclass(frozen=True)
class ObservationLayout:
    """Index ranges of the observation blocks for a task of dimension ``m``."""

    m: int

    @property
    def blocks(self) -> list[tuple[str, int]]:
        m = self.m
        return [
            ("q", 6),
            ("qd", 6),
            ("task_error", m),
            ("task_error_rate", m),
            ("task_desired", m),
            ("obstacle_centre", 3),
            ("distances", 2),
            ("clearance", 2),
            ("phase", 1),
            ("payload", 1),
        ]

    @property
    def size(self) -> int:
        return sum(n for _, n in self.blocks)

    def slices(self) -> dict[str, slice]:
        out, i = {}, 0
        for name, n in self.blocks:
            out[name] = slice(i, i + n)
            i += n
        return out


def _error_scales(task: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    m = task_dim(task)
    err = np.array([POS_ERROR_SCALE] * 3 + [ANGLE_ERROR_SCALE] * (m - 3))
    rate = np.array([POS_ERROR_RATE_SCALE] * 3 + [ANGLE_ERROR_RATE_SCALE] * (m - 3))
    return err, rate


def _check_range(name: str, value: Any, low: float, high: float) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}") from None
    if not np.isfinite(x) or x < low or x > high:
        raise ValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")
    return x


def _check_choice(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if not isinstance(value, str) or value not in allowed:
        raise ValueError(f"{name} must be one of {list(allowed)}, got {value!r}")
    return value


def _check_vec3(name: str, value: Any) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=np.float64) if value is not None else None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be 3 finite numbers (m, base frame), got {value!r}")
    return arr


class Puma560AvoidEnv(gym.Env):
    r"""PUMA 560 tracking a 5-D tool task while links 2-3 avoid a spherical obstacle.

    The scenario of the source thesis (chapters 2-5): the tool point follows a desired
    position and two ZYZ Euler angles (alpha, beta) along an 8 s trajectory; the third
    angle is free, leaving one redundant degree of freedom; a fixed sphere sits near the
    path of links 2 and 3.

    ## Action space

    ``Box(-1, 1, (6,), float32)``.

    | mode | action | unit after scaling |
    |---|---|---|
    | ``"torque"`` | joint torques, ``tau = a * TORQUE_LIMITS`` | N m |
    | ``"self_motion"`` | null-space input ``z = a * self_motion_scale`` | rad/s |

    In ``"torque"`` mode actions outside [-1, 1] are clipped (``info["action_clipped"]``
    is True). In ``"self_motion"`` mode a thesis controller (``base_controller``, with
    ``avoidance``) runs at the control rate and the action's null-space projection
    ``(I - J+ J) z`` is added to its joint reference velocity (the thesis's method-3
    channel); by construction it does not move the task. A NaN/inf action or one of the
    wrong shape raises ``ValueError``.

    ## Observation space

    ``Box(-inf, inf, (N,), float64)``, N = 21 + 3 m (m = task dimension: 5 for
    ``"thesis"``/``"vertical_free"``, 3 for ``"position"``), blocks in this order:

    | block | size | content | scale (divided by) |
    |---|---|---|---|
    | q | 6 | joint angles (rad) | pi |
    | qd | 6 | joint velocities (rad/s) | 2 |
    | task_error | m | X_d - X: position (m), angles (rad) | 1e-3 m, 1e-2 rad |
    | task_error_rate | m | its time derivative | 1e-2 m/s, 0.1 rad/s |
    | task_desired | m | X_d | 1 m, pi rad |
    | obstacle_centre | 3 | base frame (m) | 1 |
    | distances | 2 | thesis D2, D3 (m) | 0.4 |
    | clearance | 2 | capsule-sphere clearance of links 2, 3 (m) | 0.4 |
    | phase | 1 | t / duration | 1 |
    | payload | 1 | nominal payload weight (N) | 300 |

    ``env.unwrapped.observation_layout.slices()`` gives the index ranges.

    ## Rewards

    Per inner step, averaged over the ``action_repeat`` inner steps of an ``env.step``:

    * ``tracking = -w_tracking * (|e_p| / 1 mm + |e_a| / 0.01 rad) / 10``
    * ``effort = -w_effort * mean((tau / TORQUE_LIMITS)^2)``
    * ``clearance = -w_clearance * sum_i max(0, 1 - c_i / 0.1 m)^2`` for links i = 2, 3

    ``reward`` is exactly the sum of ``info["reward_terms"]``. ``info["cost"]`` is 1.0 if the
    minimum clearance went below 0.05 m during the step, else 0.0.

    ## Starting state

    The arm starts at rest on the analytic inverse kinematics of the trajectory's first
    point (branch ``ik_branch``), so the initial tracking error is zero.

    ## Episode end

    * truncated when t reaches the trajectory's duration;
    * terminated on collision (a clearance below 0), divergence (non-finite or exploding
      state), or a tracking error beyond 0.05 m / 0.5 rad. ``info["termination"]`` says
      which (``"collision"``, ``"diverged"``, ``"tracking"``, or ``None``).

    ## Arguments

    ``gym.make("Puma560Avoid-v0", **kwargs)``; an unknown keyword raises ``ValueError``.

    | kwarg | default | meaning |
    |---|---|---|
    | plant | "mujoco" | "mujoco" or "analytic" (closed-form model, RK4) |
    | task | "thesis" | "thesis", "vertical_free", "position" (see kinematics.TASKS) |
    | tool_length | 0.05625 | l6 (m), tool point on z6 |
    | action_mode | "torque" | "torque" or "self_motion" |
    | base_controller | "smc_mdi1" | controller of the self-motion mode |
    | avoidance | "none" | avoidance method of the self-motion mode's stack |
    | reference_mode | "clik" | joint reference of the stack: "thesis" (IK) or "clik" |
    | controller_params | None | extra kwargs for the base controller |
    | self_motion_scale | 0.5 | rad/s per unit action |
    | payload | None | weight (N) at the tool; None: the thesis value for ``base_controller`` |
    | payload_range | None | (low, high) N, sampled per episode |
    | obstacle_centre | (-0.25, -0.5, -0.4) | m, base frame |
    | obstacle_radius | 0.1 | m |
    | obstacle_offset_range | None | half-widths (m) of a uniform offset per episode |
    | mismatch | 0.0 | relative plant-vs-model mismatch r: mass/inertia, friction and payload scale factors sampled in [1-r, 1+r] per episode |
    | control_dt | 0.001 | inner control and plant step (s) |
    | action_repeat | None | inner steps per env.step; None: 1 (torque), 10 (self_motion) |
    | trajectory | None | None (thesis), a path to a trajectory JSON, or a Trajectory |
    | ik_branch | None | IK branch of the start configuration; None: the trajectory's |
    | reward_weights | see DEFAULT_REWARD_WEIGHTS | dict with keys tracking, effort, clearance |
    | render_mode | None | "rgb_array" or "human" |
    | width, height | 640, 480 | rendered frame size (px) |

    ``reset(seed=..., options=...)`` options: ``obstacle_centre``, ``payload``, ``mismatch``
    (explicit values for this episode, overriding the sampled ones).

    ## info

    After every step: ``q``, ``qd`` (rad, rad/s), ``tau`` (applied, N m, after saturation),
    ``tau_cmd`` (commanded), ``task_error`` (x, y, z in m; angles in rad; desired minus
    actual), ``D2``, ``D3`` (m), ``clearance`` (m, min over links 2-3), ``clearance_links``,
    ``cost``, ``t`` (s), ``reward_terms``, ``termination``, ``diverged``,
    ``action_clipped``, ``saturated`` (joints at the torque limit), ``mismatch``,
    ``payload``, ``obstacle_centre``, ``mujoco_warnings``, and the extrema over the inner
    steps of the env.step: ``inner_max_abs_tau``, ``inner_max_abs_task_error``,
    ``inner_min_D2``, ``inner_min_D3``, ``inner_min_clearance``, ``inner_abs_dtau_sum``,
    ``inner_steps``.

    ## Version history

    * v0: initial release.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 50}

    def __init__(
        self,
        plant: str = "mujoco",
        task: str = "thesis",
        tool_length: float = params.DEFAULT_TOOL_LENGTH,
        action_mode: str = "torque",
        base_controller: str = "smc_mdi1",
        avoidance: str = "none",
        reference_mode: str = "clik",
        controller_params: Mapping[str, Any] | None = None,
        self_motion_scale: float = 0.5,
        payload: float | None = None,
        payload_range: tuple[float, float] | None = None,
        obstacle_centre: Any = tuple(params.OBSTACLE_CENTRE),
        obstacle_radius: float = params.OBSTACLE_RADIUS,
        obstacle_offset_range: Any = None,
        mismatch: float = 0.0,
        control_dt: float = 1.0e-3,
        action_repeat: int | None = None,
        trajectory: str | Path | Trajectory | None = None,
        ik_branch: Any = None,
        reward_weights: Mapping[str, float] | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
    ) -> None:
        super().__init__()
        self.plant_name = _check_choice("plant", plant, PLANTS)
        self.task = _check_choice("task", task, TASKS)
        self.tool_length = validate_tool_length(tool_length)
        self.action_mode = _check_choice("action_mode", action_mode, ACTION_MODES)
        self.base_controller_name = base_controller
        self.avoidance_name = avoidance
        self.reference_mode = _check_choice("reference_mode", reference_mode, REFERENCE_MODES)
        self.controller_params = dict(controller_params or {})
        self.self_motion_scale = _check_range("self_motion_scale", self_motion_scale, 0.0, 10.0)
        if payload is None:
            payload = thesis_payload(base_controller)
        self.nominal_payload = validate_payload(payload)
        self.payload_range = self._check_payload_range(payload_range)
        self.nominal_obstacle_centre = _check_vec3("obstacle_centre", obstacle_centre)
        self.obstacle_radius = _check_range("obstacle_radius", obstacle_radius, 1e-3, 1.0)
        if obstacle_radius <= 0:
            raise ValueError(f"obstacle_radius must be > 0 m, got {obstacle_radius!r}")
        self.obstacle_offset_range = (
            None
            if obstacle_offset_range is None
            else np.abs(_check_vec3("obstacle_offset_range", obstacle_offset_range))
        )
        self.mismatch_range = _check_range("mismatch", mismatch, 0.0, 0.5)
        self.control_dt = validate_dt(control_dt, "control_dt")
        if action_repeat is None:
            action_repeat = 1 if self.action_mode == "torque" else 10
        if isinstance(action_repeat, bool) or not isinstance(action_repeat, (int, np.integer)):
            raise ValueError(
                f"action_repeat must be an integer in [1, 1000], got {action_repeat!r}"
            )
        if not 1 <= int(action_repeat) <= 1000:
            raise ValueError(
                f"action_repeat must be an integer in [1, 1000], got {action_repeat!r}"
            )
        self.action_repeat = int(action_repeat)
        self.reward_weights = self._check_reward_weights(reward_weights)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.width = int(_check_range("width", width, 16, 4096))
        self.height = int(_check_range("height", height, 16, 4096))

        self.trajectory = self._load_trajectory(trajectory)
        self.ik_branch = ik_branch
        self._check_obstacle_placement(self.nominal_obstacle_centre, "obstacle_centre")

        m = task_dim(self.task)
        self.observation_layout = ObservationLayout(m)
        self._slices = self.observation_layout.slices()
        self._err_scale, self._err_rate_scale = _error_scales(self.task)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=(self.observation_layout.size,), dtype=np.float64
        )
        self.action_space = spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)

        self._plant: Plant = make_plant(
            self.plant_name,
            dt=self.control_dt,
            payload=self.nominal_payload,
            tool_length=self.tool_length,
        )
        self._stack = None
        if self.action_mode == "self_motion":
            self._stack = self._build_stack()
        self._q0 = self._start_configuration()
        # per-episode scenario
        self.obstacle = Obstacle(self.nominal_obstacle_centre, self.obstacle_radius)
        self.payload = self.nominal_payload
        self.mismatch: dict[str, float] = {"mass": 1.0, "friction": 1.0, "payload": 1.0}
        self._renderer: Any = None
        self._viewer: Any = None
        self._render_model: Any = None
        self._render_data: Any = None
        self._needs_reset = True
        self._t = 0.0
        self._tau_prev = np.zeros(6)
        self._last: dict[str, Any] = {}

    # ------------------------------------------------------------------ validation
    @staticmethod
    def _check_payload_range(value: Any) -> tuple[float, float] | None:
        if value is None:
            return None
        try:
            low, high = (float(v) for v in value)
        except (TypeError, ValueError):
            raise ValueError(
                f"payload_range must be (low, high) in newtons, got {value!r}"
            ) from None
        validate_payload(low)
        validate_payload(high)
        if low > high:
            raise ValueError(f"payload_range must have low <= high, got {value!r}")
        return (low, high)

    @staticmethod
    def _check_reward_weights(value: Mapping[str, float] | None) -> dict[str, float]:
        weights = dict(DEFAULT_REWARD_WEIGHTS)
        if value is None:
            return weights
        for key, w in dict(value).items():
            if key not in DEFAULT_REWARD_WEIGHTS:
                raise ValueError(
                    f"reward_weights has unknown key {key!r}; allowed: {sorted(DEFAULT_REWARD_WEIGHTS)}"
                )
            weights[key] = _check_range(f"reward_weights[{key!r}]", w, 0.0, 1.0e6)
        return weights

    def _load_trajectory(self, trajectory: str | Path | Trajectory | None) -> Trajectory:
        if trajectory is None:
            return thesis_trajectory()
        if isinstance(trajectory, Trajectory):
            return trajectory
        if isinstance(trajectory, (str, Path)):
            return load_trajectory(trajectory)
        raise ValueError(
            f"trajectory must be None, a path to a trajectory JSON file or a Trajectory, got {trajectory!r}"
        )

    def _check_obstacle_placement(self, centre: NDArray[np.float64], name: str) -> None:
        """Reject an obstacle inside the robot's base column or touching the start posture."""
        radial = float(np.hypot(centre[0], centre[1]))
        base_column_radius = 0.2  # m, pedestal and link-1 casting around axis 1
        if radial < base_column_radius + self.obstacle_radius and centre[2] < 0.3:
            raise ValueError(
                f"{name} {centre.tolist()} puts the obstacle inside the robot base "
                f"(within {base_column_radius + self.obstacle_radius:.2f} m of axis 1 below the shoulder)"
            )

    # ------------------------------------------------------------------ construction
    def _build_stack(self) -> Any:
        from baselines import make_stack  # lazy: keeps gym.make light in torque mode

        return make_stack(
            self.base_controller_name,
            avoidance=self.avoidance_name,
            task=self.task,
            tool_length=self.tool_length,
            trajectory=self.trajectory,
            payload=self.nominal_payload,
            obstacle=Obstacle(self.nominal_obstacle_centre, self.obstacle_radius),
            reference_mode=self.reference_mode,
            ik_branch=self.ik_branch,
            **self.controller_params,
        )

    def _start_configuration(self) -> NDArray[np.float64]:
        """Analytic IK of the trajectory's first pose on the chosen branch (rad)."""
        return start_configuration(self.trajectory, self.tool_length, self.ik_branch)

    # ------------------------------------------------------------------ gym API
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float64], dict[str, Any]]:
        super().reset(seed=seed)
        options = dict(options or {})
        allowed = {"obstacle_centre", "payload", "mismatch"}
        unknown = set(options) - allowed
        if unknown:
            raise ValueError(
                f"reset options has unknown keys {sorted(unknown)}; allowed: {sorted(allowed)}"
            )
        rng = self.np_random
        # obstacle
        centre = self.nominal_obstacle_centre.copy()
        if self.obstacle_offset_range is not None:
            centre = centre + rng.uniform(-self.obstacle_offset_range, self.obstacle_offset_range)
        if "obstacle_centre" in options:
            centre = _check_vec3("options['obstacle_centre']", options["obstacle_centre"])
            self._check_obstacle_placement(centre, "options['obstacle_centre']")
        self.obstacle = Obstacle(centre, self.obstacle_radius)
        # payload (known to the controller: the nominal payload of the episode)
        payload = self.nominal_payload
        if self.payload_range is not None:
            payload = float(rng.uniform(*self.payload_range))
        if "payload" in options:
            payload = validate_payload(options["payload"])
        self.payload = payload
        # plant-vs-model mismatch (unknown to the controller)
        r = self.mismatch_range
        mismatch = {"mass": 1.0, "friction": 1.0, "payload": 1.0}
        if r > 0:
            mismatch = {
                k: float(rng.uniform(1 - r, 1 + r)) for k in ("mass", "friction", "payload")
            }
        if "mismatch" in options:
            given = options["mismatch"]
            if not isinstance(given, Mapping) or set(given) - set(mismatch):
                raise ValueError(
                    f"options['mismatch'] must be a dict with keys in {sorted(mismatch)}, got {given!r}"
                )
            for k, v in given.items():
                mismatch[k] = _check_range(f"options['mismatch'][{k!r}]", v, 0.1, 10.0)
        self.mismatch = mismatch
        self._plant.set_mismatch(mass_scale=mismatch["mass"], friction_scale=mismatch["friction"])
        self._plant.payload = payload * mismatch["payload"]
        if hasattr(self._plant, "set_obstacle"):
            self._plant.set_obstacle(centre, self.obstacle_radius)

        self._plant.reset(self._q0, np.zeros(6))
        if self._stack is not None:
            self._stack.set_scenario(obstacle=self.obstacle, payload=payload)
            self._stack.reset(self._q0)
        self._t = 0.0
        self._tau_prev = np.zeros(6)
        self._needs_reset = False
        measure = self._measure(self._plant.q, self._plant.qd, 0.0)
        self._last = measure
        obs = self._observation(measure)
        info = self._info(
            measure,
            tau=np.zeros(6),
            tau_cmd=np.zeros(6),
            terms={k: 0.0 for k in self.reward_weights},
            cost=0.0,
            termination=None,
            clipped=False,
            extrema=self._empty_extrema(measure),
        )
        return obs, info

    def _check_action(self, action: Any) -> tuple[NDArray[np.float64], bool]:
        arr = np.asarray(action)
        if arr.shape != (6,):
            raise ValueError(f"action must have shape (6,), got shape {arr.shape}")
        if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
            raise ValueError(f"action must be real numbers, got dtype {arr.dtype}")
        arr = arr.astype(np.float64)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"action must be finite, got {arr.tolist()}")
        clipped = bool(np.any(np.abs(arr) > 1.0))
        return np.clip(arr, -1.0, 1.0), clipped

    def step(self, action: Any) -> tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError(
                "Puma560AvoidEnv: call reset() before step() (and after an episode ends)"
            )
        a, clipped = self._check_action(action)
        dt = self.control_dt
        weights = self.reward_weights
        terms = {k: 0.0 for k in weights}
        cost = 0.0
        termination: str | None = None
        extrema = self._empty_extrema(self._last)
        measure = self._last
        tau = np.zeros(6)
        tau_cmd = np.zeros(6)
        n_done = 0
        for _ in range(self.action_repeat):
            q, qd = self._plant.q, self._plant.qd
            if self.action_mode == "torque":
                tau_cmd = a * TORQUE_LIMITS
            else:
                assert self._stack is not None
                z = a * self.self_motion_scale
                out = self._stack.step(self._t, q, qd, dt, extra_self_motion=z)
                tau_cmd = out.tau_cmd
            tau = np.clip(tau_cmd, -TORQUE_LIMITS, TORQUE_LIMITS)
            try:
                self._plant.step(tau)
            except PlantDiverged:
                termination = "diverged"
                n_done += 1
                break
            self._t = self._plant.t
            measure = self._measure(self._plant.q, self._plant.qd, self._t)
            step_terms = self._reward_terms(measure, tau)
            for k, v in step_terms.items():
                terms[k] += v
            if measure["clearance"] < COST_MARGIN:
                cost = 1.0
            self._update_extrema(extrema, measure, tau)
            n_done += 1
            if measure["clearance"] < 0.0:
                termination = "collision"
                break
            if (
                np.linalg.norm(measure["task_error"][:3]) > MAX_POSITION_ERROR
                or np.max(np.abs(measure["task_error"][3:]), initial=0.0) > MAX_ANGLE_ERROR
            ):
                termination = "tracking"
                break
        terms = {k: v / max(n_done, 1) for k, v in terms.items()}
        if termination == "diverged":
            # the state is not trustworthy: a fixed, finite penalty and the last good measure
            terms = {k: 0.0 for k in weights}
            terms["tracking"] = -weights["tracking"] * 100.0
        reward = float(sum(terms.values()))
        self._last = measure
        terminated = termination is not None
        truncated = (not terminated) and self._t >= self.trajectory.duration - 0.5 * dt
        if terminated or truncated:
            self._needs_reset = True
        info = self._info(measure, tau, tau_cmd, terms, cost, termination, clipped, extrema)
        if self.render_mode == "human":
            self.render()
        return self._observation(measure), reward, terminated, truncated, info

    # ------------------------------------------------------------------ measurements
    def _measure(self, q: NDArray[np.float64], qd: NDArray[np.float64], t: float) -> dict[str, Any]:
        fr = frames(q, self.tool_length)
        X = task_coordinates_from_frames(fr, self.task)
        X_d6, Xd_dot6, _ = self.trajectory.sample(t)
        idx = _TASK_INDEX[self.task]
        X_d, Xd_dot = X_d6[idx], Xd_dot6[idx]
        X_dot = task_jacobian_from_frames(fr, self.task) @ qd
        D2, D3 = link_distances(q, self.obstacle, self.tool_length)
        clear = capsule_clearance(q, self.obstacle, tool_length=self.tool_length)
        return {
            "q": q,
            "qd": qd,
            "t": t,
            "X": X,
            "X_d": X_d,
            "task_error": task_error(X_d, X, self.task),
            "task_error_rate": Xd_dot - X_dot,
            "D2": float(D2),
            "D3": float(D3),
            "clearance_links": clear,
            "clearance": float(min(clear.values())),
        }

    def _reward_terms(self, m: dict[str, Any], tau: NDArray[np.float64]) -> dict[str, float]:
        w = self.reward_weights
        e = m["task_error"]
        e_pos = float(np.linalg.norm(e[:3])) / POS_ERROR_SCALE
        e_ang = float(np.linalg.norm(e[3:])) / ANGLE_ERROR_SCALE if e.shape[0] > 3 else 0.0
        effort = float(np.mean((tau / TORQUE_LIMITS) ** 2))
        pen = sum(max(0.0, 1.0 - c / CLEARANCE_MARGIN) ** 2 for c in m["clearance_links"].values())
        return {
            "tracking": -w["tracking"] * (e_pos + e_ang) / 10.0,
            "effort": -w["effort"] * effort,
            "clearance": -w["clearance"] * pen,
        }

    @staticmethod
    def _empty_extrema(m: dict[str, Any]) -> dict[str, Any]:
        return {
            "inner_max_abs_tau": np.zeros(6),
            "inner_max_abs_task_error": np.zeros_like(m["task_error"]),
            "inner_min_D2": np.inf,
            "inner_min_D3": np.inf,
            "inner_min_clearance": np.inf,
            "inner_abs_dtau_sum": np.zeros(6),
            "inner_steps": 0,
        }

    def _update_extrema(
        self, ex: dict[str, Any], m: dict[str, Any], tau: NDArray[np.float64]
    ) -> None:
        np.maximum(ex["inner_max_abs_tau"], np.abs(tau), out=ex["inner_max_abs_tau"])
        np.maximum(
            ex["inner_max_abs_task_error"],
            np.abs(m["task_error"]),
            out=ex["inner_max_abs_task_error"],
        )
        ex["inner_min_D2"] = min(ex["inner_min_D2"], m["D2"])
        ex["inner_min_D3"] = min(ex["inner_min_D3"], m["D3"])
        ex["inner_min_clearance"] = min(ex["inner_min_clearance"], m["clearance"])
        ex["inner_abs_dtau_sum"] += np.abs(tau - self._tau_prev)
        self._tau_prev = tau.copy()
        ex["inner_steps"] += 1

    def _observation(self, m: dict[str, Any]) -> NDArray[np.float64]:
        s = self._slices
        obs = np.empty(self.observation_layout.size)
        obs[s["q"]] = m["q"] / Q_SCALE
        obs[s["qd"]] = m["qd"] / QD_SCALE
        obs[s["task_error"]] = m["task_error"] / self._err_scale
        obs[s["task_error_rate"]] = m["task_error_rate"] / self._err_rate_scale
        desired = m["X_d"].copy()
        desired[:3] /= POSITION_SCALE
        desired[3:] /= ANGLE_SCALE
        obs[s["task_desired"]] = desired
        obs[s["obstacle_centre"]] = self.obstacle.centre / POSITION_SCALE
        obs[s["distances"]] = np.array([m["D2"], m["D3"]]) / DISTANCE_SCALE
        obs[s["clearance"]] = (
            np.array([m["clearance_links"][2], m["clearance_links"][3]]) / DISTANCE_SCALE
        )
        obs[s["phase"]] = m["t"] / self.trajectory.duration
        obs[s["payload"]] = self.payload / PAYLOAD_SCALE
        return obs

    def decode_observation(self, obs: NDArray[np.float64]) -> dict[str, Any]:
        """Invert the observation scaling for the blocks a controller needs."""
        return decode_observation(obs, self.task, self.trajectory.duration)

    def _info(
        self,
        m: dict[str, Any],
        tau: NDArray[np.float64],
        tau_cmd: NDArray[np.float64],
        terms: dict[str, float],
        cost: float,
        termination: str | None,
        clipped: bool,
        extrema: dict[str, Any],
    ) -> dict[str, Any]:
        warnings = self._plant.warnings() if hasattr(self._plant, "warnings") else {}
        info = {
            "q": m["q"].copy(),
            "qd": m["qd"].copy(),
            "tau": np.asarray(tau, dtype=np.float64).copy(),
            "tau_cmd": np.asarray(tau_cmd, dtype=np.float64).copy(),
            "task_error": m["task_error"].copy(),
            "D2": m["D2"],
            "D3": m["D3"],
            "clearance": m["clearance"],
            "clearance_links": dict(m["clearance_links"]),
            "cost": cost,
            "t": m["t"],
            "reward_terms": dict(terms),
            "termination": termination,
            "diverged": termination == "diverged",
            "action_clipped": clipped,
            "saturated": np.abs(np.asarray(tau)) >= TORQUE_LIMITS - 1e-12,
            "mismatch": dict(self.mismatch),
            "payload": self.payload,
            "obstacle_centre": self.obstacle.centre.copy(),
            "mujoco_warnings": warnings,
        }
        info.update({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in extrema.items()})
        return info

    # ------------------------------------------------------------------ rendering
    @property
    def model(self) -> Any:
        """The MuJoCo ``MjModel`` (MuJoCo plant only), as in Gymnasium's MuJoCo envs."""
        if self.plant_name != "mujoco":
            raise AttributeError("model exists only with plant='mujoco'")
        return self._plant.model  # type: ignore[attr-defined]

    @property
    def data(self) -> Any:
        """The MuJoCo ``MjData`` (MuJoCo plant only)."""
        if self.plant_name != "mujoco":
            raise AttributeError("data exists only with plant='mujoco'")
        return self._plant.data  # type: ignore[attr-defined]

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass render_mode='rgb_array'.")
            return None
        from puma_gym.envs.rendering import SceneRenderer

        if self._renderer is None:
            self._renderer = SceneRenderer(
                self.trajectory,
                self.tool_length,
                self.width,
                self.height,
                human=self.render_mode == "human",
            )
        return self._renderer.render(self._plant.q, self.obstacle)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


_TASK_INDEX: dict[str, list[int]] = {
    "thesis": [0, 1, 2, 3, 4],
    "vertical_free": [0, 1, 2, 4, 5],
    "position": [0, 1, 2],
}
"""Which of the trajectory's (x, y, z, alpha, beta, gamma) each task tracks."""


def decode_observation(obs: NDArray[np.float64], task: str, duration: float) -> dict[str, Any]:
    """Joint state (rad, rad/s), time (s), obstacle centre (m) and nominal payload (N) from
    an observation of a ``task`` env whose trajectory lasts ``duration`` seconds."""
    obs = np.asarray(obs, dtype=np.float64)
    layout = ObservationLayout(task_dim(task))
    if obs.shape != (layout.size,):
        raise ValueError(
            f"observation must have shape ({layout.size},) for task {task!r}, got {obs.shape}"
        )
    s = layout.slices()
    return {
        "q": obs[s["q"]] * Q_SCALE,
        "qd": obs[s["qd"]] * QD_SCALE,
        "t": float(obs[s["phase"]][0]) * duration,
        "obstacle_centre": obs[s["obstacle_centre"]] * POSITION_SCALE,
        "payload": float(obs[s["payload"]][0]) * PAYLOAD_SCALE,
    }


def start_configuration(
    trajectory: Trajectory, tool_length: float, branch: Any = None
) -> NDArray[np.float64]:
    """Joint angles (rad) placing the tool on the trajectory's first pose (x, y, z, ZYZ
    angles), by analytic IK on ``branch`` (default: the trajectory's ``ik_branch``)."""
    X0 = trajectory.sample(0.0)[0]
    T = np.eye(4)
    T[:3, :3] = euler_to_rotation(X0[3], X0[4], X0[5])
    T[:3, 3] = X0[:3]
    if branch is None:
        branch = trajectory.ik_branch or IKBranch()
    return ik_pose(T, tool_length, IKBranch.coerce(branch))


_ENV_PARAMETERS = [p for p in inspect.signature(Puma560AvoidEnv.__init__).parameters if p != "self"]


def make_env(**kwargs: Any) -> Puma560AvoidEnv:
    """Entry point of ``Puma560Avoid-v0``: rejects unknown keywords with a suggestion."""
    for key in kwargs:
        if key not in _ENV_PARAMETERS:
            close = difflib.get_close_matches(key, _ENV_PARAMETERS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(
                f"Puma560Avoid-v0 got an unknown keyword argument {key!r}{hint}; "
                f"allowed: {_ENV_PARAMETERS}"
            )
    return Puma560AvoidEnv(**kwargs)
