"""Another robot, end to end through the CLI alone: ROS 1 bags of a robot the benchmark does not
know, described by a `[source]` config, go from raw to an exported dataset and a scored split with
`build-dataset --raw DIR --config robot.toml`; where the new source lands in the splits is
`--custom-split` (default unseen), the same for `split` run alone."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from test_sources_logs import make_log

from lcvn_bench.cli.main import main
from lcvn_bench.rawformats.ros import compressed_image_stream, odometry_stream, targets, write_bag

pytestmark = pytest.mark.slow

CONFIG = """[source]
name = "myrobot"
image_topic = "/front/image/compressed"
pose_topic = "/odom"
mean_step_m = 0.25
"""


class _Marked(Sequence[np.ndarray]):
    """Frames of recording ``k``, each marked with its recording and index: four recordings of one
    flat-frame route would otherwise be the same pictures, which the blind split's leak check
    rightly withholds (a duplicated recording)."""

    def __init__(self, base: Sequence[np.ndarray], k: int) -> None:
        self.base, self.k = base, k

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i):  # type: ignore[no-untyped-def,override]
        img = np.array(self.base[i])
        h, w = img.shape[:2]
        img[: h // 3, : w // 3] = (60 * self.k, 255 - 60 * self.k, 40)
        img[h // 2 :, w // 2 :, 2] = (i * 37) % 256
        return img


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    cap = capsys.readouterr()
    return int(exc.value.code or 0), cap.out, cap.err


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("robot")
    for i in range(4):  # four recordings: the unseen pool's two splits get whole recordings each
        log = make_log(duration_s=22.0, size=(96, 72), yaw_offset_rad=0.3 * i)
        log = dataclasses.replace(log, images=_Marked(log.images, i))
        write_bag(
            targets(root / "raw" / "myrobot" / f"run{i}.bag", None),
            [compressed_image_stream("/front/image/compressed", log, "cam"), odometry_stream("/odom", log)],
        )
    cfg = root / "robot.toml"
    cfg.write_text(CONFIG)
    return root / "raw", cfg


def _sources_by_split(work: Path) -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for f in sorted((work / "06_dataset" / "data").glob("*.parquet")):
        split = f.name.split("-")[0]
        out.setdefault(split, set()).update(pq.read_table(f, columns=["source"]).column("source").to_pylist())
    return out


def test_a_custom_robot_goes_from_raw_to_a_scored_split(raw, tmp_path, capsys) -> None:
    raw_dir, cfg = raw
    work = tmp_path / "w"
    code, out, err = _run(
        ["build-dataset", "--raw", str(raw_dir), "--config", str(cfg), "--out", str(work)], capsys
    )
    assert code == 0, err
    by_split = _sources_by_split(work)
    # the documented default: a source the benchmark does not know is unseen (val_unseen / test)
    assert set(by_split) == {"val_unseen", "test"} and by_split["val_unseen"] == {"myrobot"}
    card = (work / "06_dataset" / "README.md").read_text()
    assert "`myrobot`" in card  # in the sources table, as a custom source

    code, out, err = _run(
        [
            "baseline",
            "stand-still",
            "--dataset",
            str(work),
            "--split",
            "val_unseen",
            "--out",
            str(tmp_path / "p.jsonl"),
        ],
        capsys,
    )
    assert code == 0, err
    code, out, err = _run(["score", str(tmp_path / "p.jsonl"), "--json"], capsys)
    assert code == 0, err
    result = json.loads(out)["result"]
    assert "myrobot" in json.dumps(result)  # per-source rows name the new robot

    # re-run: every stage up to date; editing the robot's config re-ingests
    code, _, err = _run(
        ["build-dataset", "--raw", str(raw_dir), "--config", str(cfg), "--out", str(work)], capsys
    )
    assert code == 0 and "ingest: up to date" in err
    cfg.write_text(CONFIG.replace("0.25", "0.3"))
    try:
        code, _, err = _run(
            [
                "build-dataset",
                "--raw",
                str(raw_dir),
                "--config",
                str(cfg),
                "--out",
                str(work),
                "--until",
                "ingest",
            ],
            capsys,
        )
        assert code == 0 and "ingest: running" in err
    finally:
        cfg.write_text(CONFIG)


def test_custom_split_seen_puts_the_robot_in_train(raw, tmp_path, capsys) -> None:
    raw_dir, cfg = raw
    work = tmp_path / "w"
    argv = ["build-dataset", "--raw", str(raw_dir), "--config", str(cfg), "--out", str(work)]
    code, _, err = _run([*argv, "--custom-split", "seen"], capsys)
    assert code == 0, err
    assert "train" in _sources_by_split(work) and "val_unseen" not in _sources_by_split(work)
    # `split` alone takes the same option and gives the same manifests as the build
    before = {p.name: p.read_bytes() for p in (work / "05_splits").glob("*.txt")}
    code, _, err = _run(["split", str(work), "--custom-split", "seen"], capsys)
    assert code == 0, err
    assert {p.name: p.read_bytes() for p in (work / "05_splits").glob("*.txt")} == before


def test_a_bad_robot_config_is_refused_before_any_stage(raw, tmp_path, capsys) -> None:
    raw_dir, _ = raw
    bad = tmp_path / "bad.toml"
    bad.write_text(CONFIG.replace("pose_topic", "pose_topik"))
    work = tmp_path / "w"
    code, _, err = _run(
        ["build-dataset", "--raw", str(raw_dir), "--config", str(bad), "--out", str(work)], capsys
    )
    assert code == 2 and "pose_topik" in err and "Traceback" not in err
    assert not (work / "01_trajectories").exists()
