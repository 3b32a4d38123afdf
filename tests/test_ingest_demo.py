"""The demo tree, end to end: every recording ingests, poses match the ground-truth route."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from lcvn_bench.executor import ExecutorConfig
from lcvn_bench.geometry import wrap
from lcvn_bench.ingest.pipeline import ingest_recording, ingest_tree
from lcvn_bench.sources.registry import detect_sources
from lcvn_bench.streams.config import IngestConfig
from lcvn_bench.tables import read_meta, read_table, table_to_trajectories

ODOM_HZ = {"scand": 50.0, "huron": 20.0, "tartan_drive": 50.0}


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    from lcvn_bench.demo.tree import write_demo_tree

    out = tmp_path_factory.mktemp("demo")
    write_demo_tree(out, seed=0, scale=1, workers=1, max_duration_s=20)
    return out


@pytest.fixture(scope="module")
def store(demo, tmp_path_factory):
    st = tmp_path_factory.mktemp("store")
    report = ingest_tree(demo / "raw", st)
    return st, report


def route_pose(route: dict, t_s: np.ndarray) -> np.ndarray:
    """Independent evaluation of the sidecar's unicycle route at times t_s (seconds from start)."""
    starts = np.asarray(route["t_start_s"])
    out = np.zeros((len(t_s), 3))
    for j, t in enumerate(np.asarray(t_s, dtype=float)):
        i = max(0, int(np.searchsorted(starts, t, side="right")) - 1)
        x0, y0, a0 = route["pose0"][i]
        v, w = route["v_mps"][i], route["w_radps"][i]
        tau = min(max(t - starts[i], 0.0), route["duration_s"][i])
        if abs(w) < 1e-12:
            out[j] = (x0 + v * tau * math.cos(a0), y0 + v * tau * math.sin(a0), a0)
        else:
            a = a0 + w * tau
            out[j] = (x0 + v / w * (math.sin(a) - math.sin(a0)), y0 - v / w * (math.cos(a) - math.cos(a0)), a)
    out[:, 2] = wrap(out[:, 2])
    return out


def _gt(demo: Path, source: str, recording_id: str) -> dict:
    rel = Path(recording_id).relative_to(source)
    return json.loads((demo / "ground_truth" / source / rel.with_suffix(".json")).read_text())


def test_every_recording_is_detected_and_ingested(demo, store):
    _, report = store
    found = detect_sources(demo / "raw")
    assert set(found) == {"go_stanford", "recon", "scand", "huron", "tartan_drive"}
    status = {r.recording_id: r for r in report.recordings}
    assert len(status) == sum(len(v) for v in found.values())
    failed = {r.recording_id: r.error for r in report.failed}
    # exactly the two broken-on-purpose recordings fail, each with a one-line reason
    assert set(failed) == {
        "go_stanford/sim2h_0_1",
        "recon/recon_release/jackal_2019-08-08-09-30-00_0_r00.hdf5",
    }
    assert "no traj_data.pkl" in failed["go_stanford/sim2h_0_1"]
    assert "not an HDF5 file" in next(v for k, v in failed.items() if k.startswith("recon"))
    for r in report.recordings:
        if r.status != "failed":
            assert r.status == "written" and r.trajectories >= 1 and r.frames >= 4, r
    assert report.exit_code == 4
    assert json.loads((store[0] / "_report.json").read_text())["totals"]["failed"] == 2


def test_ids_follow_reference_naming(store):
    trajs = table_to_trajectories(read_table(store[0], "trajectories"))
    prefixes = {
        "scand": "random_mdps_A_",
        "huron": ("Feb-21-2023-demo1_0000000", "Mar-03-2023-demo2_00000001_"),
        "tartan_drive": "20210902_heightmaps_1_20210902_",
        "recon": "jackal_2019-08-0",
        "go_stanford": "no1vc_",
    }
    for t in trajs:
        assert t.traj_id.startswith(prefixes[t.source]), t.traj_id
        if t.source in ("recon", "go_stanford") and t.segment_index == 0:
            assert t.traj_id == Path(t.recording_id).stem  # the reference id: bare stem / folder
        else:
            assert t.traj_id.endswith(f"_{t.segment_index}")
        assert len(t) >= IngestConfig().min_steps + 1


def test_poses_match_ground_truth_route(demo, store):
    trajs = table_to_trajectories(read_table(store[0], "trajectories"))
    assert trajs
    for t in trajs:
        gt = _gt(demo, t.source, t.recording_id)
        route, start = gt["route"], gt["start_ns"]
        t_s = (t.t_ns - (start if t.source in ODOM_HZ else 0)) / 1e9
        if t.source not in ODOM_HZ:  # rows at exactly 4 Hz: the pose IS the route at the row time
            want = route_pose(route, t_s)
            assert np.allclose(t.xy_m, want[:, :2], atol=1e-6), t.traj_id
            assert np.allclose(wrap(t.yaw_rad - want[:, 2]), 0, atol=1e-6), t.traj_id
            continue
        # bags: latest-before odometry, i.e. the route at some odometry stamp within one period
        # (plus jitter) before the sample time; yaw includes the source's offset and is wrapped
        lag = 1.5 / ODOM_HZ[t.source]
        for k in range(len(t)):
            window = np.linspace(t_s[k] - lag, t_s[k], 301)
            cand = route_pose(route, window)
            d = np.hypot(*(cand[:, :2] - t.xy_m[k]).T)
            j = int(np.argmin(d))
            assert d[j] < 2e-3, (t.traj_id, k, d[j])
            assert abs(float(wrap(cand[j, 2] - t.yaw_rad[k]))) < 2e-2, (t.traj_id, k)
        assert np.all((t.yaw_rad > -math.pi) & (t.yaw_rad <= math.pi))


