"""The demo world, its renderer, routes and the demo tree."""

from __future__ import annotations

import json
import math
import pickle
from pathlib import Path

import h5py
import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from typer.testing import CliRunner

from lcvn_bench.cli.main import app
from lcvn_bench.demo.render import CameraConfig, Renderer
from lcvn_bench.demo.routes import PROFILES, make_log, make_recording, make_route
from lcvn_bench.demo.tree import write_demo_tree
from lcvn_bench.demo.world import (
    FLOOR_RGB,
    LANDMARK_PALETTE,
    SKY_HORIZON_RGB,
    SKY_TOP_RGB,
    WALL_RGB,
    Landmark,
    World,
)
from lcvn_bench.records import MEAN_STEP_M, SOURCES


def _world(landmarks: list[Landmark], walls: list[tuple[float, float, float, float]]) -> World:
    seg = [np.asarray(walls, float).reshape(-1, 4)] + [lm.segments() for lm in landmarks]
    rgb = [np.tile(np.asarray(WALL_RGB, np.uint8), (len(walls), 1))]
    rgb += [np.tile(np.asarray(lm.rgb, np.uint8), (4, 1)) for lm in landmarks]
    hgt = [np.full(len(walls), 3.0)] + [np.full(4, lm.height_m) for lm in landmarks]
    wall = [np.ones(len(walls), bool)] + [np.zeros(4, bool) for _ in landmarks]
    return World(
        np.concatenate(seg), np.concatenate(rgb), np.concatenate(hgt), np.concatenate(wall), landmarks
    )


def _near(img: np.ndarray, rgb: tuple[int, int, int]) -> np.ndarray:
    """Pixels whose colour is a (darkened) copy of ``rgb``: residual after the best brightness scale."""
    c = np.asarray(rgb, float)
    p = img.reshape(-1, 3).astype(float)
    s = np.clip(p @ c / (c @ c), 0.65, 1.05)  # renderer shading stays within this range
    return (np.abs(p - s[:, None] * c).max(axis=1) < 14).reshape(img.shape[:2])


def _crate(x: float, y: float) -> Landmark:
    return Landmark("crate_1", "red stall", (x, y), (1.0, 1.0), 2.0, LANDMARK_PALETTE["red stall"])


def test_palette_is_distinct_from_background_and_itself() -> None:
    colours = list(LANDMARK_PALETTE.values())
    background = [WALL_RGB, FLOOR_RGB, SKY_TOP_RGB, SKY_HORIZON_RGB]
    for i, a in enumerate(colours):
        for b in colours[i + 1 :] + background:
            assert np.abs(np.subtract(a, b)).max() >= 40, (a, b)
    assert {
        "red stall",
        "gray door",
        "white cabinet",
        "green tree",
        "glass office",
        "yellow sign",
        "blue bench",
        "brown crate",
    } <= set(LANDMARK_PALETTE)


def test_wall_grows_when_moving_towards_it() -> None:
    world = _world([], [(10.0, -20.0, 10.0, 20.0)])
    r = Renderer(world, CameraConfig(160, 120, hfov_deg=90))
    far, near = r.render(0.0, 0.0, 0.0), r.render(6.0, 0.0, 0.0)
    col = 80
    rows_far = _near(far, WALL_RGB)[:, col].sum()
    rows_near = _near(near, WALL_RGB)[:, col].sum()
    assert rows_near > 2 * rows_far > 0  # distance 10 m -> 4 m: 2.5x taller


def test_turning_left_shifts_scene_right() -> None:
    world = _world([_crate(8.0, 0.0)], [(30.0, -30.0, 30.0, 30.0)])
    r = Renderer(world, CameraConfig(160, 120, hfov_deg=90))
    cols = []
    for yaw in (0.0, 0.15, 0.3):
        mask = _near(r.render(0.0, 0.0, yaw), LANDMARK_PALETTE["red stall"])
        assert mask.sum() > 50
        cols.append(np.nonzero(mask)[1].mean())
    assert cols[0] == pytest.approx(79.5, abs=2)  # straight ahead: centred
    assert cols[0] < cols[1] < cols[2]


