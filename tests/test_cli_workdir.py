"""The commands as a researcher types them in a build work directory: inputs and outputs found from
the numbered layout, `score FILE` from its header, the landmark style refusing without landmarks,
the same QA flags on a re-run; build-dataset's up-front checks, exit code 4 and Ctrl-C message;
landmarks resuming from finished recordings; --json and --quiet."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from lcvn_bench.annotate import landmarks as lm_mod
from lcvn_bench.annotate.landmarks import landmarks_store
from lcvn_bench.annotate.synthetic import BoxLandmark, scripted_trajectory
from lcvn_bench.builder.pipeline import run_build
from lcvn_bench.builder.stages import STAGES, BuildConfig
from lcvn_bench.builder.workdir import WorkDir, find_workdir
from lcvn_bench.cli.main import main
from lcvn_bench.errors import ConfigError, Interrupted, UsageError
from lcvn_bench.tables import read_table, trajectories_to_table, write_table


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    cap = capsys.readouterr()
    return int(exc.value.code or 0), cap.out, cap.err


# ---------------------------------------------------------------------------------------------------
# fast: no build needed


def test_find_workdir_from_inside(tmp_path: Path) -> None:
    wd = tmp_path / "w"
    (wd / "01_trajectories").mkdir(parents=True)
    (wd / "06_dataset" / "data").mkdir(parents=True)
    assert find_workdir(wd) == WorkDir(wd)
    assert find_workdir(wd / "06_dataset" / "data") == WorkDir(wd)
    assert find_workdir(tmp_path) is None


@pytest.mark.parametrize(
    "kw,option",
    [
        ({"backend": "gpt"}, "--backend"),
        ({"landmark_method": "work/lm.parquet"}, "--landmarks"),
        ({"segment_backend": "llava"}, "--segment-backend"),
        ({"backend_options": (("temprature", "0.1"),), "backend": "openai"}, "--backend"),
    ],
)
def test_build_refuses_bad_options_before_any_stage(tmp_path: Path, kw: dict, option: str) -> None:
    wd = tmp_path / "w"
    with pytest.raises((UsageError, ConfigError), match=option) as exc:
        run_build(BuildConfig(out=str(wd), demo=True, **kw))
    assert not wd.exists(), "nothing may be written before the options are checked"
    if "lm.parquet" in str(kw):
        assert "not a file" in str(exc.value)


def test_build_refuses_a_missing_raw_root_and_push_without_token(tmp_path: Path, monkeypatch) -> None:
    with pytest.raises(UsageError, match="--raw"):
        run_build(BuildConfig(out=str(tmp_path / "w"), raw=str(tmp_path / "nope")))
    from huggingface_hub import constants

    monkeypatch.delenv("HF_TOKEN", raising=False)
    monkeypatch.setattr(constants, "HF_TOKEN_PATH", str(tmp_path / "no-token"))
    with pytest.raises(Exception, match="token"):
        run_build(BuildConfig(out=str(tmp_path / "w"), demo=True, push_repo="org/name"))
    assert not (tmp_path / "w").exists()


def _store(tmp_path: Path, n: int) -> Path:
    lms = [BoxLandmark("red stall", (200, 30, 30), 6, 1.0)]
    store = tmp_path / "store"
    for i in range(n):
        t = scripted_trajectory(f"recon_r{i}_0", [("fwd", 12)], landmarks=lms)
        write_table(trajectories_to_table([t]), store / "recon" / f"r{i}.parquet", "trajectories")
    return store


def test_landmarks_resume_from_finished_recordings(tmp_path: Path, monkeypatch) -> None:
    store = _store(tmp_path, 3)
    out = tmp_path / "lm.parquet"
    full = landmarks_store(store, tmp_path / "ref.parquet")
    calls: list[int] = []  # one per frame classified
    real = lm_mod.detect_colors_many

    def interrupted_on_the_third_recording(imgs, pal, cfg):  # type: ignore[no-untyped-def]
        if len(calls) >= 2 * 13:  # 13 frames per recording
            raise KeyboardInterrupt
        calls.extend([1] * len(imgs))
        return real(imgs, pal, cfg)

    monkeypatch.setattr(lm_mod, "detect_colors_many", interrupted_on_the_third_recording)
    with pytest.raises(KeyboardInterrupt):
        landmarks_store(store, out)
    assert len(list((tmp_path / ".lm.parquet.parts").glob("*.json"))) == 2
    calls.clear()

    def counted(imgs, pal, cfg):  # type: ignore[no-untyped-def]
        calls.extend([1] * len(imgs))
        return real(imgs, pal, cfg)

    monkeypatch.setattr(lm_mod, "detect_colors_many", counted)
    rep = landmarks_store(store, out)
    assert len(calls) == 13, "only the unfinished recording is redone"
    assert rep.rows == full.rows
    assert read_table(out, "landmarks").equals(read_table(tmp_path / "ref.parquet", "landmarks"))
    assert not (tmp_path / ".lm.parquet.parts").exists()


def test_quiet_silences_the_summary(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    store = _store(tmp_path, 1)
    rc, out, _ = _run(["landmarks", str(store), "-o", str(tmp_path / "lm.parquet")], capsys)
    assert rc == 0 and "landmark detections" in out
    rc, out, _ = _run(["landmarks", str(store), "-o", str(tmp_path / "lm.parquet"), "--quiet"], capsys)
    assert rc == 0 and out == ""
    rc, out, err = _run(["landmarks", str(store), "-o", str(tmp_path / "lm.parquet"), "-v"], capsys)
    assert rc == 0 and f"store {store} -> " in err and "landmark detections" in out


def test_stage_commands_outside_a_workdir_name_the_missing_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)
    store = _store(tmp_path, 1)
    rc, _, err = _run(["segment", str(store)], capsys)
    assert rc == 2 and "--out is needed" in err
    rc, _, err = _run(["annotate"], capsys)
    assert rc == 2 and "not a build work directory" in err
    segs = tmp_path / "seg.parquet"
    assert _run(["segment", str(store), "-o", str(segs)], capsys)[0] == 0
    rc, _, err = _run(
        [
            "annotate",
            str(store),
            "--segments",
            str(segs),
            "-o",
            str(tmp_path / "i.parquet"),
            "--style",
            "landmark",
        ],
        capsys,
    )
    assert rc == 2 and "needs the landmarks table" in err and "lcvn-bench landmarks" in err
    assert not (tmp_path / "i.parquet").exists()


# ---------------------------------------------------------------------------------------------------
# on a demo build (shared, slow)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    wd = tmp_path_factory.mktemp("cli") / "demo"
    report = run_build(BuildConfig(out=str(wd), demo=True, demo_max_duration_s=5.0))
    return wd, report


@pytest.mark.slow
def test_partial_build_exits_4_like_ingest(built) -> None:
    _, report = built
    # the demo world writes two deliberately broken recordings (docs/demo.md)
    assert report.failed_recordings > 0
    assert report.exit_code == 4
    assert report.to_dict()["exit_code"] == 4


@pytest.mark.slow
def test_workdir_defaults_first_session(
    built, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    src, _ = built
    wd = tmp_path / "demo"
    shutil.copytree(src, wd)
    before = read_table(wd / "03_drafts" / "instructions.parquet", "instructions")
    # annotate WORKDIR --style landmark: finds 01/02/03 and writes 03_drafts/instructions.parquet
    rc, out1, err = _run(["annotate", str(wd), "--style", "landmark"], capsys)
    assert rc == 0, err
    assert "instructions.parquet" in out1 and "QA flags (landmark)" in out1
    rc, out2, _ = _run(["annotate", str(wd), "--style", "landmark"], capsys)
    flags = [line.split("QA flags")[1] for line in (out1, out2)]
    assert flags[0] == flags[1], "a re-run reports the same QA flags"
    after = read_table(wd / "03_drafts" / "instructions.parquet", "instructions")
    assert after.num_rows == before.num_rows
    # landmark rows were drafted with landmarks: not every row flagged landmark_missing
    lm_rows = [r for r in after.to_pylist() if r["style"] == "landmark"]
    assert sum("landmark_missing" in json.dumps(r["qa_flags"]) for r in lm_rows) < len(lm_rows)
    # inside the work directory, no path at all
    monkeypatch.chdir(wd)
    assert _run(["annotate", "--style", "concise", "-q"], capsys)[0] == 0
    monkeypatch.chdir(tmp_path)
    # without the landmarks table: refuses with the command that makes it
    (wd / "03_drafts" / "landmarks.parquet").rename(tmp_path / "lm.parquet")
    rc, _, err = _run(["annotate", str(wd), "--style", "landmark"], capsys)
    assert rc == 2 and f"lcvn-bench landmarks {wd}" in err
    rc, _, _ = _run(["landmarks", str(wd), "-q"], capsys)
    assert rc == 0 and (wd / "03_drafts" / "landmarks.parquet").is_file()
    # split / export / show from the layout
    assert _run(["split", str(wd), "-q"], capsys)[0] == 0
    rc, out, _ = _run(["export", str(wd)], capsys)
    assert rc == 0 and f"dataset: {wd / '06_dataset'}" in out
    assert _run(["show", str(wd), "--index", "--split", "val_seen"], capsys)[0] == 0
    assert (wd / "browse" / "index.html").is_file()
    # baseline -> predictions/; score PREDICTIONS alone -> <stem>.scores.json
    rc, out, err = _run(["baseline", "straight", "--dataset", str(wd), "--split", "val_seen"], capsys)
    assert rc == 0, err
    pred = wd / "predictions" / "straight.val_seen.jsonl"
    assert pred.is_file()
    rc, out, err = _run(["score", str(pred), "--json"], capsys)
    assert rc == 0, err
    doc = json.loads(out)
    assert doc["schema"] == "lcvn-bench/1" and doc["command"] == "score" and doc["exit_code"] == 0
    assert doc["result"]["scores_path"] == str(pred.with_name("straight.val_seen.scores.json"))
    assert doc["result"]["scores"]["split"] == "val_seen"
    assert "scored" in err  # the text summary went to stderr
    # a file the header and the folders cannot place: one line naming both options
    lone = tmp_path / "lone.jsonl"
    lines = pred.read_text().splitlines()
    head = json.loads(lines[0])
    head["extra"].pop("dataset")
    head.pop("split")
    lone.write_text("\n".join([json.dumps(head), *lines[1:]]) + "\n")
    rc, _, err = _run(["score", str(lone)], capsys)
    assert rc == 2 and "--dataset DIR and --split NAME" in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_build_interrupted_names_the_stage(built, tmp_path: Path, monkeypatch) -> None:
    import dataclasses

    src, _ = built
    wd = tmp_path / "demo"
    shutil.copytree(src, wd)

    def ctrl_c(ctx):  # type: ignore[no-untyped-def]
        raise KeyboardInterrupt

    monkeypatch.setitem(STAGES, "split", dataclasses.replace(STAGES["split"], run=ctrl_c))
    with pytest.raises(Interrupted, match=r"stage split \(7/8\)") as exc:
        run_build(BuildConfig(out=str(wd), demo=True, demo_max_duration_s=5.0, from_stage="split"))
    assert exc.value.exit_code == 130 and "re-run" in str(exc.value)
    assert (wd / "stamps" / "verify.json").is_file(), "the stages before it stay finished"


@pytest.mark.slow
def test_build_json_output(built, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    src, _ = built
    wd = tmp_path / "demo"
    shutil.copytree(src, wd)
    rc, out, _ = _run(["build-dataset", "--demo", "--max-seconds", "5", "-o", str(wd), "--json"], capsys)
    doc = json.loads(out)
    assert rc == 4 and doc["exit_code"] == 4 and doc["command"] == "build-dataset"
    assert {s["status"] for s in doc["result"]["stages"]} == {"cached"}


@pytest.mark.parametrize(
    "argv,option",
    [
        (["baseline", "straight", "--dataset", "{d}", "--split", "val_seen", "--out", "{o}/p.jsonl",
          "--option", "bad"], "--option"),
        (["predict", "--model", "lcvn-wm", "--dataset", "{d}", "--split", "val_seen", "--out", "{o}",
          "--option", "=1"], "--option"),
        (["train", "wm", "--dataset", "{d}", "--out", "{o}", "--option", "bad"], "--option"),
        (["build-dataset", "--demo", "--out", "{o}", "--backend-option", "bad"], "--backend-option"),
    ],
)  # fmt: skip
def test_every_key_value_option_refuses_a_malformed_pair_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], option: str
) -> None:
    (tmp_path / "ds").mkdir()
    argv = [a.format(d=tmp_path / "ds", o=tmp_path / "out") for a in argv]
    code, _out, err = _run(argv, capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    assert f"{option} " in lines[0] and "is not KEY=VALUE" in lines[0] and "Traceback" not in err
    assert not (tmp_path / "out").exists()  # refused before any work
