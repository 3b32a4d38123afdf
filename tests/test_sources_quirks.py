"""Real-bag quirks, each in a small bag: what the ingester does with it."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from test_sources_logs import make_log

from lcvn_bench.errors import ConfigError
from lcvn_bench.ingest.pipeline import ingest_recording, ingest_tree
from lcvn_bench.rawformats.ros import (
    Stream,
    compressed_image_stream,
    header,
    odometry_stream,
    targets,
    tf_stream,
    write_bag,
)
from lcvn_bench.sources import bagread
from lcvn_bench.sources.bag_config import load_custom_config
from lcvn_bench.streams.config import IngestConfig


def _spot(path, log, *, img=None, odom=None, extra=(), ros2=None):
    streams = [
        img or compressed_image_stream("/image_raw/compressed", log, "camera"),
        odom or odometry_stream("/odom", log),
        *extra,
    ]
    write_bag(targets(path, ros2), streams)
    return path


def test_corrupt_jpeg_in_bag_is_dropped_and_cuts(tmp_path):
    log = make_log(duration_s=8)
    s = compressed_image_stream("/image_raw/compressed", log, "camera")
    good = s.payload
    bad = set(range(30, 34))  # ~2.0-2.2 s
    s.payload = lambda i: good(i)[: len(good(i)) // 3] if i in bad else good(i)
    trajs, rep = ingest_recording(_spot(tmp_path / "random_mdps" / "c.bag", log, img=s), "scand")
    assert rep.dropped_frames.get("corrupt_jpeg", 0) >= 2
    assert len(trajs) == 2 and all(len(t) >= 4 for t in trajs)


def test_nan_pose_in_bag_is_dropped_and_cuts(tmp_path):
    log = make_log(duration_s=8, nan_odom=(3.0, 3.6))
    trajs, rep = ingest_recording(_spot(tmp_path / "random_mdps" / "n.bag", log), "scand")
    assert rep.dropped_frames.get("nan_pose", 0) >= 2
    assert len(trajs) == 2 and all(np.all(np.isfinite(t.xy_m)) for t in trajs)


def test_time_gap_in_camera_cuts(tmp_path):
    log = make_log(duration_s=9, cam_gap=(3.0, 5.0))
    trajs, rep = ingest_recording(_spot(tmp_path / "random_mdps" / "g.bag", log), "scand")
    # samples more than max_stale_s (0.5 s) after the last frame are gaps; the run is cut there
    assert 4 <= rep.dropped_frames.get("time_gap", 0) <= 7
    assert len(trajs) == 2
    assert trajs[0].t_ns[-1] < log.image_t_ns[0] + 3.5e9 < trajs[1].t_ns[0]
    # the frames before the gap are not duplicated across it
    _, rep_loose = ingest_recording(
        tmp_path / "random_mdps" / "g.bag", "scand", IngestConfig(max_stale_s=3.0)
    )
    assert rep_loose.dropped_frames.get("time_gap", 0) == 0 and rep_loose.duplicates >= 6


def _restamp(stream: Stream, fn) -> Stream:
    build = stream.build
    stream.build = lambda ts, payload, stamp, seq: build(ts, payload, fn(payload, stamp), seq)
    return stream


def test_frozen_and_nonmonotonic_header_stamps_cut(tmp_path):
    log = make_log(duration_s=10)
    frozen_at = int(log.odom_t_ns[100])  # odometry 100..139 (2.0-2.8 s) repeat one header stamp

    def stamps(i, stamp):
        if 100 <= i < 140:
            return frozen_at
        if 300 <= i < 320:  # 6.0-6.4 s: header stamps jump 5 s back
            return stamp - 5_000_000_000
        return stamp

    odom = _restamp(odometry_stream("/odom", log), stamps)
    trajs, rep = ingest_recording(_spot(tmp_path / "random_mdps" / "s.bag", log, odom=odom), "scand")
    assert rep.cut_steps.get("frozen_stamp", 0) >= 2
    # a 5 s jump of the header clock against record time: its samples dropped (clock_skew) or cut
    assert rep.cut_steps.get("nonmonotonic_stamp", 0) + rep.dropped_frames.get("clock_skew", 0) >= 1
    # sampling stays on record time: positions are still those of the latest-before message
    for t in trajs:
        idx = np.searchsorted(log.odom_t_ns, t.t_ns, side="right") - 1
        assert np.allclose(t.xy_m, log.odom_xy_m[idx])


def test_broken_custom_type_definition_does_not_stop_the_bag(tmp_path):
    """A distractor whose message definition does not match its hash: AnyReader refuses the whole
    bag's type store; the reader falls back to the needed connections only."""
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    log = make_log(duration_s=6)
    path = tmp_path / "random_mdps" / "t.bag"
    _spot(path, log)
    # re-write with an extra connection whose md5 is wrong
    from rosbags.rosbag1 import Reader

    ts = get_typestore(Stores.ROS1_NOETIC)
    out = tmp_path / "random_mdps" / "typed.bag"
    with Reader(path) as r, Writer(out) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in r.connections}
        vendor = w.add_connection(
            "racepak/rp_vendor", "vendor_msgs/msg/Blob", msgdef="float32 value\n", md5sum="0" * 32
        )
        for c, t, raw in r.messages():
            w.write(conns[c.id], t, raw)
        w.write(vendor, r.start_time, b"\0\0\0\0")
    from rosbags.highlevel import AnyReader, AnyReaderError

    with pytest.raises(AnyReaderError, match="hash mismatch"), AnyReader([out]):
        pass
    trajs, _ = ingest_recording(out, "scand")
    ref, _ = ingest_recording(path, "scand")
    assert len(trajs) == len(ref) >= 1
    for a, b in zip(trajs, ref, strict=True):
        assert np.array_equal(a.xy_m, b.xy_m) and a.frames_jpeg == b.frames_jpeg


