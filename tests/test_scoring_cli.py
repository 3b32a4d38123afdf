"""`lcvn-bench score` end to end: scores.json, CSV, leaderboard entry, plots; option errors."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from test_scoring_imagination import _imag_world
from test_scoring_support import header, make_manifest, noisy_episodes, write_lines

from lcvn_bench.cli.main import main
from lcvn_bench.scoring.protocol import load_protocol


def _run(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    return int(exc.value.code or 0)


def test_score_writes_all_outputs(tmp_path: Path) -> None:
    m, mpath = make_manifest(tmp_path, n=8)
    p = write_lines(tmp_path / "p.jsonl", [header(team="t"), *noisy_episodes(m, 1)])
    rc = _run(
        [
            "score",
            str(p),
            "--manifest",
            str(mpath),
            "--episodes-csv",
            str(tmp_path / "e.csv"),
            "--leaderboard-entry",
            str(tmp_path / "lb.json"),
            "--plots",
            str(tmp_path / "plots"),
        ]
    )
    assert rc == 0
    # the default output is named after the predictions, so the next run cannot overwrite it
    assert not (tmp_path / "scores.json").exists()
    s = json.loads((tmp_path / "p.scores.json").read_text())
    assert s["protocol"] == {"name": "lcvn-v2", "sha256": load_protocol().sha256}
    assert s["manifest_sha256"] == m["sha256"] and len(s["predictions_sha256"]) == 64
    rows = list(csv.DictReader((tmp_path / "e.csv").open()))
    assert len(rows) == m["n_episodes"] and {"ate_m", "success", "source", "style"} <= set(rows[0])
    lb = json.loads((tmp_path / "lb.json").read_text())
    assert lb["method"]["team"] == "t" and lb["metrics"]["navigation"]["ate_m"] == s["navigation"]["ate_m"]
    assert sorted(f.name for f in (tmp_path / "plots").iterdir()) == [
        "best_trajectory.png",
        "median_trajectory.png",
        "worst_trajectory.png",
    ]


def test_plots_include_filmstrips_with_imagination(tmp_path: Path) -> None:
    _, mpath, p = _imag_world(tmp_path)
    assert _run(["score", str(p), "--manifest", str(mpath), "--plots", str(tmp_path / "pl")]) == 0
    assert (tmp_path / "pl" / "worst_frames.png").exists()


def test_score_from_dataset_dir_and_option_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from test_scoring_support import synth_trajectories, write_dataset

    from lcvn_bench.scoring.manifest import manifest_from_dataset

    write_dataset(tmp_path / "ds", "val_seen", synth_trajectories(4, seed=2))
    m = manifest_from_dataset(tmp_path / "ds", "val_seen")
    p = write_lines(tmp_path / "p.jsonl", [header(), *noisy_episodes(m, 2)])
    assert _run(["score", str(p), "--dataset", str(tmp_path / "ds"), "--split", "val_seen"]) == 0
    assert _run(["score", str(p)]) == 2
    assert (
        _run(
            [
                "score",
                str(p),
                "--dataset",
                str(tmp_path / "ds"),
                "--split",
                "val_seen",
                "--length-policy",
                "truncate",
                "--leaderboard-entry",
                str(tmp_path / "x.json"),
            ]
        )
        == 2
    )
    assert "Traceback" not in capsys.readouterr().err
