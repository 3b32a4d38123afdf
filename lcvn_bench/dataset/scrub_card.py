"""The HTML card of one trajectory: scrub through its frames with a slider while a marker moves along
its top-down path (what lerobot-dataset-viz shows with rerun, here in one self-contained page:
inline CSS, a few lines of script, the frames as data URIs; nothing fetched).

Every text that comes from the data (ids, recording paths, instructions, QA flags) is escaped; the
frame and path data travel as JSON inside a ``<script type="application/json">`` with ``</``
escaped, so no value can close the element.
"""

from __future__ import annotations

import base64
import html
import json
from typing import Any

import numpy as np

from lcvn_bench.dataset.inputs import ExportRow
from lcvn_bench.geometry import path_length
from lcvn_bench.records import STYLES

_VIEW = 400  # the path's SVG viewBox side
_PAD = 24

PRIVATE_NOTE = (
    "Private ground truth (the build's 06_private): the test split is published without these "
    "frames and poses. Do not share this card."
)


def _path_svg(xy: np.ndarray, yaw: np.ndarray, turns: list, stops: list) -> tuple[str, list[list[float]]]:
    """The path, north up, as SVG, and each pose's point in its viewBox (for the marker)."""
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = float(max(hi - lo)) or 1.0
    scale = (_VIEW - 2 * _PAD) / span
    centre = (lo + hi) / 2
    pts = [
        [round(_VIEW / 2 + (p[0] - centre[0]) * scale, 1), round(_VIEW / 2 - (p[1] - centre[1]) * scale, 1)]
        for p in xy
    ]

    def poly(seg: list[list[float]], style: str) -> str:
        return f"<polyline points='{' '.join(f'{x},{y}' for x, y in seg)}' fill='none' {style}/>"

    parts = [f"<rect x='0' y='0' width='{_VIEW}' height='{_VIEW}' fill='#fff' stroke='#bbb'/>"]
    if len(pts) > 1:
        parts.append(poly(pts, "stroke='#333' stroke-width='2'"))
    for a, b, label in turns:
        if b > a:
            parts.append(poly(pts[a : b + 1], "stroke='#e68200' stroke-width='5' opacity='0.8'"))
        x, y = pts[a]
        parts.append(f"<text x='{x + 6}' y='{y - 6}' class='ev turn'>{html.escape(label)}</text>")
    for a, b in stops:
        x, y = pts[min(a, len(pts) - 1)]
        parts.append(f"<rect x='{x - 5}' y='{y - 5}' width='10' height='10' fill='none' stroke='#c00'/>")
        parts.append(f"<text x='{x + 7}' y='{y + 12}' class='ev stop'>stop {a}-{b}</text>")
    (sx, sy), (ex, ey) = pts[0], pts[-1]
    hx, hy = sx + 18 * np.cos(yaw[0]), sy - 18 * np.sin(yaw[0])
    parts.append(f"<line x1='{sx}' y1='{sy}' x2='{hx:.1f}' y2='{hy:.1f}' stroke='#1e9e3c' stroke-width='3'/>")
    parts.append(f"<circle cx='{sx}' cy='{sy}' r='6' fill='#1e9e3c'/>")
    parts.append(f"<circle cx='{ex}' cy='{ey}' r='6' fill='#c81e1e'/>")
    parts.append(
        f"<circle id='pos' cx='{sx}' cy='{sy}' r='8' fill='none' stroke='#1565c0' stroke-width='3'/>"
    )
    base = float(10 ** np.floor(np.log10(span / 4)))
    bar = max(m * base for m in (1, 2, 5) if m * base <= span / 4)
    y = _VIEW - 10
    parts.append(
        f"<line x1='10' y1='{y}' x2='{10 + bar * scale:.1f}' y2='{y}' stroke='#000' stroke-width='3'/>"
    )
    parts.append(f"<text x='{14 + bar * scale:.1f}' y='{y + 4}' class='ev'>{bar:g} m</text>")
    svg = (
        f"<svg viewBox='0 0 {_VIEW} {_VIEW}' role='img' aria-label='top-down path, north up'>"
        + "".join(parts)
        + "</svg>"
    )
    return svg, pts


