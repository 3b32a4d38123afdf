"""Layout detection: which source a raw file or folder is, and why."""

from __future__ import annotations

import numpy as np
from test_sources_logs import FlatFrames, make_log

from lcvn_bench.rawformats.go_stanford import write_go_stanford_folder
from lcvn_bench.rawformats.huron import write_huron_bag
from lcvn_bench.rawformats.recon import write_not_hdf5, write_recon_hdf5
from lcvn_bench.rawformats.scand import write_scand_bag
from lcvn_bench.rawformats.tartan_drive import write_tartan_drive_bag
from lcvn_bench.sources.custom_bag import BagPreset
from lcvn_bench.sources.registry import READERS, detect_sources, match_layout, scan_tree


def test_registry_has_every_source():
    assert set(READERS) == {"go_stanford", "recon", "scand", "huron", "tartan_drive"}
    assert READERS["tartan_drive"].yaw_offset_rad == np.pi / 2


def test_detect_each_native_layout(tmp_path):
    log = make_log(duration_s=3, size=(64, 48))
    write_scand_bag(tmp_path / "scand" / "random_mdps" / "A_Spot_x.bag", log)
    write_huron_bag(tmp_path / "huron" / "Feb-21-2023-s" / "00000003.bag", log)
    write_tartan_drive_bag(tmp_path / "td" / "20210902_heightmaps_1" / "20210902_4.bag", log, imu_hz=20)
    write_recon_hdf5(
        tmp_path / "recon_release" / "jackal_a_0_r00.hdf5",
        FlatFrames(4, 16, 12),
        np.zeros((4, 3)),
        np.zeros(4),
    )
    write_not_hdf5(tmp_path / "recon_release" / "jackal_b_0_r00.hdf5")
    write_go_stanford_folder(tmp_path / "go" / "no3_1", FlatFrames(4, 16, 12), np.zeros((4, 2)), np.zeros(4))
    write_go_stanford_folder(
        tmp_path / "go" / "no3_2", FlatFrames(4, 16, 12), np.zeros((4, 2)), np.zeros(4), omit_pickle=True
    )
    # a bag in a folder that says nothing: its topics decide (these are HuRoN's)
    write_huron_bag(tmp_path / "misc" / "run.bag", log)
    (tmp_path / "misc" / "notes.txt").write_text("x")
    scan = scan_tree(tmp_path)
    found, unmatched = scan.found, scan.unmatched
    rel = {k: [p.relative_to(tmp_path).as_posix() for p in v] for k, v in found.items()}
    assert rel == {
        "go_stanford": ["go/no3_1", "go/no3_2"],
        "huron": ["huron/Feb-21-2023-s/00000003.bag", "misc/run.bag"],
        "recon": ["recon_release/jackal_a_0_r00.hdf5", "recon_release/jackal_b_0_r00.hdf5"],
        "scand": ["scand/random_mdps/A_Spot_x.bag"],
        "tartan_drive": ["td/20210902_heightmaps_1/20210902_4.bag"],
    }
    assert detect_sources(tmp_path) == found
    assert unmatched == []
    src, why = match_layout(tmp_path / "misc" / "run.bag")
    assert src == "huron" and "topics" in why
    src, why = match_layout(tmp_path / "go" / "no3_2")
    assert src == "go_stanford" and "no traj_data.pkl" in why


def test_match_layout_says_why_not(tmp_path):
    (tmp_path / "x.txt").write_text("x")
    assert match_layout(tmp_path / "x.txt") == (None, "'.txt' is not a bag, HDF5 file or frame folder")
    (tmp_path / "empty").mkdir()
    assert match_layout(tmp_path / "empty")[0] is None
    assert "does not exist" in match_layout(tmp_path / "nope")[1]
    (tmp_path / "data.hdf5").write_bytes(b"")
    assert match_layout(tmp_path / "data.hdf5")[0] is None
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\nbroken")
    src, why = match_layout(junk)
    assert src is None and why.startswith("unreadable: ") and "not a readable bag" in why


def test_custom_preset_claims_its_bags(tmp_path):
    log = make_log(duration_s=3, size=(64, 48))
    write_huron_bag(tmp_path / "mine" / "00000001.bag", log)  # 8 digits, but the user says it is theirs
    preset = BagPreset(
        "mybot", ("/fisheye_image/compressed",), ("/odometry",), mean_step_m=0.3, id_prefix="mybot"
    )
    found = detect_sources(tmp_path, custom=preset)
    assert list(found) == ["mybot"]
