"""Baselines end to end: each writes a predictions file the real scorer accepts, and each behaves as
defined (checked against values computed here, independently, from the dataset rows)."""

from __future__ import annotations

import io
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image
from test_baselines_data import TRAIN, VAL_SEEN, make_dataset

from lcvn_bench.errors import ConfigError, UsageError
from lcvn_bench.predictors.registry import create_predictor
from lcvn_bench.predictors.runner import run_predictor
from lcvn_bench.scoring.manifest import manifest_from_dataset, write_manifest
from lcvn_bench.scoring.score import score_predictions
from lcvn_bench.scoring.validate import read_predictions


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("ds"), test_without_answers=True)


@pytest.fixture(scope="module")
def manifest(dataset: Path) -> dict:
    return manifest_from_dataset(dataset, "val_seen")


def _rows(dataset: Path, split: str) -> list[dict]:
    return pq.read_table(next((dataset / "data").glob(f"{split}-*.parquet"))).to_pylist()


def _start_frame_xy(row: dict) -> np.ndarray:
    """Positions in the start pose's frame, written out here without the project's geometry helpers."""
    p = np.asarray(row["position_m"], dtype=float)
    psi0 = row["yaw_rad"][0]
    d = p - p[0]
    c, s = math.cos(psi0), math.sin(psi0)
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]], axis=1)


def _lines(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]


@pytest.mark.parametrize("name", ["stand-still", "straight", "oracle", "copy-last-frame"])
def test_every_baseline_writes_a_file_the_scorer_accepts(
    name: str, dataset: Path, manifest: dict, tmp_path: Path
) -> None:
    out = run_predictor(name, dataset, "val_seen", tmp_path / f"{name}.jsonl", manifest=manifest)
    preds = read_predictions(out, manifest)  # raises ValidationFailed on any problem
    assert sorted(preds.episodes) == sorted(e["id"] for e in manifest["episodes"])
    header = _lines(out)[0]
    assert header["format"] == "lcvn-bench/predictions" and header["format_version"] == 1
    assert header["method"]["name"] == name and header["split"] == "val_seen"
    assert header["extra"]["manifest_sha256"] == manifest["sha256"]


def test_oracle_is_the_ceiling_through_the_real_scorer(dataset: Path, manifest: dict, tmp_path: Path) -> None:
    out = run_predictor(
        "oracle", dataset, "val_seen", tmp_path / "oracle.jsonl"
    )  # manifest built from the dataset
    nav = score_predictions(out, manifest)["navigation"]
    assert nav["ate_m"] == pytest.approx(0.0, abs=1e-12)
    assert nav["rpe_m"] == pytest.approx(0.0, abs=1e-12)
    assert nav["sr"] == 1.0 and nav["n_episodes"] == 3 * len(VAL_SEEN)


def test_standstill_ate_is_the_rms_of_the_gt_positions(dataset: Path, manifest: dict, tmp_path: Path) -> None:
    out = run_predictor("stand-still", dataset, "val_seen", tmp_path / "ss.jsonl", manifest=manifest)
    assert all(e["actions"] == [] and e["stop"] is True for e in _lines(out)[1:])
    scores = score_predictions(out, manifest)
    # Under the hold policy a stopped agent stays at the origin for all T poses: ATE = RMS ||p_t||.
    per_traj = [
        math.sqrt(float(np.mean(np.sum(_start_frame_xy(r) ** 2, axis=1)))) for r in _rows(dataset, "val_seen")
    ]
    expected = float(np.mean(per_traj))  # three styles per trajectory: the same mean
    assert scores["navigation"]["ate_m"] == pytest.approx(expected, rel=1e-9)


