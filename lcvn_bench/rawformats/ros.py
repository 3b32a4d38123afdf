"""Writing ROS1 bags (and ROS2 copies) of sensor streams through ``rosbags``.

A bag is a list of ``Stream``s, each a topic with its stamps and two functions: ``payload(i)`` does
the expensive, format-independent work once (render + JPEG-encode a frame), ``build(ts, payload,
stamp_ns, seq)`` makes the message object from the target typestore's classes. Several targets (the
ROS1 bag and its sqlite3 / mcap ROS2 copies) are written in one pass, so a frame is rendered and
encoded once however many copies are written, and every copy holds the same data.

ROS1 uses the Noetic typestore (message definitions and md5 sums as in real bags) and
``serialize_ros1``; ROS2 uses the Humble typestore and CDR (``serialize_cdr``), rosbag2 version 8.
Record time = header stamp for every message. Types missing from the standard stores (e.g.
``tf2_msgs/msg/TFMessage`` in Noetic, TartanDrive's ``racepak_msgs``) are registered in this
writer's private typestore copy only, so a reader with a standard typestore does not know them.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from lcvn_bench import portable_math as pm
from lcvn_bench.errors import UsageError
from lcvn_bench.rawformats.log import SensorLog

#: ``format`` string of CompressedImage messages in the real bags.
JPEG_FORMAT = "rgb8; jpeg compressed bgr8"

#: Target formats: "ros1" (a .bag file), "sqlite3" / "mcap" (a rosbag2 directory).
ROS_FORMATS = ("ros1", "sqlite3", "mcap")

#: Message definitions the standard typestores may lack (ROS1 syntax works for both versions here).
EXTRA_MSGDEFS: dict[str, str] = {
    "tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
}


@dataclass
class Stream:
    """One topic: stamps (record time = header time, int ns) and how to make message ``i``."""

    topic: str
    msgtype: str
    t_ns: NDArray[np.int64]
    payload: Callable[[int], Any]
    build: Callable[[Any, Any, int, int], object]  # (typestore, payload, stamp_ns, seq) -> message

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64)


@dataclass(frozen=True)
class Target:
    path: Path
    fmt: str  # one of ROS_FORMATS


def targets(
    path: Path | str, ros2: str | None, copies: Sequence[tuple[Path | str, str]] = ()
) -> list[Target]:
    """The main target (``ros2=None``: a ROS1 .bag at path; "sqlite3"/"mcap": a rosbag2 dir) + copies."""
    out = [Target(Path(path), ros2 or "ros1")]
    out += [Target(Path(p), f) for p, f in copies]
    for t in out:
        if t.fmt not in ROS_FORMATS:
            raise UsageError(f"unknown bag format {t.fmt!r} for {t.path}", hint=f"use one of {ROS_FORMATS}")
    return out


def _typestore(fmt: str, extra: dict[str, str]) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE)
    types: dict[str, Any] = {}
    for name, text in {**EXTRA_MSGDEFS, **extra}.items():
        if name not in ts.types:
            types.update(get_types_from_msg(text, name))
    if types:
        ts.register(types)
    return ts


class _Out:
    """One open target: writer, typestore and its connections by topic."""

    def __init__(
        self,
        target: Target,
        streams: Sequence[Stream],
        empty: Sequence[tuple[str, str]],
        extra: dict[str, str],
        compression: str | None,
    ) -> None:
        self.fmt = target.fmt
        self.ts = _typestore(target.fmt, extra)
        target.path.parent.mkdir(parents=True, exist_ok=True)
        if target.fmt == "ros1":
            from rosbags.rosbag1 import Writer as Writer1

            self.writer: Any = Writer1(target.path)
            if compression:
                self.writer.set_compression(Writer1.CompressionFormat[compression.upper()])
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if target.fmt == "mcap" else StoragePlugin.SQLITE3
            self.writer = Writer2(target.path, version=8, storage_plugin=plugin)
        self.writer.open()
        self.conns: dict[str, Any] = {}
        for topic, msgtype in [(s.topic, s.msgtype) for s in streams] + list(empty):
            self.conns[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts)
        self.serialize = self.ts.serialize_ros1 if target.fmt == "ros1" else self.ts.serialize_cdr

    def write(self, stream: Stream, payload: Any, stamp: int, seq: int) -> None:
        msg = stream.build(self.ts, payload, stamp, seq)
        self.writer.write(self.conns[stream.topic], stamp, self.serialize(msg, stream.msgtype))


def write_bag(
    tgts: Sequence[Target],
    streams: Sequence[Stream],
    *,
    empty_topics: Sequence[tuple[str, str]] = (),
    extra_msgdefs: dict[str, str] | None = None,
    compression: str | None = None,
) -> int:
    """Write all streams, merged by record time, to every target; returns the message count.

    ``empty_topics``: (topic, type) connections declared but never written (a real-bag quirk).
    ``compression``: "lz4" or "bz2" chunk compression of ROS1 targets (``rosbag compress``).
    """
    if compression not in (None, "lz4", "bz2"):
        raise UsageError(f"unknown bag compression {compression!r}", hint="use lz4, bz2 or none")
    extra = extra_msgdefs or {}
    for t in tgts:
        if t.path.exists():
            raise UsageError(f"{t.path} exists already", hint="choose an empty output directory")
    outs = [_Out(t, streams, empty_topics, extra, compression) for t in tgts]
    count = 0
    try:

        def events(k: int) -> Iterator[tuple[int, int, int]]:
            for i, t in enumerate(streams[k].t_ns):
                yield int(t), k, i

        for stamp, k, i in heapq.merge(*(events(k) for k in range(len(streams)))):
            payload = streams[k].payload(i)
            for out in outs:
                out.write(streams[k], payload, stamp, i)
            count += 1
    finally:
        for out in outs:
            out.writer.close()
    return count


# ---- message builders (work with both the ROS1 and the ROS2 typestore) ------------------------
def header(ts: Any, stamp_ns: int, frame_id: str, seq: int) -> object:
    Time = ts.types["builtin_interfaces/msg/Time"]
    Header = ts.types["std_msgs/msg/Header"]
    stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    if "seq" in Header.__dataclass_fields__:  # ROS1 headers carry a sequence number
        return Header(seq=seq, stamp=stamp, frame_id=frame_id)
    return Header(stamp=stamp, frame_id=frame_id)


def quaternion_from_yaw(yaw_rad: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by yaw about +z."""
    s, c = pm.sin_cos(yaw_rad / 2)
    return 0.0, 0.0, float(s), float(c)


