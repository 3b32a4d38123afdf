"""The one training loop of every model: AdamW, warmup + cosine, grad clip, EMA, exact resume.

A model plugs in with two things:

- ``model.loss(batch) -> dict[str, Tensor]``: the ``"loss"`` entry is minimised, every other scalar
  entry is logged;
- a batch source with ``batch(step, batch_size, seed) -> dict`` that depends only on its arguments
  (``models.data.WindowData`` is one), so the data position of a run is its step number.

Every step's randomness (noise levels, noise, dropout) comes from the torch RNG seeded with
``(seed, step)`` at the start of the step, so a run killed and resumed from its last checkpoint
takes exactly the steps an uninterrupted run takes (``tests/test_models_training.py``).

Run folder::

    RUN/model/        EMA weights (config.json + model.safetensors): what ``predict`` loads
    RUN/checkpoint/   raw weights, EMA, optimiser and RNG state, step: what ``--resume`` reads
    RUN/log.csv       step, loss, lr, grad_norm, other logged terms, seconds
    RUN/loss.png      the loss curve (written at each checkpoint)
    RUN/run.json      the training config, the model config, data counts, versions

Several processes: launch with ``torchrun --nproc-per-node N -m lcvn_bench.cli.main train ...``
(NCCL on GPUs, gloo on CPU). Each rank takes its slice ``rank::N`` of every batch (the batch size
must divide by N), DistributedDataParallel averages the gradients, so a step is the step of one
process on the whole batch; the logged terms are averaged over the ranks; each rank's noise is
seeded by (seed, step, rank), rank 0 seeded as a single process. Only rank 0 writes the run folder
(``tests/test_models_ddp.py`` runs two gloo processes against one).

Progress: a bar on a terminal; one line per logged step (step, loss, steps/s, ETA) on stdout when
stdout is not a terminal (``lcvn_bench.progress.step_log``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import torch
from torch import nn

from lcvn_bench.errors import UsageError
from lcvn_bench.progress import step_log


class BatchSource(Protocol):
    def batch(self, step: int, batch_size: int, seed: int = 0) -> dict[str, Any]: ...


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (the defaults are the tiny presets'; full presets pass the paper's)."""

    max_steps: int = 1000
    batch_size: int = 16
    lr: float = 3e-3
    weight_decay: float = 1e-3
    betas: tuple[float, float] = (0.9, 0.99)
    warmup_steps: int = 50
    min_lr_ratio: float = 0.0  # cosine decays to lr * min_lr_ratio at max_steps
    grad_clip: float = 2.0
    ema_decay: float = 0.999
    checkpoint_every: int = 200
    log_every: int = 10
    seed: int = 0
    device: str = "cpu"
    precision: str = "auto"  # fp32 | bf16 | auto (bf16 autocast on CUDA, fp32 on CPU)
    compile: str = "auto"  # on | off | auto (torch.compile on CUDA)
    threads: int = 1  # torch CPU threads (1 was fastest for the tiny presets); 0 = leave as is

    def __post_init__(self) -> None:
        object.__setattr__(self, "betas", tuple(self.betas))
        if self.max_steps < 1 or self.batch_size < 1:
            raise UsageError("max_steps and batch_size must be at least 1")
        if self.precision not in ("fp32", "bf16", "auto") or self.compile not in ("on", "off", "auto"):
            raise UsageError("precision is fp32|bf16|auto and compile is on|off|auto")

    def resume_key(self) -> dict[str, Any]:
        """What must not change between a run and its resumption (max_steps and device may)."""
        d = asdict(self)
        for k in ("max_steps", "device", "threads", "log_every", "checkpoint_every", "compile"):
            d.pop(k)
        return d


