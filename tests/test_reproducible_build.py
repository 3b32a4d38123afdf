"""Two demo builds in two different folders give byte-identical datasets: digests and provenance
depend on content and configuration, never on where the work directory is."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from lcvn_bench.builder.pipeline import run_build
from lcvn_bench.builder.stages import BuildConfig
from lcvn_bench.dataset.card import SYNTHETIC_MARK
from lcvn_bench.leaderboard.entries import entry_from_scores
from lcvn_bench.scoring.manifest import manifest_from_dataset
from lcvn_bench.tables import input_digest

pytestmark = pytest.mark.slow

#: What a build publishes or hands to the next stage (work-dir reports and stamps name their paths
#: and timings on purpose and are not compared).
COMPARED = ("01_trajectories", "02_segments", "03_drafts", "04_verified", "05_splits", "06_dataset",
            "06_lcvn", "06_private")  # fmt: skip


def _files(root: Path) -> dict[str, bytes]:
    out = {}
    for top in COMPARED:
        for f in sorted((root / top).rglob("*")):
            if f.is_file() and f.name != "_report.json":
                out[str(f.relative_to(root))] = f.read_bytes()
    return out


@pytest.fixture(scope="module")
def two_builds(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    mp = pytest.MonkeyPatch()
    mp.setenv("SOURCE_DATE_EPOCH", "1700000000")  # the clock is pinned the documented way
    try:
        a = tmp_path_factory.mktemp("first") / "work"
        b = tmp_path_factory.mktemp("second") / "a" / "much" / "deeper" / "work"
        for out in (a, b):
            run_build(BuildConfig(out=str(out), demo=True, demo_max_duration_s=5.0, workers=1))
    finally:
        mp.undo()
    return a, b


def test_two_demo_builds_in_two_folders_are_byte_identical(two_builds: tuple[Path, Path]) -> None:
    a, b = two_builds
    fa, fb = _files(a), _files(b)
    assert fa.keys() == fb.keys() and any(k.startswith("06_dataset/data/") for k in fa)
    differ = [k for k in fa if fa[k] != fb[k]]
    assert differ == []
    # and no file of the dataset or the tables names the folder it was built in
    for root, files in ((a, fa), (b, fb)):
        leaks = [
            k for k, data in files.items() if str(root).encode() in data or str(root.parent).encode() in data
        ]
        assert leaks == []


def test_demo_dataset_and_its_scores_say_synthetic(two_builds: tuple[Path, Path]) -> None:
    a, _ = two_builds
    card = (a / "06_dataset" / "README.md").read_text()
    assert "\nsynthetic: true\n" in card and f"# LCVN (lcvn-bench build) ({SYNTHETIC_MARK})" in card
    man = manifest_from_dataset(a / "06_dataset", "val_seen")
    assert man["synthetic"] is True and SYNTHETIC_MARK in man["dataset"]
    lcvn = manifest_from_dataset(a / "06_lcvn", "val_seen")  # the LCVN folder tree says it too
    assert lcvn["synthetic"] is True and lcvn["dataset"] == man["dataset"]
    private = json.loads((a / "06_private" / "test_manifest.json").read_text())
    assert private["synthetic"] is True and private["dataset"] == man["dataset"]
    from lcvn_bench.predictors.runner import run_predictor
    from lcvn_bench.scoring.score import score_predictions

    preds = a / "runs" / "straight.jsonl"
    run_predictor("straight", a / "06_dataset", "val_seen", preds)
    scores = score_predictions(preds, man)
    assert scores["dataset"] == {"name": man["dataset"], "synthetic": True}
    assert entry_from_scores(scores)["dataset"]["synthetic"] is True


def test_input_digest_is_location_independent(two_builds: tuple[Path, Path], tmp_path: Path) -> None:
    a, b = two_builds
    for rel in ("01_trajectories", "02_segments/segments.parquet", "03_drafts/landmarks.parquet"):
        assert input_digest(a / rel) == input_digest(b / rel)
    copy = tmp_path / "elsewhere" / "01_trajectories"
    shutil.copytree(a / "01_trajectories", copy)
    assert input_digest(copy) == input_digest(a / "01_trajectories")
    meta = json.loads(pq.read_schema(a / "03_drafts" / "instructions.parquet").metadata[b"lcvn_bench"])
    assert all(not str(v).startswith("/") for v in meta["inputs"].values())
