"""``lcvn-bench show``: one trajectory as a PNG (or an HTML card), and a browsable HTML index of a split.

The card has a strip of frames, the top-down path (north up, metres, start/end, turn events and stops
marked), the three instructions with their status and QA flags, source and split. Turns and stops come
from ``lcvn_bench.annotate.metadata`` (the same events the instruction drafts are written from); a
simple yaw-change rule is used where that module is not installed. Drawn with Pillow (matplotlib is
not a dependency).
"""

from __future__ import annotations

import io
import textwrap
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq

from lcvn_bench.atomic import atomic_write_bytes
from lcvn_bench.dataset.inputs import ExportRow
from lcvn_bench.dataset.rows import from_dataset_row
from lcvn_bench.errors import UsageError
from lcvn_bench.geometry import path_length, wrap
from lcvn_bench.records import SPLITS, STYLES

STATUS_COLOURS = {
    "draft": (150, 150, 150),
    "failed": (200, 60, 60),
    "accepted": (40, 150, 60),
    "edited": (40, 110, 200),
    "rejected": (200, 60, 60),
}


@dataclass
class Events:
    turns: list[tuple[int, int, str]] = field(default_factory=list)  # (start, end, "left 90°")
    stops: list[tuple[int, int]] = field(default_factory=list)  # frame ranges standing still


def events_of(xy_m: np.ndarray, yaw_rad: np.ndarray, step_scale_m: float) -> Events:
    ev = Events()
    try:
        from lcvn_bench.annotate.metadata import compute_metadata
    except ImportError:
        return _simple_events(xy_m, yaw_rad, step_scale_m)
    meta = compute_metadata(xy_m, yaw_rad, step_scale_m=step_scale_m)
    for t in meta.turns:
        ev.turns.append((t.start_frame, t.end_frame, f"{t.direction} {abs(t.angle_deg):.0f}°"))
    ev.stops = [(p.start_frame, p.end_frame) for p in meta.pauses]
    return ev


def _simple_events(xy: np.ndarray, yaw: np.ndarray, step_scale_m: float) -> Events:
    """Fallback: turning where the heading changes by more than 30° within 4 frames; stops where the
    step is under 15% of the source's mean step."""
    ev = Events()
    n = len(yaw)
    i = 0
    while i < n - 1:
        j = min(n - 1, i + 4)
        d = float(wrap(yaw[j] - yaw[i]))
        if abs(d) > np.radians(30):
            ev.turns.append((i, j, f"{'left' if d > 0 else 'right'} {abs(np.degrees(d)):.0f}°"))
            i = j
        else:
            i += 1
    step = np.linalg.norm(np.diff(xy, axis=0), axis=1) if n > 1 else np.zeros(0)
    still = step < 0.15 * step_scale_m
    k = 0
    while k < len(still):
        if still[k]:
            e = k
            while e + 1 < len(still) and still[e + 1]:
                e += 1
            ev.stops.append((k, e + 1))
            k = e + 1
        else:
            k += 1
    return ev


# ----------------------------------------------------------------------------------------------------
# Finding a trajectory


def _dataset_dir(target: Path) -> Path | None:
    if (target / "data").is_dir() and (target / "README.md").is_file():
        return target
    if (target / "06_dataset" / "data").is_dir():
        return target / "06_dataset"
    return None


def find_row(target: str | Path, traj_id: str, *, private: bool = False) -> ExportRow:
    """The trajectory ``traj_id`` from an exported dataset, a work directory or a trajectory store;
    with ``private``, a test trajectory's private ground truth (06_private) where there is one."""
    return locate_row(target, traj_id, private=private)[0]


