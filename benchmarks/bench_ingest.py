"""Ingest speed and memory against the reference processing, as whole processes in alternating runs.

Writes (with the project's writers) SCAND Spot bags with 1280x720 JPEG frames at 15 Hz and 50 Hz
odometry, of the given lengths (default 1, 3 and 10 minutes), one per folder, then for each bag runs
``--repeat`` rounds of, each in a fresh process and in this order:

- ``reference``: ``benchmarks/reference_visualnav.py`` — visualnav-transformer's ``process_bags.py``
  step by step (``get_images_and_odom``: every message of both topics deserialised, its sampling
  rule, full-size PIL decode + torchvision centre crop + PIL resize; ``filter_backwards``; pickle
  + ``PIL.Image.save`` per frame; its torch/torchvision import), see that file's docstring.
- ``lcvn-bench ingest`` (default config) and ``lcvn-bench ingest`` in reference mode
  (``sampling = "reference"``, ``keep_last_frame = false``, ``min_steps = 0``, ``stamps = "record"``),
  the console command end to end (start-up, imports, scan, read, filter, Parquet write, report).

A reference run and the ingest runs after it are a pair taken moments apart, so a change of machine
load hits both; every number is the median over the rounds with its min-max, never the best run of
each side (which favours the shorter process on a loaded machine). CPU seconds are the child's
rusage, its whole process tree: this process is the tree's subreaper, so a grandchild that
outlives its parent (a forkserver) is still reaped and counted. The marginal cost is the slope of
median CPU seconds over minutes of recording (least squares over the lengths), the whole-process
speed-up the ratio of the pairs' wall times. Load averages (/proc/loadavg) are printed with every
row: on a loaded machine both sides slow down, and the numbers say so rather than hide it.

``--workers-minutes M`` (default 3; 0 skips it) then times a tree of 4 recordings of M minutes
ingested with ``-j 1`` and ``-j 2``, alternating. Reference mode must give the reference's
trajectories exactly (same count, identical positions and yaws); frames are compared after
decoding (different resize filters and JPEG quality, so close, not equal). One in-process run per
length splits our time into stages (proportions, not a timing).

    .venv/bin/python benchmarks/bench_ingest.py                        # 1, 3, 10 min + workers
    .venv/bin/python benchmarks/bench_ingest.py --minutes 1 --repeat 2 --workers-minutes 0
"""

from __future__ import annotations

import argparse
import ctypes
import io
import json
import os
import pickle
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
PR_SET_CHILD_SUBREAPER = 36  # prctl(2)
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


@dataclass
class Run:
    """One whole-process run: wall and CPU seconds (its process tree), peak RSS, load at start."""

    wall: float
    cpu: float
    rss_mib: float
    load: float
    stderr: str


def _become_subreaper() -> None:
    """Orphaned descendants (a forkserver left by an exiting ingest) are re-parented to this process
    instead of init, so their CPU time reaches RUSAGE_CHILDREN here once they are reaped."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0)


def _reap_orphans() -> None:
    while True:
        try:
            os.waitpid(-1, 0)
        except ChildProcessError:
            return


def _load() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def _timed(cmd: list[str], env: dict[str, str] | None = None) -> Run:
    """One child process, its wall and tree CPU seconds, peak RSS MiB and stderr."""
    load = _load()
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", WRAP, *cmd],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, **(env or {})},
    )
    wall = time.perf_counter() - t0
    _reap_orphans()
    cpu = _children_cpu() - cpu0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr[-2000:]}")
    lines = proc.stderr.strip().splitlines()
    peak = next(int(ln.split()[1]) for ln in reversed(lines) if ln.startswith("VMHWM_KB "))
    err = "\n".join(ln for ln in lines if not ln.startswith("VMHWM_KB "))
    return Run(wall, cpu, peak / 1024, load, err)


def _commands(bag_dir: Path, out: Path, cfg: Path, before: Path | None) -> dict[str, list[str]]:
    ingest = ["lcvn", "ingest", str(bag_dir), "--out", str(out), "--workers", "1"]
    old = {"lcvn ingest (before)": ingest} if before is not None else {}
    return {
        "reference": [str(REFERENCE), "-d", "scand", "-i", str(bag_dir), "-o", str(out), "--stages"],
        **old,
        "lcvn ingest": ingest,
        "lcvn ingest (reference mode)": [*ingest, "--config", str(cfg)],
    }


def _spread(values: list[float], fmt: str = ".2f") -> str:
    """'median (min-max)'."""
    return f"{statistics.median(values):{fmt}} ({min(values):{fmt}}-{max(values):{fmt}})"


def _slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of ys over xs."""
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum((x - mx) ** 2 for x in xs)


