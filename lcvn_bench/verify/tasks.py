"""Review tasks built from the tables: one Label Studio task per sub-scene (segment).

A task shows the segment's frames (files under the local-files document root), its metadata (turns,
distance, where it stops) and per style the QA flags; the three drafts go in as a prediction that
pre-fills the editable text areas, so the export keeps draft and final text side by side. Everything
``pull``/``import`` needs to merge a review back is stored in the task data under ``lcvn``: the exact
draft each style was reviewed against and the hash of the inputs it was drafted from.

Task identity: ``lcvn_key`` = hash of the segment id and, per style, (inputs hash, machine draft).
Re-pushing an unchanged table finds every task by its key and adds nothing.
"""

from __future__ import annotations

import html
import math
import urllib.parse
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from lcvn_bench.geometry import path_length, to_start_frame, wrap
from lcvn_bench.hashing import sha256_json
from lcvn_bench.records import STYLES, VERIFIED_STATUSES
from lcvn_bench.tables import read_table, table_files
from lcvn_bench.verify.config import LABEL_CONFIG_VERSION, TaskBuildConfig, slug

#: Choices of the labelling config and the status each one leads to.
VERDICT_STATUS: dict[str, str] = {"accept": "accepted", "edited": "edited", "reject": "rejected"}
STATUS_VERDICT: dict[str, str] = {"accepted": "accept", "edited": "edited"}
#: Statuses that put a segment into review.
NEEDS_REVIEW: frozenset[str] = frozenset({"draft", "failed"})

LOCAL_FILES_URL = "/data/local-files/?d="
TURN_MIN_RAD = math.radians(30.0)  # a heading change smaller than this is not called a turn
WIGGLE_RAD = math.radians(2.0)  # an opposite step this small does not end a turn (odometry noise)


@dataclass
class ReviewTask:
    """One Label Studio task with its pre-filling prediction and the frame files it refers to."""

    segment_id: str
    key: str
    data: dict[str, Any]
    prediction: dict[str, Any]  # {"model_version": ..., "result": [...]}
    frames: list[tuple[str, bytes]] = field(default_factory=list)  # (path under the root, JPEG)

    def as_import(self) -> dict[str, Any]:
        """The Label Studio import form: data plus the inline prediction."""
        return {"data": self.data, "predictions": [self.prediction]}


def machine_draft(row: dict[str, Any]) -> str:
    """The machine draft of an INSTRUCTIONS row: ``draft_text`` once a human touched the row, else
    ``text`` (a plain draft row may leave ``draft_text`` empty)."""
    if row.get("draft_text") is not None:
        return str(row["draft_text"])
    if row.get("status") in ("draft", "failed", "rejected", "accepted"):
        return str(row.get("text") or "")
    return ""


def review_key(segment_id: str, styles: dict[str, dict[str, Any]]) -> str:
    """Task identity: the segment and, per style, what was drafted from what."""
    parts = {s: [v.get("inputs_hash") or "", v.get("draft") or ""] for s, v in sorted(styles.items())}
    return sha256_json({"segment_id": segment_id, "styles": parts})[:20]


def segment_metadata(xy_m: np.ndarray, yaw_rad: np.ndarray) -> dict[str, Any]:
    """What a reviewer checks a text against: the turns, the distance and where the robot stops
    (start frame: x forward, y left)."""
    xy_m = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    yaw_rad = np.asarray(yaw_rad, dtype=np.float64).reshape(-1)
    if len(xy_m) == 0:
        return {"frames": 0, "distance_m": 0.0, "net_turn_deg": 0.0, "turns": [], "stop_xy_m": [0.0, 0.0]}
    local_xy, local_yaw = to_start_frame(xy_m, yaw_rad)
    dyaw = wrap(np.diff(yaw_rad)) if len(yaw_rad) > 1 else np.zeros(0)
    return {
        "frames": len(xy_m),
        "distance_m": round(path_length(xy_m), 2),
        "net_turn_deg": round(math.degrees(float(local_yaw[-1])), 1),
        "turns": turn_events(dyaw),
        "stop_xy_m": [round(float(local_xy[-1, 0]), 2), round(float(local_xy[-1, 1]), 2)],
    }


def turn_events(dyaw_rad: Iterable[float]) -> list[str]:
    """Runs of same-sign heading change of at least 30 degrees, e.g. ["left 90°", "right 45°"].

    A run ends when the heading clearly starts changing the other way (a step over 2 degrees); the
    run then restarts, so slow drift back and forth on a straight stretch never adds up to a turn.
    """
    events: list[str] = []
    acc = 0.0
    for d in dyaw_rad:
        d = float(d)
        if acc == 0.0 or math.copysign(1.0, d) == math.copysign(1.0, acc) or abs(d) < WIGGLE_RAD:
            acc += d
            continue
        if abs(acc) >= TURN_MIN_RAD:
            events.append(_turn_name(acc))
        acc = d
    if abs(acc) >= TURN_MIN_RAD:
        events.append(_turn_name(acc))
    return events


