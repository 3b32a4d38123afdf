"""Ingest speed and memory against the reference processing, whole process and per stage, in one run.

Writes (with the project's writers) SCAND Spot bags with 1280x720 JPEG frames at 15 Hz and 50 Hz
odometry, of the given lengths, one per folder, then for each bag runs, each in a fresh process:

- ``reference``: ``benchmarks/reference_visualnav.py`` — visualnav-transformer's ``process_bags.py``
  step by step (``get_images_and_odom``: every message of both topics deserialised, its sampling
  rule, full-size PIL decode + torchvision centre crop + PIL resize; ``filter_backwards``; pickle
  + ``PIL.Image.save`` per frame; its torch/torchvision import), see that file's docstring.
- ``lcvn-bench ingest`` (default config) and ``lcvn-bench ingest`` in reference mode
  (``sampling = "reference"``, ``keep_last_frame = false``, ``min_steps = 0``, ``stamps = "record"``),
  the console command end to end (start-up, imports, scan, read, filter, Parquet write, report).

Whole-process wall time and peak RSS (the child's VmHWM, printed at its exit) are the best of
``--repeat`` runs, taken round robin over the methods (a change of machine load hits all of them).
Then in-process runs (best of ``--repeat``, round robin) split the time into stages; the rest of
the whole-process time is start-up, scan and report (a difference of two noisy numbers).
Reference mode must give the reference's trajectories exactly (same count, identical positions and
yaws); frames are compared after decoding (different resize filters and JPEG quality, so close,
not equal).

    .venv/bin/python benchmarks/bench_ingest.py                  # 1 and 3 minute bags
    .venv/bin/python benchmarks/bench_ingest.py --minutes 1 --repeat 2
"""

from __future__ import annotations

import argparse
import io
import json
import os
import pickle
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REFERENCE = HERE / "reference_visualnav.py"
REFERENCE_MODE = (
    '[ingest]\nsampling = "reference"\nkeep_last_frame = false\nmin_steps = 0\nstamps = "record"\n'
)


def write_bag(path: Path, minutes: float) -> None:
    from lcvn_bench.demo.routes import make_recording
    from lcvn_bench.rawformats.scand import write_scand_bag

    rec = make_recording("scand", 7, minutes * 60.0, robot="spot", width=1280, height=720)
    write_scand_bag(path, rec.log, robot="spot")


#: Every measured command runs as ``python -c WRAP <lcvn|script> ARGS...``: it prints the process's
#: peak RSS (VmHWM, which starts afresh at exec) at exit. getrusage's ru_maxrss is not used because
#: Linux carries it over from the forking parent.
WRAP = """
import atexit, sys
def _peak():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM:"):
            sys.stderr.write("VMHWM_KB " + line.split()[1] + "\\n")
atexit.register(_peak)
what, sys.argv = sys.argv[1], sys.argv[1:]
if what == "lcvn":
    from lcvn_bench.cli.main import main
    sys.exit(main())
import runpy
runpy.run_path(what, run_name="__main__")
"""


def _timed(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float, str]:
    """(wall seconds, peak RSS MiB, stderr) of one child process."""
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", WRAP, *cmd],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
    )
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    lines = proc.stderr.strip().splitlines()
    peak = next(int(ln.split()[1]) for ln in reversed(lines) if ln.startswith("VMHWM_KB "))
    return wall, peak / 1024, "\n".join(ln for ln in lines if not ln.startswith("VMHWM_KB "))


def _commands(bag_dir: Path, out: Path, cfg: Path, before: Path | None) -> dict[str, list[str]]:
    ingest = ["lcvn", "ingest", str(bag_dir), "--out", str(out), "--workers", "1"]
    old = {"lcvn ingest (before)": ingest} if before is not None else {}
    return {
        "reference": [str(REFERENCE), "-d", "scand", "-i", str(bag_dir), "-o", str(out), "--stages"],
        **old,
        "lcvn ingest": ingest,
        "lcvn ingest (reference mode)": [*ingest, "--config", str(cfg)],
    }


