"""SCAND / HuRoN / TartanDrive bags written with the project's writers, read back by the ingester."""

from __future__ import annotations

import io
import math

import numpy as np
import pytest
from PIL import Image
from test_sources_logs import T0_NS, expected_pose_at, level_of, make_log

from lcvn_bench.errors import SourceError
from lcvn_bench.geometry import wrap
from lcvn_bench.ingest.pipeline import build_trajectories, ingest_recording
from lcvn_bench.rawformats.huron import write_huron_bag
from lcvn_bench.rawformats.scand import write_scand_bag
from lcvn_bench.rawformats.tartan_drive import write_tartan_drive_bag
from lcvn_bench.sources import bagread, tartan_drive
from lcvn_bench.sources._bagsource import BagSourceReader
from lcvn_bench.streams.config import IngestConfig


def _grey(jpeg: bytes) -> float:
    return float(np.asarray(Image.open(io.BytesIO(jpeg)).convert("L"))[40:80, 60:100].mean())


@pytest.fixture(scope="module")
def spot(tmp_path_factory):
    root = tmp_path_factory.mktemp("scand")
    log = make_log(cam_hz=15, odom_hz=50, size=(320, 180))
    bag = root / "random_mdps" / "A_Spot_Test.bag"
    write_scand_bag(
        bag,
        log,
        robot="spot",
        copies=[(root / "ros2" / "A_Spot_Test_db3", "sqlite3"), (root / "ros2" / "A_Spot_Test_mcap", "mcap")],
    )
    return root, bag, log


def test_spot_positions_yaw_frames_and_ids(spot):
    root, bag, log = spot
    trajs, rep = ingest_recording(bag, "scand", raw_root=root)
    assert rep.trajectories >= 2 and rep.frames > 60
    assert [t.traj_id for t in trajs] == [f"random_mdps_A_Spot_Test_{i}" for i in range(len(trajs))]
    assert all(t.recording_id == "random_mdps/A_Spot_Test.bag" for t in trajs)
    for t in trajs:
        xy, yaw = expected_pose_at(log, t.t_ns)
        assert np.allclose(t.xy_m, xy, atol=1e-9)
        assert np.allclose(wrap(t.yaw_rad - yaw), 0, atol=1e-9)
        assert np.all(np.diff(t.t_ns) == 250_000_000)
        assert t.step_scale_m == 0.38 and t.width == 160 and t.height == 120
        # the frame is the latest camera message at or before the sample time
        cam_idx = np.searchsorted(log.image_t_ns, t.t_ns, side="right") - 1
        got = [_grey(f) for f in t.frames_jpeg]
        assert np.allclose(got, [level_of(i) for i in cam_idx], atol=3)
    # the reverse and the stop are cut out
    assert rep.cut_steps.get("backwards", 0) > 0 and rep.cut_steps.get("stationary", 0) > 0
    # everything is accounted for: kept + dropped = sampled
    assert rep.frames + sum(rep.dropped_frames.values()) == rep.samples


def test_grid_starts_at_bag_wide_start(spot):
    _, bag, log = spot
    trajs, _ = ingest_recording(bag, "scand")
    start = min(int(log.image_t_ns[0]), int(log.odom_t_ns[0]))
    assert all((int(t.t_ns[0]) - start) % 250_000_000 == 0 for t in trajs)


def test_ros1_and_ros2_copies_identical(spot):
    root, bag, _ = spot
    ref, _ = ingest_recording(bag, "scand")
    for copy in ("A_Spot_Test_db3", "A_Spot_Test_mcap"):
        got, _ = ingest_recording(root / "ros2" / copy, "scand")
        assert len(got) == len(ref)
        for a, b in zip(ref, got, strict=True):
            assert np.array_equal(a.t_ns, b.t_ns)
            assert np.array_equal(a.xy_m, b.xy_m) and np.array_equal(a.yaw_rad, b.yaw_rad)
            assert a.frames_jpeg == b.frames_jpeg


