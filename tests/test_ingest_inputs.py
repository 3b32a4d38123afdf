"""What a user's inputs get: per-file reasons, unreadable bags as failures, config errors up front,
recording ids from the path as given, store files that respect the umask, `inspect` rates."""

from __future__ import annotations

import json
import os
import stat
import struct
from pathlib import Path

import numpy as np
import pytest
from test_sources_logs import make_log

from lcvn_bench.cli.main import main
from lcvn_bench.ingest.pipeline import ingest_tree
from lcvn_bench.rawformats.ros import (
    Stream,
    compressed_image_stream,
    header,
    odometry_stream,
    targets,
    write_bag,
)
from lcvn_bench.rawformats.scand import write_scand_bag


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def _odom_only(path: Path) -> Path:
    log = make_log(duration_s=3)
    write_bag(targets(path, None), [odometry_stream("/odom", log)])
    return path


def _unindexed(src: Path, dst: Path) -> Path:
    """What a killed `rosbag record` leaves: chunks written, no index, index_pos 0 in the header."""
    data = src.read_bytes()
    at = data.index(b"index_pos=") + len(b"index_pos=")
    (index_pos,) = struct.unpack("<Q", data[at : at + 8])
    cut = bytearray(data[:index_pos])
    cut[at : at + 8] = b"\0" * 8
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(bytes(cut))
    return dst


CONFIG = """[source]
name = "myrobot"
image_topic = "/front/image/compressed"
pose_topic = "/odom"
mean_step_m = 0.3
"""


# --- item 2: a file that does not match says why ------------------------------------------------


def test_single_bag_without_image_topic_names_the_topic_and_the_bags_topics(tmp_path, capsys):
    bag = _odom_only(tmp_path / "bags" / "one.bag")
    code, out, err = _run(["ingest", str(bag), "--out", str(tmp_path / "st")], capsys)
    assert code in (2, 4)
    text = out + err
    line = next(ln for ln in text.splitlines() if "one.bag" in ln and ("failed" in ln or "error" in ln))
    assert "/odom [" in line and "image" in line, line
    # with a config for another robot: the library's reason, per file, naming the missing topic
    cfg = tmp_path / "c.toml"
    cfg.write_text(CONFIG)
    code, out, err = _run(["ingest", str(bag), "--out", str(tmp_path / "st2"), "--config", str(cfg)], capsys)
    assert code == 4
    line = next(ln for ln in (out + err).splitlines() if "one.bag" in ln and "failed" in ln)
    assert "/front/image/compressed" in line and "topics in the bag: /odom" in line, line
    assert str(tmp_path / "bags") + ":" not in err  # never blames the parent folder


def test_folder_report_names_missing_image_and_pose_topics(tmp_path):
    _odom_only(tmp_path / "raw" / "misc" / "odom_only.bag")
    log = make_log(duration_s=3)
    write_bag(
        targets(tmp_path / "raw" / "misc" / "cam_only.bag", None),
        [compressed_image_stream("/front/image/compressed", log, "cam")],
    )
    write_scand_bag(tmp_path / "raw" / "random_mdps" / "A_Spot_ok.bag", make_log(duration_s=6))
    rep = ingest_tree(tmp_path / "raw", tmp_path / "st")
    by = {Path(r.recording_id).name: r for r in rep.recordings}
    assert by["A_Spot_ok.bag"].status == "written"
    for name in ("odom_only.bag", "cam_only.bag"):
        assert by[name].status == "unmatched" and "topics in the bag:" in by[name].error
    assert "/odom [" in by["odom_only.bag"].error and "no image topic of" in by["odom_only.bag"].error
    # a camera no source knows and no pose at all
    assert "no image topic and no pose topic" in by["cam_only.bag"].error
    # with the robot's config, the same bags are that robot's and fail naming what is missing
    from lcvn_bench.sources.bag_config import load_custom_config

    (tmp_path / "c.toml").write_text(CONFIG)
    preset, cfg = load_custom_config(tmp_path / "c.toml")
    rep = ingest_tree(tmp_path / "raw", tmp_path / "st2", custom=preset, config=cfg)
    by = {Path(r.recording_id).name: r for r in rep.recordings}
    assert by["odom_only.bag"].status == "failed" and "image topic" in by["odom_only.bag"].error
    assert by["cam_only.bag"].status == "failed" and "pose topic (/odom)" in by["cam_only.bag"].error
    assert "/front/image/compressed [" in by["cam_only.bag"].error
    assert by["A_Spot_ok.bag"].status == "written" and rep.exit_code == 4