def _quat(ts: Any, yaw: float) -> object:
    x, y, z, w = quaternion_from_yaw(yaw)
    return ts.types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _vec3(ts: Any, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> object:
    return ts.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def encode_jpeg(rgb: NDArray[np.uint8], quality: int = 90) -> bytes:
    """JPEG bytes of an RGB frame (libjpeg through OpenCV; deterministic for the same pixels)."""
    ok, buf = cv2.imencode(
        ".jpg",
        cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR),
        [cv2.IMWRITE_JPEG_QUALITY, quality],
    )
    if not ok:
        raise ValueError("JPEG encoding failed")
    return buf.tobytes()


def compressed_image_stream(
    topic: str,
    log: SensorLog,
    frame_id: str,
    *,
    quality: int = 90,
    post: Callable[[NDArray[np.uint8]], NDArray[np.uint8]] | None = None,
) -> Stream:
    def payload(i: int) -> NDArray[np.uint8]:
        img = log.images[i]
        return np.frombuffer(encode_jpeg(post(img) if post else img, quality), np.uint8)

    def build(ts: Any, data: NDArray[np.uint8], stamp: int, seq: int) -> object:
        return ts.types["sensor_msgs/msg/CompressedImage"](
            header=header(ts, stamp, frame_id, seq), format=JPEG_FORMAT, data=data
        )

    return Stream(topic, "sensor_msgs/msg/CompressedImage", log.image_t_ns, payload, build)


