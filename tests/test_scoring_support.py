"""Shared builders for the scoring tests: synthetic trajectories, dataset exports, predictions."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

from lcvn_bench import geometry
from lcvn_bench.records import MEAN_STEP_M, BenchmarkTrajectory
from lcvn_bench.scoring.manifest import build_manifest, write_manifest
from lcvn_bench.scoring.protocol import DEFAULT_PROTOCOL
from lcvn_bench.tables import DATASET

STYLES = ("concise", "intricate", "landmark")


def jpeg(rng: np.random.Generator, w: int = 40, h: int = 30) -> bytes:
    arr = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=90)
    return buf.getvalue()


def synth_trajectories(
    n: int,
    seed: int = 0,
    split: str = "val_seen",
    t_range: tuple[int, int] = (3, 14),
    sources: tuple[str, ...] = ("recon", "scand"),
    frames: bool = True,
) -> list[BenchmarkTrajectory]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        src = sources[i % len(sources)]
        t = int(rng.integers(*t_range))
        acts = np.column_stack(
            [rng.uniform(0.05, 0.5, t - 1), rng.normal(0, 0.05, t - 1), rng.normal(0, 0.2, t - 1)]
        )
        xy, yaw = geometry.integrate_actions(acts, rng.normal(0, 50, 2), float(rng.uniform(-np.pi, np.pi)))
        styles = STYLES[: 1 + i % 3]
        out.append(
            BenchmarkTrajectory(
                id=f"{src}_traj_{split}_{i:04d}",
                source=src,
                recording_id=f"{src}/rec{i}",
                split=split,
                xy_m=xy,
                yaw_rad=yaw,
                frames_jpeg=[jpeg(rng) for _ in range(t)] if frames else [b""] * t,
                step_scale_m=MEAN_STEP_M[src],
                instructions={s: f"{s} instruction {i}" for s in styles},
                instruction_status={s: "accepted" for s in styles},
            )
        )
    return out


def write_dataset(root: Path, split: str, trajs: list[BenchmarkTrajectory], answers: bool = True) -> Path:
    rows: dict[str, list[Any]] = {n: [] for n in DATASET.names}
    for t in trajs:
        rows["id"].append(t.id)
        rows["source"].append(t.source)
        rows["recording_id"].append(t.recording_id)
        rows["split"].append(split)
        rows["parent_traj_id"].append(t.id)
        rows["segment_start"].append(0)
        rows["frames"].append([{"bytes": f, "path": f"{k}.jpg"} for k, f in enumerate(t.frames_jpeg)])
        rows["position_m"].append(np.asarray(t.xy_m).tolist() if answers else None)
        rows["yaw_rad"].append(np.asarray(t.yaw_rad).tolist() if answers else None)
        rows["delta"].append(geometry.world_deltas(t.xy_m, t.yaw_rad).tolist() if answers else None)
        rows["step_scale_m"].append(t.step_scale_m)
        rows["instructions"].append({s: t.instructions.get(s) for s in STYLES})
        rows["instruction_status"].append({s: t.instruction_status.get(s) for s in STYLES})
        rows["instruction_producer"].append({s: "test" for s in STYLES})
        rows["qa_flags"].append({s: [] for s in STYLES})
    table = pa.Table.from_pydict(rows, schema=DATASET)
    (root / "data").mkdir(parents=True, exist_ok=True)
    pq.write_table(table, root / "data" / f"{split}-00000-of-00001.parquet")
    return root


def make_manifest(
    tmp: Path, n: int = 12, seed: int = 0, protocol: str = DEFAULT_PROTOCOL, **kw: Any
) -> tuple[dict[str, Any], Path]:
    trajs = synth_trajectories(n, seed, **kw)
    m = build_manifest(
        trajs,
        "val_seen",
        dataset="synthetic",
        other_split_ids={"test": ["recon_traj_test_9999"]},
        protocol=protocol,
    )
    path = write_manifest(m, tmp / "val_seen.manifest.json")
    return m, path


def header(
    split: str = "val_seen", imagination: dict[str, Any] | None = None, **method: Any
) -> dict[str, Any]:
    return {
        "format": "lcvn-bench/predictions",
        "format_version": 1,
        "split": split,
        "method": {"name": "test-method", **method},
        "imagination": imagination,
        "extra": {},
    }


def oracle_episodes(m: dict[str, Any]) -> list[dict[str, Any]]:
    return [
        {"id": e["id"], "actions": m["trajectories"][e["trajectory"]]["actions"], "stop": True}
        for e in m["episodes"]
    ]


def noisy_episodes(m: dict[str, Any], seed: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    out = []
    for e in m["episodes"]:
        a = np.asarray(m["trajectories"][e["trajectory"]]["actions"])
        keep = int(rng.integers(0, len(a) + 3))
        pred = np.concatenate([a, a[-1:].repeat(3, 0)])[:keep] + rng.normal(0, 0.05, (keep, 3))
        out.append({"id": e["id"], "actions": pred.tolist(), "stop": bool(rng.integers(0, 2))})
    return out


def write_lines(path: Path, objs: list[Any]) -> Path:
    path.write_text("".join(json.dumps(o) + "\n" for o in objs), encoding="utf-8")
    return path


def png(
    path: Path,
    arr: np.ndarray | None = None,
    size: tuple[int, int] = (256, 256),
    mode: str = "RGB",
    seed: int = 0,
) -> Path:
    if arr is None:
        # smooth gradients compress well (fast to write) and still differ between seeds
        yy, xx = np.mgrid[0 : size[1], 0 : size[0]]
        arr = np.stack([(xx + seed) % 256, (yy * 2 + seed) % 256, (xx + yy + 3 * seed) % 256], -1).astype(
            np.uint8
        )
    img = Image.fromarray(arr)
    if mode != "RGB":
        img = img.convert(mode)
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path, format="PNG", compress_level=1)  # fast to write
    return path


def test_synthetic_builders_make_a_valid_manifest(tmp_path: Path) -> None:
    m, path = make_manifest(tmp_path, n=6)
    assert m["n_episodes"] == sum(1 + i % 3 for i in range(6))
    assert path.exists() and path.with_name("val_seen.manifest.frames.parquet").exists()
