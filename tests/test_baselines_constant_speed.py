"""constant-speed: the training split's mean action for its median length, per source."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from test_baselines_data import make_dataset

from lcvn_bench.predictors.interface import EpisodeInput, TrainingSet, TrainingTrajectory
from lcvn_bench.predictors.registry import create_predictor
from lcvn_bench.predictors.runner import run_predictor
from lcvn_bench.predictors.training_set import load_training
from lcvn_bench.scoring.manifest import manifest_from_dataset
from lcvn_bench.scoring.validate import read_predictions


def _traj(tid: str, source: str, actions: list[list[float]]) -> TrainingTrajectory:
    a = np.asarray(actions, dtype=np.float64)
    n = len(a) + 1
    return TrainingTrajectory(tid, source, np.zeros((n, 2)), np.zeros(n), a, {})


def _episode(source: str) -> EpisodeInput:
    return EpisodeInput(f"e_{source}#concise", f"e_{source}", source, "concise", "go", None)


def test_mean_action_and_median_length_per_source_with_a_pooled_fallback() -> None:
    train = TrainingSet(
        (
            _traj("a", "recon", [[0.2, 0.0, 0.1], [0.4, 0.0, 0.1]]),
            _traj("b", "recon", [[0.3, 0.1, -0.1], [0.3, 0.1, -0.1], [0.3, 0.1, -0.1], [0.3, 0.1, -0.1]]),
            _traj("c", "huron", [[1.0, 0.0, 0.0]] * 3),
        )
    )
    p = create_predictor("constant-speed")
    p.fit(train)
    recon = p.predict(_episode("recon")).actions
    # recon's six steps: mean dx (0.2 + 0.4 + 4 * 0.3) / 6 = 0.3, dy 0.4 / 6, dyaw (0.2 - 0.4) / 6;
    # lengths 2 and 4: median 3
    assert recon.shape == (3, 3)
    np.testing.assert_allclose(recon, np.tile([0.3, 0.4 / 6, -0.2 / 6], (3, 1)), atol=1e-12)
    pooled = p.predict(_episode("tartan_drive")).actions  # not in training: all nine steps, median 3
    np.testing.assert_allclose(pooled[0], [(1.8 + 3.0) / 9, 0.4 / 9, -0.2 / 9], atol=1e-12)
    assert len(pooled) == 3
    assert p.predict(_episode("recon")).stop is True


def test_writes_a_file_the_scorer_accepts_and_uses_the_training_split(tmp_path: Path) -> None:
    dataset = make_dataset(tmp_path / "ds", test_without_answers=True)
    manifest = manifest_from_dataset(dataset, "val_seen")
    out = run_predictor("constant-speed", dataset, "val_seen", tmp_path / "cs.jsonl", manifest=manifest)
    read_predictions(out, manifest)  # raises on any problem the scorer would refuse
    train = load_training(dataset)
    rows = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()[1:]]
    assert rows
    for row in rows:
        source = row["id"].split("_traj")[0]
        own = [t for t in train.trajectories if t.source == source] or list(train.trajectories)
        acts = np.concatenate([t.actions for t in own])
        median = int(np.floor(np.median([len(t.actions) for t in own]) + 0.5))
        assert len(row["actions"]) == median, row["id"]
        np.testing.assert_allclose(row["actions"][0], acts.mean(axis=0), atol=1e-9)
