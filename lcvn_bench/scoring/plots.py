"""Episode plots with PIL (matplotlib is not a dependency): best / median / worst episodes by ATE.

Each plot is a top-down view of the predicted vs GT trajectory in the start frame, drawn like the
trajectory cards of ``lcvn-bench show`` (x to the right, y up, metres on both axes, a scale bar);
with imagination, a filmstrip of imagined (top) vs real (bottom) frames is written too.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from lcvn_bench import geometry
from lcvn_bench.atomic import atomic_write_bytes
from lcvn_bench.scoring.images import gt_frame_rgb, load_png_rgb
from lcvn_bench.scoring.manifest import gt_jpeg_frames, has_frames
from lcvn_bench.scoring.protocol import load_protocol
from lcvn_bench.scoring.targets import rules_of

_PLOT = 460  # the square plot area, pixels
_LEFT, _RIGHT, _TOP, _BOTTOM = 64, 24, 52, 52  # margins: tick labels left/below, caption above


def nice_step(span: float, ticks: int = 5) -> float:
    """A round tick spacing (1, 2 or 5 times a power of ten) giving about ``ticks`` ticks."""
    raw = max(span, 1e-9) / ticks
    base = float(10 ** np.floor(np.log10(raw)))
    return min((m * base for m in (1, 2, 5, 10) if m * base >= raw), default=10 * base)


def _trajectory_plot(pred_xy: np.ndarray, gt_xy: np.ndarray, title: str) -> Image.Image:
    """Top-down view in the start frame, oriented as the trajectory cards (``lcvn-bench show``): x to
    the right, y up, equal scale on both axes, metre ticks and grid, and a scale bar."""
    w, h = _LEFT + _PLOT + _RIGHT, _TOP + _PLOT + _BOTTOM
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    pts = np.concatenate([pred_xy.reshape(-1, 2), gt_xy.reshape(-1, 2), np.zeros((1, 2))])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float(max(hi - lo)) * 1.1 or 1.0  # 5 % of air on each side
    centre = (lo + hi) / 2
    scale = _PLOT / span  # pixels per metre, the same on both axes

    def px(x: float, y: float) -> tuple[float, float]:
        return (_LEFT + _PLOT / 2 + (x - centre[0]) * scale, _TOP + _PLOT / 2 - (y - centre[1]) * scale)

    # grid and ticks in metres
    step = nice_step(span)
    box = (_LEFT, _TOP, _LEFT + _PLOT, _TOP + _PLOT)
    for axis in (0, 1):
        first = np.ceil((centre[axis] - span / 2) / step) * step
        for v in np.arange(first, centre[axis] + span / 2 + 1e-9, step):
            label = f"{v + 0.0:g}"
            if axis == 0:
                u = px(float(v), 0.0)[0]
                d.line((u, box[1], u, box[3]), fill=(232, 232, 232))
                d.text((u - 3 * len(label), box[3] + 4), label, fill=(80, 80, 80))
            else:
                v_px = px(0.0, float(v))[1]
                d.line((box[0], v_px, box[2], v_px), fill=(232, 232, 232))
                d.text((box[0] - 8 - 6 * len(label), v_px - 6), label, fill=(80, 80, 80))
    d.rectangle(box, outline=(150, 150, 150))
    d.text((box[0] + _PLOT / 2 - 70, box[3] + 20), "x (m, forward at the start)", fill=(40, 40, 40))
    d.text((4, _TOP - 14), "y (m, left)", fill=(40, 40, 40))
    for xy, colour in ((gt_xy, (30, 120, 30)), (pred_xy, (200, 40, 40))):
        line = [px(float(x), float(y)) for x, y in xy.reshape(-1, 2)]
        if len(line) > 1:
            d.line(line, fill=colour, width=3)
        for x, y in line:
            d.ellipse((x - 3, y - 3, x + 3, y + 3), fill=colour)
    sx, sy = px(0.0, 0.0)
    d.rectangle((sx - 5, sy - 5, sx + 5, sy + 5), outline="black", width=2)
    d.line((sx, sy, sx + 16, sy), fill="black", width=2)  # heading at the start: +x
    # scale bar, bottom right inside the plot: a round length near a quarter of the span
    base = float(10 ** np.floor(np.log10(span / 4)))
    bar = max(m * base for m in (1, 2, 5) if m * base <= span / 4)
    bx1, by = box[2] - 12, box[3] - 14
    d.line((bx1 - bar * scale, by, bx1, by), fill="black", width=3)
    d.text((bx1 - bar * scale, by - 14), f"{bar:g} m", fill="black")
    d.text((8, 4), title, fill="black")
    d.text((8, 20), "green: ground truth   red: prediction   square: start (heading +x)", fill="black")
    return img


def _save_png(img: Image.Image, path: Path) -> None:
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    atomic_write_bytes(path, buf.getvalue())


def _filmstrip(pred: list[np.ndarray], real: list[np.ndarray], tile: int = 128) -> Image.Image:
    img = Image.new("RGB", (tile * len(pred), tile * 2 + 20), "white")
    for i, (a, b) in enumerate(zip(pred, real, strict=True)):
        for row, arr in ((0, a), (1, b)):
            im = Image.fromarray(np.round(arr * 255).astype(np.uint8)).resize(
                (tile, tile), Image.Resampling.BICUBIC
            )
            img.paste(im, (i * tile, 20 + row * tile))
    ImageDraw.Draw(img).text((4, 4), "top: imagined   bottom: real", fill="black")
    return img


def write_plots(details: Any, manifest: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write best/median/worst-by-ATE plots of a ``ScoreDetails``; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = details.rows
    if not rows:
        return []
    order = np.argsort([r["ate_m"] for r in rows], kind="stable")
    picks = {"best": int(order[0]), "median": int(order[len(order) // 2]), "worst": int(order[-1])}
    by_id = {e["id"]: e for e in manifest["episodes"]}
    files = []
    for label, i in picks.items():
        r = rows[i]
        e = by_id[r["id"]]
        tr = manifest["trajectories"][e["trajectory"]]
        ep = details.predictions.episodes[r["id"]]
        pred_xy, _ = geometry.integrate_actions(ep.actions)
        title = f"{label}: {r['id']}  ATE {r['ate_m']:.3f} m  FDE {r['fde_m']:.3f} m  success {r['success']}"
        f = out / f"{label}_trajectory.png"
        _save_png(_trajectory_plot(pred_xy, np.asarray(tr["xy_m"]), title), f)
        files.append(f)
        frames = sorted((ep.one_step or {}).items())
        if not frames and ep.rollout:
            k = details.predictions.imagination.context_frames
            rules = rules_of(load_protocol(manifest["protocol"]["name"]))  # v2: targets start at k_max
            frames = [(rules.rollout_gt_index(k, j), p) for j, p in enumerate(ep.rollout)]
        if frames and has_frames(manifest):
            gt = gt_jpeg_frames(manifest, e["trajectory"])
            frames = frames[:8]
            strip = _filmstrip([load_png_rgb(p) for _, p in frames], [gt_frame_rgb(gt[t]) for t, _ in frames])
            f = out / f"{label}_frames.png"
            _save_png(strip, f)
            files.append(f)
    return files
