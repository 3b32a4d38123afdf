"""Leaderboard entries: one JSON file per scored submission under ``leaderboard/entries/``.

An entry is the scorer's ``leaderboard_entry(scores)`` (method block of the predictions header,
navigation and imagination summaries, protocol name + file hash, manifest and predictions hashes,
split, date) wrapped with its own format name and version and the lcvn-bench version that scored it.
``add_entry`` refuses what the board must not show: an unknown protocol or a protocol file whose
hash differs from the shipped one, a compat length policy, the train split, a malformed score, a
second entry with the same (method, split, predictions hash), and an entry whose evaluation
trajectories are in its training data (``held_out.status`` "overlap", ``scoring.heldout``) unless
asked to enter it marked as not held out.

Method names are compared in a normal form (``normal_name``: NFKC, format characters such as
zero-width spaces removed, case-folded), so ``Oracle`` or ``oracle`` + U+200B is the oracle.
"""

from __future__ import annotations

import json
import math
import re
import unicodedata
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lcvn_bench.errors import StoreError, UsageError
from lcvn_bench.hashing import sha256_file
from lcvn_bench.records import SPLITS
from lcvn_bench.tables import atomic_write_bytes

ENTRY_FORMAT = "lcvn-bench/leaderboard-entry"
ENTRY_VERSION = 1
#: Splits a board shows (train is never scored for the board).
BOARD_SPLITS: tuple[str, ...] = tuple(s for s in SPLITS if s != "train")
NAV_METRICS = ("ate_m", "rpe_m", "rpe_rot_deg", "fde_m", "sr", "ate_steps", "fde_steps", "stop_rate")
ENTRY_KEYS = {
    "entry_format", "entry_version", "method", "split", "protocol", "scorer", "lcvn_bench_version",
    "manifest_sha256", "predictions_sha256", "length_policy", "metrics", "skipped_metrics", "date",
}  # fmt: skip
#: Keys an entry may have besides ENTRY_KEYS: ``dataset`` {name, synthetic} and ``held_out``
#: {status, counts} (entries scored before they existed lack them: held-out status unknown).
OPTIONAL_KEYS = {"dataset", "held_out"}
HELD_OUT_STATUSES = ("held_out", "overlap", "unknown")
TRACKS = ("navigation", "imagination")
#: Methods that read the ground truth: scorer checks, shown apart from the ranked entries (RULES.md 4).
CHECK_METHODS = frozenset({"oracle"})
_HEX64 = re.compile(r"^[0-9a-f]{64}$")


def normal_name(name: str) -> str:
    """A method name as compared: NFKC, Unicode format characters (zero-width spaces and joiners,
    bidi marks) removed, whitespace collapsed, case-folded."""
    s = unicodedata.normalize("NFKC", name)
    s = "".join(ch for ch in s if unicodedata.category(ch) != "Cf")
    return " ".join(s.split()).casefold()


def is_check(entry: Mapping[str, Any]) -> bool:
    """Whether an entry is a scorer self-check (the oracle), never a ranked method."""
    return normal_name(str(entry["method"]["name"])) in CHECK_METHODS


def held_out_status(entry: Mapping[str, Any]) -> str:
    """held_out, overlap or unknown (an entry scored before the check existed)."""
    return str((entry.get("held_out") or {}).get("status") or "unknown")


def tracks_of(entry: Mapping[str, Any]) -> tuple[str, ...]:
    """The tracks an entry competes in: its method's declaration, or (entries made before methods
    declared them) navigation, plus imagination when it has imagination metrics."""
    declared = entry["method"].get("tracks")
    if declared:
        return tuple(t for t in TRACKS if t in declared)
    return ("navigation",) + (("imagination",) if entry["metrics"].get("imagination") else ())


def is_synthetic(entry: Mapping[str, Any]) -> bool:
    """Whether an entry was scored on data built from the procedural demo world."""
    return bool((entry.get("dataset") or {}).get("synthetic"))


