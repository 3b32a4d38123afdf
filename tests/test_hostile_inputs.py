"""Hostile and broken inputs, second round: large crafted pickles (nested keys, hash floods, shared
references) through ``safe_load``, ``ingest -j 1 / -j 2`` and ``import-lcvn``; a decoder that
crashes or runs past its budget in its child process; file names that are not text."""

from __future__ import annotations

import ctypes
import importlib.util
import json
import os
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from test_sources_logs import FlatFrames

from lcvn_bench.cli.main import main
from lcvn_bench.errors import SourceError
from lcvn_bench.ingest.isolate import Crashed, DecodeLimits, run_isolated
from lcvn_bench.rawformats.go_stanford import write_go_stanford_folder
from lcvn_bench.safepickle import safe_load

CORPUS_DIR = Path(__file__).parent / "data" / "pickles"
#: What "refused quickly" means on this machine (2 shared cores): per file, wall clock and memory.
REFUSE_S = 5.0
REFUSE_BYTES = 64 * 1024 * 1024


def _generator():
    spec = importlib.util.spec_from_file_location("make_corpus", CORPUS_DIR / "make_corpus.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


GEN = _generator()
LARGE = GEN.large_corpus()


@pytest.fixture(scope="module")
def large_files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("large_pickles")
    out = {}
    for name, (_, data, _) in LARGE.items():
        out[name] = d / f"{name}.pkl"
        out[name].write_bytes(data)
    return out


def test_the_large_attacks_are_what_they_claim() -> None:
    # the floods really collide, the nesting is really deep, the file really is 64 MB
    pairs = GEN._colliding_int_pairs(200)
    assert len({hash(p) for p in pairs}) == 1 and len(set(pairs)) == 200
    assert all(abs(b) < 2**61 for _, b in pairs)
    assert len({hash(k * (2**61 - 1)) for k in range(1, 200)}) == 1
    assert LARGE["large_deep_tuple_key"][1].count(b"\x85") == 400_000
    assert len(LARGE["large_shared_references"][1]) > 60 * 1024 * 1024


@pytest.mark.parametrize("name", sorted(LARGE))
def test_large_attack_is_refused_fast_and_small(name: str, large_files: dict[str, Path]) -> None:
    safe_load(b"\x80\x02}q\x00.")  # first-use imports outside the measurement
    t0 = time.perf_counter()
    with pytest.raises(SourceError) as exc:
        safe_load(large_files[name])
    took = time.perf_counter() - t0
    msg = str(exc.value)
    assert msg.startswith(f"{large_files[name]}: refused: ") and "\n" not in msg
    assert LARGE[name][2] in msg
    assert took < REFUSE_S, f"{name}: {took:.2f} s"
    # memory, measured apart (tracemalloc slows the loader: its time budget may be what refuses)
    tracemalloc.start()
    try:
        with pytest.raises(SourceError):
            safe_load(large_files[name])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < REFUSE_BYTES, f"{name}: peak {peak} bytes"


def _refused_for_its_reason(name: str, message: str) -> bool:
    # on an overloaded machine the per-file time budget may stop a file before its opcode cap does:
    # a refusal either way, each within the budget
    return LARGE[name][2] in message or "budget of one file" in message


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return int(exc.value.code or 0), out.out, out.err


def _raw_tree(root: Path, large_files: dict[str, Path]) -> None:
    write_go_stanford_folder(
        root / "go_stanford" / "no1_good",
        FlatFrames(6, 16, 12),
        np.c_[np.arange(6) * 0.2, np.zeros(6)],
        np.zeros(6),
    )
    for name, path in large_files.items():
        folder = write_go_stanford_folder(
            root / "go_stanford" / f"no1_{name}", FlatFrames(2, 16, 12), np.zeros((2, 2)), np.zeros(2)
        )
        (folder / "traj_data.pkl").write_bytes(path.read_bytes())


@pytest.mark.parametrize("workers", [1, 2])
def test_large_attacks_through_ingest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], large_files: dict[str, Path], workers: int
) -> None:
    _raw_tree(tmp_path / "raw", large_files)
    t0 = time.perf_counter()
    code, out, err = _run(
        ["ingest", str(tmp_path / "raw"), "-o", str(tmp_path / "st"), "-j", str(workers)], capsys
    )
    took = time.perf_counter() - t0
    assert code == 4, out + err
    assert "Traceback" not in out + err
    rep = {
        Path(r["recording_id"]).name: r
        for r in json.loads((tmp_path / "st" / "_report.json").read_text())["recordings"]
    }
    assert rep["no1_good"]["status"] == "written" and rep["no1_good"]["frames"] == 6
    assert (tmp_path / "st" / "go_stanford" / "no1_good.parquet").is_file()
    for name in LARGE:
        r = rep[f"no1_{name}"]
        assert r["status"] == "failed" and _refused_for_its_reason(name, r["error"]), r
        assert "\n" not in r["error"]
        assert f"no1_{name}" in r["error"]
    # every refusal within its budget: the whole run (6 recordings, process start-up included)
    assert took < REFUSE_S * len(LARGE), f"{took:.1f} s"


