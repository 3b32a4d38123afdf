"""Validation of an episode's imagination block: one-step / rollout entries, frame paths, PNG files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lcvn_bench.scoring.images import check_png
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
        except (OSError, RuntimeError):
            c.add("E_PATH_MISSING", f"path {p!r} cannot be resolved (symlink loop?)", line, eid, jpath)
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
        if not real.is_file():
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
        return real


def _check_imagination(
    block: Any,
    spec: ImaginationSpec,
    n_frames: int,
    line: int,
    eid: str,
    c: _Collector,
    paths: _PathChecker,
    ep: EpisodePrediction,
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
    one = block.get("one_step")
    if not spec.one_step:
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
            f'one_step must be a list of {{"t", "frame"}} for t in {k}..{n_frames - 1}',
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
            if not k <= t <= n_frames - 1:
                c.add(
                    "E_ONESTEP_T_RANGE",
                    f"t = {t} is outside {k}..{n_frames - 1} (context {k}, T = {n_frames})",
                    line,
                    eid,
                    jp + ".t",
                )
                continue
            p = paths.check(item["frame"], line, eid, jp + ".frame")
            if p is not None:
                got[t] = p
        missing = [t for t in range(k, n_frames) if t not in seen]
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
    if n_frames < k + n:
        if ro is not None:
            c.add(
                "E_ROLLOUT_UNEXPECTED",
                f"T = {n_frames} < k + n = {k + n}: this episode has no rollout; omit it or use null",
                line,
                eid,
                "$.imagination.rollout",
            )
        return
    if ro is None:
        c.add(
            "E_ROLLOUT_MISSING",
            f"rollout of {n} frames is required (T = {n_frames} >= k + n = {k + n})",
            line,
            eid,
            "$.imagination.rollout",
        )
        return
    if not isinstance(ro, list) or len(ro) != n:
        c.add(
            "E_ROLLOUT_LENGTH",
            f"rollout must be a list of exactly {n} frame paths, got "
            + (str(len(ro)) if isinstance(ro, list) else _type_name(ro)),
            line,
            eid,
            "$.imagination.rollout",
        )
        return
    out = [paths.check(p, line, eid, f"$.imagination.rollout[{i}]") for i, p in enumerate(ro)]
    if all(p is not None for p in out):
        ep.rollout = [p for p in out if p is not None]
