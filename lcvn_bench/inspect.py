"""``lcvn-bench inspect``: what ``rosbag info`` would tell, for every raw format the benchmark reads.

For a ROS1 bag, a ROS2 bag (directory with ``metadata.yaml``, or the ``.db3`` / ``.mcap`` file), a
ReCon HDF5 file or a GO Stanford-like frame folder: topics or datasets, types, counts, rates,
duration, time range, size, compression and indexing, and which of the five source layouts it
matches (``sources.registry.match_layout``) with a check of the source's expected topics/datasets
(``sources.specs.SPECS``). A folder that is none of these is a tree: every recording beneath it is
summarised and counted per source. Nothing is deserialised: counts and times come from bag indexes
(ROS1), the sqlite ``messages`` table (ROS2 .db3) or a scan of record headers (ROS2 .mcap).
"""

from __future__ import annotations

import errno
import os
import re
import sqlite3
from collections import Counter
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import LcvnError, SourceError, UsageError
from lcvn_bench.sources.specs import (
    RECON_IMAGES,
    RECON_POSITION,
    RECON_YAW,
    SPECS,
    TRAJ_PICKLE,
)

BAG_SUFFIXES = (".bag", ".db3", ".mcap")
HDF5_SUFFIXES = (".hdf5", ".h5")


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None
    rate_hz: float | None = None  # 1 / median interval (robust to gaps)
    mean_rate_hz: float | None = None  # (count - 1) / (last - first)
    max_gap_s: float | None = None  # longest interval between two messages


@dataclass
class DatasetInfo:
    name: str
    shape: list[int]
    dtype: str
    compression: str | None = None
    chunks: list[int] | None = None


@dataclass
class RecordingInfo:
    """One recording. ``kind``: ros1, ros2 (dir), ros2-db3, ros2-mcap, hdf5, frames."""

    path: str
    kind: str
    size_bytes: int
    layout: str | None = None  # matched source, or None
    layout_reason: str = ""
    start_ns: int | None = None
    end_ns: int | None = None
    duration_s: float | None = None
    message_count: int = 0  # bags: messages; hdf5/frames: rows / frames
    topics: list[TopicInfo] = field(default_factory=list)
    datasets: list[DatasetInfo] = field(default_factory=list)
    groups: list[str] = field(default_factory=list)
    pickle_keys: dict[str, str] = field(default_factory=dict)  # key -> "float64 (T, 2)" / type name
    frames: int = 0
    format: str = ""  # e.g. "ROS1 bag v2.0", "rosbag2 v8, storage sqlite3"
    compression: str = "none"
    indexed: bool | None = None
    chunks: int | None = None
    checks: list[str] = field(default_factory=list)  # what matched the source spec
    problems: list[str] = field(default_factory=list)  # what does not (the recording is still readable)
    error: str | None = None  # set instead of the above when the recording cannot be read (tree mode)


@dataclass
class SourceTotals:
    recordings: int = 0
    unreadable: int = 0
    messages: int = 0  # bag messages, or HDF5 rows / frames
    duration_s: float = 0.0
    size_bytes: int = 0


@dataclass
class TreeInfo:
    path: str
    recordings: list[RecordingInfo] = field(default_factory=list)
    per_source: dict[str, SourceTotals] = field(default_factory=dict)
    unmatched: list[dict[str, str]] = field(default_factory=list)  # {"path", "reason"}

    @property
    def errors(self) -> int:
        return sum(1 for r in self.recordings if r.error)


@dataclass
class InspectResult:
    recording: RecordingInfo | None = None  # a single recording was inspected
    tree: TreeInfo | None = None  # a folder of recordings was inspected

    def to_dict(self) -> dict[str, Any]:
        if self.recording is not None:
            return {"recording": asdict(self.recording)}
        assert self.tree is not None
        d = asdict(self.tree)
        d["errors"] = self.tree.errors
        return {"tree": d}

    @property
    def exit_code(self) -> int:
        """0, or 4 when some recording under a tree could not be read."""
        return 4 if self.tree is not None and self.tree.errors else 0


