"""Export: Parquet shards + card loadable by datasets.load_dataset, withheld test split with private
ground truth, --require-verified, pyarrow reader, LCVN folder round trip."""

from __future__ import annotations

import json
import re

import numpy as np
import pyarrow.parquet as pq
import pytest

from lcvn_bench.dataset.blind import read_tracks
from lcvn_bench.dataset.export import ExportConfig, export_dataset
from lcvn_bench.dataset.rows import read_split, shard_files
from lcvn_bench.dataset.splits import split_stage
from lcvn_bench.dataset.synthetic import write_synthetic_build
from lcvn_bench.errors import UsageError
from lcvn_bench.records import SPLITS
from lcvn_bench.tables import read_table, table_to_trajectories


def _build(tmp_path, statuses=("draft",), **cfg):
    p = write_synthetic_build(tmp_path / "in", statuses=statuses)
    split_stage(p["segments"], tmp_path / "05", instructions_path=p["instructions"])
    rep = export_dataset(
        p["store"],
        p["segments"],
        p["instructions"],
        tmp_path / "05",
        tmp_path / "06_dataset",
        lcvn_dir=tmp_path / "06_lcvn",
        private_dir=tmp_path / "06_private",
        config=ExportConfig(**cfg),
        build_info={"split_seed": 0, "inputs": {"segments": "abc"}},
    )
    return p, rep


def _parents(p):
    return {t.traj_id: t for t in table_to_trajectories(read_table(p["store"], "trajectories"))}


def _split_ids(tmp_path, split):
    return (tmp_path / "05" / f"{split}.txt").read_text().split()


def test_rows_match_the_store_and_deltas(tmp_path):
    p, rep = _build(tmp_path)
    parents = _parents(p)
    segs = {r["segment_id"]: r for r in read_table(p["segments"], "segments").to_pylist()}
    trajs = list(read_split(tmp_path / "06_dataset", "train"))
    assert [t.id for t in trajs] == _split_ids(tmp_path, "train") and rep.splits["train"]["rows"] == len(
        trajs
    )
    for t in trajs:
        seg = segs[t.id]
        par = parents[seg["traj_id"]]
        np.testing.assert_array_equal(t.xy_m, par.xy_m[seg["start"] : seg["stop"]])
        assert t.frames_jpeg == par.frames_jpeg[seg["start"] : seg["stop"]]
        assert t.recording_id == par.recording_id and t.step_scale_m == par.step_scale_m
        assert set(t.instructions) == {"concise", "intricate", "landmark"}
    # delta, recomputed independently: world-frame differences with yaw wrapped by atan2
    row = pq.read_table(shard_files(tmp_path / "06_dataset", "train")[0]).slice(0, 1).to_pylist()[0]
    pos, yaw = np.array(row["position_m"]), np.array(row["yaw_rad"])
    dyaw = np.diff(yaw)
    want = np.column_stack(
        [pos[1:, 0] - pos[:-1, 0], pos[1:, 1] - pos[:-1, 1], np.arctan2(np.sin(dyaw), np.cos(dyaw))]
    )
    np.testing.assert_allclose(np.array(row["delta"]), want, atol=1e-12)
    assert row["frames"][1]["path"] == f"{row['id']}/1.jpg"
    assert row["qa_flags"]["landmark"] == ["short"]


def test_load_dataset_offline(tmp_path, monkeypatch):
    datasets = pytest.importorskip("datasets")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_DATASETS_OFFLINE", "1")
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf"))
    _build(tmp_path, shard_max_bytes=2000)
    files = sorted(p.name for p in (tmp_path / "06_dataset" / "data").iterdir())
    train = [f for f in files if f.startswith("train-")]
    # <split>-<i>-of-<n>-<first 16 hex of the shard's SHA-256>.parquet
    assert len(train) > 1 and re.fullmatch(
        rf"train-{len(train) - 1:05d}-of-{len(train):05d}-[0-9a-f]{{16}}\.parquet", train[-1]
    )
    from lcvn_bench.dataset.hf import load_lcvn

    ds = load_lcvn(tmp_path / "06_dataset", cache_dir=str(tmp_path / "hf" / "cache"))
    assert set(ds) == set(SPLITS)
    assert ds["train"].num_rows == len(_split_ids(tmp_path, "train"))
    f = ds["train"].features
    assert f["frames"] == datasets.List(datasets.Image())
    assert f["position_m"] == datasets.List(datasets.List(datasets.Value("float64")))
    assert f["segment_start"] == datasets.Value("int32")
    assert f["qa_flags"]["concise"] == datasets.List(datasets.Value("string"))
    ex = ds["val_unseen"][0]
    assert ex["frames"][0].size == (32, 24) and ex["source"] == "tartan_drive"
    assert len(ex["frames"]) == len(ex["position_m"]) == len(ex["delta"]) + 1
    tracks = read_tracks(tmp_path / "06_dataset")
    nav = [r for r in ds["test"] if tracks[r["id"]] == "navigation"]
    t = nav[0]
    assert len(t["frames"]) == 1 and t["position_m"] is None and t["delta"] is None
    assert t["instructions"]["concise"]


