"""Manifests: building, exclusions, hashing, round trip, dataset reading (Parquet export and LCVN folders)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_scoring_support import synth_trajectories, write_dataset

from lcvn_bench import geometry
from lcvn_bench.errors import StoreError, UsageError
from lcvn_bench.records import BenchmarkTrajectory
from lcvn_bench.scoring.manifest import (
    build_manifest,
    episode_ids,
    gt_jpeg_frames,
    load_manifest,
    manifest_episodes,
    manifest_from_dataset,
    write_manifest,
)


def test_episodes_poses_actions_and_mean_steps() -> None:
    trajs = synth_trajectories(6, seed=3)
    m = build_manifest(trajs, "val_seen")
    assert episode_ids(m) == sorted(f"{t.id}#{s}" for t in trajs for s in t.instructions)
    for t in trajs:
        tr = m["trajectories"][t.id]
        xy, yaw = geometry.to_start_frame(t.xy_m, t.yaw_rad)
        assert np.array_equal(np.asarray(tr["xy_m"]), xy) and tr["xy_m"][0] == [0.0, 0.0]
        assert np.array_equal(np.asarray(tr["actions"]), geometry.agent_actions(xy, yaw))
    for src in ("recon", "scand"):
        steps = np.concatenate(
            [np.linalg.norm(np.diff(t.xy_m, axis=0), axis=1) for t in trajs if t.source == src]
        )
        assert m["mean_step_m"][src] == pytest.approx(steps.mean(), rel=1e-12)
    ep = next(manifest_episodes(m))
    assert ep.start_frame_jpeg == next(t for t in trajs if t.id == ep.trajectory_id).frames_jpeg[0]


def test_exclusions_are_listed_with_reasons() -> None:
    trajs = synth_trajectories(4, seed=1)
    bad = [
        BenchmarkTrajectory(
            "short", "recon", "r", "val_seen", np.zeros((1, 2)), np.zeros(1), [b"x"], 0.25, {"concise": "a"}
        ),
        BenchmarkTrajectory(
            "nanpose",
            "recon",
            "r",
            "val_seen",
            np.array([[0, 0], [np.nan, 1]]),
            np.zeros(2),
            [b"", b""],
            0.25,
            {"concise": "a"},
        ),
        BenchmarkTrajectory(
            "still",
            "recon",
            "r",
            "val_seen",
            np.ones((5, 2)),
            np.linspace(0, 1, 5),
            [b""] * 5,
            0.25,
            {"concise": "a"},
        ),
    ]
    m = build_manifest(trajs + bad, "val_seen")
    reasons = {e["id"]: e["reason"] for e in m["excluded"]}
    assert set(reasons) == {"short", "nanpose", "still"}
    assert (
        "fewer than 2" in reasons["short"]
        and "non-finite" in reasons["nanpose"]
        and "zero motion" in reasons["still"]
    )
    assert not any(e["trajectory"] in reasons for e in m["episodes"])


def test_roundtrip_hash_and_tamper_detection(tmp_path: Path) -> None:
    trajs = synth_trajectories(5, seed=2)
    m = build_manifest(trajs, "val_seen", other_split_ids={"test": ["a", "b"]})
    path = write_manifest(m, tmp_path / "m.json")
    back = load_manifest(path)
    assert back["sha256"] == m["sha256"] and back["other_split_ids"] == {"test": ["a", "b"]}
    assert gt_jpeg_frames(back, trajs[0].id) == trajs[0].frames_jpeg
    assert build_manifest(trajs, "val_seen", other_split_ids={"test": ["a", "b"]})["sha256"] == m["sha256"]
    doc = json.loads(path.read_text())
    doc["trajectories"][trajs[0].id]["xy_m"][1][0] += 1e-6
    path.write_text(json.dumps(doc))
    with pytest.raises(StoreError, match="SHA-256"):
        load_manifest(path)


def test_from_exported_dataset_dir(tmp_path: Path) -> None:
    write_dataset(tmp_path, "val_seen", synth_trajectories(4, seed=5))
    write_dataset(tmp_path, "test", synth_trajectories(3, seed=6, split="test"), answers=False)
    m = manifest_from_dataset(tmp_path, "val_seen")
    assert len(m["trajectories"]) == 4 and len(m["other_split_ids"]["test"]) == 3
    with pytest.raises(UsageError, match="--manifest"):
        manifest_from_dataset(tmp_path, "test")
    with pytest.raises(UsageError, match="no split"):
        manifest_from_dataset(tmp_path, "val_unseen")


def test_manifest_command_writes_a_loadable_manifest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from lcvn_bench.cli.main import main

    write_dataset(tmp_path / "ds", "val_seen", synth_trajectories(3, seed=7))
    with pytest.raises(SystemExit) as exc:
        main(
            [
                "manifest",
                "--dataset",
                str(tmp_path / "ds"),
                "--split",
                "val_seen",
                "--out",
                str(tmp_path / "m.json"),
            ]
        )
    assert exc.value.code == 0
    assert load_manifest(tmp_path / "m.json")["n_episodes"] == 1 + 2 + 3


def test_from_lcvn_folder_split(tmp_path: Path) -> None:
    from lcvn_bench.lcvn_folder import write_split

    val = synth_trajectories(3, seed=8)
    write_split(tmp_path, "val_seen", val)
    write_split(tmp_path, "train", synth_trajectories(2, seed=9, split="train"))
    m = manifest_from_dataset(tmp_path, "val_seen")
    assert sorted(m["trajectories"]) == sorted(t.id for t in val)
    assert len(m["other_split_ids"]["train"]) == 2
    ref = build_manifest(val, "val_seen")
    for tid, tr in ref["trajectories"].items():
        assert np.allclose(m["trajectories"][tid]["xy_m"], tr["xy_m"], atol=1e-9)
        assert gt_jpeg_frames(m, tid) == gt_jpeg_frames(ref, tid)
