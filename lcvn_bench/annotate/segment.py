"""Sub-scene segmentation: cut each processed trajectory into semantically coherent sub-scenes, each
of which becomes one benchmark trajectory.

Two ways to propose boundaries, one way to place them:
- heuristic (offline): boundary scores from pauses, the straight stretch between two turns, and
  visual change (frame difference on downscaled frames), never inside a turn;
- VLM (``qwen`` / ``openai`` backends): the model returns boundary frames with reasons (JSON).
Either proposal becomes a per-frame boundary score; a dynamic programme then picks the cuts that
maximise (score - cut_penalty) under the length bounds, so every trajectory is covered exactly,
without overlap, by segments of ``min_len..max_len`` frames ([start, stop), stop exclusive).
"""

from __future__ import annotations

import io
import itertools
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import BackendRequest
from lcvn_bench.annotate.metadata import MetadataConfig, TrajectoryMetadata, compute_metadata, render_metadata
from lcvn_bench.annotate.runner import backend_identity, run_batches
from lcvn_bench.annotate.vlm_requests import chunks
from lcvn_bench.errors import ConfigError, UsageError
from lcvn_bench.executor import ExecutorConfig, map_ordered
from lcvn_bench.progress import track
from lcvn_bench.records import Trajectory
from lcvn_bench.redact import mask_options
from lcvn_bench.tables import (
    SEGMENTS,
    input_digest,
    provenance,
    read_table,
    table_files,
    table_to_trajectories,
    write_table,
)

FORBIDDEN = -5.0  # score of a cut inside a turn: only taken when the length bounds leave no other way


@dataclass(frozen=True)
class SegmentConfig:
    min_len: int = 8  # frames per segment (2 s at 4 Hz)
    max_len: int = 64  # frames per segment (16 s at 4 Hz)
    min_abs_len: int = 4  # shorter trajectories are skipped (the paper drops trajectories under 3 steps)
    target_len: int = 24  # preferred length (6 s at 4 Hz); with length_weight sets how often to cut
    # without a cue: on the demo these defaults give ~2.1 sub-scenes per processed trajectory
    cut_penalty: float = 0.3  # a cut is only made where its boundary score exceeds this (or length forces it)
    length_weight: float = 0.5  # weight of the |len - target| / target term
    turn_margin: int = 2  # frames either side of a turn where no cut goes
    visual_z: float = 3.0  # robust z-score of frame difference from which visual change counts
    thumb_px: tuple[int, int] = (16, 12)  # frame-difference thumbnail (w, h)
    visual_window: int = 4  # frames averaged either side of a candidate cut
    max_vlm_frames: int = 32  # VLM: frames shown per trajectory
    json_retries: int = 2
    batch_size: int = 4
    metadata: MetadataConfig = field(default_factory=MetadataConfig)

    def __post_init__(self) -> None:
        if not 2 <= self.min_abs_len <= self.min_len:
            raise ConfigError("segment: need 2 <= min_abs_len <= min_len")
        if self.max_len < 2 * self.min_len:
            raise ConfigError(
                f"segment: max_len ({self.max_len}) must be at least 2 * min_len ({2 * self.min_len})",
                hint="otherwise some trajectory lengths cannot be cut within the bounds",
            )


@dataclass
class SegmentReport:
    trajectories: int = 0
    segments: int = 0
    segments_per_trajectory: float = 0.0
    frames_covered: int = 0
    mean_len: float = 0.0
    min_len: int = 0
    max_len: int = 0
    skipped: list[str] = field(default_factory=list)  # "traj_id: why"
    vlm_failed: list[str] = field(default_factory=list)  # "traj_id: why" (fell back to the heuristic)
    method: str = "heuristic"
    model_id: str = ""
    seconds: float = 0.0
    out_path: str = ""


def thumbnails(frames_jpeg: list[bytes], size: tuple[int, int]) -> np.ndarray:
    """(T, h, w) float32 grey thumbnails."""
    from PIL import Image

    out = []
    for jpeg in frames_jpeg:
        with Image.open(io.BytesIO(jpeg)) as im:
            im.draft("L", (size[0] * 2, size[1] * 2))  # JPEG DCT scaling: decode small, fast
            out.append(np.asarray(im.convert("L").resize(size, Image.Resampling.BILINEAR), dtype=np.float32))
    return np.stack(out) if out else np.zeros((0, size[1], size[0]), np.float32)


