"""A texture world for the model tests: the view is a crop of a smooth random texture, and the action
moves the crop, so the next frame is predictable from the current one *and* the action only."""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from lcvn_bench.models.data import Trajectory, WindowData

VIEW = 8


def texture(seed: int, size: int = 48) -> np.ndarray:
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(1, 3, size // 6, size // 6, generator=g) * 2 - 1
    return (
        F.interpolate(coarse, size=(size, size), mode="bicubic", align_corners=False)[0].clamp(-1, 1).numpy()
    )


def trajectory(seed: int, n: int = 12) -> Trajectory:
    rng = np.random.default_rng(seed)
    tex = texture(seed)
    size = tex.shape[-1]
    x, y = (int(v) for v in rng.integers(12, size - VIEW - 12, size=2))
    frames, actions = [], []
    for t in range(n):
        frames.append(tex[:, y : y + VIEW, x : x + VIEW])
        if t < n - 1:
            dx, dy = (int(v) for v in rng.integers(-2, 3, size=2))
            dx = int(np.clip(x + dx, 0, size - VIEW)) - x
            dy = int(np.clip(y + dy, 0, size - VIEW)) - y
            x, y = x + dx, y + dy
            actions.append((dx / 2, dy / 2, 0.0))
    return Trajectory(
        id=f"tex{seed:03d}",
        source="recon",
        latents=torch.from_numpy(np.stack(frames)).float(),
        actions=np.asarray(actions, dtype=np.float32),
        instructions={"concise": "look around"},
    )


def world(first: int, count: int, window: int = 2) -> WindowData:
    return WindowData([trajectory(first + i) for i in range(count)], window=window)
