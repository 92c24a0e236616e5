"""Clips for the leaderboard page: the base controller beside the best learned agent.

For the position task's nominal scenario and a few of its blocking scenarios
(:data:`CLIP_SCENARIOS`, from the tier file ``leaderboard/scenarios_v2.json``;
docs/SCENARIOS.md), one episode of the base controller alone
(``reference/zero_self_motion``: zero self-motion) and one of the best learned agent, each
env built as the leaderboard's cell builds it (:meth:`leaderboard.cells.Cell.env_kwargs`
plus the scenario's) with ``render_mode="rgb_array"`` (MuJoCo; ``MUJOCO_GL=egl`` headless),
run by the leaderboard's one episode loop (:func:`puma_gym.rollout.run_episode`).

Each clip is one video: the two episodes side by side (:data:`FRAME_SIZE` each) and under
them the clearance of links 2-3 to the obstacle over time (matplotlib; both agents, the
same time axis, the collision threshold 0 marked, a cursor at the frame's time). An episode
that ends early (a collision) holds its last frame, marked. Frames are taken every
``render_every`` env steps so that the clip plays in real time at about :data:`TARGET_FPS`.

Format: VP9 in WebM (``libvpx-vp9`` of the ffmpeg binary that imageio-ffmpeg ships). VP9
is decoded by every Chromium build (H.264 only by builds with the proprietary codecs, which
a distribution's Chromium may lack), by Firefox and by Safari >= 14.1, offline, with no
plug-in; at 640x400 and 12.5 fps an 8 s clip is about 100-300 kB.

Files: ``<out>/clips/<scenario>.webm`` and ``<out>/clips/clips.json`` (the manifest that
:func:`clips_sections` turns into the page's section), each written atomically. The best
learned agent is the learned agent with the highest :data:`HEADLINE_COLUMN` in the run's
aggregate (``<out>/summary.csv``), or the one named with ``--agent``; without either, the
first shipped ``learned/*`` agent.

Run: ``python -m leaderboard.clips --out results`` (the page shows them at its next build:
the run's command again with ``--resume``), or ``python -m leaderboard --clips`` (on by default with ``--publish``,
i.e. ``make leaderboard``).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from leaderboard.cells import OWN_HORIZON
from leaderboard.page import ClipRef, Section
from leaderboard.runner import atomic_write_bytes, atomic_write_text

__all__ = [
    "CLIP_SCENARIOS",
    "BASE_AGENT",
    "HEADLINE_COLUMN",
    "Recording",
    "record",
    "best_learned",
    "compose",
    "encode_webm",
    "render_clips",
    "clips_sections",
    "main",
]

CLIP_SCENARIOS = (
    "thesis-position",
    "blocking-position-01",
    "blocking-position-02",
    "blocking-position-03",
)
"""The position task's nominal scenario and three of its blocking ones (tier file names)."""

BASE_AGENT = "reference/zero_self_motion"
"""The base controller alone, in the learned agents' env and interface."""

HEADLINE_COLUMN = "score_iqm"
"""The aggregate column that ranks the learned agents (the leaderboard's headline)."""

CLIP_DIR = "clips"
MANIFEST = "clips.json"
FORMAT = "puma-gym-clips/1"
FRAME_SIZE = (320, 240)
"""Width, height (px) of each agent's view."""
PLOT_HEIGHT = 160
"""Height (px) of the clearance plot under the views (640 x 400 in all: multiples of 16)."""
TARGET_FPS = 12.5
"""Frames per second of simulated time (the clip plays in real time)."""
CRF = 40
"""VP9 constant quality (0-63, higher: smaller); 40 keeps an 8 s clip near 200 kB."""
MAX_MANIFEST_BYTES = 1_000_000
MAX_SUMMARY_BYTES = 50_000_000
_CLIP_FILE = re.compile(rf"{CLIP_DIR}/[A-Za-z0-9][A-Za-z0-9._-]*\.webm")
CLIPS_TITLE = "Clips: base controller vs learned agent (position task)"
COLORS = ("#d62728", "#1f77b4")  # base, learned (as in the plot's legend)


@dataclass
class Recording:
    """One rendered episode: ``frames`` (H, W, 3) uint8 taken at ``frame_t`` (s), the
    per-step clearance ``clearance`` (m) at ``t`` (s), how the episode ended."""

    agent: str
    frames: list[NDArray[np.uint8]]
    frame_t: list[float]
    t: NDArray[np.float64]
    clearance: NDArray[np.float64]
    termination: str | None
    step_dt: float
    render_every: int
    wall_s: float = 0.0
    summary: dict[str, Any] = field(default_factory=dict)


