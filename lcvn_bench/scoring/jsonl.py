"""Strict JSON parsing for predictions files: duplicate keys, NaN/Infinity and overflow are errors."""

from __future__ import annotations

import json
import math
import re
from typing import Any


class StrictJsonError(ValueError):
    """A JSON text that the standard parser accepts but lcvn-bench must reject."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise StrictJsonError("E_JSON_DUPLICATE_KEY", f"duplicate key {k!r} in one object; keep only one")
        out[k] = v
    return out


def _constant(name: str) -> Any:
    raise StrictJsonError("E_JSON_NONFINITE", f"{name} is not valid JSON; write a finite number")


def _float(text: str) -> float:
    v = float(text)
    if math.isinf(v):
        raise StrictJsonError("E_JSON_OVERFLOW", f"number {text[:40]} overflows to infinity in float64")
    return v


_DECODER = json.JSONDecoder(object_pairs_hook=_pairs, parse_constant=_constant, parse_float=_float)
_FAST = json.JSONDecoder(object_pairs_hook=_pairs, parse_constant=_constant)
# A JSON number can only overflow float64 with an exponent or with hundreds of digits; lines without
# either are parsed by the C float parser (the per-number Python hook costs ~3x on large files).
_MAY_OVERFLOW = re.compile(r"[0-9][eE]|[0-9]{300}")


def loads_strict(text: str) -> Any:
    """Parse one JSON document; raises ``json.JSONDecodeError`` or ``StrictJsonError``."""
    if _MAY_OVERFLOW.search(text):
        return _DECODER.decode(text)
    return _FAST.decode(text)
