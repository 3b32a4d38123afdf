"""Scripted trajectories with simply drawn frames, for the annotation tests and benchmark.

A route is a list of moves; poses follow exactly (so the turn sequence is known), and each frame is
drawn with a pinhole camera looking at coloured box landmarks placed in the world, on a background
whose shade depends on the heading (so turning changes the view). numpy + PIL only.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lcvn_bench.records import Trajectory

Move = tuple  # ("fwd", n) | ("turn", deg, n) | ("stand", n) | ("back", n)


def script_poses(moves: Sequence[Move], step_m: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """(T, 2) positions and (T,) yaw of a scripted route starting at the origin facing +x."""
    x = y = yaw = 0.0
    xy, yaws = [(x, y)], [yaw]
    for mv in moves:
        kind = mv[0]
        n = int(mv[-1])
        for _ in range(n):
            if kind == "turn":
                yaw += np.radians(mv[1]) / n
                x, y = x + 0.5 * step_m * np.cos(yaw), y + 0.5 * step_m * np.sin(yaw)
            elif kind == "fwd":
                x, y = x + step_m * np.cos(yaw), y + step_m * np.sin(yaw)
            elif kind == "back":
                x, y = x - step_m * np.cos(yaw), y - step_m * np.sin(yaw)
            elif kind != "stand":
                raise ValueError(f"unknown move {mv!r}")
            xy.append((x, y))
            yaws.append(yaw)
    return np.asarray(xy), np.arctan2(np.sin(yaws), np.cos(yaws))


@dataclass(frozen=True)
class BoxLandmark:
    name: str
    rgb: tuple[int, int, int]
    x_m: float
    y_m: float
    height_m: float = 1.5


def draw_frames(
    xy: np.ndarray, yaw: np.ndarray, landmarks: Sequence[BoxLandmark] = (), size: tuple[int, int] = (160, 120)
) -> list[bytes]:
    from PIL import Image, ImageDraw

    w, h = size
    f = w / 2  # 90 degree horizontal field of view
    out = []
    for (px, py), psi in zip(xy, yaw, strict=True):
        shade = int(90 + 60 * np.cos(psi)), int(110 + 50 * np.sin(psi)), 130
        im = Image.new("RGB", size, shade)
        d = ImageDraw.Draw(im)
        d.rectangle([0, h // 2, w, h], fill=(70, 70, 60))
        rel = []
        for lm in landmarks:
            dx, dy = lm.x_m - px, lm.y_m - py
            cx, cy = np.cos(-psi) * dx - np.sin(-psi) * dy, np.sin(-psi) * dx + np.cos(-psi) * dy
            if cx > 0.5 and abs(cy) < cx:
                rel.append((cx, cy, lm))
        for cx, cy, lm in sorted(rel, key=lambda r: -r[0]):  # far first
            u = w / 2 - f * cy / cx
            half = max(2.0, f * 0.4 / cx)
            top = h / 2 - f * lm.height_m / cx * 0.5
            d.rectangle([u - half, top, u + half, h / 2 + f * 0.3 / cx], fill=lm.rgb)
        buf = io.BytesIO()
        im.save(buf, "JPEG", quality=90)
        out.append(buf.getvalue())
    return out


def scripted_trajectory(
    traj_id: str,
    moves: Sequence[Move],
    *,
    landmarks: Sequence[BoxLandmark] = (),
    step_m: float = 0.25,
    rate_hz: float = 4.0,
    source: str = "recon",
) -> Trajectory:
    xy, yaw = script_poses(moves, step_m)
    t_ns = (np.arange(len(xy)) * 1e9 / rate_hz).astype(np.int64)
    return Trajectory(
        traj_id=traj_id,
        source=source,
        recording_id=f"synthetic/{traj_id}",
        segment_index=0,
        t_ns=t_ns,
        xy_m=xy,
        yaw_rad=yaw,
        frames_jpeg=draw_frames(xy, yaw, landmarks),
        width=160,
        height=120,
        step_scale_m=step_m,
    )
