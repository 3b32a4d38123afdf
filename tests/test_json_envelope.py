"""One envelope: with --json, stdout is one document {schema, command, exit_code, result, error},
for a result and for an error alike (a rejected input lists its problems); text goes to stderr."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lcvn_bench.cli.main import main
from lcvn_bench.dataset.export import export_dataset
from lcvn_bench.dataset.splits import split_stage
from lcvn_bench.dataset.synthetic import write_synthetic_build

KEYS = {"schema", "command", "exit_code", "result", "error"}


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    cap = capsys.readouterr()
    return int(exc.value.code or 0), json.loads(cap.out), cap.err


def _export_paths(dataset: Path, tmp_path: Path) -> list[str]:
    inp = tmp_path / "in"
    return [
        "--store", str(inp / "store"), "--segments", str(inp / "segments.parquet"),
        "--instructions", str(inp / "instructions.parquet"), "--splits", str(tmp_path / "05"),
        "--out", str(tmp_path / "ds2"),
    ]  # fmt: skip


@pytest.fixture
def dataset(tmp_path: Path) -> Path:
    p = write_synthetic_build(tmp_path / "in")
    split_stage(p["segments"], tmp_path / "05")
    export_dataset(p["store"], p["segments"], p["instructions"], tmp_path / "05", tmp_path / "ds")
    return tmp_path / "ds"


def test_results_and_errors_share_the_envelope(dataset: Path, tmp_path: Path, capsys) -> None:
    pred = tmp_path / "p.jsonl"
    argv = ["baseline", "stand-still", "--dataset", str(dataset), "--split", "val_seen", "--out", str(pred)]
    code, doc, _ = _run([*argv, "--json"], capsys)
    assert code == 0 and set(doc) == KEYS and doc["error"] is None
    assert doc["command"] == "baseline" and doc["result"]["predictions_path"] == str(pred)

    code, doc, _ = _run(["score", str(pred), "--json"], capsys)
    assert code == 0 and set(doc) == KEYS and doc["error"] is None and doc["result"]["scores"]

    bad = tmp_path / "bad.jsonl"
    bad.write_text(pred.read_text().splitlines()[0] + "\n{not json\n")
    code, doc, err = _run(["score", str(bad), "--json"], capsys)
    assert code == 2 and set(doc) == KEYS and doc["result"] is None and doc["exit_code"] == 2
    assert doc["command"] == "score" and doc["error"]["kind"] == "ValidationFailed"
    assert any(p["code"] == "E_JSON_INVALID" and p["line"] == 2 for p in doc["error"]["problems"])
    assert "input rejected" in err  # the human line still goes to stderr


def test_a_bad_option_value_gives_the_error_envelope(tmp_path: Path, capsys) -> None:
    code, doc, err = _run(["inspect", str(tmp_path / "missing"), "--json"], capsys)
    assert code == 2 and set(doc) == KEYS and doc["command"] == "inspect" and doc["result"] is None
    assert "does not exist" in doc["error"]["message"] and "does not exist" in err


def test_inspect_json_has_the_envelope(tmp_path: Path, capsys) -> None:
    (tmp_path / "raw").mkdir()
    code, doc, _ = _run(["inspect", str(tmp_path / "raw"), "--json"], capsys)
    assert set(doc) == KEYS and doc["command"] == "inspect" and doc["exit_code"] == code
    assert "tree" in doc["result"]


def test_dataset_commands_take_json(dataset: Path, tmp_path: Path, capsys) -> None:
    code, doc, _ = _run(["push", str(dataset), "--repo-id", "org/x", "--dry-run", "--json"], capsys)
    assert code == 0 and doc["command"] == "push" and doc["result"]["dry_run"] is True
    code, doc, _ = _run(["export", "--json", *_export_paths(dataset, tmp_path)], capsys)
    assert code == 0 and doc["command"] == "export" and doc["result"]["splits"]["train"]["rows"] > 0
