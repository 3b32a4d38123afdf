"""Parquet tables every stage reads and writes: schemas, versioning, provenance, atomic writes.

Each stage writes one kind of table. A table lives either in one ``.parquet`` file or in a directory
of part files (one per raw recording, which is what makes ingest resumable); ``read_table`` accepts
both. Every file carries, under the metadata key ``lcvn_bench``, a JSON object with the table kind,
its schema version, the package version, the producing stage's resolved config and input hashes.

Why one row per trajectory with list columns (frames as ``list<binary>``) rather than one row per
frame: training and export both consume whole trajectories, so one row is one sample with no
group-by; a row group holds a few trajectories, so reading one trajectory touches one row group.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lcvn_bench import __version__
from lcvn_bench.errors import StoreError
from lcvn_bench.records import Trajectory

META_KEY = b"lcvn_bench"

TRAJECTORIES = pa.schema(
    [
        ("traj_id", pa.string()),
        ("source", pa.string()),
        ("recording_id", pa.string()),
        ("segment_index", pa.int32()),
        ("t_ns", pa.list_(pa.int64())),
        ("x_m", pa.list_(pa.float64())),
        ("y_m", pa.list_(pa.float64())),
        ("yaw_rad", pa.list_(pa.float64())),
        ("frames_jpeg", pa.list_(pa.binary())),
        ("width", pa.int32()),
        ("height", pa.int32()),
        ("step_scale_m", pa.float64()),
        ("duplicate_frames", pa.int32()),
        ("extra", pa.map_(pa.string(), pa.string())),
    ]
)

#: Sub-scenes: each row becomes one benchmark trajectory, frames [start, stop) of its parent.
SEGMENTS = pa.schema(
    [
        ("segment_id", pa.string()),  # "<traj_id>_s<k>": keeps the source prefix loaders rely on
        ("traj_id", pa.string()),
        ("source", pa.string()),
        ("recording_id", pa.string()),
        ("start", pa.int32()),  # first frame index in the parent trajectory
        ("stop", pa.int32()),  # one past the last frame index
        ("method", pa.string()),  # "vlm" or "heuristic"
        ("model_id", pa.string()),
        ("prompt_hash", pa.string()),
        ("reason", pa.string()),  # why the boundary is there (turn, visual change, VLM text)
    ]
)

#: One instruction per (segment, style) with its whole life cycle.
INSTRUCTIONS = pa.schema(
    [
        ("segment_id", pa.string()),
        ("style", pa.string()),  # records.STYLES
        ("text", pa.string()),  # current text: the draft, or the human-verified text
        ("status", pa.string()),  # records.STATUSES
        ("producer", pa.string()),  # backend name ("template", "qwen", "openai", "stub") or "human"
        ("model_id", pa.string()),
        ("prompt_hash", pa.string()),
        ("inputs_hash", pa.string()),  # hash of frames + metadata + landmarks the draft was made from
        ("draft_text", pa.string()),  # the machine draft, kept beside a human edit
        ("qa_flags", pa.list_(pa.string())),
        ("raw_output", pa.string()),  # kept when the model output could not be parsed
        ("reviewer", pa.string()),
        ("updated_at", pa.string()),  # ISO 8601 UTC
    ]
)

#: Landmarks seen in a processed trajectory's frames (before segmentation, so any cut can use them).
LANDMARKS = pa.schema(
    [
        ("traj_id", pa.string()),
        ("frame", pa.int32()),  # frame index in the trajectory
        ("name", pa.string()),  # e.g. "red stall", "gray door"
        ("confidence", pa.float64()),
        ("bbox", pa.list_(pa.int32())),  # [x0, y0, x1, y1] pixels, or null
        ("method", pa.string()),  # "vlm" or "color"
        ("model_id", pa.string()),
        ("prompt_hash", pa.string()),
    ]
)

_PER_STYLE_TEXT = pa.struct([(s, pa.string()) for s in ("concise", "intricate", "landmark")])
_PER_STYLE_FLAGS = pa.struct([(s, pa.list_(pa.string())) for s in ("concise", "intricate", "landmark")])

#: Rows of an exported dataset (one benchmark trajectory each). ``frames`` uses the Hugging Face
#: ``Image`` storage struct so ``datasets`` decodes it as ``List(Image())``. In a test split published
#: without answers, ``frames`` has only the start frame and the pose columns are null.
DATASET = pa.schema(
    [
        ("id", pa.string()),
        ("source", pa.string()),
        ("recording_id", pa.string()),
        ("split", pa.string()),
        ("parent_traj_id", pa.string()),
        ("segment_start", pa.int32()),
        ("frames", pa.list_(pa.struct([("bytes", pa.binary()), ("path", pa.string())]))),
        ("position_m", pa.list_(pa.list_(pa.float64()))),  # (T, 2) world frame, metres
        ("yaw_rad", pa.list_(pa.float64())),  # (T,)
        ("delta", pa.list_(pa.list_(pa.float64()))),  # (T-1, 3) world-frame dx, dy (m), wrapped dyaw
        ("step_scale_m", pa.float64()),  # source mean step: position_m / step_scale_m = step units
        ("instructions", _PER_STYLE_TEXT),
        ("instruction_status", _PER_STYLE_TEXT),
        ("instruction_producer", _PER_STYLE_TEXT),
        ("qa_flags", _PER_STYLE_FLAGS),
    ]
)

SCHEMAS: dict[str, tuple[pa.Schema, int]] = {
    "trajectories": (TRAJECTORIES, 1),
    "segments": (SEGMENTS, 1),
    "instructions": (INSTRUCTIONS, 1),
    "landmarks": (LANDMARKS, 1),
    "dataset": (DATASET, 1),
}


def _jsonable(obj: Any) -> Any:
    if is_dataclass(obj) and not isinstance(obj, type):
        return _jsonable(asdict(obj))
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def provenance(stage: str, config: Any = None, inputs: dict[str, str] | None = None) -> dict[str, Any]:
    """What to record with a table: the stage, its resolved config, the hashes of its inputs."""
    return {
        "stage": stage,
        "package_version": __version__,
        "config": _jsonable(config),
        "inputs": dict(inputs or {}),
    }


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write a file so that a killed process leaves either the old file or the new one, never half."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_table(table: pa.Table, path: str | Path, kind: str, meta: dict[str, Any] | None = None) -> Path:
    """Validate ``table`` against the ``kind`` schema and write it atomically with its metadata."""
    schema, version = SCHEMAS[kind]
    try:
        table = table.select(schema.names).cast(schema)
    except (KeyError, pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise StoreError(f"table for {kind} does not match schema v{version}: {exc}") from exc
    info = {"kind": kind, "schema_version": version, **(meta or {})}
    table = table.replace_schema_metadata({META_KEY: json.dumps(info, sort_keys=True).encode()})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        # Small row groups: a row is a whole trajectory with its frames.
        pq.write_table(table, tmp, row_group_size=16, compression="zstd")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class TableWriter:
    """Write one table file of ``kind`` a row group at a time: memory holds one row group, not the
    table. The file appears (atomically) on ``close``; ``abort`` leaves nothing behind."""

    def __init__(self, path: str | Path, kind: str, meta: dict[str, Any] | None = None) -> None:
        self.schema, version = SCHEMAS[kind]
        self.kind = kind
        info = {"kind": kind, "schema_version": version, **(meta or {})}
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.path.name}.", suffix=".tmp", dir=self.path.parent)
        os.close(fd)
        self._tmp = Path(tmp)
        schema = self.schema.with_metadata({META_KEY: json.dumps(info, sort_keys=True).encode()})
        self._writer: pq.ParquetWriter | None = pq.ParquetWriter(tmp, schema, compression="zstd")
        self.rows = 0

    def write(self, table: pa.Table) -> None:
        """Append ``table`` (validated against the schema) as row groups of at most 16 rows."""
        assert self._writer is not None, "write after close"
        try:
            table = table.select(self.schema.names).cast(self.schema)
        except (KeyError, pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            self.abort()
            raise StoreError(f"table for {self.kind} does not match its schema: {exc}") from exc
        self._writer.write_table(table, row_group_size=16)
        self.rows += table.num_rows

    def close(self) -> Path:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
            os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None
        self._tmp.unlink(missing_ok=True)


def table_files(path: str | Path) -> list[Path]:
    """The part files of a table: the file itself, or the sorted ``*.parquet`` files under a directory."""
    p = Path(path)
    if p.is_file():
        return [p]
    if p.is_dir():
        return sorted(f for f in p.rglob("*.parquet") if not f.name.startswith("."))
    raise StoreError(f"{p}: no such table", hint="run the stage that writes it first")


def read_meta(path: str | Path) -> dict[str, Any]:
    """The ``lcvn_bench`` metadata of one Parquet file."""
    try:
        raw = pq.read_schema(path).metadata or {}
    except (OSError, pa.ArrowInvalid) as exc:
        raise StoreError(f"{path}: not a readable Parquet file ({exc})") from exc
    if META_KEY not in raw:
        raise StoreError(f"{path}: not a table written by lcvn-bench (no '{META_KEY.decode()}' metadata)")
    return dict(json.loads(raw[META_KEY]))


def read_table(path: str | Path, kind: str, columns: list[str] | None = None) -> pa.Table:
    """Read a table (file or directory of parts), checking its kind and schema version."""
    schema, version = SCHEMAS[kind]
    files = table_files(path)
    parts = []
    for f in files:
        meta = read_meta(f)
        if meta.get("kind") != kind:
            raise StoreError(f"{f}: holds a '{meta.get('kind')}' table, expected '{kind}'")
        if meta.get("schema_version") != version:
            raise StoreError(
                f"{f}: {kind} schema v{meta.get('schema_version')}, this version reads v{version}",
                hint="rebuild the stage with this version of lcvn-bench",
            )
        parts.append(pq.read_table(f, columns=columns))
    if not parts:
        sub = schema if columns is None else pa.schema([schema.field(c) for c in columns])
        return sub.empty_table()
    return pa.concat_tables(parts)


def trajectories_to_table(trajs: list[Trajectory]) -> pa.Table:
    """Rows of the ``trajectories`` schema, in the given order."""
    cols: dict[str, list[Any]] = {name: [] for name in TRAJECTORIES.names}
    for t in trajs:
        cols["traj_id"].append(t.traj_id)
        cols["source"].append(t.source)
        cols["recording_id"].append(t.recording_id)
        cols["segment_index"].append(t.segment_index)
        cols["t_ns"].append(t.t_ns.tolist())
        cols["x_m"].append(t.xy_m[:, 0].tolist())
        cols["y_m"].append(t.xy_m[:, 1].tolist())
        cols["yaw_rad"].append(t.yaw_rad.tolist())
        cols["frames_jpeg"].append(list(t.frames_jpeg))
        cols["width"].append(t.width)
        cols["height"].append(t.height)
        cols["step_scale_m"].append(t.step_scale_m)
        cols["duplicate_frames"].append(t.duplicate_frames)
        cols["extra"].append(sorted(t.extra.items()))
    return pa.table(cols, schema=TRAJECTORIES)


def table_to_trajectories(table: pa.Table) -> list[Trajectory]:
    """Trajectory records from a ``trajectories`` table (all columns needed)."""
    out = []
    for row in table.to_pylist():
        out.append(
            Trajectory(
                traj_id=row["traj_id"],
                source=row["source"],
                recording_id=row["recording_id"],
                segment_index=row["segment_index"],
                t_ns=np.asarray(row["t_ns"], dtype=np.int64),
                xy_m=np.stack([row["x_m"], row["y_m"]], axis=1) if row["x_m"] else np.zeros((0, 2)),
                yaw_rad=np.asarray(row["yaw_rad"], dtype=np.float64),
                frames_jpeg=list(row["frames_jpeg"]),
                width=row["width"],
                height=row["height"],
                step_scale_m=row["step_scale_m"],
                duplicate_frames=row["duplicate_frames"],
                extra=dict(row["extra"] or []),
            )
        )
    return out
