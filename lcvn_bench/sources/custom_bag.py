"""Bag recordings of any robot: one image topic, one pose topic, a heading offset, a mean step.

The three bag sources (SCAND, HuRoN, TartanDrive) are presets of ``BagPreset``; a user's robot is
one more preset loaded from a small TOML or JSON file (``sources.bag_config``, format in
docs/ingestion.md). ``read_bag_samples`` does the work for all of them: sample times (grid or
reference rule) on the message index, latest-before image and pose, then decode only the frames
that a trajectory can keep.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lcvn_bench.errors import ConfigError, SourceError
from lcvn_bench.geometry import yaw_from_quaternion
from lcvn_bench.sources.bagread import bag_error, is_ros2_dir, open_bag, pick_topic, topic_table
from lcvn_bench.sources.base import Samples
from lcvn_bench.streams.config import IngestConfig
from lcvn_bench.streams.frames import FrameError, FrameSpec, process_compressed, process_raw
from lcvn_bench.streams.sampling import reference_samples, stream_latest_before
from lcvn_bench.streams.stamps import checked_step_reasons, skewed_samples

IMAGE_TYPES = ("sensor_msgs/msg/CompressedImage", "sensor_msgs/msg/Image")
POSE_TYPES = {
    "nav_msgs/msg/Odometry": "odometry",
    "geometry_msgs/msg/PoseStamped": "pose_stamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped": "pose_cov_stamped",
    "geometry_msgs/msg/TransformStamped": "transform_stamped",
    "tf2_msgs/msg/TFMessage": "tf",
}


@dataclass(frozen=True)
class BagPreset:
    """Everything that differs between bag sources."""

    name: str  # source name stored with each trajectory
    image_topics: tuple[str, ...]  # candidates, first with messages wins
    pose_topics: tuple[str, ...]
    yaw_offset_rad: float = 0.0
    mean_step_m: float = 1.0
    max_speed_mps: float = 0.0  # 0: the built-in source's own (specs.py), else 10x the mean speed
    # trajectory id prefix; None = the bag's parent folder name (reference: "<parent>_<stem>_<i>")
    id_prefix: str | None = None
    parent_frame: str = ""  # for /tf poses: the fixed frame (e.g. "odom")
    child_frame: str = ""  # for /tf poses: the robot frame (e.g. "base_link")
    geometry: str = "crop"  # per-source default image geometry ("crop" / "squeeze")
    extra: dict[str, str] = field(default_factory=dict)

    def id_base(self, path: Path) -> str:
        stem = path.name if is_ros2_dir(path) else path.stem
        prefix = self.id_prefix if self.id_prefix is not None else Path(os.path.abspath(path)).parent.name
        return f"{prefix}_{stem}" if prefix else stem


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _strip(frame: str) -> str:
    return frame.strip().lstrip("/")


#: A pose as read: x, y, the orientation quaternion (x, y, z, w) and the header stamp (ns).
PoseParts = tuple[float, float, tuple[float, float, float, float], int]
_NO_POSE: PoseParts = (math.nan, math.nan, (math.nan,) * 4, 0)


def pose_of(msg: Any, kind: str, preset: BagPreset) -> tuple[float, float, float, int] | None:
    """(x, y, yaw from quaternion, header stamp ns) of a pose message; None if a /tf message does not
    hold the configured parent -> child transform."""
    got = pose_parts(msg, kind, preset)
    if got is None:
        return None
    x, y, q, st = got
    return x, y, float(yaw_from_quaternion(*q)), st


def pose_parts(msg: Any, kind: str, preset: BagPreset) -> PoseParts | None:
    """``pose_of`` with the quaternion instead of the yaw: the reader turns the yaws of all its
    samples into angles in one vectorised call (the same numbers; per message it costs more than
    the rest of the pose)."""
    if kind == "odometry" or kind == "pose_cov_stamped":
        p, q, st = msg.pose.pose.position, msg.pose.pose.orientation, _stamp_ns(msg.header)
    elif kind == "pose_stamped":
        p, q, st = msg.pose.position, msg.pose.orientation, _stamp_ns(msg.header)
    elif kind == "transform_stamped":
        p, q, st = msg.transform.translation, msg.transform.rotation, _stamp_ns(msg.header)
    elif kind == "tf":
        for tr in msg.transforms:
            if _strip(tr.child_frame_id) == _strip(preset.child_frame) and (
                not preset.parent_frame or _strip(tr.header.frame_id) == _strip(preset.parent_frame)
            ):
                p, q, st = tr.transform.translation, tr.transform.rotation, _stamp_ns(tr.header)
                break
        else:
            return None
    else:  # pragma: no cover - kinds come from POSE_TYPES
        raise ValueError(kind)
    return float(p.x), float(p.y), (float(q.x), float(q.y), float(q.z), float(q.w)), st


def frame_spec(config: IngestConfig, geometry: str | None = None) -> FrameSpec:
    return FrameSpec(
        width=config.width,
        height=config.height,
        geometry=geometry or "crop",
        jpeg_quality=config.jpeg_quality,
        reduced_decode=config.reduced_decode,
    )


def _process_image(msg: Any, msgtype: str, spec: FrameSpec) -> bytes:
    if msgtype.endswith("CompressedImage"):
        return process_compressed(bytes(msg.data), spec)
    return process_raw(msg.encoding, int(msg.height), int(msg.width), int(msg.step), msg.data, spec)


def _deserialize(bag: Any, raw: bytes, msgtype: str) -> Any | None:
    """A message, or None when its bytes do not deserialise (one damaged message, not a bad bag)."""
    try:
        return bag.deserialize(raw, msgtype)
    except Exception as exc:  # rosbags raises AnyReaderError / SerdeError / struct errors here
        if isinstance(exc, (NameError, AttributeError, TypeError)):  # programming errors stay loud
            raise
        return None


def _image_header(bag: Any, ordinal: int, raw: bytes, msgtype: str) -> tuple[int, str, int]:
    """(ordinal, reason, header stamp) of one sampled camera message, its frame not decoded yet."""
    msg = _deserialize(bag, raw, msgtype)
    if msg is None:
        return ordinal, "corrupt_message", 0
    return ordinal, "", _stamp_ns(msg.header)


def _frame(bag: Any, raw: bytes, msgtype: str, spec: FrameSpec) -> tuple[bytes | None, str]:
    """(output JPEG or None, reason) of one camera message."""
    msg = _deserialize(bag, raw, msgtype)
    if msg is None:
        return None, "corrupt_message"
    try:
        return _process_image(msg, msgtype, spec), ""
    except FrameError:
        return None, "corrupt_jpeg"


def _pose_entry(bag: Any, raw: bytes, msgtype: str, kind: str, preset: BagPreset) -> PoseParts | None:
    msg = _deserialize(bag, raw, msgtype)
    return None if msg is None else pose_parts(msg, kind, preset)


def read_bag_samples(
    path: Path,
    preset: BagPreset,
    config: IngestConfig,
    geometry: str | None = None,
    select: FrameSelect | None = None,
) -> Samples:
    """Sample one bag: grid from the bag-wide start, latest-before image and pose per grid time.

    Two steps, so that only frames a trajectory can keep are read twice and decoded: (1) sampling
    on the message index, the sampled pose and camera messages deserialised (poses, header stamps,
    damaged messages), every check that needs no pixels; (2) ``select`` (None: every usable
    sample) names the samples whose frames are decoded; the others keep ``frames[k] = None``.
    """
    path = Path(path)
    spec = frame_spec(config, geometry or preset.geometry)
    max_stale_ns = round(config.max_stale_s * 1e9)
    with open_bag(path) as bag:
        topics = topic_table(bag)
        img = pick_topic(bag, preset.image_topics)
        pose = pick_topic(bag, preset.pose_topics)
        missing = [
            f"image topic ({', '.join(preset.image_topics)})" if img is None else "",
            f"pose topic ({', '.join(preset.pose_topics)})" if pose is None else "",
        ]
        if img is None or pose is None:
            have = ", ".join(f"{t} [{n}]" for t, (_, n) in sorted(topics.items()))
            raise SourceError(
                f"{path}: missing topic: no messages on any {' or '.join(m for m in missing if m)}",
                hint=f"topics in the bag: {have or 'none'}; for another robot use --config",
            )
        img_topic, img_conns = img
        pose_topic, pose_conns = pose
        img_type, pose_type = img_conns[0].msgtype, pose_conns[0].msgtype
        if img_type not in IMAGE_TYPES:
            raise SourceError(
                f"{path}: image topic {img_topic} has type {img_type}, expected one of {IMAGE_TYPES}"
            )
        kind = POSE_TYPES.get(pose_type)
        if kind is None:
            raise SourceError(
                f"{path}: pose topic {pose_topic} has type {pose_type}",
                hint=f"supported: {', '.join(POSE_TYPES)}",
            )
        bag.prepare([*img_conns, *pose_conns])
        if kind == "tf" and not preset.child_frame:
            raise ConfigError(
                f"{path}: pose topic {pose_topic} is tf2_msgs/TFMessage: set child_frame (and parent_frame)",
                hint=f"transforms on {pose_topic}: {tf_pairs(bag, pose_conns) or 'none'}",
            )
        img_ids = {id(c) for c in img_conns}
        tf_hits = [0]

        def events() -> Any:
            # handles, not bytes: a ROS1 bag reads a message only when it is sampled
            for conn, t_ns, handle in bag.index([*img_conns, *pose_conns]):
                if id(conn) in img_ids:
                    yield 0, t_ns, handle
                elif kind == "tf":  # /tf carries many frames: only messages with our transform count
                    tf_msg = _deserialize(bag, bag.raw(handle), pose_type)
                    got = None if tf_msg is None else pose_parts(tf_msg, kind, preset)
                    if got is not None:
                        tf_hits[0] += 1
                        yield 1, t_ns, got
                else:
                    yield 1, t_ns, handle

        sampler = reference_samples if config.sampling == "reference" else stream_latest_before
        t_list: list[int] = []
        xy: list[tuple[float, float]] = []
        reasons: list[str] = []
        img_ord: list[int] = []
        pose_ord: list[int] = []
        img_stamp: list[int] = []
        pose_stamp: list[int] = []
        img_rec: list[int] = []
        pose_rec: list[int] = []
        cache_img: tuple[int, str, int] = (-1, "", 0)
        cache_pose: tuple[int, PoseParts | None] = (-1, None)
        quats: list[tuple[float, float, float, float]] = []
        img_reasons: list[str] = []  # the camera message's own (lowest precedence, set below)
        img_handles: dict[int, Any] = {}  # sampled camera message -> its handle (indexed bags)
        try:
            for _, t_k, (li, lp) in sampler(events(), bag.start_time, config.period_ns, 2):
                if li is None or lp is None:
                    continue  # before the first message of one stream: no sample (as the reference)
                if cache_img[0] != li.ordinal:
                    cache_img = _image_header(bag, li.ordinal, bag.raw(li.payload), img_type)
                    img_handles[li.ordinal] = li.payload if bag.indexed else None
                if cache_pose[0] != lp.ordinal:
                    cache_pose = (
                        lp.ordinal,
                        lp.payload
                        if kind == "tf"
                        else _pose_entry(bag, bag.raw(lp.payload), pose_type, kind, preset),
                    )
                p = cache_pose[1]
                if p is None:  # the pose message does not deserialise
                    p = _NO_POSE
                reason = ""  # nan_pose and the camera message's reason once the yaws are known
                if t_k - li.t_ns > max_stale_ns or t_k - lp.t_ns > max_stale_ns:
                    reason = "time_gap"
                elif cache_pose[1] is None:
                    reason = "corrupt_message"
                t_list.append(t_k)
                xy.append((p[0], p[1]))
                quats.append(p[2])
                reasons.append(reason)
                img_reasons.append(cache_img[1])
                img_ord.append(li.ordinal)
                pose_ord.append(lp.ordinal)
                img_stamp.append(cache_img[2])
                pose_stamp.append(p[3])
                img_rec.append(li.t_ns)
                pose_rec.append(lp.t_ns)
        except SourceError:
            raise
        except Exception as exc:  # rosbags / lz4 / struct errors while reading chunks
            if isinstance(exc, (AssertionError, NameError, TypeError)):
                raise
            raise bag_error(path, exc) from None
        if kind == "tf" and not tf_hits[0]:
            raise ConfigError(
                f"{path}: no transform {preset.parent_frame or '*'} -> {preset.child_frame} on {pose_topic}",
                hint=f"transforms on {pose_topic}: {tf_pairs(bag, pose_conns) or 'none'}"
                + _static_note(bag, preset),
            )
        yaw = yaw_from_quaternion(*np.asarray(quats, dtype=np.float64).reshape(-1, 4).T)
        for k, r in enumerate(reasons):
            if not r:
                finite = math.isfinite(xy[k][0]) and math.isfinite(xy[k][1]) and math.isfinite(yaw[k])
                reasons[k] = img_reasons[k] if finite else "nan_pose"
        io = np.asarray(img_ord, dtype=np.int64)
        step_reasons, findings = _stamp_checks(
            config,
            reasons,
            ("image", img_topic, io, img_stamp, img_rec),
            ("pose", pose_topic, np.asarray(pose_ord, dtype=np.int64), pose_stamp, pose_rec),
        )
        samples = Samples(
            t_ns=np.asarray(t_list, dtype=np.int64),
            xy_m=np.asarray(xy, dtype=np.float64).reshape(-1, 2),
            yaw_rad=np.asarray(yaw, dtype=np.float64),
            frames=[None] * len(t_list),
            frame_reasons=reasons,
            image_ordinal=io,
            step_reasons=step_reasons,
            width=spec.width,
            height=spec.height,
            info={
                "image_topic": img_topic,
                "pose_topic": pose_topic,
                "image_type": img_type,
                "pose_type": pose_type,
            },
            findings=findings,
        )
        try:
            _decode_selected(bag, samples, img_conns, img_handles, img_type, spec, select)
        except Exception as exc:  # rosbags / lz4 / struct errors while reading chunks
            if isinstance(exc, (AssertionError, NameError, TypeError)):
                raise
            raise bag_error(path, exc) from None
    return samples


#: Which samples' frames to decode, given the samples with every reason known but the frames'
#: own (``lcvn_bench.ingest.pipeline.frames_in_runs``); None decodes every usable sample.
FrameSelect = Callable[[Samples], Iterable[int]]


def _decode_selected(
    bag: Any,
    samples: Samples,
    img_conns: list[Any],
    handles: dict[int, Any],
    img_type: str,
    spec: FrameSpec,
    select: FrameSelect | None,
) -> None:
    """Decode the frames of the selected usable samples into ``samples`` (once per camera
    message); a frame that does not decode marks its samples corrupt_jpeg."""
    chosen = range(len(samples.t_ns)) if select is None else select(samples)
    wanted = sorted({k for k in chosen if not samples.frame_reasons[k]})
    by_ordinal: dict[int, list[int]] = {}
    for k in wanted:
        by_ordinal.setdefault(int(samples.image_ordinal[k]), []).append(k)
    for ordinal, raw in bag.read_ordinals(img_conns, {o: handles[o] for o in by_ordinal}):
        jpeg, reason = _frame(bag, raw, img_type, spec)
        for k in by_ordinal.pop(ordinal):
            samples.frames[k] = jpeg
            samples.frame_reasons[k] = reason
    if by_ordinal:  # pragma: no cover - the second pass found fewer camera messages than the first
        raise SourceError(f"camera messages {sorted(by_ordinal)[:3]} vanished between two reads")


def _stamp_checks(
    config: IngestConfig,
    reasons: list[str],
    *streams: tuple[str, str, NDArray[np.int64], list[int], list[int]],
) -> tuple[list[str], list[str]]:
    """(step reasons from the header stamps, report lines) of the sampled image and pose messages;
    samples whose message was recorded far off its own stamp are marked clock_skew in ``reasons``."""
    (_, img_topic, io, img_stamp, img_rec), (_, pose_topic, po, pose_stamp, pose_rec) = streams
    steps_img, note_img = checked_step_reasons(
        config.stamps, "image", img_topic, io, np.asarray(img_stamp, np.int64), np.asarray(img_rec, np.int64)
    )
    steps_pose, note_pose = checked_step_reasons(
        config.stamps,
        "pose",
        pose_topic,
        po,
        np.asarray(pose_stamp, np.int64),
        np.asarray(pose_rec, np.int64),
    )
    step_reasons = [a or b for a, b in zip(steps_pose, steps_img, strict=True)]
    # the two clocks of each message must agree: a block recorded seconds early is sampled too soon
    tolerance = round(config.max_clock_skew_s * 1e9)
    skew_notes = []
    for role, topic, ords, stamp, rec in (
        ("pose", pose_topic, po, pose_stamp, pose_rec),
        ("image", img_topic, io, img_stamp, img_rec),
    ):
        skewed, note = skewed_samples(
            config.stamps,
            role,
            topic,
            ords,
            np.asarray(stamp, np.int64),
            np.asarray(rec, np.int64),
            tolerance,
        )
        for k in np.flatnonzero(skewed):
            if not reasons[k]:
                reasons[k] = "clock_skew"
        if note:
            skew_notes.append(note)
    return step_reasons, [n for n in (note_pose, note_img, *skew_notes) if n]


def tf_pairs(bag: Any, conns: list[Any], limit: int = 200) -> str:
    """'parent -> child' pairs seen in the first ``limit`` messages of TF connections."""
    pairs: dict[str, None] = {}
    for n, (_, _, raw) in enumerate(bag.messages(conns)):
        if n >= limit:
            break
        msg = _deserialize(bag, raw, conns[0].msgtype)
        for tr in getattr(msg, "transforms", []) if msg is not None else []:
            pairs[f"{_strip(tr.header.frame_id)} -> {_strip(tr.child_frame_id)}"] = None
    return ", ".join(sorted(pairs))


def _static_note(bag: Any, preset: BagPreset) -> str:
    static = [c for c in bag.connections if c.topic.strip("/") == "tf_static"]
    if not static:
        return ""
    bag.prepare(static)
    found = tf_pairs(bag, static)
    if f"-> {_strip(preset.child_frame)}" in found:
        return (
            f"; {preset.child_frame} is only on /tf_static (a fixed transform, not a moving pose): "
            "choose the robot frame the odometry moves"
        )
    return f"; on /tf_static: {found or 'none'}"
