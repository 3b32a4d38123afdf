"""The bytes on the way to stored frames and poses do not depend on the CPU.

Each check runs the same computation here (numpy, OpenCV and libjpeg-turbo at this machine's SIMD
level) and in a child process with every run-time dispatch off that an environment variable reaches
(``scripts/check_same_bytes.py``'s build-B environment), and wants identical bytes. OpenCV's own
libjpeg-turbo cannot be switched to its C path, so its encoder's bitstream and decoder's pixels
are compared with Pillow's libjpeg-turbo running its C path (``JSIMD_FORCENONE``).
"""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from lcvn_bench import portable_math as pm

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))
from check_same_bytes import no_simd_env  # noqa: E402

EPS = np.finfo(np.float64).eps


def _in_child(code: str) -> str:
    """stdout of ``code`` run by this interpreter with every SIMD dispatch off."""
    res = subprocess.run(
        [sys.executable, "-c", code], env=no_simd_env(), cwd=ROOT, capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    return res.stdout.strip()


def _digest(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


_INPUTS = """
import numpy as np
rng = np.random.default_rng(7)
x = np.concatenate([rng.uniform(-4, 4, 4000), rng.uniform(-2e3, 2e3, 4000), [0.0, -0.0, 1e-300, np.pi]])
pos = np.ldexp(rng.uniform(0.5, 1.0, 4000), rng.integers(-30, 30, 4000))  # exact (np.exp is SIMD-dependent)
"""
_PM_CALLS = (
    "pm.sin_cos(x) + (pm.tan(x), pm.arctan(x), pm.arctan2(x, x[::-1]), pm.log(pos), pm.log1p(pos),"
    " pm.hypot(x, x[::-1]))"
)


def test_portable_math_is_within_a_few_ulp_of_numpy() -> None:
    ns: dict = {}
    exec(_INPUTS, ns)
    x, pos = ns["x"], ns["pos"]
    s, c = pm.sin_cos(x)
    # fdlibm's kernels are within 1 ulp on [-pi/4, pi/4]; the 3-part reduction adds < 1 ulp for
    # |x| < 2e3; numpy's own result is within 1 ulp: 4 ulp of the result (1 ulp of 1 for |f| < 1).
    assert np.all(np.abs(s - np.sin(x)) <= 4 * EPS)
    assert np.all(np.abs(c - np.cos(x)) <= 4 * EPS)
    # atan and log: 1 ulp each side plus one rounding in the reduction -> 4 ulp relative.
    assert np.all(np.abs(pm.arctan(x) - np.arctan(x)) <= 4 * EPS * np.abs(np.arctan(x)))
    assert np.all(np.abs(pm.log(pos) - np.log(pos)) <= 4 * EPS * np.abs(np.log(pos)))
    assert np.all(np.abs(pm.log1p(pos) - np.log1p(pos)) <= 4 * EPS * np.abs(np.log1p(pos)))
    # atan2 = atan of a ratio (1 rounding, derivative <= 1) plus pi - or pi/2 - (1 rounding of |r| <= pi).
    y = x[::-1]
    assert np.all(np.abs(pm.arctan2(x, y) - np.arctan2(x, y)) <= 4 * EPS * np.pi)
    assert float(pm.arctan2(0.0, 0.0)) == 0.0 and float(pm.arctan2(-0.0, -1.0)) == -np.pi


def test_portable_math_takes_non_finite_inputs_as_numpy_does() -> None:
    x = np.array([np.nan, np.inf, -np.inf, 0.0])
    with np.errstate(all="raise"):  # no floating-point warning from the special values either
        for f in (pm.sin, pm.cos, pm.tan, pm.arctan, lambda v: pm.arctan2(v, 1.0)):
            np.testing.assert_array_equal(
                f(x)[:3],
                np.array([np.nan, np.nan, np.nan])
                if f in (pm.sin, pm.cos, pm.tan)
                else [np.nan, np.pi / 2, -np.pi / 2],
            )
        np.testing.assert_array_equal(
            pm.log(np.array([0.0, np.inf, -1.0, np.nan])), [-np.inf, np.inf, np.nan, np.nan]
        )
        np.testing.assert_array_equal(
            pm.log1p(np.array([-1.0, np.inf, -2.0, 0.0])), [-np.inf, np.inf, np.nan, 0.0]
        )


def test_portable_math_gives_the_same_bits_without_simd() -> None:
    code = (
        _INPUTS
        + f"""
import hashlib
from lcvn_bench import portable_math as pm
h = hashlib.sha256()
for a in {_PM_CALLS}:
    h.update(np.ascontiguousarray(a).tobytes())
print(h.hexdigest())
"""
    )
    ns: dict = {"pm": pm}
    exec(_INPUTS, ns)
    here = _digest(*eval(_PM_CALLS, ns))
    assert _in_child(code) == here


_RENDER = """
import hashlib
import numpy as np
from lcvn_bench.demo.routes import make_recording
h = {}
for source, robot in (("scand", "spot"), ("huron", None), ("tartan_drive", None), ("recon", None)):
    log = make_recording(source, 3, 6.0, robot=robot).log
    frames = [log.images[i] for i in range(0, len(log.images), max(1, len(log.images) // 4))]
    h[source] = hashlib.sha256(b"".join(f.tobytes() for f in frames) + log.odom_xy_m.tobytes()
                               + log.odom_yaw_rad.tobytes()).hexdigest()
print(json.dumps(h, sort_keys=True))
"""


def test_demo_frames_and_poses_are_the_same_without_simd() -> None:
    """Pinhole and fisheye frames, and the odometry poses, of four demo recordings."""
    code = "import json\n" + _RENDER
    ns: dict = {"json": json}
    out = io.StringIO()
    exec(_RENDER.replace("print(", "out.write("), {**ns, "out": out})
    assert json.loads(_in_child(code)) == json.loads(out.getvalue())


def _area_reference(img: np.ndarray, width: int, height: int) -> np.ndarray:
    """Exact area average with rationals, rounded half up."""
    h, w = img.shape[:2]

    def overlaps(n: int, m: int, i: int) -> list[tuple[int, Fraction]]:
        lo, hi = Fraction(i * n, m), Fraction((i + 1) * n, m)
        spans = ((j, min(hi, j + 1) - max(lo, j)) for j in range(int(lo), min(n, int(hi) + 1)))
        return [(j, o) for j, o in spans if o > 0]

    out = np.zeros((height, width, img.shape[2]), np.uint8)
    area = Fraction(h, height) * Fraction(w, width)
    for i in range(height):
        for k in range(width):
            cells = [
                (jy, jx, wy * wx) for jy, wy in overlaps(h, height, i) for jx, wx in overlaps(w, width, k)
            ]
            for c in range(img.shape[2]):
                mean = sum((o * int(img[jy, jx, c]) for jy, jx, o in cells), Fraction(0)) / area
                out[i, k, c] = int(mean + Fraction(1, 2))
    return out


@pytest.mark.parametrize(
    "src,dst",
    [
        ((18, 24), (12, 16)),  # period 3 -> 2 both ways (a 1280x720 frame at 1/4, cropped, to 160x120)
        ((16, 21), (15, 20)),
        ((12, 16), (6, 8)),
        ((5, 7), (9, 11)),  # upscaling
        ((9, 15), (6, 10)),  # an odd total area (h * w = 135): the halves round as in the full units
        ((37, 53), (12, 16)),  # no common factor: the long-period path, int32 sums
    ],
)
def test_area_resize_is_the_exact_area_mean_rounded_half_up(
    src: tuple[int, int], dst: tuple[int, int]
) -> None:
    from lcvn_bench.streams.frames import area_resize

    img = np.random.default_rng(sum(src + dst)).integers(0, 256, (*src, 3), dtype=np.uint8)
    got = area_resize(img, dst[1], dst[0])
    assert got.shape == (*dst, 3) and got.dtype == np.uint8
    assert np.array_equal(got, _area_reference(img, dst[1], dst[0]))


def _jpeg_segments(data: bytes) -> list[bytes]:
    """The JPEG's segments that decide its pixels (quantisation and Huffman tables, frame and scan
    headers, entropy-coded data), without the APPn/COM segments writers label differently."""
    out, i = [], 2
    while i < len(data):
        marker = data[i + 1]
        if marker == 0xDA:  # start of scan: the rest is entropy-coded data up to the end marker
            out.append(data[i:])
            break
        length = int.from_bytes(data[i + 2 : i + 4], "big")
        if not (0xE0 <= marker <= 0xEF or marker == 0xFE):
            out.append(data[i : i + 2 + length])
        i += 2 + length
    return out


_DEMO_RGB = """
import numpy as np
from lcvn_bench.demo.routes import make_recording
frames = [make_recording(s, 5, 4.0, robot=r).log.images[3] for s, r in (("scand", "spot"), ("huron", None))]
"""

_PIL_CODEC = (
    _DEMO_RGB
    + """
import hashlib, io
from PIL import Image
h = hashlib.sha256()
for f in frames:
    buf = io.BytesIO()
    Image.fromarray(f).save(buf, format="JPEG", quality=90)
    data = buf.getvalue()
    h.update(data)
    h.update(np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).tobytes())
    with Image.open(io.BytesIO(data)) as im:  # reduced-size decode (libjpeg's scaled IDCT)
        im.draft("RGB", (f.shape[1] // 2, f.shape[0] // 2))
        h.update(np.asarray(im.convert("RGB")).tobytes())
print(h.hexdigest())
"""
)


def test_libjpeg_turbo_encodes_and_decodes_the_same_bytes_on_its_c_path() -> None:
    """Pillow's libjpeg-turbo with its SIMD (here) and on its C path (JSIMD_FORCENONE in the child):
    the same JPEG bytes, full-size and 1/2-size decoded pixels."""
    out = io.StringIO()
    exec(_PIL_CODEC.replace("print(", "out.write("), {"out": out})
    assert _in_child(_PIL_CODEC) == out.getvalue()


def test_opencv_jpeg_equals_libjpeg_turbo_on_its_c_path() -> None:
    """OpenCV's bundled libjpeg-turbo (SIMD, no switch to turn it off) writes the bitstream and
    decodes (full size and 1/2, 1/4, 1/8 size, the ingest's reduced decode) the pixels that
    Pillow's copy computes on its C path: its output is the algorithm's
    (integer DCT, integer colour conversion and chroma resampling), not the CPU's."""
    import cv2

    from lcvn_bench.rawformats.ros import encode_jpeg
    from lcvn_bench.streams.frames import _REDUCED

    ns: dict = {}
    exec(_DEMO_RGB, ns)
    jpegs = [encode_jpeg(f, 90) for f in ns["frames"]]
    code = (
        _DEMO_RGB
        + """
import io, json
from PIL import Image
out = []
for f in frames:
    buf = io.BytesIO()
    Image.fromarray(f).save(buf, format="JPEG", quality=90)
    out.append(buf.getvalue().hex())
print(json.dumps(out))
"""
    )
    pil = [bytes.fromhex(h) for h in json.loads(_in_child(code))]
    for cv_jpeg, pil_jpeg in zip(jpegs, pil, strict=True):
        assert _jpeg_segments(cv_jpeg) == _jpeg_segments(pil_jpeg)
    decode = """
import io, sys, hashlib, json, numpy as np
from PIL import Image
data = bytes.fromhex(sys.stdin.read())
out = []
for factor in (1, 2, 4, 8):
    with Image.open(io.BytesIO(data)) as im:
        if factor > 1:  # libjpeg's scaled decode, as cv2.IMREAD_REDUCED_COLOR_<factor>
            im.draft("RGB", (-(-im.size[0] // factor), -(-im.size[1] // factor)))
        out.append(hashlib.sha256(np.asarray(im.convert("RGB")).tobytes()).hexdigest())
print(json.dumps(out))
"""
    for data in jpegs:
        res = subprocess.run(
            [sys.executable, "-c", decode],
            input=data.hex(),
            env=no_simd_env(),
            capture_output=True,
            text=True,
        )
        assert res.returncode == 0, res.stderr
        here = [
            hashlib.sha256(
                np.ascontiguousarray(cv2.imdecode(np.frombuffer(data, np.uint8), flag)[:, :, ::-1]).tobytes()
            ).hexdigest()
            for flag in (_REDUCED[1], _REDUCED[2], _REDUCED[4], _REDUCED[8])
        ]
        assert json.loads(res.stdout) == here