def locate_row(target: str | Path, traj_id: str, *, private: bool = False) -> tuple[ExportRow, bool]:
    """``find_row`` and whether the row is private ground truth (from 06_private). Only public
    data is read unless ``private`` is asked for."""
    target = Path(target)
    if not target.exists():
        raise UsageError(f"{target}: no such dataset, work directory or store")
    ds = _dataset_dir(target)
    row: ExportRow | None = None
    if ds is not None:
        for f in sorted((ds / "data").glob("*.parquet")):
            t = pq.read_table(f, filters=pc.field("id") == traj_id)
            if t.num_rows:
                row = from_dataset_row(t.to_pylist()[0])
                break
    # the test split is published without answers: the work directory's private copy has them,
    # read only on request (a card of it must not be mistaken for public data)
    priv = target / "06_private"
    from_private = False
    if private and (row is None or not row.traj.has_answers):
        if not priv.is_dir():
            raise UsageError(
                f"{target}: no 06_private/ here (--private reads a build's private ground truth)",
                hint="give the build work directory, not its 06_dataset",
            )
        for f in sorted(priv.glob("*-full-*.parquet")):
            t = pq.read_table(f, filters=pc.field("id") == traj_id)
            if t.num_rows:
                row = from_dataset_row(t.to_pylist()[0])
                from_private = True
    if row is None:
        row = _from_build(target, traj_id)
    if row is None:
        raise UsageError(
            f"{target}: no trajectory '{traj_id}'",
            hint="ids are listed in 05_splits/*.txt; `lcvn-bench show DATASET --index` lists a split",
        )
    return row, from_private


def _from_build(target: Path, traj_id: str) -> ExportRow | None:
    """Before export: a segment from the work directory, or a processed trajectory from a store."""
    from lcvn_bench.dataset.inputs import ParentStore, iter_rows, load_instructions, load_segments
    from lcvn_bench.records import BenchmarkTrajectory

    store = target / "01_trajectories" if (target / "01_trajectories").is_dir() else target
    try:
        parents = ParentStore(store)
    except Exception:
        return None
    seg_path = target / "02_segments" / "segments.parquet"
    if seg_path.is_file():
        segs = load_segments(seg_path)
        if traj_id in segs:
            ins_path = next(
                (
                    p
                    for p in (
                        target / "04_verified" / "instructions.parquet",
                        target / "03_drafts" / "instructions.parquet",
                    )
                    if p.is_file()
                ),
                None,
            )
            return next(
                iter_rows([traj_id], _split_of(target, traj_id), segs, parents, load_instructions(ins_path))
            )
    if traj_id in parents:
        t = parents.get(traj_id)
        return ExportRow(
            BenchmarkTrajectory(
                t.traj_id,
                t.source,
                t.recording_id,
                "",
                t.xy_m,
                t.yaw_rad,
                t.frames_jpeg,
                t.step_scale_m,
                parent_traj_id=t.traj_id,
            )
        )
    return None


def _split_of(target: Path, traj_id: str) -> str:
    for s in SPLITS:
        p = target / "05_splits" / f"{s}.txt"
        if p.is_file() and traj_id in p.read_text().split():
            return s
    return ""


# ----------------------------------------------------------------------------------------------------
# Drawing


def _font(size: int) -> Any:
    from PIL import ImageFont

    for name in ("DejaVuSans.ttf", "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"):
        try:
            return ImageFont.truetype(name, size)
        except OSError:
            continue
    return (
        ImageFont.load_default(size=size) if hasattr(ImageFont, "load_default") else ImageFont.load_default()
    )


def _decode(jpeg: bytes) -> Any:
    from PIL import Image

    return Image.open(io.BytesIO(jpeg)).convert("RGB")


