"""Offscreen (and on-screen) rendering of the arm, the obstacle and the desired path.

Rendering uses its own ``MjModel``/``MjData`` (the packaged ``scene.xml`` with the episode's
tool length, built by :class:`~puma_gym.plant.mujoco_plant.MujocoPlant`), posed by kinematics
only (``mj_kinematics`` + ``mj_camlight``), so it works the same whichever plant simulates the
arm and never perturbs a MuJoCo plant's state.

Offscreen frames (``rgb_array``) use an OpenGL context this module creates itself, chosen by
``MUJOCO_GL`` when the frame is first drawn: ``egl`` (the default when ``MUJOCO_GL`` is unset:
headless GPU or Mesa), ``osmesa`` (software) or ``glfw`` (needs a display). Unlike
``mujoco.Renderer``, this does not depend on ``MUJOCO_GL`` having been set before ``mujoco``
was first imported. The ``human`` mode opens the passive MuJoCo viewer and needs a display.

The scene shows the arm, the obstacle (its ``scene.xml`` material, semi-transparent red), the
desired tool path (green, :data:`PATH_POINTS` segments) and the desired tool point at the
current time (a yellow dot), from the free camera :data:`DEFAULT_CAMERA`.

Quality (:class:`RenderQuality`, presets :data:`RENDER_QUALITIES`): on this project's
machines OpenGL is Mesa's software rasteriser, where shadows (a second pass into a
``shadow_size``-square depth map), multisampling (``multisamples`` samples per pixel), floor
reflections (the scene drawn twice) and a path made of 120 tessellated capsules each cost
more than the rest of the frame. The default ``"fast"`` preset turns them off and draws the
path as a line; ``"pretty"`` is the full look. The offscreen buffer is the frame size.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.task.obstacle import Obstacle
from puma_gym.task.trajectory import Trajectory

__all__ = [
    "DEFAULT_CAMERA",
    "MAX_VIDEO_FPS",
    "PATH_RGBA",
    "RENDER_QUALITIES",
    "TARGET_RGBA",
    "VIDEO_FPS",
    "RenderQuality",
    "SceneRenderer",
    "default_render_every",
    "RENDER_EVERY_BOUNDS",
    "display_available",
    "render_quality",
    "scene_path",
]

DEFAULT_CAMERA: dict[str, Any] = {
    "lookat": (-0.05, -0.25, -0.2),
    "distance": 1.15,
    "azimuth": 100.0,
    "elevation": -25.0,
}
"""Free camera (m, deg; MuJoCo ``mjvCamera`` conventions) framing the arm from the floor to
the shoulder, the obstacle and the desired path of the thesis scenario so that they fill
most of a 4:3 frame; from the side the upper arm swings in, so the path stays in view over
the thesis episode. ``SceneRenderer(camera=...)`` takes another dict (keys of this one) or
the name of a camera of the model (e.g. ``"overview"``)."""

MAX_VIDEO_FPS = 60.0
"""Highest env-step rate (Hz) at which every step is a video frame by default."""
VIDEO_FPS = 50.0
"""Target frame rate (Hz) of videos of faster envs: ``render_every`` is chosen so that
the frame rate is at most this (50 fps at a 1 kHz torque-mode env)."""


@dataclass(frozen=True)
class RenderQuality:
    """What an offscreen frame costs and shows.

    Attributes:
        shadows: lights cast shadows (an extra depth pass per light).
        shadow_size: side (px) of the square shadow map, in [256, 8192]; used with shadows.
        multisamples: samples per pixel of the offscreen buffer (MuJoCo ``offsamples``),
            in [0, 16]; 0 = no anti-aliasing.
        reflections: the floor reflects the arm (the scene is drawn twice).
        path: ``"line"`` (1 px-wide line segments) or ``"tube"`` (5 mm capsules).
    """

    shadows: bool = False
    shadow_size: int = 1024
    multisamples: int = 0
    reflections: bool = False
    path: str = "line"

    def __post_init__(self) -> None:
        for name in ("shadows", "reflections"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(
                    f"render_quality[{name!r}] must be a bool, got {getattr(self, name)!r}"
                )
        for name, low, high in (("shadow_size", 256, 8192), ("multisamples", 0, 16)):
            value = getattr(self, name)
            if (
                isinstance(value, (bool, np.bool_))
                or not isinstance(value, (int, np.integer))
                or not low <= int(value) <= high
            ):
                raise ValueError(
                    f"render_quality[{name!r}] must be an integer in [{low}, {high}], got {value!r}"
                )
        if self.path not in ("line", "tube"):
            raise ValueError(f"render_quality['path'] must be 'line' or 'tube', got {self.path!r}")


RENDER_QUALITIES: dict[str, RenderQuality] = {
    "fast": RenderQuality(),
    "pretty": RenderQuality(
        shadows=True, shadow_size=4096, multisamples=4, reflections=True, path="tube"
    ),
}
"""Presets of ``render_quality``: ``"fast"`` (default; about a ``Reacher-v5`` frame's cost
under software OpenGL) and ``"pretty"`` (shadows, 4x multisampling, reflections, tube)."""


def render_quality(value: str | Mapping[str, Any] | RenderQuality | None) -> RenderQuality:
    """The :class:`RenderQuality` of an env's ``render_quality`` argument.

    ``None`` or ``"fast"``, ``"pretty"``, a :class:`RenderQuality`, or a dict of its fields
    (those not given: the ``"fast"`` preset's). Raises ``ValueError`` naming
    ``render_quality`` and what is allowed.
    """
    if value is None:
        return RENDER_QUALITIES["fast"]
    if isinstance(value, RenderQuality):
        return value
    if isinstance(value, str):
        if value not in RENDER_QUALITIES:
            raise ValueError(
                f"render_quality must be one of {list(RENDER_QUALITIES)} or a dict of "
                f"{[f.name for f in fields(RenderQuality)]}, got {value!r}"
            )
        return RENDER_QUALITIES[value]
    if isinstance(value, Mapping):
        allowed = [f.name for f in fields(RenderQuality)]
        unknown = sorted(set(value) - set(allowed))
        if unknown:
            raise ValueError(f"render_quality has unknown keys {unknown}; allowed: {allowed}")
        return replace(RENDER_QUALITIES["fast"], **dict(value))
    raise ValueError(
        f"render_quality must be a preset name {list(RENDER_QUALITIES)}, a dict or a "
        f"RenderQuality, got {type(value).__name__}"
    )


RENDER_EVERY_BOUNDS = (1, 10000)
"""Allowed ``render_every`` (env steps per video frame)."""


def default_render_every(step_rate: float, render_every: int | None = None) -> int:
    """Env steps per video frame.

    Args:
        step_rate: env steps per simulated second (Hz), 1 / (control_dt * action_repeat).
        render_every: the env's ``render_every`` argument: an integer in [1, 10000], or
            ``None``: 1 if ``step_rate`` is at most :data:`MAX_VIDEO_FPS`, else the smallest
            stride whose frame rate is at most :data:`VIDEO_FPS` (20 at 1 kHz: 50 fps).
    """
    if render_every is None:
        if step_rate <= MAX_VIDEO_FPS:
            return 1
        return int(np.ceil(step_rate / VIDEO_FPS - 1e-9))
    if (
        isinstance(render_every, (bool, np.bool_))
        or not isinstance(render_every, (int, np.integer))
        or not RENDER_EVERY_BOUNDS[0] <= int(render_every) <= RENDER_EVERY_BOUNDS[1]
    ):
        raise ValueError(
            f"render_every must be None or an integer in {list(RENDER_EVERY_BOUNDS)}, got {render_every!r}"
        )
    return int(render_every)


PATH_POINTS = 120
"""Number of segments of the desired tool path tube."""
PATH_RGBA = np.array([0.15, 0.85, 0.25, 1.0], dtype=np.float32)
"""Colour of the desired path."""
PATH_RADIUS = 0.005  # m, "tube" path
PATH_LINE_WIDTH = 3.0  # px, "line" path
TARGET_RGBA = np.array([1.0, 0.85, 0.1, 1.0], dtype=np.float32)
"""Colour of the desired tool point at the current time."""
TARGET_RADIUS = 0.014  # m
_MAX_GEOM = 2000


def scene_path() -> str:
    """Filesystem path of the packaged ``scene.xml``."""
    return str(resources.files("puma_gym.assets").joinpath("scene.xml"))


def display_available() -> bool:
    """True if an on-screen window can be opened (always True off Linux)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _gl_context(width: int, height: int) -> Any:
    """An offscreen OpenGL context for ``MUJOCO_GL`` (egl when unset), made current."""
    backend = os.environ.get("MUJOCO_GL", "").strip().lower() or "egl"
    if backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend in ("glfw", "glx", "enable", "enabled", "on", "true", "1"):
        from mujoco.glfw import GLContext
    elif backend == "egl":
        from mujoco.egl import GLContext
    else:
        raise RuntimeError(
            f"cannot render offscreen with MUJOCO_GL={backend!r}; use egl, osmesa or glfw"
        )
    ctx = GLContext(width, height)
    ctx.make_current()
    return ctx


class SceneRenderer:
    """Renders frames of the PUMA scene at a joint configuration.

    Args:
        trajectory: the desired trajectory (its tool path is drawn).
        tool_length: l6 (m), sets the tool shaft as in the MuJoCo plant.
        width, height: frame size (px).
        human: open the passive MuJoCo viewer instead of rendering offscreen.
        camera: ``None`` (:data:`DEFAULT_CAMERA`), a dict of free-camera settings, or the
            name of a model camera.
        quality: see :func:`render_quality` (default ``"fast"``).
    """

    def __init__(
        self,
        trajectory: Trajectory,
        tool_length: float,
        width: int,
        height: int,
        human: bool = False,
        camera: str | Mapping[str, Any] | None = None,
        quality: str | Mapping[str, Any] | RenderQuality | None = None,
    ) -> None:
        import mujoco

        from puma_gym.plant.mujoco_plant import MujocoPlant

        self._mj = mujoco
        holder = MujocoPlant(tool_length=tool_length)  # the scene, tool shaft set as simulated
        self.model = holder.model
        self.data = holder.data
        self.quality = render_quality(quality)
        # the offscreen buffer is the frame: a larger one costs clears and memory for nothing
        g = self.model.vis.global_
        g.offwidth, g.offheight = int(width), int(height)
        self.model.vis.quality.offsamples = self.quality.multisamples
        self.model.vis.quality.shadowsize = self.quality.shadow_size
        self.width, self.height = int(width), int(height)
        self.human = bool(human)
        self._camera = self._make_camera(camera)
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()
        self._scene: Any = None
        self._context: Any = None
        self._gl: Any = None
        self._viewer: Any = None
        self._viewer_threads: list[threading.Thread] = []
        times = np.linspace(0.0, trajectory.duration, PATH_POINTS + 1)
        self._path = np.asarray(trajectory.sample_many(times)[0][:, :3], dtype=np.float64)
        self._trajectory = trajectory
        self._obstacle_mocap = int(self.model.body("obstacle_body").mocapid[0])
        self._obstacle_geom = self.model.geom("obstacle").id

    # ------------------------------------------------------------------ scene
    def _make_camera(self, camera: str | Mapping[str, Any] | None) -> Any:
        mj = self._mj
        cam = mj.MjvCamera()
        if isinstance(camera, str):
            cam.type = mj.mjtCamera.mjCAMERA_FIXED
            cam.fixedcamid = self.model.camera(camera).id
            return cam
        settings = dict(DEFAULT_CAMERA)
        if camera is not None:
            unknown = set(camera) - set(DEFAULT_CAMERA)
            if unknown:
                raise ValueError(
                    f"camera has unknown keys {sorted(unknown)}; allowed: {sorted(DEFAULT_CAMERA)}"
                )
            settings.update(camera)
        cam.type = mj.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = np.asarray(settings["lookat"], dtype=np.float64)
        cam.distance = float(settings["distance"])
        cam.azimuth = float(settings["azimuth"])
        cam.elevation = float(settings["elevation"])
        return cam

    def _pose(self, q: NDArray[np.float64], obstacle: Obstacle) -> None:
        mj = self._mj
        self.data.qpos[:6] = q
        self.data.mocap_pos[self._obstacle_mocap] = obstacle.centre
        g = self._obstacle_geom
        self.model.geom_size[g, 0] = obstacle.radius
        self.model.geom_rbound[g] = obstacle.radius
        mj.mj_kinematics(self.model, self.data)
        mj.mj_camlight(self.model, self.data)

    def _add_geom(self, scene: Any) -> Any:
        if scene.ngeom >= scene.maxgeom:
            return None
        geom = scene.geoms[scene.ngeom]
        scene.ngeom += 1
        return geom

    def _add_overlays(self, scene: Any, t: float | None) -> None:
        mj = self._mj
        eye = np.eye(3).ravel()
        if self.quality.path == "tube":
            kind, width = mj.mjtGeom.mjGEOM_CAPSULE, PATH_RADIUS
        else:
            kind, width = mj.mjtGeom.mjGEOM_LINE, PATH_LINE_WIDTH
        for a, b in zip(self._path[:-1], self._path[1:], strict=True):
            geom = self._add_geom(scene)
            if geom is None:
                return
            mj.mjv_initGeom(geom, kind, np.zeros(3), np.zeros(3), eye, PATH_RGBA)
            mj.mjv_connector(geom, kind, width, a, b)
        if t is not None:
            p = np.asarray(self._trajectory.sample(float(t))[0][:3], dtype=np.float64)
            geom = self._add_geom(scene)
            if geom is not None:
                size = np.array([TARGET_RADIUS, 0.0, 0.0])
                mj.mjv_initGeom(geom, mj.mjtGeom.mjGEOM_SPHERE, size, p, eye, TARGET_RGBA)

    # ------------------------------------------------------------------ frames
    def render(
        self, q: NDArray[np.float64], obstacle: Obstacle, t: float | None = None
    ) -> NDArray[np.uint8] | None:
        """An RGB frame (height, width, 3) uint8, or None in human mode (window updated).

        ``t`` (s): also mark the desired tool point at that time.
        """
        self._pose(q, obstacle)
        if self.human:
            self._render_human(t)
            return None
        mj = self._mj
        if self._context is None:
            self._gl = _gl_context(self.width, self.height)
            self._context = mj.MjrContext(self.model, mj.mjtFontScale.mjFONTSCALE_150)
            mj.mjr_setBuffer(mj.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
            self._scene = mj.MjvScene(self.model, maxgeom=_MAX_GEOM)
            self._scene.flags[mj.mjtRndFlag.mjRND_SHADOW] = self.quality.shadows
            self._scene.flags[mj.mjtRndFlag.mjRND_REFLECTION] = self.quality.reflections
        else:
            self._gl.make_current()
        scene = self._scene
        mj.mjv_updateScene(
            self.model,
            self.data,
            self._option,
            self._perturb,
            self._camera,
            mj.mjtCatBit.mjCAT_ALL,
            scene,
        )
        self._add_overlays(scene, t)
        viewport = mj.MjrRect(0, 0, self.width, self.height)
        mj.mjr_render(viewport, scene, self._context)
        frame = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mj.mjr_readPixels(frame, None, viewport, self._context)
        return np.ascontiguousarray(frame[::-1])

    def _render_human(self, t: float | None) -> None:
        if self._viewer is None:
            if not display_available():
                raise RuntimeError("render_mode='human' needs a display (DISPLAY is not set)")
            import mujoco.viewer

            before = set(threading.enumerate())
            self._viewer = mujoco.viewer.launch_passive(
                self.model, self.data, show_left_ui=False, show_right_ui=False
            )
            # the passive viewer runs in a daemon thread that must finish tearing down its
            # window before the interpreter exits (else MuJoCo segfaults at exit): close()
            # joins it, and an exit hook closes a viewer the user did not close
            self._viewer_threads = [t for t in threading.enumerate() if t not in before]
            atexit.register(_close_at_exit, weakref.ref(self))
            with self._viewer.lock():
                cam = self._viewer.cam
                cam.type = self._camera.type
                cam.fixedcamid = self._camera.fixedcamid
                cam.lookat[:] = self._camera.lookat
                cam.distance = self._camera.distance
                cam.azimuth = self._camera.azimuth
                cam.elevation = self._camera.elevation
        if not self._viewer.is_running():
            return None
        with self._viewer.lock():
            self._viewer.user_scn.ngeom = 0
            self._add_overlays(self._viewer.user_scn, t)
        self._viewer.sync()
        return None

    def close(self) -> None:
        """Release the OpenGL context and close the viewer (idempotent)."""
        if self._context is not None:
            try:
                self._gl.make_current()
                self._context.free()
            finally:
                self._context = None
                self._scene = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
            for thread in self._viewer_threads:
                thread.join(timeout=5.0)
            self._viewer_threads = []

    def __del__(self) -> None:  # best effort: contexts are process resources
        try:
            self.close()
        except Exception:  # noqa: BLE001 - never raise from a finaliser
            pass


def _close_at_exit(ref: weakref.ref[SceneRenderer]) -> None:
    renderer = ref()
    if renderer is not None:
        renderer.close()
