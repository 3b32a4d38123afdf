"""Shared by the source tests: a scripted route and SensorLogs recorded along it.

Frames are flat grey images whose level encodes the camera frame index, so a test can tell which
camera message a sampled frame came from. (Also holds a sanity test of the route itself.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from lcvn_bench.rawformats.log import SensorLog

T0_NS = 1_650_000_000_000_000_000

# (duration s, speed m/s, turn rate rad/s): forward, left arc, stop, reverse, right arc, forward
SEGMENTS = [
    (5.0, 1.0, 0.0),
    (4.0, 1.0, 0.4),
    (2.0, 0.0, 0.0),
    (2.0, -0.6, 0.0),
    (4.0, 1.0, -0.5),
    (5.0, 1.0, 0.0),
]
DURATION_S = sum(s[0] for s in SEGMENTS)


def route_pose(t_s: float) -> tuple[float, float, float]:
    """Exact unicycle pose (x, y, driving yaw) at time t_s since the start."""
    x = y = yaw = 0.0
    t_left = max(0.0, t_s)
    for dur, v, w in SEGMENTS:
        tau = min(dur, t_left)
        if abs(w) < 1e-12:
            x += v * tau * math.cos(yaw)
            y += v * tau * math.sin(yaw)
        else:
            x += v / w * (math.sin(yaw + w * tau) - math.sin(yaw))
            y += -v / w * (math.cos(yaw + w * tau) - math.cos(yaw))
        yaw += w * tau
        t_left -= tau
        if t_left <= 0:
            break
    return x, y, math.atan2(math.sin(yaw), math.cos(yaw))


def level_of(index: int) -> int:
    return 20 + (index * 11) % 220


class FlatFrames(Sequence[np.ndarray]):
    def __init__(self, n: int, w: int, h: int, mark_red: bool = False) -> None:
        self.n, self.w, self.h, self.mark_red = n, w, h, mark_red

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i):  # type: ignore[no-untyped-def,override]
        if not 0 <= i < self.n:
            raise IndexError(i)
        img = np.full((self.h, self.w, 3), level_of(i), np.uint8)
        if self.mark_red:
            img[:, : self.w // 4] = (255, 0, 0)  # left quarter pure red: channel order + crop
        return img


def make_log(
    *,
    cam_hz: float = 15.0,
    odom_hz: float = 50.0,
    size: tuple[int, int] = (320, 180),
    duration_s: float = DURATION_S,
    yaw_offset_rad: float = 0.0,
    odom_lag_s: float = 0.0,
    cam_gap: tuple[float, float] | None = None,
    nan_odom: tuple[float, float] | None = None,
    mark_red: bool = False,
) -> SensorLog:
    """A log along the route: odometry yaw = driving yaw + yaw_offset_rad (TartanDrive: -pi/2)."""
    cam_t = np.arange(0, duration_s, 1 / cam_hz)
    if cam_gap is not None:
        cam_t = cam_t[(cam_t < cam_gap[0]) | (cam_t >= cam_gap[1])]
    odom_t = np.arange(odom_lag_s, duration_s, 1 / odom_hz)
    poses = np.array([route_pose(t) for t in odom_t])
    xy = poses[:, :2].copy()
    if nan_odom is not None:
        xy[(odom_t >= nan_odom[0]) & (odom_t < nan_odom[1])] = np.nan
    yaw = np.arctan2(np.sin(poses[:, 2] + yaw_offset_rad), np.cos(poses[:, 2] + yaw_offset_rad))
    return SensorLog(
        image_t_ns=T0_NS + np.round(cam_t * 1e9).astype(np.int64),
        images=FlatFrames(len(cam_t), *size, mark_red=mark_red),
        odom_t_ns=T0_NS + np.round(odom_t * 1e9).astype(np.int64),
        odom_xy_m=xy,
        odom_yaw_rad=yaw,
    )


def expected_pose_at(log: SensorLog, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Latest-before odometry of the log at t_ns: positions and (odometry) yaw."""
    idx = np.searchsorted(log.odom_t_ns, t_ns, side="right") - 1
    return log.odom_xy_m[idx], log.odom_yaw_rad[idx]


def test_route_is_continuous_and_has_a_reverse():
    p = np.array([route_pose(t) for t in np.arange(0, DURATION_S, 0.05)])
    steps = np.hypot(*np.diff(p[:, :2], axis=0).T)
    assert steps.max() < 0.06
    fwd = np.diff(p[:, 0]) * np.cos(p[:-1, 2]) + np.diff(p[:, 1]) * np.sin(p[:-1, 2])
    assert (fwd < -0.01).any() and (fwd > 0.01).any()
