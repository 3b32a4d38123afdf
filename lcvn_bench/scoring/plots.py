"""Episode plots with PIL (matplotlib is not a dependency): best / median / worst episodes by ATE.

Each plot is a top-down view of the predicted vs GT trajectory in the start frame, drawn like the
trajectory cards of ``lcvn-bench show`` (x to the right, y up, metres on both axes, a scale bar);
with imagination, a filmstrip of imagined (top) vs real (bottom) frames is written too.
"""

from __future__ import annotations

import io
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from lcvn_bench import geometry
from lcvn_bench.atomic import atomic_write_bytes
from lcvn_bench.drawing import font, nice_step
from lcvn_bench.scoring.images import gt_frame_rgb, load_png_rgb
from lcvn_bench.scoring.imagination import psnr, ssim
from lcvn_bench.scoring.manifest import gt_jpeg_frames, has_frames
from lcvn_bench.scoring.protocol import load_protocol
from lcvn_bench.scoring.targets import rules_of

_PLOT = 460  # the square plot area, pixels
_LEFT, _RIGHT, _BOTTOM = 64, 24, 52  # margins: tick labels left and below (the caption sets the top)
_LINE = 17  # caption line height (14 px font)
__all__ = ["FrameStrip", "TrajectoryPlot", "episode_pictures", "frame_strip", "nice_step", "write_plots"]


@dataclass
class TrajectoryPlot:
    image: Image.Image
    lines: list[str]  # the caption as drawn: title, instruction lines, legend


@dataclass
class FrameStrip:
    """A strip of imagined frames above their ground truth, and what it says."""

    image: Image.Image
    episode_id: str
    kind: str  # "one-step" or "rollout"
    steps: list[int]  # per column: one-step t, or the rollout step (1-based)
    gt_index: list[int]  # per column: the ground-truth frame shown under it
    ssim: list[float]
    psnr: list[float]
    tile: tuple[int, int]  # (width, height) of each frame, the ground truth's aspect ratio
    labels: list[str] = field(default_factory=list)  # every text drawn


def _trajectory_plot(pred_xy: np.ndarray, gt_xy: np.ndarray, title: str) -> Image.Image:
    return trajectory_plot(pred_xy, gt_xy, title).image