def _tier_scenario(name: str) -> Any:
    from leaderboard.tiers import load_tier_set

    ts = load_tier_set()
    try:
        return ts.by_name(name)
    except KeyError:
        allowed = [s.name for s in ts.scenarios if s.task == "position"]
        raise ValueError(
            f"clip scenario {name!r} is not in {ts.path}; position-task ones: {allowed}"
        ) from None


def _agent(name: str, checkpoint_dir: Path | None = None) -> Any:
    from leaderboard import registry

    for spec in registry.all_agents(checkpoint_dir):
        if spec.name == name:
            return spec
    raise ValueError(f"clip agent {name!r} is not a registered or shipped agent")


def env_kwargs(spec: Any, scenario: Any, seed: int = 0) -> dict[str, Any]:
    """``gym.make`` kwargs of ``spec`` on the tier ``scenario``, as a leaderboard cell has them."""
    from leaderboard.cells import Cell

    kw = Cell(spec, scenario.to_scenario(), seed).env_kwargs()
    kw.update(scenario.env_kwargs(spec.controller))  # adds an embedded trajectory, if any
    return kw


def record(
    spec: Any,
    scenario: Any,
    seed: int = 0,
    *,
    size: tuple[int, int] = FRAME_SIZE,
    fps: float = TARGET_FPS,
    max_time: float | None = None,
    render: bool = True,
) -> Recording:
    """Run ``spec`` (an AgentSpec) on the tier ``scenario`` and keep a frame every
    ``render_every`` env steps (chosen for ``fps`` frames per simulated second), and the
    last step's frame; ``render=False``: the same episode without frames (for tests)."""
    import gymnasium as gym

    import puma_gym  # noqa: F401  (registers the ids)
    from leaderboard.registry import load_policy
    from puma_gym.rollout import run_episode

    if not 0 < fps <= 60:
        raise ValueError(f"fps must be in (0, 60], got {fps!r}")
    kw: dict[str, Any] = env_kwargs(spec, scenario, seed)
    if render:
        kw.update(render_mode="rgb_array", width=size[0], height=size[1])
    env = gym.make(spec.env_id, max_episode_steps=OWN_HORIZON, **kw)
    try:
        base: Any = env.unwrapped  # Puma560AvoidEnv
        step_dt = float(base.control_dt * base.action_repeat)
        every = max(1, round(1.0 / (fps * step_dt)))
        policy = load_policy(spec, seed=seed)
        if hasattr(policy, "check_env"):
            policy.check_env(env)
        frames: list[NDArray[np.uint8]] = []
        frame_t: list[float] = []
        n: dict[str, Any] = {"steps": 0, "termination": None}

        def on_step(info: dict[str, Any]) -> None:
            n["steps"] += 1
            n["termination"] = info.get("termination")
            if render and (n["steps"] % every == 0 or info.get("termination")):
                frames.append(np.asarray(env.render(), dtype=np.uint8))
                frame_t.append(float(info["t"]))

        ep = run_episode(env, policy, seed, max_time=max_time, on_step=on_step)
        tr = ep.recorder.traces()
        summary = ep.recorder.summary()
        return Recording(
            agent=spec.name,
            frames=frames,
            frame_t=frame_t,
            t=tr["t"].to_numpy(float),
            clearance=tr["clearance"].to_numpy(float),
            termination=n["termination"],
            step_dt=step_dt,
            render_every=every,
            wall_s=ep.wall_s,
            summary=summary,
        )
    finally:
        env.close()


# ----------------------------------------------------------------------------- composing
def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def clearance_strip(
    recs: Sequence[Recording], width: int, height: int, t_end: float
) -> tuple[NDArray[np.uint8], Any]:
    """The clearance plot (``height`` x ``width`` RGB) and a function time (s) -> column (px)."""
    plt = _plt()
    dpi = 100
    fig, ax = plt.subplots(figsize=(width / dpi, height / dpi), dpi=dpi)
    for rec, color in zip(recs, COLORS, strict=False):
        ax.plot(rec.t, 100.0 * rec.clearance, color=color, lw=1.4, label=rec.agent)
    ax.axhline(0.0, color="k", ls="--", lw=0.9, label="collision (clearance 0)")
    ax.set_xlim(0.0, t_end)
    ax.set_xlabel("t (s)", fontsize=7, labelpad=1)
    ax.set_ylabel("clearance (cm)", fontsize=7)
    ax.tick_params(labelsize=6, pad=1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="upper right", framealpha=0.8)
    fig.subplots_adjust(left=0.08, right=0.99, top=0.96, bottom=0.22)
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()
    trans = ax.transData

    def column(t: float) -> int:
        return int(round(trans.transform((t, 0.0))[0]))

    plt.close(fig)
    return img, column


