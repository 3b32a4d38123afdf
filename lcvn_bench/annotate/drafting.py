"""Drafting: one instruction per (segment, style) from a backend, QA-checked, merged into the
INSTRUCTIONS table so that re-runs are resumable and human-verified rows are never overwritten.

What a backend sees per segment: sampled frames of the sub-scene, the rendered prompt (versioned
file + style guidelines), and the structured context it was rendered from (turning metadata and
the landmarks detected in the segment) — the paper's "complete visual observation sequence ...
supplemented with metadata including turning information and pre-extracted landmarks".
"""

from __future__ import annotations

import shutil
import time
from collections import Counter, OrderedDict, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from functools import partial
from itertools import islice, starmap
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import BackendRequest, BackendResult
from lcvn_bench.annotate.landmarks import landmark_names, read_landmark_index, summarize_landmarks
from lcvn_bench.annotate.metadata import MetadataConfig, TrajectoryMetadata, compute_metadata
from lcvn_bench.annotate.qa import LandmarkVocabulary, QAConfig, check_draft, flag_codes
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
    ROW_GROUP,
    GroupedRows,
    TableWriter,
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
    """Merge new draft rows into an instruction table, keyed by (segment_id, style) (see
    ``merge_plan``)."""
    both, pick = merge_plan(existing, new)
    return both.take(pick)


def merge_plan(existing: pa.Table, new: pa.Table) -> tuple[pa.Table, pa.Array]:
    """How new draft rows merge into an instruction table, keyed by (segment_id, style): both
    tables concatenated and the indices of the merged rows in it, in output order.

    The one rule every stage shares: a row whose existing status is human-verified (accepted /
    edited) is never replaced; any other existing row is replaced by a new row with the same key;
    rows present on one side only are kept. Output sorted by segment id, then style order.

    Works on the key and status columns in Arrow and numpy and gathers the kept rows with one
    ``take``: no Python object per row (a dict and tuple per key made the end of a 40k run hold
    ~1 KB per row more).
    """
    both = pa.concat_tables(
        [
            existing.select(INSTRUCTIONS.names).cast(INSTRUCTIONS),
            new.select(INSTRUCTIONS.names).cast(INSTRUCTIONS),
        ]
    )
    return both, merge_pick(both)


#: the columns ``merge_pick`` reads
MERGE_KEYS = ["segment_id", "style", "status"]
INSTRUCTIONS_KEYS = pa.schema([INSTRUCTIONS.field(c) for c in MERGE_KEYS])


def merge_pick(both: pa.Table) -> pa.Array:
    """``merge_plan``'s indices from the ``MERGE_KEYS`` columns of the concatenated rows alone."""
    import pyarrow.compute as pc

    n = both.num_rows
    if n == 0:
        return pa.array([], type=pa.int64())
    seg, style = both.column("segment_id"), both.column("style")
    rank = pc.fill_null(pc.index_in(style, value_set=pa.array(STYLES)), len(STYLES))
    keys = pa.table({"seg": seg, "rank": rank, "style": style, "pos": pa.array(np.arange(n))})
    # stable: the rows of one (segment, style) stay in input order (existing first)
    order = pc.sort_indices(keys, sort_keys=[(c, "ascending") for c in ("seg", "rank", "style", "pos")])
    seg, style = seg.take(order), style.take(order)
    same = pc.and_(pc.equal(seg[1:], seg[:-1]), pc.equal(style[1:], style[:-1]))
    starts = np.flatnonzero(
        np.concatenate([[True], ~pc.fill_null(same, False).to_numpy(zero_copy_only=False)])
    )
    verified = pc.is_in(both.column("status").take(order), value_set=pa.array(sorted(VERIFIED_STATUSES)))
    verified_np = pc.fill_null(verified, False).to_numpy(zero_copy_only=False)
    # Scanning a key's rows in order, a row replaces the one chosen so far unless that one is
    # verified: the first verified row wins, else the last row.
    first_verified = np.minimum.reduceat(np.where(verified_np, np.arange(n), n), starts)
    last = np.append(starts[1:], n) - 1
    pick = np.where(first_verified < n, first_verified, last)
    return order.take(pa.array(pick))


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
    item: _Item,
    res: BackendResult,
    name: str,
    model_id: str,
    vocab: LandmarkVocabulary,
    qa: QAConfig,
    stamp: str,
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


