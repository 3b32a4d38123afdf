"""Import a released LCVN folder tree into this project's tables, so every later stage (split reuse,
export, score, baselines) can start from the release as well as from raw recordings.

What lands in ``store_dir`` (the work-directory layout of ``build-dataset``):

- ``01_trajectories/lcvn-<split>/part-<k>.parquet``: one TRAJECTORIES row per released trajectory,
  ``t_ns`` synthetic at 4 Hz (the release has no timestamps), ``step_scale_m`` from the pickle or
  ``MEAN_STEP_M[source]``;
- ``02_segments/segments.parquet``: one whole-trajectory segment per trajectory (method "release"),
  so segment ids equal release ids;
- ``04_verified/instructions.parquet``: one INSTRUCTIONS row per (id, style), status from the pickle's
  ``instruction_status`` or "accepted" (the release is human-verified), producer "lcvn-release";
- ``05_splits/{split}.txt``: the release's split assignment, for later builds to reuse;
- ``reports/import-lcvn.json``: counts, skipped folders and why.
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lcvn_bench.clock import utc_now_iso
from lcvn_bench.errors import UsageError
from lcvn_bench.hashing import sha256_json
from lcvn_bench.lcvnfmt.common import STEP_NS
from lcvn_bench.lcvnfmt.read import LcvnFolderReport, read_split
from lcvn_bench.records import SPLITS, BenchmarkTrajectory, Trajectory
from lcvn_bench.tables import (
    INSTRUCTIONS,
    SEGMENTS,
    atomic_write_bytes,
    provenance,
    trajectories_to_table,
    write_table,
)

PRODUCER = "lcvn-release"
_INDEX_RE = re.compile(r"_(\d+)$")


@dataclass(frozen=True)
class ImportConfig:
    splits: tuple[str, ...] | None = None  # None: every split folder present under the root
    part_size: int = 256  # trajectories per part file (bounds memory: a row holds all its frames)
    default_style: str = "concise"  # style of a bare 'instruction' when the pickle has no dict
    strict: bool = False  # reject the import when any folder is bad (else skip and report)


@dataclass
class ImportReport:
    root: str
    store_dir: str
    splits: dict[str, dict[str, Any]] = field(default_factory=dict)  # split -> LcvnFolderReport.to_dict()
    trajectories: int = 0
    instructions: int = 0
    withheld_skipped: int = 0  # answer-less trajectories (no poses to store)
    # recordings whose trajectories sit in several splits (the reference split is per trajectory)
    recordings_in_several_splits: list[str] = field(default_factory=list)
    files: list[str] = field(default_factory=list)

    @property
    def skipped(self) -> int:
        return sum(s["bad_folders"] for s in self.splits.values()) + self.withheld_skipped

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "skipped": self.skipped}


def _image_size(jpg: bytes) -> tuple[int, int]:
    from PIL import Image

    with Image.open(io.BytesIO(jpg)) as im:
        return int(im.size[0]), int(im.size[1])


def to_trajectory(t: BenchmarkTrajectory) -> Trajectory:
    """A TRAJECTORIES record of a released trajectory: synthetic 4 Hz clock, frames unchanged."""
    assert t.xy_m is not None and t.yaw_rad is not None
    n = len(t.xy_m)
    width, height = _image_size(t.frames_jpeg[0])
    dup = sum(1 for a, b in zip(t.frames_jpeg, t.frames_jpeg[1:], strict=False) if a == b)
    m = _INDEX_RE.search(t.id)
    return Trajectory(
        traj_id=t.id,
        source=t.source,
        recording_id=t.recording_id,
        segment_index=int(m.group(1)) if m else 0,
        t_ns=np.arange(n, dtype=np.int64) * STEP_NS,
        xy_m=t.xy_m,
        yaw_rad=t.yaw_rad,
        frames_jpeg=list(t.frames_jpeg),
        width=width,
        height=height,
        step_scale_m=t.step_scale_m,
        duplicate_frames=dup,
        extra={
            "imported_from": PRODUCER,
            "split": t.split,
            "parent_traj_id": t.parent_traj_id,
            "segment_start": str(t.segment_start),
            "clock": "synthetic 4 Hz",
        },
    )


def _instruction_rows(t: BenchmarkTrajectory, now: str) -> list[dict[str, Any]]:
    rows = []
    for style, text in sorted(t.instructions.items()):
        rows.append(
            {
                "segment_id": t.id,
                "style": style,
                "text": text,
                "status": t.instruction_status.get(style, "accepted"),
                "producer": PRODUCER,
                "model_id": "",
                "prompt_hash": "",
                "inputs_hash": "",
                "draft_text": "",
                "qa_flags": [],
                "raw_output": "",
                "reviewer": PRODUCER,
                "updated_at": now,
            }
        )
    return rows


def _present_splits(root: Path) -> tuple[str, ...]:
    return tuple(s for s in SPLITS if (root / s).is_dir())


def import_lcvn(
    root: str | Path,
    store_dir: str | Path,
    *,
    splits: tuple[str, ...] | list[str] | None = None,
    config: ImportConfig | None = None,
) -> ImportReport:
    """Read every split of an LCVN folder tree into the tables under ``store_dir``; see module doc."""
    root, store = Path(root), Path(store_dir)
    cfg = config or ImportConfig()
    if splits is not None:
        cfg = ImportConfig(
            splits=tuple(splits), part_size=cfg.part_size, default_style=cfg.default_style, strict=cfg.strict
        )
    if not root.is_dir():
        raise UsageError(f"{root}: no such directory", hint="give the root that holds train/, val_seen/, ...")
    chosen = cfg.splits if cfg.splits is not None else _present_splits(root)
    if not chosen:
        raise UsageError(
            f"{root}: holds none of the split folders {', '.join(SPLITS)}",
            hint="an LCVN root looks like ROOT/train/<trajectory_id>/0.jpg + traj_data.pkl",
        )
    unknown = [s for s in chosen if s not in SPLITS]
    if unknown:
        raise UsageError(f"unknown split(s) {unknown}", hint=f"use {', '.join(SPLITS)}")

    now = utc_now_iso()
    report = ImportReport(root=str(root), store_dir=str(store))
    assignment: dict[str, str] = {}
    rec_splits: dict[str, set[str]] = {}
    seg_rows: list[dict[str, Any]] = []
    ins_rows: list[dict[str, Any]] = []
    inputs: dict[str, str] = {}
    traj_dir = store / "01_trajectories"
    for split in chosen:
        rep = LcvnFolderReport(root=str(root), split=split)
        trajs = read_split(root, split, strict=cfg.strict, report=rep, default_style=cfg.default_style)
        inputs[f"{split}/traj_data.pkl"] = sha256_json(rep.inputs_sha256)
        part: list[Trajectory] = []
        k = 0

        def flush(part: list[Trajectory], k: int, split: str = split) -> None:
            # the split's content digest, not the release's location (reproducible tables)
            digest = {f"{split}/traj_data.pkl": inputs[f"{split}/traj_data.pkl"]}
            meta = {"provenance": provenance("import-lcvn", cfg, inputs=digest)}
            path = write_table(
                trajectories_to_table(part),
                traj_dir / f"lcvn-{split}" / f"part-{k:05d}.parquet",
                "trajectories",
                meta,
            )
            report.files.append(str(path))

        for t in trajs:
            if not t.has_answers:
                report.withheld_skipped += 1
                continue
            if t.id in assignment:
                raise UsageError(
                    f"{root}: trajectory '{t.id}' is in both '{assignment[t.id]}' and '{split}'",
                    hint="a released trajectory belongs to one split; remove the duplicate folder",
                )
            assignment[t.id] = split
            rec_splits.setdefault(t.recording_id, set()).add(split)
            part.append(to_trajectory(t))
            seg_rows.append(
                {
                    "segment_id": t.id,
                    "traj_id": t.id,
                    "source": t.source,
                    "recording_id": t.recording_id,
                    "start": 0,
                    "stop": len(t.frames_jpeg),
                    "method": "release",
                    "model_id": "",
                    "prompt_hash": "",
                    "reason": f"imported from {split}/{t.id}",
                }
            )
            rows = _instruction_rows(t, now)
            ins_rows += rows
            report.instructions += len(rows)
            report.trajectories += 1
            if len(part) >= cfg.part_size:
                flush(part, k)
                part, k = [], k + 1
        if part:
            flush(part, k)
            k += 1
        # Parts left from an earlier, larger import of this split would duplicate rows.
        for stale in sorted((traj_dir / f"lcvn-{split}").glob("part-*.parquet")):
            if int(stale.stem.split("-")[1]) >= k:
                stale.unlink()
        report.splits[split] = rep.to_dict()

    report.recordings_in_several_splits = sorted(r for r, s in rec_splits.items() if len(s) > 1)
    meta = {"provenance": provenance("import-lcvn", cfg, inputs=inputs)}
    seg_path = store / "02_segments" / "segments.parquet"
    write_table(pa.Table.from_pylist(seg_rows, schema=SEGMENTS), seg_path, "segments", meta)
    ins_path = store / "04_verified" / "instructions.parquet"
    write_table(pa.Table.from_pylist(ins_rows, schema=INSTRUCTIONS), ins_path, "instructions", meta)
    report.files += [str(seg_path), str(ins_path)]
    split_dir = store / "05_splits"
    for split in SPLITS:
        ids = sorted(i for i, s in assignment.items() if s == split)
        p = split_dir / f"{split}.txt"
        atomic_write_bytes(p, "".join(f"{i}\n" for i in ids).encode())
        report.files.append(str(p))
    rep_path = store / "reports" / "import-lcvn.json"
    report.files.append(str(rep_path))
    atomic_write_bytes(rep_path, (json.dumps(report.to_dict(), indent=2, sort_keys=True) + "\n").encode())
    return report