def _label(frame: NDArray[np.uint8], lines: list[str], color: str) -> NDArray[np.uint8]:
    from PIL import Image, ImageDraw

    im = Image.fromarray(frame)
    d = ImageDraw.Draw(im)
    y: float = 3
    for i, text in enumerate(lines):
        box = d.textbbox((4, y), text)
        d.rectangle((box[0] - 2, box[1] - 1, box[2] + 2, box[3] + 1), fill=(255, 255, 255))
        d.text((4, y), text, fill=color if i == 0 else (0, 0, 0))
        y = box[3] + 3
    return np.asarray(im)


def compose(recs: Sequence[Recording]) -> tuple[list[NDArray[np.uint8]], float]:
    """The clip's frames (the views side by side above the clearance plot) and its fps.

    The recordings must share ``render_every`` and ``step_dt`` (so frame k of each shows the
    same time); a shorter one holds its last frame, labelled with how it ended."""
    if not recs or any(not r.frames for r in recs):
        raise ValueError("compose needs recordings with at least one frame each")
    if len({(r.render_every, r.step_dt) for r in recs}) != 1:
        raise ValueError("the recordings differ in render_every or step_dt: frames would not align")
    h, w = recs[0].frames[0].shape[:2]
    n = max(len(r.frames) for r in recs)
    t_end = max(float(r.t[-1]) for r in recs)
    strip, column = clearance_strip(recs, w * len(recs), PLOT_HEIGHT, t_end)
    out = []
    for k in range(n):
        views = []
        t_k = 0.0
        for rec, color in zip(recs, COLORS, strict=False):
            i = min(k, len(rec.frames) - 1)
            lines = [rec.agent, f"t = {rec.frame_t[i]:.2f} s"]
            if k >= len(rec.frames) - 1 and rec.termination:
                lines.append(f"episode ended: {rec.termination}")
            views.append(_label(rec.frames[i], lines, color))
            t_k = max(t_k, rec.frame_t[i])
        plot = strip.copy()
        x = min(max(column(t_k), 0), plot.shape[1] - 2)
        plot[:, x : x + 2] = (90, 90, 90)
        out.append(np.vstack([np.hstack(views), plot]))
    return out, 1.0 / (recs[0].step_dt * recs[0].render_every)


def encode_webm(frames: Sequence[NDArray[np.uint8]], fps: float, crf: int = CRF) -> bytes:
    """VP9/WebM bytes of ``frames`` (H, W, 3 uint8, H and W multiples of 16) at ``fps``."""
    import imageio_ffmpeg

    h, w = frames[0].shape[:2]
    if h % 16 or w % 16:
        raise ValueError(f"frame size {w}x{h} must be multiples of 16 (no resampling)")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "clip.webm"
        writer = imageio_ffmpeg.write_frames(
            str(path),
            (w, h),
            fps=fps,
            codec="libvpx-vp9",
            pix_fmt_out="yuv420p",
            macro_block_size=16,
            output_params=["-crf", str(int(crf)), "-b:v", "0", "-deadline", "realtime",
                           "-cpu-used", "8", "-row-mt", "1"],
            ffmpeg_log_level="error",
        )  # fmt: skip
        writer.send(None)
        for f in frames:
            writer.send(np.ascontiguousarray(f, dtype=np.uint8))
        writer.close()
        return path.read_bytes()


# ----------------------------------------------------------------------------- the set
def best_learned(agg: pd.DataFrame | None, headline: str = HEADLINE_COLUMN) -> str | None:
    """The learned position-task agent with the highest ``headline`` in ``agg`` (the run's
    aggregate, one row per agent); None if ``agg`` has none."""
    if agg is None or agg.empty or "agent" not in agg or headline not in agg:
        return None
    sub = agg[agg["agent"].astype(str).str.startswith("learned/")]
    if "tasks" in sub:
        sub = sub[sub["tasks"].astype(str).str.contains("position")]
    sub = sub.assign(_h=pd.to_numeric(sub[headline], errors="coerce")).dropna(subset=["_h"])
    if sub.empty:
        return None
    return str(sub.sort_values("_h", ascending=False, kind="stable")["agent"].iloc[0])


def best_ranked_learned(ranking: pd.DataFrame | None) -> str | None:
    """The best-ranked learned agent of a task ranking (the tiers plan's position-task table,
    rows in rank order: success rate first); None if it ranks none."""
    if ranking is None or ranking.empty or "agent" not in ranking:
        return None
    names = [str(a) for a in ranking["agent"] if str(a).startswith("learned/")]
    return names[0] if names else None