def test_topics_without_leading_slash_match(tmp_path):
    log = make_log(duration_s=6)
    img = compressed_image_stream("image_raw/compressed", log, "camera")
    odom = odometry_stream("odom", log)
    trajs, rep = ingest_recording(
        _spot(tmp_path / "random_mdps" / "ns.bag", log, img=img, odom=odom), "scand"
    )
    assert trajs and rep.info["image_topic"] == "/image_raw/compressed"


def _pose_stamped_stream(topic, log):
    def build(ts, i, stamp, seq):
        T = ts.types
        q = (0.0, 0.0, math.sin(log.odom_yaw_rad[i] / 2), math.cos(log.odom_yaw_rad[i] / 2))
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](
                x=float(log.odom_xy_m[i, 0]), y=float(log.odom_xy_m[i, 1]), z=0.0
            ),
            orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
        )
        return T["geometry_msgs/msg/PoseStamped"](header=header(ts, stamp, "map", seq), pose=pose)

    return Stream(topic, "geometry_msgs/msg/PoseStamped", log.odom_t_ns, lambda i: i, build)


def test_custom_robot_toml_pose_stamped(tmp_path):
    log = make_log(duration_s=8, yaw_offset_rad=math.radians(-90))
    bags = tmp_path / "raw" / "site_a"
    streams = [
        compressed_image_stream("/front/image/compressed", log, "cam"),
        _pose_stamped_stream("/slam/pose", log),
    ]
    write_bag(targets(bags / "run_01.bag", None), streams)
    cfg = tmp_path / "robot.toml"
    cfg.write_text(
        '[source]\nname = "myrobot"\nimage_topic = "/front/image/compressed"\npose_topic = "/slam/pose"\n'
        'yaw_offset_deg = 90\nmean_step_m = 0.3\nid_prefix = "myrobot"\n\n'
        "[ingest]\nwidth = 320\nheight = 240\n"
    )
    preset, config = load_custom_config(cfg)
    assert preset is not None and config.width == 320
    report = ingest_tree(tmp_path / "raw", tmp_path / "store", config=config, custom=preset)
    (r,) = report.recordings
    assert r.source == "myrobot" and r.status == "written" and r.trajectories >= 1
    trajs, _ = ingest_recording(bags / "run_01.bag", "myrobot", config, custom=preset)
    assert trajs[0].traj_id == "myrobot_run_01_0" and trajs[0].step_scale_m == 0.3 and trajs[0].width == 320
    # the +90 degree offset undoes the -90 degree odometry: most steps forward
    assert r.cut_steps.get("backwards", 0) < 0.2 * r.samples