# --- item 3: unreadable bags are failures -------------------------------------------------------


def test_unindexed_bag_in_a_folder_is_a_failure_for_ingest_and_inspect(tmp_path, capsys):
    good = tmp_path / "raw" / "random_mdps" / "A_Spot_ok.bag"
    write_scand_bag(good, make_log(duration_s=6))
    _unindexed(good, tmp_path / "raw" / "misc" / "killed.bag")
    code, out, _ = _run(["ingest", str(tmp_path / "raw"), "--out", str(tmp_path / "st")], capsys)
    assert code == 4
    line = next(ln for ln in out.splitlines() if "killed.bag" in ln)
    assert "failed" in line and "unindexed" in line and "reindex" in line, line
    assert "see the ingest report" not in out
    rep = json.loads((tmp_path / "st" / "_report.json").read_text())
    assert rep["totals"]["failed"] == 1
    code, out, _ = _run(["inspect", str(tmp_path / "raw")], capsys)
    assert code == 4 and "killed.bag: ERROR" in out and "unindexed" in out
    code, out, _ = _run(["inspect", str(tmp_path / "raw"), "--json"], capsys)
    assert code == 4 and json.loads(out)["result"]["tree"]["errors"] == 1


def test_only_an_unreadable_bag_exits_4_not_no_recordings(tmp_path, capsys):
    good = tmp_path / "g" / "random_mdps" / "A_Spot_ok.bag"
    write_scand_bag(good, make_log(duration_s=4))
    _unindexed(good, tmp_path / "raw" / "x" / "killed.bag")
    code, out, err = _run(["ingest", str(tmp_path / "raw"), "--out", str(tmp_path / "st")], capsys)
    assert code == 4 and "killed.bag" in out and "no recordings" not in err


# --- item 5: config errors up front -------------------------------------------------------------


def test_tf_without_child_frame_fails_at_config_load_before_any_work(tmp_path, capsys):
    write_scand_bag(tmp_path / "raw" / "random_mdps" / "A_Spot_ok.bag", make_log(duration_s=4))
    cfg = tmp_path / "tf.toml"
    cfg.write_text(CONFIG.replace('pose_topic = "/odom"', 'pose_topic = "/tf"'))
    code, _, err = _run(
        ["ingest", str(tmp_path / "raw"), "--out", str(tmp_path / "st"), "-c", str(cfg)], capsys
    )
    assert code == 2 and "child_frame" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "st").exists()
    cfg.write_text(CONFIG.replace('pose_topic = "/odom"', 'pose_topic = "/tf_static"'))
    code, _, err = _run(
        ["ingest", str(tmp_path / "raw"), "--out", str(tmp_path / "st"), "-c", str(cfg)], capsys
    )
    assert code == 2 and "/tf_static" in err


def test_child_frame_only_on_tf_static_names_the_frames(tmp_path):
    from lcvn_bench.ingest.pipeline import ingest_recording
    from lcvn_bench.rawformats.ros import tf_stream
    from lcvn_bench.sources.bag_config import preset_from_dict

    log = make_log(duration_s=4)
    t = log.odom_t_ns[::5]
    write_bag(
        targets(tmp_path / "bot" / "a.bag", None),
        [
            compressed_image_stream("/cam", log, "cam"),
            tf_stream("/tf", log, t, "odom", "base_link"),
            tf_stream("/tf_static", log, t[:1], "base_link", "camera_link"),
        ],
    )
    preset = preset_from_dict(
        {
            "name": "bot",
            "image_topic": "/cam",
            "pose_topic": "/tf",
            "child_frame": "camera_link",
            "mean_step_m": 0.2,
        }
    )
    from lcvn_bench.errors import ConfigError

    with pytest.raises(ConfigError) as err:
        ingest_recording(tmp_path / "bot" / "a.bag", "bot", custom=preset)
    msg = str(err.value)
    assert "odom -> base_link" in msg and "only on /tf_static" in msg and "never overlap" not in msg


# --- item 6: recording ids from the path as given -----------------------------------------------


