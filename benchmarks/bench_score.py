"""Scoring speed: 5,101 synthetic episodes (navigation only), SSIM/PSNR per 256x256 pair vs
scikit-image, and imagination scoring over 1, 2, ... workers (``score --workers``).

Run: .venv/bin/python benchmarks/bench_score.py [--frames N] [--workers 1,2,4]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from lcvn_bench import geometry
from lcvn_bench.records import BenchmarkTrajectory
from lcvn_bench.scoring.imagination import psnr, ssim
from lcvn_bench.scoring.manifest import build_manifest
from lcvn_bench.scoring.navigation import navigation_metrics
from lcvn_bench.scoring.predictions import write_predictions
from lcvn_bench.scoring.score import score_predictions

N_EPISODES = 5101


def _synthetic(n: int, seed: int = 0) -> list[BenchmarkTrajectory]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        t = int(rng.integers(10, 60))
        acts = np.column_stack(
            [rng.uniform(0.1, 0.5, t - 1), rng.normal(0, 0.05, t - 1), rng.normal(0, 0.2, t - 1)]
        )
        xy, yaw = geometry.integrate_actions(acts)
        out.append(
            BenchmarkTrajectory(
                f"recon_bench_{i:05d}",
                "recon",
                f"rec{i}",
                "test",
                xy,
                yaw,
                [b""] * t,
                0.25,
                {"concise": "go"},
            )
        )
    return out


def _wall(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> int:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400, help="one-step frames of the worker-scaling run")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts to time")
    args = ap.parse_args()
    navigation_speed()
    ssim_speed()
    worker_scaling(args.frames, [int(w) for w in args.workers.split(",")])
    return 0


def navigation_speed() -> None:
    m = build_manifest(_synthetic(N_EPISODES), "test", keep_frames=False)
    rng = np.random.default_rng(1)
    eps = []
    for e in m["episodes"]:
        a = np.asarray(m["trajectories"][e["trajectory"]]["actions"])
        eps.append({"id": e["id"], "actions": a + rng.normal(0, 0.02, a.shape), "stop": True})
    with tempfile.TemporaryDirectory() as d:
        p = write_predictions(Path(d) / "p.jsonl", {"split": "test", "method": {"name": "bench"}}, eps)
        score_predictions(p, m)  # warm-up
        runs = []
        for _ in range(3):  # best of 3: the machine is shared, the minimum is the least disturbed run
            t0 = time.perf_counter()
            s = score_predictions(p, m)
            runs.append(time.perf_counter() - t0)
        t_full = min(runs)
    pred = [np.asarray(e["actions"]) for e in eps]
    gt = [np.asarray(m["trajectories"][e["trajectory"]]["actions"]) for e in m["episodes"]]
    t_metrics = min(_wall(lambda: navigation_metrics(pred, gt, np.full(len(pred), 0.25))) for _ in range(3))
    print(
        f"navigation scoring of {s['n_episodes']} episodes (mean {np.mean([len(a) for a in gt]):.1f} steps):"
    )
    print(f"  end to end (parse + validate + metrics), best of 3: {t_full:.3f} s   target < 1 s")
    print(f"  metrics only, best of 3:                            {t_metrics:.3f} s")


def ssim_speed() -> int:
    rng = np.random.default_rng(1)
    try:
        from skimage.metrics import peak_signal_noise_ratio, structural_similarity
    except ImportError:
        print("scikit-image not installed: SSIM comparison skipped")
        return 0
    a = rng.integers(0, 256, (256, 256, 3)) / 255.0
    b = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    reps, rounds = 10, 5

    def timed(fn) -> tuple[float, float, float]:
        """(best wall ms, mean process CPU ms, value): CPU time is less disturbed by other processes."""
        v = fn()
        c0 = time.process_time()
        best = min(_wall(fn) for _ in range(reps)) * 1e3
        return best, (time.process_time() - c0) / reps * 1e3, v

    def ours() -> tuple[float, float]:
        return ssim(a, b), psnr(a, b)

    def skimage_pair() -> tuple[float, float]:
        return (
            structural_similarity(
                a,
                b,
                gaussian_weights=True,
                sigma=1.5,
                use_sample_covariance=False,
                data_range=1,
                channel_axis=-1,
            ),
            peak_signal_noise_ratio(a, b, data_range=1),
        )

    # Interleaved rounds: both implementations meet the same load (the machine is shared); the
    # median of the per-round ratios is the figure, with its spread.
    ratios_cpu, ratios_wall = [], []
    for _ in range(rounds):
        o_ms, o_cpu, ours_v = timed(ours)
        s_ms, s_cpu, sk_v = timed(skimage_pair)
        ratios_cpu.append(s_cpu / o_cpu)
        ratios_wall.append(s_ms / o_ms)
    print(f"SSIM + PSNR per 256x256x3 pair (float64; {rounds} interleaved rounds of {reps} calls each):")
    print(
        f"  lcvn-bench    {o_ms:6.2f} ms (CPU {o_cpu:6.2f} ms)  SSIM {ours_v[0]:.12f}  PSNR {ours_v[1]:.9f}"
    )
    print(f"  scikit-image  {s_ms:6.2f} ms (CPU {s_cpu:6.2f} ms)  SSIM {sk_v[0]:.12f}  PSNR {sk_v[1]:.9f}")
    print(
        f"  speed-up (median of rounds) {np.median(ratios_wall):.2f}x wall, {np.median(ratios_cpu):.2f}x CPU "
        f"(CPU range {min(ratios_cpu):.2f}..{max(ratios_cpu):.2f}; target >= 3x)"
    )
    print(f"  |dSSIM| = {abs(ours_v[0] - sk_v[0]):.2e}, |dPSNR| = {abs(ours_v[1] - sk_v[1]):.2e}")
    return 0


def _imagination_world(d: Path, n_frames: int) -> tuple[dict, Path]:
    """A v2 manifest with GT frames and a submission whose one-step frames total about ``n_frames``."""
    import io

    from PIL import Image

    from lcvn_bench.scoring.manifest import load_manifest, write_manifest

    rng = np.random.default_rng(2)
    t_len = 30
    n_traj = max(1, n_frames // (t_len - 4))
    trajs = []
    for i in range(n_traj):
        acts = np.column_stack([np.full(t_len - 1, 0.3), np.zeros(t_len - 1), rng.normal(0, 0.1, t_len - 1)])
        xy, yaw = geometry.integrate_actions(acts)
        frames = []
        for _ in range(t_len):
            buf = io.BytesIO()
            Image.fromarray(rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)).save(buf, format="JPEG")
            frames.append(buf.getvalue())
        trajs.append(
            BenchmarkTrajectory(
                f"recon_img_{i:04d}", "recon", f"rec{i}", "val_seen", xy, yaw, frames, 0.25, {"concise": "go"}
            )
        )
    m = load_manifest(write_manifest(build_manifest(trajs, "val_seen"), d / "m.json"))
    (d / "f").mkdir()
    yy, xx = np.mgrid[0:256, 0:256]
    eps = []
    for e in m["episodes"]:
        one = []
        for t in range(4, t_len):
            f = f"f/{e['trajectory']}_{t}.png"
            arr = np.stack([(xx + t) % 256, (yy + 3 * t) % 256, (xx + yy) % 256], -1).astype(np.uint8)
            Image.fromarray(arr).save(d / f, compress_level=1)
            one.append({"t": t, "frame": f})
        eps.append(
            {"id": e["id"], "actions": [], "stop": True, "imagination": {"one_step": one, "rollout": None}}
        )
    hdr = {"split": "val_seen", "method": {"name": "bench"}}
    hdr["imagination"] = {"context_frames": 4, "one_step": True, "rollout_steps": 1}
    # rollout_steps 1 needs one rollout frame per episode
    for e in eps:
        f = f"f/{e['id'].split('#')[0]}_r.png"
        Image.fromarray(np.zeros((256, 256, 3), dtype=np.uint8)).save(d / f)
        e["imagination"]["rollout"] = [f]
    return m, write_predictions(d / "p.jsonl", hdr, eps)


def worker_scaling(n_frames: int, workers: list[int]) -> None:
    import os

    from lcvn_bench.scoring.imagination_score import default_workers

    load = Path("/proc/loadavg").read_text().split()[0] if Path("/proc/loadavg").exists() else "?"
    with tempfile.TemporaryDirectory() as d:
        m, p = _imagination_world(Path(d), n_frames)
        print(
            f"imagination scoring (SSIM + PSNR, {os.cpu_count()} CPUs visible, default --workers "
            f"{default_workers()}; load {load}):"
        )
        ref = None
        for w in workers:
            t0 = time.perf_counter()
            s = score_predictions(p, m, workers=w)
            dt = time.perf_counter() - t0
            im = s["imagination"]
            n = im["n_one_step_frames"] + im["n_rollout_episodes"]
            same = "reference" if ref is None else ("identical" if im == ref else "DIFFERENT")
            ref = ref or im
            print(
                f"  --workers {w:<2}  {n} frames in {dt:6.2f} s  {1e3 * dt / n:6.2f} ms/frame  values: {same}"
            )


if __name__ == "__main__":
    sys.exit(main())
