"""Every registered predictor on every split and every part of a split: the actions written are its own.

A small synthetic build (val_seen, val_unseen: every trajectory on both parts; the blind test split:
a navigation part and an imagination part, scored from the private manifest). Each baseline and
each reference model (with its bundled tiny checkpoint) runs through the runner; the actions of
every episode must equal what a fresh instance of the same predictor returns when asked directly
about that episode, and a predictor that moves must move on every part of every split.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from blind_build import write_blind_build

from lcvn_bench.models.predict import make_predictor
from lcvn_bench.models.registry import known_models
from lcvn_bench.predictors.interface import EpisodeInput, Predictor, resize_256
from lcvn_bench.predictors.registry import available_predictors, create_predictor
from lcvn_bench.predictors.runner import imagination_task, run_predictor
from lcvn_bench.predictors.training_set import load_training
from lcvn_bench.scoring.manifest import (
    gt_jpeg_frames,
    load_manifest,
    manifest_episodes,
    manifest_from_dataset,
)

SPLITS = ("val_seen", "val_unseen", "test")
#: Predictors whose navigation is to stand still (their own actions are empty on every episode).
STAND_STILL = {"stand-still", "copy-last-frame", "lcvn-wm"}
#: Options that keep the reference models fast here; they change no code path.
MODEL_OPTIONS: dict[str, dict[str, str]] = {
    "lcvn-wm": {"ddim_steps": "2", "one_step": "false", "rollout_steps": "2"},
    "lcvn-uni": {"one_step": "false", "rollout_steps": "2"},
}


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_blind_build(tmp_path_factory.mktemp("parts"))


def _manifest(build: Path, split: str) -> dict[str, Any]:
    if split == "test":  # published without answers: the private manifest scores it
        return dict(load_manifest(build / "06_private" / "test_manifest.json"))
    return dict(manifest_from_dataset(build / "06_dataset", split, keep_frames=True))


def _new(name: str) -> Predictor:
    if name in known_models():
        return make_predictor(name, "demo", MODEL_OPTIONS.get(name))  # type: ignore[no-any-return]
    return create_predictor(name)


def _direct(name: str, build: Path, manifest: dict[str, Any]) -> dict[str, np.ndarray]:
    """Episode id -> the actions a fresh predictor returns when asked about each episode itself:
    every episode with its full imagination queries, whatever part of the split it is on."""
    model = _new(name)
    if model.needs_training:
        model.fit(load_training(build / "06_dataset"))
    spec = model.imagination_spec()
    episodes = []
    for e in manifest_episodes(manifest, with_frames=True):
        tr = manifest["trajectories"][e.trajectory_id]
        task = None
        if spec is not None:
            acts = np.asarray(tr["actions"], dtype=np.float64).reshape(-1, 3)
            frames = [resize_256(j) for j in gt_jpeg_frames(manifest, e.trajectory_id)]
            task = imagination_task(frames, acts, spec, manifest["protocol"]["name"])
        episodes.append(
            EpisodeInput(
                id=e.id,
                trajectory_id=e.trajectory_id,
                source=e.source,
                style=e.style,
                instruction=e.instruction,
                start_frame_jpeg=e.start_frame_jpeg,
                imagination=task,
                gt_actions=e.actions.copy() if model.uses_ground_truth else None,
            )
        )
    model.prepare(episodes)
    return {e.id: model.predict(e).actions for e in episodes}


def _names() -> list[str]:
    return sorted({*available_predictors(), *known_models()})


def test_every_predictor_is_covered() -> None:
    names = _names()
    assert {"stand-still", "straight", "retrieval", "oracle", "copy-last-frame"} <= set(names)
    assert {"lcvn-wm", "lcvn-wm-ac", "lcvn-uni"} <= set(names)


@pytest.mark.models
@pytest.mark.slow
@pytest.mark.parametrize("name", _names())
def test_actions_are_the_predictors_own_on_every_part(name: str, build: Path, tmp_path: Path) -> None:
    for split in SPLITS:
        manifest = _manifest(build, split)
        out = tmp_path / f"{split}.jsonl"
        model = _new(name)
        run_predictor(model, build / "06_dataset", split, out, manifest=manifest)
        lines = out.read_text().splitlines()
        written = {r["id"]: r for r in map(json.loads, lines[1:])}
        direct = _direct(name, build, manifest)
        assert set(written) == set(direct), split
        parts: dict[str, list[int]] = {}
        for eid, rec in written.items():
            tid = eid.split("#")[0]
            part = manifest["trajectories"][tid].get("track", "both")
            got = np.asarray(rec["actions"], dtype=np.float64).reshape(-1, 3)
            np.testing.assert_array_equal(got, direct[eid], err_msg=f"{name} {split} {part} {eid}")
            parts.setdefault(part, []).append(len(got))
            if part == "navigation":
                assert rec["imagination"] is None
            elif model.imagination_spec() is not None:
                assert rec["imagination"]["rollout"], f"{name} {split} {eid}: no rollout frames"
        expected_parts = {"navigation", "imagination"} if split == "test" else {"both"}
        assert set(parts) == expected_parts, split
        for part, lengths in parts.items():
            if name in STAND_STILL:
                assert max(lengths) == 0, f"{name} moved on {split} {part}"
            else:
                assert max(lengths) > 0, f"{name} wrote stand-still on every {split} {part} episode"