def _stages_ours(bag: str, reference_mode: bool) -> None:
    """In-process stage split of one ``ingest_tree`` run (start-up counted by the parent)."""
    t0 = time.perf_counter()
    from lcvn_bench.ingest.pipeline import build_trajectories
    from lcvn_bench.sources.registry import get_reader
    from lcvn_bench.tables import trajectories_to_table, write_table

    try:
        from lcvn_bench.streams.config import IngestConfig
        from lcvn_bench.streams.frames import single_threaded
    except ImportError:  # a --before checkout from before lcvn_bench.streams existed
        from lcvn_bench.ingest.config import IngestConfig  # type: ignore[no-redef]
        from lcvn_bench.ingest.images import single_threaded  # type: ignore[no-redef]

    cfg = (
        IngestConfig(sampling="reference", keep_last_frame=False, min_steps=0, stamps="record")
        if reference_mode
        else IngestConfig()
    )
    t1 = time.perf_counter()
    reader = get_reader("scand")
    with single_threaded():
        samples = reader.read(Path(bag), cfg)
    t2 = time.perf_counter()
    trajs, _ = build_trajectories(samples, reader, cfg, recording_id="b", id_base=reader.id_base(Path(bag)))
    t3 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        write_table(trajectories_to_table(trajs), Path(d) / "x.parquet", "trajectories", {})
    t4 = time.perf_counter()
    print(
        json.dumps(
            {
                "imports": t1 - t0,
                "read+sample+decode+encode": t2 - t1,
                "filter+build": t3 - t2,
                "parquet write": t4 - t3,
            }
        )
    )


