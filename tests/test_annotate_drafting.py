"""Drafting: template drafts in three styles, QA flags, resume, the merge rule, failures kept, the CLI."""

from __future__ import annotations

import pyarrow as pa
import pytest

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import backend_names, make_backend
from lcvn_bench.annotate.drafting import annotate_segments, merge_drafts
from lcvn_bench.annotate.landmarks import landmarks_store
from lcvn_bench.annotate.resources import annotation_dir
from lcvn_bench.annotate.segment import segment_store
from lcvn_bench.annotate.synthetic import BoxLandmark, scripted_trajectory
from lcvn_bench.cli.main import main
from lcvn_bench.errors import UsageError
from lcvn_bench.tables import INSTRUCTIONS, read_meta, read_table, trajectories_to_table, write_table

PALETTE = {"red stall": (200, 30, 30), "blue bench": (30, 60, 200), "yellow sign": (230, 210, 40)}
LMS = [
    BoxLandmark("red stall", PALETTE["red stall"], 6, 1.5),
    BoxLandmark("blue bench", PALETTE["blue bench"], 7.5, 6),
    BoxLandmark("yellow sign", PALETTE["yellow sign"], 3, 9),
]


@pytest.fixture()
def store(tmp_path):
    trajs = [
        scripted_trajectory(
            "recon_a_0",
            [("fwd", 24), ("turn", 90, 5), ("fwd", 30), ("turn", -90, 5), ("fwd", 30)],
            landmarks=LMS,
        ),
        scripted_trajectory("recon_b_0", [("fwd", 40)], landmarks=LMS),
        scripted_trajectory("recon_c_0", [("fwd", 10), ("turn", -90, 5), ("fwd", 12)], landmarks=LMS),
    ]
    write_table(trajectories_to_table(trajs), tmp_path / "traj" / "p.parquet", "trajectories")
    segment_store(tmp_path / "traj", tmp_path / "seg.parquet")
    landmarks_store(tmp_path / "traj", tmp_path / "lm.parquet", palette=PALETTE)
    return tmp_path


def _rows(path):
    return {(r["segment_id"], r["style"]): r for r in read_table(path, "instructions").to_pylist()}


def test_template_drafts_all_styles(store):
    rep = annotate_segments(
        store / "traj", store / "seg.parquet", store / "ins.parquet", landmarks_path=store / "lm.parquet"
    )
    rows = _rows(store / "ins.parquet")
    segs = read_table(store / "seg.parquet", "segments").to_pylist()
    assert len(rows) == 3 * len(segs) == rep.drafted
    for (_sid, style), r in rows.items():
        assert r["status"] == "draft" and r["producer"] == "template" and r["model_id"] == "template-v1"
        assert r["text"] == r["draft_text"] and r["text"].endswith(".")
        assert r["prompt_hash"] == prompts.draft_prompt_hash(style) and len(r["inputs_hash"]) == 64
        assert r["updated_at"].endswith("Z")  # UTC, ISO 8601
    # template drafts describe their own metadata: QA passes them, except landmark style with no landmark seen
    for r in rows.values():
        assert set(c.split(":")[0] for c in r["qa_flags"]) <= {"landmark_missing", "length_short"}, r
    texts = [r["text"] for (s, st), r in rows.items() if st == "concise"]
    assert len(set(texts)) > 1  # varied across segments
    assert "turn left" in " ".join(texts).lower() or "left turn" in " ".join(texts).lower()
    meta = read_meta(store / "ins.parquet")
    assert meta["stage"] == "annotate" and meta["config"]["backend"] == "template"


