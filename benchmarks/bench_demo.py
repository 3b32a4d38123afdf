"""Benchmark: renderer frames/s at the demo's frame sizes (one core) and the default demo tree's
wall time (2 worker processes), against the target of under a minute on 2 cores.

Run:  .venv/bin/python benchmarks/bench_demo.py [--frames 300] [--workers 2] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from lcvn_bench.demo.render import CameraConfig, Renderer
from lcvn_bench.demo.routes import make_recording
from lcvn_bench.demo.tree import write_demo_tree

TARGET_TREE_S = 60.0
SIZES = [  # (label, source, robot, width, height)
    ("ReCon / GO Stanford 160x120", "recon", None, 160, 120),
    ("TartanDrive demo 256x128", "tartan_drive", None, 256, 128),
    ("SCAND Spot demo 640x360", "scand", "spot", 640, 360),
    ("HuRoN fisheye 320x240", "huron", None, 320, 240),
    ("TartanDrive full 1024x512", "tartan_drive", None, 1024, 512),
    ("SCAND Spot full 1280x720", "scand", "spot", 1280, 720),
]


def bench_render(frames: int) -> None:
    print(f"{'renderer (one process, one core)':<32} {'frames/s':>9} {'frames/min':>11}")
    for label, source, robot, w, h in SIZES:
        rec = make_recording(source, 0, 60.0, robot=robot, width=w, height=h)
        p = rec.profile
        r = Renderer(rec.world, CameraConfig(w, h, p.hfov_deg, p.cam_height_m, fisheye=p.fisheye))
        poses = rec.route.pose_at(np.linspace(0.0, rec.route.total_s, frames))
        r.render(*poses[0])  # build the per-camera tables outside the timing
        t0 = time.perf_counter()
        for x, y, yaw in poses:
            r.render(x, y, yaw)
        fps = frames / (time.perf_counter() - t0)
        print(f"{label:<32} {fps:>9.0f} {fps * 60:>11.0f}")


def bench_tree(workers: int, keep: Path | None) -> None:
    out = keep or Path(tempfile.mkdtemp(prefix="lcvn_demo_bench_")) / "demo"
    t0 = time.perf_counter()
    manifest = write_demo_tree(out, seed=0, workers=workers)
    total = time.perf_counter() - t0
    frames = sum(r["frames"] for r in manifest["recordings"])
    size = sum(r["bytes"] for r in manifest["recordings"]) / 1e6
    print(f"\ndefault demo tree: {len(manifest['recordings'])} recordings, {frames} frames, {size:.1f} MB")
    print(
        f"wall time {total:.1f} s with {workers} workers (target < {TARGET_TREE_S:.0f} s): "
        f"{'OK' if total < TARGET_TREE_S else 'SLOWER THAN TARGET'}; {frames / total:.0f} frames written/s"
    )
    slow = sorted(manifest["recording_seconds"].items(), key=lambda kv: -kv[1])[:3]
    print("slowest recordings: " + ", ".join(f"{Path(k).name} {v:.1f}s" for k, v in slow))
    if keep is None:
        shutil.rmtree(out.parent, ignore_errors=True)


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"{os.cpu_count()} CPUs, load average {one:.1f} (1 min) / {five:.1f} (5 min)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames rendered per size")
    ap.add_argument("--workers", type=int, default=2, help="processes writing the demo tree")
    ap.add_argument("--keep", type=Path, default=None, help="write the tree here and keep it")
    args = ap.parse_args()
    print(f"machine: {_load()} (other processes slow every number down)")
    bench_render(args.frames)
    bench_tree(args.workers, args.keep)
    print(f"machine after: {_load()}")


if __name__ == "__main__":
    main()
