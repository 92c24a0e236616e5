"""The leaderboard page (leaderboard/page.py): tables, contents, headline box, and the page
of a small fake run with a figure and a clip opened in headless Chromium.

The browser test injects a probe script at the top of ``<head>`` of a copy of the page (in
the same folder, so the relative clip URLs resolve) that records into the DOM, after load
and once every video is ready: which images did not decode, which videos cannot play, every
``error`` event (resources and scripts), every ``console.error``, and every URL the page
fetched or references that is not ``file:``/``data:``/an anchor. Chromium runs with every
host name unresolvable, so a request that would leave the machine also fails loudly. A
second page with one fault of each kind checks that the probe sees them.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from leaderboard import clips as clips_mod
from leaderboard.__main__ import main
from leaderboard.page import HEADLINE_NOTE, ClipRef, Report, Section, html_table, render_html

from .conftest import FAKE_EVALUATOR

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


# ----------------------------------------------------------------------------- unit
def _ranking() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "rank": [1, 2],
            "agent": ["learned/a", "trivial/b"],
            "score IQM [95% CI]": ["0.916 [0.900, 0.930]", "0.500 [0.410, 0.620]"],
            "min clearance IQM (m)": ["0.031 [0.020, 0.040]", "-"],
            "Pareto": ["yes", ""],
        }
    )


def test_table_numeric_columns_ci_and_headline() -> None:
    out = html_table(_ranking())
    heads = re.findall(r"<th([^>]*)>([^<]*)</th>", out)
    cls = {name: attrs for attrs, name in heads}
    assert 'class="num"' in cls["rank"] and "num" not in cls["agent"]
    assert 'class="num hl"' in cls["score IQM [95% CI]"]  # the first "[95% CI]" column
    assert 'class="num"' in cls["min clearance IQM (m)"]  # "-" cells do not make it text
    assert "num" not in cls["Pareto"]
    # the point and the interval are split; the interval text is kept exactly
    assert '<span class="pt">0.916</span> <span class="ci">[0.900, 0.930]</span>' in out
    assert out.startswith('<div class="tw"><table>') and out.count("<tr>") == 3
    # an explicit headline, none, and a wrong one
    assert 'class="num hl"' in html_table(_ranking(), "min clearance IQM (m)")
    assert " hl" not in html_table(_ranking(), "")
    with pytest.raises(ValueError, match="'nope' is not a column"):
        html_table(_ranking(), "nope")


def test_table_escapes_cells() -> None:
    out = html_table(pd.DataFrame({"agent": ["<script>x</script>"]}))
    assert "<script>" not in out and "&lt;script&gt;" in out


def test_page_contents_headline_box_and_offline() -> None:
    rep = Report(
        sections=[
            Section("Ranking: position task", text="`a` and **b**", table=_ranking()),
            Section("Table 2.1", level=3, table=_ranking()),
            Section("Ranking: thesis task", figures=["f.png"]),
            Section("Ranking: thesis task"),  # duplicate title: its own anchor
            Section("Clips", clips=[ClipRef("clips/x.webm", "cap", "t", 640, 400, "video/webm")]),
        ],
        figures={"f.png": b"\x89PNG fake"},
        header="header `h`",
    )
    page = render_html(rep, regenerate="run `make leaderboard`")
    ids = re.findall(r'<h[23] id="([^"]+)">', page)
    assert len(ids) == len(set(ids)) == 5
    toc = page[page.index('<nav class="toc">') : page.index("</nav>")]
    assert re.findall(r'href="#([^"]+)"', toc) == ids  # every section, in order
    assert toc.count("<ol>") == 2  # the level-3 section nested under its level-2 one
    assert '<aside class="note">' in page and "What the headline means" in page
    assert "<code>make leaderboard</code>" in page and "<strong>b</strong>" in page
    assert '<source src="clips/x.webm" type="video/webm">' in page
    assert "position:sticky" in page
    assert not re.search(r'(src|href)="(https?:)?//', page) and "@import" not in page
    assert "url(" not in page  # no external fonts or images from the CSS
    no_box = render_html(Report(rep.sections[:1], {}, "h", headline_note=""))
    assert '<aside class="note">' not in no_box
    assert HEADLINE_NOTE.startswith("**What the headline means.**")
    with pytest.raises(KeyError, match="names figure 'g.png'"):
        render_html(Report([Section("x", figures=["g.png"])], {}, "h"))


def test_report_module_keeps_the_page_names() -> None:
    from leaderboard import page, report

    for name in ("Section", "Report", "render_html", "html_table", "_html_text", "_inline_md"):
        assert getattr(report, name) is getattr(page, name)


# ----------------------------------------------------------------------------- browser
def _fake_recording(agent: str, n_frames: int, clearance_end: float) -> clips_mod.Recording:
    """A synthetic episode: moving coloured frames (not the simulator) and a clearance ramp."""
    h, w = clips_mod.FRAME_SIZE[1], clips_mod.FRAME_SIZE[0]
    frames = []
    for k in range(n_frames):
        f = np.full((h, w, 3), 40, dtype=np.uint8)
        f[:, (10 * k) % w : (10 * k) % w + 20] = (200, 120, 30)
        frames.append(f)
    step_dt, every = 0.04, 2
    t = np.arange(n_frames * every + 1) * step_dt
    return clips_mod.Recording(
        agent=agent,
        frames=frames,
        frame_t=[(k + 1) * every * step_dt for k in range(n_frames)],
        t=t,
        clearance=np.linspace(0.2, clearance_end, t.size),
        termination="collision" if clearance_end < 0 else None,
        step_dt=step_dt,
        render_every=every,
        summary={"min_clearance_m": min(0.2, clearance_end)},
    )


def _fake_recorder(spec, scenario, seed, max_time=None) -> clips_mod.Recording:  # noqa: ANN001
    if spec.name == clips_mod.BASE_AGENT:
        return _fake_recording(spec.name, 6, -0.01)
    return _fake_recording(spec.name, 10, 0.05)


@pytest.fixture(scope="module")
def fake_page(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A quick fake run (figures on) whose page has one clip (synthetic frames through the
    real compose/encode/manifest path)."""
    out = tmp_path_factory.mktemp("page") / "results"
    args = ["--quick", "--out", str(out), "--jobs", "1", "--no-progress", "--reps", "50"]
    args += ["--evaluator", FAKE_EVALUATOR, "--agent", "trivial/*"]
    clips_mod.render_clips(
        out,
        learned="reference/repulsive_velocity_self_motion",
        scenarios=["blocking-position-01"],
        recorder=_fake_recorder,
    )
    assert main([*args, "--no-clips"]) == 0  # the page shows the clips already rendered
    return out


