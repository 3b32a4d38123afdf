"""Writing the scorer's outputs: scores.json, the per-episode CSV, the leaderboard entry."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lcvn_bench.tables import atomic_write_bytes


def _json_safe(obj: Any) -> Any:
    if isinstance(obj, float) and obj != obj:  # NaN (an empty breakdown) is written as null
        return None
    if isinstance(obj, Mapping):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    return obj


def write_json(obj: Mapping[str, Any], path: str | Path) -> Path:
    atomic_write_bytes(path, (json.dumps(_json_safe(obj), indent=2, allow_nan=False) + "\n").encode())
    return Path(path)


def write_episodes_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    cols: list[str] = []
    for r in rows:
        cols += [k for k in r if k not in cols]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in cols})
    atomic_write_bytes(path, buf.getvalue().encode())
    return Path(path)
