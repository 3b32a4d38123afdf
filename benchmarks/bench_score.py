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
        t0 = time.perf_counter()
        s = score_predictions(p, m)
        t_full = time.perf_counter() - t0
    pred = [np.asarray(e["actions"]) for e in eps]
    gt = [np.asarray(m["trajectories"][e["trajectory"]]["actions"]) for e in m["episodes"]]
    t0 = time.perf_counter()
    navigation_metrics(pred, gt, np.full(len(pred), 0.25))
    t_metrics = time.perf_counter() - t0
    print(
        f"navigation scoring of {s['n_episodes']} episodes (mean {np.mean([len(a) for a in gt]):.1f} steps):"
    )
    print(f"  end to end (parse + validate + metrics): {t_full:.3f} s   target < 1 s")
    print(f"  metrics only:                            {t_metrics:.3f} s")

    try:
        from skimage.metrics import peak_signal_noise_ratio, structural_similarity
    except ImportError:
        print("scikit-image not installed: SSIM comparison skipped")
        return 0
    a = rng.integers(0, 256, (256, 256, 3)) / 255.0
    b = np.clip(a + rng.normal(0, 0.1, a.shape), 0, 1)
    reps = 30

    def timed(fn) -> tuple[float, float]:
        fn()
        t = time.perf_counter()
        for _ in range(reps):
            v = fn()
        return (time.perf_counter() - t) / reps * 1e3, v

    ours_ms, ours_v = timed(lambda: (ssim(a, b), psnr(a, b)))
    sk_ms, sk_v = timed(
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
    print("SSIM + PSNR per 256x256x3 pair (float64):")
    print(f"  lcvn-bench:   {ours_ms:.2f} ms   SSIM {ours_v[0]:.12f}  PSNR {ours_v[1]:.9f}")
    print(f"  scikit-image: {sk_ms:.2f} ms   SSIM {sk_v[0]:.12f}  PSNR {sk_v[1]:.9f}")
    print(
        f"  speed-up {sk_ms / ours_ms:.2f}x (target >= 3x); |dSSIM| = {abs(ours_v[0] - sk_v[0]):.2e}, "
        f"|dPSNR| = {abs(ours_v[1] - sk_v[1]):.2e}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