_PROBE = """<script>(function(){
var errs=[];window.__probe_errs=errs;
window.addEventListener("error",function(e){var t=e.target;
 if(t&&t!==window&&t.tagName){errs.push("resource "+t.tagName+" "+(t.currentSrc||t.src||""));}
 else{errs.push("script "+e.message);}},true);
window.addEventListener("unhandledrejection",function(e){errs.push("rejection "+e.reason);});
var ce=console.error;console.error=function(){errs.push("console "+
 Array.prototype.join.call(arguments," "));return ce.apply(console,arguments);};
function local(u){return /^(file:|data:|#|about:)/.test(u);}
function done(){var bad=[],im=document.images,v=document.querySelectorAll("video");
 for(var i=0;i<im.length;i++){if(!(im[i].complete&&im[i].naturalWidth>0))bad.push("img "+im[i].src.slice(0,80));}
 for(var j=0;j<v.length;j++){if(v[j].readyState<2||v[j].error||!(v[j].videoWidth>0))bad.push("video "+v[j].currentSrc);}
 var ext=performance.getEntriesByType("resource").map(function(e){return e.name;}).filter(function(u){return !local(u);});
 var all=document.querySelectorAll("[src],[href]");
 for(var k=0;k<all.length;k++){var u=all[k].src||all[k].href;if(u&&!local(u))ext.push(u);}
 document.documentElement.setAttribute("data-probe",JSON.stringify({images:im.length,
  videos:v.length,tables:document.querySelectorAll("table").length,bad:bad,errors:errs,external:ext}));}
window.addEventListener("load",function(){var n=0;(function wait(){
 var v=document.querySelectorAll("video"),ok=true;
 for(var j=0;j<v.length;j++){if(v[j].readyState<2&&!v[j].error)ok=false;}
 if(ok||++n>80){done();}else{setTimeout(wait,50);}})();});
})();</script>"""


