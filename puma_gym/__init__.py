"""puma-gym: learning and control benchmark on the PUMA 560 (Gymnasium + MuJoCo).

Importing the package registers the environment ids listed in :data:`ENV_IDS`; it imports
neither torch nor a simulator until an environment is made.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

__version__ = "0.1.0"

SELF_MOTION_INTERFACE: dict[str, Any] = {
    "action_mode": "self_motion",
    "base_controller": "smc_mdi1",
    "avoidance": "none",
    "reference_mode": "clik",
    "self_motion_scale": 0.5,  # rad/s per unit action
    "self_motion_hold": "first_order",  # the input is ramped between actions
    "action_repeat": 40,  # 25 Hz decisions of a 1 kHz controller
}
"""The residual agents' interface (issue 17 item 4): the defaults of the self-motion ids, so
that an out-of-the-box SB3 / CleanRL / rl_zoo3 run solves the problem the leaderboard
evaluates. ``agents.residual.AGENT_ENV_DEFAULTS`` is derived from it (the core imports
nothing from ``agents``)."""

SELF_MOTION_CLEARANCE_MARGIN = 0.25
"""m: the self-motion ids' env reward penalises clearances below this (the torque id keeps
the module default, 0.10 m): the base controller passes the thesis obstacle at 13 cm, where a
0.10 m margin gives no avoidance signal at all. Equal to the agents' training reward's
``clearance_margin`` (tests/agents)."""

_VARIANTS: dict[str, dict[str, Any]] = {
    # The thesis scenario, joint-torque actions (a controller or an RL agent drives the arm).
    "Puma560Avoid-v0": {},
    # The thesis scenario, actions = null-space input of a thesis controller (residual RL).
    "Puma560AvoidSelfMotion-v0": {
        **SELF_MOTION_INTERFACE, "clearance_margin": SELF_MOTION_CLEARANCE_MARGIN,
    },
    # A task whose self-motion reaches links 2-3 (position-only task), residual RL.
    "Puma560AvoidRedundant-v0": {
        **SELF_MOTION_INTERFACE, "clearance_margin": SELF_MOTION_CLEARANCE_MARGIN,
        "task": "position",
    },
}

ENV_IDS: tuple[str, ...] = tuple(_VARIANTS)
"""Every registered environment id (tests iterate over these)."""

_EPISODE_INNER_STEPS = 8000
"""Inner steps of a default episode: the thesis trajectory's 8 s at control_dt = 1 ms."""


def _horizon(kwargs: dict[str, Any]) -> int:
    """Env steps of a default episode of an id with registered ``kwargs``: the inner steps
    over its action repeat (1 in torque mode); the env truncates there itself, so the
    TimeLimit that ``max_episode_steps`` adds never ends an episode earlier (tested)."""
    repeat = kwargs.get("action_repeat", 1 if kwargs.get("action_mode", "torque") == "torque" else 10)
    return _EPISODE_INNER_STEPS // int(repeat)


class _VectorEntryPoint:
    """``gym.make_vec``'s entry point of one registered id:
    :func:`puma_gym.envs.batched.make_vector_env` bound to the id (its errors name the id;
    ``make_vec`` does not pass it), imported when called so the package import stays light.
    Registered by name (``"puma_gym:<attribute>"``), so the spec stays JSON-serialisable."""

    def __init__(self, env_id: str) -> None:
        self.env_id = env_id

    def __call__(self, num_envs: int = 1, **kwargs: Any) -> gym.vector.VectorEnv:
        from puma_gym.envs.batched import make_vector_env

        return make_vector_env(self.env_id, num_envs, **kwargs)

    def __repr__(self) -> str:
        return f"_VectorEntryPoint({self.env_id!r})"


for _env_id, _kwargs in _VARIANTS.items():
    # gym.make_vec(id, num_envs=N, **kwargs): N envs with gym.make(id, **kwargs)'s episodes
    # (batched compiled kernel for plant="analytic" where it applies; see make_vector_env)
    _vector_name = "_make_vec_" + _env_id.replace("-", "_")
    globals()[_vector_name] = _VectorEntryPoint(_env_id)
    if _env_id not in gym.registry:
        gym.register(
            id=_env_id,
            entry_point="puma_gym.envs.puma560_avoid:make_env",
            vector_entry_point=f"puma_gym:{_vector_name}",
            kwargs=_kwargs,
            max_episode_steps=_horizon(_kwargs),
            # gymnasium 1.4's PassiveEnvChecker marks its first reset as checked before the
            # env runs it: after a refused first reset (a bad option) every step raises
            # TypeError. Every id passes gymnasium's check_env in the tests instead.
            disable_env_checker=True,
        )

__all__ = ["ENV_IDS", "SELF_MOTION_INTERFACE", "SELF_MOTION_CLEARANCE_MARGIN", "__version__"]
