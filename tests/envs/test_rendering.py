"""Offscreen rendering: a non-blank frame showing the arm, the obstacle and the path."""

from __future__ import annotations

import pickle
import re
from pathlib import Path

import numpy as np
import pytest

from puma_gym.envs import rendering
from puma_gym.task.trajectory import thesis_trajectory
from tests.envs._helpers import make

W, H = 320, 240


def _scene_obstacle_rgb() -> np.ndarray:
    """The obstacle material's RGB in scene.xml (the test follows the asset)."""
    text = Path(rendering.scene_path()).read_text()
    m = re.search(r'<material name="obstacle" rgba="([^"]+)"', text)
    assert m, "scene.xml has no obstacle material"
    return np.array([float(v) for v in m.group(1).split()[:3]])


def obstacle_pixels(frame: np.ndarray) -> int:
    """Pixels of the obstacle's hue: red well above green and blue (nothing else is red)."""
    rgb = _scene_obstacle_rgb()
    assert rgb[0] > rgb[1] + 0.4 and rgb[0] > rgb[2] + 0.4  # the criterion fits the asset
    f = frame.astype(np.int32)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    return int(np.sum((r > g + 50) & (r > b + 50)))


def path_pixels(frame: np.ndarray) -> int:
    f = frame.astype(np.int32)
    r, g, b = f[..., 0], f[..., 1], f[..., 2]
    return int(np.sum((g > r + 60) & (g > b + 60)))


@pytest.fixture(scope="module")
def frames() -> dict[str, np.ndarray]:
    env = make(render_mode="rgb_array", width=W, height=H, trajectory=None, plant="analytic")
    env.reset(seed=0)
    out = {"start": env.render()}
    env.reset(seed=0, options={"obstacle_centre": [2.5, 2.5, -0.4]})  # out of the frame
    out["no_obstacle"] = env.render()
    env.close()
    return out


def test_frame_is_an_rgb_image_and_not_blank(frames: dict[str, np.ndarray]) -> None:
    f = frames["start"]
    assert f.shape == (H, W, 3) and f.dtype == np.uint8
    assert f.std() > 20.0  # not a flat colour
    assert len(np.unique(f.reshape(-1, 3), axis=0)) > 500


def test_frame_shows_the_obstacle_and_the_path(frames: dict[str, np.ndarray]) -> None:
    with_obstacle = obstacle_pixels(frames["start"])
    assert with_obstacle > 0.003 * W * H  # the sphere covers ~1% of the frame
    assert obstacle_pixels(frames["no_obstacle"]) < 0.1 * with_obstacle
    assert path_pixels(frames["start"]) > 100


def test_render_without_mode_warns_and_returns_none() -> None:
    env = make(plant="analytic")
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert env.render() is None


def test_render_survives_close_and_pickling() -> None:
    env = make(render_mode="rgb_array", width=64, height=48, plant="analytic")
    env.reset(seed=0)
    first = env.render()
    clone = pickle.loads(pickle.dumps(env))  # the renderer (GL context) is not pickled
    assert clone.unwrapped._renderer is None
    np.testing.assert_array_equal(clone.render(), first)
    env.close()
    env.close()  # idempotent
    assert env.render().shape == (48, 64, 3)  # a new renderer after close
    env.close()
    clone.close()


def test_human_mode_needs_a_display(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rendering, "display_available", lambda: False)
    with pytest.raises(ValueError, match="render_mode='human' needs a display"):
        make(render_mode="human")
    env = make(plant="analytic")
    assert env.metadata["render_modes"] == ["rgb_array"]
    assert env.metadata["render_fps"] == 1000  # 1 ms steps, action_repeat 1
    sm = make("Puma560AvoidSelfMotion-v0", plant="analytic")
    assert sm.metadata["render_fps"] == 100


def test_scene_renderer_marks_the_desired_point() -> None:
    traj = thesis_trajectory()
    from puma_gym.envs.puma560_avoid import start_configuration
    from puma_gym.task.obstacle import Obstacle

    r = rendering.SceneRenderer(traj, 0.05625, W, H)
    q0 = start_configuration(traj, 0.05625)
    plain = r.render(q0, Obstacle())
    marked = r.render(q0, Obstacle(), t=0.5 * traj.duration)  # a target away from the tool
    r.close()
    f = marked.astype(np.int32)
    yellow = (f[..., 0] > 180) & (f[..., 1] > 150) & (f[..., 2] < 90)
    assert yellow.sum() > yellow.size * 1e-4
    assert not np.array_equal(plain, marked)


@pytest.mark.skipif(not rendering.display_available(), reason="needs a display (e.g. xvfb-run)")
def test_human_mode_opens_and_closes_the_viewer() -> None:
    env = make("Puma560AvoidSelfMotion-v0", render_mode="human", plant="analytic")
    env.reset(seed=0)
    for _ in range(3):
        assert env.step(np.zeros(6, dtype=np.float32))[2] is False
    viewer = env.unwrapped._renderer._viewer
    assert viewer is not None and viewer.is_running()
    assert env.render() is None
    env.close()
    assert env.unwrapped._renderer is None
