"""``lcvn-bench show DATASET --index``: a browsable, sortable, filterable index of a whole dataset.

Built for the full size (~40,000 trajectories): the page is one static ``index.html`` with a small
script, the table data in ``rows.js`` (ids, statuses, QA flags, texts: no images inline), and one
small JPEG per trajectory under ``img/`` (a top-down sketch of the path, north up, then a strip of
frames). The page draws only the rows of the current page, and the browser loads their images
lazily, so opening the index costs the data file, not 40,000 images.

Images are named by a digest of what they show, so a re-run writes only the images of trajectories
that changed (or are new) and deletes the ones no row names any more. The shards are read in chunks
of row groups, each drawn by a worker (``workers``), results gathered in dataset order.
"""

from __future__ import annotations

import html
import io
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.atomic import atomic_write_bytes
from lcvn_bench.errors import UsageError
from lcvn_bench.hashing import sha256_bytes
from lcvn_bench.records import SPLITS, STYLES

#: Bump when the drawing changes: every image is then drawn again.
IMAGE_VERSION = 1
STRIP_FRAMES = 5
FRAME_W, FRAME_H = 64, 48
MAP_PX = 48
ROW_GROUPS_PER_JOB = 8  # a job draws 8 row groups (~128 trajectories)
_COLUMNS = ["id", "source", "recording_id", "split", "frames", "position_m", "yaw_rad", "instructions",
            "instruction_status", "instruction_producer", "qa_flags", "step_scale_m", "parent_traj_id",
            "segment_start"]  # fmt: skip
#: Bump when the card page changes: every card is then written again.
CARD_VERSION = 1
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


@dataclass(frozen=True)
class _Job:
    shard: str
    row_groups: tuple[int, ...]
    img_dir: str
    cards: bool = True


def image_name(traj_id: str, digest: str) -> str:
    """A file-system-safe name that changes whenever the image's content would."""
    return f"{_SAFE.sub('_', traj_id)[:80]}.{digest[:12]}.jpg"


def _pick(n: int) -> list[int]:
    return sorted(set(np.linspace(0, n - 1, min(n, STRIP_FRAMES)).round().astype(int).tolist())) if n else []


def _sketch(d: Any, xy: np.ndarray | None) -> None:
    """The path in a MAP_PX square: north up, start green, end red (the cards' conventions)."""
    d.rectangle((0, 0, MAP_PX - 1, FRAME_H - 1), outline=(200, 200, 200))
    if xy is None or len(xy) < 2:
        d.line((8, 8, MAP_PX - 8, FRAME_H - 8), fill=(190, 190, 190), width=1)  # withheld / no path
        return
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = float(max(hi - lo)) or 1.0
    s = (min(MAP_PX, FRAME_H) - 10) / span
    c = (lo + hi) / 2
    pts = [(MAP_PX / 2 + (p[0] - c[0]) * s, FRAME_H / 2 - (p[1] - c[1]) * s) for p in xy]
    d.line(pts, fill=(40, 40, 40), width=2)
    for (x, y), rgb in ((pts[0], (30, 160, 60)), (pts[-1], (200, 30, 30))):
        d.ellipse((x - 3, y - 3, x + 3, y + 3), fill=rgb)


def draw_strip(frames: list[bytes], xy: np.ndarray | None) -> bytes:
    """The index image of one trajectory: path sketch + up to STRIP_FRAMES frames, as JPEG."""
    from PIL import Image, ImageDraw

    pick = _pick(len(frames))
    img = Image.new("RGB", (MAP_PX + 2 + STRIP_FRAMES * (FRAME_W + 2), FRAME_H), (255, 255, 255))
    _sketch(ImageDraw.Draw(img), xy)
    for k, i in enumerate(pick):
        with Image.open(io.BytesIO(frames[i])) as im:
            im.draft("RGB", (FRAME_W, FRAME_H))  # JPEG: decode at a reduced scale directly
            img.paste(im.convert("RGB").resize((FRAME_W, FRAME_H)), (MAP_PX + 2 + k * (FRAME_W + 2), 0))
    buf = io.BytesIO()
    img.save(buf, format="JPEG", quality=80)
    return buf.getvalue()