def _turn_name(angle_rad: float) -> str:
    side = "left" if angle_rad > 0 else "right"  # yaw counter-clockwise = left (x forward, y left)
    return f"{side} {round(math.degrees(abs(angle_rad)) / 5) * 5:.0f}°"


def meta_html(segment_id: str, meta: dict[str, Any], segment: dict[str, Any]) -> str:
    """The metadata panel of a task."""
    x, y = meta["stop_xy_m"]
    side = "left" if y >= 0 else "right"
    rows = [
        ("distance", f"{meta['distance_m']:.1f} m travelled"),
        ("turns", ", ".join(meta["turns"]) or "none (straight)"),
        ("net heading", f"{meta['net_turn_deg']:+.0f}° (positive = left)"),
        ("stop", f"{x:.1f} m ahead, {abs(y):.1f} m {side} of the start"),
        ("frames", f"{meta['frames']} (source {segment.get('source') or '?'})"),
        ("cut", f"{segment.get('method') or '?'}: {segment.get('reason') or ''}"),
    ]
    cells = "".join(f"<tr><td><b>{html.escape(k)}</b></td><td>{html.escape(v)}</td></tr>" for k, v in rows)
    return f'<div class="lcvn-meta"><table>{cells}</table></div>'


def _qa_text(style: str, info: dict[str, Any] | None) -> str:
    if info is None:
        return f"{style}: no draft row for this style (leave it empty)"
    flags = info.get("qa_flags") or []
    parts = [f"QA flags: {', '.join(flags) if flags else 'none'}"]
    if info["status"] == "failed":
        parts.append("drafting failed: write the instruction and choose 'edited', or 'reject'")
    elif info["status"] in VERIFIED_STATUSES:
        who = f" by {info['reviewer']}" if info.get("reviewer") else ""
        parts.append(f"already verified ({info['status']}{who}): change only if wrong")
    return " | ".join(parts)


def frame_indices(n: int, max_frames: int) -> list[int]:
    """Evenly spaced frame indices, first and last included."""
    if n <= max_frames:
        return list(range(n))
    return sorted({int(v) for v in np.rint(np.linspace(0, n - 1, max_frames))})


def style_info(row: dict[str, Any]) -> dict[str, Any]:
    """What a task stores per style (the state it was reviewed against)."""
    return {
        "draft": machine_draft(row),
        "text": row.get("text") or "",
        "status": row.get("status") or "draft",
        "inputs_hash": row.get("inputs_hash") or "",
        "producer": row.get("producer") or "",
        "model_id": row.get("model_id") or "",
        "prompt_hash": row.get("prompt_hash") or "",
        "qa_flags": list(row.get("qa_flags") or []),
        "reviewer": row.get("reviewer") or "",
    }


def build_prediction(styles: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The prediction that pre-fills the form: current text per style and, for styles already
    verified, their verdict (so a reviewer only confirms them)."""
    result: list[dict[str, Any]] = []
    versions: list[str] = []
    for style in STYLES:
        info = styles.get(style)
        if info is None:
            continue
        if info["text"]:
            result.append(
                {
                    "from_name": f"text_{style}",
                    "to_name": f"qa_{style}",
                    "type": "textarea",
                    "value": {"text": [info["text"]]},
                }
            )
        verdict = STATUS_VERDICT.get(info["status"])
        if verdict:
            result.append(
                {
                    "from_name": f"verdict_{style}",
                    "to_name": f"qa_{style}",
                    "type": "choices",
                    "value": {"choices": [verdict]},
                }
            )
        version = "/".join(p for p in (info["producer"], info["model_id"]) if p)
        if version and version not in versions:
            versions.append(version)
    return {"model_version": "+".join(versions) or "unknown", "result": result}


def build_task(
    segment_id: str,
    rows: dict[str, dict[str, Any]],
    segment: dict[str, Any],
    frames_jpeg: list[bytes],
    xy_m: np.ndarray,
    yaw_rad: np.ndarray,
    *,
    rel_dir: str,
    url_base: str = LOCAL_FILES_URL,
    max_frames: int = 16,
) -> ReviewTask:
    """One task for one segment. ``frames_jpeg``/``xy_m``/``yaw_rad`` are the segment's own frames and
    poses; ``rel_dir`` is the segment's frame folder relative to the document root."""
    styles = {s: style_info(r) for s, r in rows.items()}
    key = review_key(segment_id, styles)
    start = int(segment.get("start") or 0)
    picked = frame_indices(len(frames_jpeg), max_frames)
    files = [(f"{rel_dir}/{start + i:05d}.jpg", frames_jpeg[i]) for i in picked]
    urls = [url_base + urllib.parse.quote(rel, safe="/") for rel, _ in files]
    meta = segment_metadata(xy_m, yaw_rad)
    data: dict[str, Any] = {
        "segment_id": segment_id,
        "frames": urls,
        "meta_html": meta_html(segment_id, meta, segment),
        **{f"qa_{s}": _qa_text(s, styles.get(s)) for s in STYLES},
        "lcvn_key": key,
        "lcvn": {
            "config": LABEL_CONFIG_VERSION,
            "segment_id": segment_id,
            "key": key,
            "metadata": meta,
            "frame_indices": [start + i for i in picked],
            "styles": styles,
        },
    }
    return ReviewTask(segment_id, key, data, build_prediction(styles), files)


@dataclass
class BuiltTasks:
    tasks: list[ReviewTask]
    skipped: list[str]  # "segment_id: why", for every segment that needed review but got no task
    not_needed: int  # segments whose every style is already verified or rejected


def rows_by_segment(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, Any]]]:
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for row in rows:
        out.setdefault(row["segment_id"], {})[row["style"]] = row
    return out


