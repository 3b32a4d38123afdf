"""Validation of a predictions.jsonl file (format version 1) against a manifest.

Every problem found is collected (up to the protocol's cap, with the total counted), each naming the
line, the episode id, the JSON path, a stable error code and the fix; the file is then rejected as a
whole with ``ValidationFailed`` (exit 2). Nothing is silently dropped or repaired.
"""

from __future__ import annotations

import json
import math
import stat
from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import Problem, ValidationFailed
from lcvn_bench.hashing import sha256_bytes
from lcvn_bench.records import SPLITS
from lcvn_bench.scoring.images import check_png
from lcvn_bench.scoring.jsonl import StrictJsonError, loads_strict
from lcvn_bench.scoring.protocol import load_protocol

PREDICTIONS_FORMAT = "lcvn-bench/predictions"
FORMAT_VERSION = 1
HEADER_KEYS = {"format", "format_version", "split", "method", "imagination", "extra"}
HEADER_REQUIRED = ("format", "format_version", "split", "method")
METHOD_KEYS = {"name", "team", "authors", "contact", "url", "paper", "description", "uses_external_data"}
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
    rollout: list[Path] | None = None  # entry i (0-based) is GT index k + i


@dataclass
class Predictions:
    path: Path
    sha256: str
    header: dict[str, Any]
    imagination: ImaginationSpec | None
    episodes: dict[str, EpisodePrediction] = field(default_factory=dict)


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
            self.items.append(Problem(code=code, message=message, line=line, record=record, path=path))


def _is_number(v: Any) -> bool:
    return type(v) is float or type(v) is int


def _type_name(v: Any) -> str:
    return {bool: "boolean", str: "string", type(None): "null", list: "array", dict: "object"}.get(
        type(v), type(v).__name__
    )