def _default_learned(checkpoint_dir: Path | None = None) -> str | None:
    from leaderboard import registry

    learned = [
        a.name
        for a in registry.shipped_agents(checkpoint_dir)
        if a.task == "position" and a.action_mode == "self_motion"
    ]
    return learned[0] if learned else None


def _skip(out: Path, reason: str) -> dict[str, Any]:
    """Write a manifest without clips that says why (the page shows the reason)."""
    print(f"warning: no clips: {reason}", file=sys.stderr)
    for old in out.glob("*.webm"):
        old.unlink()
    manifest = {"format": FORMAT, "clips": [], "skipped": reason}
    atomic_write_text(out / MANIFEST, json.dumps(manifest, indent=1) + "\n")
    return manifest


def render_clips(
    out_dir: str | Path,
    agg: pd.DataFrame | None = None,
    *,
    learned: str | None = None,
    learned_source: str = "given",
    scenarios: Sequence[str] = CLIP_SCENARIOS,
    seed: int = 0,
    max_time: float | None = None,
    checkpoint_dir: Path | None = None,
    recorder: Callable[..., Recording] | None = None,
) -> dict[str, Any]:
    """Render the clips into ``out_dir/clips/`` and write the manifest; returns it.

    ``learned``: the learned agent's name (None: :func:`best_learned` of ``agg``, else the
    first shipped one) and ``learned_source`` why it was chosen (the page says it);
    ``max_time``: stop each episode there (s; None: the whole episode);
    ``recorder``: ``(spec, scenario, seed, max_time=...) -> Recording`` (default
    :func:`record`; tests pass a synthetic one). Clips of a previous set that this one does
    not name are deleted."""
    out = Path(out_dir) / CLIP_DIR
    t0 = time.perf_counter()
    source = learned_source
    if learned is None:
        learned = best_learned(agg)
        source = f"highest {HEADLINE_COLUMN} in this run"
        if learned is None:
            learned = _default_learned(checkpoint_dir)
            source = "first shipped learned agent (no learned agent in the run's aggregate)"
        if learned is None:
            return _skip(out, "no learned position-task agent is shipped (agents/checkpoints/)")
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return _skip(out, "imageio-ffmpeg is not installed (pip install imageio-ffmpeg)")
    specs = [_agent(BASE_AGENT, checkpoint_dir), _agent(learned, checkpoint_dir)]
    entries = []
    for name in scenarios:
        scen = _tier_scenario(name)
        recs = [(recorder or record)(s, scen, seed, max_time=max_time) for s in specs]
        frames, fps = compose(recs)
        data = encode_webm(frames, fps)
        file = f"{name}.webm"
        atomic_write_bytes(out / file, data)
        entries.append(
            {
                "scenario": name,
                "tier": scen.tier,
                "description": scen.description,
                "file": f"{CLIP_DIR}/{file}",
                "bytes": len(data),
                "frames": len(frames),
                "fps": fps,
                "width": int(frames[0].shape[1]),
                "height": int(frames[0].shape[0]),
                "agents": [
                    {
                        "name": r.agent,
                        "min_clearance_m": float(r.summary["min_clearance_m"]),
                        "termination": r.termination,
                        "end_t_s": float(r.t[-1]),
                    }
                    for r in recs
                ],
            }
        )
    keep = {Path(e["file"]).name for e in entries}
    for old in out.glob("*.webm"):
        if old.name not in keep:
            old.unlink()
    manifest = {
        "format": FORMAT,
        "base": BASE_AGENT,
        "learned": learned,
        "learned_source": source,
        "seed": seed,
        "max_time_s": max_time,
        "generated_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "wall_s": round(time.perf_counter() - t0, 2),
        "clips": entries,
    }
    atomic_write_text(out / MANIFEST, json.dumps(manifest, indent=1) + "\n")
    return manifest


def read_manifest(out_dir: str | Path) -> dict[str, Any] | None:
    """The manifest in ``out_dir/clips/`` (None if there is none); size-bounded."""
    path = Path(out_dir) / CLIP_DIR / MANIFEST
    if not path.is_file():
        return None
    if path.stat().st_size > MAX_MANIFEST_BYTES:
        raise ValueError(f"{path} is larger than {MAX_MANIFEST_BYTES} bytes: not a clip manifest")
    doc = json.loads(path.read_text())
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{path}: format must be {FORMAT!r}, got {doc.get('format')!r:.40}")
    return doc


