"""Outputs identified by their content: a reader that caches (``datasets``) never returns another
export's rows; ``export WORKDIR`` alone writes the bytes ``build-dataset`` writes; every file of a
build has the mode the umask gives, never mkstemp's 0600."""

from __future__ import annotations

import os
import shutil
import stat
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from lcvn_bench.builder.pipeline import run_build
from lcvn_bench.builder.stages import BuildConfig
from lcvn_bench.cli.main import main
from lcvn_bench.dataset.card import SYNTHETIC_MARK

pytestmark = pytest.mark.slow

EXPORTED = ("06_dataset", "06_lcvn", "06_private")


def _cli(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return int(exc.value.code or 0)


@pytest.fixture(scope="module")
def build(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small demo build made under umask 022 (the usual default), as build-dataset runs it."""
    out = tmp_path_factory.mktemp("identity") / "work"
    old = os.umask(0o022)
    try:
        run_build(BuildConfig(out=str(out), demo=True, demo_max_duration_s=5.0))
    finally:
        os.umask(old)
    return out


def _files(root: Path, tops: tuple[str, ...] = EXPORTED) -> dict[str, bytes]:
    return {
        str(f.relative_to(root)): f.read_bytes()
        for top in tops
        for f in sorted((root / top).rglob("*"))
        if f.is_file()
    }


def _copy(build: Path, dest: Path) -> Path:
    shutil.copytree(build, dest, symlinks=True)
    return dest


def test_every_file_of_a_build_has_the_umask_mode(build: Path) -> None:
    files = [f for f in build.rglob("*") if f.is_file() and f.name != ".lock"]
    shards = [f for f in files if f.suffix == ".parquet"]
    reports = [f for f in files if f.suffix in (".json", ".md")]
    assert len(shards) > 10 and any("06_dataset/data" in str(f) for f in shards) and reports
    wrong = [f"{f.relative_to(build)} {stat.S_IMODE(f.stat().st_mode):o}" for f in files]
    wrong = [w for w in wrong if not w.endswith(" 644")]
    assert wrong == []
    dirs = [d for d in build.rglob("*") if d.is_dir()]
    wrong_dirs = [d for d in dirs if stat.S_IMODE(d.stat().st_mode) != 0o755]
    assert wrong_dirs == []


def test_export_alone_writes_the_bytes_build_dataset_writes(build: Path, tmp_path: Path) -> None:
    alone = _copy(build, tmp_path / "alone")
    for top in EXPORTED:
        shutil.rmtree(alone / top)
    assert _cli(["export", str(alone)]) == 0
    a, b = _files(build), _files(alone)
    assert a.keys() == b.keys() and any(k.startswith("06_dataset/data/") for k in a)
    assert [k for k in a if a[k] != b[k]] == []
    card = (alone / "06_dataset" / "README.md").read_text()
    assert SYNTHETIC_MARK in card and "synthetic: true" in card and "seed ?" not in card


def test_export_alone_records_the_split_it_reads(build: Path, tmp_path: Path) -> None:
    """A split re-run alone with another seed: the card says the seed the split was made with."""
    w = _copy(build, tmp_path / "resplit")
    assert _cli(["split", str(w), "--seed", "7"]) == 0
    assert _cli(["export", str(w)]) == 0
    card = (w / "06_dataset" / "README.md").read_text()
    assert "seed 7" in card and "seed 0" not in card


def _rows(dataset: Path, split: str) -> list[str]:
    files = sorted((dataset / "data").glob(f"{split}-*.parquet"))
    return [i for f in files for i in pq.read_table(f, columns=["id"]).column("id").to_pylist()]


def test_two_exports_load_their_own_rows_in_one_process(build: Path, tmp_path: Path) -> None:
    datasets = pytest.importorskip("datasets")
    cache = tmp_path / "hf-cache"  # one cache for both, as a user's ~/.cache/huggingface is
    other = _copy(build, tmp_path / "other")
    assert _cli(["split", str(other), "--seed", "5"]) == 0
    assert _cli(["export", str(other)]) == 0
    first, second = build / "06_dataset", other / "06_dataset"
    assert _rows(first, "train") != _rows(second, "train"), "the two exports must differ to test this"

    for d in (first, second, first):
        ds = datasets.load_dataset(str(d), cache_dir=str(cache))
        for split in ("train", "val_seen", "test"):
            assert ds[split]["id"] == _rows(d, split), (d, split)

    # the same folder re-exported with other content (a verify pull, a re-split): the new rows
    assert _cli(["split", str(other), "--seed", "11"]) == 0
    assert _cli(["export", str(other)]) == 0
    ds = datasets.load_dataset(str(second), cache_dir=str(cache))
    assert ds["train"]["id"] == _rows(second, "train")


def test_the_card_counts_rejected_instructions(build: Path, tmp_path: Path) -> None:
    """The status table counts what review decided, rejected included (its text is not published)."""
    import pyarrow.compute as pc

    from lcvn_bench.tables import read_table, write_table

    w = _copy(build, tmp_path / "rejected")
    verified = w / "04_verified" / "instructions.parquet"
    table = read_table(verified, "instructions")
    concise = pc.equal(table.column("style"), "concise")
    first = pc.equal(pc.cumulative_sum(pc.cast(concise, "int64")), 1)
    mask = pc.and_(concise, first)  # the first concise instruction only
    status = pc.if_else(mask, "rejected", table.column("status"))
    write_table(
        table.set_column(table.schema.get_field_index("status"), "status", status), verified, "instructions"
    )
    assert _cli(["export", str(w)]) == 0
    card = (w / "06_dataset" / "README.md").read_text()
    row = next(line for line in card.splitlines() if line.startswith("| concise |"))
    assert row.rstrip(" |").endswith("| 1"), row
