"""--executor ray: ingest, segment, landmarks and annotate give the same tables as the process pool,
on a local Ray instance (what a cluster runs, with ray.init(address=...))."""

from __future__ import annotations

import pytest

from lcvn_bench.builder.compare import output_digests
from lcvn_bench.builder.pipeline import run_build
from lcvn_bench.builder.stages import BuildConfig

pytestmark = [pytest.mark.ray, pytest.mark.slow]


def test_ray_and_process_pool_give_identical_tables(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray")
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767225600")  # pinned clock: every column is compared
    from lcvn_bench.demo.tree import write_demo_tree

    write_demo_tree(tmp_path / "tree", seed=1, workers=1, max_duration_s=5.0)
    raw = str(tmp_path / "tree" / "raw")
    dirs = ("01_trajectories", "02_segments", "03_drafts")
    run_build(BuildConfig(out=str(tmp_path / "pool"), raw=raw, workers=2, until="annotate"))
    pool = output_digests(tmp_path / "pool", dirs, volatile=())
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        rep = run_build(
            BuildConfig(out=str(tmp_path / "ray"), raw=raw, workers=2, executor="ray", until="annotate")
        )
        assert ray.is_initialized()  # the build used the running instance and left it alone
    finally:
        ray.shutdown()
    assert [s.status for s in rep.stages] == ["ran"] * 4
    assert output_digests(tmp_path / "ray", dirs, volatile=()) == pool
    assert any(k.startswith("01_trajectories/") for k in pool) and "03_drafts/instructions.parquet" in pool
