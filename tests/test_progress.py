"""Progress a person can watch: plain lines without a terminal, a bar only on one."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from test_baselines_data import make_dataset

from lcvn_bench import progress

LINE = re.compile(
    r"^training: step (\d+)/(\d+) \(\d+%\) \| loss [-\d.e]+ \| [\d.e+]+ steps/s \| (ETA \d+\w+|done in \w+)"
)


def test_reporter_prints_a_line_at_every_multiple_and_the_last() -> None:
    out = io.StringIO()
    rep = progress.Reporter(25, label="training", unit="step", bar=False, line_to=out, every=10)
    for done in range(1, 26):
        rep.update(done, loss=1.0 / done)
    lines = out.getvalue().splitlines()
    assert [int(LINE.match(x).group(1)) for x in lines] == [10, 20, 25]  # type: ignore[union-attr]
    assert "ETA" in lines[0] and "done in" in lines[-1]
    assert "loss 0.1 " in lines[0]


def test_a_resumed_run_counts_from_its_start() -> None:
    out = io.StringIO()
    rep = progress.Reporter(40, label="training", unit="step", start=30, bar=False, line_to=out, every=10)
    rep.update(40, loss=0.5)
    assert out.getvalue().startswith("training: step 40/40 (100%)")


def test_forced_progress_without_a_terminal_writes_lines_not_a_bar(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("LCVN_BENCH_PROGRESS", "1")
    assert list(progress.track(range(3), total=3, label="scoring")) == [0, 1, 2]
    err = capsys.readouterr().err
    assert err.splitlines() == [err.splitlines()[-1]] and err.startswith("scoring: 3/3 (100%)")
    assert "\x1b[" not in err and "\r" not in err  # no terminal control codes in a log


def test_off_means_nothing(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("LCVN_BENCH_PROGRESS", "0")
    list(progress.track(range(3), total=3, label="scoring"))
    chunks = list(progress.track_chunks(list(range(5)), 2, label="navigating"))
    assert [len(c) for c in chunks] == [2, 2, 1]
    assert capsys.readouterr() == ("", "")


def test_chunks_count_items(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("LCVN_BENCH_PROGRESS", "1")
    list(progress.track_chunks(list(range(5)), 4, label="navigating", unit="episode"))
    assert capsys.readouterr().err.startswith("navigating: episode 5/5 (100%)")


@pytest.mark.models
def test_train_into_a_log_file_shows_progress_lines(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "ds")
    env = {k: v for k, v in os.environ.items() if k != "LCVN_BENCH_PROGRESS"}  # as a user's shell
    log = tmp_path / "log"
    with open(log, "w") as f:
        proc = subprocess.run(
            [sys.executable, "-m", "lcvn_bench.cli.main", "train", "wm", "--preset", "tiny",
             "--dataset", str(data), "--out", str(tmp_path / "run"), "--max-steps", "12",
             "--log-every", "4", "--batch-size", "4"],
            stdout=f, stderr=subprocess.PIPE, env=env, text=True, timeout=600,
        )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = log.read_text().splitlines()
    steps = [int(m.group(1)) for m in map(LINE.match, lines) if m]
    assert steps == [4, 8, 12], lines
    assert lines[-1].startswith("trained lcvn-wm")  # the last line is still the summary
