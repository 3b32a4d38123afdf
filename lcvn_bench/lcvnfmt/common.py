"""What the released LCVN folder format is: file names, pickle keys, id conventions.

```
{split}/{trajectory_id}/0.jpg ... {T-1}.jpg + traj_data.pkl
traj_data.pkl: position (T,2) float64 metres, yaw (T,) float64 rad,
               delta (T-1,3) float64 world-frame [dx, dy, wrap(dyaw)], instruction: str
```
The official loaders read keys by name, so the extra keys this project writes (``instructions`` with
all three styles, ``instruction_status``, ``source``, ``recording_id``, ...) do not disturb them.
"""

from __future__ import annotations

import re
from pathlib import Path

from lcvn_bench.sources.specs import TRAJ_PICKLE

PICKLE_NAME = TRAJ_PICKLE

#: Keys the official loaders read; their types are fixed.
REQUIRED_KEYS: tuple[str, ...] = ("position", "yaw", "delta", "instruction")

#: Version of the extra keys this project writes (``lcvn_bench_format`` in the pickle).
FORMAT_VERSION = 1

#: Rows per second of the released trajectories (NoMaD processing samples at 4 Hz); the official
#: loaders hard-code dt = 0.1 s, which is wrong but irrelevant to the stored data.
RATE_HZ = 4.0
STEP_NS = 250_000_000

#: The one rule for frame file names, used by every reader: ASCII digits without leading zeros
#: (``[0-9]`` is ASCII-only, unlike ``str.isdigit``, which accepts ``²`` and then makes ``int`` fail).
_FRAME_RE = re.compile(r"(0|[1-9][0-9]*)\.jpg")
_MONTHS = ("Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec")
_TARTAN_RE = re.compile(r"^\d{8}_heightmaps_", re.ASCII)
_TRAILING_INDEX_RE = re.compile(r"_\d+$", re.ASCII)


def frame_index(name: str) -> int | None:
    """The frame index of a canonical frame file name (``"12.jpg"`` -> 12), else None.

    ``"012.jpg"``, ``"².jpg"``, ``"1.jpg\\n"`` and ``"1.JPG"`` are not frame names (the official
    loaders open ``f"{i}.jpg"`` for i = 0, 1, ...).
    """
    m = _FRAME_RE.fullmatch(name)
    return int(m.group(1)) if m else None


def frame_files(folder: Path) -> dict[int, Path]:
    """The frame files of a folder by index, in index order (``frame_index`` of each name)."""
    out: dict[int, Path] = {}
    for p in Path(folder).glob("*.jpg"):
        i = frame_index(p.name)
        if i is not None:
            out[i] = p
    return dict(sorted(out.items()))


def infer_source(traj_id: str) -> str | None:
    """The source of a released trajectory id, by the prefixes the official code uses.

    ``jackal_`` ReCon, ``random_mdps_`` SCAND, a month name (``Feb-21-2023-...``) HuRoN,
    ``<yyyymmdd>_heightmaps_`` TartanDrive, ``no``/``sim`` GO Stanford. None when nothing matches.
    """
    if traj_id.startswith("jackal_"):
        return "recon"
    if traj_id.startswith("random_mdps_"):
        return "scand"
    if traj_id[:3] in _MONTHS and traj_id[3:4] in ("-", "_"):
        return "huron"
    if _TARTAN_RE.match(traj_id):
        return "tartan_drive"
    if traj_id.startswith(("no", "sim")):
        return "go_stanford"
    return None


def infer_recording_id(traj_id: str, source: str) -> str:
    """The raw recording a released id was cut from, when the pickle does not say (an inference).

    Reference ids are ``<recording>_<i>`` (one ``_<i>`` per backward-filter cut), except ReCon whose
    id is the HDF5 stem, i.e. the recording itself; this project's sub-scenes append ``_s<k>``.
    """
    base = re.sub(r"_s\d+$", "", traj_id)
    if source == "recon":
        return base
    return _TRAILING_INDEX_RE.sub("", base)


def check_traj_id(traj_id: str) -> str | None:
    """Why ``traj_id`` cannot be a folder name, or None when it can."""
    if not traj_id:
        return "the id is empty"
    if traj_id in (".", "..") or traj_id.startswith("."):
        return "the id starts with '.' (hidden folders are skipped by readers)"
    if "/" in traj_id or "\\" in traj_id or "\x00" in traj_id:
        return "the id contains a path separator"
    return None
