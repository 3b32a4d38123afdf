"""Validation of an episode's imagination block: one-step / rollout entries, frame paths, PNG files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lcvn_bench.scoring.images import check_png
from lcvn_bench.scoring.targets import TargetRules
from lcvn_bench.scoring.validate_common import (
    EPISODE_IMAG_KEYS,
    EpisodePrediction,
    ImaginationSpec,
    _Collector,
    _type_name,
)


class _PathChecker:
    def __init__(self, base: Path, c: _Collector) -> None:
        self.base = base
        self.base_real = base.resolve()
        self.c = c
        self.used: dict[Path, tuple[int, str]] = {}
        self.refs: dict[Path, tuple[str, str]] = {}  # resolved -> (as written, JSON path)

    def check(self, p: Any, line: int, eid: str, jpath: str) -> Path | None:
        c = self.c
        if not isinstance(p, str) or not p:
            c.add(
                "E_PATH_TYPE",
                f"frame must be a non-empty relative path string, got {_type_name(p)}",
                line,
                eid,
                jpath,
            )
            return None
        if "\\" in p:
            c.add(
                "E_PATH_BACKSLASH", f"path {p!r} contains a backslash; use '/' separators", line, eid, jpath
            )
            return None
        if p.startswith("/") or (len(p) > 1 and p[1] == ":"):
            c.add(
                "E_PATH_ABSOLUTE",
                f"path {p!r} is absolute; give it relative to the predictions file's directory",
                line,
                eid,
                jpath,
            )
            return None
        bad = _unusable(p)
        if bad:
            c.add("E_PATH_INVALID", f"path {p!r} {bad}; use plain file names", line, eid, jpath)
            return None
        if ".." in p.split("/"):
            c.add(
                "E_PATH_DOTDOT",
                f"path {p!r} contains '..'; keep frames under the predictions file's directory",
                line,
                eid,
                jpath,
            )
            return None
        full = self.base / p
        try:
            real = full.resolve()
            is_file = real.is_file()
        except (OSError, RuntimeError, ValueError) as exc:
            why = getattr(exc, "strerror", None) or "symlink loop?"
            c.add("E_PATH_MISSING", f"path {p!r} cannot be resolved ({why})", line, eid, jpath)
            return None
        if real != self.base_real and self.base_real not in real.parents:
            c.add(
                "E_PATH_ESCAPE",
                f"path {p!r} resolves outside the predictions directory (symlink); copy the file in",
                line,
                eid,
                jpath,
            )
            return None
        if not is_file:
            c.add("E_PATH_MISSING", f"frame file {p!r} does not exist", line, eid, jpath)
            return None
        if real in self.used:
            l0, e0 = self.used[real]
            c.add(
                "E_PATH_REUSED",
                f"frame file {p!r} is already used by id={e0} (line {l0}); write one file per frame",
                line,
                eid,
                jpath,
            )
            return None
        self.used[real] = (line, eid)
        problem = check_png(real)
        if problem is not None:
            code, msg = problem
            c.add(code, f"{p}: {msg}", line, eid, jpath)
            return None
        self.refs[real] = (p, jpath)
        return real


_MAX_NAME = 255  # bytes of one path component (NAME_MAX on Linux, macOS and Windows)
_MAX_PATH = 1024  # bytes of the whole relative path


def _unusable(p: str) -> str | None:
    """Why a relative path string cannot name a file on any platform, checked before the file
    system sees it (a NUL byte, a lone surrogate or a 300-character name would raise there)."""
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in p):
        return "contains a control character (e.g. a NUL byte)"
    try:
        b = p.encode("utf-8")
    except UnicodeEncodeError:
        return "is not valid Unicode (a lone surrogate)"
    if len(b) > _MAX_PATH:
        return f"is {len(b)} bytes long (at most {_MAX_PATH})"
    longest = max((len(part.encode("utf-8")) for part in p.split("/")), default=0)
    if longest > _MAX_NAME:
        return f"has a {longest}-byte file name (at most {_MAX_NAME})"
    return None


def _check_imagination(
    block: Any,
    spec: ImaginationSpec,
    n_frames: int,
    line: int,
    eid: str,
    c: _Collector,
    paths: _PathChecker,
    ep: EpisodePrediction,
    rules: TargetRules,
    track: str = "both",
) -> None:
    if not isinstance(block, dict):
        c.add(
            "E_IMAG_TYPE",
            f"imagination must be an object, got {_type_name(block)}",
            line,
            eid,
            "$.imagination",
        )
        return
    for k in sorted(set(block) - EPISODE_IMAG_KEYS):
        c.add(
            "E_EPISODE_UNKNOWN_KEY",
            f"unknown key {k!r} in imagination; allowed: {', '.join(sorted(EPISODE_IMAG_KEYS))}",
            line,
            eid,
            f"$.imagination.{k}",
        )
    k = spec.context_frames
    want = rules.one_step_required(k, n_frames)
    one = block.get("one_step")
    if track == "imagination":
        # the imagination part of a blind split: one-step frames would need the private GT frames as
        # context, so only rollouts are scored there
        if one is not None and one != []:
            c.add(
                "E_ONESTEP_NOT_IN_TRACK",
                "this episode is in the imagination part of a blind split, which scores rollouts only; "
                "give one_step: null",
                line,
                eid,
                "$.imagination.one_step",
            )
    elif not spec.one_step:
        if one is not None:
            c.add(
                "E_ONESTEP_UNDECLARED",
                "one_step frames given but the header declares one_step: false",
                line,
                eid,
                "$.imagination.one_step",
            )
    elif not isinstance(one, list):
        c.add(
            "E_ONESTEP_MISSING",
            f'one_step must be a list of {{"t", "frame"}} for t in {want.start}..{n_frames - 1}',
            line,
            eid,
            "$.imagination.one_step",
        )
    else:
        got: dict[int, Path] = {}
        seen: set[int] = set()
        for i, item in enumerate(one):
            jp = f"$.imagination.one_step[{i}]"
            if not isinstance(item, dict) or set(item) != {"t", "frame"}:
                c.add(
                    "E_ONESTEP_ENTRY",
                    "each one_step entry must be an object with exactly 't' and 'frame'",
                    line,
                    eid,
                    jp,
                )
                continue
            t = item["t"]
            if type(t) is not int:
                c.add("E_ONESTEP_T_TYPE", f"t must be an integer, got {_type_name(t)}", line, eid, jp + ".t")
                continue
            if t in seen:
                c.add("E_ONESTEP_DUPLICATE_T", f"t = {t} appears twice", line, eid, jp + ".t")
                continue
            seen.add(t)
            if t not in want:
                c.add(
                    "E_ONESTEP_T_RANGE",
                    f"t = {t} is outside {want.start}..{n_frames - 1} (context {k}, T = {n_frames})",
                    line,
                    eid,
                    jp + ".t",
                )
                continue
            p = paths.check(item["frame"], line, eid, jp + ".frame")
            if p is not None:
                got[t] = p
        missing = [t for t in want if t not in seen]
        if missing:
            c.add(
                "E_ONESTEP_MISSING_T",
                f"{len(missing)} one-step frame(s) missing, first t: {missing[:10]}",
                line,
                eid,
                "$.imagination.one_step",
            )
        ep.one_step = got
    n = spec.rollout_steps
    ro = block.get("rollout")
    n_ro = rules.rollout_length(k, n, n_frames)
    rule = (
        f"k + n = {k + n}"
        if rules.fixed_start is None
        else f"rollouts start at GT index {rules.fixed_start} under {rules.protocol}"
    )
    if not n_ro:
        if ro is not None:
            c.add(
                "E_ROLLOUT_UNEXPECTED",
                f"T = {n_frames}, {rule}: this episode has no rollout; omit it or use null",
                line,
                eid,
                "$.imagination.rollout",
            )
        return
    if ro is None:
        c.add(
            "E_ROLLOUT_MISSING",
            f"rollout of {n_ro} frames is required (T = {n_frames}, {rule})",
            line,
            eid,
            "$.imagination.rollout",
        )
        return
    if not isinstance(ro, list) or len(ro) != n_ro:
        c.add(
            "E_ROLLOUT_LENGTH",
            f"rollout must be a list of exactly {n_ro} frame paths (T = {n_frames}, {rule}), got "
            + (str(len(ro)) if isinstance(ro, list) else _type_name(ro)),
            line,
            eid,
            "$.imagination.rollout",
        )
        return
    out = [paths.check(p, line, eid, f"$.imagination.rollout[{i}]") for i, p in enumerate(ro)]
    if all(p is not None for p in out):
        ep.rollout = [p for p in out if p is not None]