def journal_dir(out_path: str | Path) -> Path:
    """Where a run keeps its checkpoint parts until the merged table is written (hidden, beside it)."""
    out_path = Path(out_path)
    return out_path.with_name(f".{out_path.name}.journal")


class _Journal:
    """Checkpoints of one run as part files of new rows only: a checkpoint costs the rows it holds,
    never a rewrite of the whole table (which made a run quadratic in its length). A killed run's
    parts are merged in by the next run, so its work is kept."""

    def __init__(self, out_path: Path, meta: dict[str, Any]) -> None:
        self.dir = journal_dir(out_path)
        self.meta = meta
        self.rows: list[dict[str, Any]] = []
        self.parts = len(table_files(self.dir)) if self.dir.is_dir() else 0

    def previous(self) -> pa.Table:
        """Rows a killed earlier run had drafted (empty when there was none)."""
        if not self.dir.is_dir() or not table_files(self.dir):
            return INSTRUCTIONS.empty_table()
        return read_table(self.dir, "instructions")

    def part_files(self) -> list[Path]:
        return table_files(self.dir) if self.dir.is_dir() else []

    def add(self, rows: list[dict[str, Any]]) -> None:
        self.rows += rows

    def flush(self) -> None:
        if self.rows:
            part = self.dir / f"part-{self.parts:06d}.parquet"
            write_table(pa.Table.from_pylist(self.rows, schema=INSTRUCTIONS), part, "instructions", self.meta)
            self.parts += 1
            self.rows = []

    def close(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def _decision_columns(table: pa.Table) -> dict[tuple[str, str], tuple[str, str, str, str, str]]:
    """(segment_id, style) -> (status, inputs_hash, prompt_hash, model_id, producer)."""
    cols = [
        table.column(c).to_pylist()
        for c in ("segment_id", "style", "status", "inputs_hash", "prompt_hash", "model_id", "producer")
    ]
    return {(r[0], r[1]): r[2:] for r in zip(*cols, strict=True)}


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
    force: bool = False,
) -> AnnotateReport:
    """Draft every (segment, style) of the segments table and write/merge the INSTRUCTIONS table.

    A draft whose inputs, prompt and model are unchanged is kept, unless ``force`` (re-draft the
    styles asked for); a human-verified row is kept either way.

    Streams: the store is read part file by part file, requests (with their frames) are made as the
    backend takes them (at most a few batches per worker ahead), and drafted rows go to checkpoint
    parts; only the ids, hashes and texts of the table are held, never the frames of the store.
    """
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
    # Segments and landmarks stay Arrow columns grouped by trajectory (a dict per row made memory
    # grow with the store); each trajectory's rows become dicts when its part file is drafted.
    segs_by_traj = GroupedRows(
        read_table(segments_path, "segments", columns=["segment_id", "traj_id", "start", "stop"]), "traj_id"
    )
    report.segments = segs_by_traj.num_rows
    lm_rows = read_landmark_index(landmarks_path)
    vocab = LandmarkVocabulary(landmark_names(lm_rows))
    out_path = Path(out_path)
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
    journal = _Journal(out_path, meta_info)
    existing = read_table(out_path, "instructions") if out_path.exists() else INSTRUCTIONS.empty_table()
    earlier = journal.previous()
    if earlier.num_rows:
        existing = merge_drafts(existing, earlier)
    old = _decision_columns(existing)
    if force:  # only the human decisions stand: every other row of the styles is drafted again
        old = {k: v for k, v in old.items() if v[0] in VERIFIED_STATUSES}
    phash = {s: prompts.draft_prompt_hash(s) for s in styles}
    seen_trajs = np.zeros(len(segs_by_traj), dtype=bool)  # by position in segs_by_traj.keys()
    pending: deque[list[_Item]] = deque()  # batches handed to the backend, results not yet back
    # No closures over the inputs: once the stream is drafted they are dropped (del below) before
    # the merge, which is the run's peak.
    draft = partial(
        _item_for, styles=styles, old=old, phash=phash, name=name, model_id=model_id,
        lm_rows=lm_rows, config=config, report=report,
    )  # fmt: skip
    found = track(
        _segments_in_store(store_dir, segs_by_traj, seen_trajs), total=report.segments, label="draft"
    )
    batches = _batches(filter(None, starmap(draft, found)), batch_size, pending)
    del draft, found
    flags: Counter[str] = Counter()
    td = time.perf_counter()
    results = run_batches(name, options, batches, json_retries=config.json_retries, executor=executor)
    for k, res in enumerate(results):
        batch = pending.popleft()
        stamp = _now()
        for item, r in zip(batch, res, strict=True):
            rows = _rows_for(item, r, name, model_id, vocab, config.qa, stamp)
            report.drafted += len(rows)
            for row in rows:
                if row["status"] == "failed":
                    report.failed.append(f"{row['segment_id']}/{row['style']}: {row['qa_flags'][0]}")
                flags.update(flag_codes(row["qa_flags"]))
            journal.add(rows)
        if (k + 1) % config.checkpoint_every == 0:
            journal.flush()
    journal.flush()
    report.draft_seconds = round(time.perf_counter() - td, 3)
    report.missing_trajectories = sorted(
        t for t, seen in zip(segs_by_traj.keys(), seen_trajs, strict=True) if not seen
    )
    del results, batches, segs_by_traj, lm_rows, old, earlier  # the merge below is the run's peak
    # the flags of every row of the requested styles, not only the re-drafted ones: a re-run that
    # keeps rows unchanged reports the same flags as the run that drafted them
    wanted = set(styles)
    counts: Counter[str] = Counter()

    def count(part: pa.Table) -> None:
        for r in part.select(["style", "qa_flags"]).to_pylist():
            if r["style"] in wanted:
                counts.update(flag_codes(r["qa_flags"]))

    if report.drafted:
        # written 4,096 rows (whole row groups) at a time: the file write_table would make of the
        # merged table, without the merged table in memory
        writer = TableWriter(out_path, "instructions", meta_info, as_write_table=True)
        n_rows = _write_merged(existing, journal.part_files(), writer, count)
        del existing
        writer.close()
    else:
        write_table(existing, out_path, "instructions", meta_info)
        for a in range(0, existing.num_rows, _WRITE_ROWS):
            count(existing.slice(a, _WRITE_ROWS))
        n_rows = existing.num_rows
    journal.close()
    report.flag_counts = dict(sorted(counts.items()))
    report.rows_total = n_rows
    report.seconds = round(time.perf_counter() - t0, 3)
    report.items_per_s = round(report.drafted / report.draft_seconds, 2) if report.draft_seconds > 0 else 0.0
    return report