def card_page(row: ExportRow, events: Any, *, private: bool = False) -> str:
    """The card as one HTML page. ``events``: the path's turns and stops (``show.events_of``)."""
    t = row.traj
    n = len(t.frames_jpeg)
    has_path = t.has_answers and t.xy_m is not None and t.yaw_rad is not None and len(t.xy_m) > 0
    frames = [f"data:image/jpeg;base64,{base64.b64encode(j).decode()}" for j in t.frames_jpeg]
    if has_path:
        assert t.xy_m is not None and t.yaw_rad is not None  # has_path
        svg, pts = _path_svg(t.xy_m, t.yaw_rad, events.turns, events.stops)
        length = f"{path_length(t.xy_m):.1f} m"
    else:
        svg, pts = "<p class='withheld'>path withheld: this split is published without poses</p>", []
        length = "poses withheld"
    meta = (
        f"source {html.escape(t.source)} · split {html.escape(t.split or '-')} · {n} frames · {length}"
        f"<br><span class='rec'>recording {html.escape(t.recording_id)}</span>"
    )
    banner = f"<p class='private'>{html.escape(PRIVATE_NOTE)}</p>" if private else ""
    items = []
    for style in STYLES:
        st = t.instruction_status.get(style, "missing")
        flags = ", ".join(row.qa_flags.get(style) or [])
        producer = row.producer.get(style, "")
        items.append(
            f"<li><b>{style}</b> <span class='st {html.escape(st)}'>{html.escape(st)}</span>"
            + (f" <span class='prod'>{html.escape(producer)}</span>" if producer else "")
            + (f" <i class='flags'>QA: {html.escape(flags)}</i>" if flags else "")
            + f"<br>{html.escape(t.instructions.get(style) or '(no published text)')}</li>"
        )
    data = json.dumps({"frames": frames, "pts": pts}, separators=(",", ":")).replace("</", "<\\/")
    viewer = (
        "<div class='viewer'>"
        f"<figure><img id='frame' src='{frames[0] if frames else ''}' alt='frame'>"
        "<figcaption id='cap'></figcaption></figure>"
        f"<div class='path'>{svg}<p class='legend'>north up · start ● green (heading line), "
        "end ● red, turns orange, stops □, blue ring: the frame shown</p></div></div>"
        f"<div class='ctl'><button id='play' type='button'>▶ play</button>"
        f"<input id='scrub' type='range' min='0' max='{max(n - 1, 0)}' value='0' "
        "aria-label='frame'></div>"
    )
    body = (
        f"<h1>{html.escape(t.id)}</h1>{banner}<p class='meta'>{meta}</p>{viewer}"
        f"<h2>Instructions</h2><ul class='ins'>{''.join(items)}</ul>"
        f"<script type='application/json' id='card-data'>{data}</script><script>{_SCRIPT}</script>"
    )
    return _PAGE.replace("@TITLE@", html.escape(t.id)).replace("@BODY@", body)


_SCRIPT = """(function(){"use strict";
var D=JSON.parse(document.getElementById("card-data").textContent),F=D.frames,P=D.pts;
var s=document.getElementById("scrub"),img=document.getElementById("frame"),
cap=document.getElementById("cap"),pos=document.getElementById("pos"),
btn=document.getElementById("play"),timer=null;
function show(i){if(!F.length){cap.textContent="no frames";return;}img.src=F[i];
cap.textContent="frame "+i+" of "+(F.length-1)+(P.length?"":" (no pose: path withheld)");
if(pos&&P.length){var p=P[Math.min(i,P.length-1)];pos.setAttribute("cx",p[0]);pos.setAttribute("cy",p[1]);}}
s.addEventListener("input",function(){show(+s.value);});
btn.addEventListener("click",function(){
if(timer){clearInterval(timer);timer=null;btn.textContent="\\u25b6 play";return;}
btn.textContent="\\u275a\\u275a pause";timer=setInterval(function(){var i=(+s.value+1)%Math.max(F.length,1);
s.value=i;show(i);},250);});
show(0);})();"""

_PAGE = """<!doctype html><html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width,initial-scale=1"><title>@TITLE@</title><style>
body{font-family:system-ui,sans-serif;margin:0 auto;padding:12px 16px;max-width:1100px;color:#222}
h1{font-size:20px;margin:4px 0;font-family:ui-monospace,monospace;word-break:break-all}
h2{font-size:16px;margin:14px 0 6px}.meta{color:#555;font-size:14px;margin:4px 0 10px}
.rec{font-family:ui-monospace,monospace;font-size:12px;overflow-wrap:anywhere}
.private{background:#fde8e8;border:2px solid #c44;color:#900;padding:6px 10px;font-weight:600}
.viewer{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}
figure{margin:0;flex:1 1 320px;max-width:560px}figure img{width:100%;height:auto;display:block;
background:#eee;image-rendering:auto}figcaption{font-size:13px;color:#333;margin-top:4px}
.path{flex:1 1 300px;max-width:420px}.path svg{width:100%;height:auto;display:block}
.ev{font-size:11px;fill:#000}.turn{fill:#b25f00}.stop{fill:#c00}.legend{font-size:12px;color:#555}
.withheld{color:#777;border:1px dashed #bbb;padding:40px 10px;text-align:center}
.ctl{display:flex;gap:10px;align-items:center;margin:10px 0}.ctl input{flex:1}
.ins{padding-left:18px}.ins li{margin-bottom:8px;font-size:14px}.flags{color:#a60}
.prod{color:#666;font-size:12px}
.st{padding:1px 5px;border-radius:3px;color:#fff;font-size:12px}.draft{background:#999}
.accepted{background:#2a6}.edited{background:#27c}.rejected,.failed,.missing{background:#c44}
</style></head><body>@BODY@</body></html>
"""
