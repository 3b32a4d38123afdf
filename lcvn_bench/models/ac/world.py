"""LCVN-WM as the agent's frozen world: its codec, and its next-latent sampler as ``Dynamics``.

The agent keeps the history as (B, k, D) flattened latents with ``actions[:, j]`` = the action taken
from history frame j. LCVN-WM's ``sample_next`` takes (B, k, C, h, w) context latents and
(B, k + 1, 4) per-frame conditions [dx, dy, dyaw, dt] in its training alignment
(``lcvn_bench.models.data``): ``causal`` gives frame j the motion into it, ``released`` the motion
into the frame before it (the release's one-step lag). ``conditions`` builds exactly that from the
agent's actions, so the WM sees at rollout time what it saw in training. The padded history of
t = 0 (s_0 repeated) carries zero conditions, as frames before a trajectory's start do in training.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from lcvn_bench.models.ac.agent import Dynamics


def conditions(actions: Tensor, *, alignment: str, dt: float, n_real: Tensor | None = None) -> Tensor:
    """WM conditions (B, k + 1, 4) from the agent's actions (B, k, A) leaving each history frame.

    ``n_real`` (B,) is how many of the k actions are real moves (the rest, at the front, are the
    zero padding of t = 0); their rows get dt, padding rows stay all-zero, as in the WM's data.
    """
    b, k, _ = actions.shape
    moves = actions[..., :3]
    lag = 1 if alignment == "causal" else 2
    into = torch.zeros(b, k + 1, 4, dtype=actions.dtype, device=actions.device)
    # frame j (0..k) is conditioned on the action that left frame j - lag (if it is in the history)
    for j in range(lag, k + 1):
        into[:, j, :3] = moves[:, j - lag]
        real = torch.ones(b, dtype=torch.bool, device=actions.device)
        if n_real is not None:
            real = (j - lag) >= (k - n_real)
        into[:, j, 3] = torch.where(real, torch.full_like(into[:, j, 3], dt), torch.zeros_like(into[:, j, 3]))
    return into


@dataclass
class WMWorld:
    """The frozen LCVN-WM seen through ``LatentWorld`` (``lcvn_bench.models.ac.model``)."""

    wm: Any  # lcvn_bench.models.wm.model.LCVNWorldModel
    codec: Any  # lcvn_bench.models.common.latent.LatentCodec
    steps: int = 4  # DDIM steps per imagined latent

    def __post_init__(self) -> None:
        self.wm.eval().requires_grad_(False)
        self.context_frames = int(self.wm.config.context)

    @property
    def latent_shape(self) -> tuple[int, int, int]:
        return tuple(int(v) for v in self.codec.latent_shape)  # type: ignore[return-value]

    def encode(self, frames: Any) -> Tensor:
        return self.codec.encode(np.asarray(frames)).float()

    def decode(self, latents: Tensor) -> Any:
        return self.codec.decode(latents.float().cpu())

    def dynamics(self, instructions: list[str], generator: torch.Generator | None = None) -> Dynamics:
        """The batch's next-latent sampler; its noise comes from ``generator`` (default: torch's RNG,
        which the training loop seeds per step, so a resumed run draws the same noise)."""
        return _WMDynamics(self, list(instructions), generator)


class _WMDynamics:
    """One batch's rollout: counts its steps so the padded history's zero actions get no dt."""

    def __init__(self, world: WMWorld, instructions: list[str], generator: torch.Generator | None) -> None:
        self.world = world
        self.instructions = instructions
        self.generator = generator
        self.context_frames = world.context_frames
        self.calls = 0

    def __call__(self, history: Tensor, actions: Tensor) -> Tensor:
        w = self.world
        b, k, _ = history.shape
        self.calls += 1
        n_real = torch.full((b,), min(self.calls, k), dtype=torch.long, device=history.device)
        cond = conditions(actions, alignment=w.wm.config.alignment, dt=w.wm.config.dt, n_real=n_real)
        ctx = history.reshape(b, k, *w.latent_shape)
        device = next(w.wm.parameters()).device
        nxt = w.wm.sample_next(
            ctx.to(device),
            cond.to(device),
            self.instructions or None,
            steps=w.steps,
            generator=self.generator,
        )
        return nxt.reshape(b, -1).to(history.device)


def load_world(ref: str, *, steps: int = 4, device: str = "cpu") -> tuple[WMWorld, dict[str, Any]]:
    """The world of the LCVN-WM checkpoint ``ref`` (run folder, model folder, Hub id or ``demo``),
    and a description of it for the AC config (its reference and config)."""
    from dataclasses import asdict

    from lcvn_bench.models.checkpoint import load_model
    from lcvn_bench.models.wm.model import LCVNWorldModel
    from lcvn_bench.models.wm.train import make_codec

    wm = load_model(LCVNWorldModel, ref, demo_name="lcvn-wm-tiny").to(device)
    world = WMWorld(wm, make_codec(wm.config), steps=steps)
    # a local folder is recorded absolute, so the agent finds its WM from any working directory
    where = str(Path(ref).resolve()) if ref != "demo" and Path(ref).exists() else str(ref)
    return world, {"checkpoint": where, "config": asdict(wm.config)}
