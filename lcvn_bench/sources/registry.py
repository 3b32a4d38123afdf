"""Source name -> reader, and which layout a raw file or folder matches.

``detect_sources(raw_root)`` walks a raw tree and groups recordings by source from their layout
(folder and file names, as the datasets are distributed); where names are ambiguous (a bag in a
folder that says nothing) the bag's topics decide. ``match_layout(path)`` answers for one path and
says why, for ``lcvn-bench inspect``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import import_module
from pathlib import Path
from typing import Any

from lcvn_bench.errors import SourceError, UsageError
from lcvn_bench.lcvnfmt.common import frame_files
from lcvn_bench.sources._bagsource import BagSourceReader
from lcvn_bench.sources.bagread import BAG_SUFFIXES, is_ros2_dir, norm_topic
from lcvn_bench.sources.base import SourceReader
from lcvn_bench.sources.custom_bag import BagPreset
from lcvn_bench.sources.specs import SPECS, TRAJ_PICKLE

#: Start of ``match_layout``'s reason for a bag no reader can open (the reader's error follows).
UNREADABLE = "unreadable: "

#: Source name -> reader: the ``READER`` of module ``lcvn_bench.sources.<name>``, for every SPECS entry.
READERS: dict[str, SourceReader] = {
    name: import_module(f"lcvn_bench.sources.{name}").READER for name in SPECS
}

#: Files that sit beside recordings (notes, manifests, ground truth) and are never recordings.
_SIDE_FILES = (".json", ".yaml", ".yml", ".txt", ".md", ".csv", ".png", ".jpg", ".pkl")
#: The bag sources' presets (their topics decide a bag that no folder layout names).
_BAG_PRESETS: dict[str, BagPreset] = {
    name: r.preset for name, r in READERS.items() if isinstance(r, BagSourceReader)
}


def get_reader(name: str, custom: BagPreset | None = None) -> SourceReader:
    """The reader registered under ``name`` (or the custom bag preset of that name)."""
    if custom is not None and name == custom.name:
        return BagSourceReader(custom)
    try:
        return READERS[name]
    except KeyError:
        known = ", ".join([*READERS, *([custom.name] if custom else [])])
        raise UsageError(f"unknown source '{name}'", hint=f"known sources: {known}") from None


def _bag_stem(path: Path) -> str:
    return path.name if path.is_dir() else path.stem


def _topics_of(path: Path) -> dict[str, int] | SourceError:
    """Topics of a bag with their message counts, or the reader's error when it cannot be opened."""
    from lcvn_bench.sources.bagread import open_bag

    try:
        with open_bag(path) as bag:
            counts: dict[str, int] = {}
            for c in bag.connections:
                counts[norm_topic(c.topic)] = counts.get(norm_topic(c.topic), 0) + int(c.msgcount)
            return counts
    except SourceError as exc:
        return exc


def _source_by_topics(topics: dict[str, int], custom: BagPreset | None) -> tuple[str | None, str]:
    """The first bag source whose image and pose topics have messages here, or why none matched:
    the configured robot's (or the built-in sources') missing topics and the topics the bag has."""
    presets = dict(_BAG_PRESETS)
    if custom is not None:
        presets = {custom.name: custom, **presets}
    live = {t for t, n in topics.items() if n > 0}
    for name, p in presets.items():
        img = [t for t in p.image_topics if norm_topic(t) in live]
        pose = [t for t in p.pose_topics if norm_topic(t) in live]
        if img and pose:
            return name, f"topics {img[0]} + {pose[0]} are {name}'s"
    have = ", ".join(f"{t} [{n}]" for t, n in sorted(topics.items())) or "none"
    if custom is not None:
        missing = [
            f"no messages on image topic {' or '.join(custom.image_topics)}"
            if not any(norm_topic(t) in live for t in custom.image_topics)
            else "",
            f"no messages on pose topic {' or '.join(custom.pose_topics)}"
            if not any(norm_topic(t) in live for t in custom.pose_topics)
            else "",
        ]
        why = "; ".join(m for m in missing if m)
        return None, f"not a {custom.name} bag: {why} (topics in the bag: {have})"
    names = " / ".join(_BAG_PRESETS)
    any_img = any(norm_topic(t) in live for p in _BAG_PRESETS.values() for t in p.image_topics)
    any_pose = any(norm_topic(t) in live for p in _BAG_PRESETS.values() for t in p.pose_topics)
    missing = [m for m, ok in (("image topic", any_img), ("pose topic", any_pose)) if not ok]
    what = (
        f"no {' and no '.join(missing)} of {names}" if missing else f"no image + pose topic pair of {names}"
    )
    return None, f"{what} (topics in the bag: {have}); for another robot use --config"


