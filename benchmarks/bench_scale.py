"""Every post-ingest stage at dataset size, from the CLI: seconds, peak RSS and growth per stage.

Generates a synthetic trajectory store of N trajectories in the real table format
(``lcvn_bench.dataset.synthetic.write_scale_store``: one part file per recording, ~36 frames of 4 Hz
poses per trajectory, real JPEG frames showing a colour landmark) and runs, each as its own
``lcvn-bench`` process: segment, landmarks, annotate (template drafter), split, export (with the
private test manifest), baseline retrieval on val_seen (cold embedding cache), score, and
show --index of val_seen. Peak RSS is the child's ``ru_maxrss`` from ``wait4`` (the kernel's VmHWM
of the process at exit, which for a process pool is the largest of the process and its workers).

    .venv/bin/python benchmarks/bench_scale.py                      # N = 5,000
    .venv/bin/python benchmarks/bench_scale.py --sizes 1000 5000    # growth between sizes
    .venv/bin/python benchmarks/bench_scale.py --sizes 5000 40000 --large   # LCVN size (~39k)
    .venv/bin/python benchmarks/bench_scale.py --frame-size 160x120 --sizes 5000

Goals (issue 16): each stage within 1.3x of linear between 5k and 40k, peak RSS < 2 GB per stage at
40k, the whole offline 40k build < 30 min on 2 cores. The load average is printed beside the numbers.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

LARGE = 20_000  # sizes at or above this need --large
STAGES = ("segment", "landmarks", "annotate", "split", "export", "retrieval", "score", "show-index")


def _cli() -> list[str]:
    exe = Path(sys.executable).with_name("lcvn-bench")
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "lcvn_bench.cli.main"]


def _commands(w: Path, workers: int) -> dict[str, list[str]]:
    store, seg = w / "01_trajectories", w / "02_segments" / "segments.parquet"
    lm, ins = w / "03_drafts" / "landmarks.parquet", w / "03_drafts" / "instructions.parquet"
    ds, preds = w / "06_dataset", w / "preds" / "retrieval.jsonl"
    jobs = ["--workers", str(workers)]
    return {
        "segment": ["segment", str(store), "--out", str(seg), *jobs],
        "landmarks": ["landmarks", str(store), "--out", str(lm), *jobs],
        "annotate": [
            "annotate",
            str(store),
            "--segments",
            str(seg),
            "--landmarks",
            str(lm),
            "--out",
            str(ins),
            *jobs,
        ],
        "split": ["split", str(seg), "--out", str(w / "05_splits"), "--instructions", str(ins)],
        "export": [
            "export",
            "--store",
            str(store),
            "--segments",
            str(seg),
            "--instructions",
            str(ins),
            "--splits",
            str(w / "05_splits"),
            "--out",
            str(ds),
            "--private",
            str(w / "06_private"),
        ],
        "retrieval": [
            "baseline",
            "retrieval",
            "--dataset",
            str(ds),
            "--split",
            "val_seen",
            "--out",
            str(preds),
        ],
        "score": [
            "score",
            str(preds),
            "--dataset",
            str(ds),
            "--split",
            "val_seen",
            "--out",
            str(w / "preds" / "retrieval.scores.json"),
        ],
        "show-index": ["show", str(ds), "--index", "--split", "val_seen", "--out", str(w / "browse"), *jobs],
    }


def run_stage(argv: list[str], env: dict[str, str], log: Path) -> tuple[float, float, float, int]:
    """(wall seconds, CPU seconds, peak RSS MiB, exit code) of one CLI process (CPU and RSS include
    the worker processes it waited for)."""
    with log.open("w") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    return seconds, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, proc.returncode


def _loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().split(" ", 3)[:3].__str__()
    except OSError:
        return "?"


def bench_size(
    n: int, root: Path, frame_size: tuple[int, int], workers: int, stages: tuple[str, ...]
) -> dict:
    from lcvn_bench.dataset.synthetic import write_scale_store

    w = root / f"n{n}"
    shutil.rmtree(w, ignore_errors=True)
    t0 = time.perf_counter()
    info = write_scale_store(w / "01_trajectories", n, size=frame_size, seed=n)
    made = time.perf_counter() - t0
    print(
        f"N={n:,}: store of {info['trajectories']:,} trajectories, {info['frames']:,} frames, "
        f"{info['recordings']:,} part files, written in {made:.1f} s",
        flush=True,
    )
    env = {**os.environ, "LCVN_BENCH_PROGRESS": "0", "LCVN_BENCH_CACHE": str(w / "cache")}
    cmds = _commands(w, workers)
    out: dict[str, dict] = {}
    for stage in stages:
        load0 = _loadavg()
        sec, cpu, rss, rc = run_stage(_cli() + cmds[stage], env, w / f"{stage}.log")
        out[stage] = dict(
            seconds=round(sec, 2), cpu_s=round(cpu, 2), peak_rss_mib=round(rss, 1), rc=rc, load=load0
        )
        flag = "" if rc == 0 else f"  FAILED (exit {rc}, see {w / f'{stage}.log'})"
        print(
            f"  {stage:<11} {sec:8.1f} s wall {cpu:8.1f} s CPU {rss:7.0f} MiB  load {load0}{flag}", flush=True
        )
        if rc != 0:
            break
    size_mb = sum(f.stat().st_size for f in (w / "06_dataset").rglob("*") if f.is_file()) / 2**20 \
        if (w / "06_dataset").is_dir() else 0.0  # fmt: skip
    return {"n": n, "store": info, "stages": out, "dataset_mib": round(size_mb, 1)}


def report(results: list[dict]) -> str:
    sizes = [r["n"] for r in results]
    head = "| stage | " + " | ".join(f"N = {n:,}: wall s / CPU s, peak MiB" for n in sizes)
    head += "".join(f" | {a:,}->{b:,}: wall, CPU (x linear)" for a, b in itertools.pairwise(sizes))
    lines = [head + " |", "|" + "---|" * (1 + len(sizes) + len(sizes) - 1)]
    stages = [s for s in STAGES if any(s in r["stages"] for r in results)]
    for st in stages:
        cells = []
        for r in results:
            v = r["stages"].get(st)
            ok = v and v["rc"] == 0
            cells.append(f"{v['seconds']:.1f} / {v['cpu_s']:.1f}, {v['peak_rss_mib']:.0f}" if ok else "-")
        for a, b in itertools.pairwise(results):
            va, vb = a["stages"].get(st), b["stages"].get(st)
            if va and vb and va["rc"] == vb["rc"] == 0 and va["seconds"] > 0 and va["cpu_s"] > 0:
                k = b["n"] / a["n"]
                gw, gc = vb["seconds"] / va["seconds"], vb["cpu_s"] / va["cpu_s"]
                cells.append(f"{gw:.2f}x ({gw / k:.2f}), {gc:.2f}x ({gc / k:.2f})")
            else:
                cells.append("-")
        lines.append(f"| {st} | " + " | ".join(cells) + " |")
    totals = [
        (sum(v["seconds"] for v in r["stages"].values()), sum(v["cpu_s"] for v in r["stages"].values()))
        for r in results
    ]
    cells = [f"{w:.1f} / {c:.1f}" for w, c in totals] + ["" for _ in sizes[1:]]
    lines.append("| **all stages** | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000], help="numbers of trajectories")
    ap.add_argument("--large", action="store_true", help=f"allow sizes >= {LARGE:,} (tens of minutes)")
    ap.add_argument("--frame-size", default="32x24", help="WxH of the JPEG frames (LCVN: 160x120)")
    ap.add_argument("--workers", type=int, default=2, help="workers of the stages that parallelise")
    ap.add_argument("--stages", nargs="+", default=list(STAGES), choices=STAGES)
    ap.add_argument("--root", type=Path, default=Path("/tmp/lcvn-bench-scale"), help="work folder")
    ap.add_argument("--json", type=Path, help="also write the raw results here")
    args = ap.parse_args()
    big = [n for n in args.sizes if n >= LARGE]
    if big and not args.large:
        ap.error(f"sizes {big} take tens of minutes: pass --large")
    w, h = (int(v) for v in args.frame_size.lower().split("x"))
    print(f"lcvn-bench scale benchmark: sizes {args.sizes}, frames {w}x{h}, {args.workers} workers, "
          f"{os.cpu_count()} CPUs, load average {_loadavg()}", flush=True)  # fmt: skip
    results = [bench_size(n, args.root, (w, h), args.workers, tuple(args.stages)) for n in args.sizes]
    print()
    print(report(results))
    print(f"\nload average at the end: {_loadavg()}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
