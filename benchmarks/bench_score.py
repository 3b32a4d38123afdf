"""Scoring speed: 5,101 synthetic episodes (navigation only) and SSIM/PSNR per 256x256 pair vs scikit-image.

Run: .venv/bin/python benchmarks/bench_score.py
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

    try:
        from skimage.metrics import peak_signal_noise_ratio, structural_similarity
    except ImportError:
        print("scikit-image not installed: SSIM comparison skipped")
        return 0
    a = rng.integers(0, 256, (256, 256, 3)) / 255.0
    b = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    reps = 30

    def timed(fn) -> tuple[float, float, float]:
        """(best wall ms, mean process CPU ms, value): CPU time is less disturbed by other processes."""
        v = fn()
        c0 = time.process_time()
        best = min(_wall(fn) for _ in range(reps)) * 1e3
        return best, (time.process_time() - c0) / reps * 1e3, v

    ours_ms, ours_cpu, ours_v = timed(lambda: (ssim(a, b), psnr(a, b)))
    sk_ms, sk_cpu, sk_v = timed(
        lambda: (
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
    )
    print(f"SSIM + PSNR per 256x256x3 pair (float64, best of {reps}; CPU = mean process time):")
    for name, ms, cpu, v in (
        ("lcvn-bench", ours_ms, ours_cpu, ours_v),
        ("scikit-image", sk_ms, sk_cpu, sk_v),
    ):
        print(f"  {name:<13} {ms:6.2f} ms (CPU {cpu:6.2f} ms)  SSIM {v[0]:.12f}  PSNR {v[1]:.9f}")
    print(f"  speed-up {sk_ms / ours_ms:.2f}x wall, {sk_cpu / ours_cpu:.2f}x CPU (target >= 3x)")
    print(f"  |dSSIM| = {abs(ours_v[0] - sk_v[0]):.2e}, |dPSNR| = {abs(ours_v[1] - sk_v[1]):.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
