"""Training windows from an exported dataset: frames, [dx, dy, dyaw, dt] actions, instructions.

An exported dataset is a local folder (``data/<split>-*.parquet``, as ``lcvn-bench build-dataset``
writes it) or a Hub id (read through ``datasets``). Every trajectory with frames and poses becomes
``T - window + 1`` windows of ``window`` consecutive frames (stride 1, as the release). Rows without
frames or poses are skipped and counted, never silently dropped.

Actions are the protocol's agent-frame actions ``a_t = (dx, dy, dyaw)`` from frame t to t+1
(``geometry.agent_actions``) plus a constant ``dt``. A window's per-frame conditions ``cond[j]``
follow one of two alignments:

- ``causal`` (default for new training): ``cond[j] = a_{s+j-1}``, the motion *into* frame j;
  ``cond[0] = 0``.
- ``released``: the release's one-step lag, ``cond[j] = a_{s+j-2}`` (``cond[0] = cond[1] = 0``):
  the target frame sees the motion into the previous frame, never its own.

Batches are deterministic: ``batch(step, batch_size, seed)`` depends only on its arguments (epoch
permutations seeded by (seed, epoch)), so training resumes exactly from any step.

Latents: frames are encoded once by the model's codec; with ``cache_dir`` each trajectory's
latents are stored as ``<cache>/<codec digest>/<trajectory digest>.safetensors`` and reused, so an
interrupted encoding pass (the full preset's VAE) resumes where it stopped.
"""

from __future__ import annotations

import io
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch

from lcvn_bench import geometry
from lcvn_bench.errors import StoreError, UsageError
from lcvn_bench.hashing import sha256_json
from lcvn_bench.models.common.latent import LatentCodec
from lcvn_bench.progress import track
from lcvn_bench.records import STYLES

Alignment = Literal["causal", "released"]
ALIGNMENTS = ("causal", "released")


@dataclass(frozen=True)
class Trajectory:
    """One trajectory's latents and actions."""

    id: str
    source: str
    latents: torch.Tensor  # (T, C, h, w)
    actions: np.ndarray  # (T-1, 3) agent-frame dx, dy (m), dyaw (rad)
    instructions: dict[str, str]  # style -> text (non-empty only)