def _stages_ours(bag: str, reference_mode: bool) -> None:
    """In-process stage split of one recording's ingest (start-up counted by the parent)."""
    t0 = time.perf_counter()
    from lcvn_bench.ingest.pipeline import build_trajectories, frames_in_runs
    from lcvn_bench.sources.registry import get_reader
    from lcvn_bench.streams.config import IngestConfig
    from lcvn_bench.streams.frames import single_threaded
    from lcvn_bench.tables import trajectories_to_table, write_table

    cfg = (
        IngestConfig(sampling="reference", keep_last_frame=False, min_steps=0, stamps="record")
        if reference_mode
        else IngestConfig()
    )
    t1 = time.perf_counter()
    reader = get_reader("scand")
    picked: list[float] = []

    def select(samples):  # type: ignore[no-untyped-def]
        picked.append(time.perf_counter())  # sampling done, decoding starts
        return frames_in_runs(samples, reader, cfg)

    with single_threaded():
        samples = reader.read(Path(bag), cfg, select)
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
                "open+index+sample+poses+stamps": picked[0] - t1,
                "read+decode+resize+encode frames": t2 - picked[0],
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


def _burn(n: int) -> float:
    t = time.perf_counter()
    x = 0
    for i in range(n):
        x += i
    return time.perf_counter() - t


def _parallel_ceiling(n: int = 10_000_000) -> float:
    """Speed-up of two pure-Python busy loops run side by side over one after the other: what a
    second worker can gain at this moment's machine load (2.0 on two free cores)."""
    import multiprocessing

    t0 = time.perf_counter()
    _burn(n)
    _burn(n)
    serial = time.perf_counter() - t0
    with multiprocessing.get_context("fork").Pool(2) as pool:
        t0 = time.perf_counter()
        pool.map(_burn, [n, n])
        parallel = time.perf_counter() - t0
    return serial / parallel


def _workers(args: argparse.Namespace) -> None:
    """-j 1 vs -j 2 on a tree of 4 recordings of ``--workers-minutes`` (hard links of one bag under
    four names: four recordings to the ingester, no extra disk), alternating."""
    minutes = args.workers_minutes
    src = _bag(args.work, minutes)
    tree = args.work / f"tree4x{minutes:g}min"
    bag_dir = tree / "random_mdps"
    bag_dir.mkdir(parents=True, exist_ok=True)
    for i in range(4):
        link = bag_dir / f"bench_spot_{i}.bag"
        if not link.exists():
            os.link(src, link)
    runs: dict[int, list[Run]] = {1: [], 2: []}
    ceiling = []
    for _ in range(args.repeat):
        ceiling.append(_parallel_ceiling())
        for j in (1, 2):
            out = args.work / "out" / f"tree-j{j}"
            shutil.rmtree(out, ignore_errors=True)
            runs[j].append(_timed(["lcvn", "ingest", str(tree), "--out", str(out), "--workers", str(j)]))
    print(f"\nworkers: a tree of 4 x {minutes:g} min bags, {args.repeat} alternating rounds (-j 1, -j 2)")
    print(f"{'workers':>8} {'wall s':>20} {'CPU s':>20} {'load (1 min)':>18}")
    for j in (1, 2):
        r = runs[j]
        loads = [x.load for x in r]
        print(
            f"{'-j ' + str(j):>8} {_spread([x.wall for x in r]):>20} {_spread([x.cpu for x in r]):>20} "
            f"{_spread(loads):>18}"
        )
    ratios = [a.wall / b.wall for a, b in zip(runs[1], runs[2], strict=True)]
    print(f"  -j 2 speed-up over -j 1 (per round): {_spread(ratios)}x")
    print(f"  control, 2 busy loops side by side vs in turn (per round): {_spread(ceiling)}x")


