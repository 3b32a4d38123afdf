"""build-dataset: stamps skip finished stages, a change redoes only what depends on it, --from/--until,
--require-verified, and the demo build's export is a valid, leakage-free dataset."""

from __future__ import annotations

import json
import shutil
from collections import defaultdict

import pytest

from lcvn_bench.builder.compare import output_digests
from lcvn_bench.builder.pipeline import run_build
from lcvn_bench.builder.stages import BuildConfig
from lcvn_bench.dataset.rows import read_split
from lcvn_bench.errors import UsageError
from lcvn_bench.records import SPLITS

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def raw_root(tmp_path_factory):
    from lcvn_bench.demo.tree import write_demo_tree

    out = tmp_path_factory.mktemp("demo")
    write_demo_tree(out / "tree", seed=0, scale=1, workers=1, max_duration_s=5.0)
    return out / "tree" / "raw"


@pytest.fixture(scope="module")
def built(tmp_path_factory, raw_root):
    wd = tmp_path_factory.mktemp("build") / "w"
    report = run_build(BuildConfig(out=str(wd), raw=str(raw_root)))
    return wd, report


def _statuses(report):
    return {s.name: s.status for s in report.stages}


def test_full_build_and_report(built):
    wd, report = built
    assert list(_statuses(report)) == [
        "ingest",
        "segment",
        "landmarks",
        "annotate",
        "verify",
        "split",
        "export",
    ]
    assert set(_statuses(report).values()) == {"ran"}
    assert report.dataset_dir == str(wd.resolve() / "06_dataset")
    text = report.render()
    assert "06_dataset" in text and "machine drafts, not human-verified" in text
    for name in _statuses(report):
        assert (wd / "stamps" / f"{name}.json").is_file() and (wd / "reports" / f"{name}.json").is_file()


def test_splits_of_the_build_are_leakage_free(built):
    wd, _ = built
    rec_split = defaultdict(set)
    n = 0
    for split in SPLITS:
        for t in read_split(wd / "06_dataset", split):
            n += 1
            rec_split[t.recording_id].add(split)
            if t.source == "tartan_drive":
                assert split in ("val_unseen", "test")
            assert all(st == "draft" for st in t.instruction_status.values())
    assert n > 0 and all(len(s) == 1 for s in rec_split.values())


def test_rerun_skips_everything_and_changes_nothing(built, tmp_path):
    wd, _ = built
    copy = tmp_path / "w"
    shutil.copytree(wd, copy)
    before = output_digests(copy)
    rep = run_build(BuildConfig(out=str(copy), raw=built[1].stages and str(_raw(wd))))
    assert set(_statuses(rep).values()) == {"cached"}
    assert output_digests(copy) == before


def _raw(wd):

    return json.loads((wd / "build_config.json").read_text())["raw"]


def test_change_redoes_only_what_depends_on_it(built, tmp_path):
    wd, _ = built
    copy = tmp_path / "w"
    shutil.copytree(wd, copy)
    before = output_digests(copy)
    rep = run_build(BuildConfig(out=str(copy), raw=_raw(wd), split_seed=123))
    st = _statuses(rep)
    assert [k for k, v in st.items() if v == "ran"] == ["split", "export"]
    after = output_digests(copy)
    assert {k: v for k, v in after.items() if k.startswith("0") and k[:2] < "05"} == {
        k: v for k, v in before.items() if k[:2] < "05"
    }
    # a removed output is rebuilt; identical content leaves later stages cached
    (copy / "02_segments" / "segments.parquet").unlink()
    rep = run_build(BuildConfig(out=str(copy), raw=_raw(wd), split_seed=123))
    st = _statuses(rep)
    assert st["segment"] == "ran" and st["annotate"] == "cached" and st["export"] == "cached"
    rep = run_build(
        BuildConfig(out=str(copy), raw=_raw(wd), split_seed=123, from_stage="verify", until="split")
    )
    assert [k for k, v in _statuses(rep).items() if v == "ran"] == ["verify", "split"]


def test_load_dataset_of_the_build(built, monkeypatch, tmp_path):
    pytest.importorskip("datasets")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    from lcvn_bench.dataset.hf import load_lcvn

    wd, rep = built
    ds = load_lcvn(wd / "06_dataset", cache_dir=str(tmp_path / "hf"))
    export = next(s for s in rep.stages if s.name == "export")
    assert {k: ds[k].num_rows for k in ds} == {k: v for k, v in export.counts["splits"].items() if v}


