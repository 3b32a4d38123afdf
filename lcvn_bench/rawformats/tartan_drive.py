"""TartanDrive 1.0 recordings: ``<date>_heightmaps_<n>/<date>_<k>.bag``.

Raw ``sensor_msgs/msg/Image`` frames, ``bgr8``, 2:1 (1024x512 in the real data) at 20 Hz on
``/multisense/left/image_rect_color``; 50 Hz ``/odometry/filtered_odom`` whose orientation is the
driving direction minus pi/2 (the ``SensorLog`` already carries that: the writer copies
``odom_yaw_rad`` as is); a 200 Hz IMU distractor on ``/multisense/imu/imu_data``; and
``/racepak/rp_controls`` of type ``racepak_msgs/msg/rp_controls``, which no standard typestore
knows (its definition is in the bag's connection record only).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.rawformats.log import SensorLog
from lcvn_bench.rawformats.ros import (
    Stream,
    header,
    imu_stream,
    log_span_ns,
    odometry_stream,
    raw_image_stream,
    targets,
    ticks,
    write_bag,
)

RACEPAK_TYPE = "racepak_msgs/msg/rp_controls"
RACEPAK_MSGDEF = "std_msgs/Header header\nfloat32 throttle\nfloat32 brake\nfloat32 steering\n"


def _racepak_stream(t_ns: np.ndarray, seed: int) -> Stream:
    rng = np.random.default_rng(seed)
    vals = rng.uniform(0.0, 1.0, (len(t_ns), 3))

    def build(ts: Any, i: int, stamp: int, seq: int) -> object:
        return ts.types[RACEPAK_TYPE](
            header=header(ts, stamp, "racepak", seq),
            throttle=float(vals[i, 0]),
            brake=float(vals[i, 1]),
            steering=float(vals[i, 2] - 0.5),
        )

    return Stream("/racepak/rp_controls", RACEPAK_TYPE, t_ns, lambda i: i, build)


def write_tartan_drive_bag(
    path: Path | str,
    log: SensorLog,
    *,
    ros2: str | None = None,
    copies: Sequence[tuple[Path | str, str]] = (),
    imu_hz: float = 200.0,
    compression: str | None = None,
) -> int:
    """Write one TartanDrive bag (``ros2``/``copies`` as in ``write_scand_bag``); returns messages written.

    ``compression``: "lz4"/"bz2" chunk compression of the ROS1 bag (raw frames are large).
    """
    start, end = log_span_ns(log)
    streams = [
        raw_image_stream("/multisense/left/image_rect_color", log, "multisense/left_camera_optical_frame"),
        odometry_stream("/odometry/filtered_odom", log, "odom", "base_link"),
        imu_stream("/multisense/imu/imu_data", log, ticks(start, end, imu_hz), "multisense/imu"),
        _racepak_stream(ticks(start, end, 20.0), seed=len(log.odom_t_ns)),
    ]
    return write_bag(
        targets(path, ros2, copies),
        streams,
        extra_msgdefs={RACEPAK_TYPE: RACEPAK_MSGDEF},
        compression=compression,
    )
