"""Seeded recording-level splits: determinism, leakage, pools, proportions, fixed splits, manifests."""

from __future__ import annotations

import random
from collections import Counter, defaultdict

import pytest

from lcvn_bench.dataset.splits import (
    SplitConfig,
    SplitItem,
    assign_splits,
    check_splits,
    read_manifests,
    split_report,
    split_stage,
    write_manifests,
)
from lcvn_bench.dataset.synthetic import write_synthetic_build
from lcvn_bench.errors import ConfigError, StoreError, UsageError
from lcvn_bench.records import SEEN_SOURCES


def _items(n_recordings: int = 400, seed: int = 1) -> list[SplitItem]:
    rng = random.Random(seed)
    out = []
    for r in range(n_recordings):
        src = ("go_stanford", "recon", "scand", "huron", "tartan_drive")[r % 5]
        for k in range(rng.randint(1, 8)):
            out.append(SplitItem(f"{src}_rec{r}_{k}_s0", src, f"{src}/rec{r}"))
    return out


def test_same_seed_same_splits_whatever_the_order():
    items = _items()
    a = assign_splits(items, SplitConfig(seed=7)).assignment
    shuffled = items[:]
    random.Random(3).shuffle(shuffled)
    b = assign_splits(shuffled, SplitConfig(seed=7)).assignment
    assert a == b
    c = assign_splits(items, SplitConfig(seed=8)).assignment
    assert a != c


def test_no_recording_in_two_splits_and_tartan_only_unseen():
    items = _items()
    res = assign_splits(items, SplitConfig(seed=0))
    by_rec = defaultdict(set)
    for it in items:
        by_rec[it.recording_id].add(res.assignment[it.id])
        split = res.assignment[it.id]
        if it.source == "tartan_drive":
            assert split in ("val_unseen", "test")
        else:
            assert it.source in SEEN_SOURCES and split in ("train", "val_seen", "test")
    assert all(len(s) == 1 for s in by_rec.values())
    check_splits(items, res.assignment, SplitConfig())


def test_check_splits_catches_leakage():
    items = [SplitItem("a_s0", "recon", "r1"), SplitItem("a_s1", "recon", "r1")]
    with pytest.raises(StoreError, match="two splits"):
        check_splits(items, {"a_s0": "train", "a_s1": "test"}, SplitConfig())
    with pytest.raises(StoreError, match="val_unseen"):
        check_splits([SplitItem("t", "recon", "r")], {"t": "val_unseen"}, SplitConfig())


def test_proportions_within_one_recording_of_target():
    items = _items(1000)
    res = assign_splits(items, SplitConfig(seed=2))
    sizes = Counter(it.recording_id for it in items)
    biggest = max(sizes.values())
    for pool, fr in res.targets.items():
        pool_items = [i for i in items if (i.source == "tartan_drive") == (pool == "unseen")]
        got = Counter(res.assignment[i.id] for i in pool_items)
        for split, f in fr.items():
            assert abs(got[split] - f * len(pool_items)) <= biggest, (pool, split, got)


def test_paper_sizes_from_paper_pools():
    # 36,016 seen + 3,000 TartanDrive trajectories, one per recording: the paper's split sizes.
    items = [SplitItem(f"s{i}", SEEN_SOURCES[i % 4], f"rec{i}") for i in range(36016)]
    items += [SplitItem(f"t{i}", "tartan_drive", f"trec{i}") for i in range(3000)]
    res = assign_splits(items, SplitConfig(seed=0))
    got = Counter(res.assignment.values())
    assert got["train"] == 28813
    assert got["val_seen"] in (3601, 3602)
    assert got["val_unseen"] == 1500
    assert got["test"] == 39016 - got["train"] - got["val_seen"] - 1500
    rep = split_report(items, res, SplitConfig())
    assert rep["pools"]["unseen"]["splits"]["test"]["achieved"] == 1500


def test_fixed_splits_pin_whole_recordings():
    items = _items(50)
    rec0 = [i for i in items if i.recording_id == items[0].recording_id]
    fixed = {rec0[0].id: "test"}
    res = assign_splits(items, SplitConfig(), fixed)
    assert {res.assignment[i.id] for i in rec0} == {"test"}
    assert res.fixed_recordings == 1
    if len(rec0) > 1:
        with pytest.raises(UsageError, match="several splits"):
            assign_splits(items, SplitConfig(), {rec0[0].id: "test", rec0[1].id: "train"})
    with pytest.raises(UsageError, match="not a split of the"):
        tart = next(i for i in items if i.source == "tartan_drive")
        assign_splits(items, SplitConfig(), {tart.id: "train"})


def test_config_validation():
    with pytest.raises(ConfigError):
        SplitConfig(seen_fractions=(("train", 0.5), ("test", 0.4)))
    with pytest.raises(ConfigError, match="neither"):
        assign_splits([SplitItem("x", "mars_rover", "r")])