def trajectory_plot(
    pred_xy: np.ndarray, gt_xy: np.ndarray, title: str, instruction: str = "", style: str = ""
) -> TrajectoryPlot:
    """Top-down view in the start frame, oriented as the trajectory cards (``lcvn-bench show``): x to
    the right, y up, equal scale on both axes, metre ticks and grid, and a scale bar; the caption
    names the episode and gives the instruction it was asked to follow."""
    f, small = font(14), font(12)
    width = _LEFT + _PLOT + _RIGHT
    wrap_chars = int((width - 16) / 7.2)  # ~7 px a character at 14 px
    said = f"instruction ({style}): {instruction}" if style else f"instruction: {instruction}"
    ins_lines = textwrap.wrap(said, wrap_chars)[:4] if instruction else []
    legend = "green: ground truth   red: prediction   square: start (heading +x)"
    title_lines = textwrap.wrap(title, int((width - 16) / 8.2)) or [""]
    lines = [*title_lines, *ins_lines, legend]
    top = 8 + _LINE * len(lines) + 22  # caption, then the y-axis label
    w, h = width, top + _PLOT + _BOTTOM
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    y = 6
    for k, line in enumerate(lines):
        is_title = k < len(title_lines)
        is_ins = not is_title and k < len(title_lines) + len(ins_lines)
        colour = (0, 0, 0) if is_title else (30, 30, 110) if is_ins else (60, 60, 60)
        d.text((8, y), line, fill=colour, font=f if is_title else small)
        y += _LINE
    pts = np.concatenate([pred_xy.reshape(-1, 2), gt_xy.reshape(-1, 2), np.zeros((1, 2))])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float(max(hi - lo)) * 1.1 or 1.0  # 5 % of air on each side
    centre = (lo + hi) / 2
    scale = _PLOT / span  # pixels per metre, the same on both axes

    def px(x: float, y: float) -> tuple[float, float]:
        return (_LEFT + _PLOT / 2 + (x - centre[0]) * scale, top + _PLOT / 2 - (y - centre[1]) * scale)

    # grid and ticks in metres
    step = nice_step(span)
    box = (_LEFT, top, _LEFT + _PLOT, top + _PLOT)
    for axis in (0, 1):
        first = np.ceil((centre[axis] - span / 2) / step) * step
        for v in np.arange(first, centre[axis] + span / 2 + 1e-9, step):
            label = f"{v + 0.0:g}"
            if axis == 0:
                u = px(float(v), 0.0)[0]
                d.line((u, box[1], u, box[3]), fill=(232, 232, 232))
                d.text((u - 3 * len(label), box[3] + 4), label, fill=(80, 80, 80), font=small)
            else:
                v_px = px(0.0, float(v))[1]
                d.line((box[0], v_px, box[2], v_px), fill=(232, 232, 232))
                d.text((box[0] - 8 - 7 * len(label), v_px - 7), label, fill=(80, 80, 80), font=small)
    d.rectangle(box, outline=(150, 150, 150))
    d.text(
        (box[0] + _PLOT / 2 - 80, box[3] + 22), "x (m, forward at the start)", fill=(40, 40, 40), font=small
    )
    d.text((4, top - 17), "y (m, left)", fill=(40, 40, 40), font=small)
    for xy, colour in ((gt_xy, (30, 120, 30)), (pred_xy, (200, 40, 40))):
        points = [px(float(x), float(y)) for x, y in xy.reshape(-1, 2)]
        if len(points) > 1:
            d.line(points, fill=colour, width=3)
        for cx, cy in points:
            d.ellipse((cx - 3, cy - 3, cx + 3, cy + 3), fill=colour)
    sx, sy = px(0.0, 0.0)
    d.rectangle((sx - 5, sy - 5, sx + 5, sy + 5), outline="black", width=2)
    d.line((sx, sy, sx + 16, sy), fill="black", width=2)  # heading at the start: +x
    # scale bar, bottom right inside the plot: a round length near a quarter of the span
    base = float(10 ** np.floor(np.log10(span / 4)))
    bar = max(m * base for m in (1, 2, 5) if m * base <= span / 4)
    bx1, by = box[2] - 12, box[3] - 14
    d.line((bx1 - bar * scale, by, bx1, by), fill="black", width=3)
    d.text((bx1 - bar * scale, by - 17), f"{bar:g} m", fill="black", font=small)
    return TrajectoryPlot(img, lines)


def _save_png(img: Image.Image, path: Path) -> None:
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


_TILE_W = 192  # frame width in a strip; the height follows the ground truth's aspect ratio
_GUTTER = 96  # left column of row names
_STRIP_FRAMES = 8


def _u8(rgb: np.ndarray) -> Image.Image:
    return Image.fromarray(np.round(rgb * 255).astype(np.uint8))


