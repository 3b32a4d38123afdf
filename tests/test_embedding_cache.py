"""The per-text embedding cache of the retrieval baseline (``baselines/embedding_cache.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lcvn_bench.baselines import embedding_cache as ec


class _Encoder:
    """Deterministic unit vectors per text; records what it was asked to embed."""

    def __init__(self, fail_after: int | None = None) -> None:
        self.seen: list[str] = []
        self.fail_after = fail_after

    def encode(self, texts):
        if self.fail_after is not None and len(self.seen) >= self.fail_after:
            raise KeyboardInterrupt  # a run stopped half way
        self.seen.extend(texts)
        out = np.stack([np.random.default_rng(list(t.encode())).normal(size=6) for t in texts])
        return (out / np.linalg.norm(out, axis=1, keepdims=True)).astype(np.float32)


def _direct(texts):
    return _Encoder().encode(texts)


TEXTS = [f"walk to the {c} door and stop" for c in ("red", "blue", "gray", "green", "white")]


def test_a_text_is_embedded_once_whatever_set_it_comes_with(tmp_path: Path) -> None:
    enc = _Encoder()
    first = ec.EmbeddingCache(tmp_path, enc).encode(TEXTS[:3])
    np.testing.assert_array_equal(first, _direct(TEXTS[:3]))
    more = [*TEXTS[::-1], TEXTS[0]]  # a superset, another order, a duplicate
    again = ec.EmbeddingCache(tmp_path, enc)
    out = again.encode(more)
    assert sorted(enc.seen) == sorted(TEXTS) and again.embedded == 2  # only the two new texts
    np.testing.assert_array_equal(out, _direct(more))
    assert ec.EmbeddingCache(tmp_path, enc).encode(TEXTS).shape == (5, 6) and len(enc.seen) == 5


def test_a_stopped_run_keeps_its_finished_shards(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(ec, "SHARD_ROWS", 2)
    with pytest.raises(KeyboardInterrupt):
        ec.EmbeddingCache(tmp_path, _Encoder(fail_after=2)).encode(TEXTS)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    enc = _Encoder()
    np.testing.assert_array_equal(ec.EmbeddingCache(tmp_path, enc).encode(TEXTS), _direct(TEXTS))
    assert len(enc.seen) == 3  # the first shard's two texts were read back


def test_a_damaged_shard_is_embedded_again(tmp_path: Path) -> None:
    ec.EmbeddingCache(tmp_path, _Encoder()).encode(TEXTS)
    (shard,) = tmp_path.glob("*.npz")
    shard.write_bytes(shard.read_bytes()[:100])
    enc = _Encoder()
    np.testing.assert_array_equal(ec.EmbeddingCache(tmp_path, enc).encode(TEXTS), _direct(TEXTS))
    assert sorted(enc.seen) == sorted(TEXTS)


def test_a_shard_of_another_dimension_is_not_read(tmp_path: Path) -> None:
    bad = np.zeros((1, 9), dtype=np.float32)
    digest = np.frombuffer(ec.text_digest(TEXTS[0]), dtype=np.uint8)[None]
    np.savez(tmp_path / "other.npz", digest=digest, vector=bad)
    ec.EmbeddingCache(tmp_path, _Encoder()).encode(TEXTS[1:2])  # fixes the dimension at 6
    enc = _Encoder()
    out = ec.EmbeddingCache(tmp_path, enc).encode(TEXTS[:2])
    np.testing.assert_array_equal(out, _direct(TEXTS[:2]))
    assert enc.seen == [TEXTS[0]]
