"""The export's leak check: nothing a release publishes may give away a private value of the blind split.

What a withheld (test) trajectory keeps private: its length T and poses (navigation part), its frames
after the published ones (start frame, or the k_max context frames of the imagination part), and
where it lies in its recording (segment id ``<parent>_s<k>``, ``segment_start``). ``PrivateFacts``
collects digests of these while the export writes the private copy; ``check_release`` then decodes
every file of the staged release (Parquet rows of every split, the LCVN folders' pickles and JPEGs,
the card, the reports) and compares:

- every public frame's SHA-256 with every private frame's (any split: a duplicated recording is
  caught too), and, within one recording, every public frame of it with the private frames of the
  recording's other trajectories by a 16x16 RGB thumbnail (``NEAR_LEVELS``): a neighbour's start
  frame that nearly equals a goal frame gives that goal away as surely as the same bytes;
- every public position of a recording with the private positions of that recording;
- the published form of every withheld row and folder (one frame or the context, no poses, no
  ``segment_start``) and every public file's text with the private segment ids.

The export refuses a release with any leak (``refuse_leaks``), before anything is swapped in.

Memory does not grow with the test split's frames: thumbnails live in an unlinked temporary file
(``ThumbStore``, 768 bytes a frame, computed once per test frame and shared by ``publishable`` and
``PrivateFacts``), frame digests in flat arrays (``_DigestIndex``, 40 bytes a frame), and what is read
back per recording is kept for the last few recordings only.

Before that, ``publishable`` picks which withheld trajectories can be published together at all: a
robot that comes back to a place (a hub, a dock, a stop) gives two segments of one recording the
same or nearly the same view, so one segment's public start frame would be another's private goal.
Such a segment is withheld from the release (like a gap segment, named in the export report), so a
recording that revisits places still exports.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import tempfile
from array import array
from collections import OrderedDict, defaultdict
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import StoreError

THUMB_PX = 16
#: Mean absolute difference (levels of 255, over pixels and RGB channels) of two 16x16 thumbnails
#: under which two frames count as the same view. A thumbnail pixel averages a block of at least 8x8
#: source pixels, which takes JPEG and sensor noise of a camera at rest well below 1 level, while
#: frames 0.25 s apart on a moving robot differ by tens of levels; 2 catches a repeated view
#: re-encoded and little else. (Colour, not grey: two different colours can share a grey level.)
NEAR_LEVELS = 2.0
#: Words of a text that can be ids (trajectory ids are folder names: no path separator).
_TOKEN = re.compile(r"[\w.:+-]+")


def thumbnail(jpeg: bytes) -> np.ndarray:
    """16x16 RGB thumbnail (float32 levels) of an encoded frame."""
    from PIL import Image

    with Image.open(io.BytesIO(jpeg)) as im:
        im.draft("RGB", (THUMB_PX * 4, THUMB_PX * 4))  # JPEG: decode at a reduced scale (fast)
        g = im.convert("RGB").resize((THUMB_PX, THUMB_PX), Image.Resampling.BOX)
        return np.asarray(g, dtype=np.float32)


_THUMB_BYTES = THUMB_PX * THUMB_PX * 3
#: recordings whose private frames/positions are kept read back (rows of one recording come together)
_RECENT = 8


class ThumbStore:
    """uint8 thumbnails of whole trajectories (levels are integers: exact), keyed by trajectory id,
    in an unlinked temporary file in ``directory``: the leak check compares them a recording at a
    time, and holding every test frame's in memory grew the export with the test split."""

    def __init__(self, directory: str | Path | None = None) -> None:
        # the store owns the file for its life (close(), or the object's end): no `with` scope fits
        self._file = tempfile.TemporaryFile(dir=directory)  # noqa: SIM115
        self._rows = 0
        self._runs: dict[str, tuple[int, int]] = {}  # id -> (first row, rows)

    def put(self, key: str, jpegs: Sequence[bytes]) -> np.ndarray:
        """Thumbnails of ``jpegs`` (computed once: a key already stored is read back)."""
        if key in self._runs:
            return self.get(key)
        th = np.stack([thumbnail(f) for f in jpegs]).astype(np.uint8) if jpegs else _no_thumbs()
        os.pwrite(self._file.fileno(), th.tobytes(), self._rows * _THUMB_BYTES)
        self._runs[key] = (self._rows, len(th))
        self._rows += len(th)
        return th

    def get(self, key: str) -> np.ndarray:
        first, n = self._runs[key]
        data = os.pread(self._file.fileno(), n * _THUMB_BYTES, first * _THUMB_BYTES)
        return np.frombuffer(data, np.uint8).reshape(n, THUMB_PX, THUMB_PX, 3)

    def __contains__(self, key: str) -> bool:
        return key in self._runs

    def close(self) -> None:
        self._file.close()


