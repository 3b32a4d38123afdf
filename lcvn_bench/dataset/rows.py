"""Conversion between ExportRow / BenchmarkTrajectory and rows of the DATASET schema, and the
pyarrow-only reader of an exported dataset (for code that must not import ``datasets``)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lcvn_bench.dataset.inputs import ExportRow
from lcvn_bench.errors import StoreError, UsageError
from lcvn_bench.geometry import world_deltas
from lcvn_bench.records import SPLITS, STYLES, BenchmarkTrajectory
from lcvn_bench.tables import DATASET


def _per_style(values: dict[str, Any]) -> dict[str, Any]:
    return {s: values.get(s) for s in STYLES}


def to_dataset_row(row: ExportRow, *, with_answers: bool = True) -> dict[str, Any]:
    """One DATASET row. Without answers: only the start frame, and null poses, deltas and
    ``segment_start`` (where a segment starts in its parent would place it among its neighbours)."""
    t = row.traj
    frames = t.frames_jpeg if with_answers else t.frames_jpeg[:1]
    xy, yaw = (t.xy_m, t.yaw_rad) if with_answers else (None, None)
    return {
        "id": t.id,
        "source": t.source,
        "recording_id": t.recording_id,
        "split": t.split,
        "parent_traj_id": t.parent_traj_id,
        "segment_start": t.segment_start if with_answers else None,
        "frames": [{"bytes": b, "path": f"{t.id}/{i}.jpg"} for i, b in enumerate(frames)],
        "position_m": xy.tolist() if xy is not None else None,
        "yaw_rad": yaw.tolist() if yaw is not None else None,
        "delta": world_deltas(xy, yaw).tolist() if xy is not None and yaw is not None else None,
        "step_scale_m": t.step_scale_m,
        "instructions": _per_style(t.instructions),
        "instruction_status": _per_style(t.instruction_status),
        "instruction_producer": _per_style(row.producer),
        "qa_flags": {s: row.qa_flags.get(s) for s in STYLES},
    }


def rows_to_table(rows: list[dict[str, Any]]) -> pa.Table:
    return pa.Table.from_pylist(rows, schema=DATASET)


def from_dataset_row(r: dict[str, Any]) -> ExportRow:
    """Inverse of ``to_dataset_row`` (poses stay None where the split was published without answers;
    a null ``segment_start`` reads as 0)."""
    pos = r["position_m"]
    yaw = r["yaw_rad"]
    traj = BenchmarkTrajectory(
        id=r["id"],
        source=r["source"],
        recording_id=r["recording_id"],
        split=r["split"],
        xy_m=np.asarray(pos, dtype=np.float64).reshape(-1, 2) if pos is not None else None,
        yaw_rad=np.asarray(yaw, dtype=np.float64) if yaw is not None else None,
        frames_jpeg=[f["bytes"] for f in r["frames"]],
        step_scale_m=r["step_scale_m"],
        instructions={s: v for s, v in (r["instructions"] or {}).items() if v is not None},
        instruction_status={s: v for s, v in (r["instruction_status"] or {}).items() if v is not None},
        parent_traj_id=r["parent_traj_id"],
        segment_start=r["segment_start"] or 0,
    )
    return ExportRow(
        traj,
        producer={s: v for s, v in (r["instruction_producer"] or {}).items() if v is not None},
        qa_flags={s: list(v) for s, v in (r["qa_flags"] or {}).items() if v is not None},
    )


def shard_files(dataset_dir: str | Path, split: str) -> list[Path]:
    """The Parquet shards of one split of an exported dataset, in order."""
    if split not in SPLITS:
        raise UsageError(f"unknown split '{split}'", hint=f"use one of {', '.join(SPLITS)}")
    d = Path(dataset_dir) / "data"
    if not d.is_dir():
        raise UsageError(
            f"{dataset_dir}: not an exported dataset (no data/ folder)", hint="run lcvn-bench export"
        )
    return sorted(d.glob(f"{split}-*-of-*.parquet"))


def iter_export_rows(
    dataset_dir: str | Path, split: str, columns: list[str] | None = None
) -> Iterator[dict[str, Any]]:
    for f in shard_files(dataset_dir, split):
        pf = pq.ParquetFile(f)
        if pf.schema_arrow.names != DATASET.names:
            raise StoreError(f"{f}: not a dataset shard of this schema (columns {pf.schema_arrow.names})")
        for batch in pf.iter_batches(batch_size=16, columns=columns):
            yield from batch.to_pylist()


def read_split(dataset_dir: str | Path, split: str) -> Iterator[BenchmarkTrajectory]:
    """Benchmark trajectories of one split of an exported dataset, with pyarrow only."""
    for r in iter_export_rows(dataset_dir, split):
        yield from_dataset_row(r).traj
