"""Every stored frame decodes to exactly its declared size and to RGB, whatever the input was.

Inputs: every reduced-decode factor (exact 2x/4x/8x multiples of the output and sizes between),
odd and non-4:3 sizes, grayscale JPEGs, PNG inside CompressedImage (8/16 bit, grey, RGBA) and raw
``sensor_msgs/Image`` rgb8 / bgr8 / mono8; then through real bags, the demo store and its export.
Frames are decoded with Pillow, not with the OpenCV path that wrote them.
"""

from __future__ import annotations

import io

import cv2
import numpy as np
import pytest
from PIL import Image

from lcvn_bench.errors import StoreError
from lcvn_bench.streams.frame_check import check_frames, check_store, frame_problem
from lcvn_bench.streams.frames import FrameSpec, process_compressed, process_raw, reduction_factor

OUTPUTS = [(160, 120), (320, 240), (161, 121), (96, 96)]
# (w, h) per output: exact multiples 1x/2x/4x/8x, between the factors, odd, non-4:3, smaller
SOURCES = [
    (1, 1),
    (2, 2),
    (4, 4),
    (8, 8),
    (3, 3),
    (2.01, 2.01),
    (1280 / 160, 720 / 120),
    (333 / 160, 187 / 120),
    (1024 / 160, 512 / 120),
    (0.5, 0.5),
    (0.77, 1.3),
]
RED, GREEN = (220, 30, 30), (30, 200, 40)


