"""Writing predictions.jsonl files (format version 1), for baselines and tools."""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.scoring.validate import FORMAT_VERSION, PREDICTIONS_FORMAT
from lcvn_bench.tables import atomic_write_bytes


def make_header(
    split: str,
    method: Mapping[str, Any],
    imagination: Mapping[str, Any] | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """A valid header: ``method`` needs at least ``name``."""
    return {
        "format": PREDICTIONS_FORMAT,
        "format_version": FORMAT_VERSION,
        "split": split,
        "method": dict(method),
        "imagination": None if imagination is None else dict(imagination),
        "extra": dict(extra or {}),
    }


def _clean(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    return obj


def write_predictions(
    path: str | Path, header: Mapping[str, Any], episodes: Iterable[Mapping[str, Any]]
) -> Path:
    """Write header + one line per episode (``{"id", "actions", "stop", ...}``), atomically.

    ``header`` may be a full header or the output of ``make_header``; numpy arrays are converted.
    Frame paths in ``imagination`` must already be relative to ``path``'s directory.
    """
    h = dict(header)
    h.setdefault("format", PREDICTIONS_FORMAT)
    h.setdefault("format_version", FORMAT_VERSION)
    lines = [json.dumps(_clean(h), allow_nan=False, ensure_ascii=False)]
    for ep in episodes:
        e = dict(ep)
        e["actions"] = np.asarray(e.get("actions", []), dtype=np.float64).reshape(-1, 3).tolist()
        e["stop"] = bool(e.get("stop", True))
        lines.append(json.dumps(_clean(e), allow_nan=False, ensure_ascii=False))
    atomic_write_bytes(path, ("\n".join(lines) + "\n").encode("utf-8"))
    return Path(path)