def test_only_needed_connections_deserialised(spot, monkeypatch):
    _, bag, _ = spot
    seen: list[str] = []
    orig = bagread._Bag.deserialize

    def spy(self, raw, msgtype):
        seen.append(msgtype)
        return orig(self, raw, msgtype)

    monkeypatch.setattr(bagread._Bag, "deserialize", spy)
    _, rep = ingest_recording(bag, "scand")
    # /tf and /velodyne_points are never deserialised; poses once per sample at most, images once
    # per sample for their header stamps and once more for each frame that is decoded
    assert set(seen) == {"sensor_msgs/msg/CompressedImage", "nav_msgs/msg/Odometry"}
    assert seen.count("nav_msgs/msg/Odometry") <= rep.samples
    assert seen.count("sensor_msgs/msg/CompressedImage") <= 2 * rep.samples


def test_jackal_skips_empty_odom_and_distractor_before_camera(tmp_path):
    log = make_log(size=(320, 240))
    bag = tmp_path / "random_mdps" / "B_Jackal.bag"
    write_scand_bag(bag, log, robot="jackal")
    trajs, rep = ingest_recording(bag, "scand")
    assert rep.info["pose_topic"] == "/jackal_velocity_controller/odom"
    assert rep.info["image_topic"] == "/camera/rgb/image_raw/compressed"
    assert trajs and trajs[0].traj_id == "random_mdps_B_Jackal_0"
    # bag-wide start = the /scan distractor, 1.5 s before the camera: the grid is anchored there
    start = int(log.image_t_ns[0]) - 1_500_000_000
    assert all((int(t.t_ns[0]) - start) % 250_000_000 == 0 for t in trajs)
    # grid times before the camera's first frame yield no sample
    assert all(t.t_ns[0] >= log.image_t_ns[0] for t in trajs)


def test_tartan_offset_raw_bgr8_and_unknown_type(tmp_path, monkeypatch):
    log = make_log(cam_hz=20, odom_hz=50, size=(256, 128), yaw_offset_rad=-math.pi / 2, mark_red=True)
    bag = tmp_path / "20210902_heightmaps_1" / "20210902_29.bag"
    write_tartan_drive_bag(bag, log, imu_hz=100)
    seen: list[str] = []
    orig = bagread._Bag.deserialize
    monkeypatch.setattr(
        bagread._Bag, "deserialize", lambda self, raw, typ: (seen.append(typ), orig(self, raw, typ))[1]
    )
    trajs, rep = ingest_recording(bag, "tartan_drive")
    assert "racepak_msgs/msg/rp_controls" not in seen and "sensor_msgs/msg/Imu" not in seen
    assert trajs[0].traj_id == "20210902_heightmaps_1_20210902_29_0"
    # yaw = odometry yaw + pi/2 = driving direction, wrapped
    for t in trajs:
        _, odom_yaw = expected_pose_at(log, t.t_ns)
        assert np.allclose(wrap(t.yaw_rad - (odom_yaw + math.pi / 2)), 0, atol=1e-9)
        assert np.all((t.yaw_rad > -math.pi) & (t.yaw_rad <= math.pi))
    # bgr8 -> RGB: the red half is red in the stored JPEG
    rgb = np.asarray(Image.open(io.BytesIO(trajs[0].frames_jpeg[0])).convert("RGB")).astype(int)
    assert rgb[60, 10, 0] > 200 and rgb[60, 10, 2] < 60
    # without the offset almost every step looks backwards (or sideways) and nearly nothing survives
    no_offset = BagSourceReader(
        tartan_drive.PRESET.__class__(**{**tartan_drive.PRESET.__dict__, "yaw_offset_rad": 0.0})
    )
    samples = no_offset.read(bag, IngestConfig())
    _, rep0 = build_trajectories(samples, no_offset, IngestConfig(), recording_id="x", id_base="x")
    # (only the left arc survives: there the -90 degree heading still has a positive forward part)
    assert rep0.frames < 0.3 * rep.frames
    assert rep0.cut_steps.get("backwards", 0) > 0.6 * (rep0.samples - 1)
    assert rep.cut_steps.get("backwards", 0) < 0.2 * (rep.samples - 1)


