"""Sentence embeddings on disk, keyed by the encoder and by each text's digest.

A text is embedded once per encoder, whatever set of texts it comes with: a larger training split,
another split's queries, a run after one that was stopped. The cache of one encoder is a folder of
shards, each an ``.npz`` of ``digest`` (N, 32) uint8 (sha256 of the UTF-8 text) and ``vector``
(N, D) float32; a shard is written (atomically) every ``SHARD_ROWS`` new texts, so a run stopped
half way keeps what it embedded. A shard that does not read back whole (truncated, wrong shapes,
another dimension) is skipped and its texts embedded again.

An embedding depends, in its last float32 digits, on the batch it was computed in (padding
length, BLAS blocking); the retrieval rule re-scores near leaders in float64 and breaks ties
within ``retrieval.TIE_TOLERANCE`` by id, which such digits do not move.
"""

from __future__ import annotations

import hashlib
import io
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from lcvn_bench.atomic import atomic_write_bytes
from lcvn_bench.progress import reporter

#: New texts per shard: a stopped run loses at most this many embeddings (~6 MB at D = 384).
SHARD_ROWS = 4096
DIGEST_BYTES = 32


class TextEncoder(Protocol):
    def encode(self, texts: Sequence[str]) -> np.ndarray: ...


def text_digest(text: str) -> bytes:
    return hashlib.sha256(text.encode("utf-8")).digest()


class EmbeddingCache:
    """``encode(texts)`` through ``encoder``, reading and writing the shards under ``folder``."""

    def __init__(self, folder: str | Path, encoder: TextEncoder) -> None:
        self.folder = Path(folder)
        self.encoder = encoder
        self.embedded = 0  # texts the encoder embedded in this object's life (the rest were read)

    def _shards(self) -> dict[Path, np.ndarray]:
        """Every readable shard's digests, by path (sorted, so lookups are order-free)."""
        out: dict[Path, np.ndarray] = {}
        for path in sorted(self.folder.glob("*.npz")):
            try:
                with np.load(path, allow_pickle=False) as z:
                    digest, vector = z["digest"], z["vector"]
            except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError):
                continue  # damaged: its texts are embedded again
            whole = digest.ndim == vector.ndim == 2 and digest.shape[0] == vector.shape[0]
            if whole and digest.shape[1] == DIGEST_BYTES and digest.dtype == np.uint8:
                out[path] = digest
        return out

    def _write(self, digests: list[bytes], vectors: np.ndarray) -> None:
        digest = np.frombuffer(b"".join(digests), dtype=np.uint8).reshape(len(digests), DIGEST_BYTES)
        buf = io.BytesIO()
        np.savez(buf, digest=digest, vector=np.ascontiguousarray(vectors, dtype=np.float32))
        name = hashlib.sha256(digest.tobytes()).hexdigest()[:24]
        atomic_write_bytes(self.folder / f"{name}.npz", buf.getvalue())

    def encode(self, texts: Sequence[str], *, label: str = "embedding texts") -> np.ndarray:
        """(len(texts), D) float32, in the order of ``texts``; texts already cached are not embedded."""
        if not texts:
            return np.zeros((0, 0), dtype=np.float32)
        digests = [text_digest(t) for t in texts]
        rows: dict[bytes, list[int]] = {}
        for i, d in enumerate(digests):
            rows.setdefault(d, []).append(i)
        out: np.ndarray | None = None
        # Read what the shards hold (one shard's vectors in memory at a time).
        for path, shard_digests in self._shards().items():
            hits = [(j, rows[d]) for j, d in enumerate(map(bytes, shard_digests)) if d in rows]
            if not hits:
                continue
            with np.load(path, allow_pickle=False) as z:
                vector = z["vector"]
            if out is None:
                out = np.zeros((len(texts), vector.shape[1]), dtype=np.float32)
            elif vector.shape[1] != out.shape[1]:
                continue  # another dimension under this encoder's folder: not ours
            for j, where in hits:
                out[where] = vector[j]
                rows.pop(digests[where[0]], None)
        # Embed the rest, a shard at a time, in a fixed order (sorted texts: order-free batches).
        missing = sorted(texts[where[0]] for where in rows.values())
        with reporter(len(missing), label=label, unit="text") as rep:
            for lo in range(0, len(missing), SHARD_ROWS):
                chunk = missing[lo : lo + SHARD_ROWS]
                vec = np.asarray(self.encoder.encode(chunk), dtype=np.float32)
                chunk_digests = [text_digest(t) for t in chunk]
                self._write(chunk_digests, vec)
                if out is None:
                    out = np.zeros((len(texts), vec.shape[1]), dtype=np.float32)
                for d, v in zip(chunk_digests, vec, strict=True):
                    out[rows[d]] = v
                self.embedded += len(chunk)
                rep.advance(len(chunk))
        assert out is not None
        return out
