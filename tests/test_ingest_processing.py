"""Processing steps on synthetic arrays: sampling, filters, yaw, frames, config."""

from __future__ import annotations

import io
import math

import cv2
import numpy as np
import pytest
from PIL import Image

from lcvn_bench.errors import ConfigError
from lcvn_bench.ingest.filters import (
    apply_yaw_offset,
    forward_components,
    motion_step_reasons,
    segment,
)
from lcvn_bench.streams.config import IngestConfig, parse_size
from lcvn_bench.streams.frames import (
    FrameError,
    FrameSpec,
    crop_box,
    decode_jpeg,
    jpeg_size,
    process_jpeg,
    process_raw,
    reduction_factor,
)
from lcvn_bench.streams.sampling import latest_before, sample_grid, stream_latest_before
from lcvn_bench.streams.stamps import stamp_step_reasons

# --- sampling ---------------------------------------------------------------------------------


def test_grid_is_exact_period_from_start():
    g = sample_grid(1000, 2000, 250)
    assert g.tolist() == [1000, 1250, 1500, 1750, 2000]
    assert sample_grid(5, 4, 1).size == 0


def test_latest_before_includes_equal_stamp_and_marks_none():
    stamps = np.array([10, 20, 30])
    assert latest_before(np.array([5, 10, 19, 20, 99]), stamps).tolist() == [-1, 0, 0, 1, 2]


def test_streaming_matches_vectorised_on_random_streams():
    rng = np.random.default_rng(3)
    a = np.sort(rng.integers(0, 10_000, 300))
    b = np.sort(rng.integers(100, 10_000, 80))
    msgs = sorted(
        [(0, int(t), i) for i, t in enumerate(a)] + [(1, int(t), i) for i, t in enumerate(b)],
        key=lambda m: m[1],
    )
    start, period = 0, 37
    out = list(stream_latest_before(msgs, start, period, 2))
    grid = np.array([t for _, t, _ in out])
    # grid runs to the last message and no further
    assert grid[-1] <= max(a[-1], b[-1]) < grid[-1] + period
    for s, stamps in ((0, a), (1, b)):
        want = latest_before(grid, stamps)
        got = [(-1 if lat[s] is None else lat[s].ordinal) for _, _, lat in out]
        # with tied stamps the streaming pass holds the last of the ties, as searchsorted(right) does
        assert got == want.tolist()


# --- yaw + filters ------------------------------------------------------------------------------


def test_yaw_offset_is_wrapped():
    y = apply_yaw_offset(np.array([0.0, math.pi * 0.9, -math.pi / 2]), math.pi / 2)
    assert np.allclose(y, [math.pi / 2, -math.pi * 0.6, 0.0])
    assert np.all((y > -math.pi) & (y <= math.pi))


def test_forward_component_uses_heading_at_step_start():
    xy = np.array([[0, 0], [1, 0], [1, 1]], dtype=float)
    yaw = np.array([0.0, math.pi / 2, 0.0])
    assert np.allclose(forward_components(xy, yaw), [1.0, 1.0])
    # driving north but odometry says east (TartanDrive without offset): forward component is 0
    xy2 = np.array([[0, 0], [0, 1], [0, 2]], dtype=float)
    assert np.allclose(forward_components(xy2, np.zeros(3)), 0.0)


def test_motion_step_reasons_separate_stop_and_reverse():
    xy = np.array([[0, 0], [0.3, 0], [0.3, 0], [0.1, 0], [0.4, 0]], dtype=float)
    r = motion_step_reasons(xy, np.zeros(5), min_forward_m=1e-5, stationary_m=1e-3)
    assert r == ["", "stationary", "backwards", ""]


def _independent_runs(ok):
    """Reference-free re-derivation: runs of consecutive True steps -> frame ranges incl. last."""
    runs, start = [], None
    for k, v in enumerate([*ok, False]):
        if v and start is None:
            start = k
        if not v and start is not None:
            runs.append((start, k + 1))
            start = None
    return runs


def test_segment_keeps_last_frame_and_min_steps():
    frames = [""] * 12
    steps = ["", "", "", "backwards", "", "", "stationary", "", "", "", "", ""][:11]
    seg = segment(frames, steps, min_steps=3, keep_last_frame=True)
    # runs: steps 0-2 (frames 0..3, 3 steps), steps 4-5 (frames 4..6, 2 steps: too short), 7-10
    assert seg.segments == [(0, 4), (7, 12)]
    assert seg.dropped_frames == {"short_segment": 3}
    assert seg.cut_steps == {"backwards": 1, "stationary": 1}
    ok = [not s for s in steps]
    assert [r for r in _independent_runs(ok) if r[1] - r[0] - 1 >= 3] == seg.segments


def test_segment_reference_mode_drops_last_frame_keeps_single_frames():
    steps = ["", "backwards", "", "", "backwards"]
    seg = segment([""] * 6, steps, min_steps=0, keep_last_frame=False)
    # reference: each segment loses its last frame; a one-step run gives a one-frame segment
    assert seg.segments == [(0, 1), (2, 4)]
    assert seg.dropped_frames["segment_end"] == 2


def test_invalid_frames_cut_and_are_counted():
    frames = ["", "", "", "", "time_gap", "", "", "", "", "corrupt_jpeg"]
    seg = segment(frames, [""] * 9, min_steps=3)
    assert seg.segments == [(0, 4), (5, 9)]
    assert seg.dropped_frames == {"time_gap": 1, "corrupt_jpeg": 1}
    total = sum(b - a for a, b in seg.segments) + sum(seg.dropped_frames.values())
    assert total == len(frames)


