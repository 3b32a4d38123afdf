"""The restricted unpickler against a corpus of crafted pickles (tests/data/pickles), directly and
through ``ingest``, ``inspect`` and ``import-lcvn``; plus the frame-number rule."""

from __future__ import annotations

import importlib.util
import json
import pickle
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from test_sources_logs import FlatFrames

from lcvn_bench.cli.main import main
from lcvn_bench.errors import SourceError
from lcvn_bench.lcvnfmt.common import frame_index
from lcvn_bench.rawformats.go_stanford import write_go_stanford_folder
from lcvn_bench.safepickle import safe_load

CORPUS_DIR = Path(__file__).parent / "data" / "pickles"
MANIFEST = json.loads((CORPUS_DIR / "MANIFEST.json").read_text())
NAMES = sorted(MANIFEST)


def _generator():
    spec = importlib.util.spec_from_file_location("make_corpus", CORPUS_DIR / "make_corpus.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_corpus_files_are_what_the_generator_writes() -> None:
    corpus = _generator().CORPUS
    assert sorted(corpus) == NAMES
    assert sorted(p.stem for p in CORPUS_DIR.glob("*.pkl")) == NAMES
    for name, (_, data, reason) in corpus.items():
        assert (CORPUS_DIR / f"{name}.pkl").read_bytes() == data, name
        assert MANIFEST[name]["reason"] == reason and MANIFEST[name]["bytes"] == len(data)


def _reason(exc: SourceError, label: str) -> str:
    msg = str(exc)
    assert msg.startswith(label + ": ") and "\n" not in msg
    return msg[len(label) + 2 :]


@pytest.mark.parametrize("name", NAMES)
def test_crafted_pickle_is_refused_without_imports_or_memory(name: str) -> None:
    path = CORPUS_DIR / f"{name}.pkl"
    safe_load(pickle.dumps({"warm": np.zeros(2)}))  # first-use imports happen outside the measurement
    before = set(sys.modules)
    defaults = {f: getattr(f, "__defaults__", None) for f in (np.frombuffer, np.asarray, np.zeros)}
    tracemalloc.start()
    try:
        with pytest.raises(SourceError) as exc:
            safe_load(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert MANIFEST[name]["reason"] in _reason(exc.value, str(path))
    assert set(sys.modules) == before  # nothing imported (no encodings.*, no os.system's module)
    assert peak < 16 * 1024 * 1024, f"{name}: peak {peak} bytes"  # the 2 GB asks allocate nothing
    assert {f: getattr(f, "__defaults__", None) for f in defaults} == defaults
    assert not Path("/tmp/lcvn-pwned").exists()


def test_plain_data_still_loads() -> None:
    fortran = np.asfortranarray(np.arange(6.0).reshape(2, 3))
    data = {
        "big_endian": np.arange(4, dtype=">f8"),
        "fortran": fortran,
        "empty": np.zeros((0, 2)),
        "zero_d": np.array(3.5),
        "flags": np.array([True, False]),
        "c": np.array([1 + 2j]),
        "u8": np.arange(3, dtype=np.uint8),
        "shared": [np.ones(2)] * 2,
        "nested": {"a": [1, (2.0, "x")], "b": frozenset({1}), "z": 3 + 4j, "ba": bytearray(b"\x01")},
    }
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
        out = safe_load(pickle.dumps(data, protocol=protocol))
        for k in ("big_endian", "fortran", "empty", "zero_d", "flags", "c", "u8"):
            np.testing.assert_array_equal(out[k], data[k])
            assert out[k].dtype == data[k].dtype and out[k].shape == data[k].shape, (protocol, k)
            assert out[k].flags.writeable and out[k].base is None  # a copy, not a view of the file
        assert out["nested"] == data["nested"]
        np.testing.assert_array_equal(out["shared"][1], np.ones(2))


def test_python2_style_pickle_loads() -> None:
    # protocol 2 as Python 2 writes it: str (bytes) data through SHORT_BINSTRING, __builtin__ names
    def glob(module: bytes, name: bytes) -> bytes:
        return b"c" + module + b"\n" + name + b"\n"

    dtype = (
        glob(b"numpy", b"dtype")
        + b"(U\x02f8K\x00K\x01tR"
        + b"(K\x03U\x01<NNNJ\xff\xff\xff\xffJ\xff\xff\xff\xffK\x00tb"
    )
    array = (
        glob(b"numpy.core.multiarray", b"_reconstruct")
        + b"("
        + glob(b"numpy", b"ndarray")
        + b"(K\x00tU\x01btR"
        + b"(K\x01(K\x01t"
        + dtype
        + b"\x89U\x08"
        + np.float64(1.0).tobytes()
        + b"tb"
    )
    raw = b"\x80\x02}(U\x03yaw" + array + b"U\x01s" + glob(b"__builtin__", b"set") + b"(](K\x01etRu."
    out = safe_load(raw)
    np.testing.assert_array_equal(out["yaw"], [1.0])
    assert out["s"] == {1}


def _tree_with_corpus(root: Path) -> list[str]:
    write_go_stanford_folder(
        root / "go_stanford" / "no1_good",
        FlatFrames(6, 16, 12),
        np.c_[np.arange(6) * 0.2, np.zeros(6)],
        np.zeros(6),
    )
    for name in NAMES:
        folder = write_go_stanford_folder(
            root / "go_stanford" / f"no1_{name}", FlatFrames(2, 16, 12), np.zeros((2, 2)), np.zeros(2)
        )
        (folder / "traj_data.pkl").write_bytes((CORPUS_DIR / f"{name}.pkl").read_bytes())
    return [f"no1_{n}" for n in NAMES]


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


@pytest.mark.parametrize("workers", [1, 2])
def test_corpus_through_ingest(tmp_path: Path, capsys, workers: int) -> None:
    crafted = _tree_with_corpus(tmp_path / "raw")
    code, out, err = _run(
        ["ingest", str(tmp_path / "raw"), "-o", str(tmp_path / "st"), "-j", str(workers)], capsys
    )
    assert code == 4, err
    rep = {
        Path(r["recording_id"]).name: r
        for r in json.loads((tmp_path / "st" / "_report.json").read_text())["recordings"]
    }
    assert rep["no1_good"]["status"] == "written" and rep["no1_good"]["frames"] > 0
    for folder, name in zip(crafted, NAMES, strict=True):
        r = rep[folder]
        assert r["status"] == "failed", folder
        assert "\n" not in r["error"] and MANIFEST[name]["reason"] in r["error"], (folder, r["error"])
    assert "Traceback" not in out + err


def test_corpus_through_inspect(tmp_path: Path, capsys) -> None:
    crafted = _tree_with_corpus(tmp_path / "raw")
    code, out, err = _run(["inspect", str(tmp_path / "raw"), "--json", "--all"], capsys)
    assert code == 4 and "Traceback" not in err
    recs = {Path(r["path"]).name: r for r in json.loads(out)["result"]["tree"]["recordings"]}
    assert recs["no1_good"]["error"] is None
    for folder, name in zip(crafted, NAMES, strict=True):
        assert MANIFEST[name]["reason"] in recs[folder]["error"] and "\n" not in recs[folder]["error"]


def test_corpus_through_import_lcvn(tmp_path: Path, capsys) -> None:
    from test_lcvn_folder import _traj

    from lcvn_bench.lcvn_folder import write_split

    root = tmp_path / "release"
    write_split(root, "val_seen", [_traj("no1_good_0", "go_stanford", 4)])
    good = (root / "val_seen" / "no1_good_0").iterdir()
    frames = {p.name: p.read_bytes() for p in good if p.suffix == ".jpg"}
    for name in NAMES:
        d = root / "val_seen" / f"no1_{name}_0"
        d.mkdir()
        for fname, data in frames.items():
            (d / fname).write_bytes(data)
        (d / "traj_data.pkl").write_bytes((CORPUS_DIR / f"{name}.pkl").read_bytes())
    code, out, err = _run(["import-lcvn", str(root), "--out", str(tmp_path / "work")], capsys)
    assert code == 4 and "imported 1 trajectories" in out and "Traceback" not in err
    report = json.loads((tmp_path / "work" / "reports" / "import-lcvn.json").read_text())
    text = json.dumps(report)
    for name in NAMES:
        assert f"no1_{name}_0" in text
    problems = [p for s in report["splits"].values() for p in s["problems"]]
    assert len(problems) == len(NAMES)
    for name in NAMES:
        (p,) = [p for p in problems if f"no1_{name}_0" in json.dumps(p)]
        assert "E_PICKLE_UNREADABLE" in json.dumps(p) and MANIFEST[name]["reason"] in json.dumps(p)


# --------------------------------------------------------------------------------------------------
# One frame-number rule


@pytest.mark.parametrize(
    ("name", "index"),
    [
        ("0.jpg", 0),
        ("12.jpg", 12),
        ("².jpg", None),
        ("١.jpg", None),
        ("012.jpg", None),
        ("1.jpg\n", None),
        ("1.JPG", None),
        ("-1.jpg", None),
        ("+1.jpg", None),
        (" 1.jpg", None),
        ("1_0.jpg", None),
    ],
)
def test_frame_index_rule(name: str, index: int | None) -> None:
    assert frame_index(name) == index


def test_unicode_digit_frames_do_not_crash_reader_or_inspect(tmp_path: Path, capsys) -> None:
    folder = write_go_stanford_folder(
        tmp_path / "raw" / "go_stanford" / "no1_u",
        FlatFrames(6, 16, 12),
        np.c_[np.arange(6) * 0.2, np.zeros(6)],
        np.zeros(6),
    )
    (folder / "².jpg").write_bytes((folder / "1.jpg").read_bytes())
    (folder / "١٢.jpg").write_bytes((folder / "1.jpg").read_bytes())
    code, out, err = _run(["inspect", str(folder)], capsys)
    assert code == 0 and "Traceback" not in err and "not named <int>.jpg" in out
    code, out, err = _run(["ingest", str(tmp_path / "raw"), "-o", str(tmp_path / "st")], capsys)
    assert code == 0, out + err
    rep = json.loads((tmp_path / "st" / "_report.json").read_text())
    assert rep["recordings"][0]["frames"] == 6
