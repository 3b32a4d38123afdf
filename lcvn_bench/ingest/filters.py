"""Cutting sampled streams into trajectories: validity, stamp checks, backward-motion filter, length.

Every sample is either valid or has a reason it is not (``"time_gap"``, ``"nan_pose"``,
``"corrupt_jpeg"``, ...). Every step k -> k+1 is usable or has a reason it is not (an invalid end,
a cut for frozen / non-monotonic stamps, ``"backwards"``, ``"stationary"``). A segment is a maximal
run of usable steps; its frames are the run's frames including the last one (``keep_last_frame``;
the reference drops it, and two at the end of a recording). Segments with fewer than ``min_steps``
steps are dropped. Every frame not kept is counted under one reason, so a report says exactly what
was lost and why.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lcvn_bench import portable_math as pm
from lcvn_bench.geometry import wrap

OK = ""


def forward_components(xy_m: NDArray[np.float64], yaw_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T-1,) forward component of each step in the heading at its start: dx cos(yaw) + dy sin(yaw)."""
    xy = np.asarray(xy_m, dtype=np.float64).reshape(-1, 2)
    yaw = np.asarray(yaw_rad, dtype=np.float64).reshape(-1)
    d = np.diff(xy, axis=0)
    s, c = pm.sin_cos(yaw[:-1])
    return d[:, 0] * c + d[:, 1] * s


def motion_step_reasons(
    xy_m: NDArray[np.float64], yaw_rad: NDArray[np.float64], *, min_forward_m: float, stationary_m: float
) -> list[str]:
    """Per step: "" (forward), "stationary" (moved less than stationary_m) or "backwards".

    A step is forward when its forward component is >= min_forward_m (reference: 1e-5 m, so a
    stationary step is not forward and cuts). Non-forward steps shorter than stationary_m are
    reported as "stationary" so a stop is not confused with reversing.
    """
    # NaN poses (counted as nan_pose frames, in the report) compare False here: no numpy warning
    with np.errstate(invalid="ignore"):
        fwd = forward_components(xy_m, yaw_rad)
        dist = pm.hypot(*np.diff(np.asarray(xy_m).reshape(-1, 2), axis=0).T) if len(fwd) else np.zeros(0)
    out = []
    for f, d in zip(fwd, dist, strict=True):
        if f >= min_forward_m:
            out.append(OK)
        elif d < stationary_m:
            out.append("stationary")
        else:
            out.append("backwards")
    return out


def apply_yaw_offset(yaw_rad: NDArray[np.float64], offset_rad: float) -> NDArray[np.float64]:
    """Heading of the driving direction: odometry yaw + the source's offset, wrapped to (-pi, pi].

    The reference adds the offset without re-wrapping (TartanDrive yaws then reach up to 3pi/2);
    wrapping keeps every stored yaw in one range. Differences of yaw are unchanged either way.
    """
    return wrap(np.asarray(yaw_rad, dtype=np.float64) + offset_rad)


@dataclass
class Segmentation:
    """Kept frame ranges [start, stop) and an account of everything else."""

    segments: list[tuple[int, int]]
    dropped_frames: Counter[str] = field(default_factory=Counter)  # frame reason -> count
    cut_steps: Counter[str] = field(default_factory=Counter)  # step reason -> count


def segment(
    frame_reasons: list[str],
    step_reasons: list[str],
    *,
    min_steps: int,
    keep_last_frame: bool = True,
) -> Segmentation:
    """Cut a sample sequence into kept segments.

    ``frame_reasons[k]`` is "" for a valid sample; ``step_reasons[k]`` (len T-1) is "" for a usable
    step k -> k+1 (steps touching an invalid sample are unusable whatever they say). A kept segment
    has at least ``min_steps`` steps between its kept frames.
    """
    n = len(frame_reasons)
    if len(step_reasons) != max(n - 1, 0):
        raise ValueError("step_reasons must have one entry per step (T-1)")
    usable = [not step_reasons[k] and not frame_reasons[k] and not frame_reasons[k + 1] for k in range(n - 1)]
    cut_steps: Counter[str] = Counter(
        r for k, r in enumerate(step_reasons) if r and not frame_reasons[k] and not frame_reasons[k + 1]
    )
    kept = [False] * n
    reason_of: list[str] = list(frame_reasons)
    segments: list[tuple[int, int]] = []
    k = 0
    while k < n - 1:
        if not usable[k]:
            k += 1
            continue
        a = k
        while k < n - 1 and usable[k]:
            k += 1
        at_end = k == n - 1
        # frames [a, b). The reference (filter_backwards) drops a segment's last frame, and two when
        # the segment runs to the end of the recording (its loop never appends the frame before last).
        b = k + 1 if keep_last_frame else (k - 1 if at_end else k)
        if b - a - 1 >= min_steps and b > a:
            segments.append((a, b))
            for i in range(a, b):
                kept[i] = True
        else:
            for i in range(a, b):
                reason_of[i] = reason_of[i] or "short_segment"
        if not keep_last_frame:
            for i in (k - 1, k) if at_end else (k,):
                reason_of[i] = reason_of[i] or "segment_end"
    dropped: Counter[str] = Counter()
    for i in range(n):
        if kept[i]:
            continue
        r = reason_of[i]
        if not r:
            # a valid frame in no run: both its steps are unusable; name the step that isolated it
            around = [step_reasons[j] for j in (i - 1, i) if 0 <= j < n - 1 and step_reasons[j]]
            r = around[0] if around else "isolated"
        dropped[r] += 1
    return Segmentation(segments, dropped, cut_steps)