def _no_thumbs() -> np.ndarray:
    return np.zeros((0, THUMB_PX, THUMB_PX, 3), np.uint8)


class _DigestIndex:
    """SHA-256 digest -> (owner, frame index) of the first frame added with it, in flat arrays (a
    dict of hex strings cost ~250 bytes a frame). Lookups sort once, after the adds."""

    def __init__(self) -> None:
        self._digests = bytearray()
        self._owner = array("i")
        self._index = array("i")
        self._sorted: tuple[np.ndarray, np.ndarray] | None = None

    def add(self, digest: bytes, owner: int, index: int) -> None:
        self._digests += digest
        self._owner.append(owner)
        self._index.append(index)
        self._sorted = None

    def find(self, digest: bytes) -> tuple[int, int] | None:
        return self.find_many([digest])[0]

    def find_many(self, digests: Sequence[bytes]) -> list[tuple[int, int] | None]:
        """``find`` of each digest, with one sorted search for all (a row's frames at once)."""
        if not self._owner or not digests:
            return [None] * len(digests)
        if self._sorted is None:
            raw = np.frombuffer(self._digests, np.uint8).reshape(-1, 32)[:, :8].copy()
            # native order: a big-endian array makes every searchsorted convert all of it (40 us)
            first8 = raw.view(">u8").ravel().astype(np.uint64)
            by_prefix = np.argsort(first8, kind="stable")  # equal prefixes keep the order they came in
            self._sorted = (first8[by_prefix], by_prefix)
        prefix, order = self._sorted
        q = np.array([int.from_bytes(d[:8], "big") for d in digests], dtype=np.uint64)
        lo, hi = np.searchsorted(prefix, q, "left").tolist(), np.searchsorted(prefix, q, "right").tolist()
        out: list[tuple[int, int] | None] = []
        for digest, a, b in zip(digests, lo, hi, strict=True):
            hit = None
            for j in order[a:b].tolist() if b > a else ():
                if self._digests[32 * j : 32 * j + 32] == digest:
                    hit = self._owner[j], self._index[j]
                    break
            out.append(hit)
        return out


