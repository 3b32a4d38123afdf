"""Stable hashes: file digests, canonical-JSON digests, and seeded hashes for deterministic splits."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Collection, Iterator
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


#: a dict or list holding more values than this (counted through its nested dicts and lists) is
#: given member by member by ``canonical_json_chunks``: about one manifest trajectory per piece
_CHUNK_VALUES = 256


def _holds_more_than(obj: Any, limit: int) -> bool:
    """Whether ``obj`` holds more than ``limit`` values in all (stops counting past the limit)."""
    todo, n = [obj], 0
    while todo:
        o = todo.pop()
        members: Collection[Any]
        if isinstance(o, dict):
            members = o.values()
        elif isinstance(o, (list, tuple)):
            members = o
        else:
            continue
        n += len(members)
        if n > limit:
            return True
        todo.extend(members)
    return False


def canonical_json_chunks(obj: Any) -> Iterator[str]:
    """``canonical_json(obj)`` in pieces whose concatenation is that text exactly: a large dict or
    list member by member (each small one through the C encoder), so a manifest of thousands of
    trajectories is hashed and written without its whole text (and an encoded copy) in memory."""
    if not _holds_more_than(obj, _CHUNK_VALUES):
        yield canonical_json(obj)
    elif isinstance(obj, dict) and all(isinstance(k, str) for k in obj):
        yield "{"
        for n, k in enumerate(sorted(obj)):
            yield ("," if n else "") + canonical_json(k) + ":"
            yield from canonical_json_chunks(obj[k])
        yield "}"
    elif isinstance(obj, (list, tuple)):
        yield "["
        for n, v in enumerate(obj):
            if n:
                yield ","
            yield from canonical_json_chunks(v)
        yield "]"
    else:  # a dict with keys json.dumps converts (ints...): whole, as canonical_json gives it
        yield canonical_json(obj)


def sha256_json(obj: Any) -> str:
    # surrogatepass: a file name Python could not decode (a lone surrogate) still hashes, stably;
    # valid text encodes exactly as plain UTF-8
    return sha256_bytes(canonical_json(obj).encode("utf-8", "surrogatepass"))


def sha256_json_in_pieces(obj: Any) -> str:
    """``sha256_json`` of a large object (a manifest) from ``canonical_json_chunks``: the same
    digest without the whole text in memory. Small objects take ``sha256_json`` (no size walk)."""
    h = hashlib.sha256()
    for chunk in canonical_json_chunks(obj):
        h.update(chunk.encode("utf-8", "surrogatepass"))
    return h.hexdigest()


def seeded_unit(key: str, seed: int) -> float:
    """A number in [0, 1) that depends only on (seed, key): independent of order and process."""
    digest = hashlib.sha256(f"{seed}\x00{key}".encode()).digest()
    return int.from_bytes(digest[:8], "big") / 2**64
