"""Results of push / pull / import, and the one merge-and-write path pull and import share."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from lcvn_bench.hashing import sha256_file
from lcvn_bench.tables import INSTRUCTIONS, provenance, read_table, write_table
from lcvn_bench.verify.merge import BadTask, Review, apply_reviews, review_from_task


@dataclass
class PushReport:
    url: str
    project_id: int
    project_title: str
    project_created: bool
    storage_id: int | None
    frames_root: str
    tasks_built: int = 0
    created: int = 0  # new tasks
    updated: int = 0  # unreviewed tasks whose drafts changed: data and prediction replaced
    unchanged: int = 0  # same key already on the server
    awaiting_pull: int = 0  # reviewed on the server, not pulled yet: left alone
    frames_written: int = 0
    not_needed: int = 0  # segments with nothing left to review
    skipped: list[str] = field(default_factory=list)  # "segment: why"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class PullReport:
    source: str  # server URL (never the token) or export file
    out_path: str
    tasks_fetched: int = 0
    tasks_reviewed: int = 0
    annotations: int = 0
    rows: int = 0
    merge: dict[str, Any] = field(default_factory=dict)  # MergeCounts.to_dict()
    skipped_tasks: list[str] = field(default_factory=list)  # tasks that are not review tasks
    complete: bool = True  # False when the server failed midway: only fetched tasks were merged
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def reviews_from_tasks(
    tasks: list[Any], users: dict[int, str] | None = None, *, strict: bool
) -> tuple[list[Review], list[str]]:
    """Reviews of Label Studio JSON tasks. ``strict`` raises ``BadTask`` on the first unreadable task
    (an export file); otherwise such tasks are listed and skipped (a shared server project)."""
    reviews: list[Review] = []
    skipped: list[str] = []
    for i, task in enumerate(tasks):
        try:
            review = review_from_task(task, i, users)
        except BadTask as exc:
            if strict:
                raise
            skipped.append(f"{exc} ({exc.fix})")
            continue
        if review is not None:
            reviews.append(review)
    return reviews, skipped


def merge_and_write(
    instructions_path: str | Path,
    reviews: list[Review],
    out_path: str | Path,
    report: PullReport,
    *,
    config: dict[str, Any],
) -> PullReport:
    """Apply ``reviews`` to the table at ``instructions_path`` and write it atomically to ``out_path``,
    with every annotation's decisions in the metadata (for agreement statistics)."""
    table = read_table(instructions_path, "instructions")
    rows, counts = apply_reviews(table.to_pylist(), reviews)
    report.rows = len(rows)
    report.tasks_reviewed = len(reviews)
    report.annotations = sum(len(r.all_decisions) for r in reviews)
    report.merge = counts.to_dict()
    decisions = [{"segment_id": r.segment_id, "key": r.key, "annotations": r.all_decisions} for r in reviews]
    inputs = {"instructions": _hash_input(instructions_path)}
    meta = provenance("verify", config, inputs)
    meta["reviews"] = {"source": report.source, "complete": report.complete, "tasks": decisions}
    write_table(pa.Table.from_pylist(rows, schema=INSTRUCTIONS), out_path, "instructions", meta=meta)
    return report


def _hash_input(path: str | Path) -> str:
    p = Path(path)
    return sha256_file(p) if p.is_file() else f"dir:{p}"
