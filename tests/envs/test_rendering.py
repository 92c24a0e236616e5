"""Offscreen rendering: a non-blank frame showing the arm, the obstacle and the path."""

from __future__ import annotations

import pickle
import re
from pathlib import Path
from typing import Any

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
    # 1 kHz torque steps: a frame every 20th step, 50 fps; 100 Hz self-motion: every 2nd
    assert env.unwrapped.render_every == 20 and env.metadata["render_fps"] == 50
    sm = make("Puma560AvoidSelfMotion-v0", plant="analytic")
    assert sm.unwrapped.render_every == 2 and sm.metadata["render_fps"] == 50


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


# ---------------------------------------------------------------- rates, quality, framing
@pytest.mark.parametrize(
    ("kwargs", "every", "fps"),
    [
        ({}, 20, 50.0),  # torque mode, 1 kHz
        ({"render_every": 1}, 1, 1000.0),  # every step: Gymnasium's RecordVideo as is
        ({"render_every": 8}, 8, 125.0),
        ({"action_repeat": 40}, 1, 25.0),  # 25 Hz steps: every step, at the step rate
        ({"action_repeat": 16}, 2, 31.25),  # 62.5 Hz > 60: every 2nd step
        ({"control_dt": 0.02}, 1, 50.0),
    ],
)
def test_render_fps_is_the_rate_of_every_render_every_th_step(
    kwargs: dict, every: int, fps: float
) -> None:
    env = make(plant="analytic", **kwargs)
    assert env.unwrapped.render_every == every
    step_rate = 1.0 / (env.unwrapped.control_dt * env.unwrapped.action_repeat)
    assert env.metadata["render_fps"] == pytest.approx(step_rate / every, rel=1e-12)
    assert env.metadata["render_fps"] == pytest.approx(fps, rel=1e-12)
    env.close()


def test_default_render_every_caps_the_frame_rate() -> None:
    for rate in (1.0, 25.0, 60.0, 60.0001, 100.0, 333.0, 1000.0, 2000.0, 1e5):
        k = rendering.default_render_every(rate)
        fps = rate / k
        assert k >= 1
        if rate <= rendering.MAX_VIDEO_FPS:
            assert k == 1
        else:  # the smallest stride at or under VIDEO_FPS
            assert fps <= rendering.VIDEO_FPS + 1e-9
            assert rate / (k - 1) > rendering.VIDEO_FPS if k > 1 else True


@pytest.mark.parametrize("bad", [0, -1, 10001, 2.0, True, "20"])
def test_render_every_is_validated(bad: object) -> None:
    with pytest.raises(ValueError, match="render_every must be None or an integer"):
        make(plant="analytic", render_every=bad)


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        ("ugly", "render_quality must be one of"),
        ({"shadow": True}, r"render_quality has unknown keys \['shadow'\]"),
        ({"multisamples": 17}, r"render_quality\['multisamples'\] must be an integer"),
        ({"shadow_size": 100}, r"render_quality\['shadow_size'\] must be an integer"),
        ({"shadows": 1}, r"render_quality\['shadows'\] must be a bool"),
        ({"path": "dots"}, r"render_quality\['path'\] must be 'line' or 'tube'"),
        (3, "render_quality must be a preset name"),
    ],
)
def test_render_quality_is_validated(bad: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        make(plant="analytic", render_quality=bad)


def test_render_quality_reaches_the_gl_settings() -> None:
    """Presets and overrides set the shadow pass, samples, reflections and buffer size."""
    traj = thesis_trajectory()
    from puma_gym.envs.puma560_avoid import start_configuration
    from puma_gym.task.obstacle import Obstacle

    q0 = start_configuration(traj, 0.05625)
    out = {}
    for name, quality in (
        ("fast", "fast"),
        ("pretty", "pretty"),
        ("custom", {"shadows": True, "shadow_size": 512, "multisamples": 2}),
    ):
        r = rendering.SceneRenderer(traj, 0.05625, W, H, quality=quality)
        out[name] = r.render(q0, Obstacle(), t=0.0)
        want = rendering.render_quality(quality)
        assert r.model.vis.quality.offsamples == want.multisamples
        assert r.model.vis.quality.shadowsize == want.shadow_size
        assert (r.model.vis.global_.offwidth, r.model.vis.global_.offheight) == (W, H)
        flags = r._scene.flags
        assert bool(flags[r._mj.mjtRndFlag.mjRND_SHADOW]) is want.shadows
        assert bool(flags[r._mj.mjtRndFlag.mjRND_REFLECTION]) is want.reflections
        r.close()
    assert rendering.render_quality("fast") == rendering.RenderQuality()
    assert rendering.render_quality({"multisamples": 2}).shadows is False  # fast's others
    # each look is a recognisable scene, and the looks differ (shadows, tube, reflections)
    for frame in out.values():
        assert obstacle_pixels(frame) > 0.003 * W * H and path_pixels(frame) > 50
    assert np.abs(out["fast"].astype(int) - out["pretty"].astype(int)).mean() > 1.0
    assert np.abs(out["fast"].astype(int) - out["custom"].astype(int)).mean() > 0.1


def test_default_camera_frames_the_arm() -> None:
    """The arm spans most of the frame's height, arm and obstacle most of its width.

    The arm's pixels are those that change when its geoms are made fully transparent
    (the fast preset has no shadows or reflections, so nothing else changes).
    """
    traj = thesis_trajectory()
    from puma_gym.envs.puma560_avoid import start_configuration
    from puma_gym.task.obstacle import Obstacle

    q0 = start_configuration(traj, 0.05625)
    r = rendering.SceneRenderer(traj, 0.05625, 640, 480)
    scene = r.render(q0, Obstacle())
    model = r.model
    obstacle_body = model.body("obstacle_body").id
    arm = [g for g in range(model.ngeom) if model.geom_bodyid[g] not in (0, obstacle_body)]
    model.geom_rgba[arm, 3] = 0.0
    bare = r.render(q0, Obstacle())
    r.close()
    mask = np.abs(scene.astype(int) - bare.astype(int)).sum(axis=2) > 30
    rows, cols = np.nonzero(mask)
    assert mask.sum() > 0.12 * mask.size  # the arm alone covers over an eighth of the frame
    assert rows.max() - rows.min() > 0.6 * 480  # floor to shoulder: most of the height
    red = np.nonzero(
        (scene[..., 0].astype(int) > scene[..., 1].astype(int) + 50)
        & (scene[..., 0].astype(int) > scene[..., 2].astype(int) + 50)
    )[1]
    assert max(cols.max(), red.max()) - min(cols.min(), red.min()) > 0.6 * 640
    assert rows.min() > 0 and cols.min() > 0 and cols.max() < 639  # not cut off


# ---------------------------------------------------------------- gym.make render modes, video
def test_rgb_array_list_through_gym_make() -> None:
    from gymnasium.wrappers import RenderCollection

    env = make(render_mode="rgb_array_list", plant="analytic", width=64, height=48)
    assert env.render_mode == "rgb_array_list"
    wrapper, found = env, False
    while hasattr(wrapper, "env"):
        found = found or isinstance(wrapper, RenderCollection)
        wrapper = wrapper.env
    assert found and env.unwrapped.render_mode == "rgb_array"
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(6, dtype=np.float32))
    frames = env.render()
    assert isinstance(frames, list) and len(frames) == 4  # the reset and 3 steps
    assert all(f.shape == (48, 64, 3) for f in frames)
    env.close()


