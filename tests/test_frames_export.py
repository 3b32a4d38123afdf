"""The frame invariant on a whole demo build: its store and every exported frame, and export refusing
a store whose frames do not match their declared size."""

from __future__ import annotations

import pytest

from lcvn_bench.errors import StoreError
from lcvn_bench.streams.frame_check import check_exported_rows, check_store

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from lcvn_bench.builder.pipeline import run_build
    from lcvn_bench.builder.stages import BuildConfig
    from lcvn_bench.demo.tree import write_demo_tree

    out = tmp_path_factory.mktemp("demo")
    write_demo_tree(out / "tree", seed=0, scale=1, workers=1, max_duration_s=5.0)
    wd = out / "w"
    run_build(BuildConfig(out=str(wd), raw=str(out / "tree" / "raw")))
    return wd


def test_demo_store_and_export_frames_are_the_declared_size(built):
    import pyarrow.parquet as pq

    from lcvn_bench.dataset.rows import shard_files
    from lcvn_bench.records import SPLITS
    from lcvn_bench.tables import read_table, table_to_trajectories

    assert check_store(built / "01_trajectories") > 0
    trajs = table_to_trajectories(read_table(built / "01_trajectories", "trajectories"))
    sizes = {(t.width, t.height) for t in trajs}
    assert len(sizes) == 1
    w, h = sizes.pop()
    n = 0
    for split in SPLITS:
        for shard in shard_files(built / "06_dataset", split):
            n += check_exported_rows(pq.read_table(shard).to_pylist(), w, h, str(shard))
    assert n > 0


def test_export_refuses_a_frame_of_the_wrong_size(tmp_path):
    import cv2
    import numpy as np

    from lcvn_bench.dataset.export import export_dataset
    from lcvn_bench.dataset.splits import split_stage
    from lcvn_bench.dataset.synthetic import write_synthetic_build
    from lcvn_bench.tables import (
        read_meta,
        read_table,
        table_files,
        table_to_trajectories,
        trajectories_to_table,
        write_table,
    )

    p = write_synthetic_build(tmp_path / "in")
    part = table_files(p["store"])[0]
    trajs = table_to_trajectories(read_table(part, "trajectories"))
    t = trajs[0]
    _, buf = cv2.imencode(".jpg", np.zeros((t.height * 2, t.width * 2, 3), np.uint8))
    t.frames_jpeg[0] = buf.tobytes()  # what the old ingest stored for 2x frames
    meta = read_meta(part)
    write_table(
        trajectories_to_table(trajs),
        part,
        "trajectories",
        {k: v for k, v in meta.items() if k not in ("kind", "schema_version")},
    )
    split_stage(p["segments"], tmp_path / "05", instructions_path=p["instructions"])
    with pytest.raises(
        StoreError, match=rf"{t.width * 2}x{t.height * 2} pixels, declared {t.width}x{t.height}"
    ):
        export_dataset(p["store"], p["segments"], p["instructions"], tmp_path / "05", tmp_path / "06")
    assert not (tmp_path / "06").exists()  # nothing half-written
