"""Draw the images of docs/demo.md: demo frames per source and a top-down map of one route.

Run from the repository root:  .venv/bin/python docs/make_images.py
Uses OpenCV only (no plotting library needed). Frames come from the default demo tree (seed 0),
so they are exactly what ``lcvn-bench demo`` writes.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from lcvn_bench.demo.routes import DemoRecording
from lcvn_bench.demo.tree import DEFAULT_RECORDINGS, demo_recording
from lcvn_bench.demo.world import WALL_RGB

OUT = Path(__file__).resolve().parent / "images"


def _bgr(rgb: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)


def _frames_strip(rec: DemoRecording, n: int = 4, height: int = 150) -> np.ndarray:
    """``n`` frames: the first two stops (landmark in view) and evenly spaced moments in between."""
    times = [s0 + 0.5 for s0, _ in rec.route.stops()[:2]]
    times += list(np.linspace(2.0, rec.route.total_s - 2.0, n - len(times) + 2)[1:-1])
    stamps = (rec.log.image_t_ns - rec.start_ns) / 1e9
    tiles = []
    for t in sorted(times)[:n]:
        img = _bgr(rec.log.images[int(np.argmin(np.abs(stamps - t)))])
        w = round(img.shape[1] * height / img.shape[0])
        tile = cv2.resize(img, (w, height), interpolation=cv2.INTER_AREA)
        cv2.putText(
            tile,
            f"t={t:.1f}s",
            (4, height - 6),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
        tiles.append(np.pad(tile, ((0, 0), (0, 4), (0, 0)), constant_values=255))
    return np.hstack(tiles)


def _map(rec: DemoRecording, px_per_m: float = 9.0) -> np.ndarray:
    xmin, ymin, xmax, ymax = rec.world.bounds_m
    w, h = int((xmax - xmin) * px_per_m) + 1, int((ymax - ymin) * px_per_m) + 1

    def px(xy: np.ndarray) -> np.ndarray:  # y up in the world, down in the image
        return (
            np.stack([(xy[..., 0] - xmin) * px_per_m, (ymax - xy[..., 1]) * px_per_m], -1)
            .round()
            .astype(np.int32)
        )

    img = np.full((h, w, 3), 245, np.uint8)
    wall = tuple(int(c * 0.6) for c in WALL_RGB[::-1])
    for s, is_wall in zip(rec.world.segments, rec.world.is_wall, strict=True):
        if is_wall:
            a, b = px(s[:2]), px(s[2:])
            cv2.line(img, tuple(map(int, a)), tuple(map(int, b)), wall, 2, cv2.LINE_AA)
    for lm in rec.world.landmarks:
        c = np.asarray(lm.center_xy_m)
        half = np.asarray(lm.size_xy_m) / 2
        p0, p1 = px(c - half * [1, -1]), px(c + half * [1, -1])
        colour = tuple(int(v) for v in lm.rgb[::-1])
        cv2.rectangle(img, tuple(map(int, p0)), tuple(map(int, p1)), colour, -1)
        cv2.rectangle(img, tuple(map(int, p0)), tuple(map(int, p1)), (40, 40, 40), 1)
    route = rec.route.pose_at(np.arange(0.0, rec.route.total_s, 0.1))
    cv2.polylines(img, [px(route[:, :2])], False, (60, 20, 160), 2, cv2.LINE_AA)
    start = px(route[0, :2])
    cv2.circle(img, tuple(map(int, start)), 6, (0, 140, 0), -1)
    for (s0, _), lm_id in zip(rec.route.stops(), rec.stop_landmarks, strict=True):
        p = px(rec.route.pose_at(s0)[:2])
        cv2.circle(img, tuple(map(int, p)), 6, (0, 0, 0), 2)
        if lm_id:
            lm = rec.world.landmark(lm_id)
            q = px(np.asarray(lm.center_xy_m))
            cv2.line(img, tuple(map(int, p)), tuple(map(int, q)), (0, 0, 0), 1, cv2.LINE_AA)
            label = f"stop: {lm.kind}"
            (tw, _), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
            x = int(q[0]) + 8 if int(q[0]) + 8 + tw < w else int(q[0]) - 8 - tw  # keep labels inside
            cv2.putText(
                img, label, (x, int(q[1]) - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
            )
    cv2.putText(
        img,
        "start",
        (int(start[0]) + 8, int(start[1]) + 4),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.45,
        (0, 100, 0),
        1,
        cv2.LINE_AA,
    )
    return img


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    done: set[str] = set()
    for index, spec in enumerate(DEFAULT_RECORDINGS):
        key = spec.source + (f"_{spec.robot}" if spec.robot else "")
        if key in done or "not_hdf5" in spec.quirks:
            continue
        done.add(key)
        rec = demo_recording(spec, index)
        cv2.imwrite(str(OUT / f"demo_frames_{key}.png"), _frames_strip(rec))
        if spec.source == "recon":
            cv2.imwrite(str(OUT / "demo_map_recon.png"), _map(rec, px_per_m=14.0))
        if spec.source == "scand" and spec.robot == "spot":
            cv2.imwrite(str(OUT / "demo_map_scand_spot.png"), _map(rec, px_per_m=9.0))
    print(f"wrote {len(list(OUT.glob('demo_*.png')))} images to {OUT}")


if __name__ == "__main__":
    main()
