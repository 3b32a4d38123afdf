"""Embedding every instruction of a dataset: the retrieval baseline's two encoders, one run.

Reads the unique texts of an instructions table (e.g. ``03_drafts/instructions.parquet`` of a
``bench_scale.py --sizes 40000`` build: ~117k texts, LCVN's count), then in this process, no cache:

- ``minilm-static`` on all of them (the first call includes embedding each distinct token once);
- ``minilm`` (the model's forward pass) on the first ``--minilm-limit`` of them (sorted), its rate
  extrapolated to all: at ~50 texts/s on 2 cores the whole set would take most of an hour;
- both again on the same ``--minilm-limit`` texts: the static encoder's rate on the same input,
  and how often the two agree on each text's nearest other text (leave-one-out).

    .venv/bin/python benchmarks/bench_embed.py /tmp/lcvn-bench-scale/n40000/03_drafts/instructions.parquet
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _timed(encoder, texts: list[str]) -> tuple[np.ndarray, float, float]:
    t0, c0 = time.perf_counter(), time.process_time()
    out = encoder.encode(texts)
    return out, time.perf_counter() - t0, time.process_time() - c0


def _nearest_other(e: np.ndarray) -> np.ndarray:
    sims = e @ e.T
    np.fill_diagonal(sims, -np.inf)
    return sims.argmax(axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("instructions", type=Path, help="an instructions Parquet table (column text)")
    ap.add_argument("--minilm-limit", type=int, default=3000, help="texts the full model embeds")
    args = ap.parse_args()

    import pyarrow.parquet as pq
    import torch

    from lcvn_bench.baselines.sentence_encoders import SentenceEncoder, StaticTokenEncoder, default_model_path

    column = pq.read_table(args.instructions, columns=["text"]).column("text").to_pylist()
    texts = sorted({t for t in column if t})
    load = os.getloadavg()
    print(f"{len(texts):,} unique texts from {args.instructions}; torch threads {torch.get_num_threads()}, "
          f"{os.cpu_count()} CPUs, load {load[0]:.2f}")  # fmt: skip
    model = SentenceEncoder(default_model_path())
    model.encode(texts[:8])  # load the weights outside the timings
    static = StaticTokenEncoder(model)
    _, wall, cpu = _timed(static, texts)
    print(f"minilm-static, all {len(texts):,}: {wall:.1f} s wall, {cpu:.1f} s CPU "
          f"({len(texts) / wall:,.0f} texts/s; {len(static._vectors):,} distinct tokens)")  # fmt: skip
    sub = texts[: args.minilm_limit]
    e_model, wall_m, cpu_m = _timed(model, sub)
    rate = len(sub) / wall_m
    print(f"minilm, first {len(sub):,}: {wall_m:.1f} s wall, {cpu_m:.1f} s CPU ({rate:.1f} texts/s; "
          f"all {len(texts):,} at that rate: {len(texts) / rate / 60:.0f} min)")  # fmt: skip
    fresh = StaticTokenEncoder(model)
    e_static, wall_s, cpu_s = _timed(fresh, sub)
    print(f"minilm-static, the same {len(sub):,} from cold: {wall_s:.1f} s wall, {cpu_s:.1f} s CPU "
          f"({len(sub) / wall_s:,.0f} texts/s)")  # fmt: skip
    agree = float((_nearest_other(e_model) == _nearest_other(e_static)).mean())
    print(f"nearest other text, static vs model (leave-one-out, those {len(sub):,}): same for {agree:.1%}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak RSS {peak:.0f} MiB; load at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
