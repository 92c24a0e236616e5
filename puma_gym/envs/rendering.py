"""Offscreen (and on-screen) rendering of the arm, the obstacle and the desired path.

Rendering uses its own ``MjModel``/``MjData`` built from ``assets/scene.xml``, posed by
kinematics only (``mj_kinematics``), so it works the same whichever plant simulates the
arm and never perturbs a MuJoCo plant's state. Headless: set ``MUJOCO_GL=egl`` (the
Makefile does) or ``osmesa``.
"""

from __future__ import annotations

import os
from importlib import resources
from typing import Any

import numpy as np
from numpy.typing import NDArray

from puma_gym.task.obstacle import Obstacle
from puma_gym.task.trajectory import Trajectory

__all__ = ["SceneRenderer", "scene_path"]

CAMERA = "overview"
"""Name of the scene camera that frames the arm, the obstacle and the path."""
PATH_POINTS = 60
"""Number of small spheres drawn along the desired tool path."""
PATH_RGBA = np.array([0.1, 0.8, 0.2, 0.9], dtype=np.float32)
PATH_DOT_RADIUS = 0.008  # m


def scene_path() -> str:
    """Filesystem path of the packaged ``scene.xml``."""
    return str(resources.files("puma_gym.assets").joinpath("scene.xml"))


class SceneRenderer:
    """Renders frames of the PUMA scene at a joint configuration."""

    def __init__(
        self,
        trajectory: Trajectory,
        tool_length: float,
        width: int,
        height: int,
        human: bool = False,
    ) -> None:
        if not human:
            os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        self._mj = mujoco
        self.model = mujoco.MjModel.from_xml_path(scene_path())
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
        self.data = mujoco.MjData(self.model)
        self.width, self.height = width, height
        self.human = human
        self._renderer: Any = None
        self._viewer: Any = None
        times = np.linspace(0.0, trajectory.duration, PATH_POINTS)
        self._path = np.array([trajectory.sample(float(t))[0][:3] for t in times])
        self._obstacle_mocap = int(self.model.body("obstacle_body").mocapid[0])
        self._obstacle_geom = self.model.geom("obstacle").id

    def _pose(self, q: NDArray[np.float64], obstacle: Obstacle) -> None:
        mj = self._mj
        self.data.qpos[:6] = q
        self.data.mocap_pos[self._obstacle_mocap] = obstacle.centre
        self.model.geom_size[self._obstacle_geom, 0] = obstacle.radius
        mj.mj_kinematics(self.model, self.data)

    def _add_path(self, scene: Any) -> None:
        mj = self._mj
        for p in self._path:
            if scene.ngeom >= scene.maxgeom:
                break
            mj.mjv_initGeom(
                scene.geoms[scene.ngeom],
                mj.mjtGeom.mjGEOM_SPHERE,
                np.array([PATH_DOT_RADIUS, 0, 0]),
                p,
                np.eye(3).ravel(),
                PATH_RGBA,
            )
            scene.ngeom += 1

    def render(self, q: NDArray[np.float64], obstacle: Obstacle) -> NDArray[np.uint8] | None:
        """An RGB frame (height, width, 3) uint8, or None in human mode (window updated)."""
        self._pose(q, obstacle)
        if self.human:
            if self._viewer is None:
                import mujoco.viewer

                self._viewer = mujoco.viewer.launch_passive(self.model, self.data)
            with self._viewer.lock():
                self._viewer.user_scn.ngeom = 0
                self._add_path(self._viewer.user_scn)
            self._viewer.sync()
            return None
        if self._renderer is None:
            self._renderer = self._mj.Renderer(self.model, height=self.height, width=self.width)
        self._renderer.update_scene(self.data, camera=CAMERA)
        self._add_path(self._renderer.scene)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