def _card(r: dict[str, Any], image_key: str, card_dir: Path) -> str:
    """The row's HTML card (``show --out X.html``: a slider through every frame, the frame's place
    on the path), written unless an identical one exists; returns its file name."""
    text = {k: r[k] for k in ("source", "recording_id", "split", "instructions", "instruction_status",
                              "instruction_producer", "qa_flags")}  # fmt: skip
    key = sha256_bytes(
        json.dumps([CARD_VERSION, image_key, len(r["frames"] or []), text], sort_keys=True).encode()
        + b"".join(sha256_bytes(f["bytes"]).encode() for f in (r["frames"] or []) if f and f.get("bytes"))
    )
    name = image_name(r["id"], key)[: -len(".jpg")] + ".html"
    path = card_dir / name
    if not path.is_file():
        from lcvn_bench.dataset.rows import from_dataset_row
        from lcvn_bench.dataset.show import card_html

        atomic_write_bytes(path, card_html(from_dataset_row(r)).encode("utf-8"))
    return name


def _record(r: dict[str, Any], img_dir: Path, cards: bool = True) -> list[Any]:
    """One row of rows.js; draws the row's image (and card) unless an identical one exists."""
    frames = [f["bytes"] for f in (r["frames"] or []) if f and f.get("bytes")]
    pos = r["position_m"]
    xy = np.asarray(pos, dtype=np.float64).reshape(-1, 2) if pos else None
    pick = _pick(len(frames))
    key = sha256_bytes(
        json.dumps([IMAGE_VERSION, None if xy is None else np.round(xy, 2).tolist()]).encode()
        + b"".join(sha256_bytes(frames[i]).encode() for i in pick)
    )
    name = image_name(r["id"], key)
    path = img_dir / name
    if not path.is_file():
        atomic_write_bytes(path, draw_strip(frames, xy))
    card = _card(r, key, img_dir.parent / "cards") if cards else None
    length = round(float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()), 1) if xy is not None else None
    ins, status, flags = r["instructions"] or {}, r["instruction_status"] or {}, r["qa_flags"] or {}
    return [
        r["id"],
        r["source"],
        r["split"],
        r["recording_id"],
        len(pos) if pos else len(frames),
        length,
        name,
        [status.get(s) or "missing" for s in STYLES],
        [ins.get(s) or "" for s in STYLES],
        [list(flags.get(s) or []) for s in STYLES],
        card,
    ]


def _draw_job(job: _Job) -> list[list[Any]]:
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(job.shard)
    out = []
    for g in job.row_groups:
        for r in pf.read_row_group(g, columns=_COLUMNS).to_pylist():
            out.append(_record(r, Path(job.img_dir), job.cards))
    return out


