"""SCAND recordings: ROS1 bags under ``random_mdps/`` from a Spot or a Jackal robot.

Spot: 16:9 JPEG frames on ``/image_raw/compressed`` and ``/odom`` (empty ``child_frame_id``), plus
``/tf`` and ``/velodyne_points``. Jackal: ``/camera/rgb/image_raw/compressed`` and
``/jackal_velocity_controller/odom``, a declared but empty ``/odom`` connection (a reader must skip
a topic with no messages and fall through to the next candidate), and a ``/scan`` distractor that
starts before the camera (the bag-wide start time is earlier than the first frame).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from lcvn_bench.rawformats.log import SensorLog
from lcvn_bench.rawformats.ros import (
    Stream,
    compressed_image_stream,
    laser_scan_stream,
    log_span_ns,
    odometry_stream,
    point_cloud_stream,
    targets,
    tf_stream,
    ticks,
    write_bag,
)

#: How long before the first camera/odometry message the Jackal's ``/scan`` starts, seconds.
JACKAL_SCAN_LEAD_S = 1.5


def write_scand_bag(
    path: Path | str,
    log: SensorLog,
    *,
    robot: str = "spot",
    ros2: str | None = None,
    copies: Sequence[tuple[Path | str, str]] = (),
    jpeg_quality: int = 90,
) -> int:
    """Write one SCAND bag; returns the number of messages written (per target).

    ``ros2=None`` writes a ROS1 ``.bag`` at ``path``; ``"sqlite3"`` / ``"mcap"`` a rosbag2 directory.
    ``copies``: more (path, format) targets written in the same pass with identical data.
    """
    if robot not in ("spot", "jackal"):
        raise ValueError(f"robot must be 'spot' or 'jackal', not {robot!r}")
    start, end = log_span_ns(log)
    streams: list[Stream]
    empty: list[tuple[str, str]] = []
    if robot == "spot":
        streams = [
            compressed_image_stream("/image_raw/compressed", log, "camera", quality=jpeg_quality),
            odometry_stream("/odom", log, "odom", child_frame_id=""),
            tf_stream("/tf", log, ticks(start, end, 10.0), "odom", "body"),
            point_cloud_stream(
                "/velodyne_points", ticks(start + 20_000_000, end, 10.0), seed=len(log.odom_t_ns)
            ),
        ]
    else:
        lead = int(JACKAL_SCAN_LEAD_S * 1e9)
        streams = [
            compressed_image_stream(
                "/camera/rgb/image_raw/compressed", log, "camera_rgb_optical_frame", quality=jpeg_quality
            ),
            odometry_stream("/jackal_velocity_controller/odom", log, "odom", "base_link"),
            laser_scan_stream("/scan", ticks(start - lead, end, 10.0), seed=len(log.odom_t_ns)),
            tf_stream("/tf", log, ticks(start, end, 10.0)),
        ]
        empty = [("/odom", "nav_msgs/msg/Odometry")]
    return write_bag(targets(path, ros2, copies), streams, empty_topics=empty)
