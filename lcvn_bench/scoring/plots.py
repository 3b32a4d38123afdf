"""Episode plots with PIL (matplotlib is not a dependency): best / median / worst episodes by ATE.

Each plot is a top-down view of the predicted vs GT trajectory (start frame, x forward = up); with
imagination, a filmstrip of imagined (top) vs real (bottom) frames is written too.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from lcvn_bench import geometry
from lcvn_bench.scoring.images import gt_frame_rgb, load_png_rgb
from lcvn_bench.scoring.manifest import gt_jpeg_frames, has_frames
from lcvn_bench.scoring.protocol import load_protocol
from lcvn_bench.scoring.targets import rules_of

_SIZE = 480
_TOP = 40  # pixels of caption above the plot


def _trajectory_plot(pred_xy: np.ndarray, gt_xy: np.ndarray, title: str) -> Image.Image:
    img = Image.new("RGB", (_SIZE, _SIZE + _TOP), "white")
    d = ImageDraw.Draw(img)
    pts = np.concatenate([pred_xy, gt_xy, np.zeros((1, 2))])
    # x forward is drawn upwards, y left is drawn leftwards: screen (u, v) = (-y, -x)
    uv = np.column_stack([-pts[:, 1], -pts[:, 0]])
    lo = uv.min(axis=0)
    span = max(float(np.ptp(uv[:, 0])), float(np.ptp(uv[:, 1])), 1e-6)
    margin = 30

    def tr(xy: np.ndarray) -> list[tuple[float, float]]:
        p = (np.column_stack([-xy[:, 1], -xy[:, 0]]) - lo) / span * (_SIZE - 2 * margin) + margin
        return [(float(a), float(b) + _TOP) for a, b in p]

    for xy, colour in ((gt_xy, (30, 120, 30)), (pred_xy, (200, 40, 40))):
        line = tr(xy)
        if len(line) > 1:
            d.line(line, fill=colour, width=3)
        for x, y in line:
            d.ellipse((x - 3, y - 3, x + 3, y + 3), fill=colour)
    sx, sy = tr(np.zeros((1, 2)))[0]
    d.rectangle((sx - 5, sy - 5, sx + 5, sy + 5), outline="black", width=2)
    d.text((8, 4), title, fill="black")
    d.text((8, 20), "green: ground truth   red: prediction   square: start   (x forward = up)", fill="black")
    return img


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
        _trajectory_plot(pred_xy, np.asarray(tr["xy_m"]), title).save(f)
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
            strip.save(f)
            files.append(f)
    return files