def frame_strip(
    episode_id: str,
    kind: str,
    columns: list[tuple[int, int, Path]],
    gt_jpegs: list[bytes],
    title: str = "",
) -> FrameStrip:
    """Imagined frames (top row) above the ground truth they are scored against (bottom row), one
    column per (step, GT index, frame file), each labelled with its step, GT frame and SSIM / PSNR.

    SSIM and PSNR are the scorer's (256 x 256, the protocol's squash); the pictures are shown at the
    ground truth's own aspect ratio: the GT from its JPEG, the imagined frame stretched back from
    the square it was predicted in.
    """
    with Image.open(io.BytesIO(gt_jpegs[columns[0][1]])) as first:
        gw, gh = first.size
    tile = (_TILE_W, max(1, round(_TILE_W * gh / max(gw, 1))))
    f, small = font(14), font(12)
    head = 52
    col_w = tile[0] + 8
    w = _GUTTER + col_w * len(columns) + 4
    h = head + 20 + 2 * tile[1] + 10 + 36
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    name = (
        "one-step (frame t from frames < t)" if kind == "one-step" else "rollout (step j after the context)"
    )
    labels = [title or episode_id, f"{name}: imagined above, ground truth below, per-frame SSIM / PSNR"]
    d.text((8, 6), labels[0], fill="black", font=f)
    d.text((8, 26), labels[1], fill=(60, 60, 60), font=small)
    y_img, y_gt = head + 20, head + 20 + tile[1] + 4
    for text, y in (("imagined", y_img), ("ground truth", y_gt)):
        d.text((8, y + tile[1] / 2 - 7), text, fill="black", font=small)
        labels.append(text)
    steps, gts, ss, ps = [], [], [], []
    for c, (step, gi, path) in enumerate(columns):
        pred = load_png_rgb(path)
        gt = gt_frame_rgb(gt_jpegs[gi])
        s_val, p_val = ssim(pred, gt), psnr(pred, gt)
        with Image.open(io.BytesIO(gt_jpegs[gi])) as g:
            gt_img = g.convert("RGB").resize(tile, Image.Resampling.BICUBIC)
        x = _GUTTER + c * col_w
        img.paste(_u8(pred).resize(tile, Image.Resampling.BICUBIC), (x, y_img))
        img.paste(gt_img, (x, y_gt))
        top = f"t = {step}" if kind == "one-step" else f"step {step} (GT frame {gi})"
        bottom = f"SSIM {s_val:.3f}  PSNR {p_val:.1f} dB"
        d.text((x, head), top, fill="black", font=small)
        d.text((x, y_gt + tile[1] + 6), bottom, fill=(20, 20, 20), font=small)
        labels += [top, bottom]
        steps.append(step)
        gts.append(gi)
        ss.append(s_val)
        ps.append(p_val)
    return FrameStrip(img, episode_id, kind, steps, gts, ss, ps, tile, labels)


@dataclass
class EpisodePictures:
    label: str  # best / median / worst
    episode_id: str
    trajectory: TrajectoryPlot
    strip: FrameStrip | None


def episode_pictures(details: Any, manifest: Mapping[str, Any]) -> list[EpisodePictures]:
    """The best / median / worst episodes by ATE: a trajectory plot each and, with imagination, the
    strip of up to 8 of its frames."""
    rows = [r for r in details.rows if r.get("track", "navigation") != "imagination"] or details.rows
    if not rows:
        return []
    order = np.argsort([r["ate_m"] for r in rows], kind="stable")
    picks = {"best": int(order[0]), "median": int(order[len(order) // 2]), "worst": int(order[-1])}
    by_id = {e["id"]: e for e in manifest["episodes"]}
    out = []
    for label, i in picks.items():
        r = rows[i]
        e = by_id[r["id"]]
        tr = manifest["trajectories"][e["trajectory"]]
        ep = details.predictions.episodes[r["id"]]
        pred_xy, _ = geometry.integrate_actions(ep.actions)
        nav = f"ATE {r['ate_m']:.3f} m  FDE {r['fde_m']:.3f} m  success {r['success']}"
        title = f"{label} by ATE: {r['id']}   {nav}"
        plot = trajectory_plot(pred_xy, np.asarray(tr["xy_m"]), title, e.get("instruction", ""), e["style"])
        strip = None
        kind = "one-step"
        columns = [(t, t, p) for t, p in sorted((ep.one_step or {}).items())]
        if not columns and ep.rollout:
            kind = "rollout"
            k = details.predictions.imagination.context_frames
            rules = rules_of(load_protocol(manifest["protocol"]["name"]))  # v2: targets start at k_max
            columns = [(j + 1, rules.rollout_gt_index(k, j), p) for j, p in enumerate(ep.rollout)]
        if columns and has_frames(manifest):
            gt = gt_jpeg_frames(manifest, e["trajectory"])
            strip = frame_strip(r["id"], kind, columns[:_STRIP_FRAMES], gt, f"{label} by ATE: {r['id']}")
        out.append(EpisodePictures(label, r["id"], plot, strip))
    return out


def write_plots(details: Any, manifest: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write best/median/worst-by-ATE plots of a ``ScoreDetails``; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    for pic in episode_pictures(details, manifest):
        f = out / f"{pic.label}_trajectory.png"
        _save_png(pic.trajectory.image, f)
        files.append(f)
        if pic.strip is not None:
            f = out / f"{pic.label}_frames.png"
            _save_png(pic.strip.image, f)
            files.append(f)
    return files