def test_custom_robot_json_tf(tmp_path):
    log = make_log(duration_s=8)
    t_tf = log.odom_t_ns[::2]
    streams = [
        compressed_image_stream("/cam/compressed", log, "cam"),
        tf_stream("/tf", log, t_tf, "odom", "base_link"),
        tf_stream("/tf_other", log, t_tf, "map", "odom"),
    ]
    write_bag(targets(tmp_path / "tfbot" / "a.bag", None), streams)
    cfg = tmp_path / "tf.json"
    cfg.write_text(
        json.dumps(
            {
                "source": {
                    "name": "tfbot",
                    "image_topic": "/cam/compressed",
                    "pose_topic": "/tf",
                    "parent_frame": "odom",
                    "child_frame": "base_link",
                    "mean_step_m": 0.25,
                }
            }
        )
    )
    preset, config = load_custom_config(cfg)
    trajs, rep = ingest_recording(tmp_path / "tfbot" / "a.bag", "tfbot", config, custom=preset)
    assert trajs and rep.info["pose_type"] == "tf2_msgs/msg/TFMessage"
    # /tf poses are linearly interpolated by the writer from the odometry: close to it
    for t in trajs:
        idx = np.searchsorted(log.odom_t_ns, t.t_ns, side="right") - 1
        assert np.allclose(t.xy_m, log.odom_xy_m[idx], atol=0.05)
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[source]\nname = "x"\nimage_topic = "/cam/compressed"\npose_topic = "/tf"\nmean_step_m = 0.2\n'
    )
    # found when the config is loaded, before any bag is opened
    with pytest.raises(ConfigError, match="needs child_frame"):
        load_custom_config(bad)
    # a frame the bag's /tf does not carry: the error names the transforms it has
    wrong = replace(preset, child_frame="base_footprint")
    with pytest.raises(ConfigError, match="odom -> base_link") as err:
        ingest_recording(tmp_path / "tfbot" / "a.bag", "tfbot", config, custom=wrong)
    assert "base_footprint" in str(err.value)


@pytest.mark.parametrize(
    "text, match",
    [
        ('[source]\nimage_topic = "/a"\npose_topic = "/b"\n', "mean_step_m"),
        ('[source]\npose_topic = "/b"\nmean_step_m = 1\n', "image_topic"),
        ('[source]\nimage_topic = "/a"\npose_topic = "/b"\nmean_step_m = 1\ncolour = 1\n', "unknown key"),
        ("[ingest]\nrate = 4\n", "unknown ingest option"),
        ("[robot]\n", "unknown top-level"),
        ("not toml = = =", "not valid TOML"),
    ],
)
def test_custom_config_errors_name_the_problem(tmp_path, text, match):
    p = tmp_path / "c.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_custom_config(p)


def test_only_sampled_frames_are_decoded(tmp_path, monkeypatch):
    log = make_log(duration_s=6, cam_hz=30)
    path = _spot(tmp_path / "random_mdps" / "d.bag", log)
    calls = []
    import lcvn_bench.sources.custom_bag as cb

    orig = cb.process_compressed
    monkeypatch.setattr(cb, "process_compressed", lambda data, spec: (calls.append(1), orig(data, spec))[1])
    _, rep = ingest_recording(path, "scand")
    assert len(calls) <= rep.samples < len(log.image_t_ns) / 5
    assert bagread.norm_topic("odom") == "/odom"


