"""`lcvn-bench push` as documented (docs/building-the-dataset.md): --dry-run checks the card and lists
what would go where without a network or a token; --revision and --create-pr each work against the
stand-in Hub; the pair the Hub cannot do is refused before anything is created."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest
from test_push import TOKEN, FakeHub

from lcvn_bench.cli.main import main
from lcvn_bench.dataset.export import export_dataset
from lcvn_bench.dataset.splits import split_stage
from lcvn_bench.dataset.synthetic import write_synthetic_build

pytest.importorskip("huggingface_hub")


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    cap = capsys.readouterr()
    return int(exc.value.code or 0), cap.out, cap.err


@pytest.fixture
def dataset_dir(tmp_path: Path) -> Path:
    p = write_synthetic_build(tmp_path / "in")
    split_stage(p["segments"], tmp_path / "05")
    export_dataset(p["store"], p["segments"], p["instructions"], tmp_path / "05", tmp_path / "ds")
    return tmp_path / "ds"


@pytest.fixture
def hub():
    h = FakeHub()
    yield h
    h.close()


@pytest.fixture
def token_file(tmp_path: Path) -> Path:
    f = tmp_path / "token"
    f.write_text(TOKEN)
    return f


def test_dry_run_lists_the_upload_offline(dataset_dir: Path, capsys, monkeypatch) -> None:
    monkeypatch.delenv("HF_TOKEN", raising=False)
    monkeypatch.setenv("HF_HOME", str(dataset_dir.parent / "no-login"))  # no saved token either

    def no_network(*a, **kw):
        raise AssertionError("--dry-run opened a connection")

    monkeypatch.setattr(socket.socket, "connect", no_network)
    code, out, err = _run(["push", str(dataset_dir), "--repo-id", "org/lcvn", "--dry-run"], capsys)
    assert code == 0, err
    shards = sorted(f.relative_to(dataset_dir).as_posix() for f in (dataset_dir / "data").iterdir())
    for rel in ["README.md", *shards]:
        assert rel in out
    assert "nothing was sent" in out and "branch main" in out
    code, out, _ = _run(
        ["push", str(dataset_dir), "--repo-id", "org/lcvn", "--revision", "v1", "--dry-run", "--json"], capsys
    )
    doc = json.loads(out)
    assert code == 0 and doc["command"] == "push" and doc["result"]["target"] == "branch v1"
    assert sorted(doc["result"]["splits"]["train"]) == [s for s in shards if s.startswith("data/train-")]
    assert doc["result"]["bytes"] == sum(f.stat().st_size for f in dataset_dir.rglob("*") if f.is_file())


def test_dry_run_refuses_a_card_that_names_missing_shards(dataset_dir: Path, capsys) -> None:
    next((dataset_dir / "data").glob("train-*.parquet")).unlink()
    code, _, err = _run(["push", str(dataset_dir), "--repo-id", "org/lcvn", "--dry-run"], capsys)
    assert code == 2 and "split 'train' names data files that are not in the folder" in err
    assert "Traceback" not in err


def test_revision_pushes_to_the_branch(dataset_dir: Path, hub: FakeHub, token_file: Path, capsys) -> None:
    argv = ["push", str(dataset_dir), "--repo-id", "org/lcvn", "--revision", "v1"]
    code, _, err = _run([*argv, "--endpoint", hub.endpoint, "--token-file", str(token_file)], capsys)
    assert code == 0, err
    assert hub.branches == {"v1"} and ("POST", "/api/datasets/org/lcvn/commit/v1") in hub.requests
    assert "README.md" in hub.files


def test_create_pr_opens_a_pull_request_against_main(
    dataset_dir: Path, hub: FakeHub, token_file: Path, capsys
) -> None:
    argv = ["push", str(dataset_dir), "--repo-id", "org/lcvn", "--create-pr"]
    code, _, err = _run([*argv, "--endpoint", hub.endpoint, "--token-file", str(token_file)], capsys)
    assert code == 0, err
    assert len(hub.prs) == 1 and not hub.branches
    assert ("POST", "/api/datasets/org/lcvn/commit/refs/pr/1") in hub.requests
    assert "README.md" in hub.files


def test_revision_with_create_pr_is_refused_before_anything_is_created(
    dataset_dir: Path, hub: FakeHub, token_file: Path, capsys
) -> None:
    argv = ["push", str(dataset_dir), "--repo-id", "org/lcvn", "--revision", "v1", "--create-pr"]
    code, _, err = _run([*argv, "--endpoint", hub.endpoint, "--token-file", str(token_file)], capsys)
    assert code == 2 and "`--revision v1` alone" in err and "`--create-pr` alone" in err
    assert hub.requests == [], "nothing may reach the Hub (the repo was created before)"