def _bag(work: Path, minutes: float) -> Path:
    bag_dir = work / f"{minutes:g}min" / "random_mdps"
    bag = bag_dir / "bench_spot.bag"
    if not bag.exists():
        bag_dir.mkdir(parents=True, exist_ok=True)
        write_bag(bag, minutes)
    return bag


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 3.0, 10.0], help="bag lengths to test")
    ap.add_argument(
        "--work",
        type=Path,
        default=Path(tempfile.gettempdir()) / "lcvn_bench_ingest",
        help="where the bags are written (kept, so a second run skips writing them)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="rounds (each: every method once, in turn)")
    ap.add_argument(
        "--workers-minutes",
        type=float,
        default=3.0,
        help="length of each of the 4 bags of the -j 1 / -j 2 tree (0: no workers measurement)",
    )
    ap.add_argument(
        "--before",
        type=Path,
        help="a checkout of an earlier version (its lcvn_bench/ on PYTHONPATH) to time beside this one",
    )
    ap.add_argument("--no-stages", action="store_true", help="skip the in-process stage split")
    ap.add_argument("--stages-ours", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.stages_ours:
        _stages_ours(args.stages_ours[0], args.stages_ours[1] == "1")
        return
    _become_subreaper()
    print(f"load average at start: {Path('/proc/loadavg').read_text().strip()} ({os.cpu_count()} CPUs)")
    cfg = args.work / "reference_mode.toml"
    args.work.mkdir(parents=True, exist_ok=True)
    cfg.write_text(REFERENCE_MODE)
    bags = {m: _bag(args.work, m) for m in args.minutes}
    names = list(_commands(Path("x"), Path("x"), cfg, args.before))
    runs: dict[tuple[float, str], list[Run]] = {}
    outs: dict[tuple[float, str], Path] = {}
    stage_rows, checks = [], []
    for minutes, bag in bags.items():
        for _ in range(args.repeat):  # rounds: reference, then ours, moments apart
            for name in names:
                out = args.work / "out" / f"{minutes:g}-{name.replace(' ', '_')}"
                shutil.rmtree(out, ignore_errors=True)
                env = {"PYTHONPATH": str(args.before)} if "(before)" in name else None
                got = _timed(_commands(bag.parent, out, cfg, args.before)[name], env)
                runs.setdefault((minutes, name), []).append(got)
                outs[(minutes, name)] = out
        ref_stages = [json.loads(r.stderr.strip().splitlines()[-1]) for r in runs[(minutes, "reference")]]
        st = {k: statistics.median(d[k] for d in ref_stages) for k in ref_stages[0]}
        st["start-up + imports (rest)"] = statistics.median(
            r.wall for r in runs[(minutes, "reference")]
        ) - sum(st.values())
        stage_rows.append((minutes, "reference (median of its runs)", st))
        if not args.no_stages:
            for label, mode in [("lcvn ingest (one in-process run)", False)]:
                proc = subprocess.run(
                    [sys.executable, __file__, "--stages-ours", str(bag), "1" if mode else "0"],
                    capture_output=True,
                    text=True,
                    check=True,
                )
                stage_rows.append((minutes, label, json.loads(proc.stdout.strip().splitlines()[-1])))
        checks.append(
            (minutes, _compare(outs[(minutes, "reference")], outs[(minutes, "lcvn ingest (reference mode)")]))
        )

    print(f"\nwhole processes, {args.repeat} rounds; median (min-max)")
    head = f"{'bag':>7} {'MiB':>5}  {'method':<29} {'wall s':>20} {'CPU s':>20} {'peak RSS MiB':>13}"
    print(f"{head} {'vs reference (wall)':>20} {'load (1 min)':>18}")
    for minutes, bag in bags.items():
        mib = bag.stat().st_size / 2**20
        ref = runs[(minutes, "reference")]
        for name in names:
            r = runs[(minutes, name)]
            ratio = (
                "" if name == "reference" else _spread([a.wall / b.wall for a, b in zip(ref, r, strict=True)])
            )
            print(
                f"{minutes:>5g}min {mib:>5.0f}  {name:<29} {_spread([x.wall for x in r]):>20} "
                f"{_spread([x.cpu for x in r]):>20} {statistics.median(x.rss_mib for x in r):>13.0f} "
                f"{ratio + ('x' if ratio else ''):>20} {_spread([x.load for x in r]):>18}"
            )
    if len(bags) > 1:
        xs = list(bags)
        print("\nmarginal cost: slope of median CPU s (wall s) over minutes of recording")
        slopes = {}
        for name in names:
            cpu = [statistics.median(x.cpu for x in runs[(m, name)]) for m in xs]
            wall = [statistics.median(x.wall for x in runs[(m, name)]) for m in xs]
            slopes[name] = _slope(xs, cpu)
            print(f"  {name:<29} {slopes[name]:.3f} CPU-s/min ({_slope(xs, wall):.3f} wall-s/min)")
        for name in names[1:]:
            print(f"  reference / {name}: {slopes['reference'] / slopes[name]:.2f}x per minute (CPU)")
    print("\nstages (seconds)")
    for minutes, name, st in stage_rows:
        parts = ", ".join(f"{k} {v:.2f}" for k, v in st.items())
        print(f"  {minutes:g} min  {name}: {parts}")
    print("\nreference mode vs reference output")
    for minutes, c in checks:
        print(f"  {minutes:g} min: {json.dumps(c)}")
        if not (c["same_ids"] and c["identical_poses"]):
            raise SystemExit("reference mode does not reproduce the reference's trajectories")
    if args.workers_minutes > 0:
        _workers(args)
    print(f"\nload average at end: {Path('/proc/loadavg').read_text().strip()}")


if __name__ == "__main__":
    main()