# --------------------------------------------------------------------------------------------------
# Helpers


def utc_iso(t_ns: int | None) -> str:
    """``2021-11-09T15:12:03.250000000Z`` for int ns since the epoch."""
    if t_ns is None:
        return "-"
    sec, ns = divmod(int(t_ns), 1_000_000_000)
    return datetime.fromtimestamp(sec, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%S") + f".{ns:09d}Z"


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def _probe_readable(path: Path) -> None:
    """Fail early, with one line, on what no reader can open (permissions, empty files)."""
    try:
        if path.is_dir():
            os.listdir(path)
            return
        with open(path, "rb") as f:
            head = f.read(1)
    except PermissionError as exc:
        raise SourceError(f"{path}: permission denied", hint="check the file's permissions") from exc
    except OSError as exc:
        raise SourceError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    if not head:
        raise SourceError(f"{path}: empty file", hint="the recording was not written; re-copy it")


def _topic_rates(name: str, msgtype: str, stamps: list[int] | np.ndarray) -> TopicInfo:
    t = np.sort(np.asarray(stamps, dtype=np.int64))
    info = TopicInfo(name=name, msgtype=msgtype, count=len(t))
    if len(t):
        info.first_ns, info.last_ns = int(t[0]), int(t[-1])
    if len(t) >= 2:
        dt = np.diff(t)
        med = float(np.median(dt))
        span = float(t[-1] - t[0])
        info.rate_hz = round(1e9 / med, 3) if med > 0 else None
        info.mean_rate_hz = round((len(t) - 1) * 1e9 / span, 3) if span > 0 else None
        info.max_gap_s = round(float(dt.max()) / 1e9, 6)
    return info


def _bag_error(path: Path, exc: BaseException) -> SourceError:
    text = " ".join(str(a) for a in exc.args) or type(exc).__name__
    low = text.lower()
    if isinstance(exc, PermissionError) or getattr(exc, "errno", None) == errno.EACCES:
        return SourceError(f"{path}: permission denied", hint="check the file's permissions")
    if "not indexed" in low:
        return SourceError(
            f"{path}: unindexed bag (the recording was not closed cleanly)",
            hint="run `rosbag reindex` on it (or convert it with rosbags-convert) and inspect again",
        )
    if "empty" in low:
        return SourceError(f"{path}: empty file, not a bag")
    if isinstance(exc, UnicodeDecodeError):
        return SourceError(
            f"{path}: not a bag (no '#ROSBAG' header)", hint="check the file type; it may be misnamed"
        )
    if "magic is invalid" in low or "unrecognized storage" in low or "not a database" in low:
        return SourceError(f"{path}: not a bag ({text})", hint="check the file type; it may be misnamed")
    truncated = (
        "damaged",
        "could not read",
        "not enough",
        "got only",
        "malformed",
        "truncat",
        "header could not",
    )
    if any(w in low for w in truncated):
        return SourceError(
            f"{path}: truncated or damaged bag ({text})",
            hint="re-copy it; a bag cut short loses its index (try `rosbag reindex`)",
        )
    return SourceError(f"{path}: not a readable bag ({text})")


# --------------------------------------------------------------------------------------------------
# Bags


def _ros1_compression(reader: Any) -> str:
    from rosbags.rosbag1 import reader as r1

    by_func = {id(f): name for name, f in r1.decompressors.items()}
    names = sorted({by_func.get(id(c.decompressor), "?") for c in reader.chunks.values()})
    return "+".join(names) if names else "none"


def _inspect_ros1(path: Path, info: RecordingInfo) -> None:
    from rosbags.rosbag1 import Reader, ReaderError

    try:
        with Reader(path) as r:
            info.format = "ROS1 bag v2.0"
            info.indexed = True
            info.chunks = len(r.chunk_infos)
            info.compression = _ros1_compression(r)
            by_topic: dict[str, list[Any]] = {}
            for c in r.connections:
                by_topic.setdefault(c.topic, []).append(c)
            for topic, conns in sorted(by_topic.items()):
                stamps = [ix.time for c in conns for ix in r.indexes.get(c.id, [])]
                info.topics.append(_topic_rates(topic, conns[0].msgtype, stamps))
    except (ReaderError, OSError, ValueError, KeyError) as exc:
        raise _bag_error(path, exc) from None


def _sqlite_stamps(db: Path) -> dict[str, list[int]] | None:
    """Topic -> record stamps straight from a rosbag2 sqlite file (no message data is read)."""
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            rows = con.execute(
                "SELECT topics.name, messages.timestamp FROM messages "
                "JOIN topics ON messages.topic_id = topics.id"
            ).fetchall()
        finally:
            con.close()
    except sqlite3.Error:
        return None
    out: dict[str, list[int]] = {}
    for name, t in rows:
        out.setdefault(name, []).append(int(t))
    return out


def _mcap_compression(storage: Any) -> str:
    parts = [storage, *getattr(storage, "storages", [])]
    names = {getattr(c, "compression", "") or "none" for s in parts for c in getattr(s, "chunks", [])}
    return "+".join(sorted(names)) if names else "none"


def _storage_of(p: Path) -> str:
    suffixes = [s for s in p.suffixes if s != ".zstd"]
    return {".db3": "sqlite3", ".mcap": "mcap"}.get(suffixes[-1] if suffixes else "", "?")


def _ros2_version(path: Path) -> int | None:
    if not path.is_dir():
        return None
    m = re.search(r"^\s*version:\s*(\d+)", (path / "metadata.yaml").read_text(errors="replace"), re.M)
    return int(m.group(1)) if m else None


def _inspect_ros2(path: Path, info: RecordingInfo) -> None:
    from rosbags.rosbag2 import Reader, ReaderError

    try:
        with Reader(path) as r:
            storage = r.storage
            if path.is_dir():
                files = [path / Path(f["path"]).name for f in getattr(storage, "files", []) if "path" in f]
                files = files or sorted(p for p in path.iterdir() if p.suffix in (".db3", ".mcap"))
            else:
                files = [path]
            kinds = sorted({_storage_of(p) for p in files}) or ["?"]
            version = _ros2_version(path)
            info.format = f"rosbag2{f' v{version}' if version else ''}, storage {'+'.join(kinds)}"
            mode, fmt = r.compression_mode, r.compression_format
            if mode:
                info.compression = f"{fmt} ({mode})"
            elif any(p.suffix == ".mcap" for p in files):
                info.compression = _mcap_compression(storage)
            # mcap: summary section present = indexed; rosbags falls back to a scan otherwise
            info.indexed = True
            stamps: dict[str, list[int]] | None = None
            if not mode and files and all(p.suffix == ".db3" for p in files):
                stamps = {}
                for db in files:
                    part = _sqlite_stamps(db)
                    if part is None:
                        stamps = None
                        break
                    for k, v in part.items():
                        stamps.setdefault(k, []).extend(v)
            if stamps is None:
                stamps = {}
                for conn, t, _raw in r.messages():
                    stamps.setdefault(conn.topic, []).append(int(t))
            types: dict[str, str] = {}
            for c in r.connections:
                types.setdefault(c.topic, c.msgtype)
            for topic in sorted(types):
                info.topics.append(_topic_rates(topic, types[topic], stamps.get(topic, [])))
    except (ReaderError, OSError, ValueError, KeyError, sqlite3.Error, AssertionError) as exc:
        raise _bag_error(path, exc) from None
    except Exception as exc:  # rosbags raises bare exceptions on some damaged mcap files
        if type(exc).__module__.startswith(("rosbags", "ruamel")):
            raise _bag_error(path, exc) from None
        raise


def _finish_bag(info: RecordingInfo) -> None:
    info.message_count = sum(t.count for t in info.topics)
    firsts = [t.first_ns for t in info.topics if t.first_ns is not None]
    lasts = [t.last_ns for t in info.topics if t.last_ns is not None]
    if firsts:
        info.start_ns, info.end_ns = min(firsts), max(lasts)
        info.duration_s = round((info.end_ns - info.start_ns) / 1e9, 9)


def _norm(topic: str) -> str:
    return "/" + topic.strip().lstrip("/")


def _check_bag_spec(info: RecordingInfo, source: str) -> None:
    spec = SPECS[source]
    by_name = {_norm(t.name): t for t in info.topics}
    for role, cands, want in (
        ("image", spec.image_topics, spec.image_type),
        ("pose", spec.pose_topics, spec.pose_type),
    ):
        present = [by_name[_norm(c)] for c in cands if _norm(c) in by_name]
        used = next((t for t in present if t.count > 0), None)
        for t in present:
            if t.count == 0:
                info.checks.append(
                    f"{role} topic {t.name} is declared but empty (skipped, as the reference does)"
                )
        if used is None:
            info.problems.append(f"no {role} topic with messages; {source} expects one of {', '.join(cands)}")
            continue
        rate = f", {used.rate_hz:g} Hz" if used.rate_hz else ""
        if used.msgtype != want:
            info.problems.append(f"{role} topic {used.name} has type {used.msgtype}, {source} expects {want}")
        else:
            info.checks.append(f"{role}: {used.name} ({used.msgtype}, {used.count} msgs{rate})")


# --------------------------------------------------------------------------------------------------
# HDF5 and frame folders


def _inspect_hdf5(path: Path, info: RecordingInfo) -> None:
    import h5py

    try:
        is_h5 = h5py.is_hdf5(str(path))
    except OSError:
        is_h5 = False
    if not is_h5:
        raise SourceError(
            f"{path}: not an HDF5 file (no HDF5 signature)", hint="check the file type or re-copy it"
        )
    try:
        with h5py.File(path, "r") as f:
            info.format = f"HDF5 (libver {f.libver[0]})"

            def visit(name: str, obj: Any) -> None:
                if isinstance(obj, h5py.Dataset):
                    info.datasets.append(
                        DatasetInfo(
                            name=name,
                            shape=[int(s) for s in obj.shape],
                            dtype=str(obj.dtype),
                            compression=obj.compression,
                            chunks=list(obj.chunks) if obj.chunks else None,
                        )
                    )
                else:
                    info.groups.append(name)

            f.visititems(visit)
    except OSError as exc:
        raise SourceError(f"{path}: truncated or damaged HDF5 file ({exc})", hint="re-copy it") from None
    comp = sorted({d.compression for d in info.datasets if d.compression})
    info.compression = "+".join(comp) if comp else "none"
    by_name = {d.name: d for d in info.datasets}
    img = by_name.get(RECON_IMAGES)
    info.message_count = img.shape[0] if img and img.shape else 0
    rate = SPECS["recon"].native_rate_hz or 4.0
    if info.message_count:
        info.duration_s = round(info.message_count / rate, 3)


def _check_recon_spec(info: RecordingInfo) -> None:
    by_name = {d.name: d for d in info.datasets}
    rows: dict[str, int] = {}
    for name, ok_shapes in (
        (RECON_IMAGES, "(T,) fixed-length bytes"),
        (RECON_POSITION, "(T,3) float64"),
        (RECON_YAW, "(T,) float64"),
    ):
        d = by_name.get(name)
        if d is None:
            info.problems.append(f"dataset {name} missing; ReCon files hold {name} {ok_shapes}")
            continue
        if not d.shape:
            info.problems.append(f"dataset {name} is a scalar, expected {ok_shapes}")
            continue
        rows[name] = d.shape[0]
        info.checks.append(f"{name}: {d.dtype} {tuple(d.shape)}")
        if name == RECON_IMAGES and not d.dtype.startswith("|S"):
            info.problems.append(
                f"{name} has dtype {d.dtype}, expected fixed-length bytes S<n> (JPEG per row)"
            )
    if len(set(rows.values())) > 1:
        info.problems.append(f"row counts differ: {rows}")
    info.checks.append("no timestamps: rows are ~4 Hz (duration = rows / 4)")


def _inspect_frames(path: Path, info: RecordingInfo) -> None:
    from lcvn_bench.safepickle import safe_load

    jpgs = [p for p in path.iterdir() if p.suffix.lower() == ".jpg"]
    ints = [p for p in jpgs if p.stem.isdigit()]
    info.frames = len(ints)
    info.message_count = len(ints)
    info.format = "frame folder (<i>.jpg + traj_data.pkl)"
    odd = sorted(p.name for p in jpgs if not p.stem.isdigit())
    if odd:
        info.problems.append(f"{len(odd)} .jpg files not named <int>.jpg (e.g. {odd[0]})")
    idx = sorted(int(p.stem) for p in ints)
    if idx and idx != list(range(len(idx))):
        info.problems.append(f"frame numbers are not 0..{len(idx) - 1} without gaps")
    rate = SPECS["go_stanford"].native_rate_hz or 4.0
    if info.frames:
        info.duration_s = round(info.frames / rate, 3)
    pkl = path / TRAJ_PICKLE
    if not pkl.is_file():
        info.problems.append(f"no {TRAJ_PICKLE}: poses missing, the folder cannot be used")
        return
    data = safe_load(pkl)
    if not isinstance(data, dict):
        info.problems.append(f"{TRAJ_PICKLE} holds a {type(data).__name__}, expected a dict")
        return
    for k, v in data.items():
        if isinstance(v, np.ndarray):
            info.pickle_keys[str(k)] = f"{v.dtype} {tuple(v.shape)}"
        elif isinstance(v, str):
            info.pickle_keys[str(k)] = f"str ({len(v)} chars)"
        else:
            info.pickle_keys[str(k)] = type(v).__name__
    pos, yaw = data.get("position"), data.get("yaw")
    if isinstance(pos, np.ndarray) and pos.ndim == 2 and pos.shape[1] == 2:
        info.checks.append(f"position {pos.dtype} {pos.shape}")
        if pos.shape[0] != len(ints):
            info.problems.append(f"{pos.shape[0]} poses for {len(ints)} frames")
    else:
        info.problems.append("'position' is missing or not a (T,2) array")
    if (
        isinstance(yaw, np.ndarray)
        and isinstance(pos, np.ndarray)
        and yaw.shape in ((len(pos),), (len(pos), 1))
    ):
        info.checks.append(f"yaw {yaw.dtype} {yaw.shape}")
    else:
        info.problems.append("'yaw' is missing or not (T,) / (T,1) like 'position'")


# --------------------------------------------------------------------------------------------------
# Dispatch


def _is_ros2_dir(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _is_frames_dir(path: Path) -> bool:
    return path.is_dir() and (
        (path / TRAJ_PICKLE).is_file() or any(p.stem.isdigit() for p in path.glob("*.jpg"))
    )


def _layout(path: Path) -> tuple[str | None, str]:
    from lcvn_bench.sources.registry import match_layout

    return match_layout(path)


def inspect_recording(path: str | Path) -> RecordingInfo:
    """Inspect one recording (bag file, ROS2 bag directory, HDF5 file or frame folder).

    Raises ``SourceError`` (one line, naming the file and the fix) when it cannot be read.
    """
    path = Path(path)
    if not path.exists():
        raise UsageError(f"{path}: no such file or directory")
    _probe_readable(path)
    if _is_ros2_dir(path):
        kind = "ros2"
    elif path.is_file() and path.suffix == ".bag":
        kind = "ros1"
    elif path.is_file() and path.suffix in (".db3", ".mcap"):
        kind = "ros2-" + path.suffix.lstrip(".")
    elif path.is_file() and path.suffix in HDF5_SUFFIXES:
        kind = "hdf5"
    elif _is_frames_dir(path):
        kind = "frames"
    else:
        raise SourceError(
            f"{path}: not a bag (.bag, .db3, .mcap or a metadata.yaml folder), HDF5 file or frame folder",
            hint="inspect a folder to list every recording beneath it",
        )
    info = RecordingInfo(path=str(path), kind=kind, size_bytes=_size(path))
    if kind == "ros1":
        _inspect_ros1(path, info)
        _finish_bag(info)
    elif kind.startswith("ros2"):
        _inspect_ros2(path, info)
        _finish_bag(info)
    elif kind == "hdf5":
        _inspect_hdf5(path, info)
    else:
        _inspect_frames(path, info)
    info.layout, info.layout_reason = _layout(path)
    if info.layout is not None and SPECS[info.layout].container == "bag" and kind != "hdf5":
        _check_bag_spec(info, info.layout)
    elif info.layout == "recon" and kind == "hdf5":
        _check_recon_spec(info)
    return info


#: Files that sit beside recordings (manifests, ground truth, notes) and are never recordings.
_NOT_RECORDINGS = (".json", ".yaml", ".yml", ".txt", ".md", ".csv", ".png", ".jpg", ".pkl")


def inspect_tree(root: str | Path) -> TreeInfo:
    """Summarise every recognised recording beneath ``root``; unreadable ones get an error line."""
    from lcvn_bench.sources.registry import scan_tree

    root = Path(root)
    found, unmatched = scan_tree(root)
    tree = TreeInfo(path=str(root))
    for p, why in unmatched:
        if p.is_file() and p.suffix in (*BAG_SUFFIXES, *HDF5_SUFFIXES):
            try:  # say what is wrong with it rather than only that no layout matched
                inspect_recording(p)
            except LcvnError as exc:
                why = f"{why}; {exc}"
        tree.unmatched.append({"path": str(p), "reason": why})
    for source, paths in found.items():
        for p in paths:
            if p.is_file() and p.suffix.lower() in _NOT_RECORDINGS:
                tree.unmatched.append({"path": str(p), "reason": f"'{p.suffix}' file, not a recording"})
                continue
            totals = tree.per_source.setdefault(source, SourceTotals())
            totals.recordings += 1
            try:
                rec = inspect_recording(p)
            except LcvnError as exc:
                size = _size(p) if os.access(p, os.R_OK) else 0
                rec = RecordingInfo(path=str(p), kind="?", size_bytes=size, layout=source, error=str(exc))
                totals.unreadable += 1
            tree.recordings.append(rec)
            totals.messages += rec.message_count
            totals.duration_s = round(totals.duration_s + (rec.duration_s or 0.0), 6)
            totals.size_bytes += rec.size_bytes
    tree.unmatched.sort(key=lambda u: u["path"])
    return tree


def inspect_path(path: str | Path) -> InspectResult:
    """A recording, or a folder of recordings (a raw root, a source root, a session folder)."""
    path = Path(path)
    if not path.exists():
        raise UsageError(f"{path}: no such file or directory")
    if path.is_dir() and not _is_ros2_dir(path) and not _is_frames_dir(path):
        _probe_readable(path)
        return InspectResult(tree=inspect_tree(path))
    return InspectResult(recording=inspect_recording(path))


# --------------------------------------------------------------------------------------------------
# Text rendering


def _human_size(n: int) -> str:
    size = float(n)
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if size < 1024 or unit == "TiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    return f"{n} B"


def _table(header: list[str], rows: list[list[str]], right: set[int] = frozenset()) -> list[str]:  # type: ignore[assignment]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]

    def line(r: list[str]) -> str:
        cells = [
            c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        return "  ".join(cells).rstrip()

    return [line(header), line(["-" * w for w in widths]), *(line(r) for r in rows)]


def render_recording(info: RecordingInfo) -> str:
    out = [
        f"path:        {info.path}",
        f"format:      {info.format}",
        f"size:        {_human_size(info.size_bytes)} ({info.size_bytes} bytes)",
    ]
    if info.kind.startswith("ros"):
        idx = {True: "indexed", False: "not indexed", None: "-"}[info.indexed]
        chunks = f", {info.chunks} chunks" if info.chunks is not None else ""
        out.append(f"storage:     compression {info.compression}, {idx}{chunks}")
        dur = f"{info.duration_s:.3f} s" if info.duration_s is not None else "- (no messages)"
        start = "-" if info.start_ns is None else info.start_ns
        end = "-" if info.end_ns is None else info.end_ns
        out += [
            f"duration:    {dur}",
            f"start:       {utc_iso(info.start_ns)} ({start} ns)",
            f"end:         {utc_iso(info.end_ns)} ({end} ns)",
            f"messages:    {info.message_count}",
        ]
    elif info.kind == "hdf5":
        out.append(f"storage:     compression {info.compression}")
        out.append(
            f"rows:        {info.message_count} (no timestamps; ~{info.duration_s or 0:.1f} s at 4 Hz)"
        )
    else:
        out.append(f"frames:      {info.frames} (no timestamps; ~{info.duration_s or 0:.1f} s at 4 Hz)")
    verdict = info.layout or "none"
    out.append(f"layout:      {verdict} ({info.layout_reason})")
    if info.topics:
        rows = [
            [
                t.name,
                t.msgtype,
                str(t.count),
                f"{t.rate_hz:.2f}" if t.rate_hz else "-",
                f"{t.max_gap_s:.3f}" if t.max_gap_s is not None else "-",
            ]
            for t in info.topics
        ]
        out += ["topics:"] + [
            "  " + ln for ln in _table(["topic", "type", "msgs", "Hz", "max gap s"], rows, right={2, 3, 4})
        ]
    if info.datasets:
        rows = [
            [d.name, d.dtype, "x".join(map(str, d.shape)) or "scalar", d.compression or "-"]
            for d in info.datasets
        ]
        out += ["datasets:"] + [
            "  " + ln for ln in _table(["dataset", "dtype", "shape", "compression"], rows)
        ]
    if info.pickle_keys:
        out += [f"{TRAJ_PICKLE}:"] + [f"  {k}: {v}" for k, v in info.pickle_keys.items()]
    out += [f"  ok:      {c}" for c in info.checks]
    out += [f"  problem: {p}" for p in info.problems]
    return "\n".join(out)


def render_tree(tree: TreeInfo, limit: int = 10) -> str:
    out = [f"root: {tree.path}", ""]
    rows = []
    for source, t in sorted(tree.per_source.items()):
        rows.append(
            [
                source,
                str(t.recordings),
                str(t.unreadable),
                str(t.messages),
                f"{t.duration_s:.1f}",
                _human_size(t.size_bytes),
            ]
        )
    if rows:
        out += _table(
            ["source", "recordings", "unreadable", "msgs/rows", "duration s", "size"],
            rows,
            right={1, 2, 3, 4, 5},
        )
    else:
        out.append("no recordings of a known source layout found")
    by_source: dict[str, list[RecordingInfo]] = {}
    for r in tree.recordings:
        by_source.setdefault(r.layout or "?", []).append(r)
    for source, recs in sorted(by_source.items()):
        out += ["", f"{source}:"]
        shown = recs if limit <= 0 else recs[:limit]
        for r in shown:
            rel = os.path.relpath(r.path, tree.path)
            if r.error:
                out.append(f"  {rel}: ERROR {r.error}")
                continue
            dur = f"{r.duration_s:.1f} s" if r.duration_s is not None else "-"
            n_topics = f", {len(r.topics)} topics" if r.topics else ""
            flag = f"  [{len(r.problems)} problem(s)]" if r.problems else ""
            out.append(f"  {rel}: {r.kind}, {r.message_count} msgs/rows{n_topics}, {dur}{flag}")
        if len(recs) > len(shown):
            out.append(f"  ... {len(recs) - len(shown)} more (--all to list every recording)")
    if tree.unmatched:
        out += ["", "not matching any source layout:"]
        out += [f"  {os.path.relpath(u['path'], tree.path)}: {u['reason']}" for u in tree.unmatched]
    kinds = Counter(r.kind for r in tree.recordings if not r.error)
    if kinds:
        out += ["", "formats: " + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items()))]
    return "\n".join(out)


def render(result: InspectResult, limit: int = 10) -> str:
    if result.recording is not None:
        return render_recording(result.recording)
    assert result.tree is not None
    return render_tree(result.tree, limit)
