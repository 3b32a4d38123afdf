"""Ground-truth manifests: one episode per (trajectory, instruction style) of a split.

A manifest is a JSON object (hashed by the SHA-256 of its canonical JSON) holding start-frame poses,
GT agent-frame actions, the per-source mean step s̄ used for success, the excluded trajectories with
reasons, and the trajectory ids of the other splits (so a prediction for an id of another split can be
named as such). GT frames are kept as the original JPEG bytes in a Parquet sidecar next to the JSON
(``<name>.frames.parquet``); the JSON stores each trajectory's frame digest, so the sidecar is covered
by the manifest hash. A private test manifest is therefore self-contained.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from lcvn_bench import geometry
from lcvn_bench.errors import StoreError, UsageError
from lcvn_bench.hashing import canonical_json_chunks, sha256_bytes, sha256_json_in_pieces
from lcvn_bench.records import SPLITS, BenchmarkTrajectory
from lcvn_bench.scoring.protocol import DEFAULT_PROTOCOL, load_protocol
from lcvn_bench.tables import atomic_write_bytes

MANIFEST_FORMAT = "lcvn-bench/manifest"
MANIFEST_VERSION = 2  # written under lcvn-v2; version 1 (lcvn-v1) manifests stay readable
MANIFEST_VERSIONS = {1: "lcvn-v1", 2: "lcvn-v2"}
#: What a trajectory of a manifest is scored on (v2). The blind test split has both kinds; every
#: other split is "both".
TRACKS = ("both", "navigation", "imagination")
_PRIVATE_KEYS = ("_frames", "_frames_path", "_frames_cache", "_verified_sha256", "_gt_actions")


def _frames_digest(frames: list[bytes]) -> str:
    return sha256_bytes("".join(sha256_bytes(f) for f in frames).encode())


def stale_frames(frames: list[bytes]) -> list[int]:
    """Indices t >= 1 whose GT frame, as scored (RGB, 256x256 bicubic), equals frame t-1.

    A camera slower than the 4 Hz sampling repeats its last image; such a frame shows the scene at an
    earlier pose than the one it is labelled with, and copying the previous frame matches it exactly.
    Identical bytes are stale without decoding; otherwise the decoded frames are compared.
    """
    from lcvn_bench.scoring.images import gt_frame_u8

    out: list[int] = []
    prev_bytes: bytes | None = None
    prev_img: np.ndarray | None = None
    for t, f in enumerate(frames):
        if not f:  # no frame stored (a navigation-only manifest): nothing to compare
            prev_bytes, prev_img = None, None
            continue
        if t and f == prev_bytes:
            out.append(t)
            continue
        try:
            img: np.ndarray | None = gt_frame_u8(f)
        except Exception:  # any undecodable frame: reported when it is scored
            img = None
        if t and img is not None and prev_img is not None and np.array_equal(img, prev_img):
            out.append(t)
        prev_bytes, prev_img = f, img
    return out


def _exclusion_reason(t: BenchmarkTrajectory, min_path_m: float) -> str | None:
    assert t.xy_m is not None and t.yaw_rad is not None
    xy = np.asarray(t.xy_m, dtype=np.float64).reshape(-1, 2)
    yaw = np.asarray(t.yaw_rad, dtype=np.float64).reshape(-1)
    if len(xy) != len(yaw):
        return f"position_m has {len(xy)} rows but yaw_rad {len(yaw)}"
    if len(xy) < 2:
        return f"fewer than 2 poses (T={len(xy)})"
    if not (np.isfinite(xy).all() and np.isfinite(yaw).all()):
        return "non-finite pose values"
    if geometry.path_length(xy) <= min_path_m:
        return "zero motion (path length 0)"
    if not any((t.instructions or {}).get(s) for s in load_protocol().styles):
        return "no instruction in any style"
    return None


def build_manifest(
    trajectories: Iterable[BenchmarkTrajectory],
    split: str,
    dataset: str = "",
    *,
    other_split_ids: Mapping[str, Iterable[str]] | None = None,
    keep_frames: bool = True,
    synthetic: bool = False,
    protocol: str = DEFAULT_PROTOCOL,
    tracks: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Build the GT manifest of ``split`` from its published trajectories (world-frame poses).

    ``other_split_ids`` maps other split names to their trajectory ids. ``keep_frames`` keeps the
    JPEG frames (needed to score imagination) in memory until ``write_manifest`` stores them.
    ``protocol`` names the protocol the manifest is scored under; under lcvn-v2 each trajectory
    also records its stale GT frames and its ``track`` (``tracks`` maps trajectory id to one of
    ``TRACKS``; default "both", the blind test split sets the others).
    """
    proto = load_protocol(protocol)
    v2 = proto.manifest_version >= 2
    tracks = dict(tracks or {})
    bad = sorted({v for v in tracks.values() if v not in TRACKS})
    if bad:
        raise UsageError(f"unknown track(s) {bad}", hint=f"use {', '.join(TRACKS)}")
    styles = proto.styles
    min_path = float(proto.data["episodes"]["exclusions"]["min_path_length_m"])
    trajs: dict[str, dict[str, Any]] = {}
    frames: dict[str, list[bytes]] = {}
    episodes: list[dict[str, Any]] = []
    excluded: list[dict[str, str]] = []
    steps_by_source: dict[str, list[float]] = {}
    nominal: dict[str, float] = {}
    for t in trajectories:
        if not t.id or "#" in t.id or t.id != t.id.strip():
            raise StoreError(f"trajectory id {t.id!r} is not usable as a benchmark id (empty, '#' or spaces)")
        if t.id in trajs or any(e["id"] == t.id for e in excluded):
            raise StoreError(f"trajectory id {t.id!r} appears twice in split {split}")
        if t.split and t.split != split:
            raise StoreError(f"trajectory {t.id} belongs to split {t.split!r}, not {split!r}")
        if not t.has_answers:
            raise UsageError(
                f"split {split!r} is published without answers (trajectory {t.id} has no poses)",
                hint="score against the private ground-truth manifest with --manifest FILE",
            )
        reason = _exclusion_reason(t, min_path)
        if reason is not None:
            excluded.append({"id": t.id, "reason": reason})
            continue
        assert t.xy_m is not None and t.yaw_rad is not None  # has_answers checked above
        xy, yaw = geometry.to_start_frame(t.xy_m, t.yaw_rad)
        actions = geometry.agent_actions(xy, yaw)
        step_m = np.linalg.norm(np.diff(xy, axis=0), axis=1)
        steps_by_source.setdefault(t.source, []).extend(step_m.tolist())
        nominal[t.source] = float(t.step_scale_m)
        present = [s for s in styles if (t.instructions or {}).get(s)]
        trajs[t.id] = {
            "source": t.source,
            "recording_id": t.recording_id,
            "n_frames": len(xy),
            "xy_m": xy.tolist(),
            "yaw_rad": yaw.tolist(),
            "actions": actions.tolist(),
            "mean_step_m": float(step_m.mean()),
            "n_jpeg_frames": len(t.frames_jpeg),
            "frames_sha256": _frames_digest(list(t.frames_jpeg)),
        }
        if v2:
            trajs[t.id]["track"] = tracks.get(t.id, "both")
            trajs[t.id]["stale_frames"] = stale_frames(list(t.frames_jpeg))
        if keep_frames:
            frames[t.id] = list(t.frames_jpeg)
        for s in present:
            episodes.append(
                {"id": f"{t.id}#{s}", "trajectory": t.id, "style": s, "instruction": t.instructions[s]}
            )
    if not episodes:
        raise StoreError(f"split {split!r} has no scorable episode ({len(excluded)} trajectories excluded)")
    episodes.sort(key=lambda e: e["id"])
    others = {
        str(k): sorted(set(v) - set(trajs)) for k, v in sorted((other_split_ids or {}).items()) if k != split
    }
    body: dict[str, Any] = {
        "format": MANIFEST_FORMAT,
        "format_version": proto.manifest_version,
        "protocol": proto.record(),
        "split": split,
        "dataset": dataset,
        "mean_step_m": {s: float(np.mean(v)) for s, v in sorted(steps_by_source.items())},
        "nominal_step_m": dict(sorted(nominal.items())),
        "n_episodes": len(episodes),
        "trajectories": dict(sorted(trajs.items())),
        "episodes": episodes,
        "excluded": sorted(excluded, key=lambda e: e["id"]),
        "other_split_ids": others,
    }
    if synthetic:  # built from the demo world (only then: real manifests keep their hashes)
        body["synthetic"] = True
    body["sha256"] = manifest_sha256(body)
    body["_verified_sha256"] = body["sha256"]
    if keep_frames:
        body["_frames"] = frames
    return body


