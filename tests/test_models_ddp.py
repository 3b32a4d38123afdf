"""Two gloo processes under torchrun against one process at the same global batch (CPU)."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch")
from test_baselines_data import make_dataset

pytestmark = [pytest.mark.models, pytest.mark.slow]

STEPS = 6
ARGS = ["train", "wm", "--preset", "tiny", "--max-steps", str(STEPS), "--batch-size", "8", "--log-every", "1",
        "--option", "text_encoder=hashing", "--option", "text_dim=32"]  # fmt: skip


def _losses(run: Path) -> list[float]:
    with open(run / "log.csv", newline="") as f:
        return [float(r["loss"]) for r in csv.DictReader(f)]


def _env(tmp_path: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")}
    return {**env, "OMP_NUM_THREADS": "1", "MASTER_ADDR": "127.0.0.1", "HOME": str(tmp_path)}


def test_torchrun_two_processes_match_one_and_write_once(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "ds")
    one, two = tmp_path / "one", tmp_path / "two"
    base = [sys.executable, "-m", "lcvn_bench.cli.main", *ARGS, "--dataset", str(data)]
    env = _env(tmp_path)
    r1 = subprocess.run([*base, "--out", str(one)], capture_output=True, text=True, env=env, timeout=900)
    assert r1.returncode == 0, r1.stderr[-2000:]
    torchrun = shutil.which("torchrun", path=str(Path(sys.executable).parent)) or "torchrun"
    r2 = subprocess.run(
        [torchrun, "--nproc-per-node", "2", "--master-port", "29517", "-m", "lcvn_bench.cli.main",
         *ARGS, "--dataset", str(data), "--out", str(two)],
        capture_output=True, text=True, env=_env(tmp_path), timeout=900,
    )  # fmt: skip
    assert r2.returncode == 0, r2.stderr[-3000:]
    # rank 0 alone writes: one log row per step, one model folder, no second run folder or rank file
    a, b = _losses(one), _losses(two)
    assert len(a) == len(b) == STEPS
    assert (two / "model" / "model.safetensors").is_file() and (two / "checkpoint" / "trainer.json").is_file()
    assert sorted(p.name for p in two.iterdir()) == sorted(p.name for p in one.iterdir())
    # The same data and weights at every step: rank 0 draws the single process's noise for its half
    # of the batch, rank 1 its own for the other half, so the losses agree up to the noise of half a
    # batch of 8 (the first step's weights are equal; a per-rank loss of a different batch would be
    # off by far more after the first steps)
    assert abs(a[0] - b[0]) <= 0.35 * a[0], (a, b)
    assert abs(sum(a) - sum(b)) <= 0.25 * sum(a), (a, b)
