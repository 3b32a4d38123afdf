"""The board as one self-contained HTML page: inline CSS and JS, inline SVG plots, no external assets.

Tables sort by clicking a header (numbers numerically, missing values last). Each (split, manifest)
group gets an SVG scatter of SR against ATE. The paper's rows are in their own, visibly marked
section and never in the plots or the ranked tables. The output is deterministic: fixed number
formats, no render time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from html import escape
from typing import Any

from lcvn_bench.leaderboard.board import (
    APART_HEADING,
    APART_NOTE,
    CHECKS_HEADING,
    CHECKS_NOTE,
    IMG_COLUMNS,
    NAV_COLUMNS,
    PAPER_HEADING,
    PAPER_JSON,
    SYNTHETIC,
    SYNTHETIC_NOTE,
    UNKNOWN_MARK,
    UNKNOWN_NOTE,
    Group,
    board_title,
    fmt,
    groups,
    note_of,
    protocol_line,
    value,
)
from lcvn_bench.leaderboard.entries import held_out_status, is_check
from lcvn_bench.leaderboard.paper import (
    TABLE1,
    TABLE1_HEADLINE,
    TABLE1_SPLITS,
    TABLE2,
    TABLE2_HEADLINE,
    TABLE2_METRICS,
    TABLE2_SPLIT,
    paper_rows,
)

CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",sans-serif;margin:2rem auto;max-width:84rem}
body{padding:0 1rem;color:#1b1f24;line-height:1.45}
h1{font-size:1.7rem;margin-bottom:.2rem}
h2{margin-top:2.2rem;border-bottom:1px solid #d0d7de;padding-bottom:.2rem}
table{border-collapse:collapse;margin:.6rem 0 1rem;font-size:.9rem}
th,td{padding:.3rem .55rem;border-bottom:1px solid #e5e8eb;text-align:right;white-space:nowrap}
th{background:#f3f5f7;cursor:pointer;user-select:none}
th.sorted-asc::after{content:" \\25B2"}
th.sorted-desc::after{content:" \\25BC"}
td.text,th.text{text-align:left}
th{white-space:normal;vertical-align:bottom}
td.method{white-space:normal;min-width:9rem;max-width:20rem}
code{font-size:.85em}
.note{color:#57606a;font-size:.9rem}
section.paper{background:#fbf7ec;border:2px dashed #b08900;padding:.4rem 1.2rem 1rem;margin-top:2.5rem}
section.paper h2{border-color:#b08900}
.banner{font-weight:600;color:#7a5b00}
.scroll{overflow-x:auto;max-width:100%}
svg{max-width:100%;height:auto}
@media (max-width:760px){body{margin:1rem auto;padding:0 .6rem}th,td{padding:.25rem .35rem}}
svg text{font-size:11px;fill:#1b1f24}
svg .axis{stroke:#57606a}
svg .grid{stroke:#e5e8eb}
svg .leader{stroke:#8c959f;stroke-width:.6}
svg circle{fill:#0969da;fill-opacity:.8}
"""

JS = """
(function(){
  function cell(tr,i){var td=tr.children[i];var v=td.getAttribute('data-v');return v===null?td.textContent:v;}
  document.querySelectorAll('table.sortable').forEach(function(table){
    var ths=table.querySelectorAll('thead th');
    ths.forEach(function(th,i){
      th.addEventListener('click',function(){
        var num=th.getAttribute('data-type')==='num';
        var asc=!th.classList.contains('sorted-asc');
        ths.forEach(function(o){o.classList.remove('sorted-asc','sorted-desc');});
        th.classList.add(asc?'sorted-asc':'sorted-desc');
        var body=table.tBodies[0];var rows=Array.prototype.slice.call(body.rows);
        rows.sort(function(a,b){
          var x=cell(a,i),y=cell(b,i);
          if(num){
            var ex=(x===''),ey=(y==='');if(ex||ey){return ex===ey?0:(ex?1:-1);}
            x=parseFloat(x);y=parseFloat(y);return asc?x-y:y-x;
          }
          return asc?x.localeCompare(y):y.localeCompare(x);
        });
        rows.forEach(function(r){body.appendChild(r);});
      });
    });
  });
})();
"""


def _num_attr(v: Any) -> str:
    """The sort key of a numeric cell: a fixed repr (deterministic), empty for missing."""
    if v is None:
        return ""
    return repr(float(v))