def raw_image_stream(topic: str, log: SensorLog, frame_id: str) -> Stream:
    """``sensor_msgs/msg/Image`` with ``bgr8`` pixels (channels swapped from the log's RGB)."""

    def payload(i: int) -> NDArray[np.uint8]:
        return np.ascontiguousarray(log.images[i][:, :, ::-1])

    def build(ts: Any, bgr: NDArray[np.uint8], stamp: int, seq: int) -> object:
        h, w = bgr.shape[:2]
        return ts.types["sensor_msgs/msg/Image"](
            header=header(ts, stamp, frame_id, seq),
            height=h,
            width=w,
            encoding="bgr8",
            is_bigendian=0,
            step=w * 3,
            data=bgr.reshape(-1),
        )

    return Stream(topic, "sensor_msgs/msg/Image", log.image_t_ns, payload, build)


def _velocities(log: SensorLog) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Forward speed (m/s) and turn rate (rad/s) per odometry sample, by finite differences."""
    t = log.odom_t_ns.astype(np.float64) / 1e9
    if len(t) < 2:
        return np.zeros(len(t)), np.zeros(len(t))
    dt = np.maximum(np.gradient(t), 1e-6)
    vx_w = np.gradient(log.odom_xy_m[:, 0]) / dt
    vy_w = np.gradient(log.odom_xy_m[:, 1]) / dt
    yaw = log.odom_yaw_rad
    dyaw = np.gradient(np.unwrap(yaw)) / dt
    s, c = pm.sin_cos(yaw)
    return vx_w * c + vy_w * s, dyaw


def odometry_stream(
    topic: str, log: SensorLog, frame_id: str = "odom", child_frame_id: str = "base_link"
) -> Stream:
    """``nav_msgs/msg/Odometry``: pose from the log (quaternion from ``odom_yaw_rad``), twist from
    finite differences."""
    v, w = _velocities(log)

    def build(ts: Any, i: int, stamp: int, seq: int) -> object:
        T = ts.types
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](
                x=float(log.odom_xy_m[i, 0]), y=float(log.odom_xy_m[i, 1]), z=0.0
            ),
            orientation=_quat(ts, float(log.odom_yaw_rad[i])),
        )
        twist = T["geometry_msgs/msg/Twist"](linear=_vec3(ts, float(v[i])), angular=_vec3(ts, z=float(w[i])))
        cov = np.zeros(36, np.float64)
        return T["nav_msgs/msg/Odometry"](
            header=header(ts, stamp, frame_id, seq),
            child_frame_id=child_frame_id,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=cov),
        )

    return Stream(topic, "nav_msgs/msg/Odometry", log.odom_t_ns, lambda i: i, build)


def ticks(start_ns: int, end_ns: int, hz: float) -> NDArray[np.int64]:
    """Regular stamps from start to end (inclusive start) at ``hz``."""
    n = max(1, int((end_ns - start_ns) / 1e9 * hz) + 1)
    return start_ns + np.round(np.arange(n) * (1e9 / hz)).astype(np.int64)


def _interp_yaw(log: SensorLog, t_ns: NDArray[np.int64]) -> NDArray[np.float64]:
    return np.interp(t_ns.astype(np.float64), log.odom_t_ns.astype(np.float64), np.unwrap(log.odom_yaw_rad))


def imu_stream(topic: str, log: SensorLog, t_ns: NDArray[np.int64], frame_id: str = "imu") -> Stream:
    """``sensor_msgs/msg/Imu`` with orientation and turn rate interpolated from the odometry."""
    yaw = _interp_yaw(log, t_ns)
    rate = (
        np.gradient(yaw) / np.maximum(np.gradient(t_ns.astype(np.float64) / 1e9), 1e-6)
        if len(t_ns) > 1
        else np.zeros(len(t_ns))
    )
    cov = np.zeros(9, np.float64)

    def build(ts: Any, i: int, stamp: int, seq: int) -> object:
        return ts.types["sensor_msgs/msg/Imu"](
            header=header(ts, stamp, frame_id, seq),
            orientation=_quat(ts, float(yaw[i])),
            orientation_covariance=cov,
            angular_velocity=_vec3(ts, z=float(rate[i])),
            angular_velocity_covariance=cov,
            linear_acceleration=_vec3(ts, z=9.81),
            linear_acceleration_covariance=cov,
        )

    return Stream(topic, "sensor_msgs/msg/Imu", t_ns, lambda i: i, build)


def laser_scan_stream(
    topic: str, t_ns: NDArray[np.int64], seed: int, frame_id: str = "laser", n_beams: int = 270
) -> Stream:
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.5, 12.0, (len(t_ns), n_beams)).astype(np.float32)
    empty = np.zeros(0, np.float32)

    def build(ts: Any, i: int, stamp: int, seq: int) -> object:
        return ts.types["sensor_msgs/msg/LaserScan"](
            header=header(ts, stamp, frame_id, seq),
            angle_min=-2.35,
            angle_max=2.35,
            angle_increment=4.7 / n_beams,
            time_increment=0.0,
            scan_time=0.1,
            range_min=0.1,
            range_max=30.0,
            ranges=ranges[i],
            intensities=empty,
        )

    return Stream(topic, "sensor_msgs/msg/LaserScan", t_ns, lambda i: i, build)


def tf_stream(
    topic: str, log: SensorLog, t_ns: NDArray[np.int64], parent: str = "odom", child: str = "base_link"
) -> Stream:
    """``tf2_msgs/msg/TFMessage`` odom -> base_link (a type Noetic's standard store lacks)."""
    x = np.interp(t_ns.astype(np.float64), log.odom_t_ns.astype(np.float64), log.odom_xy_m[:, 0])
    y = np.interp(t_ns.astype(np.float64), log.odom_t_ns.astype(np.float64), log.odom_xy_m[:, 1])
    yaw = _interp_yaw(log, t_ns)

    def build(ts: Any, i: int, stamp: int, seq: int) -> object:
        T = ts.types
        tr = T["geometry_msgs/msg/TransformStamped"](
            header=header(ts, stamp, parent, seq),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=_vec3(ts, float(x[i]), float(y[i])), rotation=_quat(ts, float(yaw[i]))
            ),
        )
        return T["tf2_msgs/msg/TFMessage"](transforms=[tr])

    return Stream(topic, "tf2_msgs/msg/TFMessage", t_ns, lambda i: i, build)


