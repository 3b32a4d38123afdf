"""Held out means held out: what a method learned from, and whether it overlaps what it is scored on.

A **training record** (``trained_on``) names the trajectories a method learned from::

    {"format": "lcvn-bench/trained-on", "version": 1,
     "dataset": {"name": ..., "synthetic": bool}, "split": "train",
     "n_trajectories": N, "trajectories": [ids], "recordings": [recording ids],
     "frames_sha256": [per-trajectory frame digests, as the manifests' frames_sha256],
     "inherits": [records of models it was built on (an agent's world model)],
     "sha256": digest of the rest}

A trained checkpoint carries it as ``trained_on.json`` next to its ``config.json`` (written by the
training loop); ``predict`` puts it into the predictions header's ``method.trained_on``; a baseline
fitted on a split records that split; a baseline that learns nothing records no trajectory. The
scorer compares the record with the manifest it scores against (``held_out``): an evaluation
trajectory overlaps when its frames digest is one of the record's (the same segment, in any
build), or its recording is one of the record's recordings (splits are made per recording, so a
shared recording is leakage) - recordings are compared only between data of one kind (synthetic or
not: the demo world reuses the real datasets' recording names). No record: ``unknown``.

The header is one line, which the protocol limits (lcvn-v1: 1 MiB), and a record grows with the
training split (~100 bytes a trajectory: 2.9 MB for a 40k-trajectory build's). A record over
``INLINE_MAX_BYTES`` therefore goes to a file beside the predictions, and the header holds a
**reference** to it::

    {"format": "lcvn-bench/trained-on-file", "version": 1,
     "file": "<predictions stem>.trained_on.json", "sha256": the record's sha256, "n_trajectories": N}

The scorer reads the file (a plain name in the predictions file's folder), checks it is a record and
that its sha256 is the reference's: the header's bytes, and so the predictions hash, still fix the
record.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeGuard

from lcvn_bench.errors import StoreError
from lcvn_bench.hashing import sha256_json

RECORD_FILE = "trained_on.json"
RECORD_FORMAT = "lcvn-bench/trained-on"
RECORD_VERSION = 1
REF_FORMAT = "lcvn-bench/trained-on-file"
REF_VERSION = 1
REF_KEYS = frozenset({"format", "version", "file", "sha256", "n_trajectories"})
#: a record whose compact JSON is larger goes to a file beside the predictions (a quarter of the
#: frozen protocols' 1 MiB line limit, which the rest of the header shares)
INLINE_MAX_BYTES = 256 * 1024
#: the largest referenced record read (~600k trajectories): json.loads holds it all in memory
REF_MAX_BYTES = 64 * 1024 * 1024
STATUSES = ("held_out", "overlap", "unknown")


def _seal(body: dict[str, Any]) -> dict[str, Any]:
    body = {k: v for k, v in body.items() if k != "sha256"}
    body["sha256"] = sha256_json(body)
    return body


def empty_record() -> dict[str, Any]:
    """The record of a method that learns from no trajectory (stand-still, copy-last-frame)."""
    return make_record([], dataset={"name": "", "synthetic": False}, split="")


def make_record(
    trajectories: Iterable[tuple[str, str, str]],
    *,
    dataset: Mapping[str, Any],
    split: str,
    inherits: Iterable[Mapping[str, Any] | None] = (),
) -> dict[str, Any]:
    """The record of (trajectory id, recording id, frames digest) triples. An inherited record that
    is None (a world model without one) is kept as null: the record is then incomplete."""
    rows = sorted(set(trajectories))
    return _seal(
        {
            "format": RECORD_FORMAT,
            "version": RECORD_VERSION,
            "dataset": {"name": str(dataset.get("name", "")), "synthetic": bool(dataset.get("synthetic"))},
            "split": split,
            "n_trajectories": len(rows),
            "trajectories": [r[0] for r in rows],
            "recordings": sorted({r[1] for r in rows}),
            "frames_sha256": sorted({r[2] for r in rows}),
            "inherits": [None if r is None else dict(r) for r in inherits],
        }
    )


def record_from_dataset(
    dataset_dir: str | Path, split: str, ids: Iterable[str] | None = None, **kw: Any
) -> dict[str, Any] | None:
    """The record of ``ids`` (default: all) of ``split`` of an exported dataset folder; None for a
    dataset that is not a local folder (a Hub id: no rows to digest here)."""
    from lcvn_bench.dataset.rows import iter_export_rows
    from lcvn_bench.scoring.manifest import _frames_digest as frames_digest  # the same digest

    d = Path(dataset_dir)
    if not (d / "data").is_dir():
        return None
    want = None if ids is None else set(ids)
    rows = []
    for r in iter_export_rows(d, split, columns=["id", "recording_id", "frames"]):
        if want is None or r["id"] in want:
            rows.append((r["id"], r["recording_id"], frames_digest([f["bytes"] for f in r["frames"]])))
    return make_record(rows, dataset=_dataset_of(d), split=split, **kw)


def _dataset_of(d: Path) -> dict[str, Any]:
    """Name and synthetic flag of an exported dataset, from its export report."""
    try:
        rep = json.loads((d / "export_report.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {"name": "", "synthetic": False}
    return {"name": str(rep.get("pretty_name") or ""), "synthetic": bool(rep.get("synthetic"))}


def check_record(rec: Any, where: str) -> dict[str, Any]:
    """``rec`` if it is a well-formed, unmodified record; raises StoreError naming ``where``."""
    if (
        not isinstance(rec, dict)
        or rec.get("format") != RECORD_FORMAT
        or rec.get("version") != RECORD_VERSION
    ):
        raise StoreError(f"{where}: not a {RECORD_FORMAT} v{RECORD_VERSION} record")
    for k in ("trajectories", "recordings", "frames_sha256", "inherits"):
        if not isinstance(rec.get(k), list):
            raise StoreError(f"{where}: training record lacks the list '{k}'")
    if rec.get("sha256") != _seal(rec)["sha256"]:
        raise StoreError(f"{where}: training record edited (its sha256 does not match its content)")
    for i, parent in enumerate(rec["inherits"]):
        if parent is not None:
            check_record(parent, f"{where}: inherits[{i}]")
    return rec


def load_record(model_dir: str | Path) -> dict[str, Any] | None:
    """The record of a checkpoint folder, or None when it has none (trained before records)."""
    p = Path(model_dir) / RECORD_FILE
    if not p.is_file():
        return None
    try:
        rec = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise StoreError(f"{p}: not a readable training record ({exc})") from exc
    return check_record(rec, str(p))


def write_record(model_dir: str | Path, rec: Mapping[str, Any]) -> Path:
    return _write_json(Path(model_dir) / RECORD_FILE, rec)


def _write_json(p: Path, rec: Mapping[str, Any]) -> Path:
    from lcvn_bench.tables import atomic_write_bytes

    atomic_write_bytes(p, (json.dumps(rec, indent=1, sort_keys=True) + "\n").encode())
    return p


def is_reference(value: Any) -> TypeGuard[dict[str, Any]]:
    """Whether a header's ``method.trained_on`` is a reference to a record file (not a record)."""
    return isinstance(value, dict) and value.get("format") == REF_FORMAT