def _th(label: str, numeric: bool) -> str:
    cls = "" if numeric else ' class="text"'
    return f'<th data-type="{"num" if numeric else "text"}"{cls}>{escape(label)}</th>'


def _method_html(e: Mapping[str, Any], g: Group) -> str:
    m = e["method"]
    name = escape(g.label(e))
    url = m.get("url")
    if isinstance(url, str) and url.startswith("https://"):  # never javascript: or data: links
        name = f'<a href="{escape(url, quote=True)}" rel="nofollow noopener">{name}</a>'
    if m.get("uses_external_data"):
        name += " <small>(external data)</small>"
    if held_out_status(e) == "unknown" and not is_check(e):  # a check reads the answer anyway
        name += f' <span title="{escape(UNKNOWN_NOTE, quote=True)}">{UNKNOWN_MARK}</span>'
    note = note_of(e)
    if note:
        name += f" <small>({escape(note)})</small>"
    desc = m.get("description")
    title = f' title="{escape(desc, quote=True)}"' if isinstance(desc, str) and desc else ""
    return f'<td class="text method" data-v="{escape(g.label(e), quote=True)}"{title}>{name}</td>'


def _ranked_table(
    g: Group,
    entries: Sequence[Mapping[str, Any]],
    columns: Sequence[Any],
    with_date: bool,
    ranked: bool = True,
) -> str:
    head = [_th("#", True), _th("Method", False), *(_th(c.label, True) for c in columns)]
    if with_date:
        head.append(_th("Date", False))
    head.append(_th("Predictions", False))
    body = []
    for rank, e in enumerate(entries, start=1):
        shown = str(rank) if ranked else "—"
        tds = [f'<td data-v="{rank}">{shown}</td>', _method_html(e, g)]
        for c in columns:
            v = value(e, c.key)
            tds.append(f'<td data-v="{_num_attr(v)}">{escape(fmt(v, c.digits))}</td>')
        if with_date:
            tds.append(f'<td class="text">{escape(e["date"][:10])}</td>')
        tds.append(f'<td class="text"><code>{escape(e["predictions_sha256"][:12])}</code></td>')
        body.append("<tr>" + "".join(tds) + "</tr>")
    return (
        '<div class="scroll"><table class="sortable"><thead><tr>'
        + "".join(head)
        + "</tr></thead><tbody>\n"
        + "\n".join(body)
        + "\n</tbody></table></div>"
    )


def _nice_max(v: float) -> float:
    """A round axis maximum >= v (1, 2, 2.5 or 5 times a power of ten)."""
    if v <= 0 or not math.isfinite(v):
        return 1.0
    p = 10 ** math.floor(math.log10(v))
    for m in (1, 2, 2.5, 5, 10):
        if v <= m * p + 1e-12:
            return m * p
    return 10 * p


def _g(x: float) -> str:
    return f"{x:.1f}"


