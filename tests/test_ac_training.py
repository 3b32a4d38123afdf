"""A tiny LCVN-AC trained inside a tiny LCVN-WM (both real classes, trained here on CPU): its losses
fall and its open-loop trajectories on held-out routes beat standing still.

The world is a texture world (as models.md section 4.3 AC-TINY): the latent is an 8x8 crop of a
smooth random texture, an action (dx, dy) moves the crop, and each route goes one way, named by its
instruction ("right"), 4 to 7 steps, and stops with the white square painted
at the texture's centre in the middle of the view. The start frame says nothing about the way: only
the instruction does, so the agent has to use it; where to stop it has to see in the (imagined) states.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

import torch.nn.functional as F  # noqa: E402

from lcvn_bench.models.ac.config import TINY  # noqa: E402
from lcvn_bench.models.ac.data import ACWindows  # noqa: E402
from lcvn_bench.models.ac.model import LCVNAC  # noqa: E402
from lcvn_bench.models.ac.world import WMWorld  # noqa: E402
from lcvn_bench.models.common.latent import PixelCodec  # noqa: E402
from lcvn_bench.models.common.text import HashingTextEncoder  # noqa: E402
from lcvn_bench.models.data import Trajectory, WindowData  # noqa: E402
from lcvn_bench.models.training import TrainConfig, train  # noqa: E402
from lcvn_bench.models.wm.model import LCVNWorldModel, WMConfig  # noqa: E402

VIEW, SIZE = 8, 40
WAYS = {"right": (1, 0), "left": (-1, 0), "down": (0, 1), "up": (0, -1)}


def _texture(seed: int) -> np.ndarray:
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, SIZE // 5, SIZE // 5, generator=g) * 2 - 1
    return (
        F.interpolate(coarse, size=(SIZE, SIZE), mode="bicubic", align_corners=False)[0].clamp(-1, 1).numpy()
    )


def route(seed: int) -> Trajectory:
    rng = np.random.default_rng(seed)
    way = list(WAYS)[seed % 4]
    ux, uy = WAYS[way]
    tex = _texture(seed)
    c = SIZE // 2
    tex[:, c - 1 : c + 1, c - 1 : c + 1] = 1.0  # the goal: a white square
    n_moves = int(rng.integers(4, 8))
    x, y = c - VIEW // 2 - 2 * n_moves * ux, c - VIEW // 2 - 2 * n_moves * uy
    frames, actions = [tex[:, y : y + VIEW, x : x + VIEW]], []
    for _ in range(n_moves):
        x, y = x + 2 * ux, y + 2 * uy
        frames.append(tex[:, y : y + VIEW, x : x + VIEW])
        actions.append((0.5 * ux, 0.5 * uy, 0.0))  # an action of 0.5 moves the view 2 px
    for _ in range(2):  # the route ends standing: the last frames repeat
        frames.append(frames[-1])
        actions.append((0.0, 0.0, 0.0))
    return Trajectory(
        id=f"route{seed:03d}",
        source="recon",
        latents=torch.from_numpy(np.stack(frames)).float(),
        actions=np.asarray(actions, dtype=np.float32),
        instructions={"concise": way},  # one word: the hashing encoder keeps the four apart
    )


def _positions(actions: np.ndarray) -> np.ndarray:
    return np.concatenate([np.zeros((1, 2)), np.cumsum(actions[:, :2], axis=0)])


def _ate(pred: np.ndarray, gt: np.ndarray) -> float:
    """RMS position error, the shorter path held at its last pose (the protocol's length rule)."""
    n = max(len(pred), len(gt))
    p = np.concatenate([pred, np.repeat(pred[-1:], n - len(pred), axis=0)])
    g = np.concatenate([gt, np.repeat(gt[-1:], n - len(gt), axis=0)])
    return float(np.sqrt(((p - g) ** 2).sum(-1).mean()))


@pytest.mark.models
@pytest.mark.slow
def test_tiny_agent_learns_inside_the_world_model(tmp_path) -> None:
    torch.set_num_threads(1)
    torch.manual_seed(0)
    train_routes = [route(i) for i in range(48)]
    held_out = [route(1000 + i) for i in range(12)]

    wm_cfg = WMConfig(
        hidden=48, depth=2, heads=4, patch=2, context=1, language_layers=(), use_language=False,
        text_encoder="hashing", text_dim=32, codec="pixels", latent_channels=3, latent_size=VIEW,
        pixel_size=VIEW, pixel_unshuffle=1, ddim_steps=4,
    )  # fmt: skip
    wm = LCVNWorldModel(wm_cfg)
    wm_run = train(
        wm,
        WindowData(train_routes, window=2),
        TrainConfig(
            max_steps=300, batch_size=16, lr=3e-3, warmup_steps=20, ema_decay=0.0, checkpoint_every=300
        ),
        tmp_path / "wm",
    )
    assert wm_run.losses[-1] < wm_run.losses[0]

    world = WMWorld(LCVNWorldModel.from_pretrained(tmp_path / "wm" / "model"), PixelCodec(VIEW, 1), steps=4)
    text = HashingTextEncoder(32)
    ac_cfg = TINY.replace(horizon=6, max_steps=12, stop_threshold=0.1, target_update_interval=10)
    ac_cfg = ac_cfg.with_sizes(latent_dim=3 * VIEW * VIEW, text_dim=32)
    steps, gt_steps = 200, 140
    config = {"ac": ac_cfg.to_dict(), "text_encoder": text.describe(), "wm": {"checkpoint": "test"}}
    model = LCVNAC({**config, "gt_phase_steps": gt_steps}).attach(world, text)
    data = ACWindows(train_routes, horizon=ac_cfg.horizon, action_dim=3)
    train(
        model,
        data,
        TrainConfig(max_steps=steps, batch_size=16, lr=1e-3, weight_decay=0.0, warmup_steps=10, ema_decay=0.0,
                    grad_clip=10.0, checkpoint_every=steps, log_every=10),
        tmp_path / "ac",
    )  # fmt: skip
    import csv

    with open(tmp_path / "ac" / "log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    bc = [float(r["bc"]) for r in rows]
    gt_rows = [float(r["bc"]) for r in rows if float(r["wm_phase"]) == 0.0]
    assert len(gt_rows) < len(rows)  # the WM phase ran
    assert gt_rows[-1] < 0.5 * gt_rows[0], bc  # behaviour cloning falls in the GT phase
    # and the WM phase's policy gradient does not blow it up (the released REINFORCE on raw returns
    # takes it from 0.003 to 0.15 here: docs/models.md, LCVN-AC)
    assert max(bc[len(gt_rows) :]) < 2 * bc[0], bc
    assert all(np.isfinite(float(r["loss"])) for r in rows)

    model.eval()
    s0 = torch.stack([t.latents[0] for t in held_out]).flatten(1)
    instr = [t.instructions["concise"] for t in held_out]
    with torch.no_grad():
        acts, n, _ = model.agent.navigate(
            s0, model.embed(instr), world.dynamics(instr, torch.Generator().manual_seed(0)), max_steps=12
        )
    policy, still = [], []
    for i, t in enumerate(held_out):
        gt = _positions(t.actions)
        pred = _positions(acts[i, : int(n[i])].numpy().astype(np.float64))
        policy.append(_ate(pred, gt))
        still.append(_ate(np.zeros((1, 2)), gt))
    print(f"held-out open-loop ATE: policy {np.mean(policy):.3f}, standing still {np.mean(still):.3f}")
    assert np.mean(policy) < np.mean(still), (np.mean(policy), np.mean(still))
