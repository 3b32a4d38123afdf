"""The shared training loop: exact resume after a kill; a tiny world model that learns (``models``)."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from models_world import world
from safetensors.torch import load_file

from lcvn_bench.models.training import TrainConfig, lr_at, train
from lcvn_bench.models.wm.model import PRESETS, LCVNWorldModel

SMALL = replace(
    PRESETS["tiny"],
    hidden=32,
    depth=2,
    heads=2,
    use_language=False,
    latent_channels=3,
    latent_size=8,
    patch=2,
    context=1,
)


class Killed(Exception):
    pass


def test_warmup_then_cosine() -> None:
    cfg = TrainConfig(max_steps=110, warmup_steps=10, lr=1.0, min_lr_ratio=0.1)
    assert lr_at(0, cfg) == pytest.approx(0.1)
    assert lr_at(9, cfg) == pytest.approx(1.0)
    assert lr_at(60, cfg) == pytest.approx(0.1 + 0.9 * 0.5)
    assert lr_at(110, cfg) == pytest.approx(0.1)


def test_resume_after_a_kill_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    data = world(0, 4)
    cfg = TrainConfig(max_steps=24, batch_size=4, warmup_steps=5, checkpoint_every=8, log_every=4, seed=3)

    torch.manual_seed(0)
    train(LCVNWorldModel(SMALL), data, cfg, tmp_path / "a")

    def kill(step: int, logs: dict) -> None:
        if step == 13:  # after the checkpoint at 8: steps 9..13 are lost and redone
            raise Killed

    torch.manual_seed(0)
    with pytest.raises(Killed):
        train(LCVNWorldModel(SMALL), data, cfg, tmp_path / "b", on_step=kill)
    torch.manual_seed(123)  # a different init: resuming must restore everything from the checkpoint
    res = train(LCVNWorldModel(SMALL), data, cfg, tmp_path / "b")
    assert res.resumed_from == 8 and res.steps == 24

    for part in ("checkpoint/raw/model.safetensors", "checkpoint/ema.safetensors", "model/model.safetensors"):
        a, b = load_file(str(tmp_path / "a" / part)), load_file(str(tmp_path / "b" / part))
        assert a.keys() == b.keys()
        assert all(torch.equal(a[k], b[k]) for k in a), part
    rows = [list(csv.DictReader((tmp_path / r / "log.csv").read_text().splitlines())) for r in ("a", "b")]
    assert [r["step"] for r in rows[1]] == [str(s) for s in range(4, 25, 4)]  # no duplicated steps
    assert [r["loss"] for r in rows[0]] == [r["loss"] for r in rows[1]]
    assert (tmp_path / "b" / "loss.png").is_file()


def test_a_non_empty_folder_without_checkpoint_is_refused(tmp_path: Path) -> None:
    from lcvn_bench.errors import UsageError

    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(UsageError, match="not empty"):
        train(LCVNWorldModel(SMALL), world(0, 2), TrainConfig(max_steps=2, batch_size=2), tmp_path)


def _mse(model: LCVNWorldModel, data, *, zero_actions: bool = False) -> tuple[float, float]:
    """(DDIM-10 next-frame MSE, copy-last MSE) over every held-out window."""
    errs, copy = [], []
    g = torch.Generator().manual_seed(0)
    for batch in data.all_windows():
        x, a = batch["frames"], batch["actions"]
        if zero_actions:
            a = torch.zeros_like(a)
        pred = model.sample_next(x[:, :-1], a, None, steps=10, generator=g)
        errs.append((pred - x[:, -1]).pow(2).mean(dim=(1, 2, 3)))
        copy.append((x[:, -2] - x[:, -1]).pow(2).mean(dim=(1, 2, 3)))
    return torch.cat(errs).mean().item(), torch.cat(copy).mean().item()


@pytest.mark.models
def test_tiny_world_model_learns_the_action(tmp_path: Path) -> None:
    """models.md §4.3 (d4, 800 steps, k = 1, 8x8 frames): loss falls, beats copy-last, uses actions."""
    torch.set_num_threads(1)
    # the release's form (frames diffused as they are, its residual, diffusion forcing): on this
    # texture world an action moves the frame a lot and that form learns it. The change target,
    # trained by this loop (no change_std: train wm sets it), does not beat copy-last here at 800
    # steps (MSE 0.133 against 0.072, measured once; docs/models.md, LCVN-WM results)
    cfg = replace(
        SMALL, hidden=64, depth=4, heads=4, target="frame", residual="released",
        noise="diffusion_forcing", top_level_share=0.0, ddim_steps=10,
    )  # fmt: skip
    train_data, held_out = world(0, 25), world(1000, 8)
    tcfg = TrainConfig(
        max_steps=800, batch_size=16, lr=3e-3, warmup_steps=50, ema_decay=0.99, checkpoint_every=800
    )
    torch.manual_seed(0)
    model = LCVNWorldModel(cfg)
    res = train(model, train_data, tcfg, tmp_path / "run", resume=False)
    rows = list(csv.DictReader((tmp_path / "run" / "log.csv").read_text().splitlines()))
    losses = [float(r["loss"]) for r in rows]
    assert sum(losses[-5:]) < 0.7 * sum(losses[:5]), losses  # log_every 10: first / last 50 steps
    ema = LCVNWorldModel.from_pretrained(str(res.run_dir / "model")).eval()
    mse, copy_last = _mse(ema, held_out)
    zeroed, _ = _mse(ema, held_out, zero_actions=True)
    assert mse < 0.9 * copy_last, (mse, copy_last)
    assert zeroed > mse * 1.1, (zeroed, mse)