def _compare(ref_out: Path, store: Path) -> dict[str, object]:
    """Reference trajectories vs reference-mode store: counts, poses, decoded frames."""
    import numpy as np
    from PIL import Image

    from lcvn_bench.tables import read_table, table_to_trajectories

    ours = {t.traj_id: t for t in table_to_trajectories(read_table(store, "trajectories"))}
    ref = sorted(p for p in ref_out.iterdir() if p.is_dir())
    same_ids = {p.name for p in ref} == set(ours)
    pose_equal = same_ids
    diffs = []
    frames = 0
    for p in ref:
        t = ours.get(p.name)
        if t is None:
            continue
        with open(p / "traj_data.pkl", "rb") as f:
            data = pickle.load(f)
        n = len(data["yaw"])
        pose_equal &= n == len(t)
        if n != len(t):
            continue
        pose_equal &= bool(np.array_equal(data["position"], t.xy_m))
        pose_equal &= bool(np.allclose(np.angle(np.exp(1j * (data["yaw"] - t.yaw_rad))), 0, atol=1e-12))
        for j in range(n):
            a = np.asarray(Image.open(p / f"{j}.jpg").convert("RGB"), dtype=np.int16)
            b = np.asarray(Image.open(io.BytesIO(t.frames_jpeg[j])).convert("RGB"), dtype=np.int16)
            diffs.append(float(np.abs(a - b).mean()))
            frames += 1
    return {
        "trajectories": len(ref),
        "frames": frames,
        "same_ids": same_ids,
        "identical_poses": pose_equal,
        "frame_mean_abs_diff": round(float(np.mean(diffs)), 2) if diffs else None,
        "frame_max_mean_abs_diff": round(float(np.max(diffs)), 2) if diffs else None,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 3.0], help="bag lengths to test")
    ap.add_argument(
        "--work",
        type=Path,
        default=Path(tempfile.gettempdir()) / "lcvn_bench_ingest",
        help="where the bags are written (kept, so a second run skips writing them)",
    )
    ap.add_argument(
        "--repeat", type=int, default=3, help="whole-process runs per method; the fastest is kept"
    )
    ap.add_argument(
        "--before",
        type=Path,
        help="a checkout of an earlier version (its lcvn_bench/ on PYTHONPATH) to time beside this one",
    )
    ap.add_argument("--stages-ours", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.stages_ours:
        _stages_ours(args.stages_ours[0], args.stages_ours[1] == "1")
        return
    print(f"load average at start: {Path('/proc/loadavg').read_text().strip()}")
    cfg = args.work / "reference_mode.toml"
    args.work.mkdir(parents=True, exist_ok=True)
    cfg.write_text(REFERENCE_MODE)
    rows, stage_rows, checks = [], [], []
    for minutes in args.minutes:
        bag_dir = args.work / f"{minutes:g}min" / "random_mdps"
        bag = bag_dir / "bench_spot.bag"
        if not bag.exists():
            bag_dir.mkdir(parents=True, exist_ok=True)
            write_bag(bag, minutes)
        mib = bag.stat().st_size / 2**20
        outs: dict[str, Path] = {}
        best: dict[str, tuple[float, float, str]] = {}
        names = list(_commands(bag_dir, Path("x"), cfg, args.before))
        for _ in range(args.repeat):  # round robin, so a change of machine load hits every method
            for name in names:
                out = args.work / "out" / f"{minutes:g}-{name.replace(' ', '_')}"
                shutil.rmtree(out, ignore_errors=True)
                env = {"PYTHONPATH": str(args.before)} if "(before)" in name else None
                got = _timed(_commands(bag_dir, out, cfg, args.before)[name], env)
                if name not in best or got[0] < best[name][0]:
                    best[name] = got
                outs[name] = out
        for name in names:
            wall, rss, err = best[name]
            rows.append((minutes, mib, name, wall, rss))
            if name == "reference":
                st = json.loads(err.strip().splitlines()[-1])
                st["start-up + imports"] = wall - sum(st.values())
                stage_rows.append((minutes, name, st))
        labels = [("lcvn ingest", False), ("lcvn ingest (reference mode)", True)]
        if args.before is not None:
            labels.insert(0, ("lcvn ingest (before)", False))
        best_st: dict[str, dict[str, float]] = {}
        for _ in range(args.repeat):  # round robin; the run with the least total is kept
            for label, mode in labels:
                env = {**os.environ, "PYTHONPATH": str(args.before)} if "(before)" in label else None
                proc = subprocess.run(
                    [sys.executable, __file__, "--stages-ours", str(bag), "1" if mode else "0"],
                    capture_output=True,
                    text=True,
                    check=True,
                    env=env,
                )
                st = json.loads(proc.stdout.strip().splitlines()[-1])
                if label not in best_st or sum(st.values()) < sum(best_st[label].values()):
                    best_st[label] = st
        for label, _ in labels:
            st = best_st[label]
            whole = next(r[3] for r in rows if r[0] == minutes and r[2] == label)
            st["start-up + scan + report (rest)"] = whole - sum(st.values())
            stage_rows.append((minutes, label, st))
        checks.append((minutes, _compare(outs["reference"], outs["lcvn ingest (reference mode)"])))

    print(f"\n{'bag':>7} {'MiB':>5}  {'method':<30} {'wall s':>7} {'peak RSS MiB':>13} {'vs reference':>13}")
    for minutes, mib, name, wall, rss in rows:
        ref = next(r[3] for r in rows if r[0] == minutes and r[2] == "reference")
        print(f"{minutes:>5g}min {mib:>5.0f}  {name:<30} {wall:>7.2f} {rss:>13.0f} {ref / wall:>12.2f}x")
    print("\nstages (in-process, best of --repeat; seconds)")
    for minutes, name, st in stage_rows:
        parts = ", ".join(f"{k} {v:.2f}" for k, v in st.items())
        print(f"  {minutes:g} min  {name}: {parts}")
    print("\nreference mode vs reference output")
    for minutes, c in checks:
        print(f"  {minutes:g} min: {json.dumps(c)}")
        if not (c["same_ids"] and c["identical_poses"]):
            raise SystemExit("reference mode does not reproduce the reference's trajectories")
    print(f"\nload average at end: {Path('/proc/loadavg').read_text().strip()}")


if __name__ == "__main__":
    main()
