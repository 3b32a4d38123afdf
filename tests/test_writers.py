"""Writers of the five raw formats: read back with the real readers (rosbags, h5py, pickle)."""

from __future__ import annotations

import math
import pickle
import time
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from lcvn_bench.demo.routes import make_log, make_recording, tartan_mark_side_px
from lcvn_bench.rawformats.go_stanford import write_go_stanford_folder, write_go_stanford_from_log
from lcvn_bench.rawformats.huron import huron_bag_name, write_huron_bag
from lcvn_bench.rawformats.recon import write_not_hdf5, write_recon_from_log, write_recon_hdf5
from lcvn_bench.rawformats.ros import JPEG_FORMAT
from lcvn_bench.rawformats.scand import write_scand_bag
from lcvn_bench.rawformats.tartan_drive import RACEPAK_TYPE, write_tartan_drive_bag


def _yaw(q) -> float:  # independent of lcvn_bench.geometry on purpose
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _read(path: Path, topic: str):
    """(record stamps, messages) of one topic."""
    with AnyReader([path]) as r:
        conns = [c for c in r.connections if c.topic == topic]
        out = [(t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages(connections=conns)]
    return np.array([t for t, _ in out], dtype=np.int64), [m for _, m in out]


def _topics(path: Path) -> dict[str, tuple[str, int]]:
    with AnyReader([path]) as r:
        return {c.topic: (c.msgtype, c.msgcount) for c in r.connections}


def _decode(data: object) -> np.ndarray:
    img = cv2.imdecode(np.asarray(data, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None, "not a JPEG"
    return img


@pytest.fixture(scope="module")
def spot_log():
    return make_log("scand", seed=1, duration_s=6.0, width=128, height=72, robot="spot")


def test_scand_spot_bag_matches_log(tmp_path: Path, spot_log) -> None:
    bag = tmp_path / "random_mdps" / "A_Spot_Test_1.bag"
    write_scand_bag(bag, spot_log, robot="spot")
    topics = _topics(bag)
    assert topics["/image_raw/compressed"] == ("sensor_msgs/msg/CompressedImage", len(spot_log.image_t_ns))
    assert topics["/odom"] == ("nav_msgs/msg/Odometry", len(spot_log.odom_t_ns))
    assert {"/tf", "/velodyne_points"} <= set(topics)
    t_img, imgs = _read(bag, "/image_raw/compressed")
    np.testing.assert_array_equal(t_img, spot_log.image_t_ns)
    hdr = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in imgs]
    np.testing.assert_array_equal(hdr, t_img)  # header stamp = record time
    assert imgs[0].format == JPEG_FORMAT
    frame = _decode(imgs[3].data)[:, :, ::-1]
    assert frame.shape == (72, 128, 3)  # 16:9
    # JPEG is lossy: compare with the rendered frame loosely.
    assert np.abs(frame.astype(int) - spot_log.images[3].astype(int)).mean() < 6
    t_odo, odo = _read(bag, "/odom")
    np.testing.assert_array_equal(t_odo, spot_log.odom_t_ns)
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in odo])
    np.testing.assert_allclose(xy, spot_log.odom_xy_m, atol=1e-9)
    yaw = np.array([_yaw(m.pose.pose.orientation) for m in odo])
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw - spot_log.odom_yaw_rad))), 0, atol=1e-9)
    assert {m.child_frame_id for m in odo} == {""}


def test_bag_connections_carry_noetic_definitions(tmp_path: Path, spot_log) -> None:
    bag = tmp_path / "s.bag"
    write_scand_bag(bag, spot_log)
    ts = get_typestore(Stores.ROS1_NOETIC)
    with AnyReader([bag]) as r:
        for c in r.connections:
            if c.msgtype in ts.types:
                msgdef, md5 = ts.generate_msgdef(c.msgtype)
                assert c.digest == md5, c.topic
                assert c.msgdef.data == msgdef, c.topic


def test_scand_jackal_quirks(tmp_path: Path) -> None:
    log = make_log("scand", seed=2, duration_s=5.0, width=64, height=48, robot="jackal")
    bag = tmp_path / "A_Jackal_Test_2.bag"
    write_scand_bag(bag, log, robot="jackal")
    topics = _topics(bag)
    assert topics["/odom"] == ("nav_msgs/msg/Odometry", 0)  # declared, never written
    assert topics["/jackal_velocity_controller/odom"][1] == len(log.odom_t_ns)
    assert topics["/camera/rgb/image_raw/compressed"][1] == len(log.image_t_ns)
    t_scan, _ = _read(bag, "/scan")
    with AnyReader([bag]) as r:
        assert r.start_time == t_scan[0] < log.image_t_ns[0] - 10**9  # distractor starts first


