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
import re
from collections import defaultdict
from collections.abc import Iterable, Iterator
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


def _sha(b: bytes) -> str:
    return hashlib.sha256(b).hexdigest()


def thumbnail(jpeg: bytes) -> np.ndarray:
    """16x16 RGB thumbnail (float32 levels) of an encoded frame."""
    from PIL import Image

    with Image.open(io.BytesIO(jpeg)) as im:
        im.draft("RGB", (THUMB_PX * 4, THUMB_PX * 4))  # JPEG: decode at a reduced scale (fast)
        g = im.convert("RGB").resize((THUMB_PX, THUMB_PX), Image.Resampling.BOX)
        return np.asarray(g, dtype=np.float32)


@dataclass
class PrivateFacts:
    """Digests of what the blind split keeps private, keyed by the trajectories' public ids."""

    k_max: int
    frames: dict[str, tuple[str, int]] = field(default_factory=dict)  # sha256 -> (public id, index)
    # recording -> (public id, frame index, 16x16 RGB thumbnail as uint8: its levels are integers)
    thumbs: dict[str, list[tuple[str, int, np.ndarray]]] = field(default_factory=lambda: defaultdict(list))
    positions: dict[str, set[tuple[float, float]]] = field(default_factory=lambda: defaultdict(set))
    recording: dict[str, str] = field(default_factory=dict)  # public id -> recording id
    track: dict[str, str] = field(default_factory=dict)  # public id -> navigation / imagination
    segment_ids: dict[str, str] = field(default_factory=dict)  # segment id -> public id
    _stacked: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    def add(self, traj: Any, segment_id: str, track: str) -> None:
        """Record ``traj`` (full: every frame and pose, its public id already set)."""
        tid, rec = traj.id, traj.recording_id
        self.recording[tid], self.track[tid] = rec, track
        self.segment_ids[segment_id] = tid
        first_private = self.k_max if track == "imagination" else 1
        for i, f in enumerate(traj.frames_jpeg[first_private:], start=first_private):
            self.frames.setdefault(_sha(f), (tid, i))
            self.thumbs[rec].append((tid, i, thumbnail(f).astype(np.uint8)))
        if track != "imagination":  # the imagination part publishes its poses
            self.positions[rec].update(map(tuple, np.asarray(traj.xy_m, dtype=np.float64).tolist()))

    def __len__(self) -> int:
        return len(self.track)

    def stacked_thumbs(self, rec: str) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(public ids, frame indices, (N, 16, 16, 3) uint8 thumbnails) of a recording's private
        frames, in the order they were added; stacked on the first call (the list is dropped)."""
        got = self._stacked.get(rec)
        if got is None:
            rows = self.thumbs.pop(rec, None)
            if not rows:
                return None
            got = self._stacked[rec] = (
                np.array([t for t, _, _ in rows]),
                np.array([i for _, i, _ in rows]),
                np.stack([th for _, _, th in rows]),
            )
        return got


@dataclass
class _Checker:
    facts: PrivateFacts
    leaks: list[str] = field(default_factory=list)

    def leak(self, msg: str) -> None:
        self.leaks.append(msg)

    def frame(self, where: str, jpeg: bytes, tid: str | None, recording: str | None) -> None:
        hit = self.facts.frames.get(_sha(jpeg))
        if hit is not None:
            self.leak(f"{where} is private frame {hit[1]} of test trajectory {hit[0]}")
            return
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
        private = self.facts.positions.get(recording)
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
        for i, fr in enumerate(r["frames"]):
            c.frame(f"{where} frame {i}", fr["bytes"], tid, rec)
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
        for q in jpgs:
            c.frame(f"{where}/{q.name}", q.read_bytes(), tid, rec)
        if "position" in data:
            c.positions(where, np.asarray(data["position"]).tolist(), rec)
        if tid in facts.track:
            leaked = sorted({"position", "yaw", "delta", "segment_start"} & set(data))
            if leaked or len(jpgs) != 1:
                c.leak(f"{where}: a withheld folder holds {len(jpgs)} frame(s) and key(s) {leaked}")
    for p in sorted(lcvn_dir.glob("*")):
        if p.is_file():
            _check_other_file(c, p)


@dataclass
class _Views:
    """What one withheld trajectory would publish and what it keeps private."""

    pub_sha: set[str]
    priv_sha: set[str]
    pub_th: np.ndarray  # (n, 16, 16, 3)
    priv_th: np.ndarray
    pub_pos: set[tuple[float, float]]
    priv_pos: set[tuple[float, float]]


def _views(traj: Any, track: str, k_max: int) -> _Views:
    n_pub = k_max if track == "imagination" else 1
    pub, priv = traj.frames_jpeg[:n_pub], traj.frames_jpeg[n_pub:]
    xy = set(map(tuple, np.asarray(traj.xy_m, dtype=np.float64).tolist()))
    empty = np.zeros((0, THUMB_PX, THUMB_PX, 3), np.float32)
    return _Views(
        {_sha(f) for f in pub},
        {_sha(f) for f in priv},
        np.stack([thumbnail(f) for f in pub]) if pub else empty,
        np.stack([thumbnail(f) for f in priv]) if priv else empty,
        xy if track == "imagination" else set(),  # the imagination part publishes its poses
        set() if track == "imagination" else xy,
    )


def _near(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether any thumbnail of ``a`` nearly equals any of ``b``."""
    if not len(a) or not len(b):
        return False
    diff = np.abs(a[:, None] - b[None, :]).mean(axis=(2, 3, 4))
    return bool((diff <= NEAR_LEVELS).any())


