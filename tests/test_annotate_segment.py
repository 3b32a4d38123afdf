"""Segmentation: bounds, exact coverage without overlap, ids, turns kept whole, short trajectories."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lcvn_bench.annotate.segment import SegmentConfig, place_cuts, segment_store
from lcvn_bench.annotate.synthetic import BoxLandmark, scripted_trajectory
from lcvn_bench.errors import ConfigError
from lcvn_bench.tables import read_meta, read_table, trajectories_to_table, write_table

LMS = [BoxLandmark("red stall", (200, 30, 30), 6, 1.5), BoxLandmark("blue bench", (30, 60, 200), 7.5, 6)]


def _store(tmp_path, trajs):
    write_table(trajectories_to_table(trajs), tmp_path / "traj" / "part.parquet", "trajectories")
    return tmp_path / "traj"


def _check_cover(rows, lengths, cfg):
    by = {}
    for r in rows:
        by.setdefault(r["traj_id"], []).append(r)
    for tid, segs in by.items():
        segs.sort(key=lambda r: r["start"])
        assert segs[0]["start"] == 0 and segs[-1]["stop"] == lengths[tid]
        for a, b in itertools.pairwise(segs):
            assert a["stop"] == b["start"]  # no gap, no overlap
        for k, s in enumerate(segs):
            assert s["segment_id"] == f"{tid}_s{k}"
            if len(segs) > 1:
                assert cfg.min_len <= s["stop"] - s["start"] <= cfg.max_len


def test_bounds_coverage_ids_and_provenance(tmp_path):
    rng = np.random.default_rng(0)
    trajs = []
    for i in range(6):
        moves = []
        for _ in range(rng.integers(1, 6)):
            moves += [("fwd", int(rng.integers(5, 30))), ("turn", float(rng.choice([-90, 90, -45])), 4)]
        moves.append(("fwd", int(rng.integers(3, 20))))
        trajs.append(scripted_trajectory(f"recon_t{i}_0", moves, landmarks=LMS))
    cfg = SegmentConfig(min_len=8, max_len=40, target_len=24)
    rep = segment_store(_store(tmp_path, trajs), tmp_path / "seg.parquet", config=cfg)
    rows = read_table(tmp_path / "seg.parquet", "segments").to_pylist()
    _check_cover(rows, {t.traj_id: len(t) for t in trajs}, cfg)
    assert rep.segments == len(rows) and rep.frames_covered == sum(len(t) for t in trajs)
    assert all(r["recording_id"] == f"synthetic/{r['traj_id']}" and r["source"] == "recon" for r in rows)
    assert all(r["method"] == "heuristic" and r["reason"] for r in rows)
    assert read_meta(tmp_path / "seg.parquet")["config"]["config"]["max_len"] == 40


def test_cut_between_turns_not_inside_them(tmp_path):
    t = scripted_trajectory(
        "recon_a_0", [("fwd", 20), ("turn", 90, 5), ("fwd", 30), ("turn", -90, 5), ("fwd", 20)]
    )
    segment_store(_store(tmp_path, [t]), tmp_path / "seg.parquet")
    rows = read_table(tmp_path / "seg.parquet", "segments").to_pylist()
    assert len(rows) == 2
    cut = rows[1]["start"]
    assert 25 + 2 < cut < 55 - 2  # in the straight between the turns
    assert "between the left and right turns" in rows[1]["reason"]


def test_pause_is_a_boundary(tmp_path):
    t = scripted_trajectory("recon_p_0", [("fwd", 30), ("stand", 6), ("fwd", 30)])
    segment_store(_store(tmp_path, [t]), tmp_path / "seg.parquet")
    rows = read_table(tmp_path / "seg.parquet", "segments").to_pylist()
    assert [r["start"] for r in rows] == [0, 36]


def test_short_and_long_trajectories(tmp_path):
    tiny = scripted_trajectory("recon_tiny_0", [("fwd", 2)])  # 3 frames: fewer than 3 transitions
    short = scripted_trajectory("recon_short_0", [("fwd", 5)])  # 6 frames: kept whole
    long = scripted_trajectory("recon_long_0", [("fwd", 200)])  # no cue at all: max_len forces cuts
    cfg = SegmentConfig()
    rep = segment_store(_store(tmp_path, [tiny, short, long]), tmp_path / "seg.parquet", config=cfg)
    rows = read_table(tmp_path / "seg.parquet", "segments").to_pylist()
    assert [s.split(":")[0] for s in rep.skipped] == ["recon_tiny_0"]
    assert [(r["start"], r["stop"]) for r in rows if r["traj_id"] == "recon_short_0"] == [(0, 6)]
    longs = [r for r in rows if r["traj_id"] == "recon_long_0"]
    _check_cover(longs, {"recon_long_0": 201}, cfg)
    assert len(longs) >= 201 // cfg.max_len + 1


def test_place_cuts_respects_bounds_exhaustively():
    cfg = SegmentConfig(min_len=8, max_len=20, target_len=14)
    rng = np.random.default_rng(1)
    for n in range(8, 120):
        score = rng.uniform(-1, 1, n)
        cuts = place_cuts(score, cfg)
        lengths = np.diff([*cuts, n])
        assert cuts[0] == 0 and (len(cuts) == 1 or (lengths.min() >= 8 and lengths.max() <= 20)), n


def test_config_validation():
    with pytest.raises(ConfigError):
        SegmentConfig(min_len=20, max_len=30)
    with pytest.raises(ConfigError):
        SegmentConfig(min_abs_len=1)