def test_resume_keeps_matching_rows_and_redrafts_changed(store):
    annotate_segments(
        store / "traj", store / "seg.parquet", store / "ins.parquet", landmarks_path=store / "lm.parquet"
    )
    first = _rows(store / "ins.parquet")
    rep = annotate_segments(
        store / "traj", store / "seg.parquet", store / "ins.parquet", landmarks_path=store / "lm.parquet"
    )
    assert rep.drafted == 0 and rep.kept_unchanged == len(first)
    # without landmarks the inputs hash changes where landmarks were seen: exactly those are re-drafted
    rep = annotate_segments(store / "traj", store / "seg.parquet", store / "ins.parquet")
    changed = [
        k for k, r in _rows(store / "ins.parquet").items() if r["inputs_hash"] != first[k]["inputs_hash"]
    ]
    assert 0 < rep.drafted == len(changed) and rep.drafted + rep.kept_unchanged == len(first)


def test_human_verified_rows_are_never_overwritten(store):
    annotate_segments(store / "traj", store / "seg.parquet", store / "ins.parquet", styles=("concise",))
    table = read_table(store / "ins.parquet", "instructions").to_pylist()
    table[0].update(
        status="edited",
        text="Human text: go and stop.",
        producer="human",
        reviewer="ann",
        inputs_hash="stale",
    )
    table[1].update(status="accepted", reviewer="bob", inputs_hash="stale")
    table[2].update(status="rejected", reviewer="bob", inputs_hash="stale")
    write_table(pa.Table.from_pylist(table, schema=INSTRUCTIONS), store / "ins.parquet", "instructions")
    rep = annotate_segments(store / "traj", store / "seg.parquet", store / "ins.parquet", styles=("concise",))
    after = read_table(store / "ins.parquet", "instructions").to_pylist()
    assert after[0] == table[0] and after[1] == table[1]  # untouched, even though their inputs changed
    assert after[2]["status"] == "draft"  # a rejected row gets a fresh draft
    assert rep.kept_verified == 2 and rep.verified_stale == 2


def test_merge_rule_directly():
    def row(sid, style, status, text):
        return {
            "segment_id": sid,
            "style": style,
            "text": text,
            "status": status,
            "producer": "x",
            "model_id": "m",
            "prompt_hash": "p",
            "inputs_hash": "i",
            "draft_text": text,
            "qa_flags": [],
            "raw_output": None,
            "reviewer": None,
            "updated_at": "t",
        }

    old = pa.Table.from_pylist(
        [
            row("a_s0", "concise", "accepted", "A"),
            row("a_s0", "landmark", "draft", "B"),
            row("a_s1", "concise", "edited", "C"),
            row("z_s0", "concise", "draft", "Z"),
        ],
        schema=INSTRUCTIONS,
    )
    new = pa.Table.from_pylist(
        [
            row("a_s0", "concise", "draft", "new A"),
            row("a_s0", "landmark", "draft", "new B"),
            row("a_s1", "concise", "draft", "new C"),
            row("a_s0", "intricate", "draft", "I"),
        ],
        schema=INSTRUCTIONS,
    )
    merged = merge_drafts(old, new).to_pylist()
    got = [(r["segment_id"], r["style"], r["text"]) for r in merged]
    assert got == [
        ("a_s0", "concise", "A"),
        ("a_s0", "intricate", "I"),
        ("a_s0", "landmark", "new B"),
        ("a_s1", "concise", "C"),
        ("z_s0", "concise", "Z"),
    ]
    assert merge_drafts(INSTRUCTIONS.empty_table(), INSTRUCTIONS.empty_table()).num_rows == 0


