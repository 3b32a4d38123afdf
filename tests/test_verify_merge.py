"""Merge rules of pull/import (no server): accept / edit / reject, choice-text disagreements, and a
verified human edit never overwritten by a later re-draft."""

from __future__ import annotations

import pyarrow as pa
from verify_data import choice, instructions_rows, textarea

from lcvn_bench.records import STYLES
from lcvn_bench.tables import INSTRUCTIONS
from lcvn_bench.verify.merge import apply_reviews, merge_redraft, review_from_task
from lcvn_bench.verify.tasks import rows_by_segment, style_info

SID = "traj_a_0_s0"


def task_for(rows, sid, annotations):
    """A Label Studio export task as push would have built it (data.lcvn) with annotations."""
    styles = {s: style_info(r) for s, r in rows_by_segment(rows)[sid].items()}
    return {
        "id": 7,
        "data": {"segment_id": sid, "lcvn": {"segment_id": sid, "key": "k", "styles": styles}},
        "annotations": annotations,
    }


def ann(result, *, by=3, at="2026-02-01T10:00:00Z", aid=1, cancelled=False):
    return {"id": aid, "completed_by": by, "result": result, "updated_at": at, "was_cancelled": cancelled}


def merged(rows, tasks, users=None):
    reviews = [r for i, t in enumerate(tasks) if (r := review_from_task(t, i, users or {3: "rev@lab.org"}))]
    return apply_reviews(rows, reviews)


def by_key(rows):
    return {(r["segment_id"], r["style"]): r for r in rows}


def test_accept_edit_reject() -> None:
    rows = instructions_rows()
    draft = {s: f"{s} draft v1 for {SID}" for s in STYLES}
    result = [
        textarea("concise", draft["concise"]),
        choice("concise", "accept"),
        textarea("intricate", "Walk ahead  and stop at the door."),
        choice("intricate", "edited"),
        textarea("landmark", draft["landmark"]),
        choice("landmark", "reject"),
    ]
    out, counts = merged(rows, [task_for(rows, SID, [ann(result)])])
    got = by_key(out)
    c, i, lm = (got[(SID, s)] for s in STYLES)
    assert (c["status"], c["text"], c["draft_text"]) == ("accepted", draft["concise"], draft["concise"])
    assert (i["status"], i["text"], i["draft_text"]) == (
        "edited",
        "Walk ahead and stop at the door.",
        draft["intricate"],
    )
    assert lm["status"] == "rejected" and lm["draft_text"] == draft["landmark"]
    assert {c["reviewer"], i["reviewer"], lm["reviewer"]} == {"rev@lab.org"}
    assert c["updated_at"] == "2026-02-01T10:00:00Z"
    assert i["producer"] == "template" and i["inputs_hash"] == f"v1-{SID}-intricate"
    assert counts.changed == {"accepted": 1, "edited": 1, "rejected": 1}
    # Untouched segments stay as they were, in the same order.
    assert [(r["segment_id"], r["style"]) for r in out] == [(r["segment_id"], r["style"]) for r in rows]
    assert [r for r in out if r["segment_id"] != SID] == [r for r in rows if r["segment_id"] != SID]


def test_the_text_decides_where_choice_and_text_disagree() -> None:
    rows = instructions_rows()
    result = [
        textarea("concise", "Go straight."),
        choice("concise", "accept"),  # accept with a changed text
        textarea("intricate", f"intricate draft v1 for {SID}"),
        choice("intricate", "edited"),  # no change
        textarea("landmark", "Pass the red stall."),  # no choice, but changed: an edit
    ]
    out, counts = merged(rows, [task_for(rows, SID, [ann(result)])])
    got = by_key(out)
    assert got[(SID, "concise")]["status"] == "edited" and got[(SID, "concise")]["text"] == "Go straight."
    assert got[(SID, "intricate")]["status"] == "accepted"
    assert got[(SID, "landmark")]["status"] == "edited"
    assert counts.adjusted == {
        "accept_with_changed_text": 1,
        "edited_without_change": 1,
        "text_changed_without_choice": 1,
    }


def test_undecided_skipped_and_cancelled_annotations_change_nothing() -> None:
    rows = instructions_rows()
    out, counts = merged(
        rows,
        [
            task_for(rows, SID, [ann([textarea("concise", f"concise draft v1 for {SID}")])]),
            task_for(rows, "traj_b_0_s0", [ann([choice("concise", "reject")], cancelled=True)]),
        ],
    )
    assert out == rows and counts.changed == {} and counts.pending == 3


