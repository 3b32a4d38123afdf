"""The training-scale demo shares no trajectory with the default demo.

The bundled checkpoints learn from the training-scale demo's train split, and the default board
scores them on the default demo's splits: a default trajectory inside the training-scale tree would
make that board's entries not held out.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from lcvn_bench.demo.tree import DEFAULT_RECORDINGS, demo_recording, training_scale_plan, write_demo_tree
from lcvn_bench.hashing import sha256_file

_ROUTES = 8  # the training-scale demo of the docs (build-dataset --demo --routes 8)


def _broken(spec) -> bool:  # type: ignore[no-untyped-def]
    return bool({"not_hdf5", "no_pickle"} & set(spec.quirks))


def _pose_digest(index: int, spec, seed: int = 0) -> str:  # type: ignore[no-untyped-def]
    log = demo_recording(spec, index, seed).log  # full length; frames are rendered lazily
    h = hashlib.sha256()
    for a in (log.odom_t_ns, log.odom_xy_m, log.odom_yaw_rad):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _frame_digests(index: int, spec, seed: int = 0) -> set[str]:  # type: ignore[no-untyped-def]
    images = demo_recording(spec, index, seed).log.images
    return {
        hashlib.sha256(np.ascontiguousarray(images[i]).tobytes()).hexdigest() for i in (0, len(images) // 2)
    }


def test_no_seed_index_path_or_pose_sequence_of_the_default_tree_is_reused() -> None:
    default = training_scale_plan(1)
    train = training_scale_plan(_ROUTES)
    assert {i for i, _ in default}.isdisjoint(i for i, _ in train)
    default_ids = {(s.source, s.rel_path) for s in DEFAULT_RECORDINGS if not _broken(s)}
    assert default_ids.isdisjoint((s.source, s.rel_path) for _, s in train if not _broken(s))
    default_poses = {_pose_digest(i, s) for i, s in default if not _broken(s)}
    train_poses = [_pose_digest(i, s) for i, s in train if not _broken(s)]
    assert len(set(train_poses)) == len(train_poses)
    assert default_poses.isdisjoint(train_poses)


def test_no_frame_of_the_default_tree_is_rendered_again() -> None:
    default = set().union(*(_frame_digests(i, s) for i, s in training_scale_plan(1) if not _broken(s)))
    for i, s in training_scale_plan(2):
        if not _broken(s):
            assert default.isdisjoint(_frame_digests(i, s)), s.rel_path


def test_written_trees_share_no_raw_file(tmp_path: Path) -> None:
    # 6 s per recording keeps the two writes to seconds; the digests differ from the first frame on
    a = write_demo_tree(tmp_path / "default", max_duration_s=6.0, workers=1)
    b = write_demo_tree(tmp_path / "train", max_duration_s=6.0, workers=1, routes=2)

    def raw(m: dict, root: Path) -> dict[str, str]:  # type: ignore[type-arg]
        return {e["sha256"]: e["path"] for e in m["recordings"] if e["ground_truth"] and e["sha256"]}

    def folder_files(m: dict, root: Path) -> set[str]:  # type: ignore[type-arg]
        out = set()
        for e in m["recordings"]:
            p = root / e["path"]
            if e["ground_truth"] and p.is_dir():  # GO Stanford: a folder of JPEGs + a pose pickle
                # the frames; the 6-s pose pickle is left out: a route may open with the same straight
                # run (no odometry noise in this source), the full-length poses are compared above
                out |= {sha256_file(f) for f in p.rglob("*.jpg")}
        return out

    ra, rb = raw(a, tmp_path / "default"), raw(b, tmp_path / "train")
    assert ra and rb
    assert set(ra).isdisjoint(rb), [ra[d] for d in set(ra) & set(rb)]
    assert folder_files(a, tmp_path / "default").isdisjoint(folder_files(b, tmp_path / "train"))
