"""Reviews back into the INSTRUCTIONS table.

Per style a review gives a choice (accept / edited / reject) and the text in the text area:

- accept -> status ``accepted``, ``text`` = the draft;
- edited -> status ``edited``, ``text`` = the reviewer's text, ``draft_text`` keeps the draft;
- reject -> status ``rejected`` (the drafting stage re-drafts rejected rows);
- the text decides where it and the choice disagree: "accept" with a changed text is an edit,
  "edited" with an unchanged text is an accept (both are counted in the report);
- no choice and an unchanged text: not reviewed, the row stays as it is.

A review applies to the draft it was made on (the task stores it). When a row has been re-drafted
since, the rule of the whole pipeline holds: a verified human decision (accepted / edited) is never
overwritten by a later re-draft, so the row goes back to the verified text; a rejection does not
hold back the re-draft it asked for. That rule is the pipeline's one implementation,
``lcvn_bench.annotate.drafting.merge_drafts``, used here through ``merge_redraft``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any

import pyarrow as pa

from lcvn_bench.records import STYLES, VERIFIED_STATUSES
from lcvn_bench.tables import INSTRUCTIONS
from lcvn_bench.verify.tasks import VERDICT_STATUS, machine_draft


@dataclass(frozen=True)
class Verdict:
    choice: str | None  # "accept" | "edited" | "reject" | None
    text: str | None  # what the text area held at submit, None when absent


@dataclass(frozen=True)
class Review:
    """The newest submitted annotation of one task (and the choices of all, for agreement)."""

    task_index: int
    segment_id: str
    key: str
    styles: dict[str, dict[str, Any]]  # per style: the state the task was built from
    reviewer: str
    reviewed_at: str
    verdicts: dict[str, Verdict]
    all_decisions: list[dict[str, Any]] = field(default_factory=list)  # [{"by":..., "choices": {...}}]


@dataclass
class MergeCounts:
    changed: dict[str, int] = field(default_factory=dict)  # new status -> rows changed to it
    unchanged: int = 0  # reviewed rows that already held the reviewed result
    pending: int = 0  # (segment, style) in a reviewed task without a decision
    stale: int = 0  # review of an older draft, superseded (re-draft after reject, or newer review)
    kept_over_redraft: int = 0  # verified text restored over a later re-draft
    adjusted: dict[str, int] = field(default_factory=dict)  # choice/text disagreements resolved
    problems: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return {
            "changed": dict(self.changed),
            "unchanged": self.unchanged,
            "pending": self.pending,
            "stale": self.stale,
            "kept_over_redraft": self.kept_over_redraft,
            "adjusted": dict(self.adjusted),
            "problems": list(self.problems),
        }


class BadTask(ValueError):
    """A task of an export that cannot be read; ``fix`` says what to do."""

    def __init__(self, index: int, what: str, fix: str) -> None:
        super().__init__(f"task {index}: {what}")
        self.index, self.what, self.fix = index, what, fix


def norm_text(text: str | None) -> str:
    """Whitespace-normalised text: what counts as "unchanged"."""
    return re.sub(r"\s+", " ", text or "").strip()


def parse_result(result: list[dict[str, Any]]) -> dict[str, Verdict]:
    """Per style verdict from an annotation's ``result`` list."""
    choice: dict[str, str] = {}
    text: dict[str, str] = {}
    for region in result:
        name = str(region.get("from_name", ""))
        value = region.get("value") or {}
        if name.startswith("verdict_"):
            picked = value.get("choices") or []
            if picked:
                choice[name[len("verdict_") :]] = str(picked[0])
        elif name.startswith("text_"):
            lines = value.get("text") or []
            text[name[len("text_") :]] = "\n".join(str(t) for t in lines)
    return {s: Verdict(choice.get(s), text.get(s)) for s in STYLES if s in choice or s in text}


