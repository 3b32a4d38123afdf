"""Stages stay linear in the data: throughput does not fall with the size of the store, and the
streaming paths hold their bounds (a quadratic step or an unbounded buffer cannot come back)."""

from __future__ import annotations

import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from lcvn_bench.annotate.drafting import annotate_segments, journal_dir
from lcvn_bench.dataset.synthetic import write_scale_cuts, write_scale_store
from lcvn_bench.tables import read_table, table_files


def _inputs(root: Path, n: int) -> tuple[Path, Path, Path]:
    """A store of ``n`` trajectories, one segment per trajectory, and a landmark every 4th frame."""
    info = write_scale_store(root / "store", n, frames_per_traj=24, seed=n)
    assert info["trajectories"] == n
    assert write_scale_cuts(root / "store", root / "seg.parquet", root / "lm.parquet") == n
    return root / "store", root / "seg.parquet", root / "lm.parquet"


def _items_per_s(root: Path, n: int, repeats: int = 2) -> float:
    store, seg, lm = _inputs(root, n)
    best = 0.0
    for k in range(repeats):
        out = root / f"ins{k}.parquet"
        t0 = time.perf_counter()
        rep = annotate_segments(store, seg, out, landmarks_path=lm, config=_config())
        seconds = time.perf_counter() - t0
        assert rep.drafted == 3 * n == read_table(out, "instructions").num_rows
        best = max(best, rep.drafted / seconds)  # whole stage: reading, drafting, QA, merge, write
    return best


def _config():  # checkpoints as often as a real run at full size makes them, relative to its length
    from lcvn_bench.annotate.drafting import DraftConfig

    return DraftConfig(checkpoint_every=5)


@pytest.mark.slow
def test_annotate_throughput_does_not_fall_with_n(tmp_path):
    small = _items_per_s(tmp_path / "small", 500)
    large = _items_per_s(tmp_path / "large", 2000)
    assert large * 1.5 >= small, f"items/s fell from {small:.0f} at 500 to {large:.0f} at 2,000 trajectories"


def test_annotate_checkpoints_are_parts_and_a_killed_run_keeps_them(tmp_path, monkeypatch):
    store, seg, lm = _inputs(tmp_path, 40)
    out = tmp_path / "ins.parquet"
    import lcvn_bench.annotate.drafting as dr

    written: list[int] = []
    real_flush = dr._Journal.flush

    def flush_then_die(self):
        real_flush(self)
        written.append(self.parts)
        if self.parts == 2:
            raise KeyboardInterrupt  # killed after two checkpoints

    monkeypatch.setattr(dr._Journal, "flush", flush_then_die)
    with pytest.raises(KeyboardInterrupt):
        annotate_segments(
            store, seg, out, landmarks_path=lm, batch_size=2, config=dr.DraftConfig(checkpoint_every=3)
        )
    parts = table_files(journal_dir(out))
    assert not out.exists() and len(parts) == 2
    # each checkpoint holds only its own rows (3 batches x 2 segments x 3 styles), never the whole table
    assert [pq.read_metadata(p).num_rows for p in parts] == [18, 18]
    monkeypatch.setattr(dr._Journal, "flush", real_flush)
    rep = annotate_segments(
        store, seg, out, landmarks_path=lm, batch_size=2, config=dr.DraftConfig(checkpoint_every=3)
    )
    assert rep.kept_unchanged == 36 and rep.drafted == 3 * 40 - 36
    assert read_table(out, "instructions").num_rows == 120 and not journal_dir(out).exists()


