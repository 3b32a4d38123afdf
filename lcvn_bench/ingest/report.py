"""Per-recording and per-run ingest reports: what was written, what was dropped and why."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from lcvn_bench.pathnames import shown
from lcvn_bench.tables import atomic_write_bytes

#: Exit code of ``lcvn-bench ingest`` when some recordings failed but the others were written.
EXIT_PARTIAL = 4

#: What each drop / cut reason means (rendered in docs and reports).
REASONS: dict[str, str] = {
    "before_first_message": "grid time before the first image or pose message",
    "time_gap": "image or pose older than max_stale_s at the sample time",
    "nan_pose": "pose is NaN or infinite",
    "corrupt_jpeg": "frame could not be decoded (corrupt or truncated JPEG)",
    "corrupt_message": "image or pose message bytes do not deserialise",
    "missing_frame": "pose row without its <i>.jpg frame",
    "frozen_stamp": "a new message repeated the previous header stamp",
    "nonmonotonic_stamp": "a new message's header stamp went backwards",
    "clock_skew": "image or pose message recorded more than max_clock_skew_s off its header stamp",
    "speed_jump": "step faster than the source's max_speed_mps (a pose jump)",
    "backwards": "step with forward component below min_forward_m",
    "stationary": "step shorter than stationary_m (robot stopped)",
    "short_segment": "segment shorter than min_steps steps",
    "segment_end": "last frame of a segment (reference behaviour, keep_last_frame=False)",
    "duplicate": "repeated camera frame removed (duplicates='drop')",
    "length_mismatch": "row beyond the shortest of a recording's image / position / yaw arrays",
}


@dataclass
class RecordingReport:
    source: str
    recording_id: str
    key: str  # part file name (STORE/<source>/<key>.parquet)
    status: str  # "written", "cached", "failed", "skipped" (duplicate key), "unmatched"
    error: str = ""
    trajectories: int = 0
    frames: int = 0  # frames kept in trajectories
    samples: int = 0  # samples read (grid times with data, or rows)
    metres: float = 0.0
    duplicates: int = 0  # kept frames that repeat the previous frame
    dropped_frames: dict[str, int] = field(default_factory=dict)
    cut_steps: dict[str, int] = field(default_factory=dict)
    info: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # e.g. why a readable recording gave nothing

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RecordingReport:
        return cls(**{k: v for k, v in d.items() if k in cls.__dataclass_fields__})


@dataclass
class IngestReport:
    recordings: list[RecordingReport] = field(default_factory=list)
    config: dict[str, Any] = field(default_factory=dict)
    store: str = ""

    @property
    def failed(self) -> list[RecordingReport]:
        return [r for r in self.recordings if r.status == "failed"]

    @property
    def exit_code(self) -> int:
        """0 when every recording was written or cached, EXIT_PARTIAL when some failed."""
        return EXIT_PARTIAL if self.failed else 0

    def totals(self) -> dict[str, Any]:
        dropped: Counter[str] = Counter()
        for r in self.recordings:
            dropped.update(r.dropped_frames)
        return {
            "recordings": len(self.recordings),
            "failed": len(self.failed),
            "trajectories": sum(r.trajectories for r in self.recordings),
            "frames": sum(r.frames for r in self.recordings),
            "metres": round(sum(r.metres for r in self.recordings), 3),
            "duplicates": sum(r.duplicates for r in self.recordings),
            "dropped_frames": dict(sorted(dropped.items())),
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "store": self.store,
            "config": self.config,
            "totals": self.totals(),
            "recordings": [r.to_dict() for r in self.recordings],
        }

    def write(self, path: Path) -> Path:
        atomic_write_bytes(path, json.dumps(self.to_dict(), indent=2, sort_keys=True).encode() + b"\n")
        return Path(path)

    def render(self) -> str:
        """A plain-text table, one line per recording, then totals."""
        head = (
            f"{'source':<13} {'recording':<46} {'status':<8} {'traj':>4} {'frames':>6} {'metres':>8} "
            f"{'dup':>4}  dropped / error"
        )
        lines = [head, "-" * len(head)]
        for r in self.recordings:
            rid = r.recording_id if len(r.recording_id) <= 46 else "…" + r.recording_id[-45:]
            tail = r.error or "; ".join(
                [", ".join(f"{k} {v}" for k, v in sorted(r.dropped_frames.items())), *r.notes]
            ).strip("; ")
            # shown(): a name or message holding undecodable bytes or a newline stays one printable line
            lines.append(
                f"{r.source:<13} {shown(rid):<46} {r.status:<8} {r.trajectories:>4} {r.frames:>6} "
                f"{r.metres:>8.1f} {r.duplicates:>4}  {shown(tail)}"
            )
        t = self.totals()
        lines.append("-" * len(head))
        lines.append(
            f"{t['recordings']} recordings ({t['failed']} failed): {t['trajectories']} trajectories, "
            f"{t['frames']} frames, {t['metres']:.1f} m, {t['duplicates']} duplicate frames"
        )
        return "\n".join(lines)