def test_merge_matches_the_rule_written_out():
    """The vectorised merge against the rule as a loop: scanning rows in order (existing first),
    a row replaces the one kept for its key unless that one is verified; output sorted by segment
    id, style order, then unknown styles by name. Random tables with repeated keys."""
    import random

    from lcvn_bench.records import STYLES, VERIFIED_STATUSES

    rng = random.Random(0)

    def table(n):
        rows = [
            {
                **dict.fromkeys(INSTRUCTIONS.names),
                "segment_id": rng.choice(["s", "s1", "s10", "s2", "\u00e9"]) + str(rng.randrange(4)),
                "style": rng.choice([*STYLES, "other", "aaa"]),
                "text": f"t{rng.random()}",
                "status": rng.choice(["draft", "failed", "accepted", "edited", "rejected"]),
                "qa_flags": [],
            }
            for _ in range(n)
        ]
        return pa.Table.from_pylist(rows, schema=INSTRUCTIONS)

    def by_the_rule(a, b):
        rows = a.to_pylist() + b.to_pylist()
        chosen = {}
        for i, r in enumerate(rows):
            key = (r["segment_id"], r["style"])
            if key in chosen and rows[chosen[key]]["status"] in VERIFIED_STATUSES:
                continue
            chosen[key] = i
        rank = {s: k for k, s in enumerate(STYLES)}
        order = sorted(chosen, key=lambda k: (k[0], rank.get(k[1], len(STYLES)), k[1]))
        return [rows[chosen[k]] for k in order]

    for _ in range(200):
        a, b = table(rng.randrange(0, 40)), table(rng.randrange(0, 40))
        assert merge_drafts(a, b).to_pylist() == by_the_rule(a, b)


def test_invalid_output_is_failed_with_raw_output_kept(store, monkeypatch):
    monkeypatch.setenv("LCVN_BENCH_TEST_BACKENDS", "1")
    rep = annotate_segments(
        store / "traj",
        store / "seg.parquet",
        store / "ins.parquet",
        backend="test-stub",
        backend_options={"mode": "invalid"},
        styles=("landmark",),
    )
    rows = _rows(store / "ins.parquet")
    assert rep.drafted == len(rows) == len(rep.failed) > 0
    for r in rows.values():
        assert r["status"] == "failed" and r["raw_output"].startswith("not json") and r["text"] == ""
        assert r["qa_flags"][0].startswith("failed: invalid JSON") and "after 3 attempts" in r["qa_flags"][0]
    # a flaky backend succeeds on the retry; failed rows are re-drafted on the next run
    rep = annotate_segments(
        store / "traj",
        store / "seg.parquet",
        store / "ins.parquet",
        backend="test-stub",
        backend_options={"mode": "flaky"},
        styles=("landmark",),
    )
    assert not rep.failed and all(r["status"] == "draft" for r in _rows(store / "ins.parquet").values())


def test_stub_is_hidden_without_the_test_env(monkeypatch):
    monkeypatch.delenv("LCVN_BENCH_TEST_BACKENDS", raising=False)
    assert "test-stub" not in backend_names() and {"template", "qwen", "openai"} <= set(backend_names())
    with pytest.raises(UsageError):
        make_backend("test-stub")


def test_process_pool_gives_the_same_rows(store):
    from lcvn_bench.executor import ExecutorConfig

    annotate_segments(store / "traj", store / "seg.parquet", store / "one.parquet", batch_size=2)
    annotate_segments(
        store / "traj",
        store / "seg.parquet",
        store / "two.parquet",
        batch_size=2,
        executor=ExecutorConfig(workers=2),
    )
    strip = lambda rows: {k: (v["text"], v["qa_flags"]) for k, v in rows.items()}  # noqa: E731
    assert strip(_rows(store / "one.parquet")) == strip(_rows(store / "two.parquet"))


def test_cli_segment_landmarks_annotate(store, capsys, tmp_path):
    import json

    pal = tmp_path / "pal.json"
    pal.write_text(json.dumps(PALETTE))
    for argv in (
        ["segment", str(store / "traj"), "--out", str(store / "cli_seg.parquet")],
        ["landmarks", str(store / "traj"), "--out", str(store / "cli_lm.parquet"), "--palette", str(pal)],
        [
            "annotate",
            str(store / "traj"),
            "--segments",
            str(store / "cli_seg.parquet"),
            "--out",
            str(store / "cli_ins.parquet"),
            "--style",
            "landmark",
            "--landmarks",
            str(store / "cli_lm.parquet"),
        ],
    ):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0, capsys.readouterr()
    assert {s for _, s in _rows(store / "cli_ins.parquet")} == {"landmark"}
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "annotate",
                str(store / "traj"),
                "--segments",
                str(store / "cli_seg.parquet"),
                "--out",
                str(store / "x.parquet"),
                "--style",
                "poetic",
            ]
        )
    assert exc.value.code == 2 and "poetic" in capsys.readouterr().err


