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
    assert sum(rep["per_split"].values()) == rep["trajectories"] == 60
    statuses = Counter()
    for styles in rep["instruction_status"].values():
        for c in styles.values():
            statuses.update(c)
    assert statuses == {"draft": 90, "accepted": 90}
    assert rep["per_source"]["tartan_drive"]["train"] == 0
