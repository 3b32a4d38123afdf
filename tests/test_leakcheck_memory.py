"""The leak check's compact stores: the same answers as plain dicts, without per-frame memory."""

from __future__ import annotations

import hashlib
import io
import tracemalloc
from types import SimpleNamespace

import numpy as np
from PIL import Image

from lcvn_bench.dataset.leakcheck import PrivateFacts, ThumbStore, _DigestIndex, thumbnail

K_MAX = 4


def _jpeg(seed: int) -> bytes:
    a = np.random.default_rng(seed).integers(0, 256, (24, 32, 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="JPEG", quality=90)
    return buf.getvalue()


def test_digest_index_answers_as_a_dict_of_first_owners() -> None:
    rng = np.random.default_rng(0)
    idx, ref = _DigestIndex(), dict[bytes, tuple[int, int]]()
    digests = [rng.bytes(32) for _ in range(300)]
    # same first 8 bytes, other rest: the prefix narrows, the whole digest decides
    twins = [digests[0][:8] + rng.bytes(24) for _ in range(3)]
    for n, d in enumerate(digests + twins + digests[:50]):  # the repeats keep their first owner
        idx.add(d, n, n % 7)
        ref.setdefault(d, (n, n % 7))
    queries = [*digests, *twins, rng.bytes(32), digests[5][:8] + bytes(24)]
    for d in queries:
        assert idx.find(d) == ref.get(d)
    assert idx.find_many(queries[::-1]) == [ref.get(d) for d in queries[::-1]]  # one search for all
    idx.add(b"\x01" * 32, 999, 3)  # an add after a lookup is seen by the next
    assert idx.find(b"\x01" * 32) == (999, 3)


def test_thumb_store_gives_back_the_thumbnails_it_was_given() -> None:
    store = ThumbStore()
    frames = {k: [_jpeg(10 * k + i) for i in range(k + 1)] for k in range(5)}
    for k, fs in frames.items():
        store.put(f"t{k}", fs)
    for k, fs in frames.items():
        want = np.stack([thumbnail(f) for f in fs])
        got = store.get(f"t{k}")
        assert got.dtype == np.uint8 and np.array_equal(got, want)
    assert np.array_equal(store.put("t3", []), store.get("t3"))  # stored once: read back
    store.close()


def _traj(tid: str, rec: str, frames: list[bytes]) -> SimpleNamespace:
    xy = np.cumsum(np.full((len(frames), 2), 0.25), axis=0) + 10.0 * int(tid[1:])
    return SimpleNamespace(id=tid, recording_id=rec, frames_jpeg=frames, xy_m=xy)


def test_private_facts_read_back_each_recording_after_many_others() -> None:
    facts = PrivateFacts(K_MAX)
    trajs = [_traj(f"t{i}", f"rec{i % 20}", [_jpeg(100 * i + j) for j in range(6)]) for i in range(60)]
    for t in trajs:
        facts.add(t, f"{t.id}_seg", "navigation" if int(t.id[1:]) % 3 else "imagination")
    for rec in [f"rec{i}" for i in (*range(20), 3, 19, 0)]:  # beyond the kept recent recordings, and back
        mine = [t for t in trajs if t.recording_id == rec]
        ids, index, th = facts.stacked_thumbs(rec)  # type: ignore[misc]
        want = [
            (t.id, i, thumbnail(f))
            for t in mine
            for i, f in enumerate(t.frames_jpeg)
            if i >= (K_MAX if facts.track[t.id] == "imagination" else 1)
        ]
        assert ids.tolist() == [w[0] for w in want] and index.tolist() == [w[1] for w in want]
        assert np.array_equal(th, np.stack([w[2] for w in want]))
        nav = [t for t in mine if facts.track[t.id] == "navigation"]
        assert facts.private_positions(rec) == {tuple(p) for t in nav for p in t.xy_m.tolist()}
    t = trajs[7]
    assert facts.private_frame(t.frames_jpeg[2]) == (t.id, 2)
    assert facts.private_frame(t.frames_jpeg[0]) is None  # the published start frame
    assert facts.stacked_thumbs("no-such-recording") is None


def test_private_facts_hold_no_thumbnail_or_hex_digest_in_memory() -> None:
    frames = [_jpeg(i) for i in range(40)]
    facts = PrivateFacts(K_MAX)
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        n = 0
        for i in range(100):  # 100 trajectories x 40 frames, each frame's bytes its own
            fs = [f + hashlib.sha256(f"{i}".encode()).digest() for f in frames]
            facts.add(_traj(f"t{i}", f"rec{i}", fs), f"t{i}_seg", "navigation")
            n += len(fs) - 1
            del fs
        held = tracemalloc.get_traced_memory()[0] - before
    finally:
        tracemalloc.stop()
    # a thumbnail is 768 bytes and a hex digest in a dict ~250: what stays is ~40 bytes a frame of
    # digest arrays and the positions (16 bytes a frame)
    assert held / n < 150, held / n