def draw_card(row: ExportRow, *, max_frames: int = 10, thumb_w: int = 160, private: bool = False) -> Any:
    """The card as a PIL image; ``private`` marks it as private ground truth (a red band)."""
    from PIL import Image, ImageDraw

    t = row.traj
    n = len(t.frames_jpeg)
    pick = sorted(set(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int).tolist())) if n else []
    first = _decode(t.frames_jpeg[0]) if n else Image.new("RGB", (4, 3))
    thumb_h = max(1, round(thumb_w * first.height / max(first.width, 1)))
    W = max(1100, len(pick) * (thumb_w + 6) + 20)
    plot = 420
    band = 30 if private else 0
    H = band + 60 + thumb_h + 30 + plot + 40
    img = Image.new("RGB", (W, H), (255, 255, 255))
    d = ImageDraw.Draw(img)
    f_big, f, f_small = _font(18), _font(14), _font(11)

    has = t.has_answers and t.xy_m is not None and t.yaw_rad is not None
    length = f"{path_length(t.xy_m):.1f} m" if has and t.xy_m is not None else "poses withheld"
    if private:
        from lcvn_bench.dataset.scrub_card import PRIVATE_NOTE

        d.rectangle((0, 0, W, band - 4), fill=(200, 40, 40))
        d.text((10, 6), "PRIVATE  " + PRIVATE_NOTE, fill=(255, 255, 255), font=f)
    d.text((10, 8 + band), t.id, fill=(0, 0, 0), font=f_big)
    d.text(
        (10, 34 + band),
        f"source {t.source}   split {t.split or '-'}   recording {t.recording_id}   {n} frames   {length}",
        fill=(60, 60, 60),
        font=f,
    )
    y0 = 60 + band
    for k, i in enumerate(pick):
        im = _decode(t.frames_jpeg[i]).resize((thumb_w, thumb_h))
        x = 10 + k * (thumb_w + 6)
        img.paste(im, (x, y0))
        d.text((x + 3, y0 + thumb_h + 2), f"#{i}", fill=(0, 0, 0), font=f_small)
    py = y0 + thumb_h + 30
    _draw_path(d, row, (10, py, 10 + plot, py + plot), f_small)
    _draw_text(d, row, (plot + 40, py, W - 10, H - 10), f, f_small)
    return img


def _draw_path(d: Any, row: ExportRow, box: tuple[int, int, int, int], font: Any) -> None:
    x0, y0, x1, y1 = box
    d.rectangle(box, outline=(180, 180, 180))
    t = row.traj
    if not t.has_answers or t.xy_m is None or t.yaw_rad is None or len(t.xy_m) == 0:
        for k, line in enumerate(
            ("path withheld (test split without answers)", "--private draws the private ground truth")
        ):
            d.text((x0 + 10, y0 + 10 + 16 * k), line, fill=(120, 120, 120), font=font)
        return
    xy, yaw = t.xy_m, t.yaw_rad
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = float(max(hi - lo)) or 1.0
    pad = 30
    scale = (x1 - x0 - 2 * pad) / span
    centre = (lo + hi) / 2

    def px(p: np.ndarray) -> tuple[float, float]:  # world x right, world y up (north up)
        return (
            x0 + (x1 - x0) / 2 + (p[0] - centre[0]) * scale,
            y0 + (y1 - y0) / 2 - (p[1] - centre[1]) * scale,
        )

    pts = [px(p) for p in xy]
    if len(pts) > 1:
        d.line(pts, fill=(40, 40, 40), width=2)
    ev = events_of(xy, yaw, t.step_scale_m)
    for a, b, label in ev.turns:
        seg = pts[a : b + 1]
        if len(seg) > 1:
            d.line(seg, fill=(230, 130, 0), width=5)
        d.text((pts[a][0] + 6, pts[a][1] - 14), label, fill=(200, 100, 0), font=font)
    for a, b in ev.stops:
        cx, cy = pts[min(a, len(pts) - 1)]
        d.rectangle((cx - 5, cy - 5, cx + 5, cy + 5), outline=(200, 0, 0), width=2)
        d.text((cx + 7, cy + 2), f"stop {a}-{b}", fill=(200, 0, 0), font=font)
    sx, sy = pts[0]
    d.ellipse((sx - 6, sy - 6, sx + 6, sy + 6), fill=(30, 160, 60))
    h = 18
    d.line((sx, sy, sx + h * np.cos(yaw[0]), sy - h * np.sin(yaw[0])), fill=(30, 160, 60), width=3)
    ex, ey = pts[-1]
    d.ellipse((ex - 6, ey - 6, ex + 6, ey + 6), fill=(200, 30, 30))
    # scale bar: a round number of metres close to a quarter of the span
    base = float(10 ** np.floor(np.log10(span / 4)))
    bar = max(m * base for m in (1, 2, 5) if m * base <= span / 4)
    d.line((x0 + 10, y1 - 12, x0 + 10 + bar * scale, y1 - 12), fill=(0, 0, 0), width=3)
    d.text(
        (x0 + 14 + bar * scale, y1 - 20),
        f"{bar:g} m   (start ●green, end ●red, turns orange, stops □)",
        fill=(0, 0, 0),
        font=font,
    )