def _scene(w: int, h: int, grey: bool = False) -> np.ndarray:
    """RGB: red left half, green right half (after any centre crop the boundary stays central)."""
    img = np.zeros((h, w, 3), np.uint8)
    img[:, : w // 2] = RED
    img[:, w // 2 :] = GREEN
    return cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if grey else img


def _jpeg(arr: np.ndarray, quality: int = 95) -> bytes:
    bgr = arr if arr.ndim == 2 else cv2.cvtColor(arr, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return buf.tobytes()


def _png(arr: np.ndarray) -> bytes:
    if arr.ndim == 3 and arr.shape[2] == 3:
        arr = cv2.cvtColor(arr, cv2.COLOR_RGB2BGR)
    elif arr.ndim == 3 and arr.shape[2] == 4:
        arr = cv2.cvtColor(arr, cv2.COLOR_RGBA2BGRA)
    ok, buf = cv2.imencode(".png", arr)
    assert ok
    return buf.tobytes()


def _decoded(data: bytes, w: int, h: int) -> np.ndarray:
    assert frame_problem(data, w, h, decode=True) is None, frame_problem(data, w, h)
    with Image.open(io.BytesIO(data)) as im:
        assert im.format == "JPEG" and im.size == (w, h) and im.mode == "RGB"
        return np.asarray(im.convert("RGB"))


def _colours_right(rgb: np.ndarray, grey: bool = False) -> None:
    h, w = rgb.shape[:2]
    left, right = rgb[h // 2, max(w // 8, 0)].astype(int), rgb[h // 2, w - 1 - w // 8].astype(int)
    if grey:
        assert abs(left[0] - left[2]) < 6 and abs(right[0] - right[2]) < 6
        return
    assert np.abs(left - RED).max() < 40, left
    assert np.abs(right - GREEN).max() < 40, right


def _sizes():
    for ow, oh in OUTPUTS:
        for fx, fy in SOURCES:
            yield ow, oh, max(8, round(ow * fx)), max(8, round(oh * fy))


@pytest.mark.parametrize(("ow", "oh", "sw", "sh"), list(_sizes()))
def test_jpeg_every_factor_and_size_is_stored_at_the_declared_size(ow, oh, sw, sh):
    spec = FrameSpec(ow, oh)
    data = _jpeg(_scene(sw, sh))
    out = process_compressed(data, spec)
    _colours_right(_decoded(out, ow, oh))
    # the same with the reduced decode off: same size, nearly the same pixels
    slow = _decoded(process_compressed(data, FrameSpec(ow, oh, reduced_decode=False)), ow, oh)
    assert np.abs(slow.astype(int) - _decoded(out, ow, oh).astype(int)).mean() < 8


def test_exact_multiples_use_the_reduced_decode_and_are_re_encoded():
    # the original bug: a 2x/4x/8x source decodes (reduced) to exactly the output size
    for f in (2, 4, 8):
        data = _jpeg(_scene(160 * f, 120 * f))
        assert reduction_factor(160 * f, 120 * f, FrameSpec()) == f
        out = process_compressed(data, FrameSpec())
        assert out != data
        _decoded(out, 160, 120)
    same = _jpeg(_scene(160, 120))
    assert process_compressed(same, FrameSpec()) == same  # a frame of the output size is kept as is


@pytest.mark.parametrize(("sw", "sh"), [(160, 120), (320, 240), (640, 480), (333, 187), (100, 75)])
def test_grayscale_jpeg_becomes_three_channels(sw, sh):
    out = process_compressed(_jpeg(_scene(sw, sh, grey=True)), FrameSpec())
    _colours_right(_decoded(out, 160, 120), grey=True)


@pytest.mark.parametrize("kind", ["rgb", "grey", "rgba", "rgb16", "exact"])
def test_png_in_compressed_image(kind):
    w, h = (160, 120) if kind == "exact" else (640, 360)
    img = _scene(w, h, grey=kind == "grey")
    if kind == "rgba":
        img = np.dstack([img, np.full(img.shape[:2], 255, np.uint8)])
    if kind == "rgb16":
        img = img.astype(np.uint16) * 257
    out = process_compressed(_png(img), FrameSpec())
    _colours_right(_decoded(out, 160, 120), grey=kind == "grey")


def test_truncated_png_is_a_frame_error():
    from lcvn_bench.streams.frames import FrameError

    data = _png(_scene(64, 48))
    with pytest.raises(FrameError):
        process_compressed(data[: len(data) // 2], FrameSpec())


@pytest.mark.parametrize("encoding", ["rgb8", "bgr8", "mono8"])
@pytest.mark.parametrize(("sw", "sh"), [(160, 120), (320, 240), (1024, 512), (333, 187), (90, 70)])
def test_raw_image_encodings(encoding, sw, sh):
    rgb = _scene(sw, sh)
    if encoding == "rgb8":
        buf, ch = rgb, 3
    elif encoding == "bgr8":
        buf, ch = rgb[:, :, ::-1], 3
    else:
        buf, ch = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), 1
    step = sw * ch + 4  # padded rows, as real drivers send
    padded = np.zeros((sh, step), np.uint8)
    padded[:, : sw * ch] = np.ascontiguousarray(buf).reshape(sh, sw * ch)
    out = process_raw(encoding, sh, sw, step, padded.tobytes(), FrameSpec())
    _colours_right(_decoded(out, 160, 120), grey=encoding == "mono8")


@pytest.mark.parametrize("decode", [False, True])
def test_check_frames_refuses_a_mismatch_and_names_it(decode):
    good = process_compressed(_jpeg(_scene(320, 240)), FrameSpec())
    check_frames([good, good], 160, 120, where="t", decode=decode)
    with pytest.raises(StoreError, match=r"frame 1 is 320x240 pixels, declared 160x120"):
        check_frames([good, _jpeg(_scene(320, 240))], 160, 120, where="t", decode=decode)
    with pytest.raises(StoreError, match="colour mode L"):
        check_frames([_jpeg(_scene(160, 120, grey=True))], 160, 120, where="t", decode=decode)
    with pytest.raises(StoreError, match="PNG image, not a JPEG"):
        check_frames([_png(_scene(160, 120))], 160, 120, where="t", decode=decode)
    with pytest.raises(StoreError, match="not a decodable image"):
        check_frames([b"\xff\xd8junk"], 160, 120, where="t", decode=decode)
    with pytest.raises(StoreError, match="not a decodable image"):
        check_frames([good[: len(good) // 2]], 160, 120, where="t", decode=decode)


def _bag_with_frames(tmp_path, name, msgtype, frames, fields):
    """A SCAND-layout bag whose camera messages carry ``frames`` (one per 1/15 s) plus odometry."""
    from test_sources_logs import make_log

    from lcvn_bench.rawformats.ros import Stream, header, odometry_stream, targets, write_bag

    log = make_log(duration_s=4)
    t = log.image_t_ns[: len(frames)]

    def build(ts, i, stamp, seq):
        return ts.types[msgtype](header=header(ts, stamp, "cam", seq), **fields(frames[i]))

    path = tmp_path / "random_mdps" / f"{name}.bag"
    write_bag(
        targets(path, None),
        [Stream("/image_raw/compressed", msgtype, t, lambda i: i, build), odometry_stream("/odom", log)],
    )
    return path


def _raw_fields(enc):
    def f(arr):
        h, w = arr.shape[:2]
        ch = 1 if arr.ndim == 2 else 3
        return {
            "height": h,
            "width": w,
            "encoding": enc,
            "is_bigendian": 0,
            "step": w * ch,
            "data": np.ascontiguousarray(arr).reshape(-1),
        }

    return f


@pytest.mark.parametrize(
    "case", ["jpeg_2x", "jpeg_4x", "jpeg_8x", "jpeg_grey", "png", "raw_rgb8", "raw_bgr8", "raw_mono8"]
)
def test_bags_of_every_frame_kind_give_a_store_that_passes_the_check(tmp_path, case):
    from lcvn_bench.ingest.pipeline import ingest_tree

    n = 60
    comp = "sensor_msgs/msg/CompressedImage"
    if case.startswith("jpeg") and case != "jpeg_grey":
        f = int(case[5])
        frames = [_jpeg(_scene(160 * f, 120 * f)) for _ in range(n)]
        path = _bag_with_frames(
            tmp_path, case, comp, frames, lambda b: {"format": "jpeg", "data": np.frombuffer(b, np.uint8)}
        )
    elif case in ("jpeg_grey", "png"):
        enc = _jpeg if case == "jpeg_grey" else _png
        frames = [enc(_scene(320, 240, grey=case == "jpeg_grey")) for _ in range(n)]
        path = _bag_with_frames(
            tmp_path, case, comp, frames, lambda b: {"format": case[-4:], "data": np.frombuffer(b, np.uint8)}
        )
    else:
        enc = case[4:]
        rgb = _scene(320, 240)
        arr = {"rgb8": rgb, "bgr8": rgb[:, :, ::-1], "mono8": cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)}[enc]
        path = _bag_with_frames(tmp_path, case, "sensor_msgs/msg/Image", [arr] * n, _raw_fields(enc))
    store = tmp_path / "store"
    rep = ingest_tree(path.parent.parent, store)
    assert rep.exit_code == 0 and rep.recordings[0].frames > 0, rep.render()
    assert check_store(store) == rep.recordings[0].frames
