"""GO Stanford recordings: already-processed folders ``<traj>/<i>.jpg`` + ``<traj>/traj_data.pkl``.

The pickle holds a dict with ``position`` (T, 2) float64 and ``yaw`` (T,) float64 (some real folders
store yaw as (T, 1); some lack the pickle). No timestamps: frames are ~4 Hz.
"""

from __future__ import annotations

import pickle
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lcvn_bench.rawformats.log import SensorLog
from lcvn_bench.rawformats.ros import encode_jpeg
from lcvn_bench.sources.specs import TRAJ_PICKLE


def write_go_stanford_folder(
    dir: Path | str,
    images: Sequence[NDArray[np.uint8] | bytes],
    xy: ArrayLike,
    yaw: ArrayLike,
    *,
    yaw_shape_t1: bool = False,
    omit_pickle: bool = False,
    jpeg_quality: int = 90,
) -> Path:
    """Write ``dir/0.jpg .. dir/<T-1>.jpg`` and ``dir/traj_data.pkl``; returns ``dir``.

    ``images``: RGB uint8 arrays (encoded here) or JPEG bytes. ``yaw_shape_t1`` stores yaw as (T, 1);
    ``omit_pickle`` leaves the pickle out (a real-data quirk).
    """
    out = Path(dir)
    xy_arr = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    yaw_arr = np.asarray(yaw, dtype=np.float64).reshape(-1)
    if not (len(images) == len(xy_arr) == len(yaw_arr)):
        raise ValueError(
            f"{out.name}: {len(images)} images, {len(xy_arr)} positions, {len(yaw_arr)} yaws: lengths differ"
        )
    out.mkdir(parents=True, exist_ok=True)
    for i in range(len(images)):
        img = images[i]
        data = img if isinstance(img, bytes | bytearray) else encode_jpeg(img, jpeg_quality)
        (out / f"{i}.jpg").write_bytes(data)
    if not omit_pickle:
        traj = {"position": xy_arr, "yaw": yaw_arr.reshape(-1, 1) if yaw_shape_t1 else yaw_arr}
        (out / TRAJ_PICKLE).write_bytes(pickle.dumps(traj, protocol=4))
    return out


def write_go_stanford_from_log(
    dir: Path | str, log: SensorLog, *, yaw_shape_t1: bool = False, omit_pickle: bool = False
) -> Path:
    """``write_go_stanford_folder`` from a log with one odometry row per frame (stamps dropped)."""
    if len(log.image_t_ns) != len(log.odom_t_ns):
        raise ValueError("GO Stanford pairs one frame with one pose: the log needs as many frames as poses")
    return write_go_stanford_folder(
        dir, log.images, log.odom_xy_m, log.odom_yaw_rad, yaw_shape_t1=yaw_shape_t1, omit_pickle=omit_pickle
    )
