"""REPORT.html: the report as one self-contained page (figures embedded as base64 data URIs, inline style).

No server, no internet, no JavaScript library: the page opens from a file in any browser.  The meshcat pages
are linked (relative links: they sit in the same results folder).  A few lines of inline script only count,
once the page has loaded, the images that decoded and any script error, into ``<body data-images=...
data-errors=...>`` so a headless browser (``tests/studies/test_browser.py``) can check the page as drawn.

The studies' tables are markdown; :func:`markdown_to_html` renders the subset they use (headings,
paragraphs, ``*``/``-`` lists, pipe tables, ``code``, **bold**, *italic*, links).
"""
from __future__ import annotations

import base64
import html
import re
from pathlib import Path

STYLE = """
body{font:15px/1.45 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;color:#1d1d1f;max-width:1180px;
margin:0 auto;padding:0 24px 64px;background:#fff}
h1{font-size:1.7em;margin:1.2em 0 .3em}h2{border-bottom:2px solid #ddd;padding-bottom:.2em;margin-top:2em}
h3{margin-top:1.6em}h4,h5,h6{margin:1.2em 0 .4em}
table{border-collapse:collapse;margin:.6em 0 1em;font-size:.9em}
th,td{border:1px solid #ccc;padding:3px 7px;text-align:left;vertical-align:top}th{background:#f3f3f3}
tr:nth-child(even) td{background:#fafafa}
figure{margin:1.2em 0 2em}figure img{max-width:100%;height:auto;border:1px solid #eee}
figcaption{color:#444;font-size:.92em;margin-top:.3em}code{background:#f2f2f2;padding:0 3px;border-radius:3px}
nav ul{columns:2}.manifest td:first-child{white-space:nowrap}.muted{color:#666}
"""

# counts decoded images and script errors into the body's data attributes (read by the browser test)
CHECK_SCRIPT = """
window.__errors = [];
window.addEventListener('error', function (e) { window.__errors.push(String(e.message || e)); });
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var ok = imgs.filter(function (i) { return i.complete && i.naturalWidth > 0; }).length;
  document.body.setAttribute('data-images', ok + '/' + imgs.length);
  document.body.setAttribute('data-errors', String(window.__errors.length));
});
"""


INTRO = ("Every number under *ours* was computed by the run recorded in `manifest.json`; the *paper* column "
         "quotes the published value for comparison only. Where the papers used a live subject (seed 000), "
         "we simulate the experiment on our model of that subject.")