def test_annotation_resources_found():
    root = annotation_dir()
    for sub in (
        "guidelines/concise.md",
        "guidelines/intricate.md",
        "guidelines/landmark.md",
        "prompts/draft_v1.md",
        "prompts/segment_v1.md",
        "prompts/landmarks_v1.md",
        "schemas/draft_v1.json",
        "schemas/segment_v1.json",
        "schemas/landmarks_v1.json",
    ):
        assert (root / sub).is_file(), sub
    assert "stop in front of it" in (root / "guidelines/landmark.md").read_text()
    assert prompts.schema("draft", ("landmark",))["required"] == ["landmark"]


def test_resources_resolve_to_the_packaged_copy_outside_a_checkout(tmp_path, monkeypatch):
    from lcvn_bench.annotate import resources

    pkg = tmp_path / "site" / "lcvn_bench"
    (pkg / "_annotation" / "prompts").mkdir(parents=True)
    monkeypatch.setattr(resources, "_PACKAGE_DIR", pkg)
    assert resources.annotation_dir() == pkg / "_annotation"  # no top-level annotation/ beside it
    (tmp_path / "site" / "annotation" / "prompts").mkdir(parents=True)
    assert resources.annotation_dir() == tmp_path / "site" / "annotation"  # a checkout wins


def test_merged_table_written_from_parts_equals_the_merge_in_memory(tmp_path, monkeypatch):
    """The annotate run's final write (``_write_merged``: the plan from key columns, rows gathered
    a chunk at a time from the existing table and the checkpoint parts) gives the rows of
    ``merge_drafts(existing, all parts)``; with the default chunk the very file ``write_table`` gives."""
    import random

    from lcvn_bench.annotate import drafting
    from lcvn_bench.records import STYLES
    from lcvn_bench.tables import TableWriter, read_table

    rng = random.Random(1)

    def table(n, tag):
        rows = [
            {
                **dict.fromkeys(INSTRUCTIONS.names),
                "segment_id": f"seg{rng.randrange(60):03d}",
                "style": rng.choice([*STYLES, "other"]),
                "text": f"{tag}{i}",
                "status": rng.choice(["draft", "failed", "accepted", "edited"]),
                "qa_flags": ["length_long"] if rng.random() < 0.2 else [],
            }
            for i in range(n)
        ]
        return pa.Table.from_pylist(rows, schema=INSTRUCTIONS)

    def run(existing, parts_dir, out, write_rows):
        monkeypatch.setattr(drafting, "_WRITE_ROWS", write_rows)
        monkeypatch.setattr(drafting, "_PARTS_KEPT", 2)  # parts evicted and read again
        writer = TableWriter(out, "instructions", {"x": 1}, as_write_table=True)
        counted = []
        n = drafting._write_merged(
            existing, sorted(parts_dir.glob("*.parquet")), writer, lambda t: counted.append(t.num_rows)
        )
        writer.close()
        return n, sum(counted)

    for trial in range(12):
        existing = table(rng.randrange(0, 50), "old")
        parts = tmp_path / f"parts{trial}"
        parts.mkdir()
        tables = [table(rng.randrange(1, 30), f"p{k}-") for k in range(rng.randrange(0, 6))]
        for k, t in enumerate(tables):
            write_table(t, parts / f"part-{k:06d}.parquet", "instructions")
        new = pa.concat_tables(tables) if tables else INSTRUCTIONS.empty_table()
        want = merge_drafts(existing, new)
        out = tmp_path / f"out{trial}.parquet"
        assert run(existing, parts, out, 7) == (want.num_rows, want.num_rows)
        assert read_table(out, "instructions").to_pylist() == want.to_pylist()
        whole = tmp_path / f"whole{trial}.parquet"
        write_table(want, whole, "instructions", {"x": 1})
        run(existing, parts, out, drafting.ROW_GROUP)
        assert out.read_bytes() == whole.read_bytes()
