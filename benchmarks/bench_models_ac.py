"""WM+AC per-navigation-step time: one actor decision plus one imagined latent, as the paper's
appendix table "Inference time per step" counts it (LCVN-WM + LCVN-AC 6.4 s, NWM + LCVN-AC 11.2 s,
A100 class GPU, 50 DDIM steps per frame).

Measured in one run, on random weights (time does not depend on the weights):
- ``wm``: the WM's ``sample_next`` alone (the baseline: imagination without the agent);
- ``wm+ac``: ``LCVNAgent`` actor step + ``sample_next``, i.e. one step of ``LCVNAgent.navigate``.

Tiny on CPU always (batch 1, the predictor's DDIM steps); the XL WM with the released agent sizes
where a GPU is available (bf16 autocast, 10 and 50 DDIM steps).

    .venv/bin/python benchmarks/bench_models_ac.py            # tiny on CPU (+ XL on a GPU)
    .venv/bin/python benchmarks/bench_models_ac.py --xl-cpu   # also one XL step on CPU (slow)
"""

from __future__ import annotations

import argparse
import os
import time
from typing import Any

import torch

from lcvn_bench.models.ac.agent import History, LCVNAgent
from lcvn_bench.models.ac.config import FULL, TINY, ACConfig
from lcvn_bench.models.ac.world import conditions
from lcvn_bench.models.wm.model import PRESETS, LCVNWorldModel

PAPER_S = {"LCVN-WM + LCVN-AC": 6.4, "NWM + LCVN-AC": 11.2}


def _timed(fn: Any, repeats: int, device: torch.device) -> float:
    fn()  # warm-up (and compile caches)
    if device.type == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(repeats):
        fn()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return (time.perf_counter() - t0) / repeats


def measure(
    wm_preset: str, ac_cfg: ACConfig, steps: int, device: torch.device, repeats: int
) -> dict[str, float]:
    torch.manual_seed(0)
    wm_cfg = PRESETS[wm_preset]
    # text_encoder is not built: the step is timed without language (as the release's AC rollouts)
    wm = LCVNWorldModel(wm_cfg).to(device).eval()
    shape = (wm_cfg.latent_channels, wm_cfg.latent_size, wm_cfg.latent_size)
    d = shape[0] * shape[1] * shape[2]
    agent = LCVNAgent(ac_cfg.with_sizes(latent_dim=d, text_dim=wm_cfg.text_dim)).to(device).eval()
    s0 = torch.randn(1, d, device=device)
    goal = agent.language_goal(torch.randn(1, wm_cfg.text_dim, device=device))
    plan = agent.plan_proposal(agent.code(s0), goal).mean
    hist = History(s0, wm_cfg.context, ac_cfg.action_dim)
    bf16 = device.type == "cuda"

    def wm_only() -> None:
        with torch.no_grad(), torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            a = torch.zeros(1, ac_cfg.action_dim, device=device)
            ctx, acts = hist.query(a)
            cond = conditions(acts, alignment=wm_cfg.alignment, dt=wm_cfg.dt)
            wm.sample_next(ctx.reshape(1, wm_cfg.context, *shape), cond, None, steps=steps)

    def wm_ac() -> None:
        with torch.no_grad(), torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
            a = agent.actor.squash(agent.actor(s0, goal, plan).mean)
            ctx, acts = hist.query(a.float())
            cond = conditions(acts, alignment=wm_cfg.alignment, dt=wm_cfg.dt)
            wm.sample_next(ctx.reshape(1, wm_cfg.context, *shape), cond, None, steps=steps)

    return {"wm": _timed(wm_only, repeats, device), "wm+ac": _timed(wm_ac, repeats, device)}


def report(repeats: int = 10, xl_cpu: bool = False) -> None:
    """Print the table (also called by bench_models.py as its WM+AC section)."""
    torch.set_num_threads(1)
    with open("/proc/loadavg") as f:
        print(f"load average: {f.read().split()[:3]}  (pid {os.getpid()})")
    print(f"paper, s per navigation step (A100 class, 50 DDIM steps): {PAPER_S}")
    rows = []
    cpu = torch.device("cpu")
    for steps in (4, 10):
        rows.append(("tiny WM + tiny AC", "cpu", steps, measure("tiny", TINY, steps, cpu, repeats)))
    if xl_cpu:
        rows.append(("XL WM + full AC", "cpu", 10, measure("XL", FULL, 10, cpu, 1)))
    if torch.cuda.is_available():
        gpu = torch.device("cuda")
        name = torch.cuda.get_device_name(0)
        for steps in (10, 50):
            rows.append(
                (f"XL WM + full AC ({name})", "cuda", steps, measure("XL", FULL, steps, gpu, repeats))
            )
    print(f"{'configuration':<44} {'dev':<5} {'DDIM':>5} {'WM alone s':>11} {'WM+AC s':>9} {'AC share':>9}")
    for label, dev, steps, r in rows:
        share = (r["wm+ac"] - r["wm"]) / r["wm+ac"]
        print(f"{label:<44} {dev:<5} {steps:>5} {r['wm']:>11.4f} {r['wm+ac']:>9.4f} {share:>8.1%}")
    with open("/proc/loadavg") as f:
        print(f"load average at end: {f.read().split()[:3]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--xl-cpu", action="store_true", help="also time one XL step on CPU")
    args = ap.parse_args()
    report(args.repeats, args.xl_cpu)


if __name__ == "__main__":
    main()
