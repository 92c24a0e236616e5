"""Videos that play in real time: Gymnasium's ``RecordVideo`` capturing every k-th step.

Gymnasium's :class:`gymnasium.wrappers.RecordVideo` renders a frame after every ``step``
and writes the clip at ``metadata["render_fps"]``. A torque-mode env steps at 1 kHz: a
frame per step costs minutes per episode and gives a 1000-fps clip. This wrapper renders
the reset frame and every ``render_every``-th step of each episode (the env's own
``render_every`` by default, which also sets its ``render_fps``), so an 8 s episode at
1 kHz is 401 frames written at 50 fps: an 8 s clip.

Example::

    import gymnasium as gym
    import puma_gym
    from puma_gym.envs.video import RecordVideo

    env = RecordVideo(gym.make("Puma560Avoid-v0", render_mode="rgb_array"), "videos")

Needs ``moviepy`` (Gymnasium's ``other`` extra), as Gymnasium's wrapper does.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, SupportsFloat

import gymnasium as gym
from gymnasium.wrappers import RecordVideo as _GymRecordVideo

from puma_gym.envs.rendering import default_render_every

__all__ = ["RecordVideo"]


class RecordVideo(_GymRecordVideo):
    """:class:`gymnasium.wrappers.RecordVideo` that keeps the reset and every k-th step.

    Args:
        env: an env with ``render_mode="rgb_array"``.
        video_folder, episode_trigger, step_trigger, name_prefix, disable_logger: as in
            Gymnasium's wrapper (triggers count every step, recorded or not).
        video_length: frames per clip (0: whole episodes), as in Gymnasium's wrapper.
        render_every: env steps per frame, an integer in [1, 10000]; ``None``: the
            unwrapped env's ``render_every`` attribute if it has one, else 1.
        fps: frame rate of the clip; ``None``: ``metadata["render_fps"]`` of an env whose
            ``render_every`` is used, else the env-step rate ``render_fps`` / render_every.
    """

    def __init__(
        self,
        env: gym.Env[Any, Any],
        video_folder: str,
        episode_trigger: Callable[[int], bool] | None = None,
        step_trigger: Callable[[int], bool] | None = None,
        video_length: int = 0,
        name_prefix: str = "rl-video",
        fps: float | None = None,
        disable_logger: bool = True,
        render_every: int | None = None,
    ) -> None:
        env_every = getattr(env.unwrapped, "render_every", None)
        if render_every is None:
            render_every = env_every if env_every is not None else 1
        self.render_every = default_render_every(1.0, render_every)  # validates
        if fps is None:
            # the env's render_fps is per its own render_every steps: rescale to ours
            fps = env.metadata.get("render_fps", 30) * (env_every or 1) / self.render_every
        super().__init__(
            env,
            video_folder,
            episode_trigger=episode_trigger,
            step_trigger=step_trigger,
            video_length=video_length,
            name_prefix=name_prefix,
            fps=fps,  # type: ignore[arg-type]  # moviepy takes a float
            disable_logger=disable_logger,
        )
        self._steps_since_reset = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        self._steps_since_reset = 0
        return super().reset(seed=seed, options=options)

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        self._steps_since_reset += 1
        return super().step(action)

    def _capture_frame(self) -> None:
        # Gymnasium's wrapper calls this after the reset and after every step while recording
        if self._steps_since_reset % self.render_every == 0:
            super()._capture_frame()