def test_test_split_withheld_with_private_ground_truth(tmp_path):
    _build(tmp_path)
    # published under opaque ids, in their order; the private folder maps them to the segments
    names = json.loads((tmp_path / "06_private" / "test_ids.json").read_text())["ids"]
    assert sorted(names.values()) == _split_ids(tmp_path, "test")
    test_ids = sorted(names)
    pub = list(read_split(tmp_path / "06_dataset", "test"))
    assert [t.id for t in pub] == test_ids
    # lcvn-v2 blind test split: both parts present, disjoint by recording, each in its public form
    tracks = read_tracks(tmp_path / "06_dataset")
    assert set(tracks) == set(test_ids) and set(tracks.values()) == {"navigation", "imagination"}
    recs = {t: {p.recording_id for p in pub if tracks[p.id] == t} for t in ("navigation", "imagination")}
    assert not recs["navigation"] & recs["imagination"]
    for t in pub:
        if tracks[t.id] == "navigation":
            assert len(t.frames_jpeg) == 1 and not t.has_answers
        else:
            assert t.has_answers and len(t.frames_jpeg) == min(4, len(t.xy_m))
    full = pq.read_table(next((tmp_path / "06_private").glob("test-full-*.parquet"))).to_pylist()
    assert [r["id"] for r in full] == test_ids and all(r["position_m"] for r in full)
    m = json.loads((tmp_path / "06_private" / "test_manifest.json").read_text())
    assert {tid: tr["track"] for tid, tr in m["trajectories"].items()} == {
        i: tracks[i] for i in m["trajectories"]
    }
    text = json.dumps(m)
    assert all(i in text for i in test_ids)
    # nothing of the private ground truth lies in the published folder
    assert not any("position" in f.name for f in (tmp_path / "06_dataset").rglob("*manifest*"))
    card = (tmp_path / "06_dataset" / "README.md").read_text()
    assert "withheld" in card and "check each source's licence" in card
    assert "machine drafts that no person has reviewed" in card


def test_publish_test_answers(tmp_path):
    _build(tmp_path, publish_test_answers=True)
    pub = list(read_split(tmp_path / "06_dataset", "test"))
    assert pub and all(t.has_answers and len(t.frames_jpeg) > 1 for t in pub)


def test_require_verified(tmp_path):
    # statuses cycle per instruction, so some segments have a verified style and some none
    _, rep = _build(
        tmp_path, statuses=("draft", "draft", "accepted", "rejected", "edited"), require_verified=True
    )
    kept = [t for s in SPLITS for t in read_split(tmp_path / "06_dataset", s)]
    assert kept and rep.dropped
    for t in kept:
        assert t.instructions and all(
            t.instruction_status[s] in ("accepted", "edited") for s in t.instructions
        )
    assert all("no verified instruction" in d["reason"] for d in rep.dropped)
    gaps = (tmp_path / "05" / "test_gaps.txt").read_text().split()
    assert gaps and len(kept) + len(rep.dropped) + len(gaps) == 60
    # 60 segments less the test split's gap segments
    with pytest.raises(UsageError, match=f"none of the {60 - len(gaps)} trajectories has a human-verified"):
        _build(tmp_path / "again", statuses=("draft",), require_verified=True)


def test_rejected_text_is_never_published(tmp_path):
    _build(tmp_path, statuses=("rejected", "draft", "draft"))
    for s in SPLITS:
        for t in read_split(tmp_path / "06_dataset", s):
            for style, st in t.instruction_status.items():
                assert (style in t.instructions) == (st != "rejected")


def test_lcvn_folders_round_trip(tmp_path):
    from lcvn_bench.lcvnfmt import read as read_mod

    _build(tmp_path)
    for split in ("train", "val_seen", "val_unseen"):
        ours = {t.id: t for t in read_split(tmp_path / "06_dataset", split)}
        back = {t.id: t for t in read_mod.read_split(tmp_path / "06_lcvn", split)}
        assert set(back) == set(ours)
        for i, t in back.items():
            np.testing.assert_allclose(t.xy_m, ours[i].xy_m)
            np.testing.assert_allclose(t.yaw_rad, ours[i].yaw_rad)
            assert t.frames_jpeg == ours[i].frames_jpeg
            assert t.instructions == ours[i].instructions
    test_back = list(read_mod.read_split(tmp_path / "06_lcvn", "test"))
    assert test_back and all(not t.has_answers for t in test_back)


def test_reexport_replaces_and_leaves_no_staging(tmp_path):
    _build(tmp_path)
    p = write_synthetic_build(tmp_path / "in", statuses=("draft",))
    export_dataset(
        p["store"],
        p["segments"],
        p["instructions"],
        tmp_path / "05",
        tmp_path / "06_dataset",
        config=ExportConfig(publish_test_answers=True),
    )
    assert not [x for x in tmp_path.iterdir() if x.name.startswith(".")]
    assert all(t.has_answers for t in read_split(tmp_path / "06_dataset", "test"))


def test_lcvn_export_reimports_to_the_same_dataset(tmp_path):
    from lcvn_bench.lcvnfmt import importer

    _build(tmp_path, publish_test_answers=True, statuses=("draft", "accepted", "edited"))
    back = tmp_path / "back"
    importer.import_lcvn(tmp_path / "06_lcvn", back)
    export_dataset(
        back / "01_trajectories",
        back / "02_segments" / "segments.parquet",
        back / "04_verified" / "instructions.parquet",
        back / "05_splits",
        back / "06_dataset",
        config=ExportConfig(publish_test_answers=True),
    )
    for split in SPLITS:
        ours = {t.id: t for t in read_split(tmp_path / "06_dataset", split)}
        again = {t.id: t for t in read_split(back / "06_dataset", split)}
        assert set(again) == set(ours) and ours
        for i, t in again.items():
            np.testing.assert_allclose(t.xy_m, ours[i].xy_m)
            np.testing.assert_allclose(t.yaw_rad, ours[i].yaw_rad)
            assert t.frames_jpeg == ours[i].frames_jpeg and t.source == ours[i].source
            assert t.instructions == ours[i].instructions
            assert t.instruction_status == ours[i].instruction_status
            assert t.step_scale_m == ours[i].step_scale_m