def test_floor_moves_with_the_camera() -> None:
    world = _world([], [(40.0, -40.0, 40.0, 40.0)])
    r = Renderer(world, CameraConfig(64, 48))
    a, b, c = r.render(0.1, 0.3, 0.0), r.render(0.6, 0.3, 0.0), r.render(0.1, 0.3, 0.0)
    assert not np.array_equal(a[24:], b[24:]) and np.array_equal(a, c)


def test_large_frames() -> None:
    rec = make_recording("scand", 0, 10.0, robot="spot", width=1280, height=720)
    assert rec.log.images[0].shape == (720, 1280, 3) and rec.log.images[0].dtype == np.uint8
    td = make_recording("tartan_drive", 0, 10.0, width=1024, height=512)
    assert td.log.images[0].shape == (512, 1024, 3)


def test_stops_are_near_visible_landmarks() -> None:
    rec = make_recording("recon", 3, 90.0)
    stops = rec.route.stops()
    assert stops and len(stops) == len(rec.stop_landmarks)
    r = Renderer(rec.world, CameraConfig(160, 120, hfov_deg=75, cam_height_m=0.5))
    seen = 0
    for (t0, _), lm_id in zip(stops, rec.stop_landmarks, strict=True):
        assert lm_id
        lm = rec.world.landmark(lm_id)
        img = r.render(*rec.route.pose_at(t0))
        seen += _near(img, lm.rgb).sum() > 30
    assert seen == len(stops)
    gt_stops: list[dict] = rec.ground_truth()["stops"]  # type: ignore[assignment]
    assert [s["landmark_id"] for s in gt_stops] == rec.stop_landmarks
    assert all(s["distance_m"] < 6 for s in gt_stops)


@pytest.mark.parametrize("source", SOURCES)
def test_mean_step_matches_source(source: str) -> None:
    for key in [k for k, p in PROFILES.items() if p.source == source]:
        route = make_route(PROFILES[key], seed=11, duration_s=150.0)
        xy = route.pose_at(np.arange(0.0, route.total_s, 0.25))[:, :2]
        step = np.linalg.norm(np.diff(xy, axis=0), axis=1).mean()
        assert step == pytest.approx(MEAN_STEP_M[source], rel=0.15), key
        assert {"straight", "left", "right", "pause", "reverse"} <= set(route.kinds)


def test_route_is_continuous() -> None:
    route = make_route(PROFILES["huron"], seed=2, duration_s=60.0)
    for t in route.t_start_s[1:]:
        a, b = route.pose_at(t - 1e-6), route.pose_at(t + 1e-6)
        assert np.hypot(*(a[:2] - b[:2])) < 1e-4 and abs(math.remainder(a[2] - b[2], 2 * math.pi)) < 1e-4
    t = np.arange(0, route.total_s, 0.05)
    p = route.pose_at(t)
    # Moving segments advance along the heading (forward) or against it (reverse).
    k = np.searchsorted(route.t_start_s, t, side="right") - 1
    inside = k[:-1] == k[1:]  # steps that stay within one primitive
    v = route.v_mps[k[:-1]]
    fwd = np.diff(p[:, 0]) * np.cos(p[:-1, 2]) + np.diff(p[:, 1]) * np.sin(p[:-1, 2])
    assert (fwd[inside & (v < 0)] < 0).all() and (fwd[inside & (v > 0)] > 0).all()
    assert (np.abs(fwd[inside & (v == 0)]) < 1e-12).all()


def test_same_seed_same_log() -> None:
    a, b = make_log("huron", 5, 6.0, 48, 36), make_log("huron", 5, 6.0, 48, 36)
    c = make_log("huron", 6, 6.0, 48, 36)
    np.testing.assert_array_equal(a.odom_xy_m, b.odom_xy_m)
    np.testing.assert_array_equal(a.image_t_ns, b.image_t_ns)
    assert all(np.array_equal(a.images[i], b.images[i]) for i in range(len(a.images)))
    assert not np.array_equal(a.odom_xy_m[-1], c.odom_xy_m[-1])


