"""Hostile and broken inputs, second round: large crafted pickles (nested keys, hash floods, shared
references) through ``safe_load``, ``ingest -j 1 / -j 2`` and ``import-lcvn``; a decoder that
crashes or runs past its budget in its child process; file names that are not text."""

from __future__ import annotations

import argparse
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


def _blur_on_one_thread(size: int) -> int:
    import cv2

    from lcvn_bench.streams.frames import single_threaded

    with single_threaded():  # what every ingest child does first: resizes OpenCV's pool
        out = cv2.GaussianBlur(np.zeros((size, size, 3), np.uint8), (15, 15), 0)
    return int(out.shape[0])


def test_a_child_forked_after_opencv_used_its_threads_does_not_hang() -> None:
    import cv2

    cv2.setNumThreads(2)
    cv2.GaussianBlur(np.zeros((1500, 1500, 3), np.uint8), (15, 15), 0)  # OpenCV's pool now runs
    time.sleep(1.0)  # its worker stops spinning and waits on the pool's condition variable
    out = run_isolated(_blur_on_one_thread, 64, DecodeLimits(wall_s=20.0))
    assert out == 64, out  # a hang would come back as the wall-clock budget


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


# --- a clock that runs back -------------------------------------------------------------------------


def _bag_with_early_odometry(
    path: Path, early_s: float = 5.0, block_s: tuple[float, float] = (10.0, 12.0)
) -> Path:
    """A SCAND bag whose odometry messages of true time ``block_s`` were recorded ``early_s`` early
    (header stamps true, record times wrong): sampled on record time they are poses from the future."""
    from test_sources_logs import T0_NS, make_log

    from lcvn_bench.rawformats.ros import Stream, compressed_image_stream, odometry_stream, targets, write_bag

    log = make_log(duration_s=20)
    odom = odometry_stream("/odom", log)
    true_ns = odom.t_ns.copy()
    rec = true_ns.copy()
    block = (true_ns >= T0_NS + block_s[0] * 1e9) & (true_ns < T0_NS + block_s[1] * 1e9)
    rec[block] -= round(early_s * 1e9)
    order = np.argsort(rec, kind="stable")
    build = odom.build
    early = Stream(
        odom.topic,
        odom.msgtype,
        rec[order],
        lambda j: int(order[j]),
        lambda ts, i, stamp, seq: build(ts, i, int(true_ns[i]), seq),  # header = the true time
    )
    write_bag(targets(path, None), [compressed_image_stream("/image_raw/compressed", log, "camera"), early])
    return path


def _true_xy(t_ns: np.ndarray) -> np.ndarray:
    from test_sources_logs import T0_NS, route_pose

    return np.array([route_pose((t - T0_NS) / 1e9)[:2] for t in t_ns])


def _stored_speeds(trajs) -> np.ndarray:
    return np.concatenate(
        [np.hypot(*np.diff(t.xy_m, axis=0).T) / (np.diff(t.t_ns) / 1e9) for t in trajs if len(t) > 1]
    )


def test_a_block_recorded_early_is_dropped_and_reported(tmp_path: Path) -> None:
    from lcvn_bench.ingest.pipeline import ingest_recording
    from lcvn_bench.sources.specs import SPECS

    bag = _bag_with_early_odometry(tmp_path / "random_mdps" / "early.bag")
    trajs, rep = ingest_recording(bag, "scand")
    assert trajs
    assert rep.dropped_frames.get("clock_skew", 0) >= 8  # the 2 s block at 4 Hz, sampled 5 s early
    (note,) = [n for n in rep.notes if "clock_skew" in n]
    assert "pose topic /odom" in note and "5.00 s" in note
    # every stored pose is the route's at its time: odometry at 50 Hz lags a sample by < 20 ms, at
    # under 2 m/s that is < 0.04 m; a pose from 5 s later is metres away
    for t in trajs:
        assert np.max(np.hypot(*(t.xy_m - _true_xy(t.t_ns)).T)) < 0.1
    assert _stored_speeds(trajs).max() <= SPECS["scand"].max_speed_mps


def test_without_the_clock_check_the_speed_limit_cuts_the_jump(tmp_path: Path) -> None:
    from lcvn_bench.ingest.pipeline import ingest_recording
    from lcvn_bench.sources.specs import SPECS
    from lcvn_bench.streams.config import IngestConfig

    bag = _bag_with_early_odometry(tmp_path / "random_mdps" / "early.bag")
    trajs, rep = ingest_recording(bag, "scand", IngestConfig(max_clock_skew_s=0))
    assert rep.cut_steps.get("speed_jump", 0) >= 1
    (note,) = [n for n in rep.notes if "speed_jump" in n]
    assert f"faster than {SPECS['scand'].max_speed_mps:g} m/s" in note
    assert _stored_speeds(trajs).max() <= SPECS["scand"].max_speed_mps  # no stored step is the jump
    # the cut is at the jump: a trajectory ends where the early block starts being sampled (t = 5 s)
    from test_sources_logs import T0_NS

    ends = sorted(round((t.t_ns[-1] - T0_NS) / 1e9, 2) for t in trajs)
    assert any(4.5 <= e <= 5.0 for e in ends), ends
    # and the same bag with a clean clock has no cut, no note
    clean = _scand_bag(tmp_path / "random_mdps" / "clean.bag")
    trajs_c, rep_c = ingest_recording(clean, "scand")
    assert trajs_c
    assert "speed_jump" not in rep_c.cut_steps and "clock_skew" not in rep_c.dropped_frames
    assert not [n for n in rep_c.notes if "speed_jump" in n or "clock_skew" in n]


