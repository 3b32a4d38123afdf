"""LCVN-Uni per-step inference time: the tiny preset on CPU, and (with CUDA) the 7B architecture.

One navigation step of Uni emits the action text (3 free bin tokens) and the next frame's image
tokens. The tiny preset is timed with the KV cache (what ``predict`` runs) against the same steps
without the cache (every token re-runs the whole sequence), in one run. With a CUDA device the
Anole-7B architecture (transformers' Chameleon classes, random bf16 weights: no download) is timed
generating one step's 784 image tokens + 20 text tokens with the KV cache. The paper reports 20.5 s
per step for LCVN-Uni (A100 80 GB, val seen, action + imagination).

    .venv/bin/python benchmarks/bench_models_uni.py [--checkpoint RUN] [--steps 20]
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import torch

PAPER_S_PER_STEP = 20.5


def _tiny(checkpoint: str | None) -> Any:
    from lcvn_bench.models.checkpoint import load_model
    from lcvn_bench.models.uni.model import LcvnUni, UniConfig

    if checkpoint:
        return load_model(LcvnUni, checkpoint).eval()
    frames = np.random.default_rng(0).integers(0, 255, (64, 32, 32, 3), dtype=np.uint8)
    return LcvnUni.create(UniConfig(), frames, ["walk past the door and stop by the bench"]).eval()


def bench_tiny(checkpoint: str | None, steps: int) -> None:
    torch.set_num_threads(1)
    model = _tiny(checkpoint)
    codes = model.vq.encode(np.random.default_rng(1).integers(0, 255, (3, 32, 32, 3), dtype=np.uint8))
    images = model.context_images(codes, 2)
    text = "walk past the glass office, turn left at the gray door and stop by the wall"
    action = [0.25, 0.0, 0.05]  # teacher-forced, so a random or early-stopping model is timed the same
    n_tok = 3 + 1 + model.vq.tokens_per_frame + 1 + 10  # bins, <boi>, image, <eoi>, the forced text
    rows = []
    for use_cache in (True, False):
        model.step(text, images, forced_action=action, use_cache=use_cache)  # warm-up
        t0 = time.perf_counter()
        for _ in range(steps):
            model.step(text, images, forced_action=action, use_cache=use_cache)
        dt = (time.perf_counter() - t0) / steps
        rows.append((use_cache, dt))
    n_par = sum(p.numel() for p in model.lm.parameters()) / 1e6
    print(f"tiny LCVN-Uni ({n_par:.2f} M parameters), CPU, 1 thread")
    print(f"{'decoding':<22}{'s/step':>10}{'tokens/s':>12}{'vs paper 20.5 s':>18}")
    for use_cache, dt in rows:
        name = "KV cache" if use_cache else "no cache (baseline)"
        print(f"{name:<22}{dt:>10.4f}{n_tok / dt:>12.0f}{PAPER_S_PER_STEP / dt:>17.0f}x")
    print(f"KV cache speed-up: {rows[1][1] / rows[0][1]:.2f}x")


def bench_7b(prompt_tokens: int = 2200) -> None:
    if not torch.cuda.is_available():
        print("7B architecture: skipped (no CUDA device)")
        return
    import transformers

    from lcvn_bench.models.uni.anole import anole_class

    cfg = transformers.ChameleonConfig(vocab_size=65536 + 1554)  # Chameleon-7B sizes + the bin tokens
    with torch.device("cuda"):
        model = anole_class()(cfg).to(torch.bfloat16).eval()
    ids = torch.randint(4, 8000, (1, prompt_tokens), device="cuda")
    new = 784 + 20
    with torch.no_grad():
        model.generate(input_ids=ids, max_new_tokens=8, min_new_tokens=8, do_sample=False)
        torch.cuda.synchronize()
        t0 = time.perf_counter()
        model.generate(input_ids=ids, max_new_tokens=new, min_new_tokens=new, do_sample=False)
        torch.cuda.synchronize()
    dt = time.perf_counter() - t0
    print(
        f"7B (random bf16 weights, {torch.cuda.get_device_name()}): "
        f"prompt {prompt_tokens}, {new} new tokens: "
        f"{dt:.2f} s/step, {new / dt:.0f} tokens/s (paper: {PAPER_S_PER_STEP} s/step on A100)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--checkpoint", default=None, help="a trained Uni run or model folder (default: random init)"
    )
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()
    with open("/proc/loadavg") as f:
        print("load average:", f.read().split()[:3])
    bench_tiny(args.checkpoint, args.steps)
    bench_7b()


if __name__ == "__main__":
    main()