def write_index(
    dataset_dir: str | Path,
    out_dir: str | Path,
    split: str | None = None,
    *,
    limit: int | None = None,
    workers: int = 1,
    cards: bool = True,
) -> Path:
    """Write ``out_dir/index.html`` (+ ``rows.js``, ``img/``, and with ``cards`` one HTML card per
    trajectory under ``cards/``, which the rows link to) for one split or all; returns its path."""
    import pyarrow.parquet as pq

    from lcvn_bench.dataset.rows import shard_files
    from lcvn_bench.executor import ExecutorConfig, map_ordered
    from lcvn_bench.progress import track
    from lcvn_bench.tables import DATASET

    ds = Path(dataset_dir)
    if split is not None and split not in SPLITS:
        raise UsageError(f"unknown split '{split}'", hint=f"use one of {', '.join(SPLITS)}")
    out = Path(out_dir)
    img_dir = out / "img"
    img_dir.mkdir(parents=True, exist_ok=True)
    if cards:
        (out / "cards").mkdir(exist_ok=True)
    jobs: list[_Job] = []
    for s in [split] if split else list(SPLITS):
        for f in shard_files(ds, s):
            pf = pq.ParquetFile(f)
            if pf.schema_arrow.names != DATASET.names:
                raise UsageError(f"{f}: not a dataset shard of this schema", hint="re-run the export")
            groups = list(range(pf.num_row_groups))
            for i in range(0, len(groups), ROW_GROUPS_PER_JOB):
                jobs.append(_Job(str(f), tuple(groups[i : i + ROW_GROUPS_PER_JOB]), str(img_dir), cards))
    rows: list[list[Any]] = []
    results = map_ordered(_draw_job, jobs, ExecutorConfig(workers=max(1, workers)))
    for part in track(results, total=len(jobs), label="index"):
        rows += part
        if limit is not None and len(rows) >= limit:
            rows = rows[:limit]
            break
    named = {r[6] for r in rows} | {r[10] for r in rows if r[10]}
    if limit is None:  # images and cards of trajectories that changed or left the dataset
        for p in [*img_dir.glob("*.jpg"), *(out / "cards").glob("*.html")]:
            if p.name not in named:
                p.unlink()
    data = {"styles": list(STYLES), "splits": list(SPLITS), "rows": rows}
    payload = json.dumps(data, separators=(",", ":"), ensure_ascii=True).replace("</", "<\\/")
    atomic_write_bytes(out / "rows.js", f"window.LCVN_INDEX={payload};\n".encode())
    title = f"LCVN {split or 'all splits'}: {len(rows):,} trajectories"
    atomic_write_bytes(out / "index.html", _page(title, ds).encode("utf-8"))
    return out / "index.html"


def _page(title: str, ds: Path) -> str:
    t = html.escape(title)
    return _TEMPLATE.replace("@TITLE@", t).replace("@DATASET@", html.escape(str(ds)))