def test_straight_uses_training_step_and_length_per_source(
    dataset: Path, manifest: dict, tmp_path: Path
) -> None:
    out = run_predictor("straight", dataset, "val_seen", tmp_path / "st.jsonl", manifest=manifest)
    train = _rows(dataset, "train")
    expected = {}
    for source in {s for s, _ in TRAIN}:
        rs = [r for r in train if r["source"] == source]
        steps = np.concatenate(
            [np.linalg.norm(np.diff(np.asarray(r["position_m"]), axis=0), axis=1) for r in rs]
        )
        lengths = sorted(len(r["position_m"]) - 1 for r in rs)
        median = (
            lengths[len(lengths) // 2]
            if len(lengths) % 2
            else math.floor((lengths[len(lengths) // 2 - 1] + lengths[len(lengths) // 2]) / 2 + 0.5)
        )
        expected[source] = (float(steps.mean()), median)
    for e in _lines(out)[1:]:
        source = e["id"].split("_traj")[0]
        step, n = expected[source]
        a = np.asarray(e["actions"])
        assert a.shape == (n, 3)
        np.testing.assert_allclose(a[:, 0], step, rtol=1e-12)
        assert not a[:, 1:].any()


def test_straight_falls_back_to_pooled_stats_for_an_unseen_source(dataset: Path, tmp_path: Path) -> None:
    out = run_predictor("straight", dataset, "val_unseen", tmp_path / "u.jsonl")
    header, *eps = _lines(out)
    pooled = header["extra"]["run"]["train_stats"]["*"]
    assert "tartan_drive" not in header["extra"]["run"]["train_stats"]
    assert all(len(e["actions"]) == pooled["median_steps"] for e in eps)
    assert eps[0]["actions"][0][0] == pytest.approx(pooled["mean_step_m"])
    pooled_only = run_predictor(
        "straight", dataset, "val_seen", tmp_path / "p.jsonl", options={"per_source": "false"}
    )
    assert {len(e["actions"]) for e in _lines(pooled_only)[1:]} == {pooled["median_steps"]}


def test_copy_last_frame_imagines_the_last_context_frame(
    dataset: Path, manifest: dict, tmp_path: Path
) -> None:
    out = run_predictor(
        "copy-last-frame", dataset, "val_seen", tmp_path / "c.jsonl", manifest=manifest,
        options={"context_frames": "2", "rollout_steps": "3"},
    )  # fmt: skip
    header, *eps = _lines(out)
    assert header["imagination"] == {"context_frames": 2, "one_step": True, "rollout_steps": 3}
    rows = {r["id"]: r for r in _rows(dataset, "val_seen")}

    def gt(tid: str, t: int) -> np.ndarray:
        with Image.open(io.BytesIO(rows[tid]["frames"][t]["bytes"])) as im:
            return np.asarray(im.convert("RGB").resize((256, 256), Image.Resampling.BICUBIC))

    def png(rel: str) -> np.ndarray:
        assert not rel.startswith("/") and ".." not in rel
        with Image.open(out.parent / rel) as im:
            assert im.mode == "RGB" and im.size == (256, 256)
            return np.asarray(im)

    for e in eps:
        tid = e["id"].split("#")[0]
        n_frames = len(rows[tid]["frames"])
        one = e["imagination"]["one_step"]
        # lcvn-v2: targets start at k_max = 4 whatever k is
        assert [o["t"] for o in one] == list(range(4, n_frames))
        for o in one:
            np.testing.assert_array_equal(png(o["frame"]), gt(tid, o["t"] - 1))
        ro = e["imagination"]["rollout"] or []
        assert len(ro) == max(0, min(3, n_frames - 4)) and all(np.array_equal(png(p), gt(tid, 3)) for p in ro)
    scores = score_predictions(out, manifest)
    stale = sum(
        1
        for e in eps
        for o in e["imagination"]["one_step"]
        if o["t"] in manifest["trajectories"][e["id"].split("#")[0]]["stale_frames"]
    )
    assert scores["imagination"]["n_one_step_frames"] == (
        sum(len(e["imagination"]["one_step"]) for e in eps) - stale
    )


def test_copy_last_frame_rollout_length_follows_the_episode(
    dataset: Path, manifest: dict, tmp_path: Path
) -> None:
    out = run_predictor(
        "copy-last-frame", dataset, "val_seen", tmp_path / "c.jsonl", manifest=manifest
    )  # k 4, n 8
    eps = {e["id"].split("#")[0]: e for e in _lines(out)[1:]}
    # lcvn-v2: min(n, T - k_max) entries
    assert len(eps["recon_traj101_s0"]["imagination"]["rollout"]) == 3  # T = 7
    assert len(eps["go_stanford_traj100_s0"]["imagination"]["rollout"]) == 8  # T = 13
    read_predictions(out, manifest)


def test_rerun_is_byte_identical_and_clears_stale_frames(
    dataset: Path, manifest: dict, tmp_path: Path
) -> None:
    out = tmp_path / "c.jsonl"
    run_predictor(
        "copy-last-frame", dataset, "val_seen", out, manifest=manifest, options={"context_frames": 1}
    )
    first = out.read_bytes()
    stray = tmp_path / "c.frames" / "stray.png"
    stray.write_bytes(b"x")
    run_predictor(
        "copy-last-frame", dataset, "val_seen", out, manifest=manifest, options={"context_frames": 1}
    )
    assert out.read_bytes() == first and not stray.exists()


def test_a_saved_manifest_works_like_the_built_one(dataset: Path, manifest: dict, tmp_path: Path) -> None:
    path = write_manifest(manifest, tmp_path / "val_seen.manifest.json")
    out = run_predictor("copy-last-frame", dataset, "val_seen", tmp_path / "c.jsonl", manifest=path)
    assert len(read_predictions(out, manifest).episodes) == 3 * len(VAL_SEEN)


def test_test_split_without_answers(dataset: Path, tmp_path: Path) -> None:
    out = run_predictor("stand-still", dataset, "test", tmp_path / "t.jsonl")
    ids = [e["id"] for e in _lines(out)[1:]]
    assert len(ids) == 6 and ids == sorted(ids)
    with pytest.raises(UsageError, match="without answers"):
        run_predictor("oracle", dataset, "test", tmp_path / "o.jsonl")


def test_bad_requests_are_one_line_errors(dataset: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="unknown predictor"):
        run_predictor("nope", dataset, "val_seen", tmp_path / "x.jsonl")
    with pytest.raises(UsageError, match="unknown split"):
        run_predictor("stand-still", dataset, "validation", tmp_path / "x.jsonl")
    with pytest.raises(ConfigError, match="unknown option"):
        create_predictor("straight", {"speed": "1"})
    with pytest.raises(ConfigError, match="not a valid"):
        create_predictor("copy-last-frame", {"context_frames": "two"})
    with pytest.raises(ConfigError, match=r"1\.\.4"):
        create_predictor("copy-last-frame", {"context_frames": "5"}).imagination_spec()
    with pytest.raises(UsageError, match="no data/ folder"):
        run_predictor("straight", tmp_path, "val_seen", tmp_path / "x.jsonl")
    (tmp_path / "data").mkdir()
    with pytest.raises(UsageError, match="no train split"):
        run_predictor("straight", tmp_path, "val_seen", tmp_path / "x.jsonl")


def test_cli_runs_a_baseline(dataset: Path, tmp_path: Path) -> None:
    from lcvn_bench.cli.main import main

    out = tmp_path / "s.jsonl"
    with pytest.raises(SystemExit) as exc:
        main(["baseline", "straight", "--dataset", str(dataset), "--split", "val_seen", "--out", str(out),
              "--option", "per_source=false"])  # fmt: skip
    assert exc.value.code == 0
    assert _lines(out)[0]["extra"]["run"]["config"] == {"per_source": False}
    with pytest.raises(SystemExit) as exc:
        main(["baseline", "straight", "--dataset", str(dataset), "--split", "val_seen", "--out", str(out),
              "--option", "per_source"])  # fmt: skip
    assert exc.value.code == 2
