"""LCVN-AC training windows: H latents from a start frame, the GT action taken from each, padded.

The agent's window starts at any frame s of a trajectory and holds H latents s .. s+H-1. Past the
trajectory's last frame it is padded with that frame and a zero action, as the release pads its
windows (``seq_len`` 10, last action [0, 0, 0, 0]); here the padding happens only where the
trajectory really ends, so the zero action is the stop the agent learns, never a cut mid-route.

``actions[:, j]`` is the action taken *from* window frame j (``geometry.agent_actions``: agent-frame
dx, dy in metres, dyaw in radians), plus the constant dt when the preset keeps a fourth entry.
The trajectories come from the shared reader (``lcvn_bench.models.data.load_windows``), which encodes
the frames with the WM's codec and caches the latents; batches are deterministic in (step, seed).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from lcvn_bench.errors import StoreError
from lcvn_bench.records import STYLES


@dataclass
class ACWindows:
    trajectories: Sequence[Any]  # lcvn_bench.models.data.Trajectory: latents (T, C, h, w), actions (T-1, 3)
    horizon: int
    action_dim: int = 3
    dt: float = 0.1
    index: np.ndarray = field(init=False)  # (N, 2): (trajectory, start frame)

    def __post_init__(self) -> None:
        rows = [(i, s) for i, t in enumerate(self.trajectories) for s in range(len(t.latents))]
        if not rows:
            raise StoreError("no trajectory to draw LCVN-AC windows from")
        self.index = np.asarray(rows, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.index)

    def window(self, traj: Any, start: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(latents (H, C, h, w), actions (H, A)) of the window at ``start``, padded past the end."""
        n = len(traj.latents)
        rows = np.minimum(np.arange(start, start + self.horizon), n - 1)
        latents = traj.latents[torch.from_numpy(rows)]
        acts = np.zeros((self.horizon, self.action_dim), dtype=np.float32)
        for j, frame in enumerate(range(start, start + self.horizon)):
            if frame < n - 1:
                acts[j, :3] = traj.actions[frame]
                if self.action_dim == 4:
                    acts[j, 3] = self.dt
        return latents, torch.from_numpy(acts)

    def item(self, n: int, rng: np.random.Generator) -> dict[str, Any]:
        i, s = (int(v) for v in self.index[n])
        t = self.trajectories[i]
        styles = [st for st in STYLES if t.instructions.get(st)]
        style = styles[int(rng.integers(len(styles)))] if styles else ""
        latents, actions = self.window(t, s)
        # where the ground truth has stopped: its last frame and the padding past it (the stop head's)
        stopped = torch.from_numpy(np.arange(s, s + self.horizon) >= len(t.latents) - 1)
        return {
            "latents": latents,
            "actions": actions,
            "instruction": t.instructions.get(style, ""),
            "start": s,
            "stopped": stopped,
        }

    def batch(self, step: int, batch_size: int, seed: int = 0) -> dict[str, Any]:
        """Batch of step ``step``: positions step*B .. step*B+B-1 of the seeded epoch permutations.

        Keys: ``latents`` (B, H, C, h, w), ``actions`` (B, H, A), ``instruction`` (B str),
        ``start`` (B,) the window's first frame in its trajectory, ``stopped`` (B, H) bool.
        """
        n = len(self.index)
        rng = np.random.default_rng([seed, step, 3])
        items = []
        for pos in range(step * batch_size, (step + 1) * batch_size):
            epoch, off = divmod(pos, n)
            order = np.random.default_rng([seed, epoch, 3]).permutation(n)
            items.append(self.item(int(order[off]), rng))
        return {
            "latents": torch.stack([it["latents"] for it in items]),
            "actions": torch.stack([it["actions"] for it in items]),
            "instruction": [it["instruction"] for it in items],
            "start": torch.tensor([it["start"] for it in items], dtype=torch.long),
            "stopped": torch.stack([it["stopped"] for it in items]),
        }
