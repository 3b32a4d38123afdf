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
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lcvn_bench import __version__
from lcvn_bench.atomic import (
    atomic_write_bytes as atomic_write_bytes,  # re-exported: writers import it from here
)
from lcvn_bench.atomic import temp_beside
from lcvn_bench.errors import StoreError
from lcvn_bench.hashing import sha256_file, sha256_json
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


#: Columns of already-compressed bytes (JPEG frames), written without a Parquet codec.
_INCOMPRESSIBLE = frozenset({"frames_jpeg"})


def _codecs(names: list[str]) -> dict[str, str]:
    # keyed by top-level name: a nested column's leaves (qa_flags.list.element) match no key and
    # are written uncompressed, which the bytes of every table written so far record
    return {n: "none" if n in _INCOMPRESSIBLE else "zstd" for n in names}


#: Rows per Parquet row group. A row of a table with frames is a whole trajectory (16 rows hold a few
#: MB, a reader holds one group). A row without frames (a segment, a landmark, an instruction) is a
#: few hundred bytes, and an open file's footer costs ~9 KB of memory per row group: with 16-row
#: groups the landmarks table of a 40k-trajectory store held ~180 MiB of footer while open.
FRAME_ROW_GROUP = 16
ROW_GROUP = 4096


def _has_bytes(t: pa.DataType) -> bool:
    if pa.types.is_binary(t) or pa.types.is_large_binary(t):
        return True
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        return _has_bytes(t.value_type)
    return pa.types.is_struct(t) and any(_has_bytes(f.type) for f in t)


def row_group_rows(schema: pa.Schema) -> int:
    """``FRAME_ROW_GROUP`` for a table with binary (frame) columns, else ``ROW_GROUP``."""
    return FRAME_ROW_GROUP if any(_has_bytes(f.type) for f in schema) else ROW_GROUP


def write_table(table: pa.Table, path: str | Path, kind: str, meta: dict[str, Any] | None = None) -> Path:
    """Validate ``table`` against the ``kind`` schema and write it atomically with its metadata."""
    schema, version = SCHEMAS[kind]
    try:
        table = table.select(schema.names)
        # The first cast of a process costs ~0.15 s: only if needed. ``equals`` ignores the names of
        # list children ("element" in a table read back from Parquet, "item" in the schema), which
        # the file records: the text of the types does not.
        types = [str(f.type) for f in table.schema]
        if not table.schema.equals(schema) or types != [str(f.type) for f in schema]:
            table = table.cast(schema)
    except (KeyError, pa.ArrowInvalid, pa.ArrowTypeError) as exc:
        raise StoreError(f"table for {kind} does not match schema v{version}: {exc}") from exc
    info = {"kind": kind, "schema_version": version, **(meta or {})}
    table = table.replace_schema_metadata({META_KEY: json.dumps(info, sort_keys=True).encode()})
    path = Path(path)
    tmp = temp_beside(path)
    try:
        # JPEG frames do not compress: storing them as they are saves the zstd pass (~0.1 s a part)
        rows = row_group_rows(schema)
        pq.write_table(table, str(tmp), row_group_size=rows, compression=_codecs(table.column_names))
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


