"""Strict JSON parsing for predictions files: duplicate keys, NaN/Infinity and overflow are errors."""

from __future__ import annotations

import json
import math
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


#: Integers longer than this are not converted (Python refuses beyond 4,300 digits, and no value of
#: the format needs more than a few): the parser returns a ``HugeInt`` that validation reports at its
#: JSON path.
MAX_INTEGER_DIGITS = 600


class HugeInt:
    """An integer literal with more than ``MAX_INTEGER_DIGITS`` digits, kept as its length only."""

    __slots__ = ("digits",)

    def __init__(self, digits: int) -> None:
        self.digits = digits

    def __repr__(self) -> str:
        return f"<integer of {self.digits} digits>"


def _int(text: str) -> int | HugeInt:
    if len(text) > MAX_INTEGER_DIGITS:
        return HugeInt(len(text.lstrip("-")))
    return int(text)


_DECODER = json.JSONDecoder(object_pairs_hook=_pairs, parse_constant=_constant, parse_int=_int)


def _overflowed(obj: Any, skip: frozenset[str]) -> bool:
    t = type(obj)
    if t is float:
        return math.isinf(obj)
    if t is dict:
        for k, v in obj.items():
            tv = type(v)
            if (tv is float or tv is dict or tv is list) and k not in skip and _overflowed(v, frozenset()):
                return True
        return False
    if t is list:
        for v in obj:
            tv = type(v)
            if (tv is float or tv is dict or tv is list) and _overflowed(v, skip):
                return True
    return False


def loads_strict(text: str, numeric_keys: frozenset[str] = frozenset()) -> Any:
    """Parse one JSON document; raises ``json.JSONDecodeError`` or ``StrictJsonError``.

    Numbers are parsed by the C parser; a float that overflowed (1e400 -> inf; NaN/Infinity
    literals are refused by the parser hook) is searched for afterwards, except under top-level
    ``numeric_keys``, whose arrays the caller checks with numpy (a per-number Python hook would
    triple the parse time of a large file).
    """
    obj = _DECODER.decode(text)
    if _overflowed(obj, numeric_keys if type(obj) is dict else frozenset()):
        raise StrictJsonError(
            "E_JSON_OVERFLOW", "a number overflows to infinity in float64; write a finite number"
        )
    return obj