def _slug(text: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    return s[:60] or "method"


def entry_filename(entry: Mapping[str, Any]) -> str:
    """``<split>--<method slug>--<first 12 hex of the predictions hash>.json``."""
    return f"{entry['split']}--{_slug(entry['method']['name'])}--{entry['predictions_sha256'][:12]}.json"


def entry_key(entry: Mapping[str, Any]) -> tuple[str, str, str]:
    """What makes an entry unique: (normal method name, split, predictions hash)."""
    return (normal_name(entry["method"]["name"]), entry["split"], entry["predictions_sha256"])


def _known_protocol(protocol: Any, where: str) -> None:
    from lcvn_bench.scoring.protocol import load_protocol

    if not isinstance(protocol, Mapping) or not isinstance(protocol.get("name"), str):
        raise StoreError(f"{where}: no protocol name")
    try:
        shipped = load_protocol(protocol["name"])
    except UsageError as exc:
        raise StoreError(f"{where}: unknown protocol {protocol['name']!r}") from exc
    if protocol.get("sha256") != shipped.sha256:
        raise StoreError(
            f"{where}: protocol {shipped.name} hash {str(protocol.get('sha256'))[:12]}... is not the shipped "
            f"file's ({shipped.sha256[:12]}...)",
            hint="score with an unmodified lcvn-bench",
        )


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate_entry(entry: Any, where: str) -> dict[str, Any]:
    """Check an entry's structure and values; raises StoreError naming ``where`` and the field."""
    if not isinstance(entry, dict):
        raise StoreError(f"{where}: an entry must be a JSON object")
    if entry.get("entry_format") != ENTRY_FORMAT or entry.get("entry_version") != ENTRY_VERSION:
        raise StoreError(f"{where}: not a {ENTRY_FORMAT} v{ENTRY_VERSION} file")
    missing = sorted(ENTRY_KEYS - set(entry))
    unknown = sorted(set(entry) - ENTRY_KEYS - OPTIONAL_KEYS)
    if missing or unknown:
        raise StoreError(f"{where}: missing key(s) {missing}, unknown key(s) {unknown}")
    method = entry["method"]
    if not isinstance(method, dict) or not isinstance(method.get("name"), str) or not method["name"].strip():
        raise StoreError(f"{where}: method.name must be a non-empty string")
    tracks = method.get("tracks")
    if tracks is not None and (
        not isinstance(tracks, list) or not tracks or not all(t in TRACKS for t in tracks)
    ):
        raise StoreError(f"{where}: method.tracks must be a non-empty list of {', '.join(TRACKS)}")
    ho = entry.get("held_out")
    if ho is not None and (not isinstance(ho, dict) or ho.get("status") not in HELD_OUT_STATUSES):
        raise StoreError(f"{where}: held_out.status must be one of {', '.join(HELD_OUT_STATUSES)}")
    ds = entry.get("dataset")
    if ds is not None and (
        not isinstance(ds, dict)
        or set(ds) != {"name", "synthetic"}
        or not isinstance(ds["name"], str)
        or not isinstance(ds["synthetic"], bool)
    ):
        raise StoreError(f"{where}: dataset must be {{'name': str, 'synthetic': bool}}, got {ds!r}")
    if entry["split"] not in BOARD_SPLITS:
        raise StoreError(f"{where}: split {entry['split']!r} is not on the board", hint=f"use {BOARD_SPLITS}")
    _known_protocol(entry["protocol"], where)
    if entry["length_policy"] != "hold":
        raise StoreError(f"{where}: length policy {entry['length_policy']!r}; the board uses 'hold' only")
    for key in ("manifest_sha256", "predictions_sha256"):
        if not isinstance(entry[key], str) or not _HEX64.match(entry[key]):
            raise StoreError(f"{where}: {key} must be 64 lower-case hex digits")
    metrics = entry["metrics"]
    nav = metrics.get("navigation") if isinstance(metrics, dict) else None
    if not isinstance(nav, dict):
        raise StoreError(f"{where}: metrics.navigation is missing")
    for k in NAV_METRICS:
        if not _number(nav.get(k)):
            raise StoreError(f"{where}: metrics.navigation.{k} must be a finite number, got {nav.get(k)!r}")
    if not isinstance(nav.get("n_episodes"), int) or nav["n_episodes"] < 1:
        raise StoreError(f"{where}: metrics.navigation.n_episodes must be a positive integer")
    im = metrics.get("imagination")
    if im is not None:
        if not isinstance(im, dict):
            raise StoreError(f"{where}: metrics.imagination must be an object or null")
        for k, v in im.items():
            if v is not None and not _number(v):
                raise StoreError(f"{where}: metrics.imagination.{k} must be a finite number or null")
    if not isinstance(entry["date"], str) or not re.match(r"^\d{4}-\d{2}-\d{2}", entry["date"]):
        raise StoreError(f"{where}: date must be an ISO 8601 date")
    return entry


def entry_from_scores(scores: Mapping[str, Any], *, imagination_extra: bool = True) -> dict[str, Any]:
    """The entry of a scores.json object (via the scorer's ``leaderboard_entry``), validated."""
    from lcvn_bench.scoring.score import leaderboard_entry

    for key in ("split", "protocol", "navigation", "manifest_sha256", "predictions_sha256", "date"):
        if key not in scores:
            raise UsageError(
                f"not a scores.json object: no '{key}'", hint="pass the output of `lcvn-bench score`"
            )
    if not scores.get("method") or not isinstance(scores["method"], Mapping):
        raise UsageError("scores.json has no method block (the predictions header's 'method')")
    base = leaderboard_entry(scores)
    im = scores.get("imagination")
    if imagination_extra and im is not None and base["metrics"]["imagination"] is not None:
        # The context size and counts tell a reader what the image numbers average over.
        base["metrics"]["imagination"] = {
            **base["metrics"]["imagination"],
            "context_frames": im.get("context_frames"),
            "n_one_step_frames": im.get("n_one_step_frames"),
            "n_rollout_episodes": im.get("n_rollout_episodes"),
            # lcvn-v2: the size of the board's @8 set, fixed by the protocol
            "n_rollout_episodes@8": (im.get("n_rollout_episodes_at") or {}).get("8"),
        }
    scorer = base.get("scorer") or {}
    entry = {
        "entry_format": ENTRY_FORMAT,
        "entry_version": ENTRY_VERSION,
        **base,
        "lcvn_bench_version": scorer.get("version"),
    }
    return validate_entry(entry, "scores")


def _read_entry(f: Path) -> Any:
    try:
        return json.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StoreError(f"{f}: not a readable JSON entry ({exc})") from exc


def load_entries(entries_dir: str | Path) -> list[dict[str, Any]]:
    """Every ``*.json`` entry under ``entries_dir`` (sorted by file name), validated."""
    d = Path(entries_dir)
    if not d.is_dir():
        raise UsageError(f"entries directory {d} does not exist", hint="create it or pass --entries DIR")
    out = []
    seen: dict[tuple[str, str, str], str] = {}
    for f in sorted(d.glob("*.json")):
        entry = validate_entry(_read_entry(f), str(f))
        key = entry_key(entry)
        if key in seen:
            raise StoreError(f"{f}: duplicates {seen[key]} (same method, split and predictions hash)")
        seen[key] = f.name
        out.append(entry)
    return out


def entry_json(entry: Mapping[str, Any]) -> bytes:
    """The stored bytes of an entry: sorted keys, two-space indent, final newline (stable diffs)."""
    return (json.dumps(entry, sort_keys=True, indent=2, ensure_ascii=False, allow_nan=False) + "\n").encode()


def add_entry(
    scores_path: str | Path,
    entries_dir: str | Path,
    *,
    predictions_path: str | Path | None = None,
    exist_ok: bool = False,
    allow_overlap: bool = False,
) -> Path:
    """Validate a scores.json and store it as a new entry; returns the entry file.

    An entry whose evaluation trajectories are in its method's training data (``held_out.status``
    "overlap") is refused; ``allow_overlap`` enters it, marked on the board as not held out. An
    entry without a training record is entered with status "unknown", marked as such.

    ``predictions_path``, when given, must hash to the scores' predictions SHA-256 (a check that the
    scores belong to the file being submitted). ``exist_ok`` returns the existing entry file instead
    of failing when the same (method, split, predictions hash) is already entered (re-runs of a
    deterministic baseline), leaving it untouched.
    """
    p = Path(scores_path)
    try:
        scores = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise UsageError(f"{p} does not exist") from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{p}: not a readable scores.json ({exc})") from exc
    if not isinstance(scores, dict):
        raise UsageError(f"{p}: not a scores.json object")
    try:
        entry = entry_from_scores(scores)
    except StoreError as exc:
        raise UsageError(f"{p}: {exc.message}", hint=exc.hint) from exc
    ho = entry.get("held_out") or {}
    if ho.get("status") == "overlap" and not allow_overlap:
        raise UsageError(
            f"{p}: {ho.get('n_overlap')} of the {ho.get('n_evaluated')} {entry['split']} trajectories "
            f"{entry['method']['name']!r} is scored on are in its training data: not held out",
            hint="train on data disjoint from the evaluation splits, or pass --allow-overlap to enter it "
            "marked as not held out",
        )
    if predictions_path is not None:
        digest = sha256_file(predictions_path)
        if digest != entry["predictions_sha256"]:
            raise UsageError(
                f"{predictions_path} (sha256 {digest[:12]}...) is not the file {p} scored "
                f"({entry['predictions_sha256'][:12]}...)"
            )
    d = Path(entries_dir)
    d.mkdir(parents=True, exist_ok=True)
    for f in sorted(d.glob("*.json")):
        e = validate_entry(_read_entry(f), str(f))
        if entry_key(e) == entry_key(entry):
            if exist_ok:
                return f
            raise UsageError(
                f"an entry for method {entry['method']['name']!r} on {entry['split']} with predictions "
                f"{entry['predictions_sha256'][:12]}... already exists",
                hint="each predictions file is entered once",
            )
    out = d / entry_filename(entry)
    if out.exists():
        raise UsageError(f"{out} already exists")
    atomic_write_bytes(out, entry_json(entry))
    return out
