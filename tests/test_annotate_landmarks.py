"""Landmarks: the colour pass on drawn frames (any palette), the per-segment summary, and the VLM
paths of landmarks and segmentation through the test-stub backend (valid and invalid answers)."""

from __future__ import annotations

import numpy as np

from lcvn_bench.annotate.landmarks import (
    ColorConfig,
    LandmarkConfig,
    detect_colors,
    detect_colors_many,
    landmarks_store,
    summarize_landmarks,
)
from lcvn_bench.annotate.segment import segment_store
from lcvn_bench.annotate.synthetic import BoxLandmark, scripted_trajectory
from lcvn_bench.tables import read_table, trajectories_to_table, write_table

PAL = {
    "red stall": (200, 30, 30),
    "gray door": (128, 128, 128),
    "white cabinet": (248, 248, 248),
    "green tree": (30, 150, 40),
}


def test_colour_masks_shading_bbox_and_min_area():
    img = np.full((120, 160, 3), (66, 58, 50), np.uint8)  # dark floor: matches nothing
    img[20:60, 10:40] = (200, 30, 30)  # red stall, lit
    img[20:60, 40:50] = (168, 25, 25)  # its shaded side face (x0.84): same landmark
    img[30:50, 100:130] = np.asarray(PAL["white cabinet"]) * 0.8  # shaded white is still white, not gray
    img[80:83, 140:143] = (30, 150, 40)  # 9 px of green: below min area
    dets = {d["name"]: d for d in detect_colors(img, PAL, ColorConfig(min_area_px=24))}
    assert set(dets) == {"red stall", "white cabinet"}
    assert dets["red stall"]["bbox"] == [10, 20, 50, 60]
    assert dets["white cabinet"]["bbox"] == [100, 30, 130, 50]
    assert 0 < dets["red stall"]["confidence"] <= 1
    # a user palette: only its colours are looked for
    assert [d["name"] for d in detect_colors(img, {"crimson kiosk": (200, 30, 30)})] == ["crimson kiosk"]


def test_frames_classified_together_give_each_frame_its_own_detections():
    """Stacked by size, counted in one pass: the same detections, in the same order, as one frame at a
    time, for frames of two sizes, black borders (no detections beside them) and several colours."""
    rng = np.random.default_rng(3)
    frames = []
    for n in range(14):
        h, w = ((120, 160), (24, 32))[n % 2]
        img = rng.integers(40, 70, (h, w, 3), dtype=np.uint8)
        for name in rng.choice(list(PAL), size=int(rng.integers(0, 4)), replace=False):
            y, x = int(rng.integers(0, h - 8)), int(rng.integers(0, w - 8))
            img[y : y + int(rng.integers(6, h // 2)), x : x + int(rng.integers(6, w // 2))] = PAL[name]
        if n % 3 == 0:
            img[:3] = 0  # letterbox: the colours beside it are not taken
        frames.append(img)
    cfg = ColorConfig(min_area_px=12)
    one_by_one = [detect_colors(f, PAL, cfg) for f in frames]
    assert detect_colors_many(frames, PAL, cfg) == one_by_one
    assert detect_colors_many(frames[::-1], PAL, cfg) == one_by_one[::-1]
    assert sum(map(len, one_by_one)) >= 10 and detect_colors_many([], PAL, cfg) == []


def test_store_pass_and_summary(tmp_path):
    lms = [
        BoxLandmark("red stall", PAL["red stall"], 6, 1.0),
        BoxLandmark("green tree", PAL["green tree"], 8, -2),
    ]
    t = scripted_trajectory("recon_l_0", [("fwd", 20)], landmarks=lms)
    write_table(trajectories_to_table([t]), tmp_path / "t.parquet", "trajectories")
    rep = landmarks_store(tmp_path / "t.parquet", tmp_path / "lm.parquet", palette=PAL)
    rows = read_table(tmp_path / "lm.parquet", "landmarks").to_pylist()
    assert rep.rows == len(rows) > 0 and rep.frames == 21
    assert {r["name"] for r in rows} == {"red stall", "green tree"}
    assert all(r["method"] == "color" and len(r["bbox"]) == 4 for r in rows)
    summary = {s["name"]: s for s in summarize_landmarks(rows, 0, 21, t.width)}
    assert summary["red stall"]["side"] == "left" and summary["green tree"]["side"] == "right"  # y left
    late = summarize_landmarks(rows, 10, 21, t.width)
    assert all(s["first_frame"] >= 0 and s["last_frame"] <= 10 for s in late)


def test_demo_palette_is_used_by_default(tmp_path):
    from lcvn_bench.annotate.landmarks import demo_palette
    from lcvn_bench.demo import world

    assert demo_palette() == dict(world.LANDMARK_PALETTE)


def test_vlm_landmarks_and_segments_via_stub(tmp_path, monkeypatch):
    monkeypatch.setenv("LCVN_BENCH_TEST_BACKENDS", "1")
    t = scripted_trajectory("recon_v_0", [("fwd", 40)])
    write_table(trajectories_to_table([t]), tmp_path / "t.parquet", "trajectories")
    rep = landmarks_store(
        tmp_path / "t.parquet",
        tmp_path / "lm.parquet",
        config=LandmarkConfig(method="test-stub", frame_stride=4, max_frames_per_request=5),
    )
    rows = read_table(tmp_path / "lm.parquet", "landmarks").to_pylist()
    assert [r["frame"] for r in rows] == list(range(0, 41, 4)) and not rep.failed
    assert all(r["method"] == "vlm" and r["model_id"] == "test-stub-v1" and r["prompt_hash"] for r in rows)
    rep = landmarks_store(
        tmp_path / "t.parquet",
        tmp_path / "lm2.parquet",
        backend_options={"mode": "invalid"},
        config=LandmarkConfig(method="test-stub", json_retries=1),
    )
    assert rep.rows == 0 and len(rep.failed) == 1 and "invalid JSON" in rep.failed[0]

    srep = segment_store(tmp_path / "t.parquet", tmp_path / "seg.parquet", backend="test-stub")
    segs = read_table(tmp_path / "seg.parquet", "segments").to_pylist()
    assert [(s["start"], s["stop"]) for s in segs] == [(0, 20), (20, 41)]  # the stub's midpoint boundary
    assert segs[1]["method"] == "vlm" and "vlm: stub midpoint" in segs[1]["reason"] and not srep.vlm_failed
    srep = segment_store(
        tmp_path / "t.parquet",
        tmp_path / "seg2.parquet",
        backend="test-stub",
        backend_options={"mode": "invalid"},
    )
    segs = read_table(tmp_path / "seg2.parquet", "segments").to_pylist()
    assert len(srep.vlm_failed) == 1 and all(s["method"] == "heuristic" for s in segs)
    assert all("heuristic fallback" in s["reason"] for s in segs)
