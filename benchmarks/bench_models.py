"""Model timings on this machine, each with its baseline measured in the same run.

1. tiny training steps/s (the tiny preset, batch 16, CPU, 1 thread), per-frame AdaLN (ours) against
   the release's token-wise AdaLN (same model, ``LDiT.token_wise = True``);
2. tiny sampling: ms per predicted frame per DDIM step (batch 64, 10 steps), per-frame vs token-wise;
3. XL: one forward pass (one NFE: 5 frames x 256 tokens, batch 1, fp32, CPU, no grad) with per-frame
   AdaLN; the token-wise baseline only with ``--xl-baseline`` (it doubles the minutes this takes);
4. GPU: XL time per navigation step (1 predicted frame, 10 and 50 DDIM steps, bf16) when CUDA is
   available; otherwise printed as "not measured".
5. LCVN-Uni: one navigation step (3 bin tokens + 16 image tokens) of the tiny preset on CPU, with the
   KV cache against the same step without it; with CUDA, the Anole-7B architecture (random bf16
   weights) generating one step's 784 image + 20 text tokens. The paper: 20.5 s per step (A100).

Usage: .venv/bin/python benchmarks/bench_models.py [--steps 30] [--no-xl] [--xl-baseline]
       [--uni-checkpoint RUN] [--no-uni]
The tiny model uses the hashing text encoder (no weights), so text-encoder time is not included.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from dataclasses import replace
from typing import Any

import numpy as np
import torch


def _load() -> str:
    try:
        return open("/proc/loadavg").read().split()[0]
    except OSError:
        return "?"


def _tiny(token_wise: bool):
    from lcvn_bench.models.wm.model import PRESETS, LCVNWorldModel

    torch.manual_seed(0)
    m = LCVNWorldModel(replace(PRESETS["tiny"], text_encoder="hashing", text_dim=32))
    m.ldit.token_wise = token_wise
    return m


def train_steps_per_s(token_wise: bool, steps: int) -> float:
    m = _tiny(token_wise)
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3)
    c = m.config
    g = torch.Generator().manual_seed(0)
    batch = {
        "frames": torch.randn(16, c.frames, c.latent_channels, c.latent_size, c.latent_size, generator=g),
        "actions": torch.randn(16, c.frames, 4, generator=g),
        "instruction": [f"go left {i}" for i in range(16)],
    }
    for _ in range(3):
        m.loss(batch)["loss"].backward()
    t = time.perf_counter()
    for _ in range(steps):
        loss = m.loss(batch)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    return steps / (time.perf_counter() - t)


def sample_ms(token_wise: bool, batch: int = 64, ddim: int = 10) -> float:
    m = _tiny(token_wise).eval()
    c = m.config
    ctx = torch.randn(batch, c.context, c.latent_channels, c.latent_size, c.latent_size)
    acts = torch.randn(batch, c.frames, 4)
    texts = ["turn left"] * batch
    m.sample_next(ctx, acts, texts, steps=2)
    t = time.perf_counter()
    m.sample_next(ctx, acts, texts, steps=ddim)
    return (time.perf_counter() - t) * 1000 / (batch * ddim)


def xl_forward_s(token_wise: bool, device: str = "cpu", dtype: torch.dtype = torch.float32) -> float:
    from lcvn_bench.models.wm.model import PRESETS, LCVNWorldModel

    torch.manual_seed(0)
    m = LCVNWorldModel(PRESETS["XL"]).eval().to(device=device, dtype=dtype)
    m.ldit.token_wise = token_wise
    x = torch.randn(1, 5, 4, 32, 32, device=device, dtype=dtype)
    k = torch.tensor([[0, 0, 0, 0, 500]], device=device)
    a = torch.zeros(1, 5, 4, device=device, dtype=dtype)
    text = torch.randn(1, 1, 1152, device=device, dtype=dtype)
    with torch.no_grad():
        if device == "cuda":
            m(x, k, a, text)
            torch.cuda.synchronize()
        t = time.perf_counter()
        m(x, k, a, text)
        if device == "cuda":
            torch.cuda.synchronize()
        return time.perf_counter() - t


def gpu_step_s(ddim: int) -> float:
    from lcvn_bench.models.wm.model import PRESETS, LCVNWorldModel

    m = LCVNWorldModel(replace(PRESETS["XL"], text_encoder="hashing", text_dim=512)).eval().cuda()
    ctx = torch.randn(1, 4, 4, 32, 32, device="cuda")
    acts = torch.zeros(1, 5, 4, device="cuda")
    with torch.autocast("cuda", dtype=torch.bfloat16):
        m.sample_next(ctx, acts, ["turn left"], steps=2)
        torch.cuda.synchronize()
        t = time.perf_counter()
        m.sample_next(ctx, acts, ["turn left"], steps=ddim)
        torch.cuda.synchronize()
    return time.perf_counter() - t


# --------------------------------------------------------------------------------------------------
# LCVN-Uni

UNI_PAPER_S_PER_STEP = 20.5


def _uni_tiny(checkpoint: str | None) -> Any:
    from lcvn_bench.models.checkpoint import load_model
    from lcvn_bench.models.uni.model import LcvnUni, UniConfig

    if checkpoint:
        return load_model(LcvnUni, checkpoint).eval()
    frames = np.random.default_rng(0).integers(0, 255, (64, 32, 32, 3), dtype=np.uint8)
    return LcvnUni.create(UniConfig(), frames, ["walk past the door and stop by the bench"]).eval()


def uni_tiny_step(checkpoint: str | None, steps: int) -> None:
    torch.set_num_threads(1)
    model = _uni_tiny(checkpoint)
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
        print(f"{name:<22}{dt:>10.4f}{n_tok / dt:>12.0f}{UNI_PAPER_S_PER_STEP / dt:>17.0f}x")
    print(f"KV cache speed-up: {rows[1][1] / rows[0][1]:.2f}x")


def uni_7b_step(prompt_tokens: int = 2200) -> None:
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
        f"{dt:.2f} s/step, {new / dt:.0f} tokens/s (paper: {UNI_PAPER_S_PER_STEP} s/step on A100)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=30, help="timed training steps per variant")
    ap.add_argument("--no-xl", action="store_true", help="skip the XL CPU forward (minutes, ~3 GB RAM)")
    ap.add_argument("--xl-baseline", action="store_true", help="also time XL with token-wise AdaLN")
    ap.add_argument("--uni-checkpoint", default=None, help="a trained LCVN-Uni run (default: random init)")
    ap.add_argument("--no-uni", action="store_true", help="skip the LCVN-Uni section")
    args = ap.parse_args()
    torch.set_num_threads(1)
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, torch {torch.__version__}, 1 thread")
    print(f"load average at start: {_load()}")
    print("\n| measurement | per-frame AdaLN (ours) | token-wise AdaLN (release) | ratio |")
    print("|---|---:|---:|---:|")
    a, b = train_steps_per_s(False, args.steps), train_steps_per_s(True, args.steps)
    print(f"| tiny training steps/s (batch 16, {args.steps} steps) | {a:.2f} | {b:.2f} | {a / b:.2f}x |")
    a, b = sample_ms(False), sample_ms(True)
    print(f"| tiny sampling ms / frame / DDIM step (batch 64, 10 steps) | {a:.3f} | {b:.3f} | {b / a:.2f}x |")
    if not args.no_xl:
        a = xl_forward_s(False)
        b_s = f"{xl_forward_s(True):.1f}" if args.xl_baseline else "not run"
        print(f"| XL forward, 1 NFE (batch 1, 1,280 tokens, fp32 CPU) s | {a:.1f} | {b_s} | |")
    print(f"load average at end: {_load()}")
    if torch.cuda.is_available():
        name = torch.cuda.get_device_name()
        for s in (10, 50):
            print(f"GPU {name}: XL per navigation step, DDIM {s}, bf16: {gpu_step_s(s):.3f} s (paper: 6.4 s)")
    else:
        print("GPU: not measured (no CUDA device on this machine)")
    if not args.no_uni:
        print(f"\nLCVN-Uni, load average at start: {_load()}")
        uni_tiny_step(args.uni_checkpoint, args.steps)
        uni_7b_step()
        print(f"load average at end: {_load()}")

    # ---- LCVN-WM + LCVN-AC: per navigation step, action + imagination (bench_models_ac.py) ----
    from bench_models_ac import report as wm_ac_report

    print("\n== LCVN-WM + LCVN-AC per navigation step (paper: 6.4 s; NWM + AC 11.2 s) ==")
    wm_ac_report(repeats=5)


if __name__ == "__main__":
    main()