def publishable(
    candidates: Iterable[tuple[str, Any, str]], k_max: int, elsewhere: frozenset[str] | set[str] = frozenset()
) -> dict[str, str]:
    """The withheld trajectories (id -> reason) that cannot be published beside the others.

    ``candidates`` are (id, full trajectory, track) in publishing order; each is kept unless what it
    would publish equals (frames: by digest, anywhere; by thumbnail within its recording; positions
    within its recording) what a kept one keeps private, or the other way round, or its own
    private frames repeat its public ones, or one of its private frames is published by another
    split (``elsewhere``: frame digests; a recording duplicated into another split). Greedy in the
    given (opaque, unordered) order.
    """
    pub_sha: dict[str, str] = {}
    priv_sha: dict[str, str] = {}
    kept: dict[str, list[tuple[str, _Views]]] = defaultdict(list)  # recording -> kept views
    out: dict[str, str] = {}
    for tid, traj, track in candidates:
        v = _views(traj, track, k_max)
        rec = traj.recording_id
        other = next((priv_sha[h] for h in v.pub_sha if h in priv_sha), None) or next(
            (pub_sha[h] for h in v.priv_sha if h in pub_sha), None
        )
        if other is None and v.pub_sha & v.priv_sha:
            other = tid
        if other is None and v.priv_sha & elsewhere:
            out[tid] = "withheld: another split publishes one of its private frames (a duplicated recording)"
            continue
        for oid, o in kept[rec] if other is None else ():
            if (
                _near(v.pub_th, o.priv_th)
                or _near(v.priv_th, o.pub_th)
                or v.pub_pos & o.priv_pos
                or v.priv_pos & o.pub_pos
            ):
                other = oid
                break
        if other is not None:
            whose = "it keeps" if other == tid else f"{other} keeps"
            out[tid] = f"withheld: it would publish a view or pose {whose} private (a revisited place)"
            continue
        pub_sha.update(dict.fromkeys(v.pub_sha, tid))
        priv_sha.update(dict.fromkeys(v.priv_sha, tid))
        kept[rec].append((tid, v))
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


__all__ = ["NEAR_LEVELS", "PrivateFacts", "check_release", "publishable", "refuse_leaks", "thumbnail"]