def test_ros2_copies_hold_identical_messages(tmp_path: Path) -> None:
    log = make_log("scand", seed=3, duration_s=4.0, width=64, height=48, robot="jackal")
    bag = tmp_path / "random_mdps" / "A_Jackal_T.bag"
    db3 = tmp_path / "db3" / "random_mdps" / "A_Jackal_T"
    mcap = tmp_path / "mcap" / "random_mdps" / "A_Jackal_T"
    write_scand_bag(bag, log, robot="jackal", copies=[(db3, "sqlite3"), (mcap, "mcap")])
    assert (db3 / "A_Jackal_T.db3").is_file() and (mcap / "A_Jackal_T.mcap").is_file()
    only = tmp_path / "solo"
    write_scand_bag(only, log, robot="jackal", ros2="mcap")  # the ros2= form of the same thing
    ref_t, ref = _read(bag, "/jackal_velocity_controller/odom")
    ref_it, ref_img = _read(bag, "/camera/rgb/image_raw/compressed")
    for p in (db3, mcap, only):
        assert _topics(p) == _topics(bag)
        t, odo = _read(p, "/jackal_velocity_controller/odom")
        np.testing.assert_array_equal(t, ref_t)
        assert [(m.pose.pose.position.x, m.pose.pose.orientation.z) for m in odo] == [
            (m.pose.pose.position.x, m.pose.pose.orientation.z) for m in ref
        ]
        it, img = _read(p, "/camera/rgb/image_raw/compressed")
        np.testing.assert_array_equal(it, ref_it)
        assert all(bytes(a.data) == bytes(b.data) for a, b in zip(img, ref_img, strict=True))


def test_huron_bag(tmp_path: Path) -> None:
    log = make_log("huron", seed=4, duration_s=8.0, width=96, height=72)
    bag = tmp_path / "Feb-21-2023-x" / huron_bag_name(17)
    assert bag.name == "00000017.bag"
    write_huron_bag(bag, log)
    t_img, imgs = _read(bag, "/fisheye_image/compressed")
    t_odo, _ = _read(bag, "/odometry")
    assert 2.7 < 1e9 / np.median(np.diff(t_img)) < 3.3
    assert 18 < 1e9 / np.median(np.diff(t_odo)) < 22
    frame = _decode(imgs[5].data)
    assert frame.shape == (72, 96, 3)
    assert frame[:3, :3].max() < 10 and frame[36, 48].max() > 30  # circular fisheye mask


def test_tartan_drive_bag_quirks(tmp_path: Path) -> None:
    rec = make_recording("tartan_drive", 5, 6.0, width=128, height=64)
    log = rec.log
    bag = tmp_path / "20210902_heightmaps_1" / "20210902_1.bag"
    write_tartan_drive_bag(bag, log, compression="lz4")
    topics = _topics(bag)
    assert topics["/multisense/imu/imu_data"][0] == "sensor_msgs/msg/Imu"
    assert 190 < topics["/multisense/imu/imu_data"][1] / 6.0 < 210
    assert topics["/racepak/rp_controls"][0] == RACEPAK_TYPE
    assert RACEPAK_TYPE not in get_typestore(Stores.ROS1_NOETIC).types  # unknown to a standard reader
    t_img, imgs = _read(bag, "/multisense/left/image_rect_color")
    assert 19 < 1e9 / np.median(np.diff(t_img)) < 21
    m = imgs[0]
    assert (m.encoding, m.width, m.height, m.step) == ("bgr8", 128, 64, 384)
    bgr = np.asarray(m.data).reshape(64, 128, 3)
    s = tartan_mark_side_px(128)
    assert (bgr[:s, :s] == (0, 0, 255)).all()  # the red mark, stored as B, G, R
    np.testing.assert_array_equal(bgr[:, :, ::-1], log.images[0])
    t_odo, odo = _read(bag, "/odometry/filtered_odom")
    yaw = np.array([_yaw(q.pose.pose.orientation) for q in odo])
    driving = rec.route.pose_at((t_odo - rec.start_ns) / 1e9)[:, 2]
    np.testing.assert_allclose(np.angle(np.exp(1j * (yaw + math.pi / 2 - driving))), 0, atol=1e-9)


