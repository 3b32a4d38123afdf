"""Where an LCVN-WM checkpoint stands on one-step prediction, in its own latent space.

    .venv/bin/python benchmarks/wm_diagnose.py --checkpoint RUN --dataset work/demo-train/06_dataset \
        [--split val_seen] [--ddim 1,4,10] [--every 4]

For windows of the split (k GT context latents, the GT action into the next frame; one window every
``--every`` frames), it prints in one run:

- one-step latent MSE of the DDIM sample against the GT next latent, for each ``--ddim`` step count;
  beside it the same sample with the action zeroed (equal numbers: the model ignores its action) and
  copy-last (the newest context latent);
- the x0 estimate of a single model call at noise levels 999 .. 10, the target noised from the GT
  and the context clean: what each DDIM step starts from. A model that uses its context is at least
  as good at a lower level as at 999; where it gets worse, the chain drifts.

The noise is seeded, so two runs on the same checkpoint print the same numbers.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def windows(traj, k: int, every: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(context (N, k, C, h, w), next (N, C, h, w), conditions (N, k + 1, 4)) of the split."""
    ctx, nxt, cond = [], [], []
    for t in traj.trajectories:
        for i in range(k - 1, len(t.actions), every):
            ctx.append(t.latents[i - k + 1 : i + 1])
            nxt.append(t.latents[i + 1])
            c = np.zeros((k + 1, 4), np.float32)
            c[-1, :3], c[-1, 3] = t.actions[i], 0.1  # only the target's action (context_actions=zero)
            cond.append(c)
    return torch.stack(ctx).float(), torch.stack(nxt).float(), torch.from_numpy(np.stack(cond))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True, help="WM run / model folder, Hub id or demo")
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--split", default="val_seen")
    ap.add_argument("--ddim", default="1,4,10", help="comma-separated DDIM step counts")
    ap.add_argument("--every", type=int, default=4, help="one window every N frames")
    args = ap.parse_args()
    torch.set_num_threads(1)

    from lcvn_bench.models.ac.world import load_world
    from lcvn_bench.models.common import diffusion as D
    from lcvn_bench.models.data import load_windows
    from lcvn_bench.models.wm.train import latent_cache_dir

    world, info = load_world(args.checkpoint)
    wm, k = world.wm, world.context_frames
    traj = load_windows(args.dataset, args.split, world.codec, window=1, cache_dir=latent_cache_dir())
    ctx, nxt, cond = windows(traj, k, args.every)
    mse = lambda a, b: float(((a - b) ** 2).mean())  # noqa: E731
    copy = mse(ctx[:, -1], nxt)
    shape = tuple(nxt.shape[1:])
    print(f"checkpoint {info['checkpoint']}: k={k}, latents {shape}, {len(nxt)} windows of {args.split}")
    print(f"{'DDIM steps':>10} {'WM':>8} {'WM, action 0':>13} {'copy-last':>10}")
    for steps in (int(s) for s in args.ddim.split(",")):
        with torch.no_grad():
            out = wm.sample_next(ctx, cond, None, steps=steps, generator=torch.Generator().manual_seed(0))
            out0 = wm.sample_next(
                ctx, torch.zeros_like(cond), None, steps=steps, generator=torch.Generator().manual_seed(0)
            )
        print(f"{steps:>10} {mse(out, nxt):>8.4f} {mse(out0, nxt):>13.4f} {copy:>10.4f}")
    print(f"{'level':>10} {'x0 MSE':>8}   (one call, target noised from the GT, clean context)")
    g = torch.Generator().manual_seed(1)
    for level in (999, 900, 600, 300, 100, 10):
        b = len(nxt)
        x0 = torch.cat([ctx, nxt[:, None]], 1)
        lv = torch.full((b, k + 1), -1)
        lv[:, -1] = level
        noise = torch.randn(x0.shape, generator=g)
        noised = D.q_sample(wm.schedule, x0, lv.clamp(min=0), noise)
        xk = torch.where(lv[..., None, None, None] < 0, x0, noised)
        with torch.no_grad():
            v = wm(xk, lv, cond)
        x0_hat, _ = D.x0_eps_from_v(wm.schedule, xk, lv.clamp(min=0), v)
        print(f"{level:>10} {mse(x0_hat[:, -1], nxt):>8.4f}")


if __name__ == "__main__":
    main()