def scatter_svg(g: Group) -> str:
    """SR (y, 0..1) against ATE in metres (x, 0..nice max) for one group's ranked entries.

    Names are not written beside the points, where they overlap one another and the ticks: they
    form a legend right of the plot, one line each, in the points' vertical order, each joined to
    its point by a leader line; the picture widens to the longest name, so nothing is clipped."""
    left, top, pw, ph = 52, 14, 360, 246
    ates = [float(e["metrics"]["navigation"]["ate_m"]) for e in g.entries]
    xmax = _nice_max(max(ates) * 1.05 if ates else 1.0)
    points = []
    circles = []
    for e in g.entries:
        nav = e["metrics"]["navigation"]
        x = left + min(float(nav["ate_m"]) / xmax, 1.0) * pw
        y = top + ph - min(max(float(nav["sr"]), 0.0), 1.0) * ph
        points.append((x, y, g.label(e)))
        circles.append(
            f'<circle cx="{_g(x)}" cy="{_g(y)}" r="4.5"><title>{escape(g.label(e))}: SR {nav["sr"]:.3f}, '
            f"ATE {nav['ate_m']:.3f} m</title></circle>"
        )
    labels = place_labels(points, legend_x=left + pw + 18, top=top)
    longest = max((len(t) for *_, t in labels), default=0)
    w = int(left + pw + 18 + longest * CHAR_W + 12)
    h = int(max(top + ph + 40, (labels[-1][3] + 8) if labels else 0))
    parts = [
        f'<svg width="{w}" height="{h}" viewBox="0 0 {w} {h}" '
        f'role="img" aria-label="SR against ATE, {escape(g.title, quote=True)}">'
    ]
    for i in range(6):
        fx = i / 5
        x = left + fx * pw
        y = top + ph - fx * ph
        parts.append(f'<line class="grid" x1="{_g(x)}" y1="{top}" x2="{_g(x)}" y2="{top + ph}"/>')
        parts.append(f'<line class="grid" x1="{left}" y1="{_g(y)}" x2="{left + pw}" y2="{_g(y)}"/>')
        parts.append(f'<text x="{_g(x)}" y="{top + ph + 14}" text-anchor="middle">{xmax * fx:.3g}</text>')
        parts.append(f'<text x="{left - 6}" y="{_g(y + 4)}" text-anchor="end">{fx:.1f}</text>')
    parts.append(f'<line class="axis" x1="{left}" y1="{top + ph}" x2="{left + pw}" y2="{top + ph}"/>')
    parts.append(f'<line class="axis" x1="{left}" y1="{top}" x2="{left}" y2="{top + ph}"/>')
    parts.append(
        f'<text x="{_g(left + pw / 2)}" y="{top + ph + 34}" text-anchor="middle">'
        "ATE (m), lower is better</text>"
    )
    parts.append(
        f'<text x="14" y="{_g(top + ph / 2)}" text-anchor="middle" '
        f'transform="rotate(-90 14 {_g(top + ph / 2)})">SR, higher is better</text>'
    )
    for px, py, lx, ly, _ in labels:
        parts.append(
            f'<line class="leader" x1="{_g(px)}" y1="{_g(py)}" x2="{_g(lx - 3)}" y2="{_g(ly - 4)}"/>'
        )
    parts += circles
    for _, _, lx, ly, text in labels:
        parts.append(f'<text x="{_g(lx)}" y="{_g(ly)}" text-anchor="start">{escape(text)}</text>')
    parts.append("</svg>")
    return "".join(parts)


LABEL_H = 15  # px between two label baselines: an 11 px font's line box (ascent + descent) and a gap
CHAR_W = 6.2  # px per character of an 11 px label (an estimate: no font metrics in a static page)


def place_labels(
    points: Sequence[tuple[float, float, str]], *, legend_x: float, top: float
) -> list[tuple[float, float, float, float, str]]:
    """The scatter's legend: (point x, point y, label x, label baseline, text) per label.

    One line per method. Labels sit in one column at ``legend_x``, in the order of their points
    from top to bottom (methods at one point, ties within 6 px, one after the other, joined to that
    point), each as near its point's height as the lines above allow and at least ``LABEL_H``
    below the previous one: no two overlap, and none is on the plot's ticks or outside the
    picture on the left."""
    clusters: list[list[Any]] = []  # [x, y, names]
    for x, y, name in points:
        for c in clusters:
            if abs(c[0] - x) < 6 and abs(c[1] - y) < 6:
                c[2].append(name)
                break
        else:
            clusters.append([x, y, [name]])
    out = []
    prev = top + 10 - LABEL_H
    for x, y, names in sorted(clusters, key=lambda c: (c[1], c[0])):
        for name in names:
            ly = max(y + 4, prev + LABEL_H)
            out.append((x, y, legend_x, ly, name))
            prev = ly
    return out


def _paper_table(head: list[str], table: Any, headline: Any, fmt: str) -> str:
    """One sortable table of published rows: (method, k, values), the paper's selection in bold."""
    rows = []
    for method, k, vals in table:
        label = escape(method)
        if (method, k) in headline:
            label = f"<strong>{label}</strong>"
        tds = [
            f'<td class="text" data-v="{escape(method, quote=True)}">{label}</td>',
            f'<td data-v="{k}">{k}</td>',
        ]
        tds += [f'<td data-v="{v!r}">{fmt.format(v)}</td>' for v in vals]
        rows.append("<tr>" + "".join(tds) + "</tr>")
    return (
        '<div class="scroll"><table class="sortable paper-table"><thead><tr>'
        + "".join(head)
        + "</tr></thead><tbody>\n"
        + "\n".join(rows)
        + "\n</tbody></table></div>"
    )


