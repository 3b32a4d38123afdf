"""The numbered work directory of a build, stage stamps, and output digests.

A stage is done when its stamp ``stamps/<stage>.json`` exists, names the same key (hash of the
stage's resolved config and the digests of the outputs it read) and the stage's outputs still have
the digest the stamp recorded. The stamp is written last, atomically, after the outputs and the
report, so a build killed at any point either has a valid stamp for a stage or redoes it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lcvn_bench import __version__
from lcvn_bench.hashing import sha256_bytes, sha256_file, sha256_json
from lcvn_bench.tables import atomic_write_bytes

DIGESTS = ("sha256", "stat")


@dataclass(frozen=True)
class WorkDir:
    root: Path

    @property
    def raw(self) -> Path:
        return self.root / "00_raw"

    @property
    def trajectories(self) -> Path:
        return self.root / "01_trajectories"

    @property
    def segments(self) -> Path:
        return self.root / "02_segments" / "segments.parquet"

    @property
    def landmarks(self) -> Path:
        return self.root / "03_drafts" / "landmarks.parquet"

    @property
    def drafts(self) -> Path:
        return self.root / "03_drafts" / "instructions.parquet"

    @property
    def verified(self) -> Path:
        return self.root / "04_verified" / "instructions.parquet"

    @property
    def splits(self) -> Path:
        return self.root / "05_splits"

    @property
    def dataset(self) -> Path:
        return self.root / "06_dataset"

    @property
    def lcvn(self) -> Path:
        return self.root / "06_lcvn"

    @property
    def private(self) -> Path:
        return self.root / "06_private"

    @property
    def reports(self) -> Path:
        return self.root / "reports"

    @property
    def stamps(self) -> Path:
        return self.root / "stamps"

    def stamp_path(self, stage: str) -> Path:
        return self.stamps / f"{stage}.json"

    def report_path(self, stage: str) -> Path:
        return self.reports / f"{stage}.json"


# What marks a folder as a build work directory: the build's config, or a stage folder of the layout
# (``import-lcvn`` writes the layout without a build config).
_MARKERS = ("build_config.json", "01_trajectories", "02_segments", "06_dataset")


def is_workdir(path: Path) -> bool:
    return path.is_dir() and any((path / m).exists() for m in _MARKERS)


def find_workdir(path: Path) -> WorkDir | None:
    """The build work directory ``path`` is or lies inside of (``work/demo``, ``work/demo/02_segments``,
    ``work/demo/06_dataset/data`` all give ``work/demo``), or None."""
    p = path.absolute()
    for cand in (p, *p.parents):
        if is_workdir(cand):
            return WorkDir(cand)
    return None


def _files(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if path.is_dir():
        # hidden files are staging/temporary files of a writer: never part of an output
        return sorted(
            f
            for f in path.rglob("*")
            if f.is_file() and not any(p.startswith(".") for p in f.relative_to(path).parts)
        )
    return []


def digest_outputs(paths: list[Path], mode: str = "sha256") -> str:
    """Digest of a stage's outputs: every file's relative path with its content hash ("sha256"; for
    Parquet the table contents) or its size and modification time ("stat", for stores too large to
    re-read on every run)."""
    entries = []
    for p in paths:
        for f in _files(p):
            if p.is_dir() and f.name.startswith("_") and f.suffix == ".json":
                # a run report beside a store (ingest's _report.json): it names paths for the reader,
                # it is not content; digesting it would make the digest depend on the work directory
                continue
            rel = f"{p.name}/{f.relative_to(p)}" if p.is_dir() else p.name
            if mode == "stat":
                st = f.stat()
                entries.append([rel, st.st_size, st.st_mtime_ns])
            elif f.suffix == ".parquet":
                # the table's contents, not its metadata (which names the paths it was made from)
                from lcvn_bench.builder.compare import table_digest

                entries.append([rel, table_digest(f)])
            else:
                entries.append([rel, sha256_file(f)])
        if not p.exists():
            entries.append([p.name, None])
    return sha256_json(entries)


def tree_fingerprint(root: Path) -> str:
    """Cheap fingerprint of a raw tree: relative paths, sizes and modification times."""
    entries = []
    for f in _files(root):
        st = f.stat()
        entries.append([str(f.relative_to(root)), st.st_size, st.st_mtime_ns])
    return sha256_json(entries)


def stage_key(stage: str, config: Any, inputs: dict[str, str]) -> str:
    return sha256_json({"stage": stage, "version": __version__, "config": config, "inputs": inputs})


def read_stamp(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True, default=str) + "\n").encode())


def content_id(data: bytes) -> str:
    return sha256_bytes(data)


def kill_hook(stage: str, point: str) -> None:
    """Test hook: ``LCVN_BENCH_BUILD_KILL=<stage>:<point>`` SIGKILLs this process at that point
    (``before-stamp``: outputs and report written, stamp not yet), to test resumption."""
    want = os.environ.get("LCVN_BENCH_BUILD_KILL")
    if want and want == f"{stage}:{point}":
        import signal

        os.kill(os.getpid(), signal.SIGKILL)
