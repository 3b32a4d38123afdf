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

import os
from pathlib import Path

from lcvn_bench.errors import LcvnError, SourceError, UsageError
from lcvn_bench.inspection.bags import check_bag_spec, finish_bag, inspect_ros1, inspect_ros2
from lcvn_bench.inspection.files import check_recon_spec, inspect_frames, inspect_hdf5
from lcvn_bench.inspection.model import (
    BAG_SUFFIXES,
    HDF5_SUFFIXES,
    DatasetInfo,
    InspectResult,
    RecordingInfo,
    SourceTotals,
    TopicInfo,
    TreeInfo,
    utc_iso,
)
from lcvn_bench.inspection.render import render, render_recording, render_tree
from lcvn_bench.lcvnfmt.common import frame_files
from lcvn_bench.sources.specs import (
    SPECS,
    TRAJ_PICKLE,
)

__all__ = [
    "DatasetInfo",
    "InspectResult",
    "RecordingInfo",
    "SourceTotals",
    "TopicInfo",
    "TreeInfo",
    "inspect_path",
    "inspect_recording",
    "inspect_tree",
    "render",
    "render_recording",
    "render_tree",
    "utc_iso",
]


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


# --------------------------------------------------------------------------------------------------
# Dispatch


def _is_ros2_dir(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _is_frames_dir(path: Path) -> bool:
    return path.is_dir() and ((path / TRAJ_PICKLE).is_file() or bool(frame_files(path)))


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
        inspect_ros1(path, info)
        finish_bag(info)
    elif kind.startswith("ros2"):
        inspect_ros2(path, info)
        finish_bag(info)
    elif kind == "hdf5":
        inspect_hdf5(path, info)
    else:
        inspect_frames(path, info)
    info.layout, info.layout_reason = _layout(path)
    if info.layout is not None and SPECS[info.layout].container == "bag" and kind != "hdf5":
        check_bag_spec(info, info.layout)
    elif info.layout == "recon" and kind == "hdf5":
        check_recon_spec(info)
    return info


#: Files that sit beside recordings (manifests, ground truth, notes) and are never recordings.
_NOT_RECORDINGS = (".json", ".yaml", ".yml", ".txt", ".md", ".csv", ".png", ".jpg", ".pkl")


def inspect_tree(root: str | Path) -> TreeInfo:
    """Summarise every recognised recording beneath ``root``; unreadable ones get an error line."""
    from lcvn_bench.sources.registry import scan_tree

    root = Path(root)
    scan = scan_tree(root)
    found, unmatched = scan.found, scan.unmatched
    tree = TreeInfo(path=str(root))
    for p, error in scan.unreadable:  # a bag no reader can open is an error, not "no layout"
        size = _size(p) if os.access(p, os.R_OK) else 0
        tree.recordings.append(RecordingInfo(path=str(p), kind="?", size_bytes=size, error=error))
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