def test_recon_hdf5_layout(tmp_path: Path) -> None:
    log = make_log("recon", seed=6, duration_s=6.0)
    path = write_recon_from_log(tmp_path / "recon_release" / "jackal_2019-08-06-14-12-43_0_r00.hdf5", log)
    with h5py.File(path, "r") as f:
        rgb = f["images/rgb_left"]
        n = len(log.image_t_ns)
        assert rgb.shape == (n,) and rgb.dtype.kind == "S"
        rows = rgb[()]
        lengths = [len(r) for r in rows]  # numpy drops the NUL padding on access
        assert max(lengths) == rgb.dtype.itemsize > min(lengths)
        size, short = rgb.dtype.itemsize, int(np.argmin(lengths))
        chunk = rows.tobytes()[short * size : (short + 1) * size]  # the stored, padded row
        assert chunk.endswith(b"\0") and chunk.rstrip(b"\0") == rows[short]
        img = _decode(np.frombuffer(rows[1], np.uint8))
        assert img.shape == (120, 160, 3)
        assert f["jackal/position"].shape == (n, 3) and f["jackal/position"].dtype == np.float64
        assert f["jackal/yaw"].shape == (n,) and f["jackal/yaw"].dtype == np.float64
        np.testing.assert_array_equal(f["jackal/position"][:, :2], log.odom_xy_m)
        names: list[str] = []
        f.visit(names.append)
        assert not [x for x in names if "time" in x or "stamp" in x]
        for g in ("collision/any", "gps/latlong", "commands/linear_velocity", "lidar", "images/thermal"):
            assert g in f, g
    p2 = write_recon_hdf5(
        tmp_path / "b.hdf5",
        [bytes(r) for r in rows[:3]],
        np.zeros((3, 3)),
        np.zeros(3),
        yaw_2d=True,
        extra_groups=False,
    )
    with h5py.File(p2, "r") as f:
        assert f["jackal/yaw"].shape == (3, 1) and "lidar" not in f
    bad = write_not_hdf5(tmp_path / "broken.hdf5")
    assert not h5py.is_hdf5(bad)


def test_go_stanford_folders(tmp_path: Path) -> None:
    log = make_log("go_stanford", seed=7, duration_s=5.0)
    d = write_go_stanford_from_log(tmp_path / "no1vc_0_0", log)
    n = len(log.image_t_ns)
    assert sorted(p.name for p in d.glob("*.jpg")) == sorted(f"{i}.jpg" for i in range(n))
    traj = pickle.loads((d / "traj_data.pkl").read_bytes())
    assert traj["position"].shape == (n, 2) and traj["position"].dtype == np.float64
    assert traj["yaw"].shape == (n,) and traj["yaw"].dtype == np.float64
    np.testing.assert_array_equal(traj["yaw"], log.odom_yaw_rad)
    d2 = write_go_stanford_folder(
        tmp_path / "t1", log.images[:4], log.odom_xy_m[:4], log.odom_yaw_rad[:4], yaw_shape_t1=True
    )
    assert pickle.loads((d2 / "traj_data.pkl").read_bytes())["yaw"].shape == (4, 1)
    d3 = write_go_stanford_folder(
        tmp_path / "nop", log.images[:4], log.odom_xy_m[:4], log.odom_yaw_rad[:4], omit_pickle=True
    )
    assert not (d3 / "traj_data.pkl").exists() and len(list(d3.glob("*.jpg"))) == 4


def test_writers_are_deterministic(tmp_path: Path) -> None:
    log = make_log("scand", seed=8, duration_s=3.0, width=64, height=36, robot="spot")
    rlog = make_log("recon", seed=8, duration_s=4.0)
    for k in ("a", "b"):
        write_scand_bag(
            tmp_path / k / "x.bag",
            log,
            copies=[(tmp_path / k / "db", "sqlite3"), (tmp_path / k / "mc", "mcap")],
        )
        write_recon_from_log(tmp_path / k / "x.hdf5", rlog)
        if k == "a":
            time.sleep(1.1)  # file times would differ by a second
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) == 6
    for rel in files:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