def test_latest_annotation_wins_and_pull_is_idempotent() -> None:
    rows = instructions_rows()
    task = task_for(
        rows,
        SID,
        [
            ann([choice("concise", "reject")], at="2026-02-01T10:00:00Z", aid=1, by=3),
            ann(
                [textarea("concise", "Go."), choice("concise", "edited")],
                at="2026-02-02T10:00:00Z",
                aid=2,
                by=4,
            ),
        ],
    )
    out, _ = merged(rows, [task], {3: "a@x", 4: "b@x"})
    row = by_key(out)[(SID, "concise")]
    assert (row["status"], row["text"], row["reviewer"]) == ("edited", "Go.", "b@x")
    again, counts = merged(out, [task], {3: "a@x", 4: "b@x"})
    assert again == out and counts.changed == {} and counts.unchanged == 1


def test_human_edit_survives_a_redraft_in_pull_and_in_merge_redraft() -> None:
    v1 = instructions_rows()
    review = task_for(
        v1,
        SID,
        [
            ann(
                [
                    textarea("concise", "Human concise."),
                    choice("concise", "edited"),
                    choice("intricate", "accept"),
                    choice("landmark", "reject"),
                ]
            )
        ],
    )
    verified, _ = merged(v1, [review])
    # The drafting stage re-drafts everything (new inputs hash, new text).
    v2 = instructions_rows(version="v2")
    # 1) Merging the old reviews into the raw re-draft keeps the human decisions, not the rejection.
    out, counts = merged(v2, [review])
    got = by_key(out)
    assert (got[(SID, "concise")]["status"], got[(SID, "concise")]["text"]) == ("edited", "Human concise.")
    assert got[(SID, "concise")]["draft_text"] == f"concise draft v1 for {SID}"  # the draft the human saw
    assert got[(SID, "concise")]["inputs_hash"] == f"v1-{SID}-concise"
    assert (got[(SID, "intricate")]["status"], got[(SID, "intricate")]["text"]) == (
        "accepted",
        f"intricate draft v1 for {SID}",
    )
    assert got[(SID, "landmark")] == by_key(v2)[(SID, "landmark")]  # the re-draft a rejection asked for
    assert counts.kept_over_redraft == 2 and counts.stale == 1
    # 2) The table-level rule gives the same verified rows.
    table = merge_redraft(
        pa.Table.from_pylist(verified, schema=INSTRUCTIONS), pa.Table.from_pylist(v2, schema=INSTRUCTIONS)
    )
    rows = by_key(table.to_pylist())
    assert rows[(SID, "concise")] == by_key(verified)[(SID, "concise")]
    assert rows[(SID, "intricate")] == by_key(verified)[(SID, "intricate")]
    assert rows[(SID, "landmark")]["text"] == f"landmark draft v2 for {SID}"
    assert rows[("traj_b_0_s0", "concise")]["text"] == "concise draft v2 for traj_b_0_s0"
    # 3) Pulling the old review again into the merged table changes nothing.
    again, counts = merged(table.to_pylist(), [review])
    assert by_key(again)[(SID, "concise")] == rows[(SID, "concise")]
    assert by_key(again)[(SID, "landmark")]["status"] == "draft"


def test_a_newer_review_of_the_redraft_beats_the_old_review() -> None:
    v1 = instructions_rows()
    old = task_for(v1, SID, [ann([choice("landmark", "reject")], at="2026-02-01T00:00:00Z")])
    rejected, _ = merged(v1, [old])
    v2 = merge_redraft(
        pa.Table.from_pylist(rejected, schema=INSTRUCTIONS),
        pa.Table.from_pylist(instructions_rows(version="v2"), schema=INSTRUCTIONS),
    ).to_pylist()
    new = task_for(v2, SID, [ann([choice("landmark", "accept")], at="2026-01-01T00:00:00Z", aid=9)])
    out, _ = merged(v2, [new, old])  # the new task's review is older in time but matches the draft
    row = by_key(out)[(SID, "landmark")]
    assert (row["status"], row["text"]) == ("accepted", f"landmark draft v2 for {SID}")


def test_failed_draft_written_by_the_reviewer() -> None:
    rows = instructions_rows()
    for r in rows:
        if r["segment_id"] == SID and r["style"] == "landmark":
            r.update(status="failed", text="", raw_output="{bad json")
    out, _ = merged(
        rows,
        [
            task_for(
                rows, SID, [ann([textarea("landmark", "Stop at the bin."), choice("landmark", "edited")])]
            )
        ],
    )
    row = by_key(out)[(SID, "landmark")]
    assert (row["status"], row["text"], row["draft_text"], row["producer"]) == (
        "edited",
        "Stop at the bin.",
        None,
        "human",
    )
    # Accepting an empty failed draft decides nothing.
    out, counts = merged(rows, [task_for(rows, SID, [ann([choice("landmark", "accept")])])])
    assert by_key(out)[(SID, "landmark")]["status"] == "failed" and counts.pending == 3
