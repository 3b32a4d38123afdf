"""Canonical JSON in pieces is the canonical JSON: the same text, the same digest."""

from __future__ import annotations

import hashlib
import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lcvn_bench.hashing import canonical_json, canonical_json_chunks, sha256_json, sha256_json_in_pieces

_finite = st.floats(allow_nan=False, allow_infinity=False)
_leaf = st.none() | st.booleans() | st.integers() | _finite | st.text()
_json = st.recursive(
    _leaf,
    lambda inner: st.lists(inner, max_size=150) | st.dictionaries(st.text(max_size=6), inner, max_size=150),
    max_leaves=600,
)


@settings(max_examples=60, deadline=None)
@given(_json)
def test_chunks_join_to_the_canonical_text(obj: Any) -> None:
    text = "".join(canonical_json_chunks(obj))
    assert text == canonical_json(obj)
    assert sha256_json(obj) == hashlib.sha256(text.encode("utf-8", "surrogatepass")).hexdigest()
    assert sha256_json_in_pieces(obj) == sha256_json(obj)


def test_a_manifest_sized_object_comes_in_pieces_and_round_trips() -> None:
    # the shape of a scorer manifest: many trajectories of pose lists, unicode and a lone surrogate
    obj = {
        "trajectories": {
            f"t{i:05d}é": {"xy_m": [[i * 0.1, -0.0], [1e-300, 2.5]], "id": "\ud800" if i == 7 else "x"}
            for i in range(500)
        },
        "episodes": [{"id": f"t{i:05d}#concise", "n": i} for i in range(300)],
        "format": "lcvn-bench/manifest",
    }
    chunks = list(canonical_json_chunks(obj))
    assert len(chunks) > 500 and max(map(len, chunks)) < 400
    assert "".join(chunks) == canonical_json(obj)
    assert json.loads("".join(chunks)) == obj


def test_the_same_errors_as_the_canonical_text() -> None:
    for bad in ({"big": [float("nan")] * 100}, {str(i): i for i in range(100)} | {"x": {1, 2}}):
        with pytest.raises((ValueError, TypeError)):
            canonical_json(bad)
        with pytest.raises((ValueError, TypeError)):
            "".join(canonical_json_chunks(bad))
