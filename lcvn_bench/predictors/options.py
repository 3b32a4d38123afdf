"""Predictor and model options from their ``--option KEY=VALUE`` strings: a frozen config dataclass."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import fields
from typing import Any, get_type_hints

from lcvn_bench.errors import ConfigError

_BOOL = {
    "1": True,
    "true": True,
    "yes": True,
    "on": True,
    "0": False,
    "false": False,
    "no": False,
    "off": False,
}


def parse_bool(key: str, raw: Any, *, what: str) -> bool:
    """A boolean option from its string form (true/false, yes/no, on/off, 1/0) or a bool."""
    if isinstance(raw, bool):
        return raw
    try:
        return _BOOL[str(raw).strip().lower()]
    except KeyError:
        raise ConfigError(
            f"{what}: option {key}={raw!r} is not a valid bool", hint="use true or false"
        ) from None


def parse_config(config_cls: Callable[..., Any], options: Mapping[str, Any], *, what: str) -> Any:
    """Build a frozen config dataclass from ``options``; string values are converted to the field types."""
    hints = get_type_hints(config_cls)
    known = {f.name for f in fields(config_cls)}  # type: ignore[arg-type]
    unknown = sorted(set(options) - known)
    if unknown:
        opts = ", ".join(sorted(known)) or "none"
        raise ConfigError(f"{what}: unknown option(s) {', '.join(unknown)}", hint=f"options: {opts}")
    values: dict[str, Any] = {}
    for key, raw in options.items():
        kind = hints[key]
        try:
            if not isinstance(raw, str):
                values[key] = raw
            elif kind is bool:
                values[key] = parse_bool(key, raw, what=what)
            elif kind is int:
                values[key] = int(raw)
            elif kind is float:
                values[key] = float(raw)
            else:
                values[key] = raw
        except (KeyError, ValueError) as exc:
            raise ConfigError(
                f"{what}: option {key}={raw!r} is not a valid {getattr(kind, '__name__', kind)}"
            ) from exc
    return config_cls(**values)
