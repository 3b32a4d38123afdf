"""Write benchmark trajectories as LCVN folders that the official loaders read unchanged.

Per trajectory: frames ``0.jpg`` .. ``{T-1}.jpg`` (the JPEG bytes as given, never re-encoded) and
``traj_data.pkl`` with the required keys exactly typed (``position`` (T,2) float64 metres, ``yaw``
(T,) float64, ``delta`` (T-1,3) float64 world-frame, ``instruction`` str) plus this project's keys.
Each folder is written into a hidden temporary folder and renamed into place, so a killed writer
leaves whole folders only (readers skip hidden folders). Pickles load under numpy 1.x and 2.x.
"""

from __future__ import annotations

import os
import shutil
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.atomic import temp_dir_beside
from lcvn_bench.errors import Problem, UsageError, ValidationFailed
from lcvn_bench.geometry import world_deltas
from lcvn_bench.lcvnfmt.common import FORMAT_VERSION, PICKLE_NAME, check_traj_id
from lcvn_bench.records import STYLES, BenchmarkTrajectory
from lcvn_bench.safepickle import safe_dumps

_JPEG_MAGIC = b"\xff\xd8"


@dataclass
class WriteReport:
    root: str
    split: str
    primary_style: str
    written: int = 0
    replaced: int = 0  # folders that existed and were replaced
    withheld: int = 0  # written without answers (start frame + instruction only)
    per_source: Counter[str] = field(default_factory=Counter)
    fallbacks: dict[str, str] = field(default_factory=dict)  # id -> style used for 'instruction'
    problems: list[Problem] = field(default_factory=list)  # trajectories not written

    def to_dict(self) -> dict[str, Any]:
        return {
            "root": self.root,
            "split": self.split,
            "primary_style": self.primary_style,
            "written": self.written,
            "replaced": self.replaced,
            "withheld": self.withheld,
            "per_source": dict(sorted(self.per_source.items())),
            "fallbacks": dict(sorted(self.fallbacks.items())),
            "problems": [p.render(self.root) for p in self.problems],
        }


class _Skip(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def _pick_instruction(t: BenchmarkTrajectory, primary_style: str) -> tuple[str, str]:
    for style in (primary_style, *STYLES, *sorted(t.instructions)):
        text = t.instructions.get(style)
        if isinstance(text, str) and text.strip():
            return style, text
    raise _Skip("E_NO_INSTRUCTION", "no non-empty instruction in any style; the official loaders need one")


def traj_pickle(t: BenchmarkTrajectory, primary_style: str = "concise") -> tuple[dict[str, Any], str]:
    """The ``traj_data.pkl`` dict of one trajectory and the style used for ``instruction``."""
    style, text = _pick_instruction(t, primary_style)
    data: dict[str, Any] = {}
    if t.has_answers:
        xy = np.ascontiguousarray(np.asarray(t.xy_m, dtype=np.float64).reshape(-1, 2))
        yaw = np.ascontiguousarray(np.asarray(t.yaw_rad, dtype=np.float64).reshape(-1))
        if len(xy) == 0 or len(yaw) != len(xy):
            raise _Skip("E_SHAPE", f"xy_m has {len(xy)} rows and yaw_rad {len(yaw)}; need T >= 1 of each")
        if len(t.frames_jpeg) != len(xy):
            raise _Skip("E_FRAME_COUNT", f"{len(t.frames_jpeg)} frames for {len(xy)} poses")
        if not (np.all(np.isfinite(xy)) and np.all(np.isfinite(yaw))):
            raise _Skip("E_NOT_FINITE", "xy_m or yaw_rad holds NaN or infinite values")
        data["position"] = xy
        data["yaw"] = yaw
        data["delta"] = np.ascontiguousarray(world_deltas(xy, yaw))
    else:
        data["answers_withheld"] = True
    data["instruction"] = text
    data["instructions"] = {k: v for k, v in t.instructions.items() if isinstance(v, str) and v.strip()}
    data["instruction_status"] = {k: v for k, v in t.instruction_status.items() if k in data["instructions"]}
    data["instruction_style"] = style
    data["source"] = t.source
    data["recording_id"] = t.recording_id
    data["step_scale_m"] = float(t.step_scale_m)
    data["parent_traj_id"] = t.parent_traj_id or t.id
    if t.has_answers:  # withheld: where it starts in its parent would place it among its neighbours
        data["segment_start"] = int(t.segment_start)
    data["lcvn_bench_format"] = FORMAT_VERSION
    return data, style


def _write_folder(split_dir: Path, t: BenchmarkTrajectory, data: dict[str, Any]) -> bool:
    """Write one folder atomically; True when it replaced an existing one."""
    target = split_dir / t.id
    tmp = temp_dir_beside(target)
    try:
        for i, jpg in enumerate(t.frames_jpeg):
            (tmp / f"{i}.jpg").write_bytes(jpg)
        with open(tmp / PICKLE_NAME, "wb") as f:
            f.write(safe_dumps(data))
            f.flush()
            os.fsync(f.fileno())
        replaced = target.exists()
        if replaced:
            old = temp_dir_beside(target, suffix=".old")
            os.replace(target, old / "x")
            os.replace(tmp, target)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, target)
        return replaced
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_split(
    root: str | Path,
    split: str,
    trajectories: Iterable[BenchmarkTrajectory],
    *,
    primary_style: str = "concise",
    strict: bool = True,
) -> WriteReport:
    """Write ``trajectories`` as ``root/split/{id}/`` folders; return what was written.

    ``instruction`` holds the ``primary_style`` text, or the first other style that has text (listed
    in ``report.fallbacks``). A trajectory without answers (``xy_m`` None, a test split published
    without poses) is written with its frames and instructions and ``answers_withheld: True``.
    Trajectories that cannot be written (no instruction, frames/poses mismatch, bad id, non-JPEG
    frame, duplicate id) are skipped and listed; with ``strict`` a ``ValidationFailed`` listing them is
    raised after the good ones are written.
    """
    if primary_style not in STYLES:
        raise UsageError(f"unknown instruction style '{primary_style}'", hint=f"use one of {STYLES}")
    split_dir = Path(root) / split
    split_dir.mkdir(parents=True, exist_ok=True)
    report = WriteReport(root=str(root), split=split, primary_style=primary_style)
    seen: set[str] = set()
    for t in trajectories:
        try:
            why = check_traj_id(t.id)
            if why:
                raise _Skip("E_ID", f"cannot be a folder name: {why}")
            if t.id in seen:
                raise _Skip("E_DUPLICATE_ID", "the id appears twice in this split")
            if not t.frames_jpeg:
                raise _Skip("E_FRAME_MISSING", "no frames")
            for i, jpg in enumerate(t.frames_jpeg):
                if not isinstance(jpg, (bytes, bytearray)) or not bytes(jpg[:2]) == _JPEG_MAGIC:
                    raise _Skip("E_FRAME_NOT_JPEG", f"frame {i} is not JPEG bytes")
            data, style = traj_pickle(t, primary_style)
        except _Skip as skip:
            report.problems.append(Problem(code=skip.code, message=skip.message, record=f"{split}/{t.id}"))
            continue
        seen.add(t.id)
        report.replaced += int(_write_folder(split_dir, t, data))
        report.written += 1
        report.withheld += int(not t.has_answers)
        report.per_source[t.source] += 1
        if style != primary_style:
            report.fallbacks[t.id] = style
    if strict and report.problems:
        raise ValidationFailed(source=str(root), problems=report.problems[:50], total=len(report.problems))
    return report
