"""Per-stage throughput of the demo build (`lcvn-bench build-dataset --demo`), and the cost of a
re-run in which every stage is up to date (the baseline a resumed build pays before real work).

Usage: .venv/bin/python benchmarks/bench_build.py [--out DIR] [--workers N] [--seed S] [--demo-max-seconds T]
Prints a Markdown table: stage, seconds, items, items/s (items = the stage's unit: recordings for
ingest, segments, landmark rows, instructions, ...) and the frames/s of the frame-bound stages.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path

from lcvn_bench.builder.pipeline import run_build
from lcvn_bench.builder.stages import BuildConfig

UNITS = {
    "demo": "recordings written",
    "ingest": "recordings",
    "segment": "segments",
    "landmarks": "landmark rows",
    "annotate": "instructions",
    "verify": "instructions",
    "split": "trajectories",
    "export": "trajectories",
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="work directory (default: a temporary one)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--demo-max-seconds", type=float, default=None)
    args = ap.parse_args()
    tmp = None
    if args.out is None:
        tmp = Path(tempfile.mkdtemp(prefix="lcvn-bench-build-"))
        out = tmp / "w"
    else:
        out = args.out
        if out.exists():
            shutil.rmtree(out)
    cfg = BuildConfig(
        out=str(out),
        demo=True,
        demo_seed=args.seed,
        split_seed=args.seed,
        workers=args.workers,
        demo_max_duration_s=args.demo_max_seconds,
    )
    t0 = time.perf_counter()
    rep = run_build(cfg)
    wall = time.perf_counter() - t0
    t1 = time.perf_counter()
    rerun = run_build(cfg)
    rerun_s = time.perf_counter() - t1
    assert all(s.status == "cached" for s in rerun.stages)

    ing = next(s for s in rep.stages if s.name == "ingest").counts
    frames = ing.get("frames") or 0
    demo = json.loads((out / "00_raw" / "demo.json").read_text())
    cmd = "lcvn-bench build-dataset --demo --out DIR" + (f" -j {args.workers}" if args.workers > 1 else "")
    if args.demo_max_seconds:
        cmd += f" --max-seconds {args.demo_max_seconds}"
    print(f"command: {cmd}   (seed {args.seed})")
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs visible, Python {platform.python_version()}")
    print(
        f"input: demo world, {len(demo['recordings'])} recordings -> {ing.get('trajectories')} trajectories, "
        f"{frames} frames"
    )
    print()
    print("| stage | seconds | items | unit | items/s | frames/s |")
    print("|---|---:|---:|---|---:|---:|")
    for s in rep.stages:
        items = len(demo["recordings"]) if s.name == "demo" else s.counts.get("items", 0)
        rate = items / s.seconds if s.seconds > 0 else float("inf")
        fps = (
            f"{frames / s.seconds:.0f}"
            if s.name in ("ingest", "segment", "landmarks", "export") and s.seconds
            else ""
        )
        print(f"| {s.name} | {s.seconds:.2f} | {items} | {UNITS.get(s.name, '')} | {rate:.1f} | {fps} |")
    print(f"| **whole build** | **{wall:.2f}** | | | | {frames / wall:.0f} |")
    print(f"| re-run, all stages up to date (baseline) | {rerun_s:.2f} | | | | |")
    if tmp is not None:
        shutil.rmtree(tmp)


if __name__ == "__main__":
    main()