def manifest_sha256(manifest: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON of the manifest without its own ``sha256`` and private keys."""
    return sha256_json_in_pieces(
        {k: v for k, v in manifest.items() if k != "sha256" and k not in _PRIVATE_KEYS}
    )


def sidecar_path(path: str | Path) -> Path:
    p = Path(path)
    return p.with_name(p.name.removesuffix(".json") + ".frames.parquet")


def write_manifest(
    manifest: Mapping[str, Any],
    path: str | Path,
    *,
    frames: Iterable[tuple[str, Sequence[bytes]]] | None = None,
) -> Path:
    """Write the manifest JSON (and its frames sidecar when frames are held) atomically.

    ``frames``: (trajectory id, JPEG frames) in id order, streamed into the sidecar for a manifest
    built with ``keep_frames=False`` (a split's frames need not fit in memory).
    """
    path = Path(path)
    body = {k: v for k, v in manifest.items() if k not in _PRIVATE_KEYS}
    held = manifest.get("_frames")
    if held is None and manifest.get("_frames_path"):
        held = {tid: gt_jpeg_frames(manifest, tid) for tid in manifest["trajectories"]}
    if held:
        frames = ((i, held[i]) for i in sorted(held))
    if frames is not None:
        write_frames_sidecar(sidecar_path(path), frames)
    chunks = chain(canonical_json_chunks(body), ["\n"])  # the text of canonical_json(body), in pieces
    atomic_write_bytes(path, (c.encode("utf-8") for c in chunks))
    return path


def write_frames_sidecar(side: Path, frames: Iterable[tuple[str, Sequence[bytes]]]) -> None:
    """The frames sidecar, 16 trajectories per row group, written as they come."""
    schema = pa.schema([("trajectory_id", pa.string()), ("frames", pa.list_(pa.binary()))])
    side.parent.mkdir(parents=True, exist_ok=True)
    tmp = side.with_name(side.name + ".tmp")
    with pq.ParquetWriter(tmp, schema) as writer:
        ids: list[str] = []
        group: list[Sequence[bytes]] = []
        for tid, fr in frames:
            ids.append(tid)
            group.append(list(fr))
            if len(ids) == 16:
                writer.write_table(pa.table({"trajectory_id": ids, "frames": group}, schema=schema))
                ids, group = [], []
        if ids:
            writer.write_table(pa.table({"trajectory_id": ids, "frames": group}, schema=schema))
    tmp.replace(side)


def validate_manifest(m: Mapping[str, Any], source: str = "manifest") -> None:
    """Structure and hash checks; raises StoreError naming what is wrong."""
    version = m.get("format_version")
    if m.get("format") != MANIFEST_FORMAT or version not in MANIFEST_VERSIONS:
        raise StoreError(f"{source}: not an lcvn-bench manifest (versions {sorted(MANIFEST_VERSIONS)})")
    for key in ("split", "protocol", "mean_step_m", "trajectories", "episodes", "excluded", "sha256"):
        if key not in m:
            raise StoreError(f"{source}: manifest lacks '{key}'")
    # Hashing a large manifest costs ~1 s: a dict built or loaded here carries its verified hash.
    if m.get("_verified_sha256") != m["sha256"] and m["sha256"] != manifest_sha256(m):
        raise StoreError(
            f"{source}: manifest SHA-256 does not match its content (edited or corrupt)",
            hint="rebuild it with `lcvn-bench manifest`",
        )
    proto = load_protocol(m["protocol"]["name"])
    if proto.sha256 != m["protocol"]["sha256"]:
        raise StoreError(f"{source}: built with a different {proto.name} protocol file")
    if proto.manifest_version != version:
        raise StoreError(f"{source}: manifest version {version} does not belong to protocol {proto.name}")
    trajs = m["trajectories"]
    for e in m["episodes"]:
        if e["trajectory"] not in trajs or e["id"] != f"{e['trajectory']}#{e['style']}":
            raise StoreError(f"{source}: episode {e.get('id')!r} does not match its trajectory")
        if trajs[e["trajectory"]]["source"] not in m["mean_step_m"]:
            raise StoreError(f"{source}: no mean step for source of {e['id']}")
    if version >= 2:
        for tid, tr in trajs.items():
            if tr.get("track") not in TRACKS or not isinstance(tr.get("stale_frames"), list):
                raise StoreError(f"{source}: trajectory {tid!r} lacks a valid track / stale_frames")


def track_of(manifest: Mapping[str, Any], trajectory_id: str) -> str:
    """The track a trajectory is scored on ("both" in v1 manifests)."""
    return str(manifest["trajectories"][trajectory_id].get("track", "both"))


def stale_of(manifest: Mapping[str, Any], trajectory_id: str) -> frozenset[int]:
    """The stale GT frame indices of a trajectory (none in v1 manifests)."""
    return frozenset(int(t) for t in manifest["trajectories"][trajectory_id].get("stale_frames", ()))


def load_manifest(path: str | Path) -> dict[str, Any]:
    """Read and validate a manifest written by ``write_manifest``."""
    path = Path(path)
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise UsageError(f"manifest {path} does not exist") from exc
    except (OSError, ValueError) as exc:  # ValueError: undecodable, invalid JSON, a NUL in the path
        raise StoreError(f"{path}: not a readable manifest JSON ({exc})") from exc
    if not isinstance(m, dict):
        raise StoreError(f"{path}: not a manifest object")
    validate_manifest(m, str(path))
    m["_verified_sha256"] = m["sha256"]
    side = sidecar_path(path)
    if side.is_file():
        m["_frames_path"] = str(side)
    return m


def gt_actions(manifest: Mapping[str, Any], trajectory_id: str) -> np.ndarray:
    """GT agent-frame actions (T-1, 3) of one trajectory (arrays cached on the manifest dict)."""
    cache = manifest.get("_gt_actions")
    if cache is None:
        cache = {}
        manifest["_gt_actions"] = cache  # type: ignore[index]
    a = cache.get(trajectory_id)
    if a is None:
        a = np.asarray(manifest["trajectories"][trajectory_id]["actions"], dtype=np.float64).reshape(-1, 3)
        cache[trajectory_id] = a
    return a


def episode_ids(manifest: Mapping[str, Any]) -> list[str]:
    """All episode ids of the manifest, sorted."""
    return [e["id"] for e in manifest["episodes"]]


@dataclass(frozen=True)
class ManifestEpisode:
    """One GT episode as a baseline sees it (start-frame poses and actions, start frame JPEG)."""

    id: str
    trajectory_id: str
    source: str
    style: str
    instruction: str
    xy_m: np.ndarray  # (T, 2) start frame
    yaw_rad: np.ndarray  # (T,)
    actions: np.ndarray  # (T-1, 3) agent frame
    mean_step_m: float  # s̄ of the source
    start_frame_jpeg: bytes | None

    @property
    def n_frames(self) -> int:
        return len(self.xy_m)


def manifest_episodes(manifest: Mapping[str, Any], *, with_frames: bool = True) -> Iterator[ManifestEpisode]:
    """Iterate the manifest's GT episodes in id order."""
    for e in manifest["episodes"]:
        tr = manifest["trajectories"][e["trajectory"]]
        start = None
        if with_frames and has_frames(manifest):
            fr = gt_jpeg_frames(manifest, e["trajectory"])
            start = fr[0] if fr else None
        yield ManifestEpisode(
            id=e["id"],
            trajectory_id=e["trajectory"],
            source=tr["source"],
            style=e["style"],
            instruction=e["instruction"],
            xy_m=np.asarray(tr["xy_m"], dtype=np.float64).reshape(-1, 2),
            yaw_rad=np.asarray(tr["yaw_rad"], dtype=np.float64),
            actions=np.asarray(tr["actions"], dtype=np.float64).reshape(-1, 3),
            mean_step_m=float(manifest["mean_step_m"][tr["source"]]),
            start_frame_jpeg=start,
        )


def has_frames(manifest: Mapping[str, Any]) -> bool:
    return bool(manifest.get("_frames")) or bool(manifest.get("_frames_path"))


def gt_jpeg_frames(manifest: Mapping[str, Any], trajectory_id: str) -> list[bytes]:
    """The GT JPEG frames of one trajectory, verified against the manifest's digest."""
    held = manifest.get("_frames")
    if held is not None:
        frames = list(held.get(trajectory_id, []))
    else:
        side = manifest.get("_frames_path")
        if not side:
            raise UsageError(
                "the manifest has no GT frames (frames sidecar missing)",
                hint="keep <manifest>.frames.parquet next to the manifest JSON",
            )
        cache = manifest.get("_frames_cache")
        if cache is None:
            table = pq.read_table(side)
            cache = dict(
                zip(
                    table.column("trajectory_id").to_pylist(), table.column("frames").to_pylist(), strict=True
                )
            )
            manifest["_frames_cache"] = cache  # type: ignore[index]
        frames = list(cache.get(trajectory_id, []))
    if _frames_digest(frames) != manifest["trajectories"][trajectory_id]["frames_sha256"]:
        raise StoreError(f"GT frames of {trajectory_id} do not match the manifest digest (sidecar corrupt)")
    return frames


# --------------------------------------------------------------------------------------------------
# Reading a dataset directory


def _rows_to_trajectories(table: pa.Table) -> Iterator[BenchmarkTrajectory]:
    cols = set(table.column_names)
    for row in table.to_pylist():
        frames = [f["bytes"] if isinstance(f, dict) else f for f in (row.get("frames") or [])]
        pos = row.get("position_m")
        yaw = row.get("yaw_rad")
        yield BenchmarkTrajectory(
            id=row["id"],
            source=row["source"],
            recording_id=row.get("recording_id") or "",
            split=row.get("split") or "",
            xy_m=None if pos is None else np.asarray(pos, dtype=np.float64).reshape(-1, 2),
            yaw_rad=None if yaw is None else np.asarray(yaw, dtype=np.float64),
            frames_jpeg=[b for b in frames if b is not None],
            step_scale_m=float(row.get("step_scale_m") or 0.0),
            instructions={k: v for k, v in (row.get("instructions") or {}).items() if v},
            instruction_status={k: v for k, v in (row.get("instruction_status") or {}).items() if v}
            if "instruction_status" in cols
            else {},
            parent_traj_id=row.get("parent_traj_id") or "",
            segment_start=int(row.get("segment_start") or 0),
        )


def _parquet_split_files(dataset_dir: Path, split: str) -> list[Path]:
    return sorted((dataset_dir / "data").glob(f"{split}-*.parquet"))


def _iter_parquet(files: list[Path]) -> Iterator[BenchmarkTrajectory]:
    for f in files:
        try:
            pf = pq.ParquetFile(f)
            for i in range(pf.num_row_groups):
                yield from _rows_to_trajectories(pf.read_row_group(i))
        except (OSError, pa.ArrowInvalid) as exc:
            raise StoreError(f"{f}: not a readable dataset Parquet file ({exc})") from exc
        except KeyError as exc:
            raise StoreError(f"{f}: lacks dataset column {exc}") from exc


def _other_ids_parquet(dataset_dir: Path, split: str) -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for s in SPLITS:
        if s == split:
            continue
        files = _parquet_split_files(dataset_dir, s)
        if files:
            out[s] = [i for f in files for i in pq.read_table(f, columns=["id"]).column("id").to_pylist()]
    return out


def _card_value(d: Path, key: str) -> str | None:
    card = d / "README.md"
    if card.is_file():
        for line in card.read_text(encoding="utf-8", errors="replace").splitlines()[:60]:
            if line.startswith(f"{key}:"):
                return line.split(":", 1)[1].strip().strip("'\"")
    return None


def _dataset_label(d: Path) -> str:
    """The dataset's name as recorded in a manifest: the card's ``pretty_name``, else the folder name.

    Never the path: the same data built in two places must give the same manifest hash.
    """
    return _card_value(d, "pretty_name") or d.resolve().name


def _synthetic(d: Path) -> bool:
    """Whether the card says the dataset is the demo world's synthetic data (front matter)."""
    return _card_value(d, "synthetic") == "true"


def manifest_from_dataset(
    dataset_dir: str | Path, split: str, *, protocol: str = DEFAULT_PROTOCOL, keep_frames: bool = True
) -> dict[str, Any]:
    """Build the manifest of ``split`` from an exported dataset dir or a released LCVN folder tree.

    ``keep_frames=False``: poses and frame digests only (what scoring navigation needs), so memory
    does not hold every frame of the split.

    (a) ``<dir>/data/<split>-*.parquet`` (the project's export, read with pyarrow);
    (b) ``<dir>/<split>/<id>/0..n.jpg + traj_data.pkl`` (LCVN folder release).
    """
    d = Path(dataset_dir)
    if split not in SPLITS:
        raise UsageError(f"unknown split {split!r}", hint=f"use one of {', '.join(SPLITS)}")
    if not d.is_dir():
        raise UsageError(f"dataset directory {d} does not exist")
    files = _parquet_split_files(d, split)
    if files:
        return build_manifest(
            _iter_parquet(files),
            split,
            dataset=_dataset_label(d),
            other_split_ids=_other_ids_parquet(d, split),
            synthetic=_synthetic(d),
            protocol=protocol,
            keep_frames=keep_frames,
        )
    if (d / split).is_dir():
        try:
            from lcvn_bench.lcvn_folder import read_split  # late import: another module of the project
        except ImportError as exc:
            raise UsageError(
                f"{d}/{split} is an LCVN folder split, but this build cannot read that format"
            ) from exc
        others = {
            s: sorted(p.name for p in (d / s).iterdir() if p.is_dir())
            for s in SPLITS
            if s != split and (d / s).is_dir()
        }
        return build_manifest(
            read_split(d, split),
            split,
            dataset=_dataset_label(d),
            other_split_ids=others,
            synthetic=_synthetic(d),
            protocol=protocol,
            keep_frames=keep_frames,
        )
    raise UsageError(
        f"{d} holds no split {split!r}",
        hint=f"expected {d}/data/{split}-*.parquet (dataset export) or {d}/{split}/<id>/ (LCVN folders)",
    )