@dataclass
class PrivateFacts:
    """Digests of what the blind split keeps private, keyed by the trajectories' public ids.

    ``thumbs``: the store ``publishable`` filled (a trajectory's thumbnails are then not computed
    again), else a new one in ``spill_dir``."""

    k_max: int
    spill_dir: str | Path | None = None
    thumbs: ThumbStore | None = None
    recording: dict[str, str] = field(default_factory=dict)  # public id -> recording id
    track: dict[str, str] = field(default_factory=dict)  # public id -> navigation / imagination
    segment_ids: dict[str, str] = field(default_factory=dict)  # segment id -> public id
    _frames: _DigestIndex = field(default_factory=_DigestIndex)
    _ids: list[str] = field(default_factory=list)  # owner number -> public id
    # recording -> (owner number, first private frame) of its withheld trajectories, in added order
    _private_of: dict[str, list[tuple[int, int]]] = field(default_factory=lambda: defaultdict(list))
    _positions: dict[str, list[np.ndarray]] = field(default_factory=lambda: defaultdict(list))
    _recent: OrderedDict[str, Any] = field(default_factory=OrderedDict)

    def add(self, traj: Any, segment_id: str, track: str) -> None:
        """Record ``traj`` (full: every frame and pose, its public id already set)."""
        tid, rec = traj.id, traj.recording_id
        self.recording[tid], self.track[tid] = rec, track
        self.segment_ids[segment_id] = tid
        if self.thumbs is None:
            self.thumbs = ThumbStore(self.spill_dir)
        if tid not in self.thumbs:  # publishable stored the test candidates' already
            self.thumbs.put(tid, traj.frames_jpeg)
        owner = len(self._ids)
        self._ids.append(tid)
        first_private = self.k_max if track == "imagination" else 1
        for i, f in enumerate(traj.frames_jpeg[first_private:], start=first_private):
            self._frames.add(hashlib.sha256(f).digest(), owner, i)
        if first_private < len(traj.frames_jpeg):
            self._private_of[rec].append((owner, first_private))
        if track != "imagination":  # the imagination part publishes its poses
            self._positions[rec].append(np.asarray(traj.xy_m, dtype=np.float64).copy())
        self._recent.pop(rec, None)

    def __len__(self) -> int:
        return len(self.track)

    def private_frame(self, jpeg: bytes) -> tuple[str, int] | None:
        """(public id, frame index) of the private frame with exactly these bytes, if any."""
        return self.private_frames([jpeg])[0]

    def private_frames(self, jpegs: Sequence[bytes]) -> list[tuple[str, int] | None]:
        """``private_frame`` of each frame, looked up together."""
        hits = self._frames.find_many([hashlib.sha256(f).digest() for f in jpegs])
        return [None if h is None else (self._ids[h[0]], h[1]) for h in hits]

    def stacked_thumbs(self, rec: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(public ids, frame indices, (N, 16, 16, 3) uint8 thumbnails) of a recording's private
        frames, in the order they were added; None when it has none."""
        return self._of_recording(rec)[0]

    def private_positions(self, rec: str) -> set[tuple[float, float]]:
        """The private positions of a recording (the navigation part's poses)."""
        return self._of_recording(rec)[1]

    def _of_recording(self, rec: str) -> tuple[Any, set[tuple[float, float]]]:
        got = self._recent.get(rec)
        if got is not None:
            self._recent.move_to_end(rec)
            return got
        if rec not in self._private_of and rec not in self._positions:
            return None, set()  # a recording without withheld trajectories (most of them)
        rows = self._private_of.get(rec) or []
        stacked = None
        if rows and self.thumbs is not None:
            parts = [(self._ids[o], first, self.thumbs.get(self._ids[o])[first:]) for o, first in rows]
            stacked = (
                np.array([t for t, _, th in parts for _ in range(len(th))]),
                np.concatenate([np.arange(first, first + len(th)) for _, first, th in parts]),
                np.concatenate([th for _, _, th in parts]),
            )
        pos = {tuple(p) for a in self._positions.get(rec, ()) for p in a.tolist()}
        got = self._recent[rec] = (stacked, pos)
        if len(self._recent) > _RECENT:
            self._recent.popitem(last=False)
        return got


@dataclass
class _Checker:
    facts: PrivateFacts
    leaks: list[str] = field(default_factory=list)

    def leak(self, msg: str) -> None:
        self.leaks.append(msg)

    def frame(self, where: str, jpeg: bytes, tid: str | None, recording: str | None) -> None:
        self.frames([where], [jpeg], tid, recording)

    def frames(
        self, wheres: Sequence[str], jpegs: Sequence[bytes], tid: str | None, recording: str | None
    ) -> None:
        """``frame`` for each of a row's frames (their digests looked up together)."""
        for where, jpeg, hit in zip(wheres, jpegs, self.facts.private_frames(jpegs), strict=True):
            if hit is not None:
                self.leak(f"{where} is private frame {hit[1]} of test trajectory {hit[0]}")
            else:
                self._near(where, jpeg, tid, recording)

    def _near(self, where: str, jpeg: bytes, tid: str | None, recording: str | None) -> None:
        near = self.facts.stacked_thumbs(recording or "")
        if near is None:
            return
        ids, index, thumbs = near
        diff = np.abs(thumbs.astype(np.float32) - thumbnail(jpeg)).mean(axis=(1, 2, 3))
        hits = np.flatnonzero((diff <= NEAR_LEVELS) & (ids != tid))
        if hits.size:  # the first in the order the private frames were added
            k = int(hits[0])
            self.leak(f"{where} nearly equals private frame {index[k]} of test trajectory {ids[k]}")

    def positions(self, where: str, xy: Any, recording: str) -> None:
        private = self.facts.private_positions(recording) if xy is not None else None
        if private and xy is not None and any(tuple(p) in private for p in xy):
            self.leak(f"{where} publishes a private position of recording {recording}")

    def text(self, where: str, text: str) -> None:
        ids = self.facts.segment_ids
        for tok in _TOKEN.findall(text):
            sid = tok if tok in ids else tok.rstrip(".:-")
            if sid in ids:
                self.leak(
                    f"{where} names private segment id {sid!r} (it places a trajectory in its recording)"
                )
                return


def _parquet_rows(dataset_dir: Path) -> Iterator[tuple[Path, dict[str, Any]]]:
    import pyarrow.parquet as pq

    for f in sorted((dataset_dir / "data").glob("*.parquet")):
        pf = pq.ParquetFile(f)
        for batch in pf.iter_batches(batch_size=16):
            for r in batch.to_pylist():
                yield f, r


def _check_dataset(c: _Checker, dataset_dir: Path) -> None:
    facts = c.facts
    for f, r in _parquet_rows(dataset_dir):
        tid, rec = r["id"], r["recording_id"]
        where = f"{f.name} row {tid}"
        c.text(where, json.dumps({k: v for k, v in r.items() if k != "frames"}, default=str))
        c.text(where, json.dumps([fr["path"] for fr in r["frames"]]))
        frames = r["frames"]
        c.frames([f"{where} frame {i}" for i in range(len(frames))], [f["bytes"] for f in frames], tid, rec)
        c.positions(where, r["position_m"], rec)
        if tid not in facts.track:
            continue
        if r["segment_start"] is not None:
            c.leak(f"{where}: segment_start is published for a withheld trajectory")
        if facts.track[tid] == "imagination":
            if len(r["frames"]) > facts.k_max:
                c.leak(
                    f"{where}: {len(r['frames'])} frames published, more than the {facts.k_max} of context"
                )
        elif len(r["frames"]) != 1 or any(r[k] is not None for k in ("position_m", "yaw_rad", "delta")):
            c.leak(f"{where}: the navigation part publishes its start frame only and no pose")
    for p in sorted(dataset_dir.rglob("*")):
        if p.is_file() and p.suffix != ".parquet":
            _check_other_file(c, p)


def _check_other_file(c: _Checker, p: Path) -> None:
    data = p.read_bytes()
    if p.suffix.lower() in (".jpg", ".jpeg", ".png"):
        c.frame(str(p), data, None, None)
        return
    c.text(str(p), data.decode("utf-8", errors="replace"))


def _check_lcvn(c: _Checker, lcvn_dir: Path) -> None:
    from lcvn_bench.lcvnfmt.common import PICKLE_NAME
    from lcvn_bench.safepickle import safe_load

    facts = c.facts
    for folder in sorted(p for p in lcvn_dir.glob("*/*") if p.is_dir()):
        tid = folder.name
        data = safe_load((folder / PICKLE_NAME).read_bytes()) if (folder / PICKLE_NAME).is_file() else {}
        rec = str(data.get("recording_id", ""))
        where = f"{folder.parent.name}/{tid}"
        c.text(
            where,
            json.dumps(
                [tid, *(v for k, v in data.items() if k not in ("position", "yaw", "delta"))], default=str
            ),
        )
        jpgs = sorted(folder.glob("*.jpg"), key=lambda q: int(q.stem) if q.stem.isdigit() else -1)
        c.frames([f"{where}/{q.name}" for q in jpgs], [q.read_bytes() for q in jpgs], tid, rec)
        if "position" in data:
            c.positions(where, np.asarray(data["position"]).tolist(), rec)
        if tid in facts.track:
            leaked = sorted({"position", "yaw", "delta", "segment_start"} & set(data))
            if leaked or len(jpgs) != 1:
                c.leak(f"{where}: a withheld folder holds {len(jpgs)} frame(s) and key(s) {leaked}")
    for p in sorted(lcvn_dir.glob("*")):
        if p.is_file():
            _check_other_file(c, p)


def _digest_key(jpeg: bytes) -> int:
    """The first 64 bits of a frame's SHA-256: what ``publishable`` compares frames by. A chance
    equality (~1e-8 at LCVN size) only withholds one more trajectory, and an int costs a fraction of
    a hex string."""
    return int.from_bytes(hashlib.sha256(jpeg).digest()[:8], "big")


@dataclass
class _Views:
    """What one withheld trajectory would publish and what it keeps private: frame keys, and
    positions as (n, 2) arrays (its thumbnails are in the ``ThumbStore``, under its id)."""

    tid: str
    n_pub: int
    pub_key: set[int]
    priv_key: set[int]
    pub_xy: np.ndarray
    priv_xy: np.ndarray


@dataclass
class _Kept:
    """What ``publishable`` keeps of a kept trajectory to compare later ones of its recording with."""

    tid: str
    n_pub: int
    pub_xy: np.ndarray
    priv_xy: np.ndarray


def _views(tid: str, traj: Any, track: str, k_max: int) -> _Views:
    n_pub = k_max if track == "imagination" else 1
    pub, priv = traj.frames_jpeg[:n_pub], traj.frames_jpeg[n_pub:]
    xy = np.asarray(traj.xy_m, dtype=np.float64).reshape(-1, 2).copy()
    none = np.zeros((0, 2))
    return _Views(
        tid,
        min(n_pub, len(traj.frames_jpeg)),
        {_digest_key(f) for f in pub},
        {_digest_key(f) for f in priv},
        xy if track == "imagination" else none,  # the imagination part publishes its poses
        none if track == "imagination" else xy,
    )


def _shares_position(xy: np.ndarray, points: set[tuple[float, float]]) -> bool:
    return bool(points) and any(tuple(p) in points for p in xy.tolist())


def _near(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether any thumbnail of ``a`` nearly equals any of ``b``."""
    if not len(a) or not len(b):
        return False
    diff = np.abs(a[:, None].astype(np.float32) - b[None, :].astype(np.float32)).mean(axis=(2, 3, 4))
    return bool((diff <= NEAR_LEVELS).any())


def frame_keys(frames: Iterable[bytes]) -> Iterator[int]:
    """The keys ``publishable``'s ``elsewhere`` holds, of these frames."""
    return (_digest_key(f) for f in frames)


def publishable(
    candidates: Iterable[tuple[str, Any, str]],
    k_max: int,
    elsewhere: frozenset[int] | set[int] = frozenset(),
    thumbs: ThumbStore | None = None,
) -> dict[str, str]:
    """The withheld trajectories (id -> reason) that cannot be published beside the others.

    ``candidates`` are (id, full trajectory, track) in publishing order; each is kept unless what it
    would publish equals (frames: by digest, anywhere; by thumbnail within its recording; positions
    within its recording) what a kept one keeps private, or the other way round, or its own
    private frames repeat its public ones, or one of its private frames is published by another
    split (``elsewhere``: ``frame_keys``; a recording duplicated into another split). Greedy in the
    given (opaque, unordered) order. ``thumbs``: where the candidates' thumbnails go (by id), for the
    export's ``PrivateFacts`` to reuse; a temporary one otherwise.
    """
    store = thumbs if thumbs is not None else ThumbStore()
    pub_key: dict[int, str] = {}
    priv_key: dict[int, str] = {}
    kept: dict[str, list[_Kept]] = defaultdict(list)  # recording -> kept trajectories
    out: dict[str, str] = {}
    try:
        for tid, traj, track in candidates:
            v = _views(tid, traj, track, k_max)
            th = store.put(tid, traj.frames_jpeg)
            pub_th, priv_th = th[: v.n_pub], th[v.n_pub :]
            rec = traj.recording_id
            other = next((priv_key[h] for h in v.pub_key if h in priv_key), None) or next(
                (pub_key[h] for h in v.priv_key if h in pub_key), None
            )
            if other is None and v.pub_key & v.priv_key:
                other = tid
            if other is None and v.priv_key & elsewhere:
                out[tid] = (
                    "withheld: another split publishes one of its private frames (a duplicated recording)"
                )
                continue
            pub_pos = set(map(tuple, v.pub_xy.tolist()))
            priv_pos = set(map(tuple, v.priv_xy.tolist()))
            for o in kept[rec] if other is None else ():
                if _shares_position(o.priv_xy, pub_pos) or _shares_position(o.pub_xy, priv_pos):
                    other = o.tid
                    break
                o_th = store.get(o.tid)
                if _near(pub_th, o_th[o.n_pub :]) or _near(priv_th, o_th[: o.n_pub]):
                    other = o.tid
                    break
            if other is not None:
                whose = "it keeps" if other == tid else f"{other} keeps"
                out[tid] = f"withheld: it would publish a view or pose {whose} private (a revisited place)"
                continue
            pub_key.update(dict.fromkeys(v.pub_key, tid))
            priv_key.update(dict.fromkeys(v.priv_key, tid))
            kept[rec].append(_Kept(tid, v.n_pub, v.pub_xy, v.priv_xy))
    finally:
        if thumbs is None:
            store.close()
    return out


def check_release(dataset_dir: Path, lcvn_dir: Path | None, facts: PrivateFacts) -> list[str]:
    """Every leak of a private value of ``facts`` in the staged release (empty: none)."""
    c = _Checker(facts)
    if len(facts) == 0:
        return []
    _check_dataset(c, dataset_dir)
    if lcvn_dir is not None and lcvn_dir.is_dir():
        _check_lcvn(c, lcvn_dir)
    return c.leaks


def refuse_leaks(leaks: Iterable[str]) -> None:
    """Raise the export's one-line refusal when ``leaks`` is not empty."""
    leaks = list(leaks)
    if leaks:
        more = f" (and {len(leaks) - 1} more)" if len(leaks) > 1 else ""
        raise StoreError(
            f"export refused: the release would publish private test data: {leaks[0]}{more}",
            hint="nothing was written. The leak names the file and the value: a test frame or pose "
            "that another split publishes means one recording was ingested twice (remove the copy "
            "and rebuild from split); a value in a field of your own must not copy private data",
        )


__all__ = [
    "NEAR_LEVELS",
    "PrivateFacts",
    "ThumbStore",
    "check_release",
    "frame_keys",
    "publishable",
    "refuse_leaks",
    "thumbnail",
]
