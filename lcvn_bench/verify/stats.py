"""Review statistics of a merged INSTRUCTIONS table, per style.

- counts of accepted / edited / rejected / pending (draft or failed, not reviewed yet);
- acceptance, edit and rejection rates over the reviewed rows;
- mean normalised edit distance between draft and final text over the verified rows (accepted rows
  count 0): Levenshtein distance on whitespace-normalised characters / the longer length;
- per QA flag: how rows carrying it were decided, so reviewers see whether a flag predicts rejection
  (rows without flags are the "(none)" bucket);
- pairwise agreement on the decision where a task has several annotations (read from the review
  decisions ``pull``/``import`` record in the table's metadata).
"""

from __future__ import annotations

from collections import Counter
from itertools import combinations
from pathlib import Path
from typing import Any

from lcvn_bench.records import STYLES, VERIFIED_STATUSES
from lcvn_bench.tables import read_meta, read_table, table_files
from lcvn_bench.verify.merge import norm_text

REVIEWED = ("accepted", "edited", "rejected")


def levenshtein(a: str, b: str) -> int:
    """Character edit distance (insert, delete, substitute), two-row dynamic programme."""
    if len(a) < len(b):
        a, b = b, a
    prev = list(range(len(b) + 1))
    for i, ca in enumerate(a, 1):
        cur = [i]
        for j, cb in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (ca != cb)))
        prev = cur
    return prev[-1]


def normalised_edit_distance(draft: str, final: str) -> float:
    a, b = norm_text(draft), norm_text(final)
    longest = max(len(a), len(b))
    return levenshtein(a, b) / longest if longest else 0.0


def _rate(n: int, d: int) -> float | None:
    return round(n / d, 4) if d else None


def _mean(values: list[float]) -> float | None:
    return round(sum(values) / len(values), 4) if values else None


def style_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    counts = Counter(r["status"] for r in rows)
    reviewed = sum(counts[s] for s in REVIEWED)
    dists = [
        normalised_edit_distance(r.get("draft_text") or "", r.get("text") or "")
        if r["status"] == "edited"
        else 0.0
        for r in rows
        if r["status"] in VERIFIED_STATUSES
    ]
    edited_d = [
        normalised_edit_distance(r.get("draft_text") or "", r.get("text") or "")
        for r in rows
        if r["status"] == "edited"
    ]
    flags: dict[str, Counter[str]] = {}
    for r in rows:
        if r["status"] not in REVIEWED:
            continue
        for flag in r.get("qa_flags") or ["(none)"]:
            flags.setdefault(flag, Counter())[r["status"]] += 1
    per_flag = {}
    for flag, c in sorted(flags.items()):
        n = sum(c.values())
        per_flag[flag] = {
            "reviewed": n,
            **{s: c[s] for s in REVIEWED},
            "acceptance_rate": _rate(c["accepted"], n),
            "rejection_rate": _rate(c["rejected"], n),
        }
    return {
        "rows": len(rows),
        "accepted": counts["accepted"],
        "edited": counts["edited"],
        "rejected": counts["rejected"],
        "pending": counts["draft"] + counts["failed"],
        "reviewed": reviewed,
        "acceptance_rate": _rate(counts["accepted"], reviewed),
        "edit_rate": _rate(counts["edited"], reviewed),
        "rejection_rate": _rate(counts["rejected"], reviewed),
        "mean_norm_edit_distance": _mean(dists),
        "mean_norm_edit_distance_edited": _mean(edited_d),
        "per_qa_flag": per_flag,
    }


def pairwise_agreement(tasks: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per style: tasks with two or more decisions, the annotator pairs compared, and the share of
    pairs that made the same decision."""
    out: dict[str, dict[str, Any]] = {}
    for style in STYLES:
        n_tasks = pairs = agree = 0
        for task in tasks:
            picks = [
                a["choices"][style] for a in task.get("annotations", []) if style in a.get("choices", {})
            ]
            if len(picks) < 2:
                continue
            n_tasks += 1
            for x, y in combinations(picks, 2):
                pairs += 1
                agree += x == y
        out[style] = {"tasks": n_tasks, "pairs": pairs, "agreement": _rate(agree, pairs)}
    return out


def review_stats(instructions_path: Path) -> dict[str, Any]:
    """Statistics of one (merged) INSTRUCTIONS table; see the module docstring."""
    rows = read_table(instructions_path, "instructions").to_pylist()
    tasks: list[dict[str, Any]] = []
    sources = []
    for part in table_files(instructions_path):
        reviews = read_meta(part).get("reviews") or {}
        tasks += reviews.get("tasks") or []
        if reviews.get("source"):
            sources.append(reviews["source"])
    styles = sorted({r["style"] for r in rows}, key=lambda s: (STYLES.index(s) if s in STYLES else 99, s))
    return {
        "table": str(instructions_path),
        "review_sources": sources,
        "rows": len(rows),
        "styles": {s: style_stats([r for r in rows if r["style"] == s]) for s in styles},
        "overall": style_stats(rows),
        "agreement": pairwise_agreement(tasks),
    }