def visual_change(thumbs: np.ndarray, window: int = 4) -> np.ndarray:
    """(T,) robust z-score of how different the ``window`` frames from t on look from the ``window``
    frames before t (0 near the ends). Comparing window means, not single frames, finds scene changes
    (a doorway, a new corridor) rather than the frame-to-frame change of ordinary motion."""
    n = len(thumbs)
    out = np.zeros(n)
    if n < 2 * window + 1:
        return out
    c = np.concatenate(
        [np.zeros((1, *thumbs.shape[1:]), np.float64), np.cumsum(thumbs, axis=0, dtype=np.float64)]
    )
    t = np.arange(window, n - window + 1)
    before = (c[t] - c[t - window]) / window
    after = (c[t + window] - c[t]) / window
    d = np.abs(after - before).mean(axis=(1, 2))
    med = float(np.median(d))
    # Floors: near-constant footage has a tiny MAD; 2 grey levels is below JPEG noise.
    mad = max(float(np.median(np.abs(d - med))) * 1.4826, 0.25 * med, 2.0)
    out[t] = (d - med) / mad
    return out


def heuristic_scores(
    meta: TrajectoryMetadata, vis_z: np.ndarray | None, config: SegmentConfig
) -> tuple[np.ndarray, list[str]]:
    """Boundary score and reason for a cut before each frame t (a new segment starts at t)."""
    n = meta.n_frames
    score = np.zeros(n)
    reason = ["length bound (no cue nearby)"] * n

    def offer(t: int, s: float, why: str) -> None:
        if 0 < t < n and s > score[t]:
            score[t], reason[t] = s, why

    # One candidate frame per cue (peaks, not plateaus: a plateau above cut_penalty would invite
    # several cuts inside one straight stretch).
    for p in meta.pauses:
        offer(p.end_frame, 0.8, f"pause at frames {p.start_frame}-{p.end_frame}")
    for a, b in zip(meta.turns, meta.turns[1:], strict=False):
        if b.start_frame - a.end_frame >= 2:
            offer(
                (a.end_frame + b.start_frame) // 2, 0.6, f"between the {a.direction} and {b.direction} turns"
            )
    if vis_z is not None:
        w = max(1, config.min_len // 2)
        for t in np.flatnonzero(vis_z >= config.visual_z):
            if vis_z[t] >= vis_z[max(0, t - w) : t + w + 1].max():  # local maximum only
                offer(
                    int(t),
                    min(1.0, 0.4 + 0.1 * (vis_z[t] - config.visual_z)),
                    f"visual change (z={vis_z[t]:.1f})",
                )
    for tr in meta.turns:
        for t in range(tr.start_frame - config.turn_margin + 1, tr.end_frame + config.turn_margin):
            if 0 < t < n:
                score[t], reason[t] = FORBIDDEN, f"inside the {tr.direction} turn (forced by max_len)"
    return score, reason


def place_cuts(score: np.ndarray, config: SegmentConfig) -> list[int]:
    """Cut frames (segment starts, 0 included) maximising sum(score - penalty) - length terms."""
    n = len(score)
    if n <= config.max_len and n < 2 * config.min_len:
        return [0]
    best = np.full(n + 1, -np.inf)
    back = np.zeros(n + 1, dtype=np.int64)
    best[0] = 0.0
    for t in range(config.min_len, n + 1):
        lo, hi = max(0, t - config.max_len), t - config.min_len
        for s in range(lo, hi + 1):
            if best[s] == -np.inf:
                continue
            gain = best[s] - config.length_weight * abs((t - s) - config.target_len) / config.target_len
            if s > 0:
                gain += score[s] - config.cut_penalty
            if gain > best[t]:
                best[t], back[t] = gain, s
    if best[n] == -np.inf:  # only when n < min_len, handled by the caller
        return [0]
    cuts = []
    t = n
    while t > 0:
        t = int(back[t])
        cuts.append(t)
    return sorted(cuts)


def segments_for(
    traj: Trajectory, cuts: list[int], reasons: list[str], method: str, model_id: str, prompt_hash: str
) -> list[dict[str, Any]]:
    n = len(traj)
    bounds = [*cuts, n]
    rows = []
    for k, (a, b) in enumerate(itertools.pairwise(bounds)):
        start_why = "trajectory start" if a == 0 else reasons[a]
        end_why = "trajectory end" if b == n else reasons[b]
        rows.append(
            {
                "segment_id": f"{traj.traj_id}_s{k}",
                "traj_id": traj.traj_id,
                "source": traj.source,
                "recording_id": traj.recording_id,
                "start": a,
                "stop": b,
                "method": method,
                "model_id": model_id,
                "prompt_hash": prompt_hash,
                "reason": f"start: {start_why}; end: {end_why}",
            }
        )
    return rows


def segment_trajectory(traj: Trajectory, config: SegmentConfig) -> tuple[list[dict[str, Any]], str | None]:
    """Heuristic segments of one trajectory, or ([], why) when it is too short to keep."""
    n = len(traj)
    if n < config.min_abs_len:
        return [], f"{n} frames, fewer than min_abs_len={config.min_abs_len}"
    meta = compute_metadata(
        traj.xy_m, traj.yaw_rad, step_scale_m=traj.step_scale_m, t_ns=traj.t_ns, config=config.metadata
    )
    vis = visual_change(thumbnails(traj.frames_jpeg, config.thumb_px), config.visual_window)
    score, reasons = heuristic_scores(meta, vis, config)
    return segments_for(traj, place_cuts(score, config), reasons, "heuristic", "", ""), None


def _heuristic_file(job: tuple[str, SegmentConfig]) -> list[tuple[str, list[dict[str, Any]], str | None]]:
    path, config = job
    return [
        (t.traj_id, *segment_trajectory(t, config))
        for t in table_to_trajectories(read_table(path, "trajectories"))
    ]


def vlm_scores(
    meta: TrajectoryMetadata, boundaries: list[dict[str, Any]], config: SegmentConfig
) -> tuple[np.ndarray, list[str]]:
    """Boundary scores from a VLM answer: its frames score 1 (neighbours 0.7), turns stay forbidden."""
    score, reason = heuristic_scores(meta, None, config)
    base = np.where(score == FORBIDDEN, FORBIDDEN, 0.0)
    why = [
        r if s == FORBIDDEN else "length bound (no VLM boundary near)"
        for s, r in zip(score, reason, strict=True)
    ]
    for b in boundaries:
        f = int(b["frame"])
        for t, s in ((f, 1.0), (f - 1, 0.7), (f + 1, 0.7)):
            if 0 < t < meta.n_frames and base[t] != FORBIDDEN and s > base[t]:
                base[t], why[t] = s, "vlm: " + str(b.get("reason", "")).strip()[:200]
    return base, why


def segment_store(
    store_dir: str | Path,
    out_path: str | Path,
    *,
    config: SegmentConfig = SegmentConfig(),
    backend: str = "heuristic",
    backend_options: dict[str, Any] | None = None,
    executor: ExecutorConfig = ExecutorConfig(),
) -> SegmentReport:
    """Segment every trajectory of the store and write the SEGMENTS table."""
    t0 = time.perf_counter()
    files = [str(f) for f in table_files(store_dir)]
    if not files:
        raise UsageError(f"{store_dir}: no trajectory part files", hint="run `lcvn-bench ingest` first")
    report = SegmentReport(method="heuristic" if backend == "heuristic" else "vlm", out_path=str(out_path))
    # one Arrow table per part file: a dict per segment of the whole store grew with it
    tables: list[pa.Table] = []
    if backend == "heuristic":
        jobs = [(f, config) for f in files]
        for part in track(map_ordered(_heuristic_file, jobs, executor), total=len(jobs), label="segment"):
            rows: list[dict[str, Any]] = []
            for traj_id, segs, why in part:
                report.trajectories += 1
                if why:
                    report.skipped.append(f"{traj_id}: {why}")
                rows += segs
            if rows:
                tables.append(pa.Table.from_pylist(rows, schema=SEGMENTS))
    else:
        rows = vlm_segments(files, config, backend, dict(backend_options or {}), executor, report)
        if rows:
            tables.append(pa.Table.from_pylist(rows, schema=SEGMENTS))
    table = pa.concat_tables(tables) if tables else SEGMENTS.empty_table()
    del tables
    lengths = table.column("stop").to_numpy().astype(np.int64) - table.column("start").to_numpy()
    report.segments = table.num_rows
    report.frames_covered = int(lengths.sum())
    kept = report.trajectories - len(report.skipped)
    report.segments_per_trajectory = round(table.num_rows / kept, 3) if kept else 0.0
    if len(lengths):
        report.mean_len, report.min_len, report.max_len = (
            round(float(np.mean(lengths)), 2),
            int(lengths.min()),
            int(lengths.max()),
        )
    opts = mask_options(backend_options or {})
    meta = provenance(
        "segment",
        {"config": config, "backend": backend, "backend_options": opts},
        {"store": input_digest(store_dir)},
    )
    write_table(table, out_path, "segments", meta)
    report.seconds = round(time.perf_counter() - t0, 3)
    return report


__all__ = [
    "SegmentConfig",
    "SegmentReport",
    "place_cuts",
    "render_metadata",
    "segment_store",
    "segment_trajectory",
]


# ----------------------------------------------------------------------------------------------------
# The VLM path: requests through a backend; an invalid answer (after the JSON retries) never drops a
# trajectory: segmentation falls back to the heuristic and says so.


def vlm_segments(
    files: list[str],
    config: SegmentConfig,
    backend: str,
    options: dict[str, Any],
    executor: ExecutorConfig,
    report: SegmentReport,
) -> list[dict[str, Any]]:
    name, model_id = backend_identity(backend, options)
    report.model_id = model_id
    phash = prompts.task_prompt_hash(prompts.SEGMENT_PROMPT)
    schema = prompts.schema("segment")
    trajs: list[Trajectory] = []
    for f in files:
        trajs += table_to_trajectories(read_table(f, "trajectories"))
    requests = []
    metas = {}
    for t in trajs:
        meta = compute_metadata(
            t.xy_m, t.yaw_rad, step_scale_m=t.step_scale_m, t_ns=t.t_ns, config=config.metadata
        )
        metas[t.traj_id] = meta
        idx = prompts.sample_indices(0, len(t), config.max_vlm_frames)
        text = prompts.render_task_prompt(
            prompts.SEGMENT_PROMPT,
            frame_indices=", ".join(map(str, idx)),
            n_frames=len(t),
            metadata=render_metadata(meta),
            min_len=config.min_len,
            max_len=config.max_len,
        )
        requests.append(
            BackendRequest(
                item_id=t.traj_id,
                task="segment",
                prompt=text,
                schema=schema,
                frames_jpeg=tuple(t.frames_jpeg[i] for i in idx),
                frame_indices=tuple(idx),
                rate_hz=meta.rate_hz,
            )
        )
    results = []
    batches = chunks(requests, config.batch_size)
    for batch in track(
        run_batches(backend, options, batches, json_retries=config.json_retries, executor=executor),
        total=len(batches),
        label="segment",
    ):
        results += batch
    rows: list[dict[str, Any]] = []
    for t, res in zip(trajs, results, strict=True):
        report.trajectories += 1
        if len(t) < config.min_abs_len:
            report.skipped.append(
                f"{t.traj_id}: {len(t)} frames, fewer than min_abs_len={config.min_abs_len}"
            )
            continue
        if res.parsed is None:
            report.vlm_failed.append(f"{t.traj_id}: {res.error}")
            segs, _ = segment_trajectory(t, config)
            for s in segs:
                s["reason"] = f"heuristic fallback ({name} output invalid); {s['reason']}"
            rows += segs
            continue
        score, why = vlm_scores(metas[t.traj_id], res.parsed["boundaries"], config)
        rows += segments_for(t, place_cuts(score, config), why, "vlm", model_id, phash)
    return rows
