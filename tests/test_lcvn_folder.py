"""The released LCVN folder format: restricted unpickler, writer, reader, import into the store."""

from __future__ import annotations

import io
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import typer
from PIL import Image

from lcvn_bench.errors import SourceError, UsageError, ValidationFailed
from lcvn_bench.lcvn_folder import (
    LcvnFolderReport,
    import_lcvn,
    infer_source,
    read_split,
    validate_split,
    write_split,
)
from lcvn_bench.records import MEAN_STEP_M, BenchmarkTrajectory
from lcvn_bench.safepickle import safe_dumps, safe_load
from lcvn_bench.tables import read_meta, read_table, table_files, table_to_trajectories


def _jpeg(seed: int, size: tuple[int, int] = (16, 12)) -> bytes:
    rng = np.random.default_rng(seed)
    arr = rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="JPEG", quality=80)
    return buf.getvalue()


def _traj(tid: str, source: str, n: int = 5, seed: int = 0, **kw) -> BenchmarkTrajectory:
    rng = np.random.default_rng(seed)
    yaw = np.cumsum(rng.normal(0, 0.8, n))  # crosses +-pi: dyaw must come out wrapped
    yaw = np.arctan2(np.sin(yaw), np.cos(yaw))
    xy = np.cumsum(np.stack([np.cos(yaw), np.sin(yaw)], 1) * 0.3, axis=0)
    fields = dict(
        id=tid,
        source=source,
        recording_id=f"rec/{tid}",
        split="train",
        xy_m=xy,
        yaw_rad=yaw,
        frames_jpeg=[_jpeg(seed * 100 + i) for i in range(n)],
        step_scale_m=MEAN_STEP_M[source],
        instructions={"concise": f"go {tid}", "intricate": f"walk {tid} carefully", "landmark": f"to {tid}"},
        instruction_status={"concise": "accepted", "intricate": "edited", "landmark": "accepted"},
        parent_traj_id=f"{tid}_parent",
        segment_start=3,
    )
    fields.update(kw)
    return BenchmarkTrajectory(**fields)