def test_tartan_drive_log_has_yaw_offset() -> None:
    rec = make_recording("tartan_drive", 1, 8.0, width=64, height=32)
    driving = rec.route.pose_at((rec.log.odom_t_ns - rec.start_ns) / 1e9)[:, 2]
    diff = np.angle(np.exp(1j * (rec.log.odom_yaw_rad - driving)))
    np.testing.assert_allclose(diff, -math.pi / 2, atol=1e-9)
    assert (rec.log.images[0][:2, :2] == (255, 0, 0)).all()


@pytest.fixture(scope="module")
def trees(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    """One short tree through the library, the same one through ``lcvn-bench demo``."""
    a, b = tmp_path_factory.mktemp("demo_a"), tmp_path_factory.mktemp("demo_b")
    manifest = write_demo_tree(a, seed=3, max_duration_s=5.0, workers=1)
    result = CliRunner().invoke(
        app, ["demo", str(b), "--seed", "3", "--max-seconds", "5", "--workers", "1"], standalone_mode=False
    )
    assert result.exit_code == 0, result.output
    assert "tartan_drive" in result.output and "wrote" in result.output
    return a, b, manifest


@pytest.mark.slow  # writes two short demo trees (~5-10 s)
def test_demo_tree_is_deterministic(trees) -> None:
    a, b, _ = trees
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert len(files) > 30
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for rel in files:
        assert (a / rel).read_bytes() == (b / rel).read_bytes(), rel


@pytest.mark.slow  # writes two short demo trees (~5-10 s)
def test_demo_tree_layout_and_quirks(trees) -> None:
    root, _, manifest = trees
    assert json.loads((root / "demo.json").read_text())["recordings"] == manifest["recordings"]
    assert {p.name for p in (root / "raw").iterdir()} == set(SOURCES)
    raw = root / "raw"
    assert len(list((raw / "scand" / "random_mdps").glob("*.bag"))) == 2
    assert list(raw.glob("huron/*/00000001.bag"))
    assert list(raw.glob("tartan_drive/20210902_heightmaps_1/20210902_*.bag"))
    # SCAND Jackal: empty /odom, early distractor.
    with AnyReader([next((raw / "scand" / "random_mdps").glob("A_Jackal_*.bag"))]) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        first_cam = min(
            t for _, t, _ in r.messages(connections=[c for c in r.connections if "camera" in c.topic])
        )
        assert counts["/odom"] == 0 and r.start_time < first_cam
    # ReCon: one file that is not HDF5, the others with extra groups.
    recon = sorted((raw / "recon" / "recon_release").glob("jackal_*.hdf5"))
    assert [h5py.is_hdf5(p) for p in recon].count(False) == 1
    with h5py.File(next(p for p in recon if h5py.is_hdf5(p))) as f:
        assert "collision" in f and "gps" in f
    # GO Stanford: one folder with yaw (T, 1), one without the pickle.
    shapes = []
    for d in sorted((raw / "go_stanford").iterdir()):
        pkl = d / "traj_data.pkl"
        shapes.append(pickle.loads(pkl.read_bytes())["yaw"].ndim if pkl.exists() else None)
    assert sorted(shapes, key=str) == sorted([1, 2, None], key=str)
    # ROS2 copies outside raw/, under random_mdps/ so trajectory ids match.
    assert list((root / "ros2" / "scand" / "sqlite3" / "random_mdps").glob("*/*.db3"))
    assert list((root / "ros2" / "scand" / "mcap" / "random_mdps").glob("*/*.mcap"))
    # Ground truth for every readable recording.
    for e in manifest["recordings"]:
        if "not_hdf5" in e["quirks"]:
            continue
        gt = json.loads((root / e["ground_truth"]).read_text())
        assert len(gt["samples"]["t_ns"]) == len(gt["samples"]["x_m"]) > 10 and gt["landmarks"]
        assert not e["ground_truth"].startswith("raw/")


def test_demo_tree_refuses_non_empty_dir(tmp_path: Path) -> None:
    (tmp_path / "x").write_text("x")
    from lcvn_bench.errors import UsageError

    with pytest.raises(UsageError):
        write_demo_tree(tmp_path)
