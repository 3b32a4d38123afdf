"""``lcvn-bench inspect``: facts about bags, HDF5 files and frame folders, checked against independent
reads (AnyReader counting messages itself, h5py)."""

from __future__ import annotations

import io
import json
import pickle
import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from lcvn_bench.errors import SourceError
from lcvn_bench.inspect import inspect_path, inspect_recording, render, utc_iso

T0 = 1_636_470_723_000_000_000  # 2021-11-09T15:12:03Z


def _jpeg(i: int) -> np.ndarray:
    buf = io.BytesIO()
    Image.fromarray(np.full((12, 16, 3), i % 255, dtype=np.uint8)).save(buf, format="JPEG")
    return np.frombuffer(buf.getvalue(), dtype=np.uint8)


def _messages(ts, ros1: bool):
    """Builders of CompressedImage, Odometry and String messages with the given typestore."""
    T = ts.types
    Time = T["builtin_interfaces/msg/Time"]

    def header(t_ns: int, seq: int):
        stamp = Time(sec=t_ns // 10**9, nanosec=t_ns % 10**9)
        if ros1:
            return T["std_msgs/msg/Header"](seq=seq, stamp=stamp, frame_id="base")
        return T["std_msgs/msg/Header"](stamp=stamp, frame_id="base")

    def image(t_ns: int, i: int):
        return T["sensor_msgs/msg/CompressedImage"](header=header(t_ns, i), format="jpeg", data=_jpeg(i))

    def odom(t_ns: int, i: int):
        g = "geometry_msgs/msg/"
        pose = T[g + "Pose"](
            position=T[g + "Point"](x=0.1 * i, y=0.0, z=0.0),
            orientation=T[g + "Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        )
        vec = T[g + "Vector3"](x=0.0, y=0.0, z=0.0)
        return T["nav_msgs/msg/Odometry"](
            header=header(t_ns, i),
            child_frame_id="base_link",
            pose=T[g + "PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
            twist=T[g + "TwistWithCovariance"](
                twist=T[g + "Twist"](linear=vec, angular=vec), covariance=np.zeros(36)
            ),
        )

    def string(t_ns: int, i: int):
        return T["std_msgs/msg/String"](data=f"note {i}")

    return {
        "sensor_msgs/msg/CompressedImage": image,
        "nav_msgs/msg/Odometry": odom,
        "std_msgs/msg/String": string,
    }


#: topic -> (type, stamps): a 10 Hz camera, a 50 Hz odometry with a 1 s gap, a distractor starting early.
ODOM_T = np.concatenate([T0 + np.arange(60) * 20_000_000, T0 + 2_200_000_000 + np.arange(40) * 20_000_000])
STREAMS = {
    "/image_raw/compressed": (
        "sensor_msgs/msg/CompressedImage",
        T0 + 5_000_000 + np.arange(30) * 100_000_000,
    ),
    "/odom": ("nav_msgs/msg/Odometry", ODOM_T),
    "/notes": ("std_msgs/msg/String", T0 - 500_000_000 + np.arange(7) * 500_000_000),
}


def _records(ros1: bool):
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    build = _messages(ts, ros1)
    recs = []
    for topic, (typ, stamps) in STREAMS.items():
        for i, t in enumerate(stamps):
            recs.append((int(t), topic, typ, i))
    recs.sort()
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    return ts, [(t, topic, typ, ser(build[typ](t, i), typ)) for t, topic, typ, i in recs]


def write_ros1(path: Path, *, compression: str | None = "lz4", chunk_threshold: int | None = None) -> Path:
    from rosbags.rosbag1 import Writer

    ts, recs = _records(ros1=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    w = Writer(path)
    if compression:
        w.set_compression(getattr(Writer.CompressionFormat, compression.upper()))
    if chunk_threshold:
        w.chunk_threshold = chunk_threshold
    with w:
        conns = {topic: w.add_connection(topic, typ, typestore=ts) for topic, (typ, _) in STREAMS.items()}
        for t, topic, _typ, raw in recs:
            w.write(conns[topic], t, raw)
    return path


def write_ros2(path: Path, storage: str) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts, recs = _records(ros1=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as w:
        conns = {topic: w.add_connection(topic, typ, typestore=ts) for topic, (typ, _) in STREAMS.items()}
        for t, topic, _typ, raw in recs:
            w.write(conns[topic], t, raw)
    return path


def anyreader_facts(path: Path) -> dict[str, tuple[str, int, int, int]]:
    """Topic -> (type, count, first, last) from AnyReader, counting messages itself."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out: dict[str, list] = {}
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for c in r.connections:
            out.setdefault(c.topic, [c.msgtype, 0, None, None])
        for c, t, _raw in r.messages():
            e = out[c.topic]
            e[1] += 1
            e[2] = t if e[2] is None else min(e[2], t)
            e[3] = t if e[3] is None else max(e[3], t)
    return {k: tuple(v) for k, v in out.items()}  # type: ignore[misc]


def _assert_topics_agree(info, path: Path) -> None:
    facts = anyreader_facts(path)
    got = {t.name: (t.msgtype, t.count, t.first_ns, t.last_ns) for t in info.topics}
    assert got == facts
    assert info.message_count == sum(f[1] for f in facts.values())
    assert info.start_ns == min(f[2] for f in facts.values() if f[1])
    assert info.end_ns == max(f[3] for f in facts.values() if f[1])
    assert info.duration_s == pytest.approx((info.end_ns - info.start_ns) / 1e9)


def _check_rates(info) -> None:
    by = {t.name: t for t in info.topics}
    assert by["/image_raw/compressed"].rate_hz == pytest.approx(10.0)
    odom = by["/odom"]
    assert odom.median_rate_hz == pytest.approx(50.0)  # median interval: robust to the gap
    assert odom.rate_hz == pytest.approx(99 / ((ODOM_T[-1] - ODOM_T[0]) / 1e9), abs=1e-3)
    assert odom.max_gap_s == pytest.approx((ODOM_T[60] - ODOM_T[59]) / 1e9)


# --------------------------------------------------------------------------------------------------
# Recordings


def test_ros1_bag(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "random_mdps" / "A_Spot_Test_0.bag", chunk_threshold=20_000)
    info = inspect_recording(bag)
    assert info.kind == "ros1" and info.indexed is True and info.compression == "lz4"
    assert info.chunks is not None and info.chunks > 1
    assert info.layout == "scand" and "random_mdps" in info.layout_reason
    _assert_topics_agree(info, bag)
    _check_rates(info)
    assert info.size_bytes == bag.stat().st_size
    assert any("image: /image_raw/compressed" in c for c in info.checks)
    assert any("pose: /odom" in c for c in info.checks) and not info.problems
    text = render(inspect_path(bag))
    assert "lz4" in text and "scand" in text and utc_iso(info.start_ns) in text and str(info.start_ns) in text
    assert utc_iso(T0 - 500_000_000) == "2021-11-09T15:12:02.500000000Z"


def test_ros1_uncompressed_and_no_layout(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "elsewhere" / "rec.bag", compression=None)
    info = inspect_recording(bag)
    assert info.compression == "none"
    assert info.layout == "scand"  # folder and name say nothing; the topics decide
    assert "topics" in info.layout_reason


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_dir_and_file(tmp_path: Path, storage: str) -> None:
    d = write_ros2(tmp_path / "random_mdps" / "A_Spot_Test_0", storage)
    ros1 = write_ros1(tmp_path / "ros1" / "random_mdps" / "A_Spot_Test_0.bag")
    info = inspect_recording(d)
    assert info.kind == "ros2" and storage in info.format and "v8" in info.format
    assert info.indexed is (True if storage == "mcap" else None)
    assert info.layout == "scand"
    _assert_topics_agree(info, d)
    _check_rates(info)
    # the storage file alone gives the same facts
    (f,) = [p for p in d.iterdir() if p.suffix in (".db3", ".mcap")]
    finfo = inspect_recording(f)
    assert finfo.kind == "ros2-" + f.suffix.lstrip(".")
    assert [(t.name, t.count, t.first_ns) for t in finfo.topics] == [
        (t.name, t.count, t.first_ns) for t in info.topics
    ]
    # and the ROS1 original agrees on everything but the container
    r1 = inspect_recording(ros1)
    assert [(t.name, t.msgtype, t.count, t.first_ns, t.last_ns) for t in r1.topics] == [
        (t.name, t.msgtype, t.count, t.first_ns, t.last_ns) for t in info.topics
    ]


def test_mcap_without_summary_is_reported_unindexed(tmp_path: Path) -> None:
    d = write_ros2(tmp_path / "random_mdps" / "A_Spot_Test_0", "mcap")
    (f,) = d.glob("*.mcap")
    data = bytearray(f.read_bytes())
    data[-37 + 9 : -37 + 17] = b"\0" * 8  # footer summary_start = 0: what a crashed recorder leaves
    f.write_bytes(bytes(data))
    info = inspect_recording(d)
    assert info.indexed is False
    _assert_topics_agree(info, d)  # rosbags scans the records; the counts still agree


def _write_recon(path: Path, n: int = 9, *, yaw: bool = True) -> Path:
    import h5py

    path.parent.mkdir(parents=True, exist_ok=True)
    jpegs = [_jpeg(i).tobytes() for i in range(n)]
    with h5py.File(path, "w") as f:
        f.create_dataset("images/rgb_left", data=np.array(jpegs, dtype=f"S{max(map(len, jpegs))}"))
        f.create_dataset("jackal/position", data=np.zeros((n, 3)))
        if yaw:
            f.create_dataset("jackal/yaw", data=np.zeros(n))
        f.create_dataset("collision/any", data=np.zeros(n, dtype=bool), compression="gzip")
        f.create_group("gps")
    return path


def test_hdf5_recon(tmp_path: Path) -> None:
    import h5py

    p = _write_recon(tmp_path / "recon_release" / "jackal_2019-08-06-14-12-43_0_r00.hdf5")
    info = inspect_recording(p)
    want = {}
    with h5py.File(p, "r") as f:
        f.visititems(
            lambda n, o: (
                want.__setitem__(n, (list(o.shape), str(o.dtype))) if isinstance(o, h5py.Dataset) else None
            )
        )
    assert {d.name: (d.shape, d.dtype) for d in info.datasets} == want
    assert set(info.groups) >= {"images", "jackal", "collision", "gps"}
    assert info.layout == "recon" and info.message_count == 9 and info.duration_s == pytest.approx(9 / 4)
    assert info.compression == "gzip" and not info.problems
    bad = inspect_recording(_write_recon(tmp_path / "recon_release" / "jackal_x_r00.hdf5", yaw=False))
    assert any("jackal/yaw" in p for p in bad.problems)


def test_frame_folder(tmp_path: Path) -> None:
    d = tmp_path / "no1vc_0_0"
    d.mkdir()
    for i in range(5):
        (d / f"{i}.jpg").write_bytes(_jpeg(i).tobytes())
    (d / "traj_data.pkl").write_bytes(pickle.dumps({"position": np.zeros((5, 2)), "yaw": np.zeros((5, 1))}))
    info = inspect_recording(d)
    assert info.kind == "frames" and info.frames == 5 and info.layout == "go_stanford"
    assert info.pickle_keys == {"position": "float64 (5, 2)", "yaw": "float64 (5, 1)"}
    assert not info.problems
    (d / "5_left.jpg").write_bytes(_jpeg(0).tobytes())
    (d / "traj_data.pkl").write_bytes(pickle.dumps({"position": np.zeros((4, 2)), "yaw": np.zeros(4)}))
    info = inspect_recording(d)
    assert any("5_left.jpg" in p for p in info.problems) and any(
        "4 poses for 5 frames" in p for p in info.problems
    )


# --------------------------------------------------------------------------------------------------
# Bad files: one line, naming the file


def _unindexed(src: Path, dst: Path) -> Path:
    """What a killed `rosbag record` leaves: chunks written, no index, index_pos 0 in the header."""
    data = src.read_bytes()
    at = data.index(b"index_pos=") + len(b"index_pos=")
    (index_pos,) = struct.unpack("<Q", data[at : at + 8])
    cut = bytearray(data[:index_pos])
    cut[at : at + 8] = b"\0" * 8
    dst.write_bytes(bytes(cut))
    return dst


@pytest.mark.parametrize(
    "case, words",
    [
        ("truncated_bag", "truncated"),
        ("unindexed_bag", "unindexed"),
        ("random_bag", "not a bag"),
        ("empty_bag", "empty"),
        ("random_hdf5", "not an HDF5"),
        ("truncated_hdf5", "HDF5"),
        ("truncated_mcap", "bag"),
        ("random_db3", "bag"),
        ("unknown_suffix", "not a bag"),
    ],
)
def test_bad_files_get_one_line(tmp_path: Path, case: str, words: str, capsys) -> None:
    rng = np.random.default_rng(0)
    good = write_ros1(tmp_path / "good" / "g.bag")
    d = tmp_path / "random_mdps"
    d.mkdir()
    if case == "truncated_bag":
        data = good.read_bytes()
        p = d / "t.bag"
        p.write_bytes(data[: len(data) * 2 // 3])
    elif case == "unindexed_bag":
        p = _unindexed(good, d / "u.bag")
    elif case == "random_bag":
        p = d / "r.bag"
        p.write_bytes(rng.bytes(4096))
    elif case == "empty_bag":
        p = d / "e.bag"
        p.write_bytes(b"")
    elif case == "random_hdf5":
        p = tmp_path / "recon_release" / "jackal_r.hdf5"
        p.parent.mkdir()
        p.write_bytes(rng.bytes(4096))
    elif case == "truncated_hdf5":
        src = _write_recon(tmp_path / "src" / "jackal_s.hdf5", 40)
        p = tmp_path / "recon_release" / "jackal_t.hdf5"
        p.parent.mkdir()
        p.write_bytes(src.read_bytes()[:3000])
    elif case == "truncated_mcap":
        src = write_ros2(tmp_path / "src2" / "b", "mcap")
        p = d / "b.mcap"
        p.write_bytes(next(src.glob("*.mcap")).read_bytes()[:5000])
    elif case == "random_db3":
        p = d / "x.db3"
        p.write_bytes(rng.bytes(4096))
    else:
        p = d / "notes.bin"
        p.write_bytes(b"hello")
    with pytest.raises(SourceError) as exc:
        inspect_recording(p)
    msg = str(exc.value)
    assert str(p) in msg and words.lower() in msg.lower() and "\n" not in msg

    from lcvn_bench.cli.main import main

    with pytest.raises(SystemExit) as sysexit:
        main(["inspect", str(p)])
    assert sysexit.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("lcvn-bench: error:") and len(err.splitlines()) == 1 and "Traceback" not in err


def test_unindexed_bag_is_what_rosbags_rejects(tmp_path: Path) -> None:
    """The fixture is a real unindexed bag: rosbags itself refuses it for that reason."""
    from rosbags.rosbag1 import Reader, ReaderError

    p = _unindexed(write_ros1(tmp_path / "g.bag"), tmp_path / "u.bag")
    with pytest.raises(ReaderError, match="not indexed"):
        Reader(p).open()


def test_permission_denied(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    import lcvn_bench.inspect as mod

    p = write_ros1(tmp_path / "random_mdps" / "p.bag")
    p.chmod(0)
    if os.geteuid() == 0:  # root opens anything: fail the open the way it fails for a user
        real_open = open

        def denied(file, *a, **kw):
            if Path(file) == p:
                raise PermissionError(13, "Permission denied", str(file))
            return real_open(file, *a, **kw)

        monkeypatch.setattr(mod, "open", denied, raising=False)
    with pytest.raises(SourceError, match="permission denied"):
        inspect_recording(p)


# --------------------------------------------------------------------------------------------------
# Folders


def test_tree_summary_and_json(tmp_path: Path, capsys) -> None:
    write_ros1(tmp_path / "scand" / "random_mdps" / "A_Spot_0.bag")
    write_ros1(tmp_path / "scand" / "random_mdps" / "A_Spot_1.bag")
    (tmp_path / "scand" / "random_mdps" / "broken.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x01" * 100)
    _write_recon(tmp_path / "recon" / "recon_release" / "jackal_2019_0_r00.hdf5")
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "x.hdf5").write_bytes(b"nope")
    res = inspect_path(tmp_path)
    tree = res.tree
    assert tree is not None and res.exit_code == 4
    assert tree.per_source["scand"].recordings == 3 and tree.per_source["scand"].unreadable == 1
    assert tree.per_source["recon"].recordings == 1 and tree.per_source["recon"].messages == 9
    assert tree.per_source["scand"].messages == 2 * sum(len(s) for _, s in STREAMS.values())
    assert [Path(u["path"]).name for u in tree.unmatched] == ["x.hdf5"]
    text = render(res)
    assert "broken.bag: ERROR" in text and "x.hdf5" in text

    from lcvn_bench.cli.main import app

    rc = app(args=["inspect", str(tmp_path), "--json"], standalone_mode=False)
    assert rc == 4
    data = json.loads(capsys.readouterr().out)["result"]
    assert data["tree"]["errors"] == 1 and data["tree"]["per_source"]["recon"]["recordings"] == 1


# --------------------------------------------------------------------------------------------------
# The demo tree (the project's writers)


@pytest.fixture(scope="module")
def demo(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from lcvn_bench.demo.tree import write_demo_tree

    out = tmp_path_factory.mktemp("demo") / "tree"
    write_demo_tree(out, seed=0, max_duration_s=5.0, workers=1)
    return out


def test_demo_tree_layouts_and_counts(demo: Path) -> None:
    import h5py

    manifest = json.loads((demo / "demo.json").read_text())
    tree = inspect_path(demo / "raw").tree
    assert tree is not None
    got = {
        s: sorted(str(Path(r.path).relative_to(demo)) for r in tree.recordings if r.layout == s)
        for s in manifest["sources"]
    }
    assert got == {s: sorted(v) for s, v in manifest["sources"].items()}
    by_path = {str(Path(r.path).relative_to(demo)): r for r in tree.recordings}
    for rec in manifest["recordings"]:
        info = by_path[rec["path"]]
        p = demo / rec["path"]
        if "not_hdf5" in rec["quirks"]:
            assert info.error and "not an HDF5" in info.error
            continue
        assert info.error is None
        if p.suffix == ".bag":
            _assert_topics_agree(info, p)
            assert not info.problems, info.problems
        elif p.suffix == ".hdf5":
            with h5py.File(p, "r") as f:
                assert info.message_count == f["images/rgb_left"].shape[0] == rec["frames"]
        else:
            assert info.frames == rec["frames"]
    tartan = next(r for r in tree.recordings if r.layout == "tartan_drive")
    types = {t.name: t.msgtype for t in tartan.topics}
    assert types["/multisense/left/image_rect_color"] == "sensor_msgs/msg/Image"
    assert any(
        not t.startswith(("sensor_msgs", "nav_msgs", "geometry_msgs", "std_msgs")) for t in types.values()
    )
    huron = next(r for r in tree.recordings if r.layout == "huron")
    cam = next(t for t in huron.topics if t.name == "/fisheye_image/compressed")
    assert cam.rate_hz == pytest.approx(3.0, rel=0.1)
    no_pickle = next(r for r in tree.recordings if r.path.endswith("sim2h_0_1"))
    assert any("traj_data.pkl" in p for p in no_pickle.problems)


def test_demo_ros2_copies_match_ros1(demo: Path) -> None:
    manifest = json.loads((demo / "demo.json").read_text())
    rec = next(r for r in manifest["recordings"] if "ros2_copies" in r["quirks"])
    ros1 = inspect_recording(demo / rec["path"])
    copies = sorted(p for p in (demo / "ros2").rglob("metadata.yaml"))
    assert len(copies) == 2
    for meta in copies:
        info = inspect_recording(meta.parent)
        assert info.layout == "scand"
        assert [(t.name, t.msgtype, t.count, t.first_ns, t.last_ns) for t in info.topics] == [
            (t.name, t.msgtype, t.count, t.first_ns, t.last_ns) for t in ros1.topics
        ]
        assert any("declared but empty" in c for c in info.checks)  # the Jackal bag's empty /odom
    whole = inspect_path(demo).tree
    assert whole is not None and whole.per_source["scand"].recordings == 4
    assert all(u["reason"].endswith("not a recording") for u in whole.unmatched)
