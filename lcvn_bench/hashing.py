"""Stable hashes: file digests, canonical-JSON digests, and seeded hashes for deterministic splits."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any


def sha256_bytes(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no whitespace: the same object always gives the same text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def sha256_json(obj: Any) -> str:
    # surrogatepass: a file name Python could not decode (a lone surrogate) still hashes, stably;
    # valid text encodes exactly as plain UTF-8
    return sha256_bytes(canonical_json(obj).encode("utf-8", "surrogatepass"))


def seeded_unit(key: str, seed: int) -> float:
    """A number in [0, 1) that depends only on (seed, key): independent of order and process."""
    digest = hashlib.sha256(f"{seed}\x00{key}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64
