"""LCVN folder I/O: write_split, read_split (validating) and import_lcvn vs an unvalidated plain read.

The baseline does what the official loaders do per folder (glob + sort frames by int(stem), plain
``pickle.load``, read every frame) with no checks, so the difference is the cost of validation and
of the restricted unpickler.

    .venv/bin/python benchmarks/lcvn_folder_io.py [--trajectories 300] [--frames 24]
"""

from __future__ import annotations

import argparse
import io
import pickle
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from lcvn_bench.lcvn_folder import import_lcvn, read_split, write_split
from lcvn_bench.records import MEAN_STEP_M, BenchmarkTrajectory


def _frames(n: int, seed: int) -> list[bytes]:
    rng = np.random.default_rng(seed)
    base = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    out = []
    for i in range(n):
        buf = io.BytesIO()
        Image.fromarray(np.roll(base, i, axis=1)).save(buf, format="JPEG", quality=90)
        out.append(buf.getvalue())
    return out


def _trajs(n: int, t: int) -> list[BenchmarkTrajectory]:
    frames = _frames(t, 0)  # shared bytes: the benchmark measures I/O, not encoding
    out = []
    for k in range(n):
        yaw = np.linspace(0, 1, t)
        xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], 1) * 0.38, axis=0)
        out.append(
            BenchmarkTrajectory(
                id=f"random_mdps_bench_{k}",
                source="scand",
                recording_id=f"random_mdps/bench_{k // 4}",
                split="train",
                xy_m=xy,
                yaw_rad=yaw,
                frames_jpeg=frames,
                step_scale_m=MEAN_STEP_M["scand"],
                instructions={"concise": "go", "intricate": "go on", "landmark": "to the tree"},
                instruction_status={"concise": "accepted", "intricate": "accepted", "landmark": "edited"},
            )
        )
    return out


def _plain_read(root: Path, split: str) -> int:
    n = 0
    for folder in sorted((root / split).iterdir()):
        frames = sorted(folder.glob("*.jpg"), key=lambda p: int(p.stem))
        with open(folder / "traj_data.pkl", "rb") as f:
            pickle.load(f)
        n += sum(len(p.read_bytes()) > 0 for p in frames)
    return n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trajectories", type=int, default=300)
    ap.add_argument("--frames", type=int, default=24)
    args = ap.parse_args()
    trajs = _trajs(args.trajectories, args.frames)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "lcvn"
        rows = []
        t0 = time.perf_counter()
        write_split(root, "train", trajs)
        rows.append(("write_split", time.perf_counter() - t0))
        t0 = time.perf_counter()
        _plain_read(root, "train")
        rows.append(("plain read (baseline, no checks)", time.perf_counter() - t0))
        t0 = time.perf_counter()
        got = sum(len(t.frames_jpeg) for t in read_split(root, "train"))
        rows.append(("read_split (validating)", time.perf_counter() - t0))
        assert got == args.trajectories * args.frames
        t0 = time.perf_counter()
        import_lcvn(root, Path(tmp) / "store")
        rows.append(("import_lcvn", time.perf_counter() - t0))
    n = args.trajectories
    print(f"{n} trajectories x {args.frames} frames (160x120 JPEG, {len(trajs[0].frames_jpeg[0])} B each)")
    print(f"{'step':36} {'seconds':>8} {'traj/s':>8}")
    for name, s in rows:
        print(f"{name:36} {s:8.3f} {n / s:8.0f}")


if __name__ == "__main__":
    main()