def _segments_in_store(
    store_dir: str | Path, segs_by_traj: GroupedRows, seen: np.ndarray
) -> Iterator[tuple[Trajectory, dict[str, Any]]]:
    """(trajectory, segment) of every segment, part file by part file; marks the trajectories seen."""
    for f in table_files(store_dir):
        for traj in table_to_trajectories(read_table(f, "trajectories")):
            k = segs_by_traj.position(traj.traj_id)
            if k is None:
                continue
            seen[k] = True
            for seg in segs_by_traj.get(traj.traj_id, []):
                yield traj, seg


def _batches(items: Iterator[_Item], n: int, pending: deque[list[_Item]]) -> Iterator[list[BackendRequest]]:
    """The requests of ``items`` in batches of ``n``; each batch's items go to ``pending``."""
    for batch in _chunks(items, n):
        pending.append(batch)
        yield [it.request for it in batch]


#: Rows of the merged table gathered and written at once (whole row groups: tables.ROW_GROUP).
_WRITE_ROWS = ROW_GROUP
#: checkpoint parts kept decoded while the merged table is gathered (the parts come in draft order,
#: which is close to the output's segment order: each is read about once)
_PARTS_KEPT = 16


def _write_merged(
    existing: pa.Table, parts: list[Path], writer: TableWriter, count: Callable[[pa.Table], None]
) -> int:
    """Write ``merge_plan(existing, <the parts' rows>)`` chunk by chunk: the plan from the key
    columns alone, each chunk's rows gathered from ``existing`` and the few parts that hold them.
    A table of every new row (~600 bytes a row: 70 MB at 40k trajectories) is never held."""
    keys = pa.concat_tables(
        [existing.select(MERGE_KEYS).cast(INSTRUCTIONS_KEYS)]
        + [read_table(f, "instructions", columns=MERGE_KEYS).cast(INSTRUCTIONS_KEYS) for f in parts]
    )
    pick = merge_pick(keys).to_numpy()
    del keys
    n_old = existing.num_rows
    # global row -> (part, row in part): parts' first rows, in concatenation order after existing
    sizes = [pq.ParquetFile(f).metadata.num_rows for f in parts]
    first = n_old + np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    full = existing.select(INSTRUCTIONS.names).cast(INSTRUCTIONS)
    cache: OrderedDict[int, pa.Table] = OrderedDict()

    def part(k: int) -> pa.Table:
        if k not in cache:
            cache[k] = read_table(parts[k], "instructions").select(INSTRUCTIONS.names).cast(INSTRUCTIONS)
            if len(cache) > _PARTS_KEPT:
                cache.popitem(last=False)
        cache.move_to_end(k)
        return cache[k]

    for a in range(0, len(pick), _WRITE_ROWS):
        idx = pick[a : a + _WRITE_ROWS]
        which = np.searchsorted(first, idx, side="right") - 1  # -1: a row of existing
        used = np.unique(which[which >= 0])
        # the chunk's sources side by side (existing, then its parts), each row's index in them
        sources, offset, at = [full], n_old, np.where(which < 0, idx, 0)
        for k in used.tolist():
            sel = which == k
            at[sel] = offset + (idx[sel] - first[k])
            sources.append(part(k))
            offset += sizes[k]
        chunk = pa.concat_tables(sources).take(pa.array(at, type=pa.int64()))
        writer.write(chunk)
        count(chunk)
    return len(pick)


