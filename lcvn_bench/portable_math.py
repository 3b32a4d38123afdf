"""Elementary functions from IEEE-754 basic operations only: the same bits on every CPU.

numpy's ``sin``/``cos``/``arctan``/``log1p``/``hypot`` dispatch at run time to SIMD kernels (AVX2,
AVX-512 with SVML) or to the C library's libm, which itself picks FMA or non-FMA variants by CPU.
Each is accurate to about an ulp, but they do not agree bit for bit, so anything computed with them
and then stored (pixels, poses, digests) depends on the machine. ``+ - * /``, ``sqrt``, ``floor``,
``rint`` and ``frexp`` are exact or correctly rounded by IEEE-754 on a scalar or a SIMD unit alike,
and numpy runs each as its own ufunc (nothing is fused into an FMA), so the functions below, which
are fixed sequences of those operations (fdlibm's range reductions and polynomials), give identical
results everywhere. Accuracy: within a few ulp of the true value (tests compare them with numpy).

Every function takes a float or an array and returns a float64 array (0-d for a scalar: wrap it in
``float()``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

PI = 3.141592653589793
HALF_PI = 1.5707963267948966

# pi/2 in three 33-bit parts (fdlibm's pio2_1, pio2_2, pio2_3) and the tail: k * part is exact for
# |k| < 2**20, so the reduction x - k*pi/2 loses nothing for |x| below ~1.6e6.
_PIO2 = (1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624871116645580e-21)
_PIO2_TAIL = 8.47842766036889956997e-32
_TWO_OVER_PI = 6.36619772367581382433e-01
# fdlibm __kernel_sin / __kernel_cos on [-pi/4, pi/4].
_S = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_C = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)
# fdlibm s_atan.c: breakpoints' arctangents (hi + lo) and the odd polynomial.
_ATAN_HI = (4.63647609000806093515e-01, 7.85398163397448278999e-01, 9.82793723247329054082e-01, HALF_PI)
_ATAN_LO = (
    2.26987774529616870924e-17,
    3.06161699786838301793e-17,
    1.39033110312309984516e-17,
    6.12323399573676603587e-17,
)
_AT = (
    3.33333333333329318027e-01,
    -1.99999999998764832476e-01,
    1.42857142725034663711e-01,
    -1.11111104054623557880e-01,
    9.09088713343650656196e-02,
    -7.69187620504482999495e-02,
    6.66107313738753120669e-02,
    -5.83357013379057348645e-02,
    4.97687799461593236017e-02,
    -3.65315727442169155270e-02,
    1.62858201153657823623e-02,
)
# fdlibm e_log.c.
_LN2_HI, _LN2_LO = 6.93147180369123816490e-01, 1.90821492927058770002e-10
_LG = (
    6.666666666666735130e-01,
    3.999999999940941908e-01,
    2.857142874366239149e-01,
    2.222219843214978396e-01,
    1.818357216161805012e-01,
    1.531383769920937332e-01,
    1.479819860511658591e-01,
)
_SQRT_HALF = 7.07106781186547524401e-01


def _f64(x: ArrayLike) -> F64:
    return np.asarray(x, dtype=np.float64)


def _reduce(x: F64) -> tuple[F64, NDArray[np.int64]]:
    """r in [-pi/4, pi/4] and the quadrant n (0..3) with x = r + k*pi/2, n = k mod 4."""
    finite = np.isfinite(x)
    k = np.where(finite, np.rint(x * _TWO_OVER_PI), 0.0)  # NaN and +-inf: NaN out, as numpy
    r = x - k * _PIO2[0]
    r = r - k * _PIO2[1]
    r = r - k * _PIO2[2]
    r = np.where(finite, r - k * _PIO2_TAIL, np.nan)
    return r, np.mod(k, 4.0).astype(np.int64)


def _sin_kernel(r: F64) -> F64:
    z = r * r
    p = _S[1] + z * (_S[2] + z * (_S[3] + z * (_S[4] + z * _S[5])))
    return r + (z * r) * (_S[0] + z * p)


def _cos_kernel(r: F64) -> F64:
    z = r * r
    p = z * (_C[0] + z * (_C[1] + z * (_C[2] + z * (_C[3] + z * (_C[4] + z * _C[5])))))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + z * p)


def sin_cos(x: ArrayLike) -> tuple[F64, F64]:
    """(sin x, cos x) with one range reduction."""
    r, n = _reduce(_f64(x))
    s, c = _sin_kernel(r), _cos_kernel(r)
    sin = np.choose(n, (s, c, -s, -c))
    cos = np.choose(n, (c, -s, -c, s))
    return np.asarray(sin, np.float64), np.asarray(cos, np.float64)


def sin(x: ArrayLike) -> F64:
    return sin_cos(x)[0]


def cos(x: ArrayLike) -> F64:
    return sin_cos(x)[1]


def tan(x: ArrayLike) -> F64:
    s, c = sin_cos(x)
    return s / c


def arctan(x: ArrayLike) -> F64:
    x = _f64(x)
    a = np.abs(x)
    with np.errstate(all="ignore"):  # every branch is computed; only the chosen one is used
        branch = np.select([a < 0.4375, a < 0.6875, a < 1.1875, a < 2.4375], [0, 1, 2, 3], 4)
        t = np.choose(
            branch,
            (a, (2.0 * a - 1.0) / (2.0 + a), (a - 1.0) / (a + 1.0), (a - 1.5) / (1.0 + 1.5 * a), -1.0 / a),
        )
    z = t * t
    w = z * z
    s1 = z * (_AT[0] + w * (_AT[2] + w * (_AT[4] + w * (_AT[6] + w * (_AT[8] + w * _AT[10])))))
    s2 = w * (_AT[1] + w * (_AT[3] + w * (_AT[5] + w * (_AT[7] + w * _AT[9]))))
    ts = t * (s1 + s2)
    hi = np.choose(np.maximum(branch - 1, 0), _ATAN_HI)
    lo = np.choose(np.maximum(branch - 1, 0), _ATAN_LO)
    out = np.where(branch == 0, t - ts, hi - ((ts - lo) - t))
    return np.asarray(np.where(x < 0, -out, out), np.float64)


def arctan2(y: ArrayLike, x: ArrayLike) -> F64:
    """The angle of (x, y) in [-pi, pi] (atan2's quadrant convention; (0, 0) gives 0)."""
    y, x = np.broadcast_arrays(_f64(y), _f64(x))
    ay, ax = np.abs(y), np.abs(x)
    with np.errstate(invalid="ignore"):  # 0 / 0 at the origin, replaced below
        # The smaller over the larger magnitude keeps the argument in [0, 1].
        small = arctan(np.minimum(ay, ax) / np.maximum(ay, ax))
    first = np.where(ay <= ax, small, HALF_PI - small)  # angle of (|x|, |y|) in [0, pi/2]
    first = np.where((ax == 0) & (ay == 0), 0.0, first)
    quad = np.where(x < 0, PI - first, first)
    return np.asarray(np.where(np.signbit(y), -quad, quad), np.float64)


def log(x: ArrayLike) -> F64:
    """Natural logarithm (log 0 = -inf, log inf = inf, NaN below 0, as numpy)."""
    x = _f64(x)
    with np.errstate(all="ignore"):  # 0, inf, NaN and negatives take the special values below
        m, e = np.frexp(x)  # x = m * 2**e, m in [0.5, 1): exact
        low = m < _SQRT_HALF
        m = np.where(low, m * 2.0, m)  # m in [sqrt(1/2), sqrt(2))
        k = (e - low).astype(np.float64)
        f = m - 1.0
        s = f / (2.0 + f)
        z = s * s
        w = z * z
        t1 = w * (_LG[1] + w * (_LG[3] + w * _LG[5]))
        t2 = z * (_LG[0] + w * (_LG[2] + w * (_LG[4] + w * _LG[6])))
        hfsq = 0.5 * f * f
        out = k * _LN2_HI - ((hfsq - (s * (hfsq + (t1 + t2)) + k * _LN2_LO)) - f)
    special = np.where(x == 0, -np.inf, np.where(x == np.inf, np.inf, np.nan))
    return np.asarray(np.where((x > 0) & (x < np.inf), out, special), np.float64)


def log1p(x: ArrayLike) -> F64:
    """log(1 + x) for x > -1, accurate for small x (u = 1 + x rounds; log(u) * x / (u - 1) corrects)."""
    x = _f64(x)
    u = 1.0 + x
    with np.errstate(all="ignore"):
        out = np.where(u == 1.0, x, log(np.where(u == 1.0, 2.0, u)) * (x / (u - 1.0)))
        out = np.where(x == np.inf, np.inf, out)
    return np.asarray(out, np.float64)


def hypot(x: ArrayLike, y: ArrayLike) -> F64:
    """sqrt(x**2 + y**2) (no overflow guard: for lengths in metres and pixels)."""
    x, y = _f64(x), _f64(y)
    return np.asarray(np.sqrt(x * x + y * y), np.float64)


def radians(deg: float) -> float:
    return float(deg) * (PI / 180.0)