def _read_bytes(path: Path, max_bytes: int) -> bytes:
    src = str(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ValidationFailed(
            src, [Problem("E_FILE_MISSING", "file does not exist; check the path")]
        ) from None
    except OSError as exc:
        raise ValidationFailed(
            src, [Problem("E_FILE_UNREADABLE", f"cannot stat the file ({exc.strerror})")]
        ) from None
    if not stat.S_ISREG(st.st_mode):
        raise ValidationFailed(
            src, [Problem("E_FILE_UNREADABLE", "not a regular file; pass the predictions.jsonl file")]
        )
    if st.st_size > max_bytes:
        raise ValidationFailed(
            src,
            [
                Problem(
                    "E_FILE_TOO_LARGE",
                    f"file is {st.st_size} bytes, the limit is {max_bytes}; keep frames in PNG files",
                )
            ],
        )
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValidationFailed(
            src, [Problem("E_FILE_UNREADABLE", f"cannot read the file ({exc.strerror}); check permissions")]
        ) from None
    if not data:
        raise ValidationFailed(src, [Problem("E_FILE_EMPTY", "file is empty; line 1 must be the header")])
    if data.startswith(b"\xef\xbb\xbf"):
        raise ValidationFailed(
            src,
            [
                Problem(
                    "E_FILE_BOM",
                    "file starts with a UTF-8 byte order mark; save it as UTF-8 without BOM",
                    line=1,
                )
            ],
        )
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ValidationFailed(
            src,
            [
                Problem(
                    "E_FILE_NOT_UTF8",
                    f"byte {exc.start} is not valid UTF-8; save the file as UTF-8",
                    line=line,
                )
            ],
        ) from None
    return data


def _check_method(m: Any, c: _Collector) -> None:
    if not isinstance(m, dict):
        c.add("E_HEADER_TYPE", f"method must be an object, got {_type_name(m)}", 1, path="$.method")
        return
    for k in sorted(set(m) - METHOD_KEYS):
        c.add(
            "E_HEADER_UNKNOWN_KEY",
            f"unknown key {k!r} in method; allowed: {', '.join(sorted(METHOD_KEYS))} "
            "(put anything else in header 'extra')",
            1,
            path=f"$.method.{k}",
        )
    name = m.get("name")
    if not isinstance(name, str) or not name.strip():
        c.add(
            "E_HEADER_MISSING_KEY" if "name" not in m else "E_HEADER_TYPE",
            "method.name is required and must be a non-empty string",
            1,
            path="$.method.name",
        )
    for k in ("team", "contact", "url", "paper", "description"):
        if k in m and m[k] is not None and not isinstance(m[k], str):
            c.add(
                "E_HEADER_TYPE",
                f"method.{k} must be a string or null, got {_type_name(m[k])}",
                1,
                path=f"$.method.{k}",
            )
    a = m.get("authors")
    if (
        a is not None
        and not isinstance(a, str)
        and not (isinstance(a, list) and all(isinstance(x, str) for x in a))
    ):
        c.add(
            "E_HEADER_TYPE",
            "method.authors must be a string, a list of strings or null",
            1,
            path="$.method.authors",
        )
    u = m.get("uses_external_data")
    if u is not None and not isinstance(u, bool):
        c.add(
            "E_HEADER_TYPE",
            f"method.uses_external_data must be true, false or null, got {_type_name(u)}",
            1,
            path="$.method.uses_external_data",
        )


def _check_header(h: Any, split: str, c: _Collector) -> ImaginationSpec | None:
    for k in sorted(set(h) - HEADER_KEYS):
        c.add(
            "E_HEADER_UNKNOWN_KEY",
            f"unknown header key {k!r}; allowed: {', '.join(sorted(HEADER_KEYS))} "
            "(put anything else in 'extra')",
            1,
            path=f"$.{k}",
        )
    for k in HEADER_REQUIRED:
        if k not in h:
            c.add("E_HEADER_MISSING_KEY", f"header lacks {k!r}", 1, path=f"$.{k}")
    if "format" in h and h["format"] != PREDICTIONS_FORMAT:
        c.add("E_HEADER_FORMAT", f"format must be {PREDICTIONS_FORMAT!r}", 1, path="$.format")
    if "format_version" in h:
        fv = h["format_version"]
        if type(fv) is not int:
            c.add(
                "E_HEADER_TYPE",
                f"format_version must be the integer {FORMAT_VERSION}",
                1,
                path="$.format_version",
            )
        elif fv != FORMAT_VERSION:
            c.add(
                "E_FORMAT_VERSION",
                f"format_version {fv} is not supported; this scorer reads version {FORMAT_VERSION}",
                1,
                path="$.format_version",
            )
    if "split" in h:
        s = h["split"]
        if not isinstance(s, str):
            c.add("E_HEADER_TYPE", f"split must be a string, got {_type_name(s)}", 1, path="$.split")
        elif s not in SPLITS:
            c.add(
                "E_SPLIT_UNKNOWN", f"unknown split {s!r}; use one of {', '.join(SPLITS)}", 1, path="$.split"
            )
        elif s != split:
            c.add(
                "E_SPLIT_MISMATCH",
                f"predictions are for split {s!r} but split {split!r} is being scored; "
                f"predict {split!r} or score with --split {s}",
                1,
                path="$.split",
            )
    if "method" in h:
        _check_method(h["method"], c)
    if "extra" in h and not isinstance(h["extra"], dict):
        c.add("E_HEADER_TYPE", "extra must be an object", 1, path="$.extra")
    im = h.get("imagination")
    if im is None:
        return None
    if not isinstance(im, dict):
        c.add(
            "E_HEADER_TYPE",
            f"imagination must be null or an object, got {_type_name(im)}",
            1,
            path="$.imagination",
        )
        return None
    ok = True
    for k in sorted(set(im) - set(IMAG_HEADER_KEYS)):
        c.add(
            "E_HEADER_UNKNOWN_KEY",
            f"unknown key {k!r} in imagination; allowed: {', '.join(IMAG_HEADER_KEYS)}",
            1,
            path=f"$.imagination.{k}",
        )
        ok = False
    for k in IMAG_HEADER_KEYS:
        if k not in im:
            c.add("E_HEADER_MISSING_KEY", f"imagination lacks {k!r}", 1, path=f"$.imagination.{k}")
            ok = False
    lo, hi = load_protocol().limits["context_frames_range"]
    k_ = im.get("context_frames")
    if "context_frames" in im:
        if type(k_) is not int:
            c.add(
                "E_HEADER_TYPE",
                "imagination.context_frames must be an integer",
                1,
                path="$.imagination.context_frames",
            )
            ok = False
        elif not lo <= k_ <= hi:
            c.add(
                "E_IMAG_CONTEXT_RANGE",
                f"context_frames {k_} is outside {lo}..{hi}",
                1,
                path="$.imagination.context_frames",
            )
            ok = False
    if "one_step" in im and not isinstance(im["one_step"], bool):
        c.add("E_HEADER_TYPE", "imagination.one_step must be true or false", 1, path="$.imagination.one_step")
        ok = False
    n = im.get("rollout_steps")
    if "rollout_steps" in im:
        if type(n) is not int:
            c.add(
                "E_HEADER_TYPE",
                "imagination.rollout_steps must be an integer",
                1,
                path="$.imagination.rollout_steps",
            )
            ok = False
        elif n < 1:
            c.add(
                "E_IMAG_ROLLOUT_RANGE",
                f"rollout_steps {n} must be >= 1",
                1,
                path="$.imagination.rollout_steps",
            )
            ok = False
    return ImaginationSpec(int(k_), bool(im["one_step"]), int(n)) if ok else None  # type: ignore[arg-type]


def _check_actions(a: Any, line: int, eid: str, c: _Collector, lim: Mapping[str, Any]) -> np.ndarray | None:
    if not isinstance(a, list):
        c.add(
            "E_ACTIONS_TYPE",
            f"actions must be a list of [dx, dy, dyaw] triples, got {_type_name(a)}",
            line,
            eid,
            "$.actions",
        )
        return None
    if len(a) > lim["max_actions"]:
        c.add(
            "E_ACTIONS_TOO_LONG",
            f"{len(a)} actions; at most {lim['max_actions']} are allowed",
            line,
            eid,
            "$.actions",
        )
        return None
    # Fast path: all rows are 3-lists of int/float (checked at C speed); details only on failure.
    arr = None
    if (not a or (set(map(type, a)) == {list} and set(map(len, a)) == {3})) and set(
        map(type, chain.from_iterable(a))
    ) <= {float, int}:
        try:
            arr = np.array(a, dtype=np.float64).reshape(-1, 3)
        except OverflowError:
            arr = None
    if arr is None and not _explain_actions(a, line, eid, c):
        return None
    if arr is None:
        arr = np.array(a, dtype=np.float64).reshape(-1, 3)
    if len(arr) and not np.isfinite(arr).all():
        i, j = (int(v) for v in np.argwhere(~np.isfinite(arr))[0])
        c.add(
            "E_JSON_OVERFLOW",
            "number overflows to infinity in float64; write a finite number",
            line,
            eid,
            f"$.actions[{i}][{j}]",
        )
        return None
    if len(arr):
        over_yaw = np.nonzero(np.abs(arr[:, 2]) > lim["max_abs_dyaw_rad"])[0]
        for i in over_yaw[:5]:
            c.add(
                "E_DYAW_RANGE",
                f"|dyaw| = {abs(arr[i, 2]):.6g} rad exceeds pi; wrap it to [-pi, pi]",
                line,
                eid,
                f"$.actions[{i}][2]",
            )
        long_step = np.nonzero(np.hypot(arr[:, 0], arr[:, 1]) > lim["max_step_m"])[0]
        for i in long_step[:5]:
            c.add(
                "E_STEP_TOO_LONG",
                f"step length {np.hypot(arr[i, 0], arr[i, 1]):.6g} m exceeds {lim['max_step_m']} m; "
                "actions are metres per step",
                line,
                eid,
                f"$.actions[{i}]",
            )
        if len(over_yaw) or len(long_step):
            return None
    return arr


def _explain_actions(a: list[Any], line: int, eid: str, c: _Collector) -> bool:
    """Report every bad action value; True when none was found."""
    bad = False
    for i, row in enumerate(a):
        if type(row) is not list or len(row) != 3:
            c.add(
                "E_ACTION_SHAPE",
                f"action {i} must be a list of exactly 3 numbers [dx, dy, dyaw], got "
                + (_type_name(row) if type(row) is not list else f"{len(row)} values"),
                line,
                eid,
                f"$.actions[{i}]",
            )
            bad = True
            continue
        for j, v in enumerate(row):
            if not _is_number(v):
                code = "E_NUMBER_BOOL" if isinstance(v, bool) else "E_NUMBER_TYPE"
                c.add(
                    code,
                    f"expected a number, got {_type_name(v)}; write a JSON number",
                    line,
                    eid,
                    f"$.actions[{i}][{j}]",
                )
                bad = True
            elif type(v) is int:
                try:
                    fv = float(v)
                except OverflowError:
                    fv = math.inf
                if not math.isfinite(fv):
                    c.add(
                        "E_NUMBER_NONFINITE",
                        "integer too large for float64",
                        line,
                        eid,
                        f"$.actions[{i}][{j}]",
                    )
                    bad = True
    return not bad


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


def _unknown_id_message(eid: str, manifest: Mapping[str, Any]) -> tuple[str, str]:
    tid = eid.split("#", 1)[0]
    for split, ids in (manifest.get("other_split_ids") or {}).items():
        if tid in set(ids):
            return (
                "E_ID_OTHER_SPLIT",
                f"id {eid!r} belongs to split {split!r}, not {manifest['split']!r}; "
                f"predict the episodes of {manifest['split']!r}",
            )
    for e in manifest.get("excluded", []):
        if e["id"] == tid:
            return (
                "E_ID_EXCLUDED",
                f"trajectory {tid!r} is excluded from the benchmark ({e['reason']}); drop this episode",
            )
    if tid in manifest["trajectories"]:
        return (
            "E_ID_UNKNOWN",
            f"trajectory {tid!r} has no episode for style {eid.split('#', 1)[1] if '#' in eid else '?'!r}",
        )
    return (
        "E_ID_UNKNOWN",
        f"id {eid!r} is not an episode of split {manifest['split']!r}; ids are '<trajectory_id>#<style>'",
    )


def read_predictions(path: str | Path, manifest: Mapping[str, Any]) -> Predictions:
    """Parse and validate a predictions file; raise ``ValidationFailed`` listing every problem."""
    path = Path(path)
    lim = load_protocol().limits
    data = _read_bytes(path, int(lim["max_file_bytes"]))
    c = _Collector(int(lim["max_problems_listed"]))
    src = str(path)
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()  # one final newline is allowed
    ep_index = {e["id"]: e for e in manifest["episodes"]}
    trajs = manifest["trajectories"]
    header: dict[str, Any] | None = None
    spec: ImaginationSpec | None = None
    header_ok = False
    paths = _PathChecker(path.parent, c)
    preds = Predictions(path=path, sha256=sha256_bytes(data), header={}, imagination=None)
    first_line: dict[str, int] = {}
    for no, raw in enumerate(lines, start=1):
        if len(raw) > lim["max_line_bytes"]:
            c.add("E_LINE_TOO_LARGE", f"line is {len(raw)} bytes, the limit is {lim['max_line_bytes']}", no)
            continue
        if not raw.strip():
            c.add("E_BLANK_LINE", "blank line; only one final newline is allowed, remove empty lines", no)
            continue
        try:
            obj = loads_strict(raw.decode("utf-8"), _NUMERIC_KEYS)
        except StrictJsonError as exc:
            c.add(exc.code, exc.message, no)
            continue
        except json.JSONDecodeError as exc:
            c.add("E_JSON_INVALID", f"invalid JSON at column {exc.colno}: {exc.msg}", no)
            continue
        except RecursionError:
            c.add("E_JSON_INVALID", "JSON nested too deeply", no)
            continue
        if not isinstance(obj, dict):
            c.add("E_NOT_OBJECT", f"each line must be a JSON object, got {_type_name(obj)}", no)
            continue
        is_header = "format" in obj or "format_version" in obj or ("method" in obj and "id" not in obj)
        if no == 1:
            if not is_header:
                c.add(
                    "E_HEADER_MISSING",
                    'line 1 must be the header {"format": "lcvn-bench/predictions", ...}',
                    1,
                )
            else:
                header = obj
                preds.header = obj
                n_before = c.total
                spec = _check_header(obj, str(manifest["split"]), c)
                header_ok = c.total == n_before
                preds.imagination = spec
                continue
        elif is_header:
            c.add("E_HEADER_REPEATED", "a second header; the header is line 1 only", no)
            continue
        _check_episode(
            obj, no, manifest, ep_index, trajs, header, header_ok, spec, c, paths, preds, first_line, lim
        )
    if not lines:
        c.add("E_FILE_EMPTY", "file has no lines; line 1 must be the header")
    missing = [i for i in ep_index if i not in first_line]
    if missing:
        c.add(
            "E_ID_MISSING",
            f"{len(missing)} episode(s) of the manifest have no prediction; first: {', '.join(missing[:10])}",
        )
    if c.total:
        raise ValidationFailed(src, c.items, total=c.total)
    return preds


def _check_episode(
    obj: dict[str, Any],
    no: int,
    manifest: Mapping[str, Any],
    ep_index: Mapping[str, Any],
    trajs: Mapping[str, Any],
    header: dict[str, Any] | None,
    header_ok: bool,
    spec: ImaginationSpec | None,
    c: _Collector,
    paths: _PathChecker,
    preds: Predictions,
    first_line: dict[str, int],
    lim: Mapping[str, Any],
) -> None:
    eid_raw = obj.get("id")
    eid = eid_raw if isinstance(eid_raw, str) else None
    for k in sorted(set(obj) - EPISODE_KEYS):
        c.add(
            "E_EPISODE_UNKNOWN_KEY",
            f"unknown key {k!r}; allowed: {', '.join(sorted(EPISODE_KEYS))} (put anything else in 'extra')",
            no,
            eid,
            f"$.{k}",
        )
    for k in ("id", "actions", "stop"):
        if k not in obj:
            c.add("E_EPISODE_MISSING_KEY", f"episode lacks {k!r}", no, eid, f"$.{k}")
    if "id" in obj:
        if eid is None or not eid or eid != eid.strip() or any(ord(ch) < 32 for ch in eid):
            c.add(
                "E_ID_INVALID",
                f"id must be a non-empty string without surrounding spaces or control characters, "
                f"got {eid_raw!r}",
                no,
                eid,
                "$.id",
            )
            eid = None
        elif eid in first_line:
            c.add(
                "E_ID_DUPLICATE",
                f"id {eid!r} already predicted on line {first_line[eid]}; give one line per episode",
                no,
                eid,
                "$.id",
            )
            eid = None
        else:
            first_line[eid] = no
            if eid not in ep_index:
                code, msg = _unknown_id_message(eid, manifest)
                c.add(code, msg, no, eid, "$.id")
                eid = None
    if "extra" in obj and not isinstance(obj["extra"], dict):
        c.add("E_EPISODE_TYPE", "extra must be an object", no, eid, "$.extra")
    actions = _check_actions(obj["actions"], no, eid or "", c, lim) if "actions" in obj else None
    if "stop" in obj and not isinstance(obj["stop"], bool):
        c.add("E_STOP_TYPE", f"stop must be true or false, got {_type_name(obj['stop'])}", no, eid, "$.stop")
    if eid is None:
        return
    ep = EpisodePrediction(
        id=eid,
        line=no,
        actions=actions if actions is not None else np.zeros((0, 3)),
        stop=bool(obj.get("stop")),
    )
    declared = header is not None and header.get("imagination") is not None
    block = obj.get("imagination")
    if not declared:
        if block is not None:
            c.add(
                "E_IMAG_UNDECLARED",
                "imagination given but the header declares imagination: null",
                no,
                eid,
                "$.imagination",
            )
    elif block is None:
        c.add(
            "E_IMAG_MISSING",
            "the header declares imagination, so every episode needs an imagination block",
            no,
            eid,
            "$.imagination",
        )
    elif spec is not None and header_ok:
        n_frames = int(trajs[ep_index[eid]["trajectory"]]["n_frames"])
        _check_imagination(block, spec, n_frames, no, eid, c, paths, ep)
    preds.episodes[eid] = ep


def problem_codes(exc: ValidationFailed) -> list[str]:
    """The error codes of a rejection, for tests and tools."""
    return [p.code for p in exc.problems]