def paper_table(rows: list[dict]) -> list[str]:
    """Paper-vs-ours rows as a markdown table (the same in REPORT.md and REPORT.html)."""
    lines = ["| item | paper | ours | note |", "|---|---|---|---|"]
    for r in rows:
        cells = [str(r.get(k, "")).replace("|", "/").replace("\n", " ") for k in ("item", "paper", "ours", "note")]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _slug(text: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")[:60] or "section"


_SCHEME = re.compile(r"^([A-Za-z][A-Za-z0-9+.-]*):")
SAFE_SCHEMES = ("http", "https")      # besides relative and fragment links


def safe_href(url: str) -> str | None:
    """``url`` if a report may link to it (http(s), relative or a fragment), else None: a caption's
    ``[x](javascript:...)`` must not become a clickable script.  Checked as a browser reads it (entities
    decoded, control characters and blanks dropped)."""
    seen = re.sub(r"[\x00-\x20\x7f]", "", html.unescape(url))
    m = _SCHEME.match(seen)
    if m is None:
        return None if seen.startswith("\\") or ":" in seen.split("/", 1)[0] else url
    return url if m.group(1).lower() in SAFE_SCHEMES else None


def _link(m) -> str:
    label, url = m.group(1), html.unescape(m.group(2))
    href = safe_href(url)
    return label if href is None else f'<a href="{html.escape(href)}">{label}</a>'


def inline(text: str) -> str:
    """One line of markdown (code, bold, italic, links) as escaped HTML; a link other than http(s), relative or a
    fragment (:func:`safe_href`) keeps its text only."""
    out = []
    for i, part in enumerate(text.split("`")):
        if i % 2:
            out.append(f"<code>{html.escape(part)}</code>")
            continue
        s = html.escape(part, quote=False)
        s = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", _link, s)
        s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
        s = re.sub(r"(?<![\w*])\*(?!\s)([^*]+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", s)
        out.append(s)
    return "".join(out)


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _table_html(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{inline(c)}</th>" for c in header)
    body = "".join("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def markdown_to_html(md: str, level_offset: int = 0) -> str:
    """The markdown subset of the studies' tables as HTML; headings moved ``level_offset`` levels down."""
    lines, out, i = md.splitlines(), [], 0
    while i < len(lines):
        line = lines[i]
        if not line.strip():
            i += 1
            continue
        m = re.match(r"^(#{1,6})\s+(.*)$", line)
        if m:
            level = min(6, len(m.group(1)) + level_offset)
            out.append(f"<h{level}>{inline(m.group(2))}</h{level}>")
            i += 1
        elif line.lstrip().startswith("|") and i + 1 < len(lines) and re.match(r"^\s*\|?[\s:|-]+\|?\s*$", lines[i + 1]):
            header, rows, i = _cells(line), [], i + 2
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            out.append(_table_html(header, rows))
        elif re.match(r"^\s*[*-]\s+", line):
            items = []
            while i < len(lines) and lines[i].strip():
                if re.match(r"^\s*[*-]\s+", lines[i]):
                    items.append(re.sub(r"^\s*[*-]\s+", "", lines[i]))
                else:
                    items[-1] += " " + lines[i].strip()
                i += 1
            out.append("<ul>" + "".join(f"<li>{inline(t)}</li>" for t in items) + "</ul>")
        else:
            para = []
            while i < len(lines) and lines[i].strip() and not re.match(r"^(#{1,6}\s|\s*\||\s*[*-]\s)", lines[i]):
                para.append(lines[i].strip())
                i += 1
            if not para:                 # a lone '|' line that is not a table
                para, i = [line.strip()], i + 1
            out.append(f"<p>{inline(' '.join(para))}</p>")
    return "\n".join(out)


def data_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _manifest_html(manifest: dict) -> str:
    t = manifest.get("timings_s", {})
    rows = [("created", manifest.get("created", "")), ("git commit", manifest.get("git_commit", "")),
            ("configuration hash", manifest.get("config_hash", "")), ("platform", manifest.get("platform", "")),
            ("models", ", ".join(f"{k}: {v}" for k, v in (manifest.get("models") or {}).items())),
            ("total time", f"{t.get('total', float('nan')):.1f} s")]
    info = "".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(str(v))}</td></tr>" for k, v in rows)
    stages = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.1f}</td></tr>" for k, v in t.items() if k != "total")
    pkgs = ", ".join(f"{html.escape(k)} {html.escape(str(v))}" for k, v in (manifest.get("packages") or {}).items()
                     if v is not None)
    return (f'<table class="manifest">{info}</table><details><summary>time of each stage</summary>'
            f"<table><thead><tr><th>stage</th><th>s</th></tr></thead><tbody>{stages}</tbody></table></details>"
            f'<p class="muted">Packages: {pkgs}</p>')


def render_html(results: Path, sections, manifest: dict | None) -> str:
    """The whole page for ``sections`` (:func:`posturemap.pipeline.report.collect`) of the run ``manifest``."""
    results = Path(results)
    body = ["<h1>posturemap: results report</h1>", markdown_to_html(INTRO)]
    if manifest:
        body += ["<h2 id=\"run\">The run</h2>", _manifest_html(manifest)]
    toc = ['<li><a href="#run">The run</a></li>'] if manifest else []
    for sec in sections:
        sid = _slug(sec.folder)
        toc.append(f'<li><a href="#{sid}">{html.escape(sec.title)}</a></li>')
        body += [f'<h2 id="{sid}">{html.escape(sec.title)}</h2>',
                 f'<p class="muted">Files: <code>{html.escape(sec.folder)}/</code></p>']
        if sec.rows:
            body += ["<h3>Paper vs ours</h3>", markdown_to_html("\n".join(paper_table(sec.rows)))]
        if sec.pages:
            body.append("<h3>Interactive pages (meshcat)</h3><ul>" + "".join(
                f'<li><a href="{html.escape(p)}">{html.escape(p)}</a> (self-contained, opens without a server)</li>'
                for p in sec.pages) + "</ul>")
        if sec.figures:
            body.append("<h3>Figures</h3>")
            for png, caption in sec.figures:
                body.append(f'<figure id="{_slug(Path(png).stem)}-{sid}"><img src="{data_uri(results / png)}" '
                            f'alt="{html.escape(caption)}"><figcaption>{inline(caption)} '
                            f'<span class="muted">(<code>{html.escape(png)}</code>)</span></figcaption></figure>')
        if sec.tables:
            body.append("<h3>Tables</h3>")
            for name, text in sec.tables:
                body += [markdown_to_html(text, level_offset=3),
                         f'<p class="muted">(<code>{html.escape(name)}</code>)</p>']
    nav = "<nav><ul>" + "".join(toc) + "</ul></nav>"
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>posturemap: results report</title><style>{STYLE}</style><script>{CHECK_SCRIPT}</script>"
            f"</head>\n<body>\n{body[0]}\n{body[1]}\n{nav}\n" + "\n".join(body[2:]) + "\n</body></html>\n")