# --------------------------------------------------------------------------------------------------
# Restricted unpickler


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_safe_load_rejects_os_system_without_running_it(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    bad = tmp_path / "traj_data.pkl"
    bad.write_bytes(pickle.dumps({"position": np.zeros((2, 2)), "x": _Evil(marker)}))
    with pytest.raises(SourceError) as exc:
        safe_load(bad)
    msg = str(exc.value)
    assert str(bad) in msg and "system" in msg  # names the file and the forbidden global
    assert not marker.exists()


@pytest.mark.parametrize(
    "payload",
    [
        b"cbuiltins\neval\n(V1+1\ntR.",
        b"csubprocess\ncheck_output\n((Vls\nltR.",
        b"cbuiltins\ngetattr\n(cbuiltins\nobject\nV__subclasses__\ntR.",
        b"cnumpy\nload\n(Vx\ntR.",
    ],
)
def test_safe_load_rejects_other_globals(payload: bytes) -> None:
    with pytest.raises(SourceError, match="refusing to load pickle global"):
        safe_load(payload, name="evil.pkl")


@pytest.mark.parametrize("protocol", range(pickle.HIGHEST_PROTOCOL + 1))
def test_safe_load_reads_numpy_data_at_every_protocol(protocol: int) -> None:
    data = {
        "position": np.arange(10.0).reshape(5, 2),
        "yaw": np.linspace(0, 1, 5).reshape(5, 1),
        "f32": np.ones(3, dtype=np.float32),
        "scalar": np.float64(2.5),
        "n": np.int64(7),
        "s": {"a", "b"},
        "t": ("x", 1, 2.0, None, True),
        "b": b"\x00\xff",
    }
    out = safe_load(pickle.dumps(data, protocol=protocol))
    for k in ("position", "yaw", "f32"):
        np.testing.assert_array_equal(out[k], data[k])
        assert out[k].dtype == data[k].dtype
    assert out["scalar"] == 2.5 and out["n"] == 7 and out["s"] == {"a", "b"}
    assert out["t"] == data["t"] and out["b"] == data["b"]


def test_safe_load_bad_files(tmp_path: Path) -> None:
    good = pickle.dumps({"position": np.zeros((4, 2))})
    for name, content in (
        ("trunc.pkl", good[: len(good) // 2]),
        ("empty.pkl", b""),
        ("junk.pkl", b"\x07" * 9),
    ):
        p = tmp_path / name
        p.write_bytes(content)
        with pytest.raises(SourceError) as exc:
            safe_load(p)
        assert name in str(exc.value)
    with pytest.raises(SourceError, match="cannot read"):
        safe_load(tmp_path / "missing.pkl")


def test_safe_dumps_is_readable_by_numpy1_and_numpy2() -> None:
    data = {"position": np.zeros((3, 2)), "v": np.float64(1.0)}
    raw = safe_dumps(data)
    # numpy 1.x has no numpy._core; numpy.core.multiarray is understood by both
    assert b"numpy._core" not in raw and b"numpy.core.multiarray" in raw
    assert raw[:2] == b"\x80\x03"
    for loaded in (pickle.loads(raw), safe_load(raw)):
        np.testing.assert_array_equal(loaded["position"], data["position"])
        assert isinstance(loaded["position"], np.ndarray) and loaded["v"] == 1.0


# --------------------------------------------------------------------------------------------------
# Writer and reader


def _official_like_load(folder: Path) -> dict:
    """What the official loaders do with one folder, written independently of lcvn_bench."""
    frames = sorted(folder.glob("*.jpg"), key=lambda p: int(p.stem))  # crashes on non-integer names
    with open(folder / "traj_data.pkl", "rb") as f:
        d = pickle.load(f)
    pos, yaw, delta = d["position"], d["yaw"], d["delta"]
    assert isinstance(pos, np.ndarray) and pos.dtype == np.float64 and pos.shape == (len(frames), 2)
    assert isinstance(yaw, np.ndarray) and yaw.dtype == np.float64 and yaw.shape == (len(frames),)
    assert isinstance(delta, np.ndarray) and delta.dtype == np.float64
    assert len(delta) == len(pos) - 1 and delta.shape[1] == 3
    assert isinstance(d["instruction"], str)
    assert [int(p.stem) for p in frames] == list(range(len(frames)))
    # the official integration: start pose plus cumulative world-frame deltas
    xy = pos[0] + np.concatenate([np.zeros((1, 2)), np.cumsum(delta[:, :2], axis=0)])
    np.testing.assert_allclose(xy, pos, atol=1e-9)
    for t in range(len(delta)):
        dyaw = yaw[t + 1] - yaw[t]
        want = (dyaw + np.pi) % (2 * np.pi) - np.pi
        assert abs(np.sin(delta[t, 2] - want)) < 1e-9 and -np.pi <= delta[t, 2] <= np.pi
    return {"frames": [p.read_bytes() for p in frames], **d}


def test_round_trip_and_official_loader(tmp_path: Path) -> None:
    trajs = [
        _traj("random_mdps_A_Spot_0", "scand", 6, seed=1),
        _traj("jackal_2019-08-06-14-12-43_19_r00", "recon", 4, seed=2),
        _traj("Feb-21-2023-soda3-intloss_00000017_17", "huron", 1, seed=3),  # T=1: empty delta
        _traj("20210902_heightmaps_1_20210902_29_0", "tartan_drive", 12, seed=4),
    ]
    rep = write_split(tmp_path, "train", trajs)
    assert rep.written == 4 and not rep.problems and not rep.fallbacks
    assert not [p for p in (tmp_path / "train").iterdir() if p.name.startswith(".")]  # no temp left
    for t in trajs:
        d = _official_like_load(tmp_path / "train" / t.id)
        assert d["instruction"] == t.instructions["concise"]
        assert d["frames"] == t.frames_jpeg

    back = {t.id: t for t in read_split(tmp_path, "train")}
    assert sorted(back) == sorted(t.id for t in trajs)
    for t in trajs:
        b = back[t.id]
        np.testing.assert_array_equal(b.xy_m, t.xy_m)
        np.testing.assert_array_equal(b.yaw_rad, t.yaw_rad)
        assert b.frames_jpeg == t.frames_jpeg  # bytes unchanged
        assert b.instructions == t.instructions and b.instruction_status == t.instruction_status
        assert (b.source, b.recording_id, b.step_scale_m) == (t.source, t.recording_id, t.step_scale_m)
        assert (b.parent_traj_id, b.segment_start, b.split) == (t.parent_traj_id, 3, "train")


def test_primary_style_and_fallback(tmp_path: Path) -> None:
    a = _traj("no29vc_35_0", "go_stanford", 3)
    b = _traj("sim22h_0_1", "go_stanford", 3, instructions={"landmark": "to the door"}, instruction_status={})
    rep = write_split(tmp_path, "val_seen", [a, b], primary_style="intricate")
    assert rep.fallbacks == {"sim22h_0_1": "landmark"}
    da = _official_like_load(tmp_path / "val_seen" / a.id)
    db = _official_like_load(tmp_path / "val_seen" / b.id)
    assert da["instruction"] == a.instructions["intricate"] and db["instruction"] == "to the door"
    with pytest.raises(UsageError):
        write_split(tmp_path, "val_seen", [a], primary_style="poetic")


def test_writer_skips_unwritable_trajectories(tmp_path: Path) -> None:
    good = _traj("random_mdps_ok_0", "scand", 3)
    bad = [
        _traj("random_mdps_noinstr_0", "scand", 3, instructions={"concise": " "}),
        _traj("random_mdps_frames_0", "scand", 3, frames_jpeg=[_jpeg(1)]),
        _traj("../escape", "scand", 3),
        _traj("random_mdps_png_0", "scand", 2, frames_jpeg=[b"\x89PNG....", b"\x89PNG...."]),
        _traj("random_mdps_ok_0", "scand", 3, seed=5),  # duplicate id
    ]
    with pytest.raises(ValidationFailed) as exc:
        write_split(tmp_path, "train", [good, *bad])
    assert exc.value.total == 5
    text = str(exc.value)
    for code in ("E_NO_INSTRUCTION", "E_FRAME_COUNT", "E_ID", "E_FRAME_NOT_JPEG", "E_DUPLICATE_ID"):
        assert code in text
    assert sorted(p.name for p in (tmp_path / "train").iterdir()) == ["random_mdps_ok_0"]
    assert not (tmp_path / "escape").exists()
    rep = write_split(tmp_path, "val_seen", [good, *bad], strict=False)
    assert rep.written == 1 and len(rep.problems) == 5


def test_rewrite_replaces_folder(tmp_path: Path) -> None:
    write_split(tmp_path, "train", [_traj("random_mdps_x_0", "scand", 6)])
    rep = write_split(tmp_path, "train", [_traj("random_mdps_x_0", "scand", 3, seed=9)])
    assert rep.replaced == 1
    folder = tmp_path / "train" / "random_mdps_x_0"
    assert sorted(p.name for p in folder.iterdir()) == ["0.jpg", "1.jpg", "2.jpg", "traj_data.pkl"]
    assert len(list((tmp_path / "train").iterdir())) == 1
    assert len(next(read_split(tmp_path, "train")).frames_jpeg) == 3


def test_withheld_answers_round_trip(tmp_path: Path) -> None:
    t = _traj("random_mdps_t_0", "scand", 4)
    t.xy_m = t.yaw_rad = None
    t.frames_jpeg = t.frames_jpeg[:1]
    rep = write_split(tmp_path, "test", [t])
    assert rep.withheld == 1
    (b,) = list(read_split(tmp_path, "test"))
    assert not b.has_answers and b.frames_jpeg == t.frames_jpeg and b.instructions == t.instructions


def _write_raw_folder(folder: Path, data: dict, frames: list[str]) -> None:
    folder.mkdir(parents=True)
    for name in frames:
        (folder / name).write_bytes(_jpeg(len(name)))
    with open(folder / "traj_data.pkl", "wb") as f:
        pickle.dump(data, f)


def _release_pickle(n: int, instruction: object = "go to the red door") -> dict:
    xy = np.cumsum(np.ones((n, 2)) * 0.1, axis=0)
    yaw = np.full(n, 0.7)
    delta = np.concatenate([np.diff(xy, axis=0), np.zeros((n - 1, 1))], axis=1)
    return {"position": xy, "yaw": yaw, "delta": delta, "instruction": instruction}


def test_reads_release_style_pickles_and_infers_source(tmp_path: Path) -> None:
    """Pickles as the release has them: four keys, no source; yaw (T,1) as GO Stanford writes it."""
    ids = {
        "jackal_2019-08-06-14-12-43_19_r00": "recon",
        "random_mdps_A_Jackal_2021-11-01_3": "scand",
        "Feb-21-2023-soda3-intloss_00000017_17": "huron",
        "no29vc_35_0": "go_stanford",
        "sim22h_0_1": "go_stanford",
        "20210902_heightmaps_1_20210902_29_0": "tartan_drive",
    }
    for i, tid in enumerate(ids):
        d = _release_pickle(3 + i)
        if tid.startswith("no"):
            d["yaw"] = d["yaw"].reshape(-1, 1)
        _write_raw_folder(tmp_path / "val_seen" / tid, d, [f"{k}.jpg" for k in range(3 + i)])
    got = {t.id: t for t in read_split(tmp_path, "val_seen")}
    assert {k: t.source for k, t in got.items()} == ids
    t = got["random_mdps_A_Jackal_2021-11-01_3"]
    assert t.recording_id == "random_mdps_A_Jackal_2021-11-01"
    assert got["jackal_2019-08-06-14-12-43_19_r00"].recording_id == "jackal_2019-08-06-14-12-43_19_r00"
    assert t.instructions == {"concise": "go to the red door"} and t.instruction_status == {
        "concise": "accepted"
    }
    assert t.step_scale_m == MEAN_STEP_M["scand"]
    assert got["no29vc_35_0"].yaw_rad.shape == (6,)  # (T,1) in the pickle
    assert infer_source("Mar_x") == "huron" and infer_source("weird_0") is None


def test_bad_folders_are_all_reported(tmp_path: Path) -> None:
    split = tmp_path / "train"
    _write_raw_folder(split / "random_mdps_good_0", _release_pickle(3), ["0.jpg", "1.jpg", "2.jpg"])
    (split / "random_mdps_nopickle_0").mkdir(parents=True)
    (split / "random_mdps_nopickle_0" / "0.jpg").write_bytes(_jpeg(0))
    d = _release_pickle(3)
    d["delta"] = d["delta"][:1]
    _write_raw_folder(split / "random_mdps_delta_0", d, ["0.jpg", "1.jpg", "2.jpg"])
    _write_raw_folder(split / "random_mdps_names_0", _release_pickle(3), ["0.jpg", "1.jpg", "2_left.jpg"])
    _write_raw_folder(
        split / "random_mdps_list_0", _release_pickle(3, ["a", "b"]), ["0.jpg", "1.jpg", "2.jpg"]
    )
    _write_raw_folder(split / "random_mdps_gap_0", _release_pickle(3), ["0.jpg", "1.jpg", "3.jpg"])
    _write_raw_folder(split / "unknownprefix_0", _release_pickle(2), ["0.jpg", "1.jpg"])
    (split / ".random_mdps_half.tmp").mkdir()  # an interrupted write: hidden, skipped

    with pytest.raises(ValidationFailed) as exc:
        read_split(tmp_path, "train")
    text = str(exc.value)
    assert exc.value.total == 6
    for tid, code in (
        ("random_mdps_nopickle_0", "E_PICKLE_MISSING"),
        ("random_mdps_delta_0", "E_DELTA_LENGTH"),
        ("random_mdps_names_0", "E_FRAME_NAME"),
        ("random_mdps_list_0", "E_INSTRUCTION_TYPE"),
        ("random_mdps_gap_0", "E_FRAME_COUNT"),
        ("unknownprefix_0", "E_SOURCE_UNKNOWN"),
    ):
        line = next(ln for ln in text.splitlines() if tid in ln)
        assert code in line
    assert "2_left.jpg" in text and "T-1" in text

    rep = LcvnFolderReport(root="", split="")
    good = list(read_split(tmp_path, "train", strict=False, report=rep))
    assert [t.id for t in good] == ["random_mdps_good_0"]
    assert rep.folders == 7 and rep.ok == 1 and len(rep.bad_folders) == 6
    assert validate_split(tmp_path, "train").to_dict()["bad_folders"] == 6
    with pytest.raises(UsageError, match="no such split"):
        read_split(tmp_path, "val_unseen")


def test_malicious_pickle_in_a_folder_is_reported(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    d = _release_pickle(2)
    d["x"] = _Evil(marker)
    _write_raw_folder(tmp_path / "train" / "random_mdps_evil_0", d, ["0.jpg", "1.jpg"])
    with pytest.raises(ValidationFailed, match="refusing to load pickle global"):
        read_split(tmp_path, "train")
    assert not marker.exists()


def test_delta_disagreement_is_a_warning(tmp_path: Path) -> None:
    d = _release_pickle(4)
    d["delta"][:, 0] *= 2
    _write_raw_folder(tmp_path / "train" / "random_mdps_w_0", d, [f"{k}.jpg" for k in range(4)])
    rep = LcvnFolderReport(root="", split="")
    assert len(list(read_split(tmp_path, "train", report=rep))) == 1
    assert len(rep.warnings) == 1 and "delta" in rep.warnings[0].message


# --------------------------------------------------------------------------------------------------
# Import into the store


def test_import_into_store_and_read_back(tmp_path: Path) -> None:
    root = tmp_path / "release"
    train = [_traj("random_mdps_A_0", "scand", 5, seed=1), _traj("jackal_2019_1_r00", "recon", 3, seed=2)]
    train[0].frames_jpeg[2] = train[0].frames_jpeg[1]  # a duplicated frame (camera slower than 4 Hz)
    val = [_traj("20210902_heightmaps_1_20210902_29_0", "tartan_drive", 4, seed=3)]
    write_split(root, "train", train)
    write_split(root, "val_unseen", val)
    _write_raw_folder(
        root / "train" / "random_mdps_bad_0", _release_pickle(3, ["x"]), ["0.jpg", "1.jpg", "2.jpg"]
    )

    store = tmp_path / "store"
    rep = import_lcvn(root, store)
    assert rep.trajectories == 3 and rep.instructions == 9 and rep.skipped == 1
    assert rep.splits["train"]["bad_folders"] == 1

    trajs = {
        t.traj_id: t for t in table_to_trajectories(read_table(store / "01_trajectories", "trajectories"))
    }
    assert sorted(trajs) == sorted(t.id for t in train + val)
    for t in train + val:
        s = trajs[t.id]
        np.testing.assert_array_equal(s.xy_m, t.xy_m)
        np.testing.assert_array_equal(s.yaw_rad, t.yaw_rad)
        assert s.frames_jpeg == t.frames_jpeg and (s.width, s.height) == (16, 12)
        np.testing.assert_array_equal(s.t_ns, np.arange(len(t.xy_m)) * 250_000_000)
        assert s.step_scale_m == MEAN_STEP_M[t.source] and s.recording_id == t.recording_id
    assert trajs["random_mdps_A_0"].duplicate_frames == 1

    ins = read_table(store / "04_verified" / "instructions.parquet", "instructions").to_pylist()
    assert len(ins) == 9 and {r["producer"] for r in ins} == {"lcvn-release"}
    row = next(r for r in ins if r["segment_id"] == "random_mdps_A_0" and r["style"] == "intricate")
    assert row["text"] == train[0].instructions["intricate"] and row["status"] == "edited"

    segs = read_table(store / "02_segments" / "segments.parquet", "segments").to_pylist()
    assert {(r["segment_id"], r["start"], r["stop"]) for r in segs} == {
        ("random_mdps_A_0", 0, 5),
        ("jackal_2019_1_r00", 0, 3),
        ("20210902_heightmaps_1_20210902_29_0", 0, 4),
    }
    split_txt = (store / "05_splits" / "train.txt").read_text().split()
    assert split_txt == sorted(["random_mdps_A_0", "jackal_2019_1_r00"])
    assert (store / "05_splits" / "val_unseen.txt").read_text().split() == [val[0].id]
    meta = read_meta(table_files(store / "01_trajectories")[0])
    assert meta["provenance"]["stage"] == "import-lcvn"
    assert (store / "reports" / "import-lcvn.json").is_file()

    # re-import is idempotent (no stale part files doubling rows)
    import_lcvn(root, store)
    assert read_table(store / "01_trajectories", "trajectories").num_rows == 3


def _cli_app():
    import typer

    from lcvn_bench.cli import lcvn_folder

    app = typer.Typer()

    @app.callback()
    def _root() -> None:
        pass

    lcvn_folder.register(app)
    return app


def test_import_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    app = _cli_app()

    root = tmp_path / "release"
    write_split(root, "val_seen", [_traj("random_mdps_A_0", "scand", 3)])
    rc = app(args=["import-lcvn", str(root), "--out", str(tmp_path / "store")], standalone_mode=False)
    assert rc == 0
    assert "imported 1 trajectories" in capsys.readouterr().out
    assert read_table(tmp_path / "store" / "01_trajectories", "trajectories").num_rows == 1
    _write_raw_folder(root / "val_seen" / "random_mdps_bad_0", _release_pickle(2, ["x"]), ["0.jpg", "1.jpg"])
    rc = app(args=["import-lcvn", str(root), "--out", str(tmp_path / "store")], standalone_mode=False)
    assert rc == 4  # one folder skipped
    assert "E_INSTRUCTION_TYPE" in capsys.readouterr().err
    with pytest.raises(ValidationFailed):
        app(args=["import-lcvn", str(root), "--out", str(tmp_path / "s3"), "--strict"], standalone_mode=False)
    # a missing ROOT is refused while the command line is parsed, before any work
    with pytest.raises(typer.BadParameter, match="does not exist"):
        app(
            args=["import-lcvn", str(tmp_path / "nothing"), "--out", str(tmp_path / "s2")],
            standalone_mode=False,
        )


def test_unreadable_pickle_is_reported(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _write_raw_folder(tmp_path / "train" / "random_mdps_p_0", _release_pickle(2), ["0.jpg", "1.jpg"])
    pkl = tmp_path / "train" / "random_mdps_p_0" / "traj_data.pkl"
    pkl.chmod(0)
    if os.geteuid() == 0:  # root reads anything: make the read fail the way it fails for a user
        real = Path.open

        def denied(self: Path, *args: Any, **kwargs: Any) -> Any:
            if self == pkl:
                raise PermissionError(13, "Permission denied", str(self))
            return real(self, *args, **kwargs)

        monkeypatch.setattr(Path, "open", denied)
    with pytest.raises(ValidationFailed, match="E_PICKLE_UNREADABLE"):
        read_split(tmp_path, "train")


def test_non_jpeg_frame_is_reported_when_read(tmp_path: Path) -> None:
    _write_raw_folder(tmp_path / "train" / "random_mdps_a_0", _release_pickle(2), ["0.jpg", "1.jpg"])
    _write_raw_folder(tmp_path / "train" / "random_mdps_b_0", _release_pickle(2), ["0.jpg", "1.jpg"])
    (tmp_path / "train" / "random_mdps_a_0" / "1.jpg").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(ValidationFailed, match="E_FRAME_NOT_JPEG"):
        list(read_split(tmp_path, "train"))
    rep = LcvnFolderReport(root="", split="")
    assert [t.id for t in read_split(tmp_path, "train", strict=False, report=rep)] == ["random_mdps_b_0"]
    assert rep.ok == 1 and rep.bad_folders == ["train/random_mdps_a_0"]
