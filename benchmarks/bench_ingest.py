"""Ingest throughput and memory: this ingester vs. a reference-style baseline, on one SCAND Spot bag.

Writes (with the project's writers) demo SCAND Spot bags with 1280x720 JPEG frames at 15 Hz and 50 Hz
odometry, of two lengths, then runs each method in its own subprocess (so peak RSS is the method's
own) and prints sampled frames per second and peak memory, and checks both methods sample identical
poses.

Baseline = what the reference pipeline does: deserialise every message of the image and odometry
topics, keep the sampled messages in lists, then decode each sampled JPEG at full size with PIL,
centre-crop to 4:3 and resize to 160x120 with PIL (and JPEG-encode it for the store). It uses the
same fixed 4 Hz grid as the ingester so the poses can be compared one for one.

    .venv/bin/python benchmarks/bench_ingest.py                  # 1 and 3 minute bags
    .venv/bin/python benchmarks/bench_ingest.py --minutes 0.5 1  # quicker
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

IMAGE_TOPIC = "/image_raw/compressed"
ODOM_TOPIC = "/odom"


def write_bag(path: Path, minutes: float) -> None:
    from lcvn_bench.demo.routes import make_recording
    from lcvn_bench.rawformats.scand import write_scand_bag

    rec = make_recording("scand", 7, minutes * 60.0, robot="spot", width=1280, height=720)
    write_scand_bag(path, rec.log, robot="spot")


def run_ingester(bag: Path) -> dict:
    import rosbags.highlevel  # noqa: F401  (imported before timing, as in the baseline)

    from lcvn_bench.sources.registry import get_reader
    from lcvn_bench.streams.config import IngestConfig
    from lcvn_bench.streams.frames import single_threaded

    t0 = time.perf_counter()
    with single_threaded():  # as ingest_recording runs it (one recording per worker process)
        samples = get_reader("scand").read(bag, IngestConfig())
    dt = time.perf_counter() - t0
    ok = [i for i, r in enumerate(samples.frame_reasons) if not r]
    return {
        "seconds": dt,
        "frames": len(ok),
        "t_ns": samples.t_ns[ok].tolist(),
        "xy": samples.xy_m[ok].tolist(),
        "yaw": samples.yaw_rad[ok].tolist(),
    }


def run_baseline(bag: Path) -> dict:
    from PIL import Image
    from rosbags.highlevel import AnyReader

    from lcvn_bench.geometry import yaw_from_quaternion

    t0 = time.perf_counter()
    period = 250_000_000
    synced_img: list = []
    synced_odom: list = []
    times: list[int] = []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic in (IMAGE_TOPIC, ODOM_TOPIC)]
        start = reader.start_time
        k = 0
        cur_img = cur_odom = None
        for conn, t, raw in reader.messages(connections=conns):
            while start + k * period < t:  # grid time passed: take the latest messages
                if cur_img is not None and cur_odom is not None:
                    synced_img.append(cur_img)
                    synced_odom.append(cur_odom)
                    times.append(start + k * period)
                k += 1
            msg = reader.deserialize(raw, conn.msgtype)  # every message of both topics
            if conn.topic == IMAGE_TOPIC:
                cur_img = msg
            else:
                cur_odom = msg
        if cur_img is not None and cur_odom is not None and start + k * period <= t:
            synced_img.append(cur_img)
            synced_odom.append(cur_odom)
            times.append(start + k * period)
    frames = []
    for msg in synced_img:
        img = Image.open(io.BytesIO(msg.data.tobytes())).convert("RGB")  # full-size decode
        w, h = img.size
        cw = round(h * 4 / 3) if w * 3 > h * 4 else w
        ch = h if w * 3 > h * 4 else round(w * 3 / 4)
        x0, y0 = (w - cw) // 2, (h - ch) // 2
        img = img.crop((x0, y0, x0 + cw, y0 + ch)).resize((160, 120))
        out = io.BytesIO()
        img.save(out, format="JPEG", quality=90)
        frames.append(out.getvalue())
    xy = [(m.pose.pose.position.x, m.pose.pose.position.y) for m in synced_odom]
    q = np.array(
        [
            [
                m.pose.pose.orientation.x,
                m.pose.pose.orientation.y,
                m.pose.pose.orientation.z,
                m.pose.pose.orientation.w,
            ]
            for m in synced_odom
        ]
    )
    yaw = yaw_from_quaternion(q[:, 0], q[:, 1], q[:, 2], q[:, 3])
    dt = time.perf_counter() - t0
    return {"seconds": dt, "frames": len(frames), "t_ns": times, "xy": xy, "yaw": yaw.tolist()}


def _rss_mib(field: str = "VmRSS") -> float:
    """Resident memory of this process (VmRSS) or its peak (VmHWM), MiB.

    VmHWM belongs to the process image and starts afresh at exec, unlike getrusage's ru_maxrss,
    which Linux carries over from the parent through fork + exec (and so would report the parent's
    size whenever that is larger)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def _child(method: str, bag: str) -> None:
    import cv2  # noqa: F401  (both methods start with the same libraries loaded)
    import PIL.Image  # noqa: F401
    import rosbags.highlevel  # noqa: F401

    import lcvn_bench.sources.registry  # noqa: F401

    fn = run_ingester if method == "ingester" else run_baseline
    start_rss = _rss_mib()
    out = fn(Path(bag))
    out["peak_rss_mib"] = _rss_mib("VmHWM")
    out["growth_mib"] = out["peak_rss_mib"] - start_rss
    print(json.dumps(out))