def test_tartan_squeeze_option(tmp_path):
    log = make_log(cam_hz=20, size=(256, 128), yaw_offset_rad=-math.pi / 2, duration_s=6, mark_red=True)
    bag = tmp_path / "20210902_heightmaps_1" / "20210902_1.bag"
    write_tartan_drive_bag(bag, log, imu_hz=50)
    crop, _ = ingest_recording(bag, "tartan_drive")
    squeeze, _ = ingest_recording(bag, "tartan_drive", IngestConfig(tartan_geometry="squeeze"))

    def red_fraction(t):
        rgb = np.asarray(Image.open(io.BytesIO(t.frames_jpeg[0])).convert("RGB")).astype(int)
        return float(((rgb[:, :, 0] > 180) & (rgb[:, :, 2] < 80)).mean())

    # left quarter red: squeeze keeps a quarter of the width; the 4:3 crop cuts 1/6 of the width
    # off each side, so (1/4 - 1/6) / (2/3) = 1/8 of the output stays red
    assert abs(red_fraction(squeeze[0]) - 0.25) < 0.03
    assert abs(red_fraction(crop[0]) - 0.125) < 0.03


def test_huron_3hz_duplicates_counted_or_dropped(tmp_path):
    log = make_log(cam_hz=3, odom_hz=20, size=(320, 240))
    bag = tmp_path / "Feb-21-2023-soda3" / "00000017.bag"
    write_huron_bag(bag, log)
    trajs, rep = ingest_recording(bag, "huron")
    assert trajs[0].traj_id == "Feb-21-2023-soda3_00000017_0"
    kept = sum(len(t) - 1 for t in trajs)
    # a 3 Hz camera sampled at 4 Hz repeats about one frame in four
    assert 0.15 < rep.duplicates / kept < 0.35
    assert sum(t.duplicate_frames for t in trajs) == rep.duplicates
    for t in trajs:
        g = np.array([_grey(f) for f in t.frames_jpeg])
        assert int(np.sum(np.abs(np.diff(g)) < 1)) == t.duplicate_frames
    dropped, rep2 = ingest_recording(bag, "huron", IngestConfig(duplicates="drop"))
    assert rep2.duplicates == 0 and rep2.dropped_frames.get("duplicate", 0) > 0
    assert all(t.duplicate_frames == 0 for t in dropped)


def test_bag_without_topics_reports_missing_topic(tmp_path):
    log = make_log(duration_s=4)
    bag = tmp_path / "x" / "00000001.bag"
    write_huron_bag(bag, log)
    with pytest.raises(SourceError, match=r"missing topic.*image topic"):
        ingest_recording(bag, "scand")


def test_truncated_and_unindexed_bags_are_source_errors(tmp_path):
    log = make_log(duration_s=6)
    bag = tmp_path / "random_mdps" / "full.bag"
    write_scand_bag(bag, log)
    data = bag.read_bytes()
    half = tmp_path / "random_mdps" / "half.bag"
    half.write_bytes(data[: len(data) // 2])
    with pytest.raises(SourceError, match=r"half\.bag"):
        ingest_recording(half, "scand")
    # unindexed: a bag whose recorder died before writing the index (index_pos = 0 in the header)
    pos = data.index(b"index_pos=") + len(b"index_pos=")
    unindexed = tmp_path / "random_mdps" / "unindexed.bag"
    unindexed.write_bytes(data[:pos] + b"\0" * 8 + data[pos + 8 :])
    with pytest.raises(SourceError, match="unindexed"):
        ingest_recording(unindexed, "scand")
    assert T0_NS > 0
