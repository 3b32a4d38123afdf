"""Errors, optional imports, stage tables and the executor."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from lcvn_bench import tables
from lcvn_bench.errors import MissingDependencyError, Problem, StoreError, UsageError, ValidationFailed
from lcvn_bench.executor import ExecutorConfig, map_ordered
from lcvn_bench.optional import available, require
from lcvn_bench.records import Trajectory


def _traj(i: int) -> Trajectory:
    n = 3 + i
    return Trajectory(
        traj_id=f"random_mdps_bag_{i}",
        source="scand",
        recording_id="scand/random_mdps/bag.bag",
        segment_index=i,
        t_ns=np.arange(n) * 250_000_000,
        xy_m=np.stack([np.arange(n) * 0.4, np.zeros(n)], axis=1),
        yaw_rad=np.zeros(n),
        frames_jpeg=[bytes([i, k]) for k in range(n)],
        width=160,
        height=120,
        step_scale_m=0.38,
        extra={"image_topic": "/image_raw/compressed"},
    )


def test_require_names_the_extra() -> None:
    with pytest.raises(MissingDependencyError, match=r"lcvn-bench\[scale\]"):
        require("surely_not_a_module_xyz", extra="scale")
    assert available("json") and not available("surely_not_a_module_xyz")


def test_trajectory_rejects_ragged_fields() -> None:
    with pytest.raises(ValueError, match="one entry per frame"):
        Trajectory("t", "scand", "r", 0, [1, 2], [[0, 0]], [0, 0], [b"", b""], 1, 1, 0.38)


def test_tables_round_trip_with_provenance(tmp_path) -> None:
    trajs = [_traj(0), _traj(1)]
    path = tables.write_table(
        tables.trajectories_to_table(trajs),
        tmp_path / "part.parquet",
        "trajectories",
        tables.provenance("ingest", {"rate_hz": 4.0}, {"bag": "abc"}),
    )
    meta = tables.read_meta(path)
    assert meta["kind"] == "trajectories" and meta["schema_version"] == 1
    assert meta["config"] == {"rate_hz": 4.0} and meta["inputs"] == {"bag": "abc"}
    back = tables.table_to_trajectories(tables.read_table(tmp_path, "trajectories"))
    assert [t.traj_id for t in back] == [t.traj_id for t in trajs]
    np.testing.assert_array_equal(back[1].xy_m, trajs[1].xy_m)
    assert back[1].frames_jpeg == trajs[1].frames_jpeg and back[1].extra == trajs[1].extra
    assert not list(tmp_path.glob(".*.tmp")), "atomic write left a temp file"


def test_read_table_rejects_other_kinds_and_versions(tmp_path) -> None:
    tables.write_table(tables.trajectories_to_table([_traj(0)]), tmp_path / "a.parquet", "trajectories")
    with pytest.raises(StoreError, match="expected 'segments'"):
        tables.read_table(tmp_path / "a.parquet", "segments")
    t = pq.read_table(tmp_path / "a.parquet")
    meta = {tables.META_KEY: json.dumps({"kind": "trajectories", "schema_version": 99}).encode()}
    pq.write_table(t.replace_schema_metadata(meta), tmp_path / "b.parquet")
    with pytest.raises(StoreError, match="schema v99"):
        tables.read_table(tmp_path / "b.parquet", "trajectories")
    pq.write_table(pa.table({"x": [1]}), tmp_path / "c.parquet")
    with pytest.raises(StoreError, match="not a table written by lcvn-bench"):
        tables.read_table(tmp_path / "c.parquet", "trajectories")
    with pytest.raises(StoreError, match="no such table"):
        tables.read_table(tmp_path / "missing", "trajectories")


def test_write_table_rejects_a_wrong_schema(tmp_path) -> None:
    with pytest.raises(StoreError, match="does not match schema"):
        tables.write_table(pa.table({"segment_id": ["a"]}), tmp_path / "s.parquet", "segments")


def _square(x: int) -> int:
    return x * x


def test_map_ordered_is_identical_for_any_worker_count() -> None:
    items = list(range(7))
    one = list(map_ordered(_square, items, ExecutorConfig(workers=1)))
    two = list(map_ordered(_square, items, ExecutorConfig(workers=2)))
    assert one == two == [x * x for x in items]
    with pytest.raises(UsageError):
        ExecutorConfig(kind="dask")


def test_validation_failed_lists_every_problem_with_its_place() -> None:
    err = ValidationFailed(
        "preds.jsonl",
        [Problem("E_JSON", "invalid JSON", line=3, path="$"), Problem("E_ID", "unknown id", 4, "x#concise")],
        total=5,
    )
    text = str(err)
    assert "5 problem(s)" in text and "preds.jsonl:3" in text and "id=x#concise" in text
    assert "and 3 more" in text and err.exit_code == 2


def test_clock_honours_source_date_epoch(monkeypatch) -> None:
    from lcvn_bench.clock import utc_now_iso

    monkeypatch.setenv("SOURCE_DATE_EPOCH", "0")
    assert utc_now_iso() == "1970-01-01T00:00:00Z"
    monkeypatch.delenv("SOURCE_DATE_EPOCH")
    assert utc_now_iso().endswith("Z") and utc_now_iso() >= "2024"