def lr_at(step: int, cfg: TrainConfig) -> float:
    """Linear warmup over ``warmup_steps``, then cosine to ``lr * min_lr_ratio`` at ``max_steps``."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    span = max(1, cfg.max_steps - cfg.warmup_steps)
    frac = min(1.0, (step - cfg.warmup_steps) / span)
    return cfg.lr * (cfg.min_lr_ratio + (1 - cfg.min_lr_ratio) * 0.5 * (1 + math.cos(math.pi * frac)))


def step_seed(seed: int, step: int, rank: int = 0) -> int:
    """The torch seed of training step ``step`` on ``rank`` (rank 0: the single-process seed)."""
    return (seed * 1_000_003 + step * 7_919 + 12_345 + rank * 1_000_000_007) % (2**63 - 1)


@dataclass
class TrainResult:
    run_dir: Path
    steps: int
    losses: list[float] = field(default_factory=list)  # per logged step of this call
    resumed_from: int = 0
    seconds: float = 0.0


class _LossModule(nn.Module):
    """Wraps ``model.loss`` as ``forward`` so DistributedDataParallel's hooks see it."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        return self.model.loss(batch)  # type: ignore[operator]


def _to(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {k: v.to(device) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


def _slice(batch: dict[str, Any], rank: int, world: int) -> dict[str, Any]:
    return {k: v[rank::world] for k, v in batch.items()}


def _mean_over_ranks(values: dict[str, float], world: int, device: torch.device) -> dict[str, float]:
    """Every rank's logged terms averaged over the ranks (the same dict on every rank)."""
    if world == 1:
        return values
    t = torch.tensor(list(values.values()), dtype=torch.float64, device=device)
    torch.distributed.all_reduce(t)
    return dict(zip(values, (t / world).tolist(), strict=True))


def _write_curve(run: Path) -> None:
    """loss.png from log.csv (PIL: matplotlib is not a dependency)."""
    from PIL import Image, ImageDraw

    with open(run / "log.csv", newline="") as f:
        rows = [(int(r["step"]), float(r["loss"])) for r in csv.DictReader(f)]
    if len(rows) < 2:
        return
    w, h, pad = 640, 360, 48
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    steps = [s for s, _ in rows]
    vals = [math.log10(max(v, 1e-12)) for _, v in rows]
    lo, hi = min(vals), max(vals)
    hi = hi if hi > lo else lo + 1
    s0, s1 = steps[0], max(steps[-1], steps[0] + 1)

    def xy(s: int, v: float) -> tuple[float, float]:
        return pad + (w - 2 * pad) * (s - s0) / (s1 - s0), h - pad - (h - 2 * pad) * (v - lo) / (hi - lo)

    d.rectangle([pad, pad, w - pad, h - pad], outline="gray")
    d.line([xy(s, v) for s, v in zip(steps, vals, strict=True)], fill=(31, 119, 180), width=2)
    d.text((pad, 8), f"training loss (log10), steps {s0}..{steps[-1]}", fill="black")
    d.text((4, pad), f"{10**hi:.3g}", fill="black")
    d.text((4, h - pad - 10), f"{10**lo:.3g}", fill="black")
    img.save(run / "loss.png")


def _save_checkpoint(run: Path, model: nn.Module, ema: dict[str, torch.Tensor], opt: Any, step: int) -> None:
    """RUN/checkpoint (atomically: written beside, then swapped in) and RUN/model (EMA weights)."""
    from safetensors.torch import save_file

    tmp = run / "checkpoint.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    model.save_pretrained(tmp / "raw")  # type: ignore[operator]
    save_file({k: v.contiguous() for k, v in ema.items()}, str(tmp / "ema.safetensors"))
    torch.save({"optimizer": opt.state_dict(), "rng": torch.get_rng_state(), "step": step}, tmp / "state.pt")
    (tmp / "trainer.json").write_text(json.dumps({"step": step}) + "\n")
    old = run / "checkpoint.old"
    shutil.rmtree(old, ignore_errors=True)
    if (run / "checkpoint").exists():
        (run / "checkpoint").rename(old)
    tmp.rename(run / "checkpoint")
    shutil.rmtree(old, ignore_errors=True)
    export_ema(run, model, ema)


def export_ema(run: Path, model: nn.Module, ema: dict[str, torch.Tensor]) -> None:
    """RUN/model: the model with its EMA weights, saved through the model's hub mixin, with the
    run's training record (RUN/trained_on.json, ``scoring.heldout``) beside its config."""
    from lcvn_bench.scoring.heldout import RECORD_FILE

    raw = {k: v.detach().clone() for k, v in model.state_dict().items()}
    model.load_state_dict(ema, strict=False)  # buffers stay the raw model's
    tmp = run / "model.tmp"
    shutil.rmtree(tmp, ignore_errors=True)
    model.save_pretrained(tmp)  # type: ignore[operator]
    model.load_state_dict(raw)
    if (run / RECORD_FILE).is_file():
        shutil.copyfile(run / RECORD_FILE, tmp / RECORD_FILE)
    shutil.rmtree(run / "model", ignore_errors=True)
    tmp.rename(run / "model")


def train(
    model: nn.Module,
    data: BatchSource,
    cfg: TrainConfig,
    run_dir: str | Path,
    *,
    resume: bool = True,
    run_info: dict[str, Any] | None = None,
    on_step: Callable[[int, dict[str, float]], None] | None = None,
) -> TrainResult:
    """Train ``model`` on ``data`` for ``cfg.max_steps`` steps, writing the run folder ``run_dir``.

    With ``resume`` and a checkpoint in ``run_dir`` (same ``resume_key``), training continues from
    its step; otherwise a non-empty ``run_dir`` without a checkpoint is refused. ``on_step(step,
    logs)`` is called after every step (tests use it to interrupt a run).
    """
    from safetensors.torch import load_file

    run = Path(run_dir)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    if world > 1 and cfg.batch_size % world:
        raise UsageError(
            f"batch size {cfg.batch_size} does not divide over {world} processes",
            hint=f"pass --batch-size as a multiple of {world}",
        )
    own_group = world > 1 and not torch.distributed.is_initialized()
    if own_group:
        backend = "nccl" if cfg.device.startswith("cuda") and torch.cuda.is_available() else "gloo"
        torch.distributed.init_process_group(backend)
    device = torch.device(cfg.device)
    if device.type == "cuda" and world > 1:
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    if cfg.threads > 0 and device.type == "cpu":
        torch.set_num_threads(cfg.threads)
    bf16 = cfg.precision == "bf16" or (cfg.precision == "auto" and device.type == "cuda")

    torch.manual_seed(step_seed(cfg.seed, -1))
    model.to(device)
    opt = torch.optim.AdamW(
        [p for p in model.parameters() if p.requires_grad],
        lr=cfg.lr,
        betas=cfg.betas,
        weight_decay=cfg.weight_decay,
    )
    start = 0
    ckpt = run / "checkpoint"
    info_path = run / "run.json"
    if resume and (ckpt / "trainer.json").is_file():
        prev = json.loads(info_path.read_text()) if info_path.is_file() else {}
        if prev.get("train_key") not in (None, json.loads(json.dumps(cfg.resume_key()))):
            raise UsageError(
                f"{run} was trained with other settings ({prev.get('train_key')})",
                hint="resume with the same settings (only --max-steps and --device may change)",
            )
        raw = load_file(str(ckpt / "raw" / "model.safetensors"))
        model.load_state_dict(raw, strict=True)
        ema: dict[str, torch.Tensor] | None = {
            k: v.to(device) for k, v in load_file(str(ckpt / "ema.safetensors")).items()
        }
        state = torch.load(ckpt / "state.pt", map_location=device, weights_only=True)
        opt.load_state_dict(state["optimizer"])
        start = int(state["step"])
    else:
        ema = None  # from the weights DDP gives every rank (rank 0's), below
        if run.exists() and any(run.iterdir()):  # every rank decides alike, before rank 0 writes
            raise UsageError(f"{run} is not empty and holds no checkpoint", hint="choose a new --out folder")
    if world > 1:
        torch.distributed.barrier()
    run.mkdir(parents=True, exist_ok=True)
    if rank == 0:
        info = {
            **(run_info or {}),
            "train": asdict(cfg),
            "train_key": cfg.resume_key(),
            "torch": torch.__version__,
        }
        info_path.write_text(json.dumps(info, indent=1, sort_keys=True, default=str) + "\n")
        from lcvn_bench.scoring.heldout import record_for_run, write_record

        # what the model learns from, for the held-out check of every board it is entered on
        record = record_for_run(run_info, [t.id for t in getattr(data, "trajectories", [])])
        if record is not None:
            write_record(run, record)

    net: nn.Module = _LossModule(model)
    if world > 1:
        # find_unused_parameters: a batch without instructions skips the text path on its rank
        net = nn.parallel.DistributedDataParallel(
            net, device_ids=[device.index] if device.index is not None else None, find_unused_parameters=True
        )
    if ema is None:
        ema = {k: v.detach().clone().float() for k, v in model.state_dict().items() if v.is_floating_point()}
    if cfg.compile == "on" or (cfg.compile == "auto" and device.type == "cuda"):
        net = torch.compile(net)  # type: ignore[assignment]

    log_path = run / "log.csv"
    fields_: list[str] | None = None
    kept: list[dict[str, str]] = []
    if log_path.is_file() and start > 0:  # keep the rows up to the checkpoint, drop the lost ones
        with open(log_path, newline="") as f:
            reader = csv.DictReader(f)
            fields_ = list(reader.fieldnames or [])
            kept = [r for r in reader if int(r["step"]) <= start]
    result = TrainResult(run, start, resumed_from=start)
    t0 = time.perf_counter()
    model.train()
    progress = step_log(cfg.max_steps, start=start, every=cfg.log_every) if rank == 0 else None
    try:
        for step in range(start, cfg.max_steps):
            torch.manual_seed(step_seed(cfg.seed, step, rank))
            batch = data.batch(step, cfg.batch_size, cfg.seed)
            if world > 1:
                batch = _slice(batch, rank, world)
            lr = lr_at(step, cfg)
            for g in opt.param_groups:
                g["lr"] = lr
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=bf16):
                out = net(_to(batch, device))
            loss = out["loss"]
            logs = {"loss": float(loss.detach())}
            logs.update({k: float(v.detach()) for k, v in out.items() if k != "loss" and v.numel() == 1})
            logs = _mean_over_ranks(logs, world, device)  # every rank sees the same values (and stops alike)
            if not math.isfinite(logs["loss"]):
                raise UsageError(f"the loss became {logs['loss']} at step {step}", hint="lower --lr")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            gnorm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            with torch.no_grad():
                d = min(cfg.ema_decay, (1 + step) / (10 + step))  # warm EMA: early steps follow the model
                for k, v in model.state_dict().items():
                    if k in ema:
                        ema[k].mul_(d).add_(v.float(), alpha=1 - d)
            logs.update(lr=lr, grad_norm=float(gnorm))
            done = step + 1
            if rank == 0 and (done % cfg.log_every == 0 or done == cfg.max_steps):
                row = {"step": str(done), **{k: f"{v:.6g}" for k, v in logs.items()}}
                row["seconds"] = f"{time.perf_counter() - t0:.2f}"
                if fields_ is None:
                    fields_ = list(row)
                kept.append(row)
                with open(log_path, "w", newline="") as f:  # rewritten whole: stays consistent on a kill
                    w = csv.DictWriter(f, fieldnames=fields_, extrasaction="ignore")
                    w.writeheader()
                    w.writerows(kept)
                result.losses.append(logs["loss"])
            if rank == 0 and (done % cfg.checkpoint_every == 0 or done == cfg.max_steps):
                _save_checkpoint(run, model, ema, opt, done)
                _write_curve(run)
            result.steps = done
            if progress is not None:
                progress.update(done, loss=logs["loss"])
            if on_step is not None:
                on_step(done, logs)
    finally:
        if progress is not None:
            progress.close()
    result.seconds = time.perf_counter() - t0
    if world > 1:
        torch.distributed.barrier()  # every rank returns once rank 0's files are written
        if own_group:
            torch.distributed.destroy_process_group()
    model.eval()
    return result


def refuse_other_config(run: str | Path, config: Any, *, what: str, hint: str) -> None:
    """Refuse to resume ``run`` when the model config saved in its checkpoint differs from ``config``
    (JSON-comparable), before any data is read or a model is built."""
    saved = Path(run) / "checkpoint" / "raw" / "config.json"
    if not saved.is_file():
        return
    before = json.loads(saved.read_text())
    if before != json.loads(json.dumps(config)):
        raise UsageError(f"{run} holds a run of another {what}", hint=hint)


def with_overrides(cfg: TrainConfig, **overrides: Any) -> TrainConfig:
    """``cfg`` with the given fields replaced (None values are ignored)."""
    return replace(cfg, **{k: v for k, v in overrides.items() if v is not None})
