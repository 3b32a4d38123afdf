"""Shared pieces of predictions validation: format constants, parsed records, the problem collector."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import Problem
from lcvn_bench.scoring.jsonl import MAX_INTEGER_DIGITS, HugeInt

PREDICTIONS_FORMAT = "lcvn-bench/predictions"
FORMAT_VERSION = 1
HEADER_KEYS = {"format", "format_version", "split", "method", "imagination", "extra"}
HEADER_REQUIRED = ("format", "format_version", "split", "method")
METHOD_KEYS = {
    "name", "team", "authors", "contact", "url", "paper", "description", "uses_external_data",
    "tracks",  # the tracks it competes in: navigation, imagination (docs/leaderboard.md)
    "trained_on",  # what it learned from: a training record (scoring.heldout) or null (unknown)
}  # fmt: skip
TRACK_NAMES = ("navigation", "imagination")
IMAG_HEADER_KEYS = ("context_frames", "one_step", "rollout_steps")
EPISODE_KEYS = {"id", "actions", "stop", "imagination", "extra"}
EPISODE_IMAG_KEYS = {"one_step", "rollout", "extra"}
_NUMERIC_KEYS = frozenset({"actions"})  # overflow checked by _check_actions with numpy


@dataclass(frozen=True)
class ImaginationSpec:
    context_frames: int
    one_step: bool
    rollout_steps: int


@dataclass
class EpisodePrediction:
    id: str
    line: int
    actions: np.ndarray  # (L, 3) float64
    stop: bool
    one_step: dict[int, Path] | None = None  # GT index t -> frame file
    rollout: list[Path] | None = None  # entry i (0-based); its GT index: targets.TargetRules


@dataclass
class Predictions:
    path: Path
    sha256: str
    header: dict[str, Any]
    imagination: ImaginationSpec | None
    episodes: dict[str, EpisodePrediction] = field(default_factory=dict)
    #: resolved frame file -> (the path as written, its JSON path), for messages about the file
    frame_refs: dict[Path, tuple[str, str]] = field(default_factory=dict)
    #: the header's training record, read from its file when the header holds a reference
    trained_on: dict[str, Any] | None = None


class _Collector:
    def __init__(self, cap: int) -> None:
        self.cap = cap
        self.items: list[Problem] = []
        self.total = 0

    def add(
        self,
        code: str,
        message: str,
        line: int | None = None,
        record: str | None = None,
        path: str | None = None,
    ) -> None:
        self.total += 1
        if len(self.items) < self.cap:
            rec = None if record is None else printable(record)
            self.items.append(
                Problem(code=code, message=printable(message), line=line, record=rec, path=path)
            )

    def add_many(self, code: str, message: str, first_line: int, count: int) -> None:
        """``count`` problems of one kind on consecutive lines (e.g. a run of blank lines)."""
        for i in range(min(count, max(0, self.cap - len(self.items)))):
            self.items.append(Problem(code=code, message=message, line=first_line + i))
        self.total += count


def _is_number(v: Any) -> bool:
    return type(v) is float or type(v) is int


def _type_name(v: Any) -> str:
    if isinstance(v, HugeInt):
        return f"an integer of {v.digits} digits (more than {MAX_INTEGER_DIGITS})"
    return {bool: "boolean", str: "string", type(None): "null", list: "array", dict: "object"}.get(
        type(v), type(v).__name__
    )


def printable(text: str) -> str:
    """``text`` as it can be printed on any terminal: escaped (repr) when it holds a control
    character, a lone surrogate or anything else a UTF-8 stream cannot carry."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return ascii(text)
    return text if text.isprintable() else repr(text)
