"""Reference mode matches visualnav-transformer frame for frame; header stamps: record | header | auto.

The oracles below transcribe the reference's own loops (train/vint_train/process_data/
process_data_utils.py: ``get_images_and_odom``'s sampling loop and ``filter_backwards``) line by
line, on plain lists, independently of the package's implementation.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_sources_logs import make_log

from lcvn_bench.ingest.filters import motion_step_reasons, segment
from lcvn_bench.ingest.pipeline import ingest_recording
from lcvn_bench.rawformats.ros import compressed_image_stream, odometry_stream, targets, write_bag
from lcvn_bench.streams.config import IngestConfig
from lcvn_bench.streams.sampling import reference_samples

REFERENCE_MODE = IngestConfig(sampling="reference", keep_last_frame=False, min_steps=0, stamps="record")


def oracle_sampling(messages, start_ns, rate):
    """get_images_and_odom: (topic 0 = image, 1 = odom, t) -> sampled (image idx, odom idx, t)."""

    def to_sec(ns):  # rospy.Time.to_sec()
        return float(ns // 10**9) + float(ns % 10**9) / 1e9

    currtime = to_sec(start_ns)
    curr_im = curr_od = None
    out = []
    counts = [0, 0]
    for topic, t in messages:
        if topic == 0:
            curr_im = counts[0]
        else:
            curr_od = counts[1]
        counts[topic] += 1
        if (to_sec(t) - currtime) >= 1.0 / rate:  # noqa: SIM102  (the reference's shape)
            if curr_im is not None and curr_od is not None:
                out.append((curr_im, curr_od, t))
                currtime = to_sec(t)
    return out


def oracle_filter_backwards(pos, yaws):
    """filter_backwards: the kept frame indices of each cut trajectory."""

    def is_backwards(p1, y1, p2, eps=1e-5):
        dx, dy = p2 - p1
        return dx * np.cos(y1) + dy * np.sin(y1) < eps

    cut, start, cur = [], True, []
    for i in range(1, len(pos)):
        if not is_backwards(pos[i - 1], yaws[i - 1], pos[i]):
            if start:
                cur = [i - 1]
                start = False
            elif i == len(pos) - 1:
                cut.append(cur)
            else:
                cur.append(i - 1)
        elif not start:
            cut.append(cur)
            start = True
    return cut


def test_reference_sampling_rule_matches_the_reference_loop():
    rng = np.random.default_rng(5)
    for _ in range(20):
        cam = np.cumsum(rng.integers(20, 120, 200)) * 1_000_000 + 10**18
        odo = np.cumsum(rng.integers(5, 40, 600)) * 1_000_000 + 10**18 + rng.integers(0, 10**8)
        msgs = sorted([(0, int(t)) for t in cam] + [(1, int(t)) for t in odo], key=lambda m: m[1])
        start = min(cam[0], odo[0]) - int(rng.integers(0, 10**9))
        want = oracle_sampling(msgs, start, 4.0)
        got = [
            (li.ordinal, lp.ordinal, t)
            for _, t, (li, lp) in reference_samples(((s, t, None) for s, t in msgs), start, 250_000_000, 2)
        ]
        assert got == want


def test_reference_filter_matches_filter_backwards_including_the_end():
    rng = np.random.default_rng(7)
    for n in [2, 3, 4, 5, 8, 30] * 20:
        yaw = rng.uniform(-np.pi, np.pi, n)
        sign = rng.choice([1.0, -1.0, 0.0], size=n, p=[0.7, 0.2, 0.1])
        step = 0.3 * sign[:, None] * np.c_[np.cos(yaw), np.sin(yaw)]
        xy = np.cumsum(np.r_[np.zeros((1, 2)), step[:-1]], axis=0)
        want = oracle_filter_backwards(xy, yaw)
        motion = motion_step_reasons(xy, yaw, min_forward_m=1e-5, stationary_m=1e-3)
        seg = segment([""] * n, motion, min_steps=0, keep_last_frame=False)
        assert [list(range(a, b)) for a, b in seg.segments] == want, (sign, seg.segments, want)
        kept = sum(b - a for a, b in seg.segments)
        assert kept + sum(seg.dropped_frames.values()) == n


def _bag(path, log, *, pose_stamp=None):
    odom = odometry_stream("/odom", log)
    if pose_stamp is not None:
        build = odom.build
        odom = replace(odom, build=lambda ts, p, stamp, seq: build(ts, p, pose_stamp(stamp), seq))
    write_bag(targets(path, None), [compressed_image_stream("/image_raw/compressed", log, "camera"), odom])
    return path


def test_reference_mode_matches_the_reference_frame_for_frame(tmp_path):
    from rosbags.highlevel import AnyReader

    from lcvn_bench.geometry import yaw_from_quaternion

    log = make_log(duration_s=40, cam_hz=15, odom_hz=50)
    bag = _bag(tmp_path / "random_mdps" / "r.bag", log)
    trajs, rep = ingest_recording(bag, "scand", REFERENCE_MODE)
    # the reference, on the same bag: sample, then cut
    with AnyReader([bag]) as r:
        conns = [c for c in r.connections if c.topic in ("/image_raw/compressed", "/odom")]
        msgs, odoms = [], []
        for c, t, raw in r.messages(connections=conns):
            is_odom = c.topic == "/odom"
            msgs.append((int(is_odom), t))
            if is_odom:
                m = r.deserialize(raw, c.msgtype)
                q = m.pose.pose.orientation
                odoms.append(
                    (m.pose.pose.position.x, m.pose.pose.position.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))
                )
        sampled = oracle_sampling(msgs, r.start_time, 4.0)
    assert rep.samples == len(sampled)
    pos = np.array([odoms[o][:2] for _, o, _ in sampled])
    yaw = np.array([odoms[o][2] for _, o, _ in sampled])
    cuts = oracle_filter_backwards(pos, yaw)
    assert len(trajs) == len(cuts) and len(cuts) >= 2  # the demo route reverses: several cuts
    times = np.array([t for _, _, t in sampled])
    for traj, idx in zip(trajs, cuts, strict=True):
        np.testing.assert_array_equal(traj.t_ns, times[idx])
        np.testing.assert_array_equal(traj.xy_m, pos[idx])
        np.testing.assert_allclose(traj.yaw_rad, yaw[idx], atol=1e-12)
    # the grid rule (default) takes more samples a minute: steps exactly 1/rate
    _, rep_grid = ingest_recording(bag, "scand", replace(REFERENCE_MODE, sampling="grid"))
    assert rep_grid.samples > rep.samples


# --- header stamps ------------------------------------------------------------------------------


def _spot_with_stamps(tmp_path, name, pose_stamp):
    return _bag(tmp_path / "random_mdps" / f"{name}.bag", make_log(duration_s=20), pose_stamp=pose_stamp)


def test_frozen_pose_stamps_ingest_on_record_time_and_are_reported(tmp_path):
    frozen = 1_600_000_000 * 10**9
    bag = _spot_with_stamps(tmp_path, "frozen", lambda s: frozen)
    trajs, rep = ingest_recording(bag, "scand")  # stamps = "auto"
    good, _ = ingest_recording(_spot_with_stamps(tmp_path, "good", lambda s: s), "scand")
    assert len(trajs) == len(good) >= 1 and sum(map(len, trajs)) == sum(map(len, good))
    assert "frozen_stamp" not in rep.cut_steps
    note = next(n for n in rep.notes if "/odom" in n)
    assert "frozen (one value" in note and "record time used" in note
    # "header": the strict check, which loses the recording, says so too
    trajs_h, rep_h = ingest_recording(bag, "scand", IngestConfig(stamps="header"))
    assert trajs_h == [] and rep_h.cut_steps.get("frozen_stamp", 0) > 0
    assert any("checked anyway" in n for n in rep_h.notes)
    # "record": stamps ignored, nothing reported
    trajs_r, rep_r = ingest_recording(bag, "scand", IngestConfig(stamps="record"))
    assert len(trajs_r) == len(trajs) and not rep_r.notes


def test_far_off_stamps_are_reported_and_do_not_cut(tmp_path):
    days_300 = 300 * 86400 * 10**9
    trajs, rep = ingest_recording(_spot_with_stamps(tmp_path, "far", lambda s: s - days_300), "scand")
    good, _ = ingest_recording(_spot_with_stamps(tmp_path, "good", lambda s: s), "scand")
    assert sum(map(len, trajs)) == sum(map(len, good))
    assert any("far from record time" in n and "300.0 days" in n for n in rep.notes)


def test_a_single_repeated_stamp_on_a_healthy_topic_still_cuts_in_auto(tmp_path):
    log = make_log(duration_s=20)
    glitch = int(log.odom_t_ns[500])
    bag = _spot_with_stamps(
        tmp_path, "glitch", lambda s: glitch if glitch <= s <= glitch + 600_000_000 else s
    )
    _, rep = ingest_recording(bag, "scand")
    assert rep.cut_steps.get("frozen_stamp", 0) >= 1 and not rep.notes


def test_stamps_option_is_validated():
    from lcvn_bench.errors import ConfigError

    with pytest.raises(ConfigError, match="stamps"):
        IngestConfig(stamps="gps")
    with pytest.raises(ConfigError, match="sampling"):
        IngestConfig(sampling="nearest")
