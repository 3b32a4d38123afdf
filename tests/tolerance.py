"""Float tolerances derived from the computation, not read off one machine's results.

Two computations of one quantity in the same precision that differ only in the order of their
roundings (another GEMM blocking, SIMD width, thread split or batch shape, a cached prefix) agree
to a few roundings of the magnitudes involved: each rounding is at most eps/2 relative, a K-term
sum in another order is off by at most about K * eps * sum|terms| (typically sqrt(K) * eps), and a
few layers carry that forward without amplifying it much when the values stay O(1). So a
tolerance is a count of roundings times eps times the scale of the values compared; a count with a
factor of 4 or more over the worst case seen on any CPU keeps the test from depending on one.
"""

from __future__ import annotations

EPS32 = 2.0**-23  # float32 machine epsilon, 1.19e-7
EPS64 = 2.0**-52  # float64 machine epsilon, 2.22e-16


def f32(scale: float, roundings: float) -> float:
    """Absolute tolerance: ``roundings`` float32 roundings of values of size ``scale``."""
    return roundings * EPS32 * max(scale, 1e-30)


def f64(scale: float, roundings: float) -> float:
    """Absolute tolerance: ``roundings`` float64 roundings of values of size ``scale``."""
    return roundings * EPS64 * max(scale, 1e-300)
