"""Validation of a predictions.jsonl file (format version 1) against a manifest.

Every problem found is collected (up to the protocol's cap, with the total counted), each naming the
line, the episode id, the JSON path, a stable error code and the fix; the file is then rejected as a
whole with ``ValidationFailed`` (exit 2). Nothing is silently dropped or repaired.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import Problem, StoreError, ValidationFailed
from lcvn_bench.scoring.jsonl import HugeInt, StrictJsonError, loads_strict
from lcvn_bench.scoring.protocol import load_protocol
from lcvn_bench.scoring.reader import LineReader, open_checked
from lcvn_bench.scoring.targets import rules_of
from lcvn_bench.scoring.validate_common import (
    _NUMERIC_KEYS,
    EPISODE_KEYS,
    FORMAT_VERSION,
    PREDICTIONS_FORMAT,
    EpisodePrediction,
    ImaginationSpec,
    Predictions,
    _Collector,
    _is_number,
    _type_name,
)
from lcvn_bench.scoring.validate_frames import _check_imagination, _PathChecker
from lcvn_bench.scoring.validate_header import _check_header

__all__ = [
    "FORMAT_VERSION",
    "PREDICTIONS_FORMAT",
    "EpisodePrediction",
    "ImaginationSpec",
    "Predictions",
    "problem_codes",
    "read_predictions",
]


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
            if isinstance(v, HugeInt):
                c.add(
                    "E_NUMBER_TOO_LONG",
                    f"{_type_name(v)}; write the value as a JSON number of normal length",
                    line,
                    eid,
                    f"$.actions[{i}][{j}]",
                )
                bad = True
            elif not _is_number(v):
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
                f"trajectory {tid!r} is excluded from the benchmark"
                # the reason can name a private value (T) of a withheld split
                + ("" if manifest["split"] == "test" else f" ({e['reason']})")
                + "; drop this episode",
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
    """Parse and validate a predictions file; raise ``ValidationFailed`` listing every problem.

    The file is read line by line (``reader.LineReader``): memory does not grow with its size.
    The rules are those of the manifest's protocol.
    """
    path = Path(path)
    proto = load_protocol(manifest["protocol"]["name"])
    lim = proto.limits
    c = _Collector(int(lim["max_problems_listed"]))
    src = str(path)
    ep_index = {e["id"]: e for e in manifest["episodes"]}
    trajs = manifest["trajectories"]
    header: dict[str, Any] | None = None
    spec: ImaginationSpec | None = None
    header_ok = False
    paths = _PathChecker(path.parent, c)
    preds = Predictions(path=path, sha256="", header={}, imagination=None)
    paths.refs = preds.frame_refs
    first_line: dict[str, int] = {}
    reader = LineReader(path, int(lim["max_line_bytes"]))
    n_lines = 0
    offset = 0
    with open_checked(path, int(lim["max_file_bytes"])) as f:
        for ev in reader.lines(f):
            no = ev.no
            if ev.blank_run:
                n_lines = no + ev.blank_run - 1
                offset += ev.blank_run
                c.add_many(
                    "E_BLANK_LINE",
                    "blank line; only one final newline is allowed, remove empty lines",
                    no,
                    ev.blank_run,
                )
                continue
            n_lines = no
            if ev.too_long:
                offset += ev.too_long + 1
                c.add(
                    "E_LINE_TOO_LARGE",
                    f"line is {ev.too_long} bytes, the limit is {lim['max_line_bytes']}",
                    no,
                )
                continue
            raw = ev.raw
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise ValidationFailed(
                    src,
                    [
                        Problem(
                            "E_FILE_NOT_UTF8",
                            f"byte {offset + exc.start} is not valid UTF-8; save the file as UTF-8",
                            line=no,
                        )
                    ],
                ) from None
            offset += len(raw) + 1
            if not text.strip():
                c.add("E_BLANK_LINE", "blank line; only one final newline is allowed, remove empty lines", no)
                continue
            try:
                obj = loads_strict(text, _NUMERIC_KEYS)
            except StrictJsonError as exc:
                c.add(exc.code, exc.message, no)
                continue
            except json.JSONDecodeError as exc:
                c.add("E_JSON_INVALID", f"invalid JSON at column {exc.colno}: {exc.msg}", no)
                continue
            except RecursionError:
                c.add("E_JSON_INVALID", "JSON nested too deeply", no)
                continue
            except ValueError as exc:  # any other refusal of the parser: still the user's file
                c.add("E_JSON_INVALID", f"invalid JSON ({exc})", no)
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
                    spec = _check_header(obj, str(manifest["split"]), c, proto)
                    header_ok = c.total == n_before
                    if header_ok:
                        preds.trained_on = _training_record(obj, path.parent, c)
                    preds.imagination = spec
                    continue
            elif is_header:
                c.add("E_HEADER_REPEATED", "a second header; the header is line 1 only", no)
                continue
            _check_episode(
                obj, no, manifest, ep_index, trajs, header, header_ok, spec, c, paths, preds, first_line, lim
            )
    preds.sha256 = reader.sha256
    if not n_lines:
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
    tid = ep_index[eid]["trajectory"]
    track = str(trajs[tid].get("track", "both"))
    if track == "navigation":
        # the navigation part of a blind split: its frames are private, nothing to imagine
        if block is not None:
            c.add(
                "E_IMAG_NOT_IN_TRACK",
                "this episode belongs to the navigation track of the split (see the split's "
                "tracks file); give imagination: null",
                no,
                eid,
                "$.imagination",
            )
    elif not declared:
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
        n_frames = int(trajs[tid]["n_frames"])
        _check_imagination(
            block,
            spec,
            n_frames,
            no,
            eid,
            c,
            paths,
            ep,
            rules_of(load_protocol(manifest["protocol"]["name"])),
            track,
        )
    preds.episodes[eid] = ep


def _training_record(header: Mapping[str, Any], base: Path, c: _Collector) -> dict[str, Any] | None:
    """The header's training record: inline, or read from the file its reference names."""
    from lcvn_bench.scoring import heldout

    value = (header.get("method") or {}).get("trained_on")
    if not heldout.is_reference(value):
        return value
    try:
        return heldout.load_referenced(value, base)
    except StoreError as exc:
        c.add("E_TRAINED_ON_FILE", exc.message, 1, path="$.method.trained_on.file")
        return None


def problem_codes(exc: ValidationFailed) -> list[str]:
    """The error codes of a rejection, for tests and tools."""
    return [p.code for p in exc.problems]
