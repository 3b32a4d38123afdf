"""safe_load (restricted, pure-Python opcode table) against plain ``pickle.loads`` (C, unrestricted:
what the official loaders do), on traj_data.pkl-shaped pickles, in one run.

    .venv/bin/python benchmarks/bench_safepickle.py [--rows 24 400 5000] [--repeat 200]

Prints, per trajectory length T and pickle protocol, the median time per load of each and the ratio.
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import time

import numpy as np

from lcvn_bench.safepickle import safe_dumps, safe_load


def _traj(t: int) -> dict[str, object]:
    rng = np.random.default_rng(t)
    return {
        "position": rng.normal(size=(t, 2)),
        "yaw": rng.normal(size=t),
        "delta": rng.normal(size=(t - 1, 3)),
        "instruction": "walk straight and stop at the door",
        "instructions": {"concise": "a", "intricate": "b", "landmark": "c"},
        "source": "recon",
    }


def _median_s(fn, data: bytes, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn(data)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, nargs="+", default=[24, 400, 5000])
    ap.add_argument("--repeat", type=int, default=200)
    a = ap.parse_args()
    print(f"{'T':>6} {'protocol':>8} {'bytes':>8} {'pickle.loads us':>16} {'safe_load us':>13} {'ratio':>6}")
    for t in a.rows:
        for name, data in (
            ("3 (safe_dumps)", safe_dumps(_traj(t))),
            ("5", pickle.dumps(_traj(t), protocol=5)),
        ):
            base = _median_s(pickle.loads, data, a.repeat)
            ours = _median_s(safe_load, data, a.repeat)
            us = f"{base * 1e6:>16.1f} {ours * 1e6:>13.1f}"
            print(f"{t:>6} {name:>8} {len(data):>8} {us} {ours / base:>6.1f}")


if __name__ == "__main__":
    main()