def test_large_attacks_through_import_lcvn(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], large_files: dict[str, Path]
) -> None:
    from test_lcvn_folder import _traj

    from lcvn_bench.lcvn_folder import write_split

    root = tmp_path / "release"
    write_split(root, "val_seen", [_traj("no1_good_0", "go_stanford", 4)])
    frames = {
        p.name: p.read_bytes() for p in (root / "val_seen" / "no1_good_0").iterdir() if p.suffix == ".jpg"
    }
    for name, path in large_files.items():
        d = root / "val_seen" / f"no1_{name}_0"
        d.mkdir()
        for fname, data in frames.items():
            (d / fname).write_bytes(data)
        (d / "traj_data.pkl").write_bytes(path.read_bytes())
    t0 = time.perf_counter()
    code, out, err = _run(["import-lcvn", str(root), "--out", str(tmp_path / "work")], capsys)
    took = time.perf_counter() - t0
    assert code == 4 and "imported 1 trajectories" in out and "Traceback" not in out + err
    report = json.loads((tmp_path / "work" / "reports" / "import-lcvn.json").read_text())
    problems = [p for s in report["splits"].values() for p in s["problems"]]
    assert len(problems) == len(LARGE)
    for name in LARGE:
        (p,) = [p for p in problems if f"no1_{name}_0" in p]  # one rendered line per folder
        assert "E_PICKLE_UNREADABLE" in p and _refused_for_its_reason(name, p) and "\n" not in p
    assert took < REFUSE_S * len(LARGE), f"{took:.1f} s"


# --- a decoder that crashes or runs away costs its recording, not the run ------------------------


def _spin(_: object) -> None:
    while True:
        pass


def test_a_crashing_decoder_is_one_failure() -> None:
    out = run_isolated(ctypes.string_at, 0, DecodeLimits())  # reads address 0: SIGSEGV in C
    assert isinstance(out, Crashed) and "crashed (killed by SIGSEGV)" in out.reason


def test_cpu_and_memory_budgets_stop_the_child() -> None:
    out = run_isolated(_spin, None, DecodeLimits(cpu_s=1))
    assert isinstance(out, Crashed) and "over the 1 s CPU budget" in out.reason
    out = run_isolated(bytearray, 4 << 30, DecodeLimits(memory_mb=1024))  # asks for 4 GiB
    assert isinstance(out, Crashed) and "over the 1024 MiB memory budget" in out.reason
    out = run_isolated(_spin, None, DecodeLimits(cpu_s=0, wall_s=1.0))
    assert isinstance(out, Crashed) and "wall-clock budget" in out.reason
    assert run_isolated(len, [1, 2, 3], DecodeLimits()) == 3  # and a good result comes back


# --- file names are bytes -------------------------------------------------------------------------


def _scand_bag(path: Path) -> Path:
    from test_ingest_reference_and_stamps import _bag
    from test_sources_logs import make_log

    return _bag(path, make_log(duration_s=8))


def test_undecodable_newline_and_long_names_fail_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    raw = tmp_path / "raw"
    good = _scand_bag(raw / "random_mdps" / "good.bag")
    data = good.read_bytes()
    bad_names = {
        b"\xff\xfe.bag": "not valid UTF-8",
        b"new\nline.bag": "control character",
        b"l" * 240 + b".bag": "-byte recording key",
    }
    folder = os.fsencode(raw / "random_mdps")
    for name in bad_names:
        with open(os.path.join(folder, name), "wb") as f:
            f.write(data)
    # an undecodable folder with nothing to ingest in it, and a GO Stanford folder holding a stray
    # undecodable file (hashed into the folder's fingerprint)
    os.makedirs(os.path.join(os.fsencode(raw), b"notes-\xe9"))
    gs = write_go_stanford_folder(
        raw / "go_stanford" / "no1_run",
        FlatFrames(6, 16, 12),
        np.c_[np.arange(6) * 0.2, np.zeros(6)],
        np.zeros(6),
    )
    with open(os.path.join(os.fsencode(gs), b"stray-\xff.txt"), "wb") as f:
        f.write(b"x")
    code, out, err = _run(["ingest", str(raw), "-o", str(tmp_path / "st")], capsys)
    assert code == 4, out + err
    assert "Traceback" not in out + err
    out.encode("utf-8")  # everything printed is text
    report = json.loads((tmp_path / "st" / "_report.json").read_text())
    recs = report["recordings"]
    by_status: dict[str, list[dict]] = {}
    for r in recs:
        by_status.setdefault(r["status"], []).append(r)
    written = {r["key"] for r in by_status["written"]}
    assert written == {"random_mdps_good", "no1_run"}
    assert (tmp_path / "st" / "scand" / "random_mdps_good.parquet").is_file()
    failed = by_status["failed"]
    assert len(failed) == len(bad_names)
    for name, why in bad_names.items():
        label = name.decode("utf-8", "backslashreplace").replace("\n", "\\n")
        (r,) = [r for r in failed if label in r["error"]]
        assert why in r["error"] and "\n" not in r["error"]
        assert label in out  # named on the summary too, on one line
    # the report holds only text a JSON reader and a UTF-8 terminal accept
    json.dumps(report, ensure_ascii=False).encode("utf-8")
