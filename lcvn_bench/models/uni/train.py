"""``lcvn-bench train uni``: read the split, fit the VQ, tokenize, run the shared training loop.

Samples: every step k of every training trajectory (``LcvnUni.sample``), drawn deterministically by
``UniSamples.batch(step, batch_size, seed)`` (epoch permutations seeded by (seed, epoch), one style per
sample seeded by (seed, step)), so a resumed run takes exactly the batches an uninterrupted run takes.
The VQ is fitted on the training frames before the loop (deterministic by seed) and saved with the
model, so a resumed run refits the same codebook and the checkpoint loads it back.
"""

from __future__ import annotations

import random
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lcvn_bench.errors import UsageError
from lcvn_bench.models.training import TrainConfig, TrainResult, with_overrides
from lcvn_bench.models.uni.model import LcvnUni, UniConfig, UniTrajectory
from lcvn_bench.records import STYLES

#: Optimisation per preset. tiny: AdamW 3e-3 as the other tiny presets (models.md 4.3: UNI-TINY trained
#: 600 steps); full: the release (lr 2e-4, per-device batch 1 x grad-accum 2, 20 epochs), run with the
#: Anole preset, which needs the weights and a GPU.
TRAIN_PRESETS: dict[str, TrainConfig] = {
    "tiny": TrainConfig(
        max_steps=1500, batch_size=16, lr=3e-3, warmup_steps=50, ema_decay=0.995, checkpoint_every=250
    ),
}

#: Tiny-preset model settings (``-o KEY=VALUE`` overrides any UniConfig field).
PRESETS: dict[str, UniConfig] = {"tiny": UniConfig()}


class UniSamples:
    """The batch source of the training loop: (trajectory, step) pairs of a split."""

    def __init__(self, model: LcvnUni, trajectories: list[UniTrajectory]) -> None:
        self.model = model
        self.trajectories = trajectories
        self.index = np.asarray(
            [(i, k) for i, t in enumerate(trajectories) for k in range(len(t.codes))], dtype=np.int64
        )
        self._order: tuple[Any, np.ndarray] = (None, self.index[:0, 0])

    def __len__(self) -> int:
        return len(self.index)

    def order(self, epoch: int, seed: int) -> np.ndarray:
        if self._order[0] != (epoch, seed):
            self._order = ((epoch, seed), np.random.default_rng([seed, epoch]).permutation(len(self.index)))
        return self._order[1]

    def batch(self, step: int, batch_size: int, seed: int = 0) -> dict[str, Any]:
        rng = random.Random(seed * 1_000_003 + step)
        samples = []
        n = len(self.index)
        for pos in range(step * batch_size, (step + 1) * batch_size):
            epoch, off = divmod(pos, n)
            i, k = (int(v) for v in self.index[int(self.order(epoch, seed)[off])])
            t = self.trajectories[i]
            styles = [s for s in STYLES if t.instructions.get(s)]
            text = t.instructions[rng.choice(styles)] if styles else ""
            samples.append(self.model.sample(t, k, text, rng))
        return LcvnUni.collate(samples)


def preset_config(preset: str, options: dict[str, str] | None = None) -> UniConfig:
    from lcvn_bench.predictors.options import parse_config

    if preset not in PRESETS:
        raise UsageError(
            f"unknown uni preset {preset!r}",
            hint="choose tiny (the Anole-7B preset is loaded with lcvn_bench.models.uni.anole.load_anole)",
        )
    base = asdict(PRESETS[preset])
    opts = dict(options or {})
    for key in ("dxy_range", "dyaw_range"):
        if isinstance(opts.get(key), str):
            lo, _, hi = opts[key].partition(",")
            opts[key] = (float(lo), float(hi))  # type: ignore[assignment]
    if "words" in opts:
        raise UsageError("the vocabulary is built from the data; it is not an option")
    return UniConfig.from_dict({**base, **asdict(parse_config(UniConfig, opts, what="uni"))})


def load_trajectories(
    dataset: str | Path, split: str, config: UniConfig, *, max_trajectories: int | None = None
) -> tuple[list[UniTrajectory], list[tuple[str, str]]]:
    """The split's trajectories, frames at the VQ's size (not yet quantised), and the skipped rows."""
    from lcvn_bench.models.data import load_windows
    from lcvn_bench.models.uni.vq import SmallFrames

    data = load_windows(
        dataset, split, SmallFrames(config.vq_image_size), window=1, max_trajectories=max_trajectories
    )
    trajs = [
        UniTrajectory(
            id=t.id,
            codes=torch.zeros(len(t.latents), 0, dtype=torch.long),
            actions=np.asarray(t.actions, dtype=np.float64),
            instructions=dict(t.instructions),
            small=t.latents,
        )
        for t in data.trajectories
    ]
    return trajs, list(data.skipped)


def build_model(config: UniConfig, trajs: list[UniTrajectory], seed: int) -> LcvnUni:
    """Fit the VQ on every training frame, build the vocabulary, quantise each trajectory."""
    small = [t.small for t in trajs if t.small is not None]
    if len(small) != len(trajs):
        raise UsageError("build_model needs every trajectory's frames (UniTrajectory.small)")
    frames = torch.cat(small)
    texts = sorted({v for t in trajs for v in t.instructions.values()})
    model = LcvnUni.create(config, frames, texts, seed=seed)
    for t, x in zip(trajs, small, strict=True):
        t.codes = model.vq.encode(x)
        if not config.vq_round_trips:
            t.small = None
        for a in t.actions:  # counts the actions outside the bins' range (clipped) once, up front
            model.bins.encode(a)
    return model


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
    """Train LCVN-Uni ``preset`` (with model ``options``) on ``split`` of ``dataset`` into ``out``."""
    from lcvn_bench.models import training

    cfg = preset_config(preset, options)
    tcfg = with_overrides(TRAIN_PRESETS[preset], **(overrides or {}))
    trajs, skipped = load_trajectories(dataset, split, cfg)
    model = build_model(cfg, trajs, tcfg.seed)
    if resume:
        training.refuse_other_config(
            out,
            asdict(model.config),
            what="model config or vocabulary",
            hint="resume with the same --preset, --option values and dataset, or choose a new --out",
        )
    data = UniSamples(model, trajs)
    info = {
        "model": "lcvn-uni",
        "preset": preset,
        "dataset": str(dataset),
        "split": split,
        "trajectories": len(trajs),
        "samples": len(data),
        "skipped": [f"{i}: {r}" for i, r in skipped],
        "parameters": sum(p.numel() for p in model.lm.parameters()),
        "vocab": model.vocab.size,
        "actions_encoded": model.bins.encoded // 3,
        "clipped_values": dict(model.bins.clip_counts),
    }
    result = training.train(model, data, tcfg, out, resume=resume, run_info=info)
    if push:
        from lcvn_bench.models.checkpoint import push_model

        push_model(LcvnUni.from_pretrained(str(Path(out) / "model")), push)
    return result
