"""ReCon recordings: ``recon_release/jackal_<date>_<s>_r<k>.hdf5``, one trajectory per file.

``images/rgb_left`` is (T,) fixed-length bytes ``S<n>``: each row a JPEG, NUL-padded to the longest;
``jackal/position`` (T, 3) and ``jackal/yaw`` (T,) are float64; there are no timestamps (rows are
~4 Hz). Real files carry many more groups (``collision/*``, ``gps/*``, ``commands/*``, ``lidar``,
``images/thermal``); they are written too, so a reader must pick its datasets by name.

Files are byte-for-byte reproducible: no object carries a modification time (``track_times``
off for datasets and groups).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from lcvn_bench.rawformats.log import SensorLog
from lcvn_bench.rawformats.ros import encode_jpeg


def _group(parent: Any, name: str) -> Any:
    """A group without timestamps (h5py's ``create_group`` has no ``track_times``)."""
    import h5py

    gcpl = h5py.h5p.create(h5py.h5p.GROUP_CREATE)
    gcpl.set_obj_track_times(False)
    h5py.h5g.create(parent.id, name.encode(), gcpl=gcpl)
    return parent[name]


def _dataset(group: Any, name: str, data: ArrayLike) -> None:
    group.create_dataset(name, data=data, track_times=False)


def write_recon_hdf5(
    path: Path | str,
    frames: Sequence[NDArray[np.uint8] | bytes],
    position_xyz: ArrayLike,
    yaw: ArrayLike,
    *,
    yaw_2d: bool = False,
    extra_groups: bool = True,
    jpeg_quality: int = 90,
    seed: int = 0,
) -> Path:
    """Write one ReCon HDF5 file. ``frames``: RGB uint8 arrays (JPEG-encoded here) or JPEG bytes.

    ``yaw_2d`` stores yaw as (T, 1) instead of (T,). ``seed`` drives the filler of the extra groups.
    """
    import h5py

    path = Path(path)
    pos = np.asarray(position_xyz, dtype=np.float64).reshape(-1, 3)
    yaw_arr = np.asarray(yaw, dtype=np.float64).reshape(-1)
    n = len(pos)
    if len(frames) != n or len(yaw_arr) != n:
        raise ValueError(
            f"{path.name}: {len(frames)} frames, {n} positions, {len(yaw_arr)} yaws: lengths differ"
        )
    jpegs = [f if isinstance(f, bytes | bytearray) else encode_jpeg(f, jpeg_quality) for f in frames]
    width = max((len(j) for j in jpegs), default=1)
    images = np.array(jpegs, dtype=f"S{width}")  # numpy pads every row with NULs to `width`
    path.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    with h5py.File(path, "w", track_order=False) as f:
        img = _group(f, "images")
        _dataset(img, "rgb_left", images)
        jackal = _group(f, "jackal")
        _dataset(jackal, "position", pos)
        _dataset(jackal, "yaw", yaw_arr.reshape(-1, 1) if yaw_2d else yaw_arr)
        if extra_groups:
            step = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1) if n > 1 else np.zeros(0)
            _dataset(jackal, "linear_velocity", np.concatenate([step * 4.0, [0.0]])[:n])
            _dataset(
                jackal, "angular_velocity", np.concatenate([np.diff(np.unwrap(yaw_arr)) * 4.0, [0.0]])[:n]
            )
            _dataset(img, "thermal", rng.integers(7000, 9000, (n, 32, 32), dtype=np.uint16))
            col = _group(f, "collision")
            for name in ("any", "physical", "close", "flipped", "stuck"):
                _dataset(col, name, np.zeros(n, dtype=bool))
            gps = _group(f, "gps")
            _dataset(
                gps, "latlong", np.stack([37.915 + pos[:, 0] * 9e-6, -122.334 + pos[:, 1] * 1.1e-5], axis=1)
            )
            _dataset(gps, "utm", pos[:, :2] + np.array([561000.0, 4196000.0]))
            cmd = _group(f, "commands")
            _dataset(cmd, "linear_velocity", np.full(n, 1.0))
            _dataset(cmd, "angular_velocity", rng.uniform(-0.5, 0.5, n))
            _dataset(f, "lidar", rng.uniform(0.2, 20.0, (n, 360)).astype(np.float32))
    return path


def write_recon_from_log(
    path: Path | str, log: SensorLog, *, yaw_2d: bool = False, jpeg_quality: int = 90, seed: int = 0
) -> Path:
    """``write_recon_hdf5`` from a log sampled at 4 Hz with one odometry row per frame (stamps dropped)."""
    if len(log.image_t_ns) != len(log.odom_t_ns):
        raise ValueError("ReCon rows pair one frame with one pose: the log needs as many frames as poses")
    pos = np.concatenate([log.odom_xy_m, np.zeros((len(log.odom_xy_m), 1))], axis=1)
    return write_recon_hdf5(
        path, log.images, pos, log.odom_yaw_rad, yaw_2d=yaw_2d, jpeg_quality=jpeg_quality, seed=seed
    )


def write_not_hdf5(path: Path | str) -> Path:
    """A ``.hdf5`` file that is not HDF5 (a truncated download), as 1-2 of the real 11.8k files are."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"<html><body>503 Service Unavailable</body></html>\n" + bytes(range(256)) * 4)
    return path