_TEMPLATE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width,initial-scale=1">
<title>@TITLE@</title>
<style>
body{font-family:system-ui,sans-serif;margin:0;padding:12px 16px;color:#222;max-width:1500px}
h1{font-size:20px;margin:4px 0 10px}
#bar{display:flex;flex-wrap:wrap;gap:8px;align-items:center;margin-bottom:8px}
#bar input[type=search]{flex:1 1 220px;padding:5px}
#bar select,#bar button{padding:4px}
#count{color:#555;font-size:13px}
table{border-collapse:collapse;width:100%;table-layout:fixed}
th,td{border-bottom:1px solid #e4e4e4;padding:5px 6px;vertical-align:top;font-size:13px;text-align:left}
th{background:#f4f4f4;cursor:pointer;user-select:none;white-space:nowrap;overflow:hidden}
th.sorted::after{content:attr(data-dir);margin-left:4px;color:#27c}
col.c-img{width:384px}col.c-id{width:250px}
td img{display:block;max-width:100%;height:auto}
.id{font-family:ui-monospace,monospace;font-size:12px;word-break:break-all}
.id a{color:#1558b0}
.meta{color:#666;font-size:12px;overflow-wrap:anywhere;word-break:break-all}
td{overflow:hidden;overflow-wrap:anywhere}
.st{padding:0 5px;border-radius:3px;color:#fff;font-size:11px;margin-right:4px}
.draft{background:#999}.accepted{background:#2a6}.edited{background:#27c}
.rejected,.failed,.missing{background:#c44}
.flags{color:#a60;font-size:11px}
.ins div{margin-bottom:3px}
#pager{margin:10px 0;display:flex;gap:8px;align-items:center}
@media (max-width:900px){
 table,thead,tbody,tr,td{display:block;width:100%}
 colgroup,thead{display:none}
 tr{border-bottom:2px solid #ddd;padding:6px 0}
 td{border:0;padding:3px 0}
}
</style></head><body>
<h1>@TITLE@</h1>
<div id="bar">
<input type="search" id="q" placeholder="search id, recording or instruction text">
<select id="f-source"><option value="">all sources</option></select>
<select id="f-split"><option value="">all splits</option></select>
<select id="f-status"><option value="">any status</option></select>
<select id="f-flag"><option value="">any QA flags</option><option value="-">no QA flag</option>
<option value="+">some QA flag</option></select>
<select id="sort">
<option value="id">sort: id</option><option value="source">sort: source</option>
<option value="split">sort: split</option><option value="frames">sort: frames</option>
<option value="length">sort: length</option><option value="flags">sort: QA flags</option>
<option value="status">sort: status</option></select>
<button id="dir" title="ascending / descending">&#8593;</button>
<span id="count"></span>
</div>
<table><colgroup><col class="c-img"><col class="c-id"><col></colgroup>
<thead><tr><th data-k="length">path &amp; frames</th><th data-k="id">trajectory</th>
<th data-k="status">instructions</th></tr></thead><tbody id="rows"></tbody></table>
<div id="pager"><button id="prev">&#8592; previous</button><span id="page"></span>
<button id="next">next &#8594;</button></div>
<p class="meta">Dataset: @DATASET@. Each id opens the trajectory's card (every frame with a
slider, its place on the path); the same card: <code>lcvn-bench show DATASET ID --out card.html</code></p>
<script src="rows.js"></script>
<script>
(function(){
"use strict";
var D=window.LCVN_INDEX, S=D.styles, PAGE=50;
var rows=D.rows.map(function(r){
  var codes=[];r[9].forEach(function(fl){fl.forEach(function(f){codes.push(f.split(":")[0]);});});
  return {id:r[0],source:r[1],split:r[2],rec:r[3],frames:r[4],length:r[5],img:r[6],status:r[7],
    text:r[8],flags:r[9],card:r[10],codes:codes,hay:(r[0]+" "+r[3]+" "+r[8].join(" ")).toLowerCase()};
});
function $(id){return document.getElementById(id);}
function uniq(f){var s={};rows.forEach(function(r){[].concat(f(r)).forEach(function(v){s[v]=1;});});
  return Object.keys(s).sort();}
function fill(sel,vals,label){vals.forEach(function(v){var o=document.createElement("option");
  o.value=v;o.textContent=label?label(v):v;sel.appendChild(o);});}
fill($("f-source"),uniq(function(r){return r.source;}));
fill($("f-split"),uniq(function(r){return r.split;}));
fill($("f-status"),uniq(function(r){return r.status;}),function(v){return "some style "+v;});
fill($("f-flag"),uniq(function(r){return r.codes;}),function(v){return "flag "+v;});
var state={page:0,key:"id",asc:true}, view=rows;
var rank={failed:0,rejected:1,missing:2,draft:3,edited:4,accepted:5};
function keyOf(r,k){
  if(k==="flags")return r.codes.length;
  if(k==="status")return Math.min.apply(null,r.status.map(function(s){return s in rank?rank[s]:9;}));
  if(k==="length")return r.length===null?-1:r.length;
  return r[k];}
function apply(){
  var q=$("q").value.trim().toLowerCase(), src=$("f-source").value, sp=$("f-split").value,
      st=$("f-status").value, fl=$("f-flag").value;
  view=rows.filter(function(r){
    if(src&&r.source!==src)return false;
    if(sp&&r.split!==sp)return false;
    if(st&&r.status.indexOf(st)<0)return false;
    if(fl==="-"&&r.codes.length)return false;
    if(fl==="+"&&!r.codes.length)return false;
    if(fl&&fl!=="-"&&fl!=="+"&&r.codes.indexOf(fl)<0)return false;
    return !q||r.hay.indexOf(q)>=0;});
  var k=state.key, sgn=state.asc?1:-1;
  view.sort(function(a,b){var x=keyOf(a,k),y=keyOf(b,k);
    return (x<y?-1:x>y?1:(a.id<b.id?-1:a.id>b.id?1:0))*sgn;});
  state.page=0;render();}
function el(tag,cls,text){var e=document.createElement(tag);if(cls)e.className=cls;
  if(text!==undefined)e.textContent=text;return e;}
function render(){
  var tb=$("rows"),n=view.length,pages=Math.max(1,Math.ceil(n/PAGE));
  state.page=Math.min(state.page,pages-1);tb.textContent="";
  view.slice(state.page*PAGE,(state.page+1)*PAGE).forEach(function(r){
    var tr=el("tr"),a=el("td"),b=el("td"),c=el("td","ins"),img=el("img");
    img.loading="lazy";img.decoding="async";img.src="img/"+encodeURIComponent(r.img);
    img.alt="path and frames of "+r.id;img.width=380;img.height=48;a.appendChild(img);
    var idv=el("div","id");
    if(r.card){var ln=el("a",null,r.id);ln.href="cards/"+encodeURIComponent(r.card);
      ln.title="the card: frames with a slider, the path";idv.appendChild(ln);}
    else idv.textContent=r.id;
    b.appendChild(idv);
    b.appendChild(el("div","meta",r.source+" \\u00b7 "+r.split+" \\u00b7 "+r.frames+" frames \\u00b7 "+
      (r.length===null?"path withheld":r.length+"\\u00a0m")));
    b.appendChild(el("div","meta",r.rec));
    S.forEach(function(s,i){var d=el("div");d.appendChild(el("span","st "+r.status[i],s+": "+r.status[i]));
      d.appendChild(document.createTextNode(r.text[i]));
      if(r.flags[i].length)d.appendChild(el("div","flags","QA: "+r.flags[i].join("; ")));
      c.appendChild(d);});
    tr.appendChild(a);tr.appendChild(b);tr.appendChild(c);tb.appendChild(tr);});
  $("count").textContent=n.toLocaleString()+" of "+rows.length.toLocaleString()+" trajectories";
  $("page").textContent="page "+(state.page+1)+" of "+pages;
  $("prev").disabled=state.page===0;$("next").disabled=state.page>=pages-1;
  [].forEach.call(document.querySelectorAll("th"),function(th){
    var on=th.getAttribute("data-k")===state.key;th.className=on?"sorted":"";
    th.setAttribute("data-dir",state.asc?"\\u2191":"\\u2193");});
  $("dir").innerHTML=state.asc?"&#8593;":"&#8595;";}
var CTL={q:"q",source:"f-source",split:"f-split",status:"f-status",flag:"f-flag",sort:"sort"};
function fromHash(){  // index.html#split=val_seen&flag=turn_missing&sort=length&desc: a view to share
  var h=new URLSearchParams(location.hash.slice(1));
  Object.keys(CTL).forEach(function(k){if(h.has(k))$(CTL[k]).value=h.get(k);});
  state.key=$("sort").value;state.asc=!h.has("desc");}
function toHash(){var h=new URLSearchParams();
  Object.keys(CTL).forEach(function(k){var v=$(CTL[k]).value;if(v&&!(k==="sort"&&v==="id"))h.set(k,v);});
  if(!state.asc)h.set("desc","");history.replaceState(null,"","#"+h.toString());}
["q","f-source","f-split","f-status","f-flag"].forEach(function(id){
  $(id).addEventListener("input",function(){apply();toHash();});});
$("sort").addEventListener("change",function(){state.key=this.value;apply();toHash();});
$("dir").addEventListener("click",function(){state.asc=!state.asc;apply();toHash();});
[].forEach.call(document.querySelectorAll("th"),function(th){th.addEventListener("click",function(){
  var k=th.getAttribute("data-k");if(state.key===k)state.asc=!state.asc;else{state.key=k;state.asc=true;}
  $("sort").value=k;apply();toHash();});});
$("prev").addEventListener("click",function(){state.page--;render();window.scrollTo(0,0);});
$("next").addEventListener("click",function(){state.page++;render();window.scrollTo(0,0);});
fromHash();apply();
})();
</script></body></html>
"""
