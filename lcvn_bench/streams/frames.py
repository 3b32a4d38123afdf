"""Frames: decode only what is sampled, at reduced size where possible, crop, resize, re-encode.

Everything stays in OpenCV's BGR order between decode and encode: ``cv2.imdecode`` returns BGR and
``cv2.imencode`` expects BGR, so the stored JPEG shows the scene's true colours (RGB once decoded by
any JPEG reader). Raw ``sensor_msgs/Image`` buffers are converted to BGR by their ``encoding``.

The stored bytes are the same on every CPU: resizing is integer arithmetic (``area_resize``), the
channel conversions only move bytes, and libjpeg-turbo's default integer DCT, colour conversion and
chroma resampling give the same output with or without its SIMD code (``scripts/check-same-bytes.sh``
builds the demo both ways and compares).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

#: An OpenCV image (H, W, 3) uint8 BGR; typed loosely because cv2's stubs return generic arrays.
Frame = NDArray[Any]

_REDUCED = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}


@contextmanager
def single_threaded() -> Iterator[None]:
    """Run OpenCV on one thread inside the block (restored after).

    Parallelism comes from the process pool (one recording per worker); OpenCV's own thread pool on
    top of that oversubscribes the cores, and per frame (a 1/4-size decode, a small resize) the
    threads cost more than they save: measured ~1.5x slower on a loaded 2-core machine.
    """
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


class FrameError(ValueError):
    """A frame that cannot be decoded (corrupt or truncated JPEG, unknown raw encoding)."""


@dataclass(frozen=True)
class FrameSpec:
    width: int = 160
    height: int = 120
    geometry: str = "crop"  # "crop": centre crop to the output aspect, "squeeze": resize whole frame
    jpeg_quality: int = 90
    reduced_decode: bool = True


def crop_box(src_w: int, src_h: int, out_w: int, out_h: int) -> tuple[int, int, int, int]:
    """Largest centred box (x0, y0, w, h) of the output aspect inside a src_w x src_h frame."""
    if src_w * out_h > src_h * out_w:  # source wider than the output aspect: cut left and right
        w = round(src_h * out_w / out_h)
        return (src_w - w) // 2, 0, w, src_h
    h = round(src_w * out_h / out_w)
    return 0, (src_h - h) // 2, src_w, h


def reduction_factor(src_w: int, src_h: int, spec: FrameSpec) -> int:
    """Largest of 8, 4, 2 such that the reduced frame (after crop) still covers the output; else 1."""
    if not spec.reduced_decode:
        return 1
    if spec.geometry == "crop":
        _, _, cw, ch = crop_box(src_w, src_h, spec.width, spec.height)
    else:
        cw, ch = src_w, src_h
    for f in (8, 4, 2):
        # libjpeg's reduced decode rounds up (ceil(w / f)); floor keeps the check conservative.
        if cw // f >= spec.width and ch // f >= spec.height:
            return f
    return 1


def jpeg_header(data: bytes) -> tuple[int, int, int] | None:
    """(width, height, colour components) from a JPEG's SOF marker without decoding; None if absent."""
    if len(data) < 4 or data[0] != 0xFF or data[1] != 0xD8:
        return None
    i, n = 2, len(data)
    while i + 4 <= n:
        if data[i] != 0xFF:
            return None
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:
            i += 2
            continue
        seg_len = int.from_bytes(data[i + 2 : i + 4], "big")
        if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
            if i + 10 > n:
                return None
            h = int.from_bytes(data[i + 5 : i + 7], "big")
            w = int.from_bytes(data[i + 7 : i + 9], "big")
            return w, h, data[i + 9]
        i += 2 + seg_len
    return None


def jpeg_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a JPEG's SOF marker without decoding; None if not found."""
    head = jpeg_header(data)
    return None if head is None else (head[0], head[1])


def _looks_complete(data: bytes) -> bool:
    # libjpeg "decodes" a truncated stream into a grey-filled frame without failing; a JPEG that
    # lacks its end-of-image marker is treated as corrupt instead of silently kept.
    tail = data.rstrip(b"\0")[-16:]
    return data[:2] == b"\xff\xd8" and b"\xff\xd9" in tail


def geometry(bgr: Frame, spec: FrameSpec) -> Frame:
    """Crop (or not) then resize a BGR frame to the output size."""
    h, w = bgr.shape[:2]
    if spec.geometry == "crop":
        x0, y0, cw, ch = crop_box(w, h, spec.width, spec.height)
        bgr = bgr[y0 : y0 + ch, x0 : x0 + cw]
    if bgr.shape[1] == spec.width and bgr.shape[0] == spec.height:
        return np.ascontiguousarray(bgr)
    return area_resize(bgr, spec.width, spec.height)


