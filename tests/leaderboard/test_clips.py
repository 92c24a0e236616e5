"""The page's clips (leaderboard/clips.py): rendering, composing, encoding, the manifest.

The default-suite tests run half-second episodes on the MuJoCo plant (``MUJOCO_GL=egl``)
with the built-in references (no model load); the whole set with a shipped learned agent
is ``slow``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from leaderboard import clips

pytest.importorskip("imageio_ffmpeg")

SCENARIO = "blocking-position-01"
OTHER = "reference/repulsive_velocity_self_motion"  # an agent that loads no model


def _decode(path: Path) -> list[np.ndarray]:
    """Frames of a video file through the ffmpeg binary (an independent decoder path)."""
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    return [np.frombuffer(b, np.uint8).reshape(h, w, 3) for b in reader]


def test_rendering_does_not_change_the_episode() -> None:
    """Frames every render_every steps (and the last), the same clearance trace as the
    episode run without rendering, frames that show something."""
    spec = clips._agent(clips.BASE_AGENT)
    scen = clips._tier_scenario(SCENARIO)
    rec = clips.record(spec, scen, 0, max_time=0.5)
    plain = clips.record(spec, scen, 0, max_time=0.5, render=False)
    np.testing.assert_array_equal(rec.clearance, plain.clearance)  # same physics, bitwise
    assert plain.frames == []
    steps = len(rec.t) - 1  # the reset row, then one per env step
    assert rec.step_dt == pytest.approx(0.04)  # action_repeat 40 x 1 ms
    assert rec.render_every == round(1 / (clips.TARGET_FPS * rec.step_dt))
    assert len(rec.frames) == steps // rec.render_every
    assert rec.frame_t == pytest.approx(
        [(k + 1) * rec.render_every * rec.step_dt for k in range(len(rec.frames))]
    )
    w, h = clips.FRAME_SIZE
    assert all(f.shape == (h, w, 3) and f.dtype == np.uint8 for f in rec.frames)
    assert float(np.std(rec.frames[0])) > 10  # not a blank frame
    assert rec.termination is None and rec.summary["min_clearance_m"] > 0


def _rec(agent: str, n: int, every: int = 2, dt: float = 0.04) -> clips.Recording:
    t = np.arange(n * every + 1) * dt
    return clips.Recording(
        agent=agent,
        frames=[np.full((240, 320, 3), 10 * k, np.uint8) for k in range(n)],
        frame_t=[(k + 1) * every * dt for k in range(n)],
        t=t,
        clearance=np.linspace(0.1, -0.01, t.size),
        termination="collision",
        step_dt=dt,
        render_every=every,
    )


def test_compose_aligns_frames_and_holds_the_shorter_episode() -> None:
    short, long = _rec("a", 3), _rec("b", 5)
    frames, fps = clips.compose([short, long])
    assert fps == pytest.approx(12.5) and len(frames) == 5
    assert frames[0].shape == (240 + clips.PLOT_HEIGHT, 640, 3)
    # the left view holds the short episode's last frame (its pixel value 20) from frame 2 on
    for k in (2, 3, 4):
        assert frames[k][200, 100, 0] == 20
    assert frames[4][200, 420, 0] == 40  # the right view: its own last frame
    # the cursor (grey columns) moves right with time
    strip_cols = [
        np.where((f[240:, :, 0] == 90).all(axis=0) & (f[240:, :, 1] == 90).all(axis=0))[0][0]
        for f in frames
    ]
    assert strip_cols == sorted(strip_cols) and strip_cols[0] < strip_cols[-1]
    with pytest.raises(ValueError, match="render_every or step_dt"):
        clips.compose([short, _rec("c", 3, every=3)])


def test_clearance_strip_maps_time_to_columns() -> None:
    img, column = clips.clearance_strip([_rec("a", 3)], 640, 160, 1.0)
    assert img.shape == (160, 640, 3)
    assert 0 < column(0.0) < column(0.5) < column(1.0) < 640
    # linear in t (a data transform): the middle column halfway between the ends
    assert abs(column(0.5) - (column(0.0) + column(1.0)) / 2) <= 1


def test_best_learned_takes_the_headline() -> None:
    agg = pd.DataFrame(
        {
            "agent": ["learned/a", "learned/b", "smc_mdi1/none", "learned/c"],
            "tasks": ["position", "position", "thesis", "thesis"],
            clips.HEADLINE_COLUMN: [0.5, 0.9, 1.0, 0.99],
        }
    )
    assert clips.best_learned(agg) == "learned/b"  # the thesis-task and baseline rows are out
    assert clips.best_learned(agg.iloc[2:3]) is None
    assert clips.best_learned(None) is None
    assert clips.best_learned(agg, headline="missing") is None


def test_render_clips_writes_a_small_clip_and_the_section(tmp_path: Path) -> None:
    man = clips.render_clips(tmp_path, learned=OTHER, scenarios=[SCENARIO], max_time=0.5)
    (entry,) = man["clips"]
    path = tmp_path / entry["file"]
    assert path.is_file() and path.stat().st_size == entry["bytes"] < 1_000_000
    assert path.read_bytes()[:4] == b"\x1a\x45\xdf\xa3"  # the EBML magic of WebM
    frames = _decode(path)
    assert len(frames) == entry["frames"] and frames[0].shape == (400, 640, 3)
    assert [a["name"] for a in entry["agents"]] == [clips.BASE_AGENT, OTHER]
    assert json.loads((tmp_path / "clips" / "clips.json").read_text()) == man
    (section,) = clips.clips_sections(tmp_path)
    (ref,) = section.clips
    assert ref.src == entry["file"] and ref.mime == "video/webm" and ref.width == 640
    # a manifest naming a missing file, or a file outside clips/, is said on the page
    path.unlink()
    (section,) = clips.clips_sections(tmp_path)
    assert section.clips == [] and "Missing clip files" in section.text
    doc = dict(man, clips=[dict(entry, file="../../etc/passwd")])
    (tmp_path / "clips" / "clips.json").write_text(json.dumps(doc))
    (section,) = clips.clips_sections(tmp_path)
    assert section.clips == [] and "malformed" in section.text


def test_unknown_scenario_and_agent_are_named() -> None:
    with pytest.raises(ValueError, match="'nope' is not in .*thesis-position"):
        clips._tier_scenario("nope")
    with pytest.raises(ValueError, match="clip agent 'learned/nope'"):
        clips._agent("learned/nope")
    assert clips.clips_sections(Path("/nonexistent")) == []


def test_no_learned_agent_gives_a_page_note_not_a_failure(tmp_path: Path) -> None:
    empty = tmp_path / "checkpoints"
    empty.mkdir()
    (tmp_path / "clips").mkdir()
    (tmp_path / "clips" / "old.webm").write_bytes(b"stale")
    man = clips.render_clips(tmp_path, checkpoint_dir=empty)
    assert man["clips"] == [] and "no learned position-task agent" in man["skipped"]
    assert not (tmp_path / "clips" / "old.webm").exists()  # no stale clip left behind
    (section,) = clips.clips_sections(tmp_path)
    assert section.clips == [] and section.text.startswith("No clips: no learned")


@pytest.mark.slow
def test_the_clip_set_with_a_shipped_agent(tmp_path: Path) -> None:
    """What ``python -m leaderboard.clips`` renders: whole episodes, a learned agent."""
    assert clips.main(["--out", str(tmp_path)]) == 0
    man = clips.read_manifest(tmp_path)
    assert man is not None and man["learned"].startswith("learned/")
    assert [e["scenario"] for e in man["clips"]] == list(clips.CLIP_SCENARIOS)
    for e in man["clips"]:
        assert (tmp_path / e["file"]).stat().st_size < 1_000_000
        base = e["agents"][0]
        if e["tier"] == "blocking":  # the tier's definition: the base controller collides
            assert base["termination"] == "collision"


def test_the_clip_agent_is_the_best_ranked_learned_agent_of_the_position_task() -> None:
    """With the tiers plan the learned agents are ranked per task (the run's aggregate has
    only the thesis-scenario cells): the clip takes the ranking's first learned agent."""
    ranking = pd.DataFrame(
        {"rank": [1, 2, 3], "agent": ["reference/planned_self_motion", "learned/b", "learned/a"]}
    )
    assert clips.best_ranked_learned(ranking) == "learned/b"
    assert clips.best_ranked_learned(ranking.iloc[:1]) is None
    assert clips.best_ranked_learned(None) is None
