"""The qwen backend run for real (transformers + qwen-vl-utils) on a tiny random-weight Qwen2.5-VL
built offline: inputs as video and as images, bounded pixels, batched generation, JSON parsing,
retry on invalid output and failed rows with the raw output kept."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")
pytest.importorskip("qwen_vl_utils")

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import BackendRequest, generate_with_retries, make_backend
from lcvn_bench.annotate.synthetic import scripted_trajectory
from lcvn_bench.errors import EnvironmentProblem

pytestmark = pytest.mark.models


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from tiny_qwen import build_tiny_qwen  # tests/ is on sys.path (rootdir-relative test modules)

    return str(build_tiny_qwen(tmp_path_factory.mktemp("tiny_qwen")))


@pytest.fixture(scope="module")
def frames():
    return scripted_trajectory("q", [("fwd", 6), ("turn", 90, 3)]).frames_jpeg


def _reqs(frames, n_frames=(4, 5)):
    return [
        BackendRequest(
            item_id=f"s{i}",
            task="draft",
            prompt=f"Write instruction {i}.",
            schema=prompts.schema("draft", ("concise",)),
            frames_jpeg=tuple(frames[:k]),
            frame_indices=tuple(range(k)),
            rate_hz=4.0,
            context={"styles": ["concise"]},
        )
        for i, k in enumerate(n_frames)
    ]


@pytest.mark.parametrize("frames_as", ["video", "images"])
def test_inputs_generation_and_failed_after_retries(tiny, frames, frames_as):
    b = make_backend("qwen", model=tiny, frames_as=frames_as, max_new_tokens=8, local_files_only=True)
    assert b.model_id == tiny
    reqs = _reqs(frames)
    inputs = b.prepare_inputs(reqs)
    # 160x120 frames stay at 168x112 (12 x 8 patches of 14 px), not upscaled to the processor default
    if frames_as == "video":
        assert inputs["video_grid_thw"].tolist() == [[2, 8, 12], [3, 8, 12]]  # 4 frames, 5 padded to 6
    else:
        assert inputs["image_grid_thw"].tolist() == [[1, 8, 12]] * 9
    assert inputs["attention_mask"][0, 0] == 0 or inputs["attention_mask"][1, 0] == 0  # left padding
    results = generate_with_retries(b, reqs, json_retries=1)
    assert len(results) == 2
    for r in results:  # random weights: never valid JSON, so each item fails with its raw text kept
        assert (
            r.parsed is None and r.attempts == 2 and r.error.startswith(("invalid JSON", "schema mismatch"))
        )
        assert isinstance(r.text, str)


def test_parsing_of_a_valid_answer(tiny, frames, monkeypatch):
    b = make_backend("qwen", model=tiny, local_files_only=True)
    monkeypatch.setattr(
        b, "_generate", lambda reqs: ['```json\n{"concise": "Turn left and stop."}\n```'] * len(reqs)
    )
    [r] = b.generate_json(_reqs(frames, (4,)))
    assert r.parsed == {"concise": "Turn left and stop."}


def test_annotate_with_qwen_marks_failed_rows(tiny, tmp_path):
    from lcvn_bench.annotate.drafting import DraftConfig, annotate_segments
    from lcvn_bench.annotate.segment import segment_store
    from lcvn_bench.tables import read_table, trajectories_to_table, write_table

    t = scripted_trajectory("recon_q_0", [("fwd", 12)])
    write_table(trajectories_to_table([t]), tmp_path / "traj.parquet", "trajectories")
    segment_store(tmp_path / "traj.parquet", tmp_path / "seg.parquet")
    rep = annotate_segments(
        tmp_path / "traj.parquet",
        tmp_path / "seg.parquet",
        tmp_path / "ins.parquet",
        backend="qwen",
        styles=("concise", "landmark"),
        config=DraftConfig(json_retries=0, max_frames=4),
        backend_options={"model": tiny, "max_new_tokens": 6, "local_files_only": True},
    )
    rows = read_table(tmp_path / "ins.parquet", "instructions").to_pylist()
    assert rep.model_id == tiny and len(rows) == 2 and len(rep.failed) == 2
    assert all(
        r["status"] == "failed" and r["producer"] == "qwen" and r["raw_output"] is not None for r in rows
    )


def test_missing_checkpoint_is_a_clear_error(tmp_path):
    b = make_backend("qwen", model=str(tmp_path / "nope"), local_files_only=True)
    with pytest.raises(EnvironmentProblem, match=r"cannot load Qwen2\.5-VL"):
        b.generate_json(_reqs([b"x"], (0,)))
