"""SSIM and PSNR of lcvn-v1 (numpy, float64), and the one-step / rollout aggregation.

SSIM: Gaussian window 11 (sigma 1.5, truncate 3.5, normalised taps as scipy.ndimage builds them),
K = (0.01, 0.03), data range 1, population covariance, per channel, valid region (the 5-pixel border
where the window leaves the image is dropped, which is what scikit-image's ``crop(S, pad)`` does),
mean over pixels then channels. Because only the valid region is kept, the filter needs no border
mode: it is a valid separable correlation computed in cache-sized row bands (vertical pass, band
transposed, horizontal pass as a row pass), each pass one matmul of a sliding-window view with the
taps, and in-place numpy operations for the rest; that is where the speed over scikit-image comes
from.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray

from lcvn_bench.scoring.protocol import load_protocol

F64 = NDArray[np.float64]
_BAND_ROWS = 82  # output rows per band: the working set (4 maps x 92 x 256 floats) stays in cache


@lru_cache(maxsize=4)
def gaussian_taps(sigma: float = 1.5, truncate: float = 3.5) -> F64:
    radius = int(truncate * sigma + 0.5)
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 * x * x / (sigma * sigma))
    return w / w.sum()


def _valid_rows(src: F64, out: F64, w: F64) -> None:
    """out = valid correlation of a (4, R, C) stack with taps w along axis 1 (rows).

    A sliding-window view times the taps is one matmul over strided memory: no temporaries and a
    single pass (about twice as fast as shifted-slice accumulation). Windows along rows rather than
    along the last axis keep the inner loops long; the caller transposes between the two passes.
    """
    np.matmul(sliding_window_view(src, len(w), axis=1), w, out=out)


def ssim(im1: F64, im2: F64) -> float:
    """SSIM of two (H, W, C) float images in [0, 1] under lcvn-v1 (see module docstring)."""
    p = load_protocol().data["imagination"]["ssim"]
    w = gaussian_taps(float(p["sigma"]), float(p["truncate"]))
    c1 = (float(p["k1"]) * float(p["data_range"])) ** 2
    c2 = (float(p["k2"]) * float(p["data_range"])) ** 2
    a = np.asarray(im1, dtype=np.float64)
    b = np.asarray(im2, dtype=np.float64)
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    if a.shape != b.shape:
        raise ValueError(f"SSIM of images of different shapes {a.shape} and {b.shape}")
    h, wd, ch = a.shape
    pad = len(w) // 2
    ho, wo = h - 2 * pad, wd - 2 * pad
    if ho <= 0 or wo <= 0:
        raise ValueError(f"images of {h}x{wd} are smaller than the {len(w)}-pixel SSIM window")
    xs = np.ascontiguousarray(a.transpose(2, 0, 1))
    ys = np.ascontiguousarray(b.transpose(2, 0, 1))
    band = min(_BAND_ROWS, ho)
    st = np.empty((4, band + 2 * pad, wd))
    v1t = np.empty((4, wd, band))
    v2 = np.empty((4, wo, band))
    t1 = np.empty((wo, band))
    t2 = np.empty((wo, band))
    total = 0.0
    for c in range(ch):
        for r0 in range(0, ho, band):
            nb = min(band, ho - r0)
            n_in = nb + 2 * pad
            x = xs[c, r0 : r0 + n_in]
            y = ys[c, r0 : r0 + n_in]
            s = st[:, :n_in]
            s[0] = x
            s[1] = y
            np.multiply(x, x, out=s[2])
            np.multiply(y, y, out=s[3])
            s[2] += s[3]  # x^2 + y^2: only the sum of the variances enters SSIM
            np.multiply(x, y, out=s[3])
            # vertical pass written straight into the transposed band, then the horizontal pass as a
            # row pass of that band
            vt = v1t[:, :, :nb]
            _valid_rows(s, vt.transpose(0, 2, 1), w)
            v = v2[:, :, :nb]
            _valid_rows(vt, v, w)
            ux, uy, uss, uxy = v
            num = t1[:, :nb]
            sq = t2[:, :nb]
            np.multiply(ux, uy, out=num)  # ux uy
            np.multiply(ux, ux, out=sq)
            np.multiply(uy, uy, out=ux)  # ux is not needed any more: reuse it
            sq += ux  # ux^2 + uy^2
            uxy -= num  # covariance
            uxy *= 2.0
            uxy += c2
            num *= 2.0
            num += c1
            num *= uxy
            uss -= sq  # var_x + var_y
            uss += c2
            sq += c1
            sq *= uss
            num /= sq
            total += float(num.sum())
    return total / (ho * wo * ch)


def psnr(im1: F64, im2: F64) -> float:
    """10 log10(1 / max(MSE, 1e-10)) for images in [0, 1]: capped at 100 dB."""
    floor = float(load_protocol().data["imagination"]["psnr"]["mse_floor"])
    d = np.asarray(im1, dtype=np.float64) - np.asarray(im2, dtype=np.float64)
    mse = float(np.mean(d * d))
    return float(10.0 * np.log10(1.0 / max(mse, floor)))
