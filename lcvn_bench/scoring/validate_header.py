"""Validation of the predictions header (line 1)."""

from __future__ import annotations

from typing import Any

from lcvn_bench.records import SPLITS
from lcvn_bench.scoring.protocol import Protocol
from lcvn_bench.scoring.validate_common import (
    FORMAT_VERSION,
    HEADER_KEYS,
    HEADER_REQUIRED,
    IMAG_HEADER_KEYS,
    METHOD_KEYS,
    PREDICTIONS_FORMAT,
    TRACK_NAMES,
    ImaginationSpec,
    _Collector,
    _type_name,
)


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
    tr = m.get("tracks")
    if tr is not None and (
        not isinstance(tr, list) or not tr or not all(isinstance(x, str) and x in TRACK_NAMES for x in tr)
    ):
        c.add(
            "E_HEADER_TYPE",
            f"method.tracks must be a non-empty list of {', '.join(TRACK_NAMES)}, got {tr!r}"[:200],
            1,
            path="$.method.tracks",
        )
    if m.get("trained_on") is not None:
        from lcvn_bench.errors import StoreError
        from lcvn_bench.scoring.heldout import check_record, check_reference, is_reference

        check = check_reference if is_reference(m["trained_on"]) else check_record
        try:
            check(m["trained_on"], "method.trained_on")
        except StoreError as exc:
            c.add("E_HEADER_TYPE", exc.message, 1, path="$.method.trained_on")


def _check_header(h: Any, split: str, c: _Collector, proto: Protocol) -> ImaginationSpec | None:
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
                f"format_version must be the integer {FORMAT_VERSION}, got {_type_name(fv)}",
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
    lo, hi = proto.limits["context_frames_range"]
    # lcvn-v1 had no upper bound; a value beyond every possible rollout only cost memory, so the
    # bound of later protocols applies to it too (no v1 submission can use more steps than frames).
    n_max = int(proto.limits.get("max_rollout_steps", 256))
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
        elif not 1 <= n <= n_max:
            c.add(
                "E_IMAG_ROLLOUT_RANGE",
                f"rollout_steps {n} is outside 1..{n_max}",
                1,
                path="$.imagination.rollout_steps",
            )
            ok = False
    return ImaginationSpec(int(k_), bool(im["one_step"]), int(n)) if ok else None  # type: ignore[arg-type]
