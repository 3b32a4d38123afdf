"""HuRoN (SACSoN) recordings: ``<session>/<8-digit>.bag`` with a ~3 Hz fisheye camera on
``/fisheye_image/compressed`` and ~20 Hz ``/odometry``, plus a ``/cmd_vel`` distractor."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from lcvn_bench.rawformats.log import SensorLog
from lcvn_bench.rawformats.ros import (
    compressed_image_stream,
    log_span_ns,
    odometry_stream,
    targets,
    ticks,
    twist_stream,
    write_bag,
)


def huron_bag_name(index: int) -> str:
    """The 8-digit bag name of the ``index``-th bag of a session, e.g. ``00000017.bag``."""
    return f"{index:08d}.bag"


def write_huron_bag(
    path: Path | str,
    log: SensorLog,
    *,
    ros2: str | None = None,
    copies: Sequence[tuple[Path | str, str]] = (),
    jpeg_quality: int = 90,
) -> int:
    """Write one HuRoN bag (``ros2``/``copies`` as in ``write_scand_bag``); returns messages written."""
    start, end = log_span_ns(log)
    streams = [
        compressed_image_stream("/fisheye_image/compressed", log, "fisheye", quality=jpeg_quality),
        odometry_stream("/odometry", log, "odom", "base_link"),
        twist_stream("/cmd_vel", log, ticks(start, end, 10.0)),
    ]
    return write_bag(targets(path, ros2, copies), streams)