def sidecar_path(predictions_path: str | Path) -> Path:
    """Where a predictions file's referenced record lives: ``<stem>.trained_on.json`` beside it."""
    p = Path(predictions_path)
    return p.with_name(f"{p.stem}.{RECORD_FILE}")


def for_header(rec: Mapping[str, Any] | None, predictions_path: str | Path) -> Any:
    """What a predictions header's ``method.trained_on`` holds for ``rec``: the record itself when
    its compact JSON fits ``INLINE_MAX_BYTES``, else a reference to ``sidecar_path`` (written
    here). A sidecar left by an earlier run of the same file is removed when the record is inline."""
    side = sidecar_path(predictions_path)
    if rec is None or len(json.dumps(rec, separators=(",", ":"))) <= INLINE_MAX_BYTES:
        side.unlink(missing_ok=True)
        return None if rec is None else dict(rec)
    _write_json(side, rec)
    return {
        "format": REF_FORMAT,
        "version": REF_VERSION,
        "file": side.name,
        "sha256": rec["sha256"],
        "n_trajectories": int(rec["n_trajectories"]),
    }


def check_reference(ref: Any, where: str) -> dict[str, Any]:
    """``ref`` if it is a well-formed record reference; raises StoreError naming ``where``."""
    if not isinstance(ref, dict) or ref.get("version") != REF_VERSION:
        raise StoreError(f"{where}: not a {REF_FORMAT} v{REF_VERSION} reference")
    extra = sorted(set(ref) - REF_KEYS)
    if extra:
        raise StoreError(f"{where}: unknown key {extra[0]!r} in the record reference")
    name, digest, n = ref.get("file"), ref.get("sha256"), ref.get("n_trajectories")
    if not isinstance(name, str) or not _plain_name(name):
        raise StoreError(
            f"{where}: 'file' must be a plain file name in the predictions file's folder, got {name!r}"[:300]
        )
    if not isinstance(digest, str) or len(digest) != 64:
        raise StoreError(f"{where}: 'sha256' must be the record's 64-hex digest")
    if type(n) is not int or n < 0:
        raise StoreError(f"{where}: 'n_trajectories' must be a non-negative integer")
    return ref


def _plain_name(name: str) -> bool:
    """A bare file name the file system can take (the frame paths' rules: ``_unusable``)."""
    from lcvn_bench.scoring.validate_frames import _unusable

    return (
        bool(name) and name not in (".", "..") and not any(c in name for c in "/\\:") and not _unusable(name)
    )