def _draw_text(d: Any, row: ExportRow, box: tuple[int, int, int, int], font: Any, small: Any) -> None:
    x0, y, x1, _ = box
    t = row.traj
    width_chars = max(30, int((x1 - x0) / 7.5))
    for style in STYLES:
        status = t.instruction_status.get(style, "missing")
        producer = row.producer.get(style, "")
        flags = row.qa_flags.get(style) or []
        head = (
            f"{style}: {status}"
            + (f" ({producer})" if producer else "")
            + (f"  QA: {', '.join(flags)}" if flags else "")
        )
        d.text((x0, y), head, fill=STATUS_COLOURS.get(status, (0, 0, 0)), font=font)
        y += 20
        text = t.instructions.get(style) or "(no published text)"
        for line in textwrap.wrap(text, width_chars)[:6]:
            d.text((x0 + 10, y), line, fill=(0, 0, 0), font=small)
            y += 15
        y += 14


def _png_bytes(img: Any) -> bytes:
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def card_html(row: ExportRow, *, private: bool = False) -> str:
    """A self-contained HTML card: a slider through the frames with the frame's place on the path,
    the header and instructions as text (``lcvn_bench.dataset.scrub_card``)."""
    from lcvn_bench.dataset.scrub_card import card_page

    t = row.traj
    has_path = t.has_answers and t.xy_m is not None and t.yaw_rad is not None and len(t.xy_m) > 0
    ev = events_of(t.xy_m, t.yaw_rad, t.step_scale_m) if has_path else Events()  # type: ignore[arg-type]
    return card_page(row, ev, private=private)


def write_index(
    target: str | Path,
    out_dir: str | Path,
    split: str | None = None,
    *,
    limit: int | None = None,
    workers: int = 1,
    cards: bool = True,
) -> Path:
    """The browsable index of an exported dataset (or a work directory's): ``lcvn_bench.dataset.index``."""
    from lcvn_bench.dataset import index

    ds = _dataset_dir(Path(target))
    if ds is None:
        raise UsageError(f"{target}: not an exported dataset", hint="run the export first (06_dataset)")
    return index.write_index(ds, out_dir, split, limit=limit, workers=workers, cards=cards)


def show_command(
    target: Path,
    traj_id: str | None,
    *,
    out: Path | None,
    index: bool,
    split: str | None,
    workers: int = 1,
    private: bool = False,
    cards: bool = True,
) -> str:
    """What ``lcvn-bench show`` does; returns the line to print."""
    if index and private:
        raise UsageError("--private draws one card; the index shows public data only")
    if index:
        if out is None:
            raise UsageError("--index needs --out DIR")
        if split is not None and split not in SPLITS:
            raise UsageError(f"unknown split '{split}'", hint=f"use one of {', '.join(SPLITS)}")
        p = write_index(target, out, split, workers=workers, cards=cards)
        return f"index: {p}"
    if traj_id is None:
        raise UsageError("give a trajectory ID, or --index --out DIR")
    row, from_private = locate_row(target, traj_id, private=private)
    out = out or Path(f"{traj_id}.png")
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() in (".html", ".htm"):
        atomic_write_bytes(out, card_html(row, private=from_private).encode("utf-8"))
    else:
        atomic_write_bytes(out, _png_bytes(draw_card(row, private=from_private)))
    return f"card: {out}" + (" (private ground truth)" if from_private else "")
