"""What ``lcvn-bench inspect`` reports: one record per recording, totals per source."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from typing import Any

BAG_SUFFIXES = (".bag", ".db3", ".mcap")
HDF5_SUFFIXES = (".hdf5", ".h5")


@dataclass
class TopicInfo:
    name: str
    msgtype: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None
    rate_hz: float | None = None  # (count - 1) / (last - first), as `rosbag info`
    median_rate_hz: float | None = None  # 1 / median interval (robust to gaps, not to bursts)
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
        """Recordings that cannot be read: those of a source layout and bags no reader can open."""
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


def utc_iso(t_ns: int | None) -> str:
    """``2021-11-09T15:12:03.250000000Z`` for int ns since the epoch."""
    if t_ns is None:
        return "-"
    sec, ns = divmod(int(t_ns), 1_000_000_000)
    return datetime.fromtimestamp(sec, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%S") + f".{ns:09d}Z"