def _measure(method: str, bag: Path, repeat: int) -> dict:
    """Best of ``repeat`` runs (each in a fresh process): the machine may be shared."""
    best: dict | None = None
    for _ in range(repeat):
        proc = subprocess.run(
            [sys.executable, __file__, "--child", method, str(bag)],
            capture_output=True,
            text=True,
            check=True,
        )
        got = json.loads(proc.stdout.strip().splitlines()[-1])
        if best is None or got["seconds"] < best["seconds"]:
            best = got
    assert best is not None
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, nargs="+", default=[1.0, 3.0], help="bag lengths to test")
    ap.add_argument(
        "--work",
        type=Path,
        default=Path(tempfile.gettempdir()) / "lcvn_bench_ingest",
        help="where the bags are written (kept, so a second run skips writing them)",
    )
    ap.add_argument("--repeat", type=int, default=3, help="runs per method; the fastest is reported")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(*args.child)
        return
    rows = []
    for minutes in args.minutes:
        bag = args.work / "random_mdps" / f"bench_spot_{minutes:g}min.bag"
        if not bag.exists():
            bag.parent.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            write_bag(bag, minutes)
            print(
                f"wrote {bag} ({bag.stat().st_size / 2**20:.0f} MiB) in {time.perf_counter() - t0:.0f} s",
                file=sys.stderr,
            )
        res = {m: _measure(m, bag, args.repeat) for m in ("baseline", "ingester")}
        a, b = res["baseline"], res["ingester"]
        same = (
            a["t_ns"] == b["t_ns"]
            and np.array_equal(a["xy"], b["xy"])
            and np.allclose(a["yaw"], b["yaw"], atol=0)
        )
        if not same:
            raise SystemExit(f"poses differ between baseline and ingester on {bag}")
        for m in ("baseline", "ingester"):
            r = res[m]
            rows.append(
                (
                    minutes,
                    bag.stat().st_size / 2**20,
                    m,
                    r["frames"],
                    r["seconds"],
                    r["frames"] / r["seconds"],
                    r["peak_rss_mib"],
                    r["growth_mib"],
                )
            )
    print(
        f"{'bag':>8} {'MiB':>6} {'method':<9} {'frames':>6} {'seconds':>8} {'frames/s':>9} "
        f"{'peak RSS MiB':>13} {'RSS growth MiB':>15}"
    )
    for mins, mib, m, n, s, fps, rss, growth in rows:
        print(f"{mins:>6g}min {mib:>6.0f} {m:<9} {n:>6} {s:>8.2f} {fps:>9.1f} {rss:>13.0f} {growth:>15.0f}")
    for mins in args.minutes:
        base = next(r for r in rows if r[0] == mins and r[2] == "baseline")
        mine = next(r for r in rows if r[0] == mins and r[2] == "ingester")
        print(f"{mins:g} min: ingester {mine[5] / base[5]:.1f}x baseline frames/s; identical poses: yes")


if __name__ == "__main__":
    main()
