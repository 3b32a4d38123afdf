"""LCVN-Uni end to end on a small exported dataset: train (shared loop), resume, predict, score."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from test_baselines_data import make_dataset  # noqa: E402
from tolerance import f32  # noqa: E402

from lcvn_bench.errors import UsageError  # noqa: E402

pytestmark = pytest.mark.models

#: A model small enough to train in seconds on 2 cores (the preset's layout, fewer units).
SMALL = {"d_model": "48", "n_layers": "2", "n_heads": "4", "d_ff": "96", "vq_codes": "32", "max_steps": "6"}


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("uni-ds"))


@pytest.fixture(scope="module")
def run(dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from lcvn_bench.models.uni.train import train

    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("uni-run") / "run"
    result = train(
        str(dataset),
        out,
        options=SMALL,
        overrides={"max_steps": 60, "batch_size": 8, "checkpoint_every": 30, "log_every": 10},
    )
    assert result.steps == 60
    return out


def _losses(run: Path) -> list[dict[str, float]]:
    with open(run / "log.csv", newline="") as f:
        return [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]


def test_a_tiny_training_run_whose_losses_fall(run: Path) -> None:
    rows = _losses(run)
    assert [int(r["step"]) for r in rows] == list(range(10, 61, 10))
    first, last = rows[0], rows[-1]
    assert last["loss"] < 0.7 * first["loss"]
    for part in ("plan", "bin", "imagine"):  # every term of the joint loss is logged and falls
        assert last[part] < first[part]
    info = json.loads((run / "run.json").read_text())
    assert info["model"] == "lcvn-uni" and info["samples"] > 0 and info["clipped_values"] == {}
    assert (run / "loss.png").is_file() and (run / "model" / "model.safetensors").is_file()


def test_the_saved_model_loads_and_keeps_its_vq_and_vocabulary(run: Path) -> None:
    from lcvn_bench.models.checkpoint import load_model
    from lcvn_bench.models.uni.model import LcvnUni

    model = load_model(LcvnUni, run)
    assert model.config.vq_codes == 32 and len(model.config.words) > 10
    assert float(model.vq.centroids.abs().sum()) > 0  # the fitted codebook, not zeros
    raw = load_model(LcvnUni, run / "checkpoint" / "raw")
    # the shared loop's EMA also averages float buffers: a constant stays equal up to rounding, at
    # most one float32 rounding of the centroid scale per update (60 steps)
    scale = float(raw.vq.centroids.abs().max())
    assert torch.allclose(raw.vq.centroids, model.vq.centroids, rtol=0, atol=f32(scale, 60))


def test_resume_refuses_another_config(run: Path, dataset: Path) -> None:
    from lcvn_bench.models.uni.train import train

    with pytest.raises(UsageError, match="another model config"):
        train(str(dataset), run, options={**SMALL, "d_model": "64"}, overrides={"max_steps": 61})


def test_predict_writes_actions_and_imagined_frames_the_scorer_accepts(
    run: Path, dataset: Path, tmp_path: Path
) -> None:
    from lcvn_bench.models.predict import run_model
    from lcvn_bench.scoring.manifest import manifest_from_dataset
    from lcvn_bench.scoring.score import score_predictions

    manifest = manifest_from_dataset(dataset, "val_seen")
    out = run_model(
        "lcvn-uni",
        dataset,
        "val_seen",
        tmp_path / "uni.jsonl",
        checkpoint=str(run),
        options={"max_steps": "6"},
        manifest=manifest,
    )
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    header, episodes = lines[0], lines[1:]
    assert header["imagination"]["context_frames"] == 1
    assert len(episodes) == manifest["n_episodes"]
    for e in episodes:
        assert len(e["actions"]) <= 6
        assert np.isfinite(np.asarray(e["actions"], dtype=float)).all()
    scores = score_predictions(out, manifest, length_policy="hold")
    assert scores["navigation"]["ate_m"] >= 0 and scores["n_episodes"] == len(episodes)
    ssim = scores["imagination"]["summary"]["ssim"]
    assert ssim is not None and 0 <= ssim <= 1


def test_the_bundled_demo_checkpoint_loads_and_decodes_a_step() -> None:
    from lcvn_bench.models.checkpoint import bundled_checkpoint, load_model
    from lcvn_bench.models.uni import MODEL
    from lcvn_bench.models.uni.model import LcvnUni

    folder = bundled_checkpoint(MODEL.demo_checkpoint)
    size = (folder / "model.safetensors").stat().st_size
    assert size < 5_000_000
    model = load_model(LcvnUni, "demo", demo_name=MODEL.demo_checkpoint).eval()
    # what config.json declares is what the weights hold: strict loading above, and these
    assert model.config.context_frames == 2 and model.vocab.size == model.lm.lm_head.weight.shape[0]
    assert sum(p.numel() * p.element_size() for p in model.state_dict().values()) <= size
    frame = np.full((1, 64, 64, 3), 120, np.uint8)
    codes = model.vq.encode(frame)[0]
    out = model.step("go straight and stop by the wall", [codes, codes, codes])
    assert out.stop or (out.codes is not None and len(out.codes) == model.vq.tokens_per_frame)