def test_stamp_reasons_frozen_and_backwards_but_not_repeats_or_zero():
    ords = np.array([0, 1, 1, 2, 3, 4, 5])
    st = np.array([10, 20, 20, 20, 15, 0, 30])
    assert stamp_step_reasons(ords, st) == ["", "", "frozen_stamp", "nonmonotonic_stamp", "", ""]


# --- frames -------------------------------------------------------------------------------------


def _jpeg(img_rgb: np.ndarray, q: int = 95) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img_rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, q])
    assert ok
    return buf.tobytes()


def _rgb(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def test_crop_box_4_3():
    assert crop_box(1280, 720, 160, 120) == (160, 0, 960, 720)
    assert crop_box(1024, 512, 4, 3) == (170, 0, 683, 512)
    assert crop_box(640, 640, 4, 3) == (0, 80, 640, 480)


def test_reduction_factor_picks_largest_fitting():
    spec = FrameSpec(160, 120)
    assert reduction_factor(1280, 720, spec) == 4  # crop 960x720 -> /4 = 240x180 >= 160x120
    assert reduction_factor(1280, 960, spec) == 8
    assert reduction_factor(320, 240, FrameSpec(320, 240)) == 1
    assert reduction_factor(1280, 720, FrameSpec(160, 120, reduced_decode=False)) == 1


def test_jpeg_size_reads_sof():
    data = _jpeg(np.zeros((72, 128, 3), np.uint8))
    assert jpeg_size(data) == (128, 72)
    assert jpeg_size(b"not a jpeg") is None


def test_process_jpeg_crops_centre_and_keeps_rgb():
    img = np.zeros((720, 1280, 3), np.uint8)
    img[:, :160] = (0, 0, 255)  # blue left band: cut away by the 4:3 crop
    img[:, 160:1120] = (255, 0, 0)  # red centre
    img[:, 1120:] = (0, 255, 0)
    out = _rgb(process_jpeg(_jpeg(img), FrameSpec(160, 120)))
    assert out.shape == (120, 160, 3)
    assert np.all(np.abs(out[:, 2:-2].astype(int) - (255, 0, 0)).max(axis=-1) < 40)


def test_reduced_decode_close_to_full_decode():
    rng = np.random.default_rng(0)
    base = cv2.resize(
        rng.integers(0, 255, (45, 80, 3), dtype=np.uint8), (1280, 720), interpolation=cv2.INTER_CUBIC
    )
    data = _jpeg(base)
    fast = _rgb(process_jpeg(data, FrameSpec(160, 120)))
    slow = _rgb(process_jpeg(data, FrameSpec(160, 120, reduced_decode=False)))
    assert np.abs(fast.astype(int) - slow.astype(int)).mean() < 6
    assert decode_jpeg(data, FrameSpec(160, 120)).shape == (180, 320, 3)


def test_output_size_frame_passes_through_unchanged():
    data = _jpeg(np.full((120, 160, 3), 77, np.uint8))
    assert process_jpeg(data, FrameSpec(160, 120)) == data


def test_corrupt_and_truncated_jpeg_raise():
    data = _jpeg(np.full((240, 320, 3), 77, np.uint8))
    with pytest.raises(FrameError):
        process_jpeg(data[: len(data) // 2], FrameSpec())
    with pytest.raises(FrameError):
        process_jpeg(b"\xff\xd8garbage\xff\xd9", FrameSpec())


def test_raw_bgr8_colour_order_and_squeeze_vs_crop():
    bgr = np.zeros((512, 1024, 3), np.uint8)
    bgr[:, :, 0] = 250  # blue channel marked
    out = _rgb(process_raw("bgr8", 512, 1024, 1024 * 3, bgr.tobytes(), FrameSpec(160, 120)))
    assert out[60, 80, 2] > 200 and out[60, 80, 0] < 30
    rgb = bgr[:, :, ::-1].copy()
    out2 = _rgb(process_raw("rgb8", 512, 1024, 1024 * 3, rgb.tobytes(), FrameSpec(160, 120)))
    assert np.abs(out2.astype(int) - out.astype(int)).max() < 8
    # geometry: a centred circle stays round with crop, becomes an ellipse with squeeze
    img = np.zeros((512, 1024, 3), np.uint8)
    cv2.circle(img, (512, 256), 200, (255, 255, 255), -1)
    for geometry, ratio in (("crop", 1.0), ("squeeze", 1.5)):
        o = _rgb(process_raw("bgr8", 512, 1024, 3072, img.tobytes(), FrameSpec(160, 120, geometry=geometry)))
        mask = o[:, :, 0] > 128
        w = mask.any(axis=0).sum()
        h = mask.any(axis=1).sum()
        assert abs(h / w - ratio) < 0.12, (geometry, w, h)


def test_raw_unknown_encoding_and_short_buffer():
    with pytest.raises(FrameError):
        process_raw("yuv422", 2, 2, 4, b"\0" * 8, FrameSpec())
    with pytest.raises(FrameError):
        process_raw("bgr8", 10, 10, 30, b"\0" * 20, FrameSpec())


# --- config -------------------------------------------------------------------------------------


def test_config_validation_and_digest():
    assert IngestConfig().period_ns == 250_000_000
    with pytest.raises(ConfigError):
        IngestConfig(rate_hz=0)
    with pytest.raises(ConfigError):
        IngestConfig(tartan_geometry="stretch")
    with pytest.raises(ConfigError):
        IngestConfig.from_dict({"nope": 1})
    assert IngestConfig().digest() == IngestConfig(fingerprint="sha256").digest()
    assert IngestConfig().digest() != IngestConfig(width=320, height=240).digest()
    assert parse_size("320x240") == (320, 240)
    with pytest.raises(ConfigError):
        parse_size("320")
