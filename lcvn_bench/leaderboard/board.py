"""The board's rows, shared by the markdown and the HTML renderers: the columns, the groups of
comparable entries (one split and one manifest) in ranking order, and the number formats.

Entries are grouped by (split, manifest hash): two manifests of one split are two different ground
truths (a demo build and the released data, say) and are never ranked together. Within a group the
navigation table is sorted by SR (descending), then ATE (ascending), then method name and predictions
hash; the imagination table (entries that declared imagination) by one-step SSIM, then PSNR.

Scorer checks (the oracle, which replays the ground truth) are never ranked: each group lists them in
a table of their own after the ranked ones (RULES.md 4). Entries scored on data built from the
procedural demo world say so: the group title, and the board title when every entry is synthetic.

A navigation table ranks only entries that compete in navigation (``method.tracks``) and are held
out; imagination-only methods (copy-last-frame, a world model alone) and entries whose evaluation
data is in their training data are listed apart, unranked. Entries whose training data is not
declared are ranked and marked. Two entries of one method in a group are told apart by what
differs (the context k, else the predictions hash).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from lcvn_bench.leaderboard.entries import (
    BOARD_SPLITS,
    held_out_status,
    is_check,
    is_synthetic,
    normal_name,
    tracks_of,
)

PAPER_JSON = "paper/lcvn_paper.json"
PAPER_HEADING = "Reported in the paper, not reproduced here"
SYNTHETIC = "synthetic demo data"
CHECKS_HEADING = "Scorer checks, not ranked"
CHECKS_NOTE = (
    "The oracle replays the ground-truth actions: it is not a method (it reads the answer) and is never "
    "ranked. Its SR 1 and zero errors show the scorer reads this ground truth correctly."
)
APART_HEADING = "Not ranked in navigation"
APART_NOTE = (
    "Listed for reference, not ranked: methods that do not compete in navigation (imagination only: "
    "their poses are a placeholder, e.g. copy-last-frame stands still) and entries whose evaluation "
    "trajectories are in their training data (not held out)."
)
UNKNOWN_MARK = "†"
UNKNOWN_NOTE = (
    f"{UNKNOWN_MARK} training data not declared (no training record): whether the evaluation data was "
    "held out from it is unknown."
)
SYNTHETIC_NOTE = (
    "These numbers come from data built from lcvn-bench's procedural demo world (synthetic frames, poses "
    "and instructions), not from robot recordings: they show the tools work, not how methods do on LCVN."
)


@dataclass(frozen=True)
class Column:
    key: str  # path in the entry: "nav.sr", "img.ssim@8", "method", ...
    label: str
    digits: int = 3
    higher_is_better: bool | None = None


NAV_COLUMNS = (
    Column("nav.sr", "SR ↑", 3, True),
    Column("nav.ate_m", "ATE (m) ↓", 3, False),
    Column("nav.rpe_m", "RPE (m) ↓", 3, False),
    Column("nav.rpe_rot_deg", "RPE rot (°) ↓", 2, False),
    Column("nav.fde_m", "FDE (m) ↓", 3, False),
    Column("nav.ate_steps", "ATE (steps) ↓", 2, False),
    Column("nav.stop_rate", "Stop rate", 3, None),
    Column("nav.n_episodes", "Episodes", 0, None),
)
IMG_COLUMNS = (
    Column("img.context_frames", "k", 0, None),
    Column("img.ssim", "SSIM ↑", 3, True),
    Column("img.psnr", "PSNR ↑", 3, True),
    Column("img.lpips", "LPIPS ↓", 3, False),
    Column("img.dreamsim", "DreamSim ↓", 3, False),
    Column("img.ssim@8", "SSIM@8 ↑", 3, True),
    Column("img.psnr@8", "PSNR@8 ↑", 3, True),
    Column("img.lpips@8", "LPIPS@8 ↓", 3, False),
    Column("img.dreamsim@8", "DreamSim@8 ↓", 3, False),
)


@dataclass(frozen=True)
class Group:
    split: str
    manifest_sha256: str
    entries: tuple[dict[str, Any], ...]  # ranked entries, navigation order (no scorer checks)
    imagination: tuple[dict[str, Any], ...]  # ranked entries with imagination metrics, imagination order
    title: str
    checks: tuple[dict[str, Any], ...] = ()  # scorer checks (the oracle): shown apart, never ranked
    synthetic: bool = False  # every entry of the group was scored on the demo world's data
    apart: tuple[dict[str, Any], ...] = ()  # not navigating, or not held out: listed, never ranked
    labels: tuple[tuple[str, str], ...] = ()  # (predictions hash, name shown) where names repeat

    @property
    def n_episodes(self) -> int:
        first = (self.entries or self.apart or self.checks)[0]
        return int(first["metrics"]["navigation"]["n_episodes"])

    def label(self, e: Mapping[str, Any]) -> str:
        """The method name as shown: with its variant where another entry of the group shares it."""
        return dict(self.labels).get(e["predictions_sha256"], str(e["method"]["name"]))


def ranks_in_navigation(e: Mapping[str, Any]) -> bool:
    return "navigation" in tracks_of(e) and held_out_status(e) != "overlap"


def note_of(e: Mapping[str, Any]) -> str:
    """Why an entry is marked: not held out, or training data unknown ("" when neither)."""
    status = held_out_status(e)
    if status == "overlap":
        ho = e.get("held_out") or {}
        n, of = ho.get("n_overlap"), ho.get("n_evaluated")
        return f"not held out: {n} of {of} trajectories in its training data"
    if "navigation" not in tracks_of(e):
        return "imagination only"
    return ""


def _labels(entries: Sequence[Mapping[str, Any]]) -> tuple[tuple[str, str], ...]:
    by: dict[str, list[Mapping[str, Any]]] = {}
    for e in entries:
        by.setdefault(normal_name(str(e["method"]["name"])), []).append(e)
    out = []
    for same in by.values():
        if len(same) < 2:
            continue
        ks = [(e["metrics"].get("imagination") or {}).get("context_frames") for e in same]
        distinct = len(set(ks)) == len(ks) and None not in ks
        for e, k in zip(same, ks, strict=True):
            variant = f"k={k}" if distinct else f"#{e['predictions_sha256'][:6]}"
            out.append((e["predictions_sha256"], f"{e['method']['name']} ({variant})"))
    return tuple(sorted(out))


def board_title(entries: Sequence[Mapping[str, Any]]) -> str:
    """ "LCVN leaderboard", marked as synthetic demo data when every entry is."""
    if entries and all(is_synthetic(e) for e in entries):
        return f"LCVN leaderboard — {SYNTHETIC}"
    return "LCVN leaderboard"


def value(entry: Mapping[str, Any], key: str) -> Any:
    kind, _, name = key.partition(".")
    metrics = entry["metrics"]
    if kind == "nav":
        return metrics["navigation"].get(name)
    if kind == "img":
        return (metrics.get("imagination") or {}).get(name)
    raise KeyError(key)


def fmt(v: Any, digits: int) -> str:
    if v is None:
        return "—"
    if digits == 0:
        return str(int(v))
    return f"{float(v):.{digits}f}"


def _nav_key(e: Mapping[str, Any]) -> tuple[Any, ...]:
    nav = e["metrics"]["navigation"]
    return (-nav["sr"], nav["ate_m"], e["method"]["name"], e["predictions_sha256"])


def _img_key(e: Mapping[str, Any]) -> tuple[Any, ...]:
    im = e["metrics"]["imagination"] or {}

    def desc(v: Any) -> float:
        return -float(v) if v is not None else float("inf")

    return (desc(im.get("ssim")), desc(im.get("psnr")), e["method"]["name"], e["predictions_sha256"])


def groups(entries: Sequence[Mapping[str, Any]]) -> list[Group]:
    """Entries grouped by (protocol, split, manifest): the board's protocol first, splits in
    benchmark order, manifests by hash; entries scored under another protocol come after, apart
    (their numbers are not comparable: lcvn-v2 changed the imagination targets)."""
    from lcvn_bench.scoring.protocol import DEFAULT_PROTOCOL, PROTOCOLS

    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for e in entries:
        by.setdefault((e["protocol"]["name"], e["split"], e["manifest_sha256"]), []).append(dict(e))
    order = [DEFAULT_PROTOCOL, *sorted({k[0] for k in by} - {DEFAULT_PROTOCOL}, key=PROTOCOLS.index)]
    out = []
    for proto, split in ((p, s) for p in order for s in BOARD_SPLITS):
        keys = sorted(k for k in by if k[:2] == (proto, split))
        for _, split_, man in keys:
            everything = by[(proto, split_, man)]
            methods = [e for e in everything if not is_check(e)]
            es = [e for e in methods if ranks_in_navigation(e)]
            synthetic = all(is_synthetic(e) for e in everything)
            title = split if len(keys) == 1 else f"{split} (manifest {man[:12]})"
            if synthetic:
                title += f", {SYNTHETIC}"
            if proto != DEFAULT_PROTOCOL:
                title += f", scored under {proto} (shown apart: not comparable with {DEFAULT_PROTOCOL})"
            out.append(
                Group(
                    split=split,
                    manifest_sha256=man,
                    entries=tuple(sorted(es, key=_nav_key)),
                    imagination=tuple(
                        sorted(
                            (
                                e
                                for e in methods
                                if e["metrics"].get("imagination")
                                and "imagination" in tracks_of(e)
                                and held_out_status(e) != "overlap"
                            ),
                            key=_img_key,
                        )
                    ),
                    title=title,
                    checks=tuple(sorted((e for e in everything if is_check(e)), key=_nav_key)),
                    synthetic=synthetic,
                    apart=tuple(sorted((e for e in methods if not ranks_in_navigation(e)), key=_nav_key)),
                    labels=_labels(everything),
                )
            )
    return out


def protocol_line(entries: Sequence[Mapping[str, Any]]) -> str:
    protos = sorted({(e["protocol"]["name"], e["protocol"]["sha256"]) for e in entries})
    if not protos:
        from lcvn_bench.scoring.protocol import load_protocol

        p = load_protocol()
        protos = [(p.name, p.sha256)]
    return ", ".join(f"`{n}` (protocol file sha256 `{h[:12]}`)" for n, h in protos)
