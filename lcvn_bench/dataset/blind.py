"""The blind test split (protocol lcvn-v2): two disjoint parts, one per track.

Navigation answers are poses; imagination answers are future frames. A single public test split
cannot serve both: one-step imagination and rollouts need GT actions (which are the navigation
answers) and T. So the test recordings are divided, a whole recording at a time, into

- the **navigation part** (track ``navigation``): start frame and instructions public; frames,
  poses and T private. Scored for navigation only.
- the **imagination part** (track ``imagination``): the context frames 0..k_max-1 (k_max = 4), the
  poses, the actions and T public; frames k_max..T-1 private. Scored for rollouts only (one-step
  needs GT frames as context, which would publish its own targets), never for navigation: its
  actions are public.

No recording is in both parts, so what one part publishes answers nothing of the other. Nothing
published orders or places a test trajectory in its recording: its id is an opaque ``public_ids``
name (the segment ids ``<parent>_s<k>`` number the segments), rows are in that id's order, and
``segment_start`` is null; the split stage leaves gap segments between published ones
(``splits.blind_gaps``), so no public frame is a neighbour of a private one. The split
stage decides the parts (``assign_tracks``) and writes ``05_splits/test_tracks.json``; the export
publishes each part in its form (``public_row`` / ``public_trajectory``), writes the public
``test_tracks.json`` next to the data, and builds the private manifest with the tracks.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import StoreError
from lcvn_bench.hashing import seeded_unit, sha256_bytes
from lcvn_bench.tables import atomic_write_bytes

TRACKS_FILE = "test_tracks.json"
TRACKS_FORMAT = "lcvn-bench/test-tracks"
BLIND_SPLIT = "test"
#: The private record of which segment each public test id names (in the private folder only).
IDS_FILE = "test_ids.json"
IDS_FORMAT = "lcvn-bench/test-ids"


def _blind_config() -> tuple[float, int]:
    from lcvn_bench.scoring.protocol import load_protocol

    p = load_protocol()
    frac = float(p.data.get("blind_test", {}).get("imagination_fraction", 0.0))
    k_max = int(p.limits["context_frames_range"][1])
    return frac, k_max


def assign_tracks(
    items: Iterable[Any], assignment: Mapping[str, str], seed: int = 0, fraction: float | None = None
) -> dict[str, str]:
    """Trajectory id -> track for the trajectories of the test split.

    Whole recordings go to the imagination part, in seeded order, until it holds ``fraction`` of the
    test trajectories (the protocol's ``blind_test.imagination_fraction``). Recordings of sources
    with several test recordings are taken first, so the navigation part keeps every source where
    the recordings allow it. With two or more test recordings each part gets at least one.
    """
    if fraction is None:
        fraction, _ = _blind_config()
    by_rec: dict[str, list[Any]] = defaultdict(list)
    for it in items:
        if assignment.get(it.id) == BLIND_SPLIT:
            by_rec[it.recording_id].append(it)
    if not by_rec:
        return {}
    recs_of_source: dict[str, int] = defaultdict(int)
    for its in by_rec.values():
        recs_of_source[its[0].source] += 1
    order = sorted(
        by_rec,
        key=lambda r: (recs_of_source[by_rec[r][0].source] < 2, seeded_unit(f"tracks/{r}", seed), r),
    )
    total = sum(len(v) for v in by_rec.values())
    imag: set[str] = set()
    n_imag = 0
    taken_from: dict[str, int] = defaultdict(int)
    for rec in order:
        if len(by_rec) - len(imag) <= 1 or (imag and n_imag >= fraction * total):
            break
        src = by_rec[rec][0].source
        if (
            imag
            and recs_of_source[src] - taken_from[src] <= 1
            and any(recs_of_source[s] - taken_from[s] > 1 for s in recs_of_source)
        ):
            continue  # keep the last recording of this source in the navigation part
        imag.add(rec)
        taken_from[src] += 1
        n_imag += len(by_rec[rec])
    return {
        it.id: ("imagination" if rec in imag else "navigation") for rec, its in by_rec.items() for it in its
    }


def write_tracks(tracks: Mapping[str, str], out_dir: str | Path) -> Path:
    """The split stage's record of the parts (``05_splits/test_tracks.json``)."""
    p = Path(out_dir) / TRACKS_FILE
    _, k_max = _blind_config()
    body = {
        "format": TRACKS_FORMAT,
        "split": BLIND_SPLIT,
        "context_frames": k_max,
        "navigation": sorted(i for i, t in tracks.items() if t == "navigation"),
        "imagination": sorted(i for i, t in tracks.items() if t == "imagination"),
    }
    atomic_write_bytes(p, (json.dumps(body, indent=1, sort_keys=True) + "\n").encode())
    return p


def read_tracks(splits_dir: str | Path) -> dict[str, str]:
    """Trajectory id -> track from a tracks file (``{}`` when absent: no imagination part, as in
    builds made before lcvn-v2)."""
    p = Path(splits_dir) / TRACKS_FILE
    if not p.is_file():
        return {}
    try:
        body = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StoreError(f"{p}: not a readable tracks file ({exc})") from exc
    if not isinstance(body, dict) or body.get("format") != TRACKS_FORMAT:
        raise StoreError(f"{p}: not a {TRACKS_FORMAT} file")
    out = {str(i): "navigation" for i in body.get("navigation", [])}
    for i in body.get("imagination", []):
        if out.setdefault(str(i), "imagination") != "imagination":
            raise StoreError(f"{p}: trajectory {i!r} is in both parts")
    return out


def track_of(tracks: Mapping[str, str], split: str, traj_id: str) -> str:
    if split != BLIND_SPLIT:
        return "both"
    return tracks.get(traj_id, "navigation")


def manifest_tracks(tracks: Mapping[str, str], kept_by_split: Mapping[str, Iterable[str]]) -> dict[str, str]:
    """The track of every published test trajectory, for its private manifest: a build without a
    tracks file publishes the whole test split in the navigation form, so it is all navigation."""
    return {i: track_of(tracks, BLIND_SPLIT, i) for i in kept_by_split.get(BLIND_SPLIT, ())}


def public_ids(segments: Iterable[tuple[str, str, Any, Any]]) -> dict[str, str]:
    """Segment id -> public id of the blind test split's trajectories.

    ``segments``: (segment id, source, positions, headings) of every test trajectory, with its
    private poses. A public id is ``<source>_test_<16 hex>``, the hex a SHA-256 keyed by a digest of
    all the split's private poses: the same data gives the same ids (reproducible builds), and
    without the private poses no one can tell which segment (and so which place in its recording) an
    id names, as one could from ``<parent>_s<k>`` or from an unkeyed hash of it.
    """
    segs = sorted(segments, key=lambda x: x[0])
    key = sha256_bytes(
        b"".join(
            sid.encode()
            + b"\0"
            + np.ascontiguousarray(xy, dtype="<f8").tobytes()
            + np.ascontiguousarray(yaw, dtype="<f8").tobytes()
            for sid, _, xy, yaw in segs
        )
    )
    out = {sid: f"{src}_test_{sha256_bytes((key + sid).encode())[:16]}" for sid, src, _, _ in segs}
    if len(set(out.values())) != len(out):  # 64-bit names: practically never
        raise StoreError("two test trajectories got the same public id; re-run the split stage")
    return out


def write_public_ids(ids: Mapping[str, str], private_dir: str | Path) -> Path:
    """``<private>/test_ids.json``: public id -> segment id (what the organisers trace entries by)."""
    p = Path(private_dir) / IDS_FILE
    body = {"format": IDS_FORMAT, "ids": {pub: sid for sid, pub in sorted(ids.items(), key=lambda x: x[1])}}
    atomic_write_bytes(p, (json.dumps(body, indent=1, sort_keys=True) + "\n").encode())
    return p


def public_row(row: Any, split: str, with_answers: bool, tracks: Mapping[str, str]) -> dict[str, Any]:
    """The published dataset row of ``row``: its imagination-part form when it is in that part.
    A withheld split's row never says where it starts in its parent (``segment_start`` null)."""
    from lcvn_bench.dataset.rows import to_dataset_row

    if with_answers or track_of(tracks, split, row.traj.id) != "imagination":
        return to_dataset_row(row, with_answers=with_answers)
    _, k_max = _blind_config()
    out = to_dataset_row(row, with_answers=True)
    out["frames"] = out["frames"][:k_max]  # the context; frames k_max.. are the private targets
    out["segment_start"] = None
    return out


def public_trajectory(t: Any) -> Any:
    """The published form, in the LCVN folders, of a trajectory whose answers are withheld: start
    frame, no poses. The imagination part has this form there too: the LCVN folder format ties
    every pose to a frame, so its context frames and poses are published in the Parquet dataset
    (with ``test_tracks.json``) only."""
    t.frames_jpeg = t.frames_jpeg[:1]
    t.xy_m = None
    t.yaw_rad = None
    return t


def write_public_tracks(dataset_dir: str | Path, tracks: Mapping[str, str], kept: Iterable[str]) -> None:
    """``<dataset>/test_tracks.json``: which published test trajectory is in which part."""
    kept_set = set(kept)
    write_tracks({i: t for i, t in tracks.items() if i in kept_set}, dataset_dir)


# --------------------------------------------------------------------------------------------------
# What a submitter reads


@dataclass(frozen=True)
class ImaginationInput:
    """A trajectory of the imagination part as published: what a rollout may use."""

    trajectory_id: str
    episode_ids: tuple[str, ...]
    n_frames: int  # T (public for this part)
    context_jpeg: tuple[bytes, ...]  # frames 0..k_max-1
    actions: np.ndarray  # (T-1, 3) agent-frame GT actions


def imagination_inputs(dataset_dir: str | Path) -> list[ImaginationInput]:
    """The imagination part of a published test split, read from the public files only."""
    from lcvn_bench import geometry
    from lcvn_bench.dataset.rows import iter_export_rows
    from lcvn_bench.records import STYLES

    tracks = read_tracks(dataset_dir)  # the dataset's public copy of the tracks file
    out = []
    for r in iter_export_rows(dataset_dir, BLIND_SPLIT):
        if tracks.get(r["id"]) != "imagination":
            continue
        if r["position_m"] is None or r["yaw_rad"] is None:
            raise StoreError(f"{dataset_dir}: imagination-part trajectory {r['id']} has no public poses")
        xy, yaw = geometry.to_start_frame(
            np.asarray(r["position_m"], dtype=np.float64).reshape(-1, 2),
            np.asarray(r["yaw_rad"], dtype=np.float64),
        )
        texts = r["instructions"] or {}
        out.append(
            ImaginationInput(
                trajectory_id=r["id"],
                episode_ids=tuple(f"{r['id']}#{s}" for s in STYLES if texts.get(s)),
                n_frames=len(xy),
                context_jpeg=tuple(f["bytes"] for f in r["frames"]),
                actions=geometry.agent_actions(xy, yaw),
            )
        )
    return sorted(out, key=lambda x: x.trajectory_id)


__all__ = [
    "IDS_FILE",
    "TRACKS_FILE",
    "ImaginationInput",
    "assign_tracks",
    "imagination_inputs",
    "manifest_tracks",
    "public_ids",
    "public_row",
    "public_trajectory",
    "read_tracks",
    "write_public_ids",
    "write_public_tracks",
    "write_tracks",
]