def test_human_render_mode_through_gym_make_is_the_env_s_own(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """gym.make passes "human" to the env (its MuJoCo viewer), not to a pygame wrapper."""
    monkeypatch.setattr(rendering, "display_available", lambda: False)
    with pytest.raises(ValueError, match="render_mode='human' needs a display"):
        make(render_mode="human", plant="analytic")


def _clip(folder: Path) -> tuple[int, float]:
    imageio = pytest.importorskip("imageio.v2")
    (clip,) = (folder / "videos").glob("*.mp4")
    reader = imageio.get_reader(str(clip))
    try:
        return reader.count_frames(), float(reader.get_meta_data()["fps"])
    finally:
        reader.close()


def _record_episode(env: Any) -> int:
    """Run one episode under the smc_mdi1 baseline (it tracks the path); its step count."""
    import baselines

    policy = baselines.make("smc_mdi1")
    obs, _ = env.reset(seed=0)
    policy.reset()
    steps, done = 0, False
    while not done:
        obs, _, terminated, truncated, _ = env.step(policy.predict(obs)[0])
        steps, done = steps + 1, terminated or truncated
    env.close()
    return steps


@pytest.mark.parametrize(("render_every", "frames", "fps"), [(None, 11, 50.0), (5, 41, 200.0)])
def test_record_video_keeps_every_render_every_th_step(
    tmp_path: Path, render_every: int | None, frames: int, fps: float
) -> None:
    """A 0.2 s torque episode (200 steps): the reset frame and every k-th step, real time."""
    pytest.importorskip("moviepy")
    from puma_gym.envs.video import RecordVideo

    env = RecordVideo(
        make(render_mode="rgb_array", plant="analytic", width=64, height=48),
        str(tmp_path / "videos"),
        episode_trigger=lambda _: True,
        render_every=render_every,
    )
    written: list[int] = []
    stop = env.stop_recording

    def counting_stop() -> None:
        written.append(len(env.recorded_frames))
        stop()

    env.stop_recording = counting_stop  # type: ignore[method-assign]
    steps = _record_episode(env)
    assert steps == 200
    assert written == [frames] and frames == 1 + steps // (render_every or 20)
    assert frames / fps == pytest.approx(0.2 + 1 / fps)  # real time (+ the reset frame)
    n, clip_fps = _clip(tmp_path)
    assert clip_fps == pytest.approx(fps)
    # moviepy 1.0.3 writes ceil(duration * fps) frames with a float duration: 41 / 200 * 200
    # rounds up to 42 (the last frame repeated); at 50 fps the count is exact
    assert n == frames if fps == 50.0 else frames <= n <= frames + 1


def test_record_video_validates_render_every(tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    from puma_gym.envs.video import RecordVideo

    with pytest.raises(ValueError, match="render_every"):
        RecordVideo(make(render_mode="rgb_array", plant="analytic"), str(tmp_path), render_every=0)


@pytest.mark.slow
def test_an_8_s_torque_episode_records_as_an_8_s_clip_at_50_fps(tmp_path: Path) -> None:
    pytest.importorskip("moviepy")
    from puma_gym.envs.video import RecordVideo

    env = RecordVideo(
        make(render_mode="rgb_array", trajectory=None),
        str(tmp_path / "videos"),
        episode_trigger=lambda _: True,
    )
    assert _record_episode(env) == 8000
    n, fps = _clip(tmp_path)
    assert (n, fps) == (401, 50.0)  # 8.02 s: the reset frame and every 20th of 8000 steps