def _paper_html() -> str:
    data = paper_rows()
    out = [
        '<section class="paper" id="paper">',
        f"<h2>{escape(PAPER_HEADING)}</h2>",
        f'<p class="banner">{escape(data["note"])}</p>',
        f'<p class="note">Source: <em>{escape(data["paper"]["title"])}</em> '
        f"({escape(data['paper']['authors'])}, {escape(data['paper']['date'])}). Rows as printed; "
        f"<code>{escape(PAPER_JSON)}</code> holds each value with its table and column. "
        "Bold: the configuration the paper selects.</p>",
        "<h3>Paper Table 1 (tab:planning_sota): navigation, as reported</h3>",
    ]
    head = [_th("Method (paper)", False), _th("k", True)]
    for s in TABLE1_SPLITS:
        head += [_th(f"{s} ATE", True), _th(f"{s} RPE", True), _th(f"{s} SR", True)]
    out.append(_paper_table(head, TABLE1, TABLE1_HEADLINE, "{:.2f}"))
    out.append(
        f"<h3>Paper Table 2 (tab:frame_generation): imagination on {escape(TABLE2_SPLIT)}, as reported</h3>"
    )
    head = [_th("Method (paper)", False), _th("k", True), *(_th(m, True) for m in TABLE2_METRICS)]
    out.append(_paper_table(head, TABLE2, TABLE2_HEADLINE, "{:.3f}"))
    out.append("</section>")
    return "\n".join(out)


def render_html(entries: Sequence[Mapping[str, Any]]) -> str:
    """The board as a self-contained HTML page (``leaderboard/index.html``)."""
    title = board_title(entries)
    body = [
        f"<h1>{escape(title)}</h1>",
        '<p class="note">Language-conditioned visual navigation: from one start frame and an instruction, '
        "predict the whole trajectory (and, optionally, imagine the frames along it). Scored with "
        f"<code>lcvn-bench score</code> under {escape(protocol_line(entries)).replace('`', '')}, length "
        "policy <code>hold</code>. Generated by <code>lcvn-bench leaderboard build</code> from "
        "<code>entries/</code>; click a column header to sort.</p>",
    ]
    gs = groups(entries)
    if any(g.synthetic for g in gs):
        body.append(f"<p><strong>{escape(SYNTHETIC.capitalize())}.</strong> {escape(SYNTHETIC_NOTE)}</p>")
    if not gs:
        body.append("<p><em>No scored entries yet.</em></p>")
    for g in gs:
        body.append(f"<h2>Navigation: {escape(g.title)}</h2>")
        body.append(
            f'<p class="note">Ground truth: manifest <code>{escape(g.manifest_sha256[:12])}</code>, '
            f"{g.n_episodes} episodes. Ranked by SR, then ATE.</p>"
        )
        body.append(_ranked_table(g, g.entries, NAV_COLUMNS, with_date=True))
        body.append(scatter_svg(g))
        if g.apart:
            body.append(f"<h3>{escape(APART_HEADING)}: {escape(g.title)}</h3>")
            body.append(f'<p class="note">{escape(APART_NOTE)}</p>')
            body.append(_ranked_table(g, g.apart, NAV_COLUMNS, with_date=True, ranked=False))
        if g.checks:
            body.append(f"<h3>{escape(CHECKS_HEADING)}: {escape(g.title)}</h3>")
            body.append(f'<p class="note">{escape(CHECKS_NOTE)}</p>')
            body.append(_ranked_table(g, g.checks, NAV_COLUMNS, with_date=True, ranked=False))
        if g.imagination:
            body.append(f"<h3>Imagination: {escape(g.title)}</h3>")
            body.append(_ranked_table(g, g.imagination, IMG_COLUMNS, with_date=False))
    if any(held_out_status(e) == "unknown" for g in gs for e in (*g.entries, *g.apart, *g.imagination)):
        body.append(f'<p class="note">{escape(UNKNOWN_NOTE)}</p>')
    body.append(_paper_html())
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{escape(title)}</title>\n"
        f"<style>{CSS.strip()}</style>\n</head>\n<body>\n"
        + "\n".join(body)
        + f"\n<script>{JS.strip()}</script>\n</body>\n</html>\n"
    )
