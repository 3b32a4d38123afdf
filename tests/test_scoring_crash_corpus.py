"""Hostile predictions files: the table-driven crash corpus (tests/data/scoring/crash/cases.json) and
random byte mutations of a valid file. Each must end in exit 0 or 2, never a traceback, in bounded
memory."""

from __future__ import annotations

import json
import shutil
import tracemalloc
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_scoring_support import make_manifest

from lcvn_bench.cli.main import main
from lcvn_bench.errors import ValidationFailed
from lcvn_bench.scoring.score import score_predictions

CORPUS = Path(__file__).parent / "data" / "scoring" / "crash"
CASES = json.loads((CORPUS / "cases.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def manifest(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    # the corpus files predict the episodes of this manifest (3 trajectories, T = 5..6)
    return make_manifest(tmp_path_factory.mktemp("m"), n=3, t_range=(5, 7))


def _score(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return int(exc.value.code or 0), out.out + out.err


def test_corpus_covers_every_class_and_the_manifest(manifest: tuple[dict[str, Any], Path]) -> None:
    m, _ = manifest
    files = sorted(p.name for p in CORPUS.glob("*.jsonl"))
    assert files == sorted(c["file"] for c in CASES)
    ids = {e["id"] for e in m["episodes"]}
    valid = CORPUS / "image_unreadable.jsonl"
    assert {json.loads(ln)["id"] for ln in valid.read_text().splitlines()[1:]} == ids


@pytest.mark.parametrize("case", CASES, ids=[c["file"] for c in CASES])
def test_crash_corpus_is_rejected_cleanly(
    case: dict[str, Any], manifest: tuple[dict[str, Any], Path], capsys: pytest.CaptureFixture[str]
) -> None:
    _, mpath = manifest
    f = CORPUS / case["file"]
    tracemalloc.start()
    try:
        rc, out = _score(["score", str(f), "--manifest", str(mpath), "--workers", "1"], capsys)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert rc == 2, out
    assert "Traceback" not in out
    where = f"{f}:{case['line']}"
    if case["id"] is not None:
        where += f" id={case['id']}"
    if case["path"] is not None:
        where += f" {case['path']}"
    assert f"{where}: [{case['code']}]" in out, out
    assert peak < 64 << 20, peak
    if "message_has" in case:
        assert case["message_has"] in out
        # the frame is named as written in the file, not by its resolved location
        assert str((CORPUS / "frames").resolve()) not in out.replace(str(f), "")
    if "total_at_least" in case:
        assert int(out.split("input rejected, ")[1].split(" ")[0]) >= case["total_at_least"]


def test_large_blank_file_is_read_in_bounded_memory(
    manifest: tuple[dict[str, Any], Path], tmp_path: Path
) -> None:
    m, _ = manifest
    f = tmp_path / "blank.jsonl"
    with open(f, "wb") as out:
        block = b"\n" * (1 << 20)
        for _ in range(48):  # 48 MiB of blank lines: v1 held the whole file (and its split) in memory
            out.write(block)
    tracemalloc.start()
    try:
        with pytest.raises(ValidationFailed) as exc:
            score_predictions(f, m)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert exc.value.total >= 48 << 20
    assert {p.code for p in exc.value.problems} == {"E_BLANK_LINE"}
    assert peak < 16 << 20, peak


def test_long_line_is_skipped_without_being_kept(
    manifest: tuple[dict[str, Any], Path], tmp_path: Path
) -> None:
    m, _ = manifest
    f = tmp_path / "long.jsonl"
    f.write_bytes(b'{"format": "' + b"x" * (8 << 20) + b'"}\n')
    tracemalloc.start()
    try:
        with pytest.raises(ValidationFailed) as exc:
            score_predictions(f, m)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert exc.value.problems[0].code == "E_LINE_TOO_LARGE" and exc.value.problems[0].line == 1
    assert peak < 6 << 20, peak


@pytest.fixture(scope="module")
def valid_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("valid")
    shutil.copytree(CORPUS / "frames", d / "frames")
    text = (CORPUS / "image_unreadable.jsonl").read_text(encoding="utf-8")
    # the one bad frame of that corpus file replaced: a valid imagination submission
    (d / "p.jsonl").write_text(text.replace("frames/corrupt.png", "frames/ok0.png"), encoding="utf-8")
    return d


def test_the_mutation_seed_file_is_valid(valid_dir: Path, manifest: tuple[dict[str, Any], Path]) -> None:
    m, _ = manifest
    s = score_predictions(valid_dir / "p.jsonl", m, workers=1)
    assert s["imagination"]["n_rollout_episodes"] == len(m["episodes"])


_MUTATION = st.lists(
    st.tuples(
        st.sampled_from(["flip", "insert", "delete", "repeat"]),
        st.floats(0, 1, exclude_max=True),
        st.binary(min_size=1, max_size=8),
    ),
    min_size=1,
    max_size=6,
)


def _mutate(data: bytes, ops: list[tuple[str, float, bytes]]) -> bytes:
    b = bytearray(data)
    for op, where, payload in ops:
        i = int(where * len(b)) if b else 0
        if op == "flip" and b:
            b[i] ^= payload[0] or 1
        elif op == "insert":
            b[i:i] = payload
        elif op == "delete":
            del b[i : i + len(payload)]
        else:  # repeat a slice, e.g. a whole line or a number's digits
            b[i:i] = b[i : i + 64 * len(payload)] * 4
    return bytes(b)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=_MUTATION)
def test_random_byte_mutations_exit_0_or_2(
    ops: list[tuple[str, float, bytes]],
    valid_dir: Path,
    manifest: tuple[dict[str, Any], Path],
    capsys: pytest.CaptureFixture[str],
) -> None:
    _, mpath = manifest
    f = valid_dir / "mutated.jsonl"
    f.write_bytes(_mutate((valid_dir / "p.jsonl").read_bytes(), ops))
    tracemalloc.start()
    try:
        rc, out = _score(
            ["score", str(f), "--manifest", str(mpath), "--workers", "1", "--out", str(valid_dir / "s.json")],
            capsys,
        )
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert rc in (0, 2), out
    assert "Traceback" not in out
    assert peak < 64 << 20, peak
    if rc == 2:
        assert "[E_" in out