class TableWriter:
    """Write one table file of ``kind`` a row group at a time: memory holds one row group, not the
    table. The file appears (atomically) on ``close``; ``abort`` leaves nothing behind.

    ``as_write_table``: the codecs of ``write_table``, so that a table written in pieces of whole
    row groups (multiples of ``row_group_rows``) gives the file ``write_table`` gives for the whole
    table."""

    def __init__(
        self, path: str | Path, kind: str, meta: dict[str, Any] | None = None, *, as_write_table: bool = False
    ) -> None:
        self.schema, version = SCHEMAS[kind]
        self.kind = kind
        info = {"kind": kind, "schema_version": version, **(meta or {})}
        self.path = Path(path)
        self._tmp = tmp = temp_beside(self.path)
        schema = self.schema.with_metadata({META_KEY: json.dumps(info, sort_keys=True).encode()})
        codecs: str | dict[str, str] = _codecs(self.schema.names) if as_write_table else "zstd"
        self._writer: pq.ParquetWriter | None = pq.ParquetWriter(str(tmp), schema, compression=codecs)
        self.row_group = row_group_rows(self.schema)
        self.rows = 0

    def write(self, table: pa.Table) -> None:
        """Append ``table`` (validated against the schema) as row groups of at most ``row_group`` rows."""
        assert self._writer is not None, "write after close"
        try:
            table = table.select(self.schema.names).cast(self.schema)
        except (KeyError, pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            self.abort()
            raise StoreError(f"table for {self.kind} does not match its schema: {exc}") from exc
        self._writer.write_table(table, row_group_size=self.row_group)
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


def input_digest(path: str | Path | None) -> str:
    """What a stage's provenance records for an input table: its identity, never its location.

    A single file: the SHA-256 of its bytes. A store of parts: the SHA-256 over each part's name
    (relative to the store) and its own recorded metadata (the stage, config and input digests that
    produced it), which reads footers only. The same data built in two folders gives the same digest,
    so provenance (and every digest over it) does not depend on where the work directory is.
    None or "" (an optional input not given): "".
    """
    if path is None or str(path) == "":
        return ""
    p = Path(path)
    if p.is_file():
        return "sha256:" + sha256_file(p)
    parts = [[f.relative_to(p).as_posix(), read_meta(f)] for f in table_files(p)]
    return "parts-sha256:" + sha256_json(parts)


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
        # ParquetFile, not pq.read_table: the dataset scanner behind read_table holds state per row
        # group (2.5x the memory on a landmarks table of 16-row groups) and gives the same table
        parts.append(pq.ParquetFile(f).read(columns=columns))
    if not parts:
        sub = schema if columns is None else pa.schema([schema.field(c) for c in columns])
        return sub.empty_table()
    return pa.concat_tables(parts)


class GroupedRows:
    """The rows of a table grouped by one key column, kept as Arrow columns (sorted by key), not as
    Python dicts: a dict per row costs ~1-2 KB, which made a stage's memory grow with the store
    (annotate held every landmark row so, 18 KB per trajectory). ``get`` builds the dicts of one
    key's rows when asked. Rows of one key keep their order in the table."""

    def __init__(self, table: pa.Table, key: str) -> None:
        import pyarrow.compute as pc

        codes = pc.dictionary_encode(table.column(key).combine_chunks())
        idx = codes.indices.to_numpy(zero_copy_only=False).astype(np.int64, copy=False)
        keys = codes.dictionary.to_pylist()
        order = np.argsort(idx, kind="stable")
        self.key = key
        self._rows = table.take(pa.array(order, type=pa.int64())).combine_chunks()
        self._start = np.zeros(len(keys) + 1, dtype=np.int64)
        np.cumsum(np.bincount(idx, minlength=len(keys)), out=self._start[1:])
        self._index = {k: i for i, k in enumerate(keys)}

    def __len__(self) -> int:
        return len(self._index)

    def __contains__(self, key: object) -> bool:
        return key in self._index

    def keys(self) -> list[Any]:
        """The keys, in the order they first appear in the table."""
        return list(self._index)

    def position(self, key: Any) -> int | None:
        """The key's index in ``keys()`` (None when no row has it)."""
        return self._index.get(key)

    @property
    def num_rows(self) -> int:
        return self._rows.num_rows

    def column(self, name: str) -> Any:
        return self._rows.column(name)

    def get(self, key: Any, default: Any = None) -> Any:
        """The rows of ``key`` as dicts (as ``Table.to_pylist`` gives them), or ``default``."""
        k = self._index.get(key)
        if k is None:
            return default
        a, b = int(self._start[k]), int(self._start[k + 1])
        return self._rows.slice(a, b - a).to_pylist()


def _offsets(lengths: list[int]) -> Any:
    off = np.zeros(len(lengths) + 1, dtype=np.int32)
    if lengths:
        np.cumsum(lengths, out=off[1:])
    return pa.py_buffer(off)


def _binary(values: list[bytes], typ: pa.DataType) -> pa.Array:
    return pa.Array.from_buffers(
        typ, len(values), [None, _offsets([len(v) for v in values]), pa.py_buffer(b"".join(values))]
    )


def _numbers(values: Any, typ: pa.DataType) -> pa.Array:
    arr = np.ascontiguousarray(values, dtype=typ.to_pandas_dtype())
    return pa.Array.from_buffers(typ, len(arr), [None, pa.py_buffer(arr)])


def _lists(lengths: list[int], child: pa.Array, typ: pa.DataType) -> pa.Array:
    return pa.Array.from_buffers(typ, len(lengths), [None, _offsets(lengths)], children=[child])


def trajectories_to_table(trajs: list[Trajectory]) -> pa.Table:
    """Rows of the ``trajectories`` schema, in the given order.

    Columns are assembled from buffers (``Array.from_buffers``) rather than converted from Python
    lists: pyarrow's list conversion imports pandas (~0.3-0.5 s per ingest worker) and is slower.
    """
    frames = [bytes(f) for t in trajs for f in t.frames_jpeg]
    if sum(map(len, frames)) >= 2**31 - 1:  # beyond int32 offsets: let pyarrow choose the layout
        return _trajectories_to_table_converted(trajs)
    n = [len(t.t_ns) for t in trajs]
    s = TRAJECTORIES

    def strings(vals: list[str]) -> pa.Array:
        return _binary([v.encode() for v in vals], pa.string())

    def floats(get: Any) -> pa.Array:
        flat = np.concatenate([get(t) for t in trajs]) if trajs else np.zeros(0)
        return _lists(n, _numbers(flat, pa.float64()), s.field("x_m").type)

    extra = [sorted(t.extra.items()) for t in trajs]
    entries = pa.StructArray.from_arrays(
        [strings([k for e in extra for k, _ in e]), strings([v for e in extra for _, v in e])],
        fields=[s.field("extra").type.key_field, s.field("extra").type.item_field],
    )
    t_ns = np.concatenate([t.t_ns for t in trajs]) if trajs else np.zeros(0, np.int64)
    columns = [
        strings([t.traj_id for t in trajs]),
        strings([t.source for t in trajs]),
        strings([t.recording_id for t in trajs]),
        _numbers([t.segment_index for t in trajs], pa.int32()),
        _lists(n, _numbers(t_ns, pa.int64()), s.field("t_ns").type),
        floats(lambda t: t.xy_m[:, 0]),
        floats(lambda t: t.xy_m[:, 1]),
        floats(lambda t: t.yaw_rad),
        _lists(
            [len(t.frames_jpeg) for t in trajs], _binary(frames, pa.binary()), s.field("frames_jpeg").type
        ),
        _numbers([t.width for t in trajs], pa.int32()),
        _numbers([t.height for t in trajs], pa.int32()),
        _numbers([t.step_scale_m for t in trajs], pa.float64()),
        _numbers([t.duplicate_frames for t in trajs], pa.int32()),
        pa.Array.from_buffers(
            s.field("extra").type, len(trajs), [None, _offsets([len(e) for e in extra])], children=[entries]
        ),
    ]
    return pa.Table.from_arrays(columns, schema=s)


def _trajectories_to_table_converted(trajs: list[Trajectory]) -> pa.Table:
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