def test_zero_motion_recording_gives_no_trajectory_and_says_why(tmp_path):
    log = make_log(duration_s=5)
    log.odom_xy_m[:] = log.odom_xy_m[0]
    log.odom_yaw_rad[:] = 0.0
    trajs, rep = ingest_recording(_spot(tmp_path / "random_mdps" / "still.bag", log), "scand")
    assert trajs == [] and rep.notes == ["zero motion: the robot never moved, no trajectory"]
    assert rep.dropped_frames == {"stationary": rep.samples}


def test_undeserialisable_messages_are_dropped_not_fatal(tmp_path):
    from rosbags.rosbag1 import Reader, Writer
    from rosbags.typesys import Stores, get_typestore

    log = make_log(duration_s=8)
    good = _spot(tmp_path / "random_mdps" / "ok.bag", log)
    bad = tmp_path / "random_mdps" / "bad.bag"
    ts = get_typestore(Stores.ROS1_NOETIC)
    with Reader(good) as r, Writer(bad) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in r.connections}
        n = 0
        for c, t, raw in r.messages():
            if c.topic == "/odom":
                n += 1
                if 150 <= n < 170:  # 3.0-3.4 s: odometry bytes cut short
                    raw = raw[:20]
            w.write(conns[c.id], t, raw)
    trajs, rep = ingest_recording(bad, "scand")
    assert rep.dropped_frames.get("corrupt_message", 0) >= 1
    assert len(trajs) >= 2 and all(np.all(np.isfinite(t.xy_m)) for t in trajs)


@pytest.mark.parametrize("reference_mode", [False, True])
def test_frames_left_undecoded_change_no_trajectory(tmp_path, monkeypatch, reference_mode):
    """Only frames at the ends of usable steps are decoded; the trajectories are the ones that
    decoding every usable sample gives, damaged JPEGs inside and outside the kept runs included."""
    from lcvn_bench.ingest.pipeline import build_trajectories
    from lcvn_bench.sources.registry import get_reader

    log = make_log()  # the route reverses for a while: samples that no trajectory keeps
    s = compressed_image_stream("/image_raw/compressed", log, "camera")
    good = s.payload
    s.payload = lambda i: good(i)[: len(good(i)) // 3] if i % 17 == 5 else good(i)
    path = _spot(tmp_path / "random_mdps" / "r.bag", log, img=s)
    cfg = (
        IngestConfig(sampling="reference", keep_last_frame=False, min_steps=0, stamps="record")
        if reference_mode
        else IngestConfig()
    )
    import lcvn_bench.sources.custom_bag as cb

    calls = []
    orig = cb.process_compressed
    monkeypatch.setattr(cb, "process_compressed", lambda data, spec: (calls.append(1), orig(data, spec))[1])
    trajs, rep = ingest_recording(path, "scand", cfg)
    decoded = len(calls)
    reader = get_reader("scand")
    everything = reader.read(path, cfg)  # select=None: every usable sample's frame decoded
    usable = sum(1 for k, r in enumerate(everything.frame_reasons) if not r or r == "corrupt_jpeg")
    want, _ = build_trajectories(everything, reader, cfg, recording_id="x", id_base=reader.id_base(path))

    def key(ts):
        return [(t.traj_id, t.t_ns.tolist(), t.xy_m.tolist(), t.yaw_rad.tolist(), t.frames_jpeg) for t in ts]

    assert trajs and key(trajs) == key(want)
    assert rep.dropped_frames.get("corrupt_jpeg", 0) >= 1  # damaged frames inside the runs still cut
    assert decoded < usable  # the reversing part's frames were never decoded