def build_tasks(
    instructions: pa.Table,
    segments: pa.Table,
    store_dir: str | Path,
    *,
    project_title: str,
    config: TaskBuildConfig = TaskBuildConfig(),
    url_base: str = LOCAL_FILES_URL,
) -> BuiltTasks:
    """Tasks for every segment with a style still to review (status draft or failed).

    Trajectories are read one part file at a time, so memory holds one recording's frames at most.
    """
    grouped = rows_by_segment(instructions.to_pylist())
    wanted = {s: r for s, r in grouped.items() if any(row["status"] in NEEDS_REVIEW for row in r.values())}
    seg_rows = {r["segment_id"]: r for r in segments.to_pylist() if r["segment_id"] in wanted}
    skipped = [
        f"{s}: not in the segments table (rebuild segments or drop its rows)"
        for s in wanted
        if s not in seg_rows
    ]
    by_traj: dict[str, list[str]] = {}
    for sid, seg in seg_rows.items():
        by_traj.setdefault(seg["traj_id"], []).append(sid)
    base = f"{config.frames_subdir}/{slug(project_title)}"
    tasks: dict[str, ReviewTask] = {}
    for part in table_files(store_dir):
        table = read_table(part, "trajectories", columns=["traj_id", "x_m", "y_m", "yaw_rad", "frames_jpeg"])
        for traj in table.to_pylist():
            for sid in by_traj.pop(traj["traj_id"], []):
                seg = seg_rows[sid]
                start, stop = int(seg["start"]), int(seg["stop"])
                n = len(traj["frames_jpeg"])
                if not (0 <= start < stop <= n):
                    skipped.append(
                        f"{sid}: frames [{start}, {stop}) outside trajectory {traj['traj_id']} "
                        f"with {n} frames (re-run segment)"
                    )
                    continue
                xy = np.stack([traj["x_m"][start:stop], traj["y_m"][start:stop]], axis=1)
                tasks[sid] = build_task(
                    sid,
                    wanted[sid],
                    seg,
                    list(traj["frames_jpeg"][start:stop]),
                    xy,
                    np.asarray(traj["yaw_rad"][start:stop]),
                    rel_dir=f"{base}/{slug(sid)}",
                    url_base=url_base,
                    max_frames=config.max_frames,
                )
    for traj_id, sids in by_traj.items():
        skipped += [f"{sid}: trajectory {traj_id} not in {store_dir} (run ingest for it)" for sid in sids]
    ordered = [tasks[s] for s in wanted if s in tasks]
    return BuiltTasks(ordered, skipped, not_needed=len(grouped) - len(wanted))


def write_frames(root: str | Path, tasks: Iterable[ReviewTask]) -> int:
    """Write the frame files of ``tasks`` under ``root``; a file with the same bytes is left alone.
    Returns the number of files written."""
    from lcvn_bench.tables import atomic_write_bytes

    root = Path(root)
    written = 0
    for task in tasks:
        for rel, data in task.frames:
            path = root / rel
            if path.is_file() and path.stat().st_size == len(data) and path.read_bytes() == data:
                continue
            atomic_write_bytes(path, data)
            written += 1
    return written
