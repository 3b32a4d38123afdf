"""Content digests of a build's outputs, for comparing two builds (resumed vs uninterrupted, process
pool vs Ray, one worker vs many). Parquet files are compared by their table contents (provenance
metadata holds paths and differs between work directories); frames, pickles and manifests by bytes.
Reports, stamps and cards (timings, paths) are left out, and so are wall-clock columns
(``VOLATILE_COLUMNS``: an instruction's ``updated_at``). Export shards are named by a digest of
their bytes, metadata included (``<split>-00000-of-00001-<16 hex>.parquet``), so they are keyed by
the name without it: two builds are compared shard by shard, by table contents."""

from __future__ import annotations

import re
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from lcvn_bench.hashing import sha256_bytes

STAGE_DIRS = (
    "01_trajectories",
    "02_segments",
    "03_drafts",
    "04_verified",
    "05_splits",
    "06_dataset",
    "06_lcvn",
    "06_private",
)
_SKIP_SUFFIXES = (".json", ".md", ".html")


#: The content digest in an export shard's name (``dataset.export``).
_SHARD_DIGEST = re.compile(r"-[0-9a-f]{16}(\.parquet)$")

#: Columns holding wall-clock time (when a draft was written), which two runs never share.
VOLATILE_COLUMNS = ("updated_at",)


def table_digest(path: Path, drop: tuple[str, ...] = ()) -> str:
    """Digest of a Parquet table's contents (not its metadata), without the ``drop`` columns."""
    t = pq.read_table(path).replace_schema_metadata(None)
    t = t.drop_columns([c for c in drop if c in t.column_names])
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, t.schema) as w:
        w.write_table(t.combine_chunks())
    return sha256_bytes(sink.getvalue().to_pybytes())


def output_digests(
    workdir: str | Path, dirs: tuple[str, ...] = STAGE_DIRS, volatile: tuple[str, ...] = VOLATILE_COLUMNS
) -> dict[str, str]:
    """relative path -> content digest for every output file of the given stage folders.

    ``volatile`` columns are left out of table digests; pass ``()`` when the clock was pinned with
    SOURCE_DATE_EPOCH, so that every column is compared."""
    root = Path(workdir)
    out: dict[str, str] = {}
    for d in dirs:
        base = root / d
        if not base.exists():
            continue
        for f in sorted(base.rglob("*")):
            rel = f.relative_to(root)
            if (
                not f.is_file()
                or any(p.startswith(".") for p in rel.parts)
                or (f.suffix in _SKIP_SUFFIXES and not f.name.endswith("_manifest.json"))
            ):
                continue
            out[_SHARD_DIGEST.sub(r"\1", rel.as_posix())] = (
                table_digest(f, volatile) if f.suffix == ".parquet" else sha256_bytes(f.read_bytes())
            )
    return out
