"""``SensorLog``: what a robot recorded, before it is written in some raw format."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass
class SensorLog:
    """Camera frames and odometry of one recording, each on its own clock (int ns since the epoch).

    ``images`` may be lazy (any sequence that renders a frame on ``__getitem__``), so a long
    high-resolution recording never sits in memory whole. ``odom_yaw_rad`` is what the odometry
    reports: for TartanDrive that is the driving direction minus pi/2; the writer does not adjust it.
    """

    image_t_ns: NDArray[np.int64]  # (N,) camera stamps
    images: Sequence[NDArray[np.uint8]]  # N frames, RGB uint8 (H, W, 3)
    odom_t_ns: NDArray[np.int64]  # (M,) odometry stamps
    odom_xy_m: NDArray[np.float64]  # (M, 2)
    odom_yaw_rad: NDArray[np.float64]  # (M,)

    def __post_init__(self) -> None:
        self.image_t_ns = np.asarray(self.image_t_ns, dtype=np.int64)
        self.odom_t_ns = np.asarray(self.odom_t_ns, dtype=np.int64)
        self.odom_xy_m = np.asarray(self.odom_xy_m, dtype=np.float64).reshape(-1, 2)
        self.odom_yaw_rad = np.asarray(self.odom_yaw_rad, dtype=np.float64).reshape(-1)
        if len(self.images) != len(self.image_t_ns):
            raise ValueError("one image per camera stamp expected")
        if not (len(self.odom_t_ns) == len(self.odom_xy_m) == len(self.odom_yaw_rad)):
            raise ValueError("odom_t_ns, odom_xy_m and odom_yaw_rad must have the same length")
