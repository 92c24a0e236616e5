"""Residual self-motion agents: task presets, the training reward, zero-initialised policies.

The agent acts in the env's ``"self_motion"`` action mode: a thesis controller
(``base_controller``, default ``smc_mdi1``) tracks the tool task at 1 kHz, and the agent's
action ``a`` in [-1, 1]^6 sets the null-space input ``z = a * self_motion_scale`` (rad/s),
of which only ``(I - J+ J) z`` reaches the joint reference. The residual is initialised to
zero output (residual policy learning, Silver et al. 2018, arXiv:1812.06298): the last layer
of the actor's mean is all zeros, so the deterministic policy is exactly the base
controller at step 0 of training (:func:`zero_init_residual`, checked by
:func:`residual_is_zero`).

Tasks (:data:`TASK_PRESETS`):

* ``"redundant"`` (``Puma560AvoidRedundant-v0``, position-only task, 3 redundant DOF): the
  self-motion moves the wrist centre on a sphere of radius l6 around the tool point, and
  with it the elbow O3 and (through joint 1) O2, so it reaches links 2 and 3 (see
  ``docs/notes/agents_results.md`` for the measured reach). The training variant.
* ``"thesis"`` (``Puma560AvoidSelfMotion-v0``, the thesis's 5-D task): the null space is
  joint 6 alone; the self-motion cannot move links 2-3 (SPEC section 3). Evaluation only.

Training randomisation (:data:`TRAIN_RANDOMISATION`): per episode, an obstacle offset
uniform in +-5 cm per axis around the thesis centre, and a payload uniform in
[150, 315] N (known to the controller and observed), so the agent must read the obstacle
centre and the payload from its observation.

Training reward (:class:`ResidualReward`, a wrapper; evaluation uses the env's ``info``
only). Per env step, from the inner-step extrema the env reports:

* ``clearance = -w_c * max(0, 1 - c / c_margin)^2``, c = ``info["inner_min_clearance"]``
  (m, links 2-3), c_margin = 0.25 m: unlike the env's own term (margin 0.10 m) it keeps
  rewarding clearance beyond 10 cm, where the base controller already is;
* ``tracking = -w_e * log(1 + e / e_ref)``, e = the largest inner-step position error (m),
  e_ref = 0.01 mm: a log so that the transient errors of exploration (0.01-1 mm) do not
  swamp the other terms, while micrometre errors of a smooth self-motion cost little;
* ``torque = -w_tau * sum_j max(0, |tau_j| / limit_j - r0) / (1 - r0)``, r0 = 0.97: 0 below
  97 % of the thesis torque limit (the base controller peaks at 96 % on joint 2 with the
  315 N payload), 1 per joint at the limit;
* ``joint_range = -w_q * sum_j excess_j / 0.1 rad``, excess_j = how far q_j is outside the
  nominal PUMA 560 joint range (``puma_gym.task.trajectory.NOMINAL_JOINT_LIMITS``) shrunk
  by ``joint_margin`` (rad, default 0) at both ends: the env does not enforce joint ranges,
  and a free wrist would otherwise spin past them; a margin starts the penalty before the
  limit (the YAML files use 0.2 rad: without it the first penalty comes only past the
  limit, and training seeds swung between returns of -50 and -800);
* ``action = -w_a * mean(a^2) - w_da * mean((a - a_prev)^2)``: a pull toward the base
  controller and toward smooth self-motion (a jump of the null-space input is an
  unmodelled reference acceleration: the CLIK reference omits d(N z)/dt, and the tracking
  error it causes grows with the jump);
* ``tracking_bound = -w_eb * min(1, max(0, e / e_bound - 1))``, e_bound = 5 mm, e the
  tracking term's error (the norm of the per-axis inner-step maxima): 0 within the bound,
  the full weight at twice it; the acceptance bounds each axis at 5 mm, so this is at least
  as strict (up to sqrt(3) on an error spread over the three axes); the log term alone
  makes a lost tool cheap next to the clearance term (weight 0 by default: the session-3
  agents trained without it);
* ``termination = -w_term`` once, at a terminal state (``info["termination"]``: collision,
  lost tracking, divergence; not at the time limit): every other term is <= 0, so without
  it a collision that ends the episode early would be the cheapest way out of a blocking
  scenario.

torch is imported lazily (only by the functions that touch a model).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import gymnasium as gym
import numpy as np

from puma_gym import SELF_MOTION_INTERFACE
from puma_gym.robot.params import TORQUE_LIMITS

__all__ = [
    "TASK_PRESETS",
    "TaskPreset",
    "TRAIN_RANDOMISATION",
    "RewardConfig",
    "ResidualReward",
    "agent_env_kwargs",
    "make_env",
    "make_vec_env",
    "TRAIN_INFO_KEYS",
    "zero_init_residual",
    "joint_range_excess",
    "residual_is_zero",
    "actor_output_layer",
]


@dataclass(frozen=True)
class TaskPreset:
    """A task variant of the self-motion env: its registered id and task name."""

    name: str
    env_id: str
    task: str
    description: str


TASK_PRESETS: dict[str, TaskPreset] = {
    "redundant": TaskPreset(
        "redundant",
        "Puma560AvoidRedundant-v0",
        "position",
        "position-only tool task (3 redundant DOF): self-motion reaches links 2-3",
    ),
    "thesis": TaskPreset(
        "thesis",
        "Puma560AvoidSelfMotion-v0",
        "thesis",
        "the thesis's 5-D task: the null space is joint 6 alone (cannot move links 2-3)",
    ),
}

AGENT_ENV_DEFAULTS: dict[str, Any] = dict(SELF_MOTION_INTERFACE)
"""The env kwargs that define an agent's interface (they go into the checkpoint's
``config.json`` ``env_kwargs``; the leaderboard adds its scenario kwargs on top): the
registered self-motion ids' defaults, :data:`puma_gym.SELF_MOTION_INTERFACE` (one source;
the hyperparameter files repeat them for rl_zoo3, and a test holds them equal)."""

TRAIN_RANDOMISATION: dict[str, Any] = {
    "obstacle_offset_range": [0.05, 0.05, 0.05],
    "payload_range": [150.0, 315.0],
}
"""Per-episode scenario randomisation of training (m half-widths, N); the evaluation
scenarios (``agents.evaluate.eval_scenarios``) are drawn from the same ranges."""


def agent_env_kwargs(task: str, **overrides: Any) -> dict[str, Any]:
    """The interface kwargs of an agent for preset ``task`` (``TASK_PRESETS``)."""
    preset = _preset(task)
    kw = dict(AGENT_ENV_DEFAULTS)
    kw["task"] = preset.task
    kw.update(overrides)
    return kw


def _preset(task: str) -> TaskPreset:
    if task not in TASK_PRESETS:
        raise ValueError(f"task must be one of {sorted(TASK_PRESETS)}, got {task!r}")
    return TASK_PRESETS[task]


# ------------------------------------------------------------------------------- reward
@dataclass(frozen=True)
class RewardConfig:
    """Weights and references of :class:`ResidualReward` (see the module docstring)."""

    w_clearance: float = 1.0
    clearance_margin: float = 0.25  # m
    w_tracking: float = 0.1
    tracking_ref: float = 1.0e-5  # m (0.01 mm)
    w_torque: float = 1.0
    torque_threshold: float = 0.97  # fraction of the limit
    w_joint_range: float = 1.0
    joint_margin: float = 0.0  # rad
    w_action: float = 0.01
    w_action_rate: float = 0.1
    w_termination: float = 0.0  # once, at a terminal state (collision, tracking, diverged)
    w_tracking_bound: float = 0.0  # per step, beyond the success bound (module docstring)
    tracking_bound: float = 5.0e-3  # m: the success criterion's tool position bound

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v) or v < 0:
                raise ValueError(f"reward {f.name} must be a finite number >= 0, got {v!r}")
        if self.clearance_margin <= 0 or self.tracking_ref <= 0 or self.tracking_bound <= 0:
            raise ValueError("reward clearance_margin, tracking_ref and tracking_bound must be > 0")
        if not 0.0 < self.torque_threshold < 1.0:
            raise ValueError(
                f"reward torque_threshold must be in (0, 1), got {self.torque_threshold!r}"
            )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> RewardConfig:
        data = dict(data or {})
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(
                f"reward config has unknown keys {sorted(unknown)}; allowed: {sorted(known)}"
            )
        return cls(**data)

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


class ResidualReward(gym.Wrapper):
    """Replace the env reward by the residual agent's training reward (module docstring).

    The env's own terms stay in ``info["reward_terms"]``; this wrapper's terms are in
    ``info["train_reward_terms"]`` and the reward is exactly their sum.
    """

    def __init__(self, env: gym.Env, config: RewardConfig | Mapping[str, Any] | None = None):
        super().__init__(env)
        self.config = config if isinstance(config, RewardConfig) else RewardConfig.from_dict(config)
        self._a_prev = np.zeros(6)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        self._a_prev = np.zeros(6)
        return self.env.reset(**kwargs)

    def terms(self, action: Any, info: Mapping[str, Any]) -> dict[str, float]:
        """The reward terms of one env step given its action and ``info``."""
        c = self.config
        a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        clear = float(info.get("inner_min_clearance", info["clearance"]))
        err = np.asarray(info.get("inner_max_abs_task_error", np.abs(info["task_error"])))
        e_pos = float(np.linalg.norm(err[:3]))
        tau = np.asarray(info.get("inner_max_abs_tau", np.abs(info["tau"])), dtype=np.float64)
        over = np.maximum(0.0, tau / TORQUE_LIMITS - c.torque_threshold) / (
            1.0 - c.torque_threshold
        )
        q = np.asarray(info.get("q", np.zeros(6)), dtype=np.float64)
        excess = joint_range_excess(q, c.joint_margin)
        if info.get("termination") == "diverged":
            e_pos = 1.0  # a non-finite state: the largest tracking penalty of the clip below
        return {
            "clearance": -c.w_clearance * max(0.0, 1.0 - clear / c.clearance_margin) ** 2,
            "tracking": -c.w_tracking * float(np.log1p(e_pos / c.tracking_ref)),
            "tracking_bound": -c.w_tracking_bound
            * min(1.0, max(0.0, e_pos / c.tracking_bound - 1.0)),
            "torque": -c.w_torque * float(np.sum(over)),
            "joint_range": -c.w_joint_range * excess / 0.1,
            "action": -c.w_action * float(np.mean(a**2))
            - c.w_action_rate * float(np.mean((a - self._a_prev) ** 2)),
            # every other term is <= 0: without this, ending the episode by a collision
            # would spare the agent the rest of the episode's penalties
            "termination": -c.w_termination if info.get("termination") else 0.0,
        }

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        terms = self.terms(action, info)
        self._a_prev = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        info["train_reward_terms"] = terms
        return obs, float(sum(terms.values())), terminated, truncated, info


def make_env(
    task: str = "redundant",
    plant: str = "mujoco",
    *,
    randomise: bool = True,
    reward: RewardConfig | Mapping[str, Any] | None = None,
    training_reward: bool = True,
    env_overrides: Mapping[str, Any] | None = None,
    episode_s: float | None = None,
) -> gym.Env:
    """The self-motion env of preset ``task`` on ``plant``.

    ``randomise``: per-episode obstacle offset and payload (:data:`TRAIN_RANDOMISATION`);
    ``training_reward``: wrap in :class:`ResidualReward`; ``env_overrides``: extra env
    kwargs (e.g. ``self_motion_scale``); ``episode_s``: truncate episodes at this time (s)
    (training only: the closest approaches of the randomised scenarios happen before 6 s,
    and a truncation is a time limit, bootstrapped by SB3, not a terminal state).
    """
    import puma_gym  # noqa: F401 - registers the env ids
    from puma_gym.envs.puma560_avoid import puma_env

    preset = _preset(task)
    kw = agent_env_kwargs(task, **dict(env_overrides or {}))
    kw.pop("task")  # fixed by the registered id
    kw["plant"] = plant
    if randomise:
        kw.update({k: list(v) for k, v in TRAIN_RANDOMISATION.items()})
    env = gym.make(preset.env_id, **kw)
    if training_reward:
        env = ResidualReward(env, reward)
    if episode_s is not None:
        u = puma_env(env)
        steps = int(round(float(episode_s) / (u.control_dt * u.action_repeat)))
        if steps < 1:
            raise ValueError(f"episode_s must cover at least one env step, got {episode_s!r}")
        env = gym.wrappers.TimeLimit(env, max_episode_steps=steps)
    return env


def joint_range_excess(q: np.ndarray, margin: float = 0.0) -> float:
    """Sum over joints of how far ``q`` (rad) is outside the nominal PUMA 560 ranges (rad),
    each shrunk by ``margin`` (rad) at both ends."""
    return float(joint_range_excess_rows(np.asarray(q)[None], margin)[0])


def joint_range_excess_rows(q: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """:func:`joint_range_excess` of each row of ``q`` (N, 6) rad: (N,) (the same numbers:
    a sum of six terms is the same sum in both layouts)."""
    from puma_gym.task.trajectory import NOMINAL_JOINT_LIMITS

    lo, hi = NOMINAL_JOINT_LIMITS[:, 0] + margin, NOMINAL_JOINT_LIMITS[:, 1] - margin
    return np.sum(np.maximum(0.0, lo - q) + np.maximum(0.0, q - hi), axis=-1)


TRAIN_INFO_KEYS = (
    "q",
    "inner_min_clearance",
    "inner_max_abs_task_error",
    "inner_max_abs_tau",
    "termination",
    "clearance",
    "task_error",
    "tau",
)
"""Info keys the batched training env copies per env (what :class:`ResidualReward` reads)."""


def make_vec_env(
    task: str = "redundant",
    n_envs: int = 32,
    *,
    randomise: bool = True,
    reward: RewardConfig | Mapping[str, Any] | None = None,
    env_overrides: Mapping[str, Any] | None = None,
    scenario_pool: Sequence[Mapping[str, Any]] | None = None,
    gate: Any = None,
) -> Any:
    """``n_envs`` copies of the self-motion env of preset ``task`` on the analytic plant,
    stepped as one batch (:class:`puma_gym.envs.batched_sb3.BatchedSB3VecEnv`), with the
    training reward of :class:`ResidualReward` computed per env from the batched info, and
    SB3's ``VecMonitor``. Needs SB3 (imports torch).

    ``scenario_pool``: reset-option mappings drawn uniformly per episode (the training
    distribution over the tiers, :mod:`agents.train_scenarios`, drawn by :mod:`leaderboard.train_pool`); it replaces
    :data:`TRAIN_RANDOMISATION` (``randomise`` is then ignored). ``gate``: an
    :class:`agents.gate.ProximityGate` or :class:`agents.gate.ForesightGate` the policy's
    actions are multiplied by (per env, from the observation the action answers; a foresight
    gate's prior is added first, :func:`agents.gate.gate_action`), as a gated agent's
    ``predict`` does; the reward's action terms see the gated action, the one the env runs."""
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor

    from agents.gate import gate_action
    from puma_gym.envs.batched_sb3 import BatchedSB3VecEnv

    _preset(task)
    cfg = reward if isinstance(reward, RewardConfig) else RewardConfig.from_dict(reward)
    kw = agent_env_kwargs(task, **dict(env_overrides or {}))
    if scenario_pool is not None:
        kw["scenario_pool"] = [dict(e) for e in scenario_pool]
    elif randomise:
        kw.update({k: tuple(v) for k, v in TRAIN_RANDOMISATION.items()})
    venv = BatchedSB3VecEnv(num_envs=int(n_envs), info_keys=TRAIN_INFO_KEYS, plant="analytic", **kw)

    class VecResidualReward(VecEnvWrapper):
        """:class:`ResidualReward` for a VecEnv (per-env previous actions)."""

        def __init__(self, venv: Any) -> None:
            super().__init__(venv)
            self._scorer = ResidualReward.__new__(ResidualReward)
            self._scorer.config = cfg
            self._a_prev = np.zeros((venv.num_envs, 6))
            self._actions = np.zeros((venv.num_envs, 6))

        def reset(self) -> Any:
            self._a_prev[:] = 0.0
            return self.venv.reset()

        def step_async(self, actions: np.ndarray) -> None:
            self._actions = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
            self.venv.step_async(actions)

        def step_wait(self) -> Any:
            obs, _, dones, infos = self.venv.step_wait()
            rewards = np.empty(self.num_envs, dtype=np.float32)
            for i, info in enumerate(infos):
                self._scorer._a_prev = self._a_prev[i]
                rewards[i] = sum(self._scorer.terms(self._actions[i], info).values())
            self._a_prev = self._actions.copy()
            self._a_prev[np.asarray(dones, dtype=bool)] = 0.0
            return obs, rewards, dones, infos

    class VecGate(VecEnvWrapper):
        """Multiplies each env's action by ``gate`` of the observation it answers."""

        def __init__(self, venv: Any) -> None:
            super().__init__(venv)
            self._obs: Any = None  # the VecEnv's observation batch (VecEnvObs)

        def reset(self) -> Any:
            self._obs = self.venv.reset()
            return self._obs

        def step_async(self, actions: np.ndarray) -> None:
            assert self._obs is not None, "step before reset"
            self.venv.step_async(gate_action(gate, self._obs, actions))

        def step_wait(self) -> Any:
            obs, rewards, dones, infos = self.venv.step_wait()
            self._obs = obs  # SB3 VecEnvs auto-reset: obs is the next episode's first
            return obs, rewards, dones, infos

    wrapped = VecResidualReward(venv)
    return VecMonitor(wrapped if gate is None else VecGate(wrapped))


# ------------------------------------------------------------------------- zero init
def actor_output_layer(model: Any) -> Any:
    """The ``torch.nn.Linear`` producing the action mean of an SB3 SAC/TD3/PPO/A2C model
    (or of its policy)."""
    import torch.nn as nn

    policy = getattr(model, "policy", model)
    if hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC, TD3
        layer = policy.actor.mu
    elif hasattr(policy, "action_net"):  # PPO, A2C
        layer = policy.action_net
    else:
        raise TypeError(f"no actor output layer found on {type(policy).__name__}")
    if isinstance(layer, nn.Sequential):  # gSDE with clip_mean: Linear then Hardtanh
        layer = next(m for m in layer if isinstance(m, nn.Linear))
    if not isinstance(layer, nn.Linear):
        raise TypeError(f"actor output layer is a {type(layer).__name__}, expected Linear")
    return layer


def zero_init_residual(model: Any) -> Any:
    """Zero the weights and bias of the actor's mean layer: the deterministic action is 0
    (SAC: tanh(0) = 0; PPO: mean 0), i.e. exactly the base controller. Returns ``model``.

    For TD3-style targets (``actor_target``) the copy is zeroed too.
    """
    import torch

    with torch.no_grad():
        for owner in (getattr(model, "policy", model),):
            layer = actor_output_layer(owner)
            layer.weight.zero_()
            layer.bias.zero_()
            target = getattr(owner, "actor_target", None)
            if target is not None and hasattr(target, "mu"):
                t_layer = target.mu
                if isinstance(t_layer, torch.nn.Sequential):
                    t_layer = next(m for m in t_layer if isinstance(m, torch.nn.Linear))
                t_layer.weight.zero_()
                t_layer.bias.zero_()
    return model


def residual_is_zero(model: Any, observations: np.ndarray) -> bool:
    """True if the deterministic action is exactly 0 on every row of ``observations``."""
    policy = getattr(model, "policy", model)
    actions, _ = policy.predict(np.asarray(observations), deterministic=True)
    return bool(np.all(np.asarray(actions) == 0.0))