def test_manifests_round_trip_sorted(tmp_path):
    items = _items(40)
    res = assign_splits(items, SplitConfig(seed=5))
    paths = write_manifests(res, tmp_path / "splits")
    for split, p in paths.items():
        lines = p.read_text().splitlines()
        assert lines == sorted(lines)
        assert set(lines) == {i for i, s in res.assignment.items() if s == split}
    assert read_manifests(tmp_path / "splits") == res.assignment
    # an LCVN release root: {split}/{id}/
    (tmp_path / "rel" / "train" / "a_1").mkdir(parents=True)
    (tmp_path / "rel" / "test" / "b_2").mkdir(parents=True)
    assert read_manifests(tmp_path / "rel") == {"a_1": "train", "b_2": "test"}
    with pytest.raises(UsageError, match="no split manifests"):
        read_manifests(tmp_path / "rel" / "train")


def test_split_stage_writes_report_with_status_counts(tmp_path):
    p = write_synthetic_build(tmp_path, statuses=("draft", "accepted"))
    rep = split_stage(p["segments"], tmp_path / "05", instructions_path=p["instructions"])
    assert (tmp_path / "05" / "report.md").read_text().startswith("# Splits (seed 0)")
    gaps = rep["test_gaps"]["segments"]  # test segments between published ones: in no split
    assert gaps and sum(rep["per_split"].values()) == rep["trajectories"] == 60 - gaps
    assert len((tmp_path / "05" / "test_gaps.txt").read_text().split()) == gaps
    assert f"{gaps} gap segment(s)" in (tmp_path / "05" / "report.md").read_text()
    statuses = Counter()
    for styles in rep["instruction_status"].values():
        for c in styles.values():
            statuses.update(c)
    assert set(statuses) == {"draft", "accepted"} and sum(statuses.values()) == 3 * (60 - gaps)
    assert rep["per_source"]["tartan_drive"]["train"] == 0


def _by_source_recordings(counts: dict[str, int], per_rec: int = 6) -> list[SplitItem]:
    return [
        SplitItem(f"{src}_rec{r}_{k}_s0", src, f"{src}/rec{r}")
        for src, n in counts.items()
        for r in range(n)
        for k in range(per_rec)
    ]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_evaluation_splits_cover_every_source_where_recordings_allow(seed: int) -> None:
    # one big source and three small ones: the quota fill alone gives the small sources' few
    # recordings to train, stratification puts one of each into val_seen and test
    counts = {"recon": 60, "go_stanford": 3, "scand": 3, "huron": 4, "tartan_drive": 6}
    items = _by_source_recordings(counts)
    res = assign_splits(items, SplitConfig(seed=seed))
    check_splits(items, res.assignment, SplitConfig(seed=seed))
    rep = split_report(items, res, SplitConfig(seed=seed))
    for src in SEEN_SOURCES:
        assert rep["per_source"][src]["val_seen"] > 0 and rep["per_source"][src]["test"] > 0, src
        assert rep["per_source"][src]["train"] > 0, src  # training keeps every source
    assert rep["per_source"]["tartan_drive"]["val_unseen"] and rep["per_source"]["tartan_drive"]["test"]
    assert rep["warnings"] == []
    for split in ("train", "val_seen", "test"):  # still within one recording of the quotas
        v = rep["pools"]["seen"]["splits"][split]
        assert abs(v["achieved"] - v["target"]) <= 6 * 2, (split, v)
    plain = split_report(items, assign_splits(items, SplitConfig(seed=seed, stratify=False)), SplitConfig())
    assert plain["warnings"], "without stratification a small source misses an evaluation split"


def test_split_report_warns_when_a_source_is_missing() -> None:
    # two recordings of go_stanford cannot serve train, val_seen and test
    items = _by_source_recordings({"recon": 20, "go_stanford": 2, "tartan_drive": 2})
    res = assign_splits(items, SplitConfig())
    rep = split_report(items, res, SplitConfig())
    missing = [s for s in ("val_seen", "test") if not rep["per_source"]["go_stanford"][s]]
    assert missing
    for s in missing:
        assert any(
            w.startswith(f"split {s} has no trajectory of source(s) go_stanford") for w in rep["warnings"]
        )
    from lcvn_bench.dataset.splits import render_report

    assert "**Warnings**" in render_report(rep)


def test_blind_test_parts_are_disjoint_recordings_and_keep_sources() -> None:
    from lcvn_bench.dataset.blind import assign_tracks

    items = _by_source_recordings(
        {"recon": 40, "go_stanford": 20, "scand": 20, "huron": 20, "tartan_drive": 20}
    )
    res = assign_splits(items, SplitConfig())
    tracks = assign_tracks(items, res.assignment, 0, 0.34)
    test = [i for i in items if res.assignment[i.id] == "test"]
    assert set(tracks) == {i.id for i in test}
    part_recs = defaultdict(set)
    part_src = defaultdict(set)
    for i in test:
        part_recs[tracks[i.id]].add(i.recording_id)
        part_src[tracks[i.id]].add(i.source)
    assert not part_recs["navigation"] & part_recs["imagination"]
    n_img = sum(1 for i in test if tracks[i.id] == "imagination")
    assert 0.2 * len(test) <= n_img <= 0.5 * len(test)
    multi = {
        s
        for s in part_src["navigation"] | part_src["imagination"]
        if len({i.recording_id for i in test if i.source == s}) > 1
    }
    assert multi <= part_src["navigation"]
    # two test recordings: one per part
    few = _by_source_recordings({"recon": 1, "huron": 1})
    t2 = assign_tracks(few, {i.id: "test" for i in few}, 0, 0.34)
    assert sorted(set(t2.values())) == ["imagination", "navigation"]