def decide(info: dict[str, Any], verdict: Verdict) -> tuple[str, str, str | None] | None:
    """(status, text, adjustment) for one style, or None when the style was not decided.

    ``info`` is the style state the task was built from (draft, current text)."""
    draft = info.get("draft") or ""
    shown = info.get("text") or draft
    final = norm_text(verdict.text) if verdict.text is not None else norm_text(shown)
    choice = verdict.choice
    if choice is not None and choice not in VERDICT_STATUS:
        raise ValueError(f"unknown choice '{choice}' (expected accept, edited or reject)")
    if choice == "reject":
        return "rejected", draft, None
    if choice is None and final == norm_text(shown):
        return None
    if not final:
        return None  # accepting nothing (a failed draft left empty) decides nothing
    changed = final != norm_text(draft)
    status = "edited" if changed else "accepted"
    adjustment = None
    if choice == "accept" and changed:
        adjustment = "accept_with_changed_text"
    elif choice == "edited" and not changed:
        adjustment = "edited_without_change"
    elif choice is None:
        adjustment = "text_changed_without_choice"
    text = final if changed else draft
    return status, text, adjustment


def annotation_reviewer(ann: dict[str, Any], users: dict[int, str]) -> str:
    who = ann.get("completed_by")
    if isinstance(who, dict):
        return str(who.get("email") or who.get("username") or f"ls-user:{who.get('id')}")
    if isinstance(who, int):
        return users.get(who, f"ls-user:{who}")
    return str(who) if who else "unknown"


def _submitted(task: dict[str, Any]) -> list[dict[str, Any]]:
    anns = [a for a in task.get("annotations") or [] if isinstance(a, dict)]
    anns = [a for a in anns if not a.get("was_cancelled") and a.get("result")]
    return sorted(
        anns, key=lambda a: (str(a.get("updated_at") or a.get("created_at") or ""), a.get("id") or 0)
    )


def review_from_task(task: Any, index: int, users: dict[int, str] | None = None) -> Review | None:
    """The review of one exported task (Label Studio JSON), None when it has no submitted annotation.
    Raises ``BadTask`` for a task that is not readable as a review task."""
    users = users or {}
    if not isinstance(task, dict):
        raise BadTask(index, "is not a JSON object", "export the project again as JSON")
    data = task.get("data")
    if not isinstance(data, dict):
        raise BadTask(index, "has no 'data' object", "export the project again as JSON (not JSON_MIN or CSV)")
    lcvn = data.get("lcvn")
    if not isinstance(lcvn, dict) or not isinstance(lcvn.get("styles"), dict) or not lcvn.get("segment_id"):
        raise BadTask(
            index,
            "has no 'data.lcvn' block with segment_id and styles",
            "only tasks made by 'lcvn-bench verify push' or 'verify export' can be merged",
        )
    anns = task.get("annotations", [])
    if not isinstance(anns, list):
        raise BadTask(index, "'annotations' is not a list", "export the project again as JSON")
    submitted = _submitted(task)
    if not submitted:
        return None
    decisions = []
    for ann in submitted:
        if not isinstance(ann.get("result"), list):
            raise BadTask(index, "an annotation's 'result' is not a list", "export the project again as JSON")
        verdicts = parse_result(ann["result"])
        choices: dict[str, str] = {}
        for style, verdict in verdicts.items():
            info = lcvn["styles"].get(style)
            if info is None:
                continue
            try:
                decided = decide(info, verdict)
            except ValueError as exc:
                raise BadTask(index, str(exc), "use the labelling config review_v1.xml") from exc
            if decided:
                choices[style] = decided[0]
        decisions.append({"by": annotation_reviewer(ann, users), "choices": choices})
    last = submitted[-1]
    return Review(
        task_index=index,
        segment_id=str(lcvn["segment_id"]),
        key=str(lcvn.get("key") or data.get("lcvn_key") or ""),
        styles=lcvn["styles"],
        reviewer=annotation_reviewer(last, users),
        reviewed_at=str(last.get("updated_at") or last.get("created_at") or ""),
        verdicts=parse_result(last["result"]),
        all_decisions=decisions,
    )


def _matches(row: dict[str, Any], info: dict[str, Any]) -> bool:
    """True when ``row`` still holds the draft the task was built from."""
    return (row.get("inputs_hash") or "") == (info.get("inputs_hash") or "") and machine_draft(row) == (
        info.get("draft") or ""
    )