@lru_cache(maxsize=64)
def _area_weights(n_src: int, n_dst: int) -> tuple[NDArray[np.intp], NDArray[np.int64]]:
    """Per output pixel along one axis: the source pixels it overlaps and the overlaps, in units of
    gcd(n_src, n_dst) / n_dst source pixel (the smallest integers: each output's sum to n_src / gcd)."""
    g = math.gcd(n_src, n_dst)
    k = -(-n_src // n_dst) + 1  # at most this many source pixels meet one output pixel
    i = np.arange(n_dst)[:, None]
    j = (i * n_src) // n_dst + np.arange(k)[None, :]  # first overlapped source pixel, then the next k-1
    lo = np.maximum(i * n_src, j * n_dst)
    hi = np.minimum((i + 1) * n_src, (j + 1) * n_dst)
    overlap = np.maximum(hi - lo, 0).astype(np.int64) // g  # the interval ends are multiples of g
    return np.minimum(j, n_src - 1).astype(np.intp), overlap


def area_resize(img: Frame, width: int, height: int) -> Frame:
    """Resize (H, W, C) uint8 by pixel-area averaging in exact integer arithmetic.

    Each output pixel is the mean of the source area it covers, weighted by overlap and rounded half
    up: what ``cv2.resize(..., INTER_AREA)`` computes, but without its float weights and SIMD or
    IPP code paths, whose last-bit rounding differs between CPUs and OpenCV builds (and with it the
    stored JPEG bytes). Upscaling repeats or blends the nearest pixels the same way.
    """
    h, w = img.shape[:2]
    # Overlaps in the smallest integer units (``_area_weights``): one output's weights sum to
    # h / gcd(h, height) down and w / gcd(w, width) across, ``den`` in all, so the sums reach
    # 255 * den (uint16 for 1280x720 at 1/4, cropped to 240x180 -> 160x120: den 9). Integer sums
    # are exact in any order, so the passes are free to follow speed: down the columns first, then
    # the same pass on the transposed image.
    den = (h // math.gcd(h, height)) * (w // math.gcd(w, width))
    acc_t: Any = np.uint16 if 511 * den < 2**16 else np.int32 if 511 * den < 2**31 else np.int64
    cols = _area_rows(img, height, acc_t)  # (height, w, C)
    acc = _area_rows(_transposed(cols), width, acc_t)  # (width, height, C)
    # Rounded half up as in the original units (total weight h * w, the sum a * h * w / den):
    # floor((a * h*w/den + floor(h*w / 2)) / (h*w)) = floor((2a + den - (h*w odd)) / (2 den)).
    acc *= acc_t(2)
    acc += acc_t(den - (h * w) % 2)
    acc //= acc_t(2 * den)
    return _transposed(acc.astype(np.uint8))


#: Largest output period (n_dst / gcd) done block-wise; a longer one gathers rows per output row.
_BLOCK_PERIOD = 16


def _area_rows(a: NDArray[Any], n_dst: int, acc_t: Any) -> NDArray[Any]:
    """Overlap-weighted sums of the rows of (N, M, C) ``a`` for ``n_dst`` output rows.

    The overlaps repeat every ``N / g`` source and ``n_dst / g`` output rows (g = gcd), so when
    that period is short (a 1280x720 frame at 1/4, cropped to 240x180 -> 160x120: 3 -> 2) each
    output row of a period is a few multiply-adds of whole strided row blocks.
    """
    n_src = a.shape[0]
    period = _area_period(n_src, n_dst)
    if period is not None:
        g, ps, terms = period
        blocks = a.reshape(g, ps, -1)
        out = np.empty((g, len(terms), blocks.shape[2]), dtype=acc_t)
        for d, row_terms in enumerate(terms):
            (row, weight), *more = row_terms
            np.multiply(blocks[:, row], acc_t(weight), out=out[:, d], dtype=acc_t)
            for row, weight in more:
                out[:, d] += blocks[:, row] * acc_t(weight)
        return out.reshape(n_dst, *a.shape[1:])
    j, wt = _area_weights(n_src, n_dst)
    flat = a.reshape(n_src, -1)
    wk = wt.astype(acc_t)
    acc = np.take(flat, j[:, 0], axis=0) * wk[:, 0, None]
    for k in range(1, j.shape[1]):
        acc += np.take(flat, j[:, k], axis=0) * wk[:, k, None]
    return acc.reshape(n_dst, *a.shape[1:])


@lru_cache(maxsize=64)
def _area_period(n_src: int, n_dst: int) -> tuple[int, int, list[list[tuple[int, int]]]] | None:
    """(periods, source rows per period, per output row of a period its (source row, overlap)
    pairs) when the period is at most ``_BLOCK_PERIOD`` output rows, else None."""
    g = math.gcd(n_src, n_dst)
    if n_dst // g > _BLOCK_PERIOD:
        return None
    j, wt = _area_weights(n_src, n_dst)
    # within one period the overlapped rows are < n_src / g wherever the overlap is not 0
    terms = [
        [(int(j[d, k]), int(wt[d, k])) for k in range(j.shape[1]) if wt[d, k]] for d in range(n_dst // g)
    ]
    return g, n_src // g, terms


def _transposed(a: NDArray[Any]) -> NDArray[Any]:
    """(N, M, C) -> (M, N, C), contiguous: ``cv2.transpose`` (a pure copy of elements, so the same
    on every CPU, and much faster than numpy's for 3-channel pixels) where it takes the type."""
    if a.dtype in (np.uint8, np.uint16, np.int32) and 1 <= a.shape[2] <= 4:
        t = cv2.transpose(np.ascontiguousarray(a))
        return t.reshape(a.shape[1], a.shape[0], a.shape[2])
    return np.ascontiguousarray(a.transpose(1, 0, 2))


def encode(bgr: Frame, spec: FrameSpec) -> bytes:
    ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, spec.jpeg_quality])
    if not ok:  # pragma: no cover - cv2 encodes any uint8 BGR array
        raise FrameError("JPEG encoding failed")
    return buf.tobytes()


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def decode_jpeg(data: bytes, spec: FrameSpec) -> Frame:
    """Decode a JPEG to BGR, at 1/2, 1/4 or 1/8 size when the output allows it (grey -> 3 channels)."""
    data = bytes(data)
    if not _looks_complete(data):
        raise FrameError("corrupt or truncated JPEG (no start/end-of-image marker)")
    size = jpeg_size(data)
    factor = reduction_factor(*size, spec) if size else 1
    arr = np.frombuffer(data, dtype=np.uint8)
    bgr = cv2.imdecode(arr, _REDUCED[factor])
    if bgr is None:
        raise FrameError("corrupt JPEG (decoder rejected it)")
    return bgr


def decode_png(data: bytes) -> Frame:
    """Decode a PNG (8 or 16 bit, grey, RGB or RGBA) to 8-bit BGR."""
    data = bytes(data)
    if b"IEND" not in data[-16:]:
        raise FrameError("corrupt or truncated PNG (no IEND chunk)")
    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise FrameError("corrupt PNG (decoder rejected it)")
    return img


def process_compressed(data: bytes, spec: FrameSpec) -> bytes:
    """A ``sensor_msgs/CompressedImage`` payload (JPEG or PNG, told apart by their magic bytes) ->
    output JPEG of exactly ``spec.width x spec.height``, 3 channels."""
    data = bytes(data)
    if data[:8] == PNG_MAGIC:
        return encode(geometry(decode_png(data), spec), spec)
    return process_jpeg(data, spec)


def process_jpeg(data: bytes, spec: FrameSpec) -> bytes:
    """A JPEG -> output JPEG of exactly ``spec.width x spec.height``, 3 channels.

    The input bytes are kept as they are only when the *source* JPEG is already a 3-component frame
    of the output size (ReCon, GO Stanford): what a reduced decode returns says nothing about the
    stored bytes (a 320x240 source decoded at 1/2 is 160x120, but its bytes are still 320x240).
    """
    data = bytes(data)
    bgr = decode_jpeg(data, spec)
    if jpeg_header(data) == (spec.width, spec.height, 3):
        return data.rstrip(b"\0")
    return encode(geometry(bgr, spec), spec)


def raw_to_bgr(encoding: str, height: int, width: int, step: int, data: Frame | bytes) -> Frame:
    """A ``sensor_msgs/Image`` buffer -> BGR uint8 (H, W, 3)."""
    enc = encoding.lower()
    channels = {"bgr8": 3, "rgb8": 3, "bgra8": 4, "rgba8": 4, "mono8": 1, "8uc1": 1, "8uc3": 3}.get(enc)
    if channels is None:
        raise FrameError(
            f"raw image encoding '{encoding}' is not supported (bgr8, rgb8, bgra8, rgba8, mono8)"
        )
    buf = np.frombuffer(data, dtype=np.uint8) if isinstance(data, (bytes, bytearray, memoryview)) else data
    if step < width * channels or len(buf) < step * height:
        raise FrameError(f"raw image buffer too short: {len(buf)} bytes for {width}x{height} {encoding}")
    img = buf[: step * height].reshape(height, step)[:, : width * channels].reshape(height, width, channels)
    if enc in ("bgr8", "8uc3"):
        return img
    img = np.ascontiguousarray(img)  # type: ignore[assignment]  # the same array, made contiguous
    if enc == "rgb8":
        return cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if enc == "bgra8":
        return cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if enc == "rgba8":
        return cv2.cvtColor(img, cv2.COLOR_RGBA2BGR)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)


def process_raw(
    encoding: str, height: int, width: int, step: int, data: Frame | bytes, spec: FrameSpec
) -> bytes:
    """A raw image message's fields -> output JPEG."""
    return encode(geometry(raw_to_bgr(encoding, height, width, step, data), spec), spec)