def test_option_errors():
    with pytest.raises(UsageError, match="--require-verified with --verify none"):
        BuildConfig(out="w", demo=True, require_verified=True)
    with pytest.raises(UsageError, match="exactly one"):
        BuildConfig(out="w")
    with pytest.raises(UsageError, match="not a stage"):
        BuildConfig(out="w", demo=True, until="bake")
    with pytest.raises(UsageError, match="--verify import needs"):
        BuildConfig(out="w", demo=True, verify="import")


def test_verify_import_and_require_verified(built, tmp_path):
    """Reviews imported from a Label Studio export reach the dataset; --require-verified keeps only
    what a person accepted or edited, and a later re-draft never overwrites it."""

    from lcvn_bench.verify.offline import export_tasks

    wd, _ = built
    copy = tmp_path / "w"
    shutil.copytree(wd, copy)
    export_tasks(
        copy / "04_verified" / "instructions.parquet",
        copy / "02_segments" / "segments.parquet",
        copy / "01_trajectories",
        tmp_path / "bundle",
    )
    tasks = json.loads((tmp_path / "bundle" / "tasks.json").read_text())
    reviewed = tasks[:2]
    edited_sid = reviewed[0]["data"]["segment_id"]

    def verdict(style, choice, text=None):
        out = [
            {
                "from_name": f"verdict_{style}",
                "to_name": f"qa_{style}",
                "type": "choices",
                "value": {"choices": [choice]},
            }
        ]
        if text is not None:
            out.append(
                {
                    "from_name": f"text_{style}",
                    "to_name": f"qa_{style}",
                    "type": "textarea",
                    "value": {"text": [text]},
                }
            )
        return out

    export = []
    for i, t in enumerate(tasks, 1):
        ann = []
        if t in reviewed:
            result = verdict("concise", "accept") + verdict("intricate", "reject")
            if t is reviewed[0]:
                result += verdict("landmark", "edited", "Walk to the gray door and stop there.")
            ann = [
                {"id": i, "result": result, "completed_by": {"email": "rev@lab.org"}, "was_cancelled": False}
            ]
        export.append({"id": i, "data": t["data"], "predictions": [], "annotations": ann, "project": 1})
    (tmp_path / "export.json").write_text(json.dumps(export))
    rep = run_build(
        BuildConfig(
            out=str(copy),
            raw=_raw(wd),
            verify="import",
            verify_file=str(tmp_path / "export.json"),
            require_verified=True,
        )
    )
    st = _statuses(rep)
    assert st["verify"] == "ran" and st["annotate"] == "cached"
    # the test split is published under opaque ids: the private folder names their segments
    names = json.loads((copy / "06_private" / "test_ids.json").read_text())["ids"]
    kept = {names.get(t.id, t.id): t for s in SPLITS for t in read_split(copy / "06_dataset", s)}
    assert set(kept) == {t["data"]["segment_id"] for t in reviewed}
    assert kept[edited_sid].instructions["landmark"] == "Walk to the gray door and stop there."
    assert kept[edited_sid].instruction_status == {
        "concise": "accepted",
        "intricate": "rejected",
        "landmark": "edited",
    }
    assert "intricate" not in kept[edited_sid].instructions
    # drafting again (--from annotate) and a build without review keep the human decisions
    rep = run_build(BuildConfig(out=str(copy), raw=_raw(wd), verify="none", from_stage="annotate"))
    assert _statuses(rep)["annotate"] == "ran"
    kept2 = {t.id: t for s in SPLITS for t in read_split(copy / "06_dataset", s)}
    assert kept2[edited_sid].instructions["landmark"] == "Walk to the gray door and stop there."
    assert kept2[edited_sid].instruction_status["landmark"] == "edited"


def test_fixed_splits_are_reused(built, tmp_path):
    wd, _ = built
    copy = tmp_path / "w"
    shutil.copytree(wd, copy)
    fixed = tmp_path / "fixed"
    shutil.copytree(wd / "05_splits", fixed)
    # move every val_seen trajectory to test in the fixed manifests: the build must follow them
    moved = (fixed / "val_seen.txt").read_text()
    (fixed / "test.txt").write_text((fixed / "test.txt").read_text() + moved)
    (fixed / "val_seen.txt").write_text("")
    rep = run_build(BuildConfig(out=str(copy), raw=_raw(wd), fixed_splits=str(fixed)))
    assert _statuses(rep)["split"] == "ran"
    test_ids = set((copy / "05_splits" / "test.txt").read_text().split())
    assert set(moved.split()) <= test_ids and not (copy / "05_splits" / "val_seen.txt").read_text().strip()
