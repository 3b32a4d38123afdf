"""Read and validate LCVN folder splits (``{split}/{trajectory_id}/0..n.jpg + traj_data.pkl``).

Every folder is checked before anything is yielded, against what the official loaders need: a
``traj_data.pkl`` that loads with the restricted unpickler, ``position`` (T,2), ``yaw`` (T,) or
(T,1), ``delta`` (T-1,3), ``instruction`` a single string, and frames named exactly ``0.jpg`` ..
``{T-1}.jpg``. A bad folder is reported with its path, what is wrong and how to fix it; with
``strict`` (the default) the whole split is rejected in one ``ValidationFailed`` listing every bad
folder, otherwise the bad folders are skipped and listed in the report.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import LcvnError, Problem, SourceError, UsageError, ValidationFailed
from lcvn_bench.geometry import world_deltas
from lcvn_bench.hashing import sha256_file
from lcvn_bench.lcvnfmt.common import PICKLE_NAME, frame_index, infer_recording_id, infer_source
from lcvn_bench.pathnames import id_problem, shown
from lcvn_bench.records import MEAN_STEP_M, STATUSES, STYLES, BenchmarkTrajectory
from lcvn_bench.safepickle import safe_load

#: delta rows further than this from world_deltas(position, yaw) earn a warning (not an error: the
#: release's own convention for delta is not documented, see docs/lcvn-format.md).
DELTA_TOLERANCE = 1e-6
_JPEG_MAGIC = b"\xff\xd8"


@dataclass
class LcvnFolderReport:
    """What reading one split found: counts, bad folders (skipped) and warnings (kept)."""

    root: str
    split: str
    folders: int = 0  # trajectory folders seen
    ok: int = 0  # folders that passed (yielded)
    withheld: int = 0  # good folders without answers (test split published without poses)
    per_source: Counter[str] = field(default_factory=Counter)
    problems: list[Problem] = field(default_factory=list)  # one per bad folder problem
    warnings: list[Problem] = field(default_factory=list)
    inputs_sha256: dict[str, str] = field(default_factory=dict)  # trajectory id -> pickle sha256

    @property
    def bad_folders(self) -> list[str]:
        return sorted({p.record for p in self.problems if p.record})

    def to_dict(self) -> dict[str, Any]:
        return {
            "root": self.root,
            "split": self.split,
            "folders": self.folders,
            "ok": self.ok,
            "withheld": self.withheld,
            "bad_folders": len(self.bad_folders),
            "per_source": dict(sorted(self.per_source.items())),
            "problems": [p.render(self.root) for p in self.problems],
            "warnings": [p.render(self.root) for p in self.warnings],
        }


@dataclass
class _Entry:
    """A validated folder: its parsed pickle fields and frame paths (frames are read when yielded)."""

    traj: BenchmarkTrajectory  # frames_jpeg empty until read
    frame_paths: list[Path]


class _Bad(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def _split_dir(root: Path, split: str) -> Path:
    d = Path(root) / split
    if not d.is_dir():
        have = sorted(p.name for p in Path(root).iterdir() if p.is_dir()) if Path(root).is_dir() else []
        raise UsageError(
            f"{d}: no such split folder",
            hint=f"an LCVN root holds {{split}}/{{trajectory_id}}/ folders; found {have or 'nothing'}",
        )
    return d


def _float_array(data: dict[str, Any], key: str, shape_desc: str) -> np.ndarray:
    v = data[key]
    if not isinstance(v, np.ndarray):
        raise _Bad("E_KEY_TYPE", f"'{key}' is a {type(v).__name__}, expected a numpy array {shape_desc}")
    if v.dtype.kind not in "fiu":
        raise _Bad("E_KEY_TYPE", f"'{key}' has dtype {v.dtype}, expected float64 {shape_desc}")
    a = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise _Bad("E_NOT_FINITE", f"'{key}' holds NaN or infinite values")
    return a


def _str_dict(data: dict[str, Any], key: str) -> dict[str, str]:
    v = data.get(key, {})
    if not isinstance(v, dict) or not all(isinstance(k, str) and isinstance(t, str) for k, t in v.items()):
        raise _Bad("E_KEY_TYPE", f"'{key}' must be a dict of style -> string")
    return dict(v)


def _parse(folder: Path, data: Any, default_style: str) -> tuple[BenchmarkTrajectory, int | None, list[str]]:
    """Check the pickle of one folder; return the trajectory (no frames), T (None when withheld), warnings."""
    warnings: list[str] = []
    if not isinstance(data, dict):
        raise _Bad("E_PICKLE_TYPE", f"{PICKLE_NAME} holds a {type(data).__name__}, expected a dict")
    traj_id = folder.name
    if "instruction" not in data:
        raise _Bad("E_KEY_MISSING", f"{PICKLE_NAME} has no 'instruction' key")
    instruction = data["instruction"]
    if not isinstance(instruction, str):
        raise _Bad(
            "E_INSTRUCTION_TYPE",
            f"'instruction' is a {type(instruction).__name__}, the official loaders need a single string "
            "(store one style in 'instruction' and all styles in an 'instructions' dict)",
        )
    if not instruction.strip():
        raise _Bad("E_INSTRUCTION_EMPTY", "'instruction' is an empty string")

    pose_keys = [k for k in ("position", "yaw", "delta") if k in data]
    withheld = not pose_keys
    if withheld and not data.get("answers_withheld", False):
        raise _Bad("E_KEY_MISSING", f"{PICKLE_NAME} has no 'position', 'yaw' and 'delta' keys")
    if not withheld and len(pose_keys) < 3:
        missing = sorted({"position", "yaw", "delta"} - set(pose_keys))
        raise _Bad("E_KEY_MISSING", f"{PICKLE_NAME} lacks {missing}")

    source = data.get("source")
    if source is None:
        source = infer_source(traj_id)
        if source is None:
            raise _Bad(
                "E_SOURCE_UNKNOWN",
                "the id has no known source prefix (jackal_, random_mdps_, a month name, "
                "<date>_heightmaps_, no/sim) and the pickle has no 'source' key; add 'source' to the pickle",
            )
    if not isinstance(source, str):
        raise _Bad("E_KEY_TYPE", "'source' must be a string")

    xy: np.ndarray | None = None
    yaw: np.ndarray | None = None
    n: int | None = None
    if not withheld:
        xy = _float_array(data, "position", "(T,2)")
        yaw = _float_array(data, "yaw", "(T,)")
        delta = _float_array(data, "delta", "(T-1,3)")
        if xy.ndim != 2 or xy.shape[1] != 2 or xy.shape[0] == 0:
            raise _Bad("E_SHAPE", f"'position' has shape {xy.shape}, expected (T,2) with T >= 1")
        n = xy.shape[0]
        if yaw.shape not in ((n,), (n, 1)):
            raise _Bad("E_SHAPE", f"'yaw' has shape {yaw.shape}, expected ({n},) to match 'position'")
        yaw = yaw.reshape(-1)
        if delta.shape != (n - 1, 3):
            raise _Bad(
                "E_DELTA_LENGTH",
                f"'delta' has shape {delta.shape}, expected ({n - 1}, 3): len(delta) must be T-1 "
                "(the official loaders skip this trajectory); recompute it with geometry.world_deltas",
            )
        err = float(np.max(np.abs(delta - world_deltas(xy, yaw)))) if n > 1 else 0.0
        if err > DELTA_TOLERANCE:
            warnings.append(
                f"'delta' differs from the world-frame differences of position/yaw by up to {err:.3g} "
                "(this project writes delta = world_deltas(position, yaw))"
            )

    instructions = _str_dict(data, "instructions")
    status = _str_dict(data, "instruction_status")
    bad_status = sorted(s for s in status.values() if s not in STATUSES)
    if bad_status:
        raise _Bad("E_STATUS", f"'instruction_status' holds unknown statuses {bad_status} (use {STATUSES})")
    if not instructions:
        # The release stores one string; which style it is is not documented.
        instructions = {default_style: instruction}
    unknown_styles = sorted(set(instructions) - set(STYLES))
    if unknown_styles:
        warnings.append(f"'instructions' has styles outside {STYLES}: {unknown_styles}")
    if not status:
        # The release is human-verified.
        status = {s: "accepted" for s in instructions}

    step = data.get("step_scale_m", MEAN_STEP_M.get(source))
    if not isinstance(step, (int, float)) or isinstance(step, bool) or not step > 0:
        raise _Bad(
            "E_STEP_SCALE",
            f"no usable 'step_scale_m' ({step!r}) for source '{source}'; add 'step_scale_m' to the pickle",
        )
    recording_id = data.get("recording_id") or infer_recording_id(traj_id, source)
    parent = data.get("parent_traj_id") or traj_id
    seg_start = data.get("segment_start", 0)
    if not isinstance(recording_id, str) or not isinstance(parent, str) or not isinstance(seg_start, int):
        raise _Bad("E_KEY_TYPE", "'recording_id'/'parent_traj_id' must be strings, 'segment_start' an int")

    traj = BenchmarkTrajectory(
        id=traj_id,
        source=source,
        recording_id=recording_id,
        split=folder.parent.name,
        xy_m=xy,
        yaw_rad=yaw,
        frames_jpeg=[],
        step_scale_m=float(step),
        instructions=instructions,
        instruction_status=status,
        parent_traj_id=parent,
        segment_start=int(seg_start),
    )
    return traj, n, warnings


def _frames(folder: Path, n: int | None) -> list[Path]:
    jpgs = [p for p in folder.iterdir() if p.suffix.lower() == ".jpg" and not p.name.startswith(".")]
    odd = sorted(shown(p.name) for p in jpgs if frame_index(p.name) is None)
    if odd:
        names = ", ".join(odd[:3]) + (" ..." if len(odd) > 3 else "")
        raise _Bad(
            "E_FRAME_NAME",
            f"{len(odd)} frame file(s) not named <int>.jpg ({names}); the official loaders sort frames by "
            "int(stem) and crash on these; rename them 0.jpg .. {T-1}.jpg",
        )
    by_index = {frame_index(p.name): p for p in jpgs}
    want = n if n is not None else len(by_index)
    if want == 0:
        raise _Bad("E_FRAME_MISSING", "no frames (0.jpg ...)")
    missing = [i for i in range(want) if i not in by_index]
    if missing or len(by_index) != want:
        raise _Bad(
            "E_FRAME_COUNT",
            f"{len(by_index)} frames for {want} poses"
            + (f", missing {missing[:5]}" if missing else "")
            + "; write exactly 0.jpg .. {T-1}.jpg, one per row of 'position'",
        )
    return [by_index[i] for i in range(want)]


def scan_split(
    root: str | Path, split: str, *, default_style: str = "concise"
) -> tuple[list[_Entry], LcvnFolderReport]:
    """Validate every folder of ``root/split``; return the good ones and the report."""
    d = _split_dir(Path(root), split)
    report = LcvnFolderReport(root=str(root), split=split)
    entries: list[_Entry] = []
    for folder in sorted(p for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")):
        report.folders += 1
        record = f"{split}/{shown(folder.name)}"
        try:
            bad_name = id_problem(folder.name)
            if bad_name is not None:
                raise _Bad("E_FOLDER_NAME", f"{shown(folder.name)}: {bad_name}")
            pkl = folder / PICKLE_NAME
            if not pkl.is_file():
                raise _Bad(
                    "E_PICKLE_MISSING", f"no {PICKLE_NAME}; every trajectory folder needs one (or remove it)"
                )
            try:
                # mapped, not read: a 64 MB hostile pickle is refused after the part it runs
                data = safe_load(pkl, name=str(pkl))
                digest = sha256_file(pkl)
            except OSError as exc:
                raise _Bad("E_PICKLE_UNREADABLE", f"cannot read {PICKLE_NAME}: {exc.strerror}") from exc
            except LcvnError as exc:
                raise _Bad("E_PICKLE_UNREADABLE", str(exc)) from exc
            traj, n, warns = _parse(folder, data, default_style)
            paths = _frames(folder, n)
        except _Bad as bad:
            report.problems.append(Problem(code=bad.code, message=bad.message, record=record))
            continue
        except OSError as exc:
            report.problems.append(Problem(code="E_UNREADABLE", message=str(exc), record=record))
            continue
        report.warnings += [Problem(code="W_DELTA", message=w, record=record) for w in warns]
        report.inputs_sha256[folder.name] = digest
        report.ok += 1
        report.withheld += int(not traj.has_answers)
        report.per_source[traj.source] += 1
        entries.append(_Entry(traj, paths))
    return entries, report


def validate_split(root: str | Path, split: str, *, default_style: str = "concise") -> LcvnFolderReport:
    """Check every folder of a split without reading frames; the report lists all problems."""
    return scan_split(root, split, default_style=default_style)[1]


def _load_frames(
    root: str, entries: list[_Entry], report: LcvnFolderReport, strict: bool
) -> Iterator[BenchmarkTrajectory]:
    # Frame contents are checked here, as they are read, not in the validation pass: opening every
    # frame twice would double the cost of a read (see benchmarks/lcvn_folder_io.py).
    for e in entries:
        frames = []
        bad = None
        for p in e.frame_paths:
            try:
                data = p.read_bytes()
            except OSError as exc:
                raise SourceError(f"{p}: cannot read frame ({exc.strerror})") from exc
            if not data.startswith(_JPEG_MAGIC):
                bad = Problem(
                    code="E_FRAME_NOT_JPEG",
                    message=f"{p.name} is not a JPEG file; frames must be JPEG bytes",
                    record=f"{e.traj.split}/{e.traj.id}",
                )
                break
            frames.append(data)
        if bad is not None:
            if strict:
                raise ValidationFailed(source=root, problems=[bad])
            report.problems.append(bad)
            report.ok -= 1
            report.per_source[e.traj.source] -= 1
            report.withheld -= int(not e.traj.has_answers)
            continue
        e.traj.frames_jpeg = frames
        yield e.traj


def read_split(
    root: str | Path,
    split: str,
    *,
    strict: bool = True,
    report: LcvnFolderReport | None = None,
    default_style: str = "concise",
) -> Iterator[BenchmarkTrajectory]:
    """Trajectories of ``root/split``, in folder-name order, with their frames (JPEG bytes unchanged).

    All folders are validated when this is called (not when iteration starts); frame contents (JPEG
    bytes) are checked as they are read: in ``strict`` mode a non-JPEG frame raises then. ``strict``: any bad
    folder raises one ``ValidationFailed`` listing them all; otherwise bad folders are skipped and
    listed in ``report`` (pass an ``LcvnFolderReport`` to receive it). ``default_style`` is the style
    a bare ``instruction`` is filed under when the pickle has no ``instructions`` dict. Source comes
    from the pickle's ``source`` key or else the id prefix; a test split published without answers
    yields trajectories with ``xy_m``/``yaw_rad`` None and only the frames present.
    """
    entries, rep = scan_split(root, split, default_style=default_style)
    if report is not None:
        report.__dict__.update(rep.__dict__)
        rep = report
    if strict and rep.problems:
        raise ValidationFailed(source=str(root), problems=rep.problems[:50], total=len(rep.problems))
    return _load_frames(str(root), entries, rep, strict)