def match_layout(
    path: Path, custom: BagPreset | None = None, *, check_topics: bool = True
) -> tuple[str | None, str]:
    """Which source's layout ``path`` (a file or folder) matches, and why (or why none)."""
    path = Path(path)
    if not path.exists():
        return None, f"{path} does not exist"
    parent = path.parent.name
    if path.is_dir() and not is_ros2_dir(path):
        jpgs = list(frame_files(path).values())
        if (path / TRAJ_PICKLE).is_file():
            return (
                "go_stanford",
                f"folder with {TRAJ_PICKLE} and {len(jpgs)} <i>.jpg frames (GO Stanford layout)",
            )
        if jpgs:
            return (
                "go_stanford",
                f"folder of {len(jpgs)} <i>.jpg frames but no {TRAJ_PICKLE} (GO Stanford layout, incomplete)",
            )
        return None, "folder without <i>.jpg frames, a bag or metadata.yaml"
    if path.suffix in (".hdf5", ".h5"):
        hdf5 = [(n, sp) for n, sp in SPECS.items() if sp.container == "hdf5"]
        for name, why in _by_name(path, parent, hdf5, stems=True):
            return name, f"HDF5 file {why}"
        return None, "HDF5 file that no source's layout names (" + "; ".join(
            f"{sp.title}: {' or '.join(h for h in (sp.parent_hint, sp.stem_hint) if h)}" for _, sp in hdf5
        ) + ")"
    if path.suffix in BAG_SUFFIXES or is_ros2_dir(path):
        bags = [(n, sp) for n, sp in SPECS.items() if sp.container == "bag"]
        # folder names first, then file names: a stem rule (HuRoN's 8 digits) is weak evidence, so a
        # configured robot's bags are left to their topics
        for name, why in _by_name(path, parent, bags, stems=custom is None):
            return name, f"bag {why}"
        if not check_topics:
            return None, "bag whose folder and name match no source layout"
        topics = _topics_of(path)
        if isinstance(topics, SourceError):
            return None, f"{UNREADABLE}{topics}"
        by_topics, why = _source_by_topics(topics, custom)
        return by_topics, f"bag whose folder and name match no layout; {why}"
    for name, sp in SPECS.items():
        named = sp.container == "hdf5" and sp.parent_pattern and re.fullmatch(sp.parent_pattern, parent)
        if named and path.suffix.lower() not in _SIDE_FILES:
            return name, f"file {sp.parent_hint} ({sp.title} layout; it is not HDF5 and will be reported)"
    return None, f"'{path.suffix or path.name}' is not a bag, HDF5 file or frame folder"


def _by_name(
    path: Path, parent: str, specs: list[tuple[str, Any]], *, stems: bool
) -> Iterator[tuple[str, str]]:
    """(source, why) for each source whose parent-folder or stem pattern names ``path``."""
    for name, sp in specs:
        if sp.parent_pattern and re.fullmatch(sp.parent_pattern, parent):
            yield name, f"{sp.parent_hint} ({sp.title} layout)"
    if stems:
        for name, sp in specs:
            if sp.stem_pattern and re.fullmatch(sp.stem_pattern, _bag_stem(path)):
                yield name, f"{sp.stem_hint} ({sp.title} layout)"


def detect_sources(raw_root: Path, custom: BagPreset | None = None) -> dict[str, list[Path]]:
    """Recordings under ``raw_root`` grouped by source name (sorted paths; known sources only)."""
    return scan_tree(raw_root, custom).found


@dataclass
class TreeScan:
    """What ``scan_tree`` found: recordings by source, candidates no layout claims (with why), and
    bags no reader can open (with the reader's error and its fix)."""

    found: dict[str, list[Path]]
    unmatched: list[tuple[Path, str]]
    unreadable: list[tuple[Path, str]]

    @property
    def paths(self) -> list[Path]:
        return sorted(
            [
                *(p for v in self.found.values() for p in v),
                *(p for p, _ in self.unmatched),
                *(p for p, _ in self.unreadable),
            ]
        )


def scan_tree(raw_root: Path, custom: BagPreset | None = None) -> TreeScan:
    """Every candidate recording under ``raw_root`` (or ``raw_root`` itself), sorted by outcome."""
    raw_root = Path(raw_root)
    if not raw_root.exists():
        raise UsageError(f"{raw_root}: no such directory", hint="give the folder holding the raw recordings")
    candidates: list[Path] = []
    roots = [raw_root]
    if raw_root.is_file():
        candidates = [raw_root]
        roots = []
    for root in roots:
        for d in sorted([root, *[p for p in root.rglob("*") if p.is_dir()]]):
            if any(is_ros2_dir(a) for a in [d, *d.parents] if a != d) or any(
                part.startswith(".") for part in d.relative_to(raw_root).parts
            ):
                continue
            if is_ros2_dir(d):
                candidates.append(d)
                continue
            if (d / TRAJ_PICKLE).is_file() or frame_files(d):
                candidates.append(d)
            for f in sorted(d.iterdir()):
                if f.is_file() and not f.name.startswith(".") and f.suffix in (*BAG_SUFFIXES, ".hdf5", ".h5"):
                    candidates.append(f)
    found: dict[str, list[Path]] = {}
    unmatched: list[tuple[Path, str]] = []
    unreadable: list[tuple[Path, str]] = []
    for c in candidates:
        name, why = match_layout(c, custom)
        if name is not None:
            found.setdefault(name, []).append(c)
        elif why.startswith(UNREADABLE):
            unreadable.append((c, why[len(UNREADABLE) :]))
        elif custom is not None and (c.suffix in BAG_SUFFIXES or is_ros2_dir(c)):
            # a bag no built-in source claims is the configured robot's: its reader says what is missing
            found.setdefault(custom.name, []).append(c)
        else:
            unmatched.append((c, why))
    return TreeScan({k: sorted(v) for k, v in sorted(found.items())}, unmatched, unreadable)


__all__ = ["READERS", "SPECS", "TreeScan", "detect_sources", "get_reader", "match_layout", "scan_tree"]
