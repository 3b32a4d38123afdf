"""``lcvn-bench ingest``: prints the report, exit codes 0 / 4 / 2."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from test_sources_logs import FlatFrames, make_log

from lcvn_bench.cli.main import main
from lcvn_bench.rawformats.go_stanford import write_go_stanford_folder
from lcvn_bench.rawformats.scand import write_scand_bag
from lcvn_bench.tables import read_table, table_to_trajectories


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


@pytest.fixture()
def raw(tmp_path):
    write_scand_bag(tmp_path / "raw" / "random_mdps" / "A_Spot_c.bag", make_log(duration_s=8))
    xy = np.c_[np.arange(12) * 0.1, np.zeros(12)]
    write_go_stanford_folder(tmp_path / "raw" / "go" / "no5_1", FlatFrames(12, 160, 120), xy, np.zeros(12))
    return tmp_path / "raw"


def test_ingest_ok_size_rate_and_report(raw, tmp_path, capsys):
    code, out, _ = _run(
        ["ingest", str(raw), "--out", str(tmp_path / "st"), "--size", "320x240", "--rate", "5"], capsys
    )
    assert code == 0
    assert "random_mdps/A_Spot_c.bag" in out and "written" in out
    trajs = table_to_trajectories(read_table(tmp_path / "st", "trajectories"))
    assert {t.width for t in trajs} == {320}
    scand = [t for t in trajs if t.source == "scand"]
    assert all(np.all(np.diff(t.t_ns) == 200_000_000) for t in scand)
    rep = json.loads((tmp_path / "st" / "_report.json").read_text())
    assert rep["config"]["rate_hz"] == 5 and rep["totals"]["failed"] == 0


def test_ingest_partial_failure_exit_4_and_source_filter(raw, tmp_path, capsys):
    write_go_stanford_folder(
        raw / "go" / "no5_2", FlatFrames(5, 16, 12), np.zeros((5, 2)), np.zeros(5), omit_pickle=True
    )
    code, out, _ = _run(
        ["ingest", str(raw), "--out", str(tmp_path / "st"), "--source", "go_stanford"], capsys
    )
    assert code == 4
    assert "failed" in out and "no traj_data.pkl" in out and "A_Spot_c" not in out
    code2, out2, _ = _run(
        ["ingest", str(raw), "--out", str(tmp_path / "st"), "--source", "go_stanford"], capsys
    )
    assert code2 == 4 and "cached" in out2


@pytest.mark.parametrize(
    "extra, msg",
    [
        (["--size", "big"], "WIDTHxHEIGHT"),
        (["--source", "kitti"], "unknown source"),
        (["--rate", "0"], "rate_hz"),
    ],
)
def test_ingest_usage_errors_one_line(raw, tmp_path, capsys, extra, msg):
    code, _, err = _run(["ingest", str(raw), "--out", str(tmp_path / "st"), *extra], capsys)
    assert code == 2 and msg in err and err.count("\n") == 1 and "Traceback" not in err


def test_ingest_empty_root(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    code, _, err = _run(["ingest", str(tmp_path / "empty"), "--out", str(tmp_path / "st")], capsys)
    assert code == 2 and "no recordings" in err


def test_ingest_help_has_example_and_stays_light():
    code = (
        "import sys; from lcvn_bench.cli.main import main\n"
        "try:\n    main(['ingest', '--help'])\nexcept SystemExit:\n    pass\n"
        "assert 'torch' not in sys.modules and 'transformers' not in sys.modules\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "Example: lcvn-bench ingest" in out and "--workers" in out