@dataclass
class WindowData:
    """The windows of one split; ``batch`` draws them deterministically."""

    trajectories: list[Trajectory]
    window: int  # frames per window (k context + 1 target for the WM)
    alignment: Alignment = "causal"
    dt: float = 0.1
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (row id, reason)
    index: np.ndarray = field(init=False)  # (N, 2): (trajectory index, start frame)
    _order: tuple[Any, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.alignment not in ALIGNMENTS:
            raise UsageError(f"unknown action alignment {self.alignment!r} (causal or released)")
        rows = [
            (i, s) for i, t in enumerate(self.trajectories) for s in range(len(t.latents) - self.window + 1)
        ]
        if not rows:
            raise StoreError(f"no trajectory has {self.window} frames (the window size)")
        self.index = np.asarray(rows, dtype=np.int64)
        self._order = (None, self.index[:0, 0])

    def __len__(self) -> int:
        return len(self.index)

    def conditions(self, traj: Trajectory, start: int) -> np.ndarray:
        """(window, 4) [dx, dy, dyaw, dt] per frame of the window at ``start`` (see module doc)."""
        lag = 1 if self.alignment == "causal" else 2
        out = np.zeros((self.window, 4), dtype=np.float32)
        for j in range(self.window):
            a = start + j - lag  # index of the action that conditions frame j
            if j >= lag and 0 <= a < len(traj.actions):
                out[j, :3] = traj.actions[a]
                out[j, 3] = self.dt
        return out

    def item(self, n: int, rng: np.random.Generator) -> dict[str, Any]:
        i, s = (int(v) for v in self.index[n])
        t = self.trajectories[i]
        styles = [st for st in STYLES if t.instructions.get(st)]
        style = styles[int(rng.integers(len(styles)))] if styles else ""
        return {
            "frames": t.latents[s : s + self.window],
            "actions": torch.from_numpy(self.conditions(t, s)),
            "instruction": t.instructions.get(style, ""),
            "start": t.latents[0],
        }

    def order(self, epoch: int, seed: int) -> np.ndarray:
        """The permutation of epoch ``epoch`` (the latest one is kept: a batch rarely spans two)."""
        key = (epoch, seed)
        if self._order[0] != key:
            self._order = (key, np.random.default_rng([seed, epoch]).permutation(len(self.index)))
        return self._order[1]

    def batch(self, step: int, batch_size: int, seed: int = 0) -> dict[str, Any]:
        """The batch of training step ``step``: windows ``step*B .. step*B+B-1`` of the epoch stream.

        Keys: ``frames`` (B, window, C, h, w), ``actions`` (B, window, 4), ``instruction`` (list of B
        str, one style drawn per window, "" when the trajectory has none), ``start`` (B, C, h, w),
        the trajectory's first frame.
        """
        n = len(self.index)
        rng = np.random.default_rng([seed, step, 1])
        items = []
        for pos in range(step * batch_size, (step + 1) * batch_size):
            epoch, off = divmod(pos, n)
            items.append(self.item(int(self.order(epoch, seed)[off]), rng))
        return collate(items)

    def all_windows(self, max_windows: int | None = None, seed: int = 0) -> Iterator[dict[str, Any]]:
        """Every window once, in index order (evaluation), in batches of 64."""
        rng = np.random.default_rng([seed, 2])
        n = len(self.index) if max_windows is None else min(max_windows, len(self.index))
        for lo in range(0, n, 64):
            yield collate([self.item(i, rng) for i in range(lo, min(lo + 64, n))])


def collate(items: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "frames": torch.stack([it["frames"] for it in items]),
        "actions": torch.stack([it["actions"] for it in items]),
        "instruction": [it["instruction"] for it in items],
        "start": torch.stack([it["start"] for it in items]),
    }


# --------------------------------------------------------------------------------------------------
# Reading


def _decode(frame: Any) -> np.ndarray:
    from PIL import Image

    if isinstance(frame, dict):
        frame = frame.get("bytes")
    if isinstance(frame, bytes | bytearray):
        with Image.open(io.BytesIO(frame)) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    if hasattr(frame, "convert"):  # a PIL image (datasets' Image feature)
        return np.asarray(frame.convert("RGB"), dtype=np.uint8)
    raise StoreError(f"unreadable frame value of type {type(frame).__name__}")


def _rows(dataset: str | Path, split: str) -> Iterator[dict[str, Any]]:
    cols = ["id", "source", "frames", "position_m", "yaw_rad", "instructions"]
    path = Path(dataset)
    if path.is_dir():
        from lcvn_bench.dataset.rows import iter_export_rows, shard_files

        if not shard_files(path, split):
            raise UsageError(
                f"{path} has no {split} split (no data/{split}-*.parquet)",
                hint="pass the exported dataset (06_dataset of a build) with --dataset",
            )
        yield from iter_export_rows(path, split, columns=cols)
        return
    if "/" not in str(dataset) or str(dataset).startswith((".", "/")):
        raise UsageError(f"dataset {dataset}: no such folder (and not a Hub id org/name)")
    from lcvn_bench.optional import require

    datasets = require("datasets", extra="hub", purpose="reading a dataset from the Hub")
    ds = datasets.load_dataset(str(dataset), split=split)
    for row in ds:
        yield {c: row.get(c) for c in cols}


def _cache_file(cache_dir: Path, codec: LatentCodec, row_id: str, n_frames: int) -> Path:
    codec_key = sha256_json(codec.describe())[:16]
    return cache_dir / codec_key / f"{sha256_json({'id': row_id, 'n': n_frames})[:24]}.safetensors"


def load_windows(
    dataset: str | Path,
    split: str,
    codec: LatentCodec,
    *,
    window: int,
    alignment: Alignment = "causal",
    dt: float = 0.1,
    cache_dir: str | Path | None = None,
    max_trajectories: int | None = None,
) -> WindowData:
    """Read ``split`` of ``dataset``, encode its frames with ``codec`` and index its windows."""
    from safetensors.torch import load_file, save_file

    trajs: list[Trajectory] = []
    skipped: list[tuple[str, str]] = []
    rows = _rows(dataset, split)
    for row in track(rows, label=f"encoding {split} frames"):
        rid = str(row["id"])
        frames, pos, yaw = row["frames"] or [], row["position_m"], row["yaw_rad"]
        if pos is None or yaw is None:
            skipped.append((rid, "no poses (a split published without answers)"))
            continue
        xy_w = np.asarray(pos, dtype=np.float64).reshape(-1, 2)
        yaw_w = np.asarray(yaw, dtype=np.float64)
        if len(frames) != len(xy_w) or len(yaw_w) != len(xy_w):
            skipped.append((rid, f"{len(frames)} frames, {len(xy_w)} positions, {len(yaw_w)} headings"))
            continue
        if len(frames) < window:
            skipped.append((rid, f"{len(frames)} frames, fewer than the window of {window}"))
            continue
        if not (np.isfinite(xy_w).all() and np.isfinite(yaw_w).all()):
            skipped.append((rid, "non-finite pose values"))
            continue
        cached = _cache_file(Path(cache_dir), codec, rid, len(frames)) if cache_dir else None
        if cached is not None and cached.is_file():
            latents = load_file(str(cached))["latents"]
        else:
            latents = codec.encode(np.stack([_decode(f) for f in frames])).float().contiguous()
            if cached is not None:
                cached.parent.mkdir(parents=True, exist_ok=True)
                tmp = cached.with_suffix(".tmp")
                save_file({"latents": latents}, str(tmp))
                tmp.replace(cached)  # atomic: a killed pass leaves no half-written file
        xy, psi = geometry.to_start_frame(xy_w, yaw_w)
        trajs.append(
            Trajectory(
                id=rid,
                source=str(row["source"]),
                latents=latents,
                actions=geometry.agent_actions(xy, psi).astype(np.float32),
                instructions={k: v for k, v in (row["instructions"] or {}).items() if v},
            )
        )
        if max_trajectories is not None and len(trajs) >= max_trajectories:
            break
    if not trajs:
        raise StoreError(f"{dataset}: the {split} split has no trajectory with frames and poses")
    trajs.sort(key=lambda t: t.id)
    return WindowData(trajs, window=window, alignment=alignment, dt=dt, skipped=skipped)
