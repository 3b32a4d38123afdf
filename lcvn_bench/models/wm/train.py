"""``lcvn-bench train wm``: build the preset, read the windows, run the shared training loop."""

from __future__ import annotations

import os
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from lcvn_bench.errors import UsageError
from lcvn_bench.models.training import TrainConfig, TrainResult, with_overrides

#: Optimisation per preset: tiny as models.md §4.3 measured; the full presets are the release's
#: (AdamW 8e-4, wd 1e-3, betas (0.9, 0.99), 80k warmup, cosine to 247.2k steps, clip 2, EMA 0.9999).
TRAIN_PRESETS: dict[str, TrainConfig] = {
    "tiny": TrainConfig(
        max_steps=6000, batch_size=16, lr=3e-3, warmup_steps=100, ema_decay=0.999, checkpoint_every=500
    ),
    **{
        p: TrainConfig(
            max_steps=247_200,
            batch_size=12,
            lr=8e-4,
            warmup_steps=80_000,
            ema_decay=0.9999,
            checkpoint_every=5000,
            log_every=50,
            threads=0,
        )
        for p in ("S", "B", "L", "XL")
    },
}


def latent_cache_dir() -> Path:
    root = os.environ.get("LCVN_BENCH_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "lcvn-bench"
    )
    return Path(root) / "latents"


def make_codec(cfg: Any) -> Any:
    from lcvn_bench.models.common.latent import AutoencoderKLCodec, LatentCodec, PixelCodec

    codec: LatentCodec
    if cfg.codec == "pixels":
        codec = PixelCodec(cfg.pixel_size, cfg.pixel_unshuffle)
    else:
        codec = AutoencoderKLCodec(cfg.codec_model or "stabilityai/sd-vae-ft-ema")
    if tuple(codec.latent_shape) != (cfg.latent_channels, cfg.latent_size, cfg.latent_size):
        raise UsageError(
            f"the {cfg.codec} codec gives latents {codec.latent_shape}, the model expects "
            f"{(cfg.latent_channels, cfg.latent_size, cfg.latent_size)}"
        )
    return codec


#: Smallest standard deviation an action dimension is divided by (metres, radians): a dimension
#: that barely varies (dy of a unicycle) must not be blown up into noise.
MIN_ACTION_STD = 0.01


def action_statistics(data: Any) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Per-dimension mean and std of [dx, dy, dyaw] over every action of ``data``'s trajectories."""
    import numpy as np

    acts = np.concatenate([t.actions for t in data.trajectories if len(t.actions)])
    mean = acts.mean(axis=0)
    std = np.maximum(acts.std(axis=0), MIN_ACTION_STD)
    return (
        tuple(round(float(v), 6) for v in mean),  # type: ignore[return-value]
        tuple(round(float(v), 6) for v in std),
    )


def change_statistic(data: Any) -> float:
    """Std of the one-step latent changes (frame t+1 - frame t) over ``data``'s trajectories."""
    import numpy as np

    total, sq, n = 0.0, 0.0, 0
    for t in data.trajectories:
        lat = np.asarray(t.latents, dtype=np.float64)
        if len(lat) > 1:
            d = lat[1:] - lat[:-1]
            total, sq, n = total + float(d.sum()), sq + float((d * d).sum()), n + d.size
    if n == 0:
        return 1.0
    mean = total / n
    return round(max((sq / n - mean * mean) ** 0.5, 1e-3), 6)


def train(
    dataset: str,
    out: str | Path,
    *,
    preset: str = "tiny",
    split: str = "train",
    options: dict[str, str] | None = None,
    overrides: dict[str, Any] | None = None,
    resume: bool = True,
    push: str | None = None,
) -> TrainResult:
    """Train LCVN-WM ``preset`` (with model ``options``) on ``split`` of ``dataset`` into ``out``."""
    import torch

    from lcvn_bench.models import training
    from lcvn_bench.models.data import load_windows
    from lcvn_bench.models.wm.model import LCVNWorldModel, preset_config

    cfg = preset_config(preset, options)
    tcfg = with_overrides(TRAIN_PRESETS.get(preset, TRAIN_PRESETS["S"]), **(overrides or {}))
    codec = make_codec(cfg)
    data = load_windows(
        dataset,
        split,
        codec,
        window=cfg.frames,
        alignment=cfg.alignment,  # type: ignore[arg-type]
        dt=cfg.dt,
        cache_dir=latent_cache_dir() if cfg.codec != "pixels" else None,
    )
    mean, std = action_statistics(data)
    cfg = replace(cfg, action_mean=mean, action_std=std)
    if cfg.target == "change":
        cfg = replace(cfg, change_std=change_statistic(data))
    if resume:
        training.refuse_other_config(
            out,
            asdict(cfg),
            what="model config",
            hint="resume with the same --preset, --option values and dataset, or choose a new --out",
        )
    torch.manual_seed(tcfg.seed)
    model = LCVNWorldModel(cfg)
    if cfg.use_language:  # embed every instruction once, in batches, before the loop
        texts = sorted({v for t in data.trajectories for v in t.instructions.values()})
        model.text_encoder().encode(texts)
    info = {
        "model": "lcvn-wm",
        "preset": preset,
        "dataset": str(dataset),
        "split": split,
        "trajectories": len(data.trajectories),
        "windows": len(data),
        "skipped": [f"{i}: {r}" for i, r in data.skipped],
        "parameters": sum(p.numel() for p in model.parameters()),
        "codec": codec.describe(),
    }
    result = training.train(model, data, tcfg, out, resume=resume, run_info=info)
    if push:
        from lcvn_bench.models.checkpoint import push_model

        push_model(LCVNWorldModel.from_pretrained(str(Path(out) / "model")), push)
    return result
