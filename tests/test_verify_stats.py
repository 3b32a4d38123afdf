"""Review statistics, cross-checked against independent implementations written here."""

from __future__ import annotations

from functools import cache

import pyarrow as pa
import pytest
from verify_data import instructions_rows

from lcvn_bench.tables import INSTRUCTIONS, write_table
from lcvn_bench.verify.stats import levenshtein, normalised_edit_distance, pairwise_agreement, review_stats


def ref_distance(a: str, b: str) -> int:
    @cache
    def d(i: int, j: int) -> int:
        if i == 0 or j == 0:
            return i + j
        return min(d(i - 1, j) + 1, d(i, j - 1) + 1, d(i - 1, j - 1) + (a[i - 1] != b[j - 1]))

    return d(len(a), len(b))


@pytest.mark.parametrize(
    ("a", "b"),
    [("", ""), ("abc", ""), ("kitten", "sitting"), ("go left", "go right at the door"), ("same", "same")],
)
def test_levenshtein_matches_reference(a: str, b: str) -> None:
    assert levenshtein(a, b) == ref_distance(a, b) == levenshtein(b, a)


def test_review_stats(tmp_path) -> None:
    rows = instructions_rows()
    decided = {
        ("traj_a_0_s0", "concise"): ("accepted", None),
        ("traj_a_0_s0", "intricate"): ("edited", "Walk to the door."),
        ("traj_a_0_s0", "landmark"): ("rejected", None),
        ("traj_a_0_s1", "landmark"): ("rejected", None),  # carries the no_landmark flag
        ("traj_a_0_s1", "concise"): ("edited", "concise draft v1 for traj_a_0_s1!"),
    }
    for r in rows:
        if (r["segment_id"], r["style"]) in decided:
            status, text = decided[(r["segment_id"], r["style"])]
            r["draft_text"] = r["text"]
            r.update(status=status, text=text or r["text"])
    tasks = [
        {
            "segment_id": "traj_a_0_s0",
            "annotations": [
                {"by": "a", "choices": {"concise": "accepted", "landmark": "rejected"}},
                {"by": "b", "choices": {"concise": "accepted", "landmark": "accepted"}},
                {"by": "c", "choices": {"concise": "edited"}},
            ],
        },
        {"segment_id": "traj_b_0_s0", "annotations": [{"by": "a", "choices": {"concise": "accepted"}}]},
    ]
    path = write_table(
        pa.Table.from_pylist(rows, schema=INSTRUCTIONS),
        tmp_path / "v.parquet",
        "instructions",
        meta={"reviews": {"source": "test", "tasks": tasks}},
    )
    st = review_stats(path)
    c, i, lm = st["styles"]["concise"], st["styles"]["intricate"], st["styles"]["landmark"]
    assert (c["accepted"], c["edited"], c["rejected"], c["pending"]) == (1, 1, 0, 1)
    assert (lm["rejected"], lm["pending"], lm["rejection_rate"]) == (2, 1, 1.0)
    assert i["edit_rate"] == 1.0 and i["reviewed"] == 1
    d_concise = ref_distance("concise draft v1 for traj_a_0_s1", "concise draft v1 for traj_a_0_s1!") / 33
    assert c["mean_norm_edit_distance"] == pytest.approx((0.0 + d_concise) / 2, abs=1e-4)
    assert c["mean_norm_edit_distance_edited"] == pytest.approx(d_concise, abs=1e-4)
    d_int = ref_distance("intricate draft v1 for traj_a_0_s0", "Walk to the door.") / 34
    assert i["mean_norm_edit_distance"] == pytest.approx(d_int, abs=1e-4)
    assert st["overall"]["per_qa_flag"]["no_landmark"] == {
        "reviewed": 1,
        "accepted": 0,
        "edited": 0,
        "rejected": 1,
        "acceptance_rate": 0.0,
        "rejection_rate": 1.0,
    }
    assert st["overall"]["per_qa_flag"]["(none)"]["reviewed"] == 4
    # concise: pairs (a,b) agree, (a,c) and (b,c) do not -> 1/3; landmark: 1 pair, disagree.
    assert st["agreement"]["concise"] == {"tasks": 1, "pairs": 3, "agreement": pytest.approx(1 / 3, abs=1e-4)}
    assert st["agreement"]["landmark"] == {"tasks": 1, "pairs": 1, "agreement": 0.0}
    assert st["agreement"]["intricate"]["agreement"] is None


def test_normalised_distance_bounds() -> None:
    assert normalised_edit_distance("a  b", "a b") == 0.0
    assert normalised_edit_distance("abc", "xyz") == 1.0
    assert pairwise_agreement([]) == {
        s: {"tasks": 0, "pairs": 0, "agreement": None} for s in ("concise", "intricate", "landmark")
    }