def test_export_streams_row_groups_into_bounded_shards(tmp_path):
    """Shards are written a row group (16 rows) at a time and roll over at ``shard_max_bytes``; the
    private manifest's frames sidecar is streamed, and every trajectory's frames match its digest."""
    from lcvn_bench.dataset.export import ExportConfig, export_dataset
    from lcvn_bench.dataset.rows import read_split, shard_files
    from lcvn_bench.dataset.splits import split_stage
    from lcvn_bench.dataset.synthetic import write_synthetic_build
    from lcvn_bench.records import SPLITS
    from lcvn_bench.scoring.manifest import gt_jpeg_frames, load_manifest, sidecar_path

    recs = [(src, f"{src}/r{k}", 6) for src in ("recon", "scand", "tartan_drive") for k in range(8)]
    p = write_synthetic_build(tmp_path / "in", recs, frames_per_traj=12)
    split_stage(p["segments"], tmp_path / "splits")
    cfg = ExportConfig(shard_max_bytes=20_000, lcvn_folders=False)
    rep = export_dataset(p["store"], p["segments"], p["instructions"], tmp_path / "splits", tmp_path / "ds",
                         private_dir=tmp_path / "priv", config=cfg)  # fmt: skip
    frame_bytes = max(len(f) for t in read_split(tmp_path / "ds", "train") for f in t.frames_jpeg)
    for split in SPLITS:
        shards = shard_files(tmp_path / "ds", split)
        assert len(shards) == rep.splits[split]["shards"]
        rows = 0
        for f in shards:
            md = pq.read_metadata(f)
            groups = [md.row_group(i).num_rows for i in range(md.num_row_groups)]
            assert max(groups) <= 16
            rows += md.num_rows
            frames = pq.read_table(f, columns=["frames"]).column("frames").to_pylist()
            size = sum(len(x["bytes"]) for t in frames for x in t)
            assert size < cfg.shard_max_bytes + 16 * 12 * frame_bytes  # at most one row group over
        assert rows == rep.splits[split]["rows"]
    assert rep.splits["train"]["shards"] > 1
    man = load_manifest(tmp_path / "priv" / "test_manifest.json")
    side = pq.read_table(sidecar_path(tmp_path / "priv" / "test_manifest.json"))
    assert side.column("trajectory_id").to_pylist() == sorted(man["trajectories"])
    for tid in man["trajectories"]:
        assert len(gt_jpeg_frames(man, tid)) == man["trajectories"][tid]["n_jpeg_frames"]  # digest checked


def test_landmarks_colour_pass_in_parallel_gives_the_same_table(tmp_path):
    from lcvn_bench.annotate.landmarks import landmarks_store
    from lcvn_bench.executor import ExecutorConfig

    write_scale_store(tmp_path / "store", 40, frames_per_traj=12, per_recording=8)
    one = landmarks_store(tmp_path / "store", tmp_path / "one.parquet")
    two = landmarks_store(tmp_path / "store", tmp_path / "two.parquet", executor=ExecutorConfig(workers=2))
    assert one.trajectories == two.trajectories == 40 and one.rows == two.rows > 0
    assert read_table(tmp_path / "one.parquet", "landmarks").equals(
        read_table(tmp_path / "two.parquet", "landmarks")
    )


def test_grouped_rows_give_each_keys_rows_in_table_order():
    import pyarrow as pa

    from lcvn_bench.tables import GroupedRows

    t = pa.table({"k": ["b", "a", "b", "c", "a"], "v": [1, 2, 3, 4, 5]})
    g = GroupedRows(t, "k")
    assert g.keys() == ["b", "a", "c"] and len(g) == 3 and g.num_rows == 5
    assert g.get("b") == [{"k": "b", "v": 1}, {"k": "b", "v": 3}]
    assert g.get("a") == [{"k": "a", "v": 2}, {"k": "a", "v": 5}]
    assert g.get("z", []) == [] and "z" not in g and g.position("c") == 2
    empty = GroupedRows(t.slice(0, 0), "k")
    assert len(empty) == 0 and empty.get("a") is None


def test_tables_without_frames_have_few_row_groups(tmp_path):
    """An open Parquet footer costs memory per row group: frame tables keep 16-row groups (a reader
    holds one), tables of small rows (landmarks here) whole ``ROW_GROUP``s; written whole or in
    pieces of whole row groups, the same file."""
    import pyarrow as pa

    from lcvn_bench.tables import FRAME_ROW_GROUP, ROW_GROUP, TableWriter, write_table

    write_scale_store(tmp_path / "store", 40, frames_per_traj=12, per_recording=40)
    write_scale_cuts(tmp_path / "store", tmp_path / "seg.parquet", tmp_path / "lm.parquet")
    (store,) = table_files(tmp_path / "store")
    md = pq.read_metadata(store)
    assert [md.row_group(i).num_rows for i in range(md.num_row_groups)] == [FRAME_ROW_GROUP] * 2 + [8]
    lm = read_table(tmp_path / "lm.parquet", "landmarks")
    big = pa.concat_tables([lm] * (ROW_GROUP // lm.num_rows + 2))
    assert big.num_rows > ROW_GROUP
    write_table(big, tmp_path / "whole.parquet", "landmarks")
    md = pq.read_metadata(tmp_path / "whole.parquet")
    groups = [md.row_group(i).num_rows for i in range(md.num_row_groups)]
    assert groups == [ROW_GROUP, big.num_rows - ROW_GROUP]
    w = TableWriter(tmp_path / "pieces.parquet", "landmarks", as_write_table=True)
    w.write(big.slice(0, ROW_GROUP))
    w.write(big.slice(ROW_GROUP))
    w.close()
    assert (tmp_path / "pieces.parquet").read_bytes() == (tmp_path / "whole.parquet").read_bytes()
