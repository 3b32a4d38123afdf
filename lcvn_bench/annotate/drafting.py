"""Drafting: one instruction per (segment, style) from a backend, QA-checked, merged into the
INSTRUCTIONS table so that re-runs are resumable and human-verified rows are never overwritten.

What a backend sees per segment: sampled frames of the sub-scene, the rendered prompt (versioned
file + style guidelines), and the structured context it was rendered from (turning metadata and
the landmarks detected in the segment) — the paper's "complete visual observation sequence ...
supplemented with metadata including turning information and pre-extracted landmarks".
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import BackendRequest, BackendResult
from lcvn_bench.annotate.landmarks import read_landmark_rows, summarize_landmarks
from lcvn_bench.annotate.metadata import MetadataConfig, TrajectoryMetadata, compute_metadata
from lcvn_bench.annotate.qa import QAConfig, check_draft, flag_codes
from lcvn_bench.annotate.runner import backend_identity, run_batches
from lcvn_bench.clock import utc_now_iso
from lcvn_bench.errors import UsageError
from lcvn_bench.executor import ExecutorConfig
from lcvn_bench.hashing import sha256_bytes, sha256_json
from lcvn_bench.progress import track
from lcvn_bench.records import STYLES, VERIFIED_STATUSES, Trajectory
from lcvn_bench.redact import mask_options
from lcvn_bench.tables import (
    INSTRUCTIONS,
    input_digest,
    provenance,
    read_table,
    table_files,
    table_to_trajectories,
    write_table,
)


@dataclass(frozen=True)
class DraftConfig:
    max_frames: int = 16  # frames of a segment shown to a VLM (spread evenly, first and last included)
    json_retries: int = 2  # re-asks after an invalid answer before the item is marked failed
    checkpoint_every: int = 25  # batches between intermediate writes (a killed run keeps its work)
    metadata: MetadataConfig = field(default_factory=MetadataConfig)
    qa: QAConfig = field(default_factory=QAConfig)


@dataclass
class AnnotateReport:
    backend: str = ""
    model_id: str = ""
    segments: int = 0
    styles: tuple[str, ...] = ()
    drafted: int = 0  # rows produced in this run (including failed)
    kept_unchanged: int = 0  # rows whose inputs, prompt and model matched: not re-drafted
    kept_verified: int = 0  # human-verified rows left as they are
    verified_stale: int = 0  # ... of which the segment's inputs have changed since (review again)
    failed: list[str] = field(default_factory=list)  # "segment_id/style: error"
    missing_trajectories: list[str] = field(default_factory=list)  # segments whose trajectory is absent
    flag_counts: dict[str, int] = field(default_factory=dict)
    rows_total: int = 0
    seconds: float = 0.0
    draft_seconds: float = 0.0
    items_per_s: float = 0.0  # drafted rows per second of backend time
    out_path: str = ""


def _now() -> str:
    return utc_now_iso()


def _key(row: dict[str, Any]) -> tuple[str, int]:
    style = row["style"]
    return row["segment_id"], STYLES.index(style) if style in STYLES else len(STYLES)


def merge_drafts(existing: pa.Table, new: pa.Table) -> pa.Table:
    """Merge new draft rows into an instruction table, keyed by (segment_id, style).

    The one rule every stage shares: a row whose existing status is human-verified (accepted /
    edited) is never replaced; any other existing row is replaced by a new row with the same key;
    rows present on one side only are kept. Output sorted by segment id, then style order.
    """
    rows = {(r["segment_id"], r["style"]): r for r in existing.select(INSTRUCTIONS.names).to_pylist()}
    for r in new.select(INSTRUCTIONS.names).to_pylist():
        old = rows.get((r["segment_id"], r["style"]))
        if old is not None and old["status"] in VERIFIED_STATUSES:
            continue
        rows[(r["segment_id"], r["style"])] = r
    out = sorted(rows.values(), key=_key)
    return pa.Table.from_pylist(out, schema=INSTRUCTIONS) if out else INSTRUCTIONS.empty_table()


def _slice(t: Trajectory, start: int, stop: int) -> Trajectory:
    return Trajectory(
        traj_id=t.traj_id,
        source=t.source,
        recording_id=t.recording_id,
        segment_index=t.segment_index,
        t_ns=t.t_ns[start:stop],
        xy_m=t.xy_m[start:stop],
        yaw_rad=t.yaw_rad[start:stop],
        frames_jpeg=t.frames_jpeg[start:stop],
        width=t.width,
        height=t.height,
        step_scale_m=t.step_scale_m,
    )


@dataclass
class _Item:
    segment_id: str
    styles: tuple[str, ...]
    meta: TrajectoryMetadata
    landmarks: list[dict[str, Any]]
    inputs_hash: str
    request: BackendRequest


def _rows_for(
    item: _Item, res: BackendResult, name: str, model_id: str, vocab: list[str], qa: QAConfig, stamp: str
) -> list[dict[str, Any]]:
    rows = []
    for style in item.styles:
        base = {
            "segment_id": item.segment_id,
            "style": style,
            "producer": name,
            "model_id": model_id,
            "prompt_hash": prompts.draft_prompt_hash(style),
            "inputs_hash": item.inputs_hash,
            "reviewer": None,
            "updated_at": stamp,
        }
        if res.parsed is not None:
            text = " ".join(str(res.parsed[style]).split())
            flags = check_draft(text, style, item.meta, item.landmarks, vocabulary=vocab, config=qa)
            rows.append(
                {
                    **base,
                    "text": text,
                    "status": "draft",
                    "draft_text": text,
                    "qa_flags": flags,
                    "raw_output": None,
                }
            )
        else:
            why = f"failed: {res.error} (after {res.attempts} attempts)"
            rows.append(
                {
                    **base,
                    "text": "",
                    "status": "failed",
                    "draft_text": "",
                    "qa_flags": [why],
                    "raw_output": res.text,
                }
            )
    return rows


def annotate_segments(
    store_dir: str | Path,
    segments_path: str | Path,
    out_path: str | Path,
    *,
    styles: tuple[str, ...] = STYLES,
    backend: str = "template",
    backend_options: dict[str, Any] | None = None,
    landmarks_path: str | Path | None = None,
    executor: ExecutorConfig = ExecutorConfig(),
    batch_size: int = 8,
    config: DraftConfig = DraftConfig(),
) -> AnnotateReport:
    """Draft every (segment, style) of the segments table and write/merge the INSTRUCTIONS table."""
    t0 = time.perf_counter()
    styles = tuple(dict.fromkeys(styles))
    bad = [s for s in styles if s not in STYLES]
    if bad or not styles:
        raise UsageError(f"unknown style(s) {bad}", hint=f"use {', '.join(STYLES)} or all")
    if batch_size < 1:
        raise UsageError("--batch-size must be at least 1")
    options = dict(backend_options or {})
    name, model_id = backend_identity(backend, options)
    report = AnnotateReport(backend=name, model_id=model_id, styles=styles, out_path=str(out_path))
    segs_by_traj: dict[str, list[dict[str, Any]]] = {}
    for s in read_table(segments_path, "segments").to_pylist():
        segs_by_traj.setdefault(s["traj_id"], []).append(s)
    report.segments = sum(len(v) for v in segs_by_traj.values())
    lm_rows = read_landmark_rows(landmarks_path)
    vocab = sorted({r["name"] for rows in lm_rows.values() for r in rows})
    out_path = Path(out_path)
    existing = read_table(out_path, "instructions") if out_path.exists() else INSTRUCTIONS.empty_table()
    old = {(r["segment_id"], r["style"]): r for r in existing.to_pylist()}
    phash = {s: prompts.draft_prompt_hash(s) for s in styles}

    items: list[_Item] = []
    seen_trajs: set[str] = set()
    for f in table_files(store_dir):
        for traj in table_to_trajectories(read_table(f, "trajectories")):
            if traj.traj_id not in segs_by_traj:
                continue
            seen_trajs.add(traj.traj_id)
            for seg in segs_by_traj[traj.traj_id]:
                sub = _slice(traj, seg["start"], seg["stop"])
                meta = compute_metadata(
                    sub.xy_m,
                    sub.yaw_rad,
                    step_scale_m=sub.step_scale_m,
                    t_ns=sub.t_ns,
                    config=config.metadata,
                )
                lms = summarize_landmarks(
                    lm_rows.get(traj.traj_id, []), seg["start"], seg["stop"], traj.width
                )
                inputs_hash = sha256_json(
                    {
                        "frames": [sha256_bytes(b) for b in sub.frames_jpeg],
                        "metadata": meta.to_dict(),
                        "landmarks": lms,
                    }
                )
                todo = []
                for style in styles:
                    prev = old.get((seg["segment_id"], style))
                    if prev is not None and prev["status"] in VERIFIED_STATUSES:
                        report.kept_verified += 1
                        report.verified_stale += int(prev["inputs_hash"] != inputs_hash)
                    elif (
                        prev is not None
                        and prev["status"] != "failed"
                        and (prev["inputs_hash"], prev["prompt_hash"], prev["model_id"], prev["producer"])
                        == (inputs_hash, phash[style], model_id, name)
                    ):
                        report.kept_unchanged += 1
                    else:
                        todo.append(style)
                if not todo:
                    continue
                idx = prompts.sample_indices(0, len(sub), config.max_frames)
                request = BackendRequest(
                    item_id=seg["segment_id"],
                    task="draft",
                    prompt=prompts.render_draft_prompt(meta, lms, tuple(todo), idx),
                    schema=prompts.schema("draft", tuple(todo)),
                    frames_jpeg=tuple(sub.frames_jpeg[i] for i in idx),
                    frame_indices=tuple(idx),
                    rate_hz=meta.rate_hz * len(idx) / max(1, len(sub)),
                    context={"styles": list(todo), "metadata": meta.to_dict(), "landmarks": lms},
                )
                items.append(_Item(seg["segment_id"], tuple(todo), meta, lms, inputs_hash, request))
    report.missing_trajectories = sorted(set(segs_by_traj) - seen_trajs)

    batches = [items[i : i + batch_size] for i in range(0, len(items), batch_size)]
    new_rows: list[dict[str, Any]] = []
    table = existing
    td = time.perf_counter()
    results = run_batches(
        name,
        options,
        [[it.request for it in b] for b in batches],
        json_retries=config.json_retries,
        executor=executor,
    )
    meta_info = provenance(
        "annotate",
        {
            "config": config,
            "styles": styles,
            "backend": name,
            "model_id": model_id,
            "batch_size": batch_size,
            "backend_options": mask_options(options),
        },
        {
            "store": input_digest(store_dir),
            "segments": input_digest(segments_path),
            "landmarks": input_digest(landmarks_path),
        },
    )
    for k, (batch, res) in enumerate(
        track(zip(batches, results, strict=True), total=len(batches), label="draft")
    ):
        stamp = _now()
        for item, r in zip(batch, res, strict=True):
            new_rows += _rows_for(item, r, name, model_id, vocab, config.qa, stamp)
        if (k + 1) % config.checkpoint_every == 0:
            write_table(
                merge_drafts(table, pa.Table.from_pylist(new_rows, schema=INSTRUCTIONS)),
                out_path,
                "instructions",
                meta_info,
            )
    report.draft_seconds = round(time.perf_counter() - td, 3)
    new = pa.Table.from_pylist(new_rows, schema=INSTRUCTIONS) if new_rows else INSTRUCTIONS.empty_table()
    table = merge_drafts(existing, new)
    write_table(table, out_path, "instructions", meta_info)
    report.drafted = len(new_rows)
    report.failed = [
        f"{r['segment_id']}/{r['style']}: {r['qa_flags'][0]}" for r in new_rows if r["status"] == "failed"
    ]
    # the flags of every row of the requested styles, not only the re-drafted ones: a re-run that
    # keeps rows unchanged reports the same flags as the run that drafted them
    report.flag_counts = dict(
        sorted(
            Counter(
                c for r in table.to_pylist() if r["style"] in styles for c in flag_codes(r["qa_flags"])
            ).items()
        )
    )
    report.rows_total = table.num_rows
    report.seconds = round(time.perf_counter() - t0, 3)
    report.items_per_s = round(report.drafted / report.draft_seconds, 2) if report.draft_seconds > 0 else 0.0
    return report
