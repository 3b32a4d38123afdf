"""Fixed-rate sampling on record time with latest-before association.

The grid starts at the bag-wide start time (the earliest message of any topic, as the reference
does) and advances by exactly 1/rate: t_k = start + k * period. Each grid time takes, from each
stream, the latest message whose record time is <= t_k (no interpolation, as the reference). A grid
time before a stream's first message has no sample; the grid ends at the last message of the
streams read. The reference instead re-anchors its clock at the message that triggers a sample, so
its rate is slightly below nominal; a fixed grid keeps every step exactly 1/rate apart.

Two implementations of the same rule: ``latest_before`` (vectorised, on known stamp arrays) and
``stream_latest_before`` (one pass over a time-ordered message iterator, holding only the latest
message of each stream, so memory does not grow with the recording).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


def sample_grid(start_ns: int, end_ns: int, period_ns: int) -> NDArray[np.int64]:
    """Grid times start, start + period, ... up to and including end_ns."""
    if end_ns < start_ns:
        return np.zeros(0, dtype=np.int64)
    n = (end_ns - start_ns) // period_ns + 1
    return start_ns + np.arange(n, dtype=np.int64) * period_ns


def latest_before(grid_ns: NDArray[np.int64], stamps_ns: NDArray[np.int64]) -> NDArray[np.int64]:
    """Index of the latest stamp <= each grid time (stamps sorted), -1 where there is none."""
    return np.searchsorted(np.asarray(stamps_ns), np.asarray(grid_ns), side="right").astype(np.int64) - 1


@dataclass
class Latest:
    """The message a stream holds at a grid time: its ordinal in the stream, record time and payload."""

    ordinal: int
    t_ns: int
    payload: Any


def stream_latest_before(
    messages: Iterable[tuple[int, int, Any]], start_ns: int, period_ns: int, n_streams: int
) -> Iterator[tuple[int, int, list[Latest | None]]]:
    """Yield ``(k, t_k, [latest per stream])`` for every grid time up to the last message.

    ``messages`` yields ``(stream, t_ns, payload)`` in non-decreasing t_ns. A grid time t_k is emitted
    once the first message later than t_k arrives (or the input ends), so the held message of each
    stream is exactly the latest one with record time <= t_k.
    """
    latest: list[Latest | None] = [None] * n_streams
    counts = [0] * n_streams
    k = 0
    t_k = start_ns
    last_t: int | None = None
    for stream, t_ns, payload in messages:
        while t_k < t_ns:
            yield k, t_k, list(latest)
            k += 1
            t_k = start_ns + k * period_ns
        latest[stream] = Latest(counts[stream], t_ns, payload)
        counts[stream] += 1
        last_t = t_ns
    if last_t is None:
        return
    while t_k <= last_t:
        yield k, t_k, list(latest)
        k += 1
        t_k = start_ns + k * period_ns


def reference_samples(
    messages: Iterable[tuple[int, int, Any]], start_ns: int, period_ns: int, n_streams: int
) -> Iterator[tuple[int, int, list[Latest | None]]]:
    """The reference's rule (visualnav-transformer, ``process_data_utils.get_images_and_odom``).

    Each message first becomes its stream's latest; then, if its record time is at least one period
    after the previous sample's (the bag start before the first sample) and every stream has a
    message, a sample is taken at that message's time with the latest message of each stream.
    Steps are therefore a little longer than 1/rate and follow message timing.
    """
    latest: list[Latest | None] = [None] * n_streams
    counts = [0] * n_streams
    # in float seconds, as rospy's Time.to_sec(), so boundary cases round as in the reference
    period_s = 1.0 / (1e9 / period_ns)
    current = ros_to_sec(start_ns)
    k = 0
    for stream, t_ns, payload in messages:
        latest[stream] = Latest(counts[stream], t_ns, payload)
        counts[stream] += 1
        t_s = ros_to_sec(t_ns)
        if (t_s - current) >= period_s and all(m is not None for m in latest):
            yield k, t_ns, list(latest)
            k += 1
            current = t_s


def ros_to_sec(t_ns: int) -> float:
    """``rospy.Time.to_sec()``: float(secs) + float(nsecs) / 1e9."""
    return float(t_ns // 1_000_000_000) + float(t_ns % 1_000_000_000) / 1e9