def test_ros2_folder_given_directly_and_symlinks_keep_the_given_names(tmp_path):
    from lcvn_bench.rawformats.ros import odometry_stream as odo

    log = make_log(duration_s=6)
    ros2 = tmp_path / "raw" / "random_mdps" / "A_Spot_r2"
    write_bag(
        targets(ros2, "sqlite3"),
        [compressed_image_stream("/image_raw/compressed", log, "camera"), odo("/odom", log)],
    )
    rep = ingest_tree(ros2, tmp_path / "st")  # a recording given directly: relative to its folder
    assert [r.recording_id for r in rep.recordings] == ["A_Spot_r2"]
    assert rep.recordings[0].status == "written"
    # a symlinked bag and a symlinked root: ids and trajectory names from the link, not the target
    real = tmp_path / "elsewhere" / "random_mdps" / "B_Spot_real.bag"
    write_scand_bag(real, log)
    links = tmp_path / "links"
    (links / "random_mdps").mkdir(parents=True)
    os.symlink(real, links / "random_mdps" / "B_Spot_link.bag")
    rep = ingest_tree(links, tmp_path / "st2")
    assert [r.recording_id for r in rep.recordings] == ["random_mdps/B_Spot_link.bag"]
    os.symlink(tmp_path / "elsewhere", tmp_path / "root_link")
    rep = ingest_tree(tmp_path / "root_link", tmp_path / "st3")
    assert [r.recording_id for r in rep.recordings] == ["random_mdps/B_Spot_real.bag"]
    rep = ingest_tree(links / "random_mdps" / "B_Spot_link.bag", tmp_path / "st4")
    assert [r.recording_id for r in rep.recordings] == ["B_Spot_link.bag"]


# --- item 7: inspect rates = count / duration ---------------------------------------------------


def test_inspect_rate_is_count_over_duration_with_bursty_record_times(tmp_path):
    from lcvn_bench.inspect import inspect_recording

    # a 182 Hz topic whose recorder wrote messages in bursts: 91 messages 10 us apart every 0.5 s
    n_burst, bursts = 91, 20
    t = np.array(
        [1_700_000_000 * 10**9 + b * 500_000_000 + i * 10_000 for b in range(bursts) for i in range(n_burst)],
        dtype=np.int64,
    )

    def build(ts, i, stamp, seq):
        return ts.types["std_msgs/msg/Header"](**vars(header(ts, stamp, "imu", seq)))

    write_bag(
        targets(tmp_path / "b.bag", None), [Stream("/imu_hdr", "std_msgs/msg/Header", t, lambda i: i, build)]
    )
    info = inspect_recording(tmp_path / "b.bag")
    topic = next(x for x in info.topics if x.name == "/imu_hdr")
    span_s = (t[-1] - t[0]) / 1e9
    assert topic.rate_hz == pytest.approx((len(t) - 1) / span_s, rel=1e-3)
    assert 150 < topic.rate_hz < 200
    assert topic.median_rate_hz == pytest.approx(100_000, rel=1e-3)  # what the median alone said


# --- item 9: store files respect the umask ------------------------------------------------------


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_store_files_respect_the_umask(tmp_path, mask, mode):
    from lcvn_bench.tables import atomic_write_bytes

    write_scand_bag(tmp_path / "raw" / "random_mdps" / "A_Spot_u.bag", make_log(duration_s=4))
    old = os.umask(mask)
    try:
        ingest_tree(tmp_path / "raw", tmp_path / "st")
        atomic_write_bytes(tmp_path / "x.json", b"{}")
    finally:
        os.umask(old)
    files = [p for p in (tmp_path / "st").rglob("*") if p.is_file()] + [tmp_path / "x.json"]
    assert len(files) >= 3
    for p in files:
        assert stat.S_IMODE(p.stat().st_mode) == mode, p


# --- store tables built from buffers ------------------------------------------------------------


def test_store_table_from_buffers_equals_pyarrows_conversion_and_needs_no_pandas():
    import subprocess
    import sys

    code = """
import sys, numpy as np
from lcvn_bench.records import Trajectory
from lcvn_bench import tables
rng = np.random.default_rng(1)
ts = [Trajectory(traj_id=f"t_{i}", source="scand", recording_id="r/x.bag", segment_index=i,
                 t_ns=np.arange(n, dtype=np.int64) * 250, xy_m=rng.normal(size=(n, 2)),
                 yaw_rad=rng.normal(size=n),
                 frames_jpeg=[rng.bytes(int(rng.integers(0, 50))) for _ in range(n)],
                 width=160, height=120, step_scale_m=0.38, duplicate_frames=i,
                 extra=({"image_topic": "/cam", "é": "ü"} if i % 2 else {}))
      for i, n in enumerate([5, 1, 0, 7])]
fast = tables.trajectories_to_table(ts)
assert "pandas" not in sys.modules
fast.validate(full=True)
assert fast.equals(tables._trajectories_to_table_converted(ts))
assert tables.trajectories_to_table([]).num_rows == 0
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