def load_referenced(ref: Mapping[str, Any], base: Path) -> dict[str, Any]:
    """The record a checked reference names, read from ``base`` (the predictions file's folder);
    raises StoreError saying what is wrong with the file and how to fix it."""
    p = base / str(ref["file"])
    try:
        real, base_real = p.resolve(), base.resolve()
        size = real.stat().st_size if real.is_file() else None
    except (OSError, RuntimeError) as exc:
        raise StoreError(f"record file {ref['file']!r} cannot be read ({exc})") from None
    if real.parent != base_real:
        raise StoreError(
            f"record file {ref['file']!r} resolves outside the predictions file's folder (symlink); "
            "copy it in"
        )
    if size is None:
        raise StoreError(
            f"record file {ref['file']!r} does not exist beside the predictions; "
            "keep the file `lcvn-bench predict`/`baseline` wrote with them"
        )
    if size > REF_MAX_BYTES:
        raise StoreError(f"record file {ref['file']!r} is {size} bytes, the limit is {REF_MAX_BYTES}")
    try:
        rec = json.loads(real.read_bytes())
    except (OSError, ValueError) as exc:
        raise StoreError(f"record file {ref['file']!r} is not readable JSON ({exc})"[:300]) from None
    check_record(rec, f"record file {ref['file']!r}")
    if rec["sha256"] != ref["sha256"] or rec["n_trajectories"] != ref["n_trajectories"]:
        raise StoreError(
            f"record file {ref['file']!r} is not the record the header names (sha256 "
            f"{str(rec['sha256'])[:12]}... vs {str(ref['sha256'])[:12]}...); use the file written with "
            "these predictions"
        )
    return rec


def checkpoint_record(ref: str | Path, demo_name: str = "") -> dict[str, Any] | None:
    """The record of a checkpoint reference (``demo``, a run or model folder); None for one without
    a record, or a Hub id (not fetched)."""
    from lcvn_bench.models.checkpoint import resolve_checkpoint

    where = Path(resolve_checkpoint(ref, demo_name))
    return load_record(where) if where.is_dir() else None


def record_for_run(run_info: Mapping[str, Any] | None, ids: Iterable[str]) -> dict[str, Any] | None:
    """The record of a training run (``training.train``): the ``ids`` of ``run_info['split']`` of
    ``run_info['dataset']``, inheriting the record of the world model named by ``run_info['wm']``
    (an LCVN-AC agent learns inside it). None when the run names no local dataset."""
    info = dict(run_info or {})
    if not info.get("dataset") or not info.get("split"):
        return None
    inherits: list[dict[str, Any] | None] = []
    if info.get("wm"):
        from lcvn_bench.models.registry import model_by_family

        inherits.append(checkpoint_record(str(info["wm"]), model_by_family("wm").demo_checkpoint))
    return record_from_dataset(str(info["dataset"]), str(info["split"]), list(ids), inherits=inherits)


def _flatten(rec: Mapping[str, Any]) -> tuple[list[Mapping[str, Any]], bool]:
    """Every record in ``rec``'s tree, and whether the tree is complete (no null inherited record)."""
    out, complete = [rec], True
    for parent in rec.get("inherits") or []:
        if parent is None:
            complete = False
            continue
        more, ok = _flatten(parent)
        out += more
        complete &= ok
    return out, complete


def summary(rec: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """What an entry keeps of a record: its digest and sizes (the lists stay in the predictions)."""
    if rec is None:
        return None
    recs, complete = _flatten(rec)
    return {
        "sha256": rec["sha256"],
        "n_trajectories": sum(int(r["n_trajectories"]) for r in recs),
        "n_recordings": len({x for r in recs for x in r["recordings"]}),
        "datasets": sorted({r["dataset"]["name"] for r in recs if r["n_trajectories"]}),
        "complete": complete,
    }


def held_out(rec: Mapping[str, Any] | None, manifest: Mapping[str, Any]) -> dict[str, Any]:
    """The ``held_out`` block of a scores.json: status (held_out / overlap / unknown) and counts.

    Only counts of overlapping evaluation trajectories are reported, never which ones (the blind
    split's ids and digests stay out of the returned scores)."""
    trajs = manifest["trajectories"]
    if rec is None:
        return {"status": "unknown", "why": "the method declares no training record (method.trained_on)"}
    recs, complete = _flatten(rec)
    synthetic = bool(manifest.get("synthetic"))
    frames = {d for r in recs for d in r["frames_sha256"]}
    recordings = {x for r in recs if bool(r["dataset"]["synthetic"]) == synthetic for x in r["recordings"]}
    by_frames = [t for t, tr in trajs.items() if tr.get("frames_sha256") in frames]
    by_rec = [t for t, tr in trajs.items() if tr.get("recording_id") in recordings]
    over = sorted(set(by_frames) | set(by_rec))
    out: dict[str, Any] = {
        "status": "overlap" if over else ("held_out" if complete else "unknown"),
        "trained_on_sha256": rec["sha256"],
        "n_evaluated": len(trajs),
        "n_overlap": len(over),
        "n_overlap_same_frames": len(by_frames),
        "n_overlap_same_recording": len(by_rec),
    }
    if not over and not complete:
        out["why"] = "a model it was built on (e.g. its world model) declares no training record"
    return out


__all__ = [
    "RECORD_FILE",
    "STATUSES",
    "check_record",
    "check_reference",
    "checkpoint_record",
    "empty_record",
    "for_header",
    "held_out",
    "is_reference",
    "load_record",
    "load_referenced",
    "make_record",
    "record_for_run",
    "record_from_dataset",
    "sidecar_path",
    "summary",
    "write_record",
]