def _caption(e: dict[str, Any]) -> str:
    parts = []
    for a in e["agents"]:
        if a["termination"] == "collision":
            parts.append(f"`{a['name']}`: collision at {a['end_t_s']:.2f} s")
            continue
        end = f", ended at {a['end_t_s']:.2f} s ({a['termination']})" if a["termination"] else ""
        parts.append(f"`{a['name']}`: min clearance {100 * a['min_clearance_m']:.1f} cm{end}")
    return f"{e['description']} " + "; ".join(parts) + "."


def clips_sections(out_dir: str | Path) -> list[Section]:
    """The page's clip section from the manifest in ``out_dir/clips/`` ([] if none); a clip
    the manifest names but whose file is missing is listed as missing, not shown."""
    try:
        doc = read_manifest(out_dir)
    except (OSError, ValueError) as exc:  # shown on the page, not fatal to the report
        return [Section(CLIPS_TITLE, text=f"The clip manifest cannot be read: {exc}")]
    if doc is None:
        return []
    if doc.get("skipped"):
        return [Section(CLIPS_TITLE, text=f"No clips: {doc['skipped']}.")]
    refs, missing = [], []
    try:
        for e in doc["clips"]:
            if not _CLIP_FILE.fullmatch(str(e["file"])):
                raise ValueError(f"clip file {e['file']!r} is not clips/<name>.webm")
            if not (Path(out_dir) / e["file"]).is_file():
                missing.append(e["file"])
                continue
            refs.append(
                ClipRef(
                    src=e["file"],
                    title=f"`{e['scenario']}` ({e['tier']})",
                    caption=_caption(e),
                    width=int(e["width"]),
                    height=int(e["height"]),
                    mime="video/webm",
                )
            )
        text = _section_text(doc, refs)
    except (KeyError, TypeError, ValueError) as exc:
        return [Section(CLIPS_TITLE, text=f"The clip manifest is malformed: {exc!r}")]
    if missing:
        text += " Missing clip files (rerun the clips): " + ", ".join(f"`{m}`" for m in missing)
    return [Section(CLIPS_TITLE, text=text, clips=refs)]


def _section_text(doc: dict[str, Any], refs: list[ClipRef]) -> str:
    return (
        f"Position task, seed {doc['seed']}: the base controller alone (`{doc['base']}`, "
        f"left, red) beside the learned agent `{doc['learned']}` (right, blue; "
        f"{doc['learned_source']}), on the nominal scenario and blocking scenarios (an "
        "obstacle the base controller hits). Under the views: the clearance of links 2-3 to "
        "the obstacle (cm) over time, the collision threshold (0) dashed, the grey cursor at "
        "the frame's time; the episode ends at a collision. Real time, "
        f"{refs[0].width if refs else 0}x{refs[0].height if refs else 0} px, VP9/WebM; "
        f"rendered {doc['generated_utc']} in {doc['wall_s']:.0f} s "
        "(`python -m leaderboard.clips --out results`)."
    )


# ----------------------------------------------------------------------------- CLI
def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m leaderboard.clips",
        description="Render the leaderboard page's clips (base controller vs best learned "
        "agent on the position task) into OUT/clips/; the page shows them at its next build.",
    )
    ap.add_argument("--out", type=Path, default=Path("results"), help="the run's folder")
    ap.add_argument("--agent", default=None, help="learned agent (default: best in the run)")
    ap.add_argument(
        "--scenarios", default=",".join(CLIP_SCENARIOS), help="comma-separated tier scenarios"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-time", type=float, default=None, help="stop each episode (s)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    summary = args.out / "summary.csv"
    agg = None
    if summary.is_file() and args.agent is None:
        if summary.stat().st_size > MAX_SUMMARY_BYTES:
            print(f"error: {summary} is larger than {MAX_SUMMARY_BYTES} bytes", file=sys.stderr)
            return 2
        agg = pd.read_csv(summary)
    try:
        man = render_clips(
            args.out,
            agg,
            learned=args.agent,
            scenarios=[s for s in args.scenarios.split(",") if s],
            seed=args.seed,
            max_time=args.max_time,
        )
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for e in man["clips"]:
        print(f"{e['file']}: {e['frames']} frames, {e['bytes'] / 1e3:.0f} kB")
    if not man.get("skipped"):
        print(f"clips of {man['learned']} in {man['wall_s']:.1f} s")
    # the page is rebuilt by the leaderboard's own CLI (importing it here would make a cycle
    # leaderboard.__main__ -> clips -> leaderboard.__main__)
    print(
        "the page shows these clips at its next build: run the same `python -m leaderboard` "
        f"command again with --resume --out {args.out} (no cell is rerun)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