def _probe(page: Path) -> dict:
    """Open ``page`` (with the probe injected) in headless Chromium; the probe's record."""
    text = page.read_text()
    probed = page.with_name("probed_" + page.name)
    probed.write_text(text.replace("<head>", "<head>" + _PROBE, 1))
    flags = [
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--autoplay-policy=no-user-gesture-required",
        "--host-resolver-rules=MAP * ~NOTFOUND",  # nothing can leave the machine
        "--virtual-time-budget=8000",
    ]
    with tempfile.TemporaryDirectory() as profile:
        dom = subprocess.run(
            [CHROMIUM, *flags, f"--user-data-dir={profile}", "--dump-dom", probed.as_uri()],
            capture_output=True,
            text=True,
            timeout=60,
            check=True,
        ).stdout
    m = re.search(r'data-probe="([^"]*)"', dom)
    assert m, "the probe did not run (page not loaded?)"
    import html as _html

    return json.loads(_html.unescape(m[1]))


needs_chromium = pytest.mark.skipif(
    not Path(CHROMIUM).exists(), reason="Debian chromium not installed (make sysdeps)"
)


@needs_chromium
def test_fake_run_page_loads_in_headless_chromium(fake_page: Path) -> None:
    page = fake_page / "index.html"
    text = page.read_text()
    clip_files = sorted((fake_page / "clips").glob("*.webm"))
    assert len(clip_files) == 1 and clip_files[0].stat().st_size < 1_000_000
    assert 'src="clips/blocking-position-01.webm"' in text  # relative, not embedded
    n_fig = text.count('src="data:image/png;base64,')
    assert n_fig >= 2  # the score and Pareto figures at least
    n_tables = text.count("<table>")
    assert n_tables >= 5
    rec = _probe(page)
    assert rec["bad"] == [], rec["bad"]
    assert rec["errors"] == [], rec["errors"]
    assert rec["external"] == [], rec["external"]
    assert rec["images"] == n_fig and rec["videos"] == 1 and rec["tables"] == n_tables


@needs_chromium
def test_the_probe_sees_broken_elements(fake_page: Path, tmp_path: Path) -> None:
    """One fault of each kind: a missing clip file, an external image, a script error."""
    bad = tmp_path / "index.html"
    text = (fake_page / "index.html").read_text()
    shutil.copytree(fake_page / "clips", tmp_path / "clips")
    (tmp_path / "clips" / "blocking-position-01.webm").unlink()
    text = text.replace(
        "</body>",
        '<img alt="ext" src="https://example.com/x.png"><script>undefined_fn()</script></body>',
    )
    bad.write_text(text)
    rec = _probe(bad)
    assert any(b.startswith("video ") for b in rec["bad"])
    assert any("example.com" in b for b in rec["bad"])
    assert any("example.com" in u for u in rec["external"])
    assert any("undefined_fn" in e for e in rec["errors"])
    assert any(e.startswith("resource") for e in rec["errors"])


def test_compact_png_keeps_the_figure() -> None:
    """The palette PNG decodes to the same picture and is smaller; a non-PNG passes unchanged.
    Bounds: anti-aliased edge pixels take the nearest of 256 colours (on the report's
    figures max channel error 20 of 255, mean < 1.2): 32 and 1.5 leave a margin, while a
    wrong palette or a shifted image would give errors near 255 on many pixels."""
    import io

    from PIL import Image

    from leaderboard.page import compact_png
    from leaderboard.report import _plt, _png

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 3))
    t = np.linspace(0, 8, 400)
    for k in range(5):
        ax.plot(t, np.sin(t + k), label=str(k))
    ax.legend()
    ax.grid(alpha=0.3)
    png = _png(fig)
    small = compact_png(png)
    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    b = np.asarray(Image.open(io.BytesIO(small)).convert("RGB"), dtype=int)
    assert a.shape == b.shape and len(small) < len(png)
    err = np.abs(a - b).max(axis=2)
    assert err.max() <= 32 and err.mean() < 1.5
    assert compact_png(b"not a png") == b"not a png"