def point_cloud_stream(
    topic: str, t_ns: NDArray[np.int64], seed: int, frame_id: str = "velodyne", n_points: int = 64
) -> Stream:
    """A tiny ``sensor_msgs/msg/PointCloud2`` (x, y, z float32) standing in for the lidar."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-10, 10, (len(t_ns), n_points, 3)).astype(np.float32)

    def build(ts: Any, i: int, stamp: int, seq: int) -> object:
        T = ts.types
        fields = [
            T["sensor_msgs/msg/PointField"](name=n, offset=4 * k, datatype=7, count=1)
            for k, n in enumerate("xyz")
        ]
        return T["sensor_msgs/msg/PointCloud2"](
            header=header(ts, stamp, frame_id, seq),
            height=1,
            width=n_points,
            fields=fields,
            is_bigendian=False,
            point_step=12,
            row_step=12 * n_points,
            data=pts[i].reshape(-1).view(np.uint8),
            is_dense=True,
        )

    return Stream(topic, "sensor_msgs/msg/PointCloud2", t_ns, lambda i: i, build)


def twist_stream(topic: str, log: SensorLog, t_ns: NDArray[np.int64]) -> Stream:
    """``geometry_msgs/msg/Twist`` commands (no header), following the odometry's motion."""
    v, w = _velocities(log)
    tt = t_ns.astype(np.float64)
    to = log.odom_t_ns.astype(np.float64)
    vi, wi = np.interp(tt, to, v), np.interp(tt, to, w)

    def build(ts: Any, i: int, stamp: int, seq: int) -> object:
        return ts.types["geometry_msgs/msg/Twist"](
            linear=_vec3(ts, float(vi[i])), angular=_vec3(ts, z=float(wi[i]))
        )

    return Stream(topic, "geometry_msgs/msg/Twist", t_ns, lambda i: i, build)


def log_span_ns(log: SensorLog) -> tuple[int, int]:
    """First and last stamp over camera and odometry."""
    starts = [int(a[0]) for a in (log.image_t_ns, log.odom_t_ns) if len(a)]
    ends = [int(a[-1]) for a in (log.image_t_ns, log.odom_t_ns) if len(a)]
    if not starts:
        raise ValueError("empty SensorLog")
    return min(starts), max(ends)