def _chunks(it: Iterator[_Item], n: int) -> Iterator[list[_Item]]:
    while batch := list(islice(it, n)):
        yield batch


def _item_for(
    traj: Trajectory,
    seg: dict[str, Any],
    styles: tuple[str, ...],
    old: dict[tuple[str, str], tuple[str, str, str, str, str]],
    phash: dict[str, str],
    name: str,
    model_id: str,
    lm_rows: GroupedRows | None,
    config: DraftConfig,
    report: AnnotateReport,
) -> _Item | None:
    """The backend request of one segment for the styles that need a (new) draft, or None."""
    sub = _slice(traj, seg["start"], seg["stop"])
    meta = compute_metadata(
        sub.xy_m, sub.yaw_rad, step_scale_m=sub.step_scale_m, t_ns=sub.t_ns, config=config.metadata
    )
    rows = lm_rows.get(traj.traj_id, []) if lm_rows is not None else []
    lms = summarize_landmarks(rows, seg["start"], seg["stop"], traj.width)
    inputs_hash = sha256_json(
        {"frames": [sha256_bytes(b) for b in sub.frames_jpeg], "metadata": meta.to_dict(), "landmarks": lms}
    )
    todo = []
    for style in styles:
        prev = old.get((seg["segment_id"], style))
        if prev is not None and prev[0] in VERIFIED_STATUSES:
            report.kept_verified += 1
            report.verified_stale += int(prev[1] != inputs_hash)
        elif (
            prev is not None
            and prev[0] != "failed"
            and prev[1:] == (inputs_hash, phash[style], model_id, name)
        ):
            report.kept_unchanged += 1
        else:
            todo.append(style)
    if not todo:
        return None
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
    return _Item(seg["segment_id"], tuple(todo), meta, lms, inputs_hash, request)