def test_kept_steps_move_forward(store):
    for t in table_to_trajectories(read_table(store[0], "trajectories")):
        d = np.diff(t.xy_m, axis=0)
        fwd = d[:, 0] * np.cos(t.yaw_rad[:-1]) + d[:, 1] * np.sin(t.yaw_rad[:-1])
        assert np.all(fwd >= 1e-5), t.traj_id


def test_huron_duplicates_counted(store):
    trajs = [t for t in table_to_trajectories(read_table(store[0], "trajectories")) if t.source == "huron"]
    assert sum(t.duplicate_frames for t in trajs) > 0
    steps = sum(len(t) - 1 for t in trajs)
    # a ~3 Hz camera on a 4 Hz grid: about one step in four repeats the previous frame
    assert 0.12 < sum(t.duplicate_frames for t in trajs) / steps < 0.4
    for t in trajs:
        # a repeated camera message gives byte-identical frames (identical renders may add more)
        same = sum(a == b for a, b in zip(t.frames_jpeg, t.frames_jpeg[1:], strict=False))
        assert same >= t.duplicate_frames


def test_ros1_and_ros2_copies_give_identical_trajectories(demo):
    bag = demo / "raw" / "scand" / "random_mdps" / "A_Jackal_Speedway_Fri_Oct_29_12.bag"
    ref, _ = ingest_recording(bag, "scand")
    assert ref
    for fmt in ("sqlite3", "mcap"):
        copy = demo / "ros2" / "scand" / fmt / "random_mdps" / "A_Jackal_Speedway_Fri_Oct_29_12"
        got, _ = ingest_recording(copy, "scand")
        assert [t.traj_id for t in got] == [t.traj_id for t in ref]
        for a, b in zip(ref, got, strict=True):
            assert np.array_equal(a.t_ns, b.t_ns) and np.array_equal(a.xy_m, b.xy_m)
            assert np.array_equal(a.yaw_rad, b.yaw_rad) and a.frames_jpeg == b.frames_jpeg


def test_one_and_two_workers_write_identical_stores(demo, store, tmp_path):
    st1, _ = store
    st2 = tmp_path / "st2"
    ingest_tree(
        demo / "raw", st2, sources=["scand", "recon", "go_stanford"], executor=ExecutorConfig(workers=2)
    )
    files2 = sorted(p.relative_to(st2) for p in st2.rglob("*.parquet"))
    assert files2 and all((st1 / f).is_file() for f in files2)
    for f in files2:
        assert (st1 / f).read_bytes() == (st2 / f).read_bytes(), f


def test_rerun_is_resumable(demo, tmp_path):
    st = tmp_path / "st"
    first = ingest_tree(demo / "raw", st, sources=["go_stanford", "recon"])
    parts = sorted(st.rglob("*.parquet"))
    stamp = {p: p.stat().st_mtime_ns for p in parts}
    again = ingest_tree(demo / "raw", st, sources=["go_stanford", "recon"])
    assert {r.status for r in again.recordings} == {"cached", "failed"}
    assert [r.frames for r in again.recordings] == [r.frames for r in first.recordings]
    assert all(p.stat().st_mtime_ns == stamp[p] for p in parts)
    # a changed config redoes everything; the part records the resolved config and input fingerprint
    third = ingest_tree(demo / "raw", st, sources=["go_stanford"], config=IngestConfig(min_steps=5))
    assert {r.status for r in third.recordings} == {"written", "failed"}
    meta = read_meta(next((st / "go_stanford").glob("*.parquet")))
    assert meta["config"]["min_steps"] == 5 and meta["stage"] == "ingest"
    assert next(iter(meta["inputs"].values())).startswith("stat:")
    # no temporary files are left behind
    assert not [p for p in st.rglob("*") if p.name.startswith(".")]


def test_part_files_are_plain_trajectory_tables(store):
    st, _ = store
    for f in st.rglob("*.parquet"):
        assert f.parent.parent == st and f.parent.name in (
            "go_stanford",
            "recon",
            "scand",
            "huron",
            "tartan_drive",
        )
        assert pq.read_schema(f).names[0] == "traj_id"


def test_every_demo_frame_decodes_to_its_declared_size(store):
    """The store invariant over every demo recording (HuRoN and SCAND Jackal frames are 2x the output)."""
    from lcvn_bench.streams.frame_check import check_store

    st, report = store
    assert check_store(st, decode=True) == sum(r.frames for r in report.recordings)
    sizes = {(t.width, t.height) for t in table_to_trajectories(read_table(st, "trajectories"))}
    assert sizes == {(IngestConfig().width, IngestConfig().height)}
