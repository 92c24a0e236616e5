"""The leaderboard's web page: ``results/index.html`` from a :class:`Report`.

A :class:`Report` is a list of :class:`Section` objects (title, Markdown-ish text, a table,
figure names, clips) shared with the Markdown output of :mod:`leaderboard.report`, plus the
figure PNGs. :func:`render_html` turns it into one page that works offline:

* no CDN, web font or external script: the CSS and the one small script are inline, the
  figures are embedded as base64 PNGs (palette-compressed, :func:`compact_png`), the clips are files under ``results/clips/``
  referenced by a relative URL (a video cannot be embedded compactly);
* a table of contents (every level-2 and level-3 section), a short box saying what the
  headline column means;
* tables that read: a sticky header inside a scroll box, numeric columns right-aligned,
  each ``point [lo, hi]`` confidence interval split so the point stands out and the
  interval is set smaller, the headline column (see :attr:`Section.headline`) emphasised.

The page script only records, after load, how many images decoded
(``body[data-images-loaded]="n/N"``) and how many videos reached ``readyState >= 2``
(``body[data-videos-loaded]``): what the headless-browser tests read.
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field

import pandas as pd

__all__ = [
    "ClipRef",
    "Section",
    "Report",
    "render_html",
    "html_table",
    "compact_png",
    "HEADLINE_NOTE",
]

HEADLINE_NOTE = (
    "**What the headline means.** The emphasised column of each ranking table is the "
    "agent's headline: the interquartile mean (IQM, the mean of the middle 50 % of values) "
    "of its per-cell score over every cell it ran (scenario x seed), with a 95 % "
    "stratified-bootstrap confidence interval in brackets. Higher is better; a cell that "
    "collided, diverged or lost tracking scores 0. Two agents whose intervals overlap are not "
    "shown to differ by this run. The full definition is in the section on how the score and "
    "ranking are computed."
)
"""Default text of the headline box (used when :attr:`Report.headline_note` is None)."""

CI_COLUMN_MARK = "[95% CI]"
"""A column whose name contains this is a headline candidate (:attr:`Section.headline`)."""


@dataclass(frozen=True)
class ClipRef:
    """A clip shown in a section: a file beside the page.

    ``src``: URL relative to ``index.html`` (e.g. ``clips/thesis-position.mp4``);
    ``mime``: ``video/mp4`` / ``video/webm`` (a ``<video>``) or ``image/*`` (an ``<img>``,
    an animated WebP or GIF); ``width`` x ``height``: the clip's size (px);
    ``caption``: inline Markdown under it; ``title``: a short heading above it.
    """

    src: str
    caption: str = ""
    title: str = ""
    width: int = 0
    height: int = 0
    mime: str = "video/mp4"


@dataclass
class Section:
    """One section of the report (Markdown and HTML).

    ``text``: paragraphs separated by blank lines, ``* `` bullet lists, inline `code` and
    **bold**; ``table``: shown as is (cells as strings); ``figures``: names of PNGs in
    :attr:`Report.figures`; ``level``: 2 (a top-level section) or 3; ``clips``: clips shown
    after the figures (HTML only); ``headline``: the table column to emphasise (None: the
    first column whose name contains ``[95% CI]``; ``""``: none).
    """

    title: str
    text: str = ""
    table: pd.DataFrame | None = None
    figures: list[str] = field(default_factory=list)
    level: int = 2
    clips: list[ClipRef] = field(default_factory=list)
    headline: str | None = None


@dataclass
class Report:
    """The built report: sections (shared by Markdown and HTML) and the figure PNGs.

    ``headline_note``: the text of the "what the headline means" box (None:
    :data:`HEADLINE_NOTE`; ``""``: no box).
    """

    sections: list[Section]
    figures: dict[str, bytes]
    header: str
    headline_note: str | None = None


# ----------------------------------------------------------------------------- text
def _inline_md(text: str) -> str:
    """Minimal inline Markdown -> HTML: escape, then `code` and **bold**."""
    t = html.escape(text)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    t = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", t)
    return t


def _html_text(text: str) -> str:
    """Paragraphs and ``* `` bullet lists (continuation lines indented by two spaces)."""
    blocks = []
    for para in text.split("\n\n"):
        lines = para.splitlines()
        if lines and all(line.startswith(("* ", "  ")) for line in lines):
            items, cur = [], ""
            for line in lines:
                if line.startswith("* "):
                    if cur:
                        items.append(cur)
                    cur = line[2:]
                else:
                    cur += " " + line.strip()
            items.append(cur)
            blocks.append("<ul>" + "".join(f"<li>{_inline_md(i)}</li>" for i in items) + "</ul>")
        else:
            blocks.append(f"<p>{_inline_md(' '.join(lines))}</p>")
    return "\n".join(blocks)


# ----------------------------------------------------------------------------- tables
_NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?%?"
_NUMERIC_CELL = re.compile(rf"^(?:{_NUMBER}(?: \[{_NUMBER}, {_NUMBER}\])?|-|nan|)$")
_CI_CELL = re.compile(rf"^({_NUMBER}) (\[{_NUMBER}, {_NUMBER}\])$")


def _is_numeric(values: pd.Series) -> bool:
    """Every cell a number, ``point [lo, hi]``, ``-`` or empty, and at least one a number."""
    cells = [str(v).strip() for v in values]
    return all(_NUMERIC_CELL.match(c) for c in cells) and any(
        c not in ("", "-", "nan") for c in cells
    )


def _cell_html(value: object) -> str:
    text = str(value)
    m = _CI_CELL.match(text.strip())
    if m:
        return f'<span class="pt">{html.escape(m[1])}</span> <span class="ci">{html.escape(m[2])}</span>'
    return html.escape(text)


def _headline_column(df: pd.DataFrame, headline: str | None) -> str | None:
    if headline is not None:
        if headline and headline not in df.columns:
            raise ValueError(
                f"Section.headline {headline!r} is not a column of its table "
                f"(columns: {[str(c) for c in df.columns]})"
            )
        return headline or None
    return next((str(c) for c in df.columns if CI_COLUMN_MARK in str(c)), None)


def html_table(df: pd.DataFrame, headline: str | None = None) -> str:
    """The table as HTML: numeric columns (class ``num``) right-aligned, confidence
    intervals split into point and interval, the ``headline`` column (see
    :attr:`Section.headline`) of class ``hl``; wrapped in a scroll box whose header sticks."""
    hl = _headline_column(df, headline)
    classes = []
    for c in df.columns:
        cls = ["num"] if _is_numeric(df[c]) else []
        if hl is not None and str(c) == hl:
            cls.append("hl")
        classes.append(f' class="{" ".join(cls)}"' if cls else "")
    head = "".join(
        f'<th{k} scope="col">{html.escape(str(c))}</th>'
        for c, k in zip(df.columns, classes, strict=True)
    )
    body = []
    for row in df.itertuples(index=False):
        cells = "".join(f"<td{k}>{_cell_html(v)}</td>" for v, k in zip(row, classes, strict=True))
        body.append(f"<tr>{cells}</tr>")
    return (
        f'<div class="tw"><table><thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(body)}</tbody></table></div>"
    )


# ----------------------------------------------------------------------------- page
_CSS = """
:root{--fg:#1d1f23;--mute:#5b616b;--line:#d9dce1;--bg2:#f4f5f7;--acc:#1f5fbf}
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:1.5em auto;
max-width:1200px;padding:0 1em;color:var(--fg);line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em}
h2{border-bottom:1px solid var(--line);padding-bottom:.2em;margin-top:1.8em}
h3{margin-top:1.4em}
a{color:var(--acc)}
.meta{color:var(--mute);font-size:.88em;margin:.3em 0}
.note{background:#eef4ff;border-left:4px solid var(--acc);padding:.6em 1em;margin:1em 0;
font-size:.93em}
.note p{margin:.2em 0}
nav.toc{background:var(--bg2);padding:.5em 1em;border-radius:4px;font-size:.9em}
nav.toc ol{margin:.2em 0;padding-left:1.4em}nav.toc ol ol{font-size:.95em}
.tw{overflow:auto;max-height:75vh;margin:.6em 0 1.2em;border:1px solid var(--line)}
table{border-collapse:separate;border-spacing:0;font-size:.82em;min-width:100%}
th,td{border-bottom:1px solid var(--line);border-right:1px solid var(--line);
padding:3px 8px;text-align:left;white-space:nowrap}
thead th{position:sticky;top:0;background:var(--bg2);z-index:1;vertical-align:bottom}
tbody tr:nth-child(even) td{background:#fafbfc}
tbody tr:hover td{background:#fff8e1}
.num{text-align:right;font-variant-numeric:tabular-nums}
.ci{color:var(--mute);font-size:.88em}
td.hl{font-weight:600;background:#eef4ff!important}th.hl{background:#dbe7fb}
td.hl .ci{font-weight:400}
code{background:var(--bg2);padding:0 3px;border-radius:3px;font-size:.92em}
figure{margin:.6em 0}
img{max-width:100%;height:auto;border:1px solid #eee}
.clips{display:grid;grid-template-columns:repeat(auto-fill,minmax(460px,1fr));gap:1em}
.clip{margin:0;min-width:0}
.clip video,.clip img{width:100%;height:auto;display:block;background:#000}
.clip figcaption{font-size:.85em;color:var(--mute);max-width:40em}
.clip h4{margin:.2em 0;font-size:.95em}
"""

# After load, record how many images decoded and how many videos can play (read by the
# headless-browser tests); a video still loading updates the count when it is ready.
_MEDIA_CHECK = (
    'window.addEventListener("load",function(){var im=document.images,n=0;'
    "for(var i=0;i<im.length;i++){if(im[i].complete&&im[i].naturalWidth>0)n++;}"
    'document.body.setAttribute("data-images-loaded",n+"/"+im.length);'
    'var v=document.querySelectorAll("video");function cnt(){var k=0;'
    "for(var j=0;j<v.length;j++){if(v[j].readyState>=2&&!v[j].error)k++;}"
    'document.body.setAttribute("data-videos-loaded",k+"/"+v.length);}'
    'for(var j=0;j<v.length;j++){v[j].addEventListener("loadeddata",cnt);}cnt();});'
)


def compact_png(data: bytes) -> bytes:
    """``data`` (a PNG) re-encoded with a 256-colour palette when that is smaller: the page
    shrinks about 3x and the figures look the same (the report's figures: max channel error
    20 of 255, on a few anti-aliased edge pixels; mean under 1.2). Not a PNG Pillow can
    read: returned as is."""
    import io

    from PIL import Image, UnidentifiedImageError

    try:
        im = Image.open(io.BytesIO(data))
        im.load()
    except (UnidentifiedImageError, OSError):
        return data
    q = im.convert("RGB").quantize(
        colors=256, method=Image.Quantize.MAXCOVERAGE, dither=Image.Dither.NONE
    )
    buf = io.BytesIO()
    q.save(buf, format="PNG", optimize=True)
    out = buf.getvalue()
    return out if len(out) < len(data) else data


def _slug(title: str, taken: set[str]) -> str:
    base = re.sub(r"[^a-z0-9]+", "-", title.lower()).strip("-")[:60] or "section"
    slug, k = base, 2
    while slug in taken:
        slug, k = f"{base}-{k}", k + 1
    taken.add(slug)
    return slug


def _toc(entries: list[tuple[int, str, str]]) -> str:
    """Nested ordered list of (level, id, title): level-3 entries under the level-2 above."""
    groups: list[tuple[str, list[str]]] = []
    for level, sid, title in entries:
        link = f'<a href="#{sid}">{html.escape(title)}</a>'
        if level == 2 or not groups:
            groups.append((link, []))
        else:
            groups[-1][1].append(link)
    items = []
    for link, subs in groups:
        sub = "<ol>" + "".join(f"<li>{x}</li>" for x in subs) + "</ol>" if subs else ""
        items.append(f"<li>{link}{sub}</li>")
    return '<nav class="toc"><strong>Contents</strong><ol>' + "".join(items) + "</ol></nav>"


def _clip_html(c: ClipRef) -> str:
    size = f' width="{int(c.width)}" height="{int(c.height)}"' if c.width and c.height else ""
    src = html.escape(c.src, quote=True)
    if c.mime.startswith("image/"):
        media = f'<img alt="{html.escape(c.title or c.src)}" src="{src}"{size}>'
    else:
        media = (
            f'<video{size} controls muted loop autoplay playsinline preload="auto">'
            f'<source src="{src}" type="{html.escape(c.mime)}">'
            f'<a href="{src}">{html.escape(c.src)}</a></video>'
        )
    title = f"<h4>{_inline_md(c.title)}</h4>" if c.title else ""
    cap = f"<figcaption>{_inline_md(c.caption)}</figcaption>" if c.caption else ""
    return f'<figure class="clip">{title}{media}{cap}</figure>'


def render_html(report: Report, regenerate: str = "") -> str:
    """The page (one HTML string; figures embedded, clips referenced relatively).

    ``regenerate``: an inline-Markdown line saying how to rebuild the page, shown under the
    header.
    """
    taken: set[str] = set()
    ids = [_slug(s.title, taken) for s in report.sections]
    note = HEADLINE_NOTE if report.headline_note is None else report.headline_note
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        "<title>puma-gym leaderboard</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>puma-gym leaderboard</h1>",
        f'<p class="meta">{_inline_md(report.header)}</p>',
    ]
    if regenerate:
        parts.append(f'<p class="meta">{_inline_md(regenerate)}</p>')
    if note:
        parts.append(f'<aside class="note">{_html_text(note)}</aside>')
    entries = [
        (s.level, sid, s.title)
        for s, sid in zip(report.sections, ids, strict=True)
        if s.level in (2, 3)
    ]
    if entries:
        parts.append(_toc(entries))
    for s, sid in zip(report.sections, ids, strict=True):
        tag = f"h{min(max(int(s.level), 1), 6)}"
        parts.append(f'<{tag} id="{sid}">{html.escape(s.title)}</{tag}>')
        if s.text:
            parts.append(_html_text(s.text))
        if s.table is not None and not s.table.empty:
            parts.append(html_table(s.table, s.headline))
        for f in s.figures:
            if f not in report.figures:
                raise KeyError(
                    f"section {s.title!r} names figure {f!r}, which is not in Report.figures "
                    f"({sorted(report.figures)})"
                )
            data = base64.b64encode(compact_png(report.figures[f])).decode("ascii")
            parts.append(
                f'<figure><img alt="{html.escape(f)}" src="data:image/png;base64,{data}"></figure>'
            )
        if s.clips:
            parts.append('<div class="clips">' + "".join(_clip_html(c) for c in s.clips) + "</div>")
    parts.append(f"<script>{_MEDIA_CHECK}</script>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
