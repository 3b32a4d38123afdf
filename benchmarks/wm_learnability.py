"""How much of a one-step latent change can be learnt from (k context latents, the action), and by what.

    .venv/bin/python benchmarks/wm_learnability.py --dataset work/demo-train/06_dataset \
        [--checkpoint demo] [--models cnn,ldit-released,ldit-standard] [--seeds 0,1,2] [--steps 1000] \
        [--eval-dataset work/demo/06_dataset]

The conditioning probe asks whether a trained LCVN-WM uses its action; this asks whether the data
allow it and whether the WM's network can learn it at all, apart from diffusion training. Each model
is trained as a deterministic regressor (mean squared error, AdamW, batch ``--batch``) of the
next latent's change over its std, from the k GT context latents and the GT action, on the train
split's one-step windows, and scored on ``--eval-split``'s windows (of ``--eval-dataset``, default
the same dataset) by the next-latent MSE with the GT action, a zero action (a stop), another
window's action, against copy-last:

- ``cnn``: a small convolutional network (4 residual 3x3 blocks, 32 channels, the action in by
  FiLM): an independent estimate of how predictable the change is.
- ``ldit-released`` / ``ldit-standard``: the checkpoint's own LDiT (its config, language off), with
  the release's residual form (DFoT's blocks) or DiT's standard one, fed the target frame as pure
  noise at level 999 and read through x0 from its v-prediction: exactly what the first DDIM step of
  ``sample_next`` starts from, trained for that step alone.

Latents are the checkpoint's codec (the tiny preset's 16 px pixels). One row per model and seed, then
mean +- sample sd per model; the seed sets the initialisation and the batch order.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import replace
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn


class ConvRegressor(nn.Module):
    """(k context latents, action) -> change of the next latent over its std."""

    def __init__(
        self, channels: int, k: int, stats: tuple[torch.Tensor, torch.Tensor], width: int = 32
    ) -> None:
        super().__init__()
        self.register_buffer("mean", stats[0])
        self.register_buffer("std", stats[1])
        self.action = nn.Sequential(nn.Linear(3, width), nn.SiLU(), nn.Linear(width, width))
        self.inp = nn.Conv2d(channels * k, width, 3, padding=1)
        self.body = nn.ModuleList(nn.Conv2d(width, width, 3, padding=1) for _ in range(4))
        self.film = nn.ModuleList(nn.Linear(width, 2 * width) for _ in range(4))
        self.out = nn.Conv2d(width, channels, 3, padding=1)

    def forward(self, ctx: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        h = self.inp(ctx.flatten(1, 2))
        e = self.action((action - self.mean) / self.std)
        for conv, film in zip(self.body, self.film, strict=True):
            scale, shift = film(e)[..., None, None].chunk(2, dim=1)
            h = h + conv(F.silu(h * (1 + scale) + shift))
        return self.out(F.silu(h))


class LDiTRegressor(nn.Module):
    """The WM's network read at level 999: x0 of the target from pure noise (the first DDIM step)."""

    def __init__(self, config: Any) -> None:
        super().__init__()
        from lcvn_bench.models.wm.model import LCVNWorldModel

        self.wm = LCVNWorldModel(config)
        self.k = config.context

    def forward(self, ctx: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        from lcvn_bench.models.common import diffusion as D
        from lcvn_bench.models.probe import query

        wm = self.wm
        noise = torch.randn_like(ctx[:, :1])  # the model's own draws: seeded by torch.manual_seed
        x = torch.cat([wm.to_diffused(ctx), noise], dim=1)
        levels = torch.full((len(ctx), self.k + 1), -1)
        levels[:, -1] = wm.config.timesteps - 1
        v = wm(x, levels, query(action, self.k, wm.config.dt))
        x0, _ = D.x0_eps_from_v(wm.schedule, x, levels.clamp(min=0), v)
        return x0[:, -1]  # the change over change_std (target=change) or the frame (target=frame)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dataset", required=True, help="an exported dataset (06_dataset of a build)")
    ap.add_argument("--checkpoint", default="demo", help="WM whose codec and config are used")
    ap.add_argument("--train-split", default="train")
    ap.add_argument("--eval-split", default="val_seen")
    ap.add_argument(
        "--eval-dataset", default="", help="score on this dataset's --eval-split (default: --dataset's)"
    )
    ap.add_argument("--models", default="cnn,ldit-released,ldit-standard")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=1e-3)
    args = ap.parse_args()
    torch.set_num_threads(1)

    from lcvn_bench.models.ac.world import load_world
    from lcvn_bench.models.data import load_windows
    from lcvn_bench.models.probe import other, windows
    from lcvn_bench.models.wm.train import latent_cache_dir

    world, info = load_world(args.checkpoint)
    k, cache = world.context_frames, latent_cache_dir()
    train = load_windows(args.dataset, args.train_split, world.codec, window=1, cache_dir=cache)
    held_dataset = args.eval_dataset or args.dataset
    held = load_windows(held_dataset, args.eval_split, world.codec, window=1, cache_dir=cache)
    t = windows(train, k, every=1)
    ctx, nxt, act = t["context"], t["next"], t["action"]
    e = windows(held, k, every=1)
    e_ctx, e_nxt, e_act = e["context"], e["next"], e["action"]
    shuffled = e_act[torch.from_numpy(other(e["owner"]))]
    change_std = float((nxt - ctx[:, -1]).std())
    stats = (act.mean(0), act.std(0))
    target_is_change = world.wm.config.target == "change"
    scale = change_std if target_is_change else 1.0

    def target(c: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
        return (n - c[:, -1]) / change_std if target_is_change else n

    def predicted_next(model: nn.Module, a: torch.Tensor) -> torch.Tensor:
        out = model(e_ctx, a)
        return e_ctx[:, -1] + scale * out if target_is_change else out

    def mse(a: torch.Tensor, b: torch.Tensor) -> float:
        return float(((a - b) ** 2).mean())

    copy = mse(e_ctx[:, -1], e_nxt)
    print(
        f"checkpoint {info['checkpoint']}: k={k}, latents {tuple(nxt.shape[1:])}; "
        f"{len(nxt)} {args.train_split} windows, {len(e_nxt)} {args.eval_split} windows; "
        f"change std {change_std:.4f}; "
        f"{args.steps} steps of batch {args.batch}, lr {args.lr}"
    )
    print(
        f"{'model':<15} {'seed':>4} {'GT':>8} {'zero':>8} {'shuffled':>8} {'copy-last':>9} "
        f"{'GT/zero':>7} {'GT/copy':>7} {'train loss':>10} {'s':>5}"
    )
    results: dict[str, list[tuple[float, float]]] = {}
    for name in args.models.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            torch.manual_seed(seed)
            if name == "cnn":
                model: nn.Module = ConvRegressor(ctx.shape[2], k, stats)
            elif name.startswith("ldit-"):
                config = replace(
                    world.wm.config,
                    residual=name.removeprefix("ldit-"),
                    use_language=False,
                    action_mean=tuple(stats[0].tolist()),
                    action_std=tuple(stats[1].tolist()),
                    change_std=change_std,
                )
                model = LDiTRegressor(config)
            else:
                raise SystemExit(f"unknown model {name!r} (cnn, ldit-released, ldit-standard)")
            opt = torch.optim.AdamW(model.parameters(), lr=args.lr)
            order = torch.Generator().manual_seed(seed)
            losses: list[float] = []
            t0 = time.perf_counter()
            for _ in range(args.steps):
                idx = torch.randint(0, len(nxt), (args.batch,), generator=order)
                loss = (model(ctx[idx], act[idx]) - target(ctx[idx], nxt[idx])).pow(2).mean()
                opt.zero_grad()
                loss.backward()
                opt.step()
                losses.append(float(loss.detach()))
            model.eval()
            with torch.no_grad():
                gt = mse(predicted_next(model, e_act), e_nxt)
                zero = mse(predicted_next(model, torch.zeros_like(e_act)), e_nxt)
                shuf = mse(predicted_next(model, shuffled), e_nxt)
            tail = statistics.fmean(losses[-max(1, args.steps // 4) :])
            results.setdefault(name, []).append((gt / zero, gt / copy))
            print(
                f"{name:<15} {seed:>4} {gt:>8.5f} {zero:>8.5f} {shuf:>8.5f} {copy:>9.5f} {gt / zero:>7.3f} "
                f"{gt / copy:>7.3f} {tail:>10.4f} {time.perf_counter() - t0:>5.0f}",
                flush=True,
            )
    print(f"{'model':<15} {'GT/zero':>16} {'GT/copy':>16}   (mean +- sd over seeds)")
    for name, rows in results.items():
        cells = []
        for col in zip(*rows, strict=True):
            sd = statistics.stdev(col) if len(col) > 1 else float("nan")
            cells.append(f"{statistics.fmean(col):.3f} +- {sd:.3f}" if len(col) > 1 else f"{col[0]:.3f}")
        print(f"{name:<15} {cells[0]:>16} {cells[1]:>16}")


if __name__ == "__main__":
    main()
