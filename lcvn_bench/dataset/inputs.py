"""Gather the published rows of a build: segments cut from the store's trajectories, with their
instructions. Parents are read part file by part file through a small cache, so memory stays at a few
recordings whatever the size of the store."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from lcvn_bench.errors import StoreError
from lcvn_bench.records import STYLES, BenchmarkTrajectory, Trajectory
from lcvn_bench.tables import read_meta, read_table, table_files, table_to_trajectories


@dataclass
class ExportRow:
    """A benchmark trajectory plus what the dataset stores per style beyond the text."""

    traj: BenchmarkTrajectory
    producer: dict[str, str] = field(default_factory=dict)
    qa_flags: dict[str, list[str]] = field(default_factory=dict)


def load_instructions(path: str | Path | None) -> dict[str, dict[str, dict[str, Any]]]:
    """segment id -> style -> instruction row (text, status, producer, qa_flags)."""
    if path is None:
        return {}
    cols = ["segment_id", "style", "text", "status", "producer", "qa_flags"]
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for r in read_table(path, "instructions", columns=cols).to_pylist():
        if r["style"] not in STYLES:
            raise StoreError(
                f"{path}: instruction of segment '{r['segment_id']}' has unknown style '{r['style']}'"
            )
        out.setdefault(r["segment_id"], {})[r["style"]] = r
    return out


class ParentStore:
    """Random access to processed trajectories by id, one part file in memory at a time (LRU)."""

    def __init__(self, store_dir: str | Path, cache_parts: int = 4) -> None:
        self.store_dir = Path(store_dir)
        self._where: dict[str, Path] = {}
        for f in table_files(store_dir):
            if read_meta(f).get("kind") != "trajectories":
                raise StoreError(f"{f}: not a trajectories table")
            for tid in pq.read_table(f, columns=["traj_id"]).column("traj_id").to_pylist():
                if tid in self._where:
                    raise StoreError(f"{f}: trajectory '{tid}' also in {self._where[tid]}")
                self._where[tid] = f
        self._cache: OrderedDict[Path, dict[str, Trajectory]] = OrderedDict()
        self._cache_parts = cache_parts

    def __contains__(self, traj_id: str) -> bool:
        return traj_id in self._where

    def get(self, traj_id: str) -> Trajectory:
        f = self._where.get(traj_id)
        if f is None:
            raise StoreError(
                f"{self.store_dir}: no trajectory '{traj_id}' (a segment names it)",
                hint="re-run segmentation on this store",
            )
        part = self._cache.get(f)
        if part is None:
            part = {t.traj_id: t for t in table_to_trajectories(read_table(f, "trajectories"))}
            self._cache[f] = part
            while len(self._cache) > self._cache_parts:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(f)
        return part[traj_id]


def load_segments(path: str | Path) -> dict[str, dict[str, Any]]:
    """segment id -> segment row."""
    out = {}
    for r in read_table(path, "segments").to_pylist():
        out[r["segment_id"]] = r
    return out


def iter_rows(
    ids: Iterable[str],
    split: str,
    segments: Mapping[str, Mapping[str, Any]],
    parents: ParentStore,
    instructions: Mapping[str, Mapping[str, Mapping[str, Any]]],
) -> Iterator[ExportRow]:
    """ExportRows for ``ids`` in the given order, poses and frames sliced from their parents."""
    for sid in ids:
        seg = segments.get(sid)
        if seg is None:
            raise StoreError(f"split manifest names '{sid}', which is not in the segments table")
        parent = parents.get(seg["traj_id"])
        a, b = int(seg["start"]), int(seg["stop"])
        if not 0 <= a < b <= len(parent):
            raise StoreError(
                f"segment '{sid}': frames [{a}, {b}) outside its parent '{parent.traj_id}' "
                f"({len(parent)} frames)"
            )
        ins = instructions.get(sid, {})
        traj = BenchmarkTrajectory(
            id=sid,
            source=parent.source,
            recording_id=parent.recording_id,
            split=split,
            xy_m=parent.xy_m[a:b].copy(),
            yaw_rad=parent.yaw_rad[a:b].copy(),
            frames_jpeg=list(parent.frames_jpeg[a:b]),
            step_scale_m=parent.step_scale_m,
            instructions={s: r["text"] for s, r in ins.items() if r["text"] is not None},
            instruction_status={s: r["status"] for s, r in ins.items()},
            parent_traj_id=parent.traj_id,
            segment_start=a,
        )
        yield ExportRow(
            traj,
            producer={s: r["producer"] for s, r in ins.items() if r["producer"] is not None},
            qa_flags={s: list(r["qa_flags"] or []) for s, r in ins.items()},
        )