def _reviewed_row(row: dict[str, Any], info: dict[str, Any], status: str, text: str, review: Review) -> dict:
    out = dict(row)
    draft = info.get("draft") or ""
    out.update(
        status=status,
        text=text,
        draft_text=draft or None,
        inputs_hash=info.get("inputs_hash") or row.get("inputs_hash"),
        producer=(info.get("producer") or row.get("producer")) if draft else "human",
        model_id=info.get("model_id") or row.get("model_id"),
        prompt_hash=info.get("prompt_hash") or row.get("prompt_hash"),
        qa_flags=list(info.get("qa_flags") or []),
        reviewer=review.reviewer,
        updated_at=review.reviewed_at,
    )
    if not _matches(row, info):
        out["raw_output"] = None  # the raw output belonged to the later draft
    return out


def _table(rows: list[dict[str, Any]]) -> pa.Table:
    return pa.Table.from_pylist(rows, schema=INSTRUCTIONS)


def _same(a: dict[str, Any], b: dict[str, Any]) -> bool:
    return all(a.get(k) == b.get(k) for k in INSTRUCTIONS.names)


def apply_reviews(
    rows: list[dict[str, Any]], reviews: list[Review]
) -> tuple[list[dict[str, Any]], MergeCounts]:
    """Merge ``reviews`` into INSTRUCTIONS ``rows`` (returned in the same order) by the rules above."""
    counts = MergeCounts()
    index = {(r["segment_id"], r["style"]): i for i, r in enumerate(rows)}
    out = [dict(r) for r in rows]
    per_key: dict[tuple[str, str], list[tuple[Review, tuple[str, str, str | None]]]] = {}
    for review in reviews:
        for style, info in review.styles.items():
            verdict = review.verdicts.get(style)
            decided = decide(info, verdict) if verdict else None
            if decided is None:
                counts.pending += 1
                continue
            if (review.segment_id, style) not in index:
                counts.problems.append(
                    f"task {review.task_index}: {review.segment_id}/{style} is not in the instructions "
                    "table (merge into the table the tasks were pushed from)"
                )
                continue
            per_key.setdefault((review.segment_id, style), []).append((review, decided))
    for key, found in per_key.items():
        i = index[key]
        row = out[i]
        found.sort(key=lambda rd: rd[0].reviewed_at)
        matching = [rd for rd in found if _matches(row, rd[0].styles[key[1]])]
        if matching:
            review, (status, text, adjustment) = matching[-1]
            counts.stale += len(found) - 1
        else:
            review, (status, text, adjustment) = found[-1]
            counts.stale += len(found) - 1
            # The row was re-drafted after this review. A newer human decision on it stands; otherwise
            # the shared re-draft rule decides between the reviewed version and the re-draft.
            if row.get("status") in VERIFIED_STATUSES:
                counts.stale += 1
                continue
            candidate = _reviewed_row(row, review.styles[key[1]], status, text, review)
            if merge_redraft(_table([candidate]), _table([row])).to_pylist()[0] != candidate:
                counts.stale += 1  # a rejection does not hold back the re-draft it asked for
                continue
            counts.kept_over_redraft += 1
        if adjustment:
            counts.adjusted[adjustment] = counts.adjusted.get(adjustment, 0) + 1
        new = _reviewed_row(row, review.styles[key[1]], status, text, review)
        already = row.get("status") == status and norm_text(row.get("text")) == norm_text(text)
        if _same(new, row) or (already and row.get("reviewer") and _matches(row, review.styles[key[1]])):
            # Re-confirmed in a later task, or pulled twice: the first verification stands.
            counts.unchanged += 1
            continue
        out[i] = new
        counts.changed[status] = counts.changed.get(status, 0) + 1
    return out, counts


def merge_redraft(existing: pa.Table, new: pa.Table) -> pa.Table:
    """A new draft table merged into an existing (partly verified) one: the pipeline's one rule,
    ``lcvn_bench.annotate.drafting.merge_drafts`` (a verified row is never replaced)."""
    from lcvn_bench.annotate.drafting import merge_drafts

    return merge_drafts(existing, new)
