"""Kill the build with SIGKILL mid-stage (at several points, one after the other) and resume: the result
is the same as an uninterrupted build's, nothing lost or duplicated, no staging leftovers; and the
split manifests do not depend on the worker count."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from lcvn_bench.builder.compare import output_digests
from lcvn_bench.builder.pipeline import run_build
from lcvn_bench.builder.stages import BuildConfig

pytestmark = pytest.mark.slow


def _cmd(raw: Path, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-c",
        "from lcvn_bench.cli.main import main; main()",
        "build-dataset",
        "--raw",
        str(raw),
        "--out",
        str(out),
        *extra,
    ]


def _env(**kw: str) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("LCVN_BENCH_BUILD_KILL", None)
    env.update(kw)
    return env


def _kill_when(cmd: list[str], ready, timeout_s: float = 240) -> None:
    """Start the build and SIGKILL it as soon as ``ready()`` holds."""
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    try:
        while not ready():
            assert proc.poll() is None, "the build finished before it could be killed"
            assert time.monotonic() - t0 < timeout_s
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()


def test_kill_and_resume_gives_the_uninterrupted_result(tmp_path):
    from lcvn_bench.demo.tree import write_demo_tree

    write_demo_tree(tmp_path / "tree", seed=2, workers=1, max_duration_s=8.0)
    raw = tmp_path / "tree" / "raw"
    ref = tmp_path / "ref"
    ref_report = run_build(BuildConfig(out=str(ref), raw=str(raw), workers=1))
    want = output_digests(ref)

    wd = tmp_path / "wd"
    stamps = wd / "stamps"
    # 1. mid-ingest: some part files written, the stage not finished
    _kill_when(_cmd(raw, wd, "-j", "1"), lambda: len(list((wd / "01_trajectories").rglob("*.parquet"))) >= 3)
    assert not (stamps / "ingest.json").exists()
    # 2. landmarks written, its stamp not yet (the hook SIGKILLs the process there)
    r = subprocess.run(
        _cmd(raw, wd, "-j", "2"),
        env=_env(LCVN_BENCH_BUILD_KILL="landmarks:before-stamp"),
        capture_output=True,
        text=True,
    )
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    assert (wd / "03_drafts" / "landmarks.parquet").is_file() and not (stamps / "landmarks.json").exists()
    assert (stamps / "segment.json").is_file()
    # 3. mid-export: shards staged in hidden folders, nothing swapped in
    r = subprocess.run(
        _cmd(raw, wd, "-j", "2"), env=_env(LCVN_BENCH_BUILD_KILL="export:mid"), capture_output=True, text=True
    )
    assert r.returncode == -signal.SIGKILL, r.stderr[-2000:]
    assert (wd / ".06_dataset.staging").is_dir() and not (wd / "06_dataset").exists()
    # 4. resume to the end, with another worker count
    r = subprocess.run(_cmd(raw, wd, "-j", "2"), env=_env(), capture_output=True, text=True)
    # the exit code of the uninterrupted build: 4 when the demo's broken recordings are in the tree
    assert r.returncode == ref_report.exit_code, r.stderr[-2000:]
    assert "dataset:" in r.stdout and "up to date, skipped" in r.stderr  # finished stages were not redone
    assert output_digests(wd) == want
    hidden = [p for p in wd.rglob(".*") if p.name != ".lock"]
    assert not hidden, hidden  # no staging folder or temporary file of a killed run is left
    for split in ("train", "val_seen", "val_unseen", "test"):
        assert (wd / "05_splits" / f"{split}.txt").read_bytes() == (
            ref / "05_splits" / f"{split}.txt"
        ).read_bytes()