# --- nothing dropped unseen --------------------------------------------------------------------------


def test_length_mismatches_are_on_the_summary_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import h5py
    from test_sources_logs import route_pose

    from lcvn_bench.rawformats.recon import write_recon_hdf5
    from lcvn_bench.safepickle import safe_dumps

    raw = tmp_path / "raw"
    n = 50
    route = np.array([route_pose(k * 0.25) for k in range(n)])
    h5 = write_recon_hdf5(
        raw / "recon_release" / "jackal_2019-01-01_0_r00.hdf5",
        FlatFrames(n, 32, 24),
        np.c_[route[:, :2], np.zeros(n)],
        route[:, 2],
    )
    with h5py.File(h5, "r+") as f:  # 50 images, 40 positions, 45 yaws
        pos = f["jackal/position"][:40]
        del f["jackal/position"]
        f["jackal/position"] = pos
        yaw = f["jackal/yaw"][:45]
        del f["jackal/yaw"]
        f["jackal/yaw"] = yaw
    gs = write_go_stanford_folder(
        raw / "go_stanford" / "no1_len", FlatFrames(n, 16, 12), route[:, :2], route[:, 2]
    )
    (gs / "traj_data.pkl").write_bytes(safe_dumps({"position": route[:40, :2], "yaw": route[:45, 2]}))
    code, out, err = _run(["ingest", str(raw), "-o", str(tmp_path / "st")], capsys)
    assert code == 0, out + err
    rep = {r["source"]: r for r in json.loads((tmp_path / "st" / "_report.json").read_text())["recordings"]}
    # 50 - 40 rows of the longer arrays were left out, each source
    assert rep["recon"]["dropped_frames"]["length_mismatch"] == 10
    assert rep["go_stanford"]["dropped_frames"]["length_mismatch"] == 10
    lines = {src: [ln for ln in out.splitlines() if ln.startswith(src)] for src in ("recon", "go_stanford")}
    for src, (line,) in lines.items():
        assert "length_mismatch 10" in line and "array lengths disagree" in line, (src, line)


def test_nan_poses_print_no_numpy_warning(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    xy = np.c_[np.arange(12) * 0.2, np.zeros(12)]
    xy[4:6] = np.nan
    write_go_stanford_folder(
        tmp_path / "raw" / "go_stanford" / "no1_nan", FlatFrames(12, 16, 12), xy, np.zeros(12)
    )
    with pytest.raises(SystemExit) as exc:
        main(["ingest", str(tmp_path / "raw"), "-o", str(tmp_path / "st"), "-j", "1"])
    out = capfd.readouterr()  # file descriptors: the decoding child's stderr too
    assert exc.value.code == 0
    assert "RuntimeWarning" not in out.err and "invalid value" not in out.err, out.err
    (rec,) = json.loads((tmp_path / "st" / "_report.json").read_text())["recordings"]
    assert rec["dropped_frames"]["nan_pose"] == 2  # on record instead


def test_a_pickle_checkpoint_gets_one_line_naming_it_and_the_formats(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import torch

    from lcvn_bench.models.checkpoint import ACCEPTED

    legacy = tmp_path / "legacy"
    legacy.mkdir()
    (legacy / "config.json").write_text("{}")
    # a legacy training checkpoint: weights and a pickled object torch's weights-only loader refuses
    torch.save({"w": torch.zeros(2), "args": argparse.Namespace(lr=0.1)}, legacy / "pytorch_model.bin")
    single = tmp_path / "model.pt"
    torch.save({"w": torch.zeros(2)}, single)
    from test_baselines_data import make_dataset

    data = make_dataset(tmp_path / "ds")
    for ckpt in (legacy, single):
        args = ["predict", "--model", "lcvn-wm", "--checkpoint", str(ckpt), "--dataset", str(data)]
        code, out, err = _run([*args, "--split", "val_seen", "--out", str(tmp_path / "p.jsonl")], capsys)
        text = out + err
        assert code == 2, text
        assert "Traceback" not in text and "weights_only" not in text
        assert str(ckpt) in text and ACCEPTED in text and "never loaded" in text
        assert len([ln for ln in err.splitlines() if ln.strip()]) <= 2, err  # the line and its hint


def test_import_lcvn_refuses_an_undecodable_folder_name_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    from test_lcvn_folder import _traj

    from lcvn_bench.lcvn_folder import write_split

    root = tmp_path / "release"
    write_split(root, "val_seen", [_traj("no1_good_0", "go_stanford", 4)])
    split = os.fsencode(root / "val_seen")
    shutil.copytree(os.path.join(split, b"no1_good_0"), os.path.join(split, b"no1_\xff\xfe_0"))
    code, out, err = _run(["import-lcvn", str(root), "--out", str(tmp_path / "work")], capsys)
    assert code == 4 and "imported 1 trajectories" in out and "Traceback" not in out + err
    (line,) = [ln for ln in err.splitlines() if "E_FOLDER_NAME" in ln]
    assert "no1_\\xff\\xfe_0" in line and "not valid UTF-8" in line
    json.loads((tmp_path / "work" / "reports" / "import-lcvn.json").read_text())
