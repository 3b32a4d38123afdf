"""Bags (ROS1 ``.bag``, ROS2 folder / ``.db3`` / ``.mcap``) for ``inspect``: counts and times from
indexes, the sqlite ``messages`` table or a record scan; nothing is deserialised, so custom
message types no typestore knows are no obstacle."""

from __future__ import annotations

import errno
import os
import re
import sqlite3
import struct
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import SourceError
from lcvn_bench.inspection.model import RecordingInfo, TopicInfo
from lcvn_bench.sources.specs import (
    SPECS,
)


def _topic_rates(name: str, msgtype: str, stamps: list[int] | np.ndarray) -> TopicInfo:
    t = np.sort(np.asarray(stamps, dtype=np.int64))
    info = TopicInfo(name=name, msgtype=msgtype, count=len(t))
    if len(t):
        info.first_ns, info.last_ns = int(t[0]), int(t[-1])
    if len(t) >= 2:
        dt = np.diff(t)
        med = float(np.median(dt))
        span = float(t[-1] - t[0])
        # count / duration, as `rosbag info` reports it: bursty record times (a recorder that writes
        # messages in batches) give tiny median intervals, so the median rate is only shown beside it
        info.rate_hz = round((len(t) - 1) * 1e9 / span, 3) if span > 0 else None
        info.median_rate_hz = round(1e9 / med, 3) if med > 0 else None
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


def inspect_ros1(path: Path, info: RecordingInfo) -> None:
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


def _mcap_has_summary(p: Path) -> bool:
    """Whether an mcap file's footer points at a summary section (its index)."""
    with open(p, "rb") as f:
        f.seek(-37, os.SEEK_END)
        footer = f.read(37)
    return len(footer) == 37 and struct.unpack("<Q", footer[9:17])[0] != 0


def _storage_of(p: Path) -> str:
    suffixes = [s for s in p.suffixes if s != ".zstd"]
    return {".db3": "sqlite3", ".mcap": "mcap"}.get(suffixes[-1] if suffixes else "", "?")


def _ros2_version(path: Path) -> int | None:
    if not path.is_dir():
        return None
    m = re.search(r"^\s*version:\s*(\d+)", (path / "metadata.yaml").read_text(errors="replace"), re.M)
    return int(m.group(1)) if m else None


def inspect_ros2(path: Path, info: RecordingInfo) -> None:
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
            mcaps = [p for p in files if p.suffix == ".mcap"]
            if mcaps:  # a summary section is mcap's index; rosbags scans the file without one
                info.indexed = all(_mcap_has_summary(p) for p in mcaps)
                parts = [storage, *getattr(storage, "storages", [])]
                info.chunks = sum(len(getattr(s, "chunks", [])) for s in parts)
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


def finish_bag(info: RecordingInfo) -> None:
    info.message_count = sum(t.count for t in info.topics)
    firsts = [t.first_ns for t in info.topics if t.first_ns is not None]
    lasts = [t.last_ns for t in info.topics if t.last_ns is not None]
    if firsts:
        info.start_ns, info.end_ns = min(firsts), max(lasts)
        info.duration_s = round((info.end_ns - info.start_ns) / 1e9, 9)


def _norm(topic: str) -> str:
    return "/" + topic.strip().lstrip("/")


def check_bag_spec(info: RecordingInfo, source: str) -> None:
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
