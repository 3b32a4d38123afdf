"""Labelling config and task building (no server)."""

from __future__ import annotations

import math
import re

import numpy as np
import pyarrow as pa
import pytest
from verify_data import SEGMENT_IDS, instructions_rows, trajectory, write_inputs

from lcvn_bench.records import STYLES
from lcvn_bench.tables import INSTRUCTIONS, read_table, write_table
from lcvn_bench.verify.config import TaskBuildConfig, label_config_xml
from lcvn_bench.verify.tasks import build_tasks, frame_indices, review_key, segment_metadata, turn_events

li_mod = pytest.importorskip("label_studio_sdk.label_interface")


@pytest.fixture()
def interface():
    li = li_mod.LabelInterface(label_config_xml())
    li.validate()
    return li


def test_label_config_has_frames_meta_and_per_style_controls(interface) -> None:
    controls = {c.name: c for c in interface.controls}
    objects = {o.name: o for o in interface.objects}
    assert objects["frames"].tag.lower() == "image" and "frames" in objects
    assert "meta" in objects
    for style in STYLES:
        assert controls[f"text_{style}"].tag.lower() == "textarea"
        assert controls[f"text_{style}"].attr.get("editable") == "true"
        verdicts = controls[f"verdict_{style}"]
        assert verdicts.tag.lower() == "choices"
        assert set(verdicts.labels) == {"accept", "edited", "reject"}


def test_broken_config_fails_validation() -> None:
    bad = label_config_xml().replace('toName="qa_concise"', 'toName="nowhere"', 1)
    with pytest.raises(Exception):  # noqa: B017 - the SDK raises its own exception classes
        li_mod.LabelInterface(bad).validate()


def test_tasks_and_predictions_validate(tmp_path, interface) -> None:
    paths = write_inputs(tmp_path)
    built = build_tasks(
        read_table(paths["instructions"], "instructions"),
        read_table(paths["segments"], "segments"),
        paths["store"],
        project_title="Review #1",
        config=TaskBuildConfig(max_frames=5),
    )
    assert [t.segment_id for t in built.tasks] == list(SEGMENT_IDS)
    assert built.skipped == [] and built.not_needed == 0
    config_vars = set(re.findall(r"\$(\w+)", label_config_xml()))
    for task in built.tasks:
        assert config_vars <= set(task.data)
        assert interface.validate_task({"data": task.data})
        assert interface.validate_prediction(task.prediction, return_errors=True) == []
        assert len(task.data["frames"]) == len(task.frames) == 5
        for url, (rel, _) in zip(task.data["frames"], task.frames, strict=True):
            assert url == "/data/local-files/?d=" + rel
            assert rel.startswith(f"lcvn-review/Review-1/{task.segment_id}/")
        texts = {r["from_name"]: r["value"]["text"][0] for r in task.prediction["result"]}
        assert texts == {f"text_{s}": f"{s} draft v1 for {task.segment_id}" for s in STYLES}
        assert task.prediction["model_version"] == "template/template-v1"
    # The frame files are the segment's own frames, first and last included.
    traj = read_table(paths["store"], "trajectories").to_pylist()
    a = next(t for t in traj if t["traj_id"] == "traj_a_0")
    second = built.tasks[1]  # traj_a_0_s1 = frames [12, 24)
    assert second.frames[0][1] == a["frames_jpeg"][12] and second.frames[-1][1] == a["frames_jpeg"][23]
    assert second.frames[0][0].endswith("/00012.jpg")
    assert second.data["lcvn"]["metadata"]["turns"] == ["left 80°"]  # 81° rounded to 5°


def test_review_key_is_stable_and_follows_the_drafts(tmp_path) -> None:
    paths = write_inputs(tmp_path)
    segs, store = read_table(paths["segments"], "segments"), paths["store"]
    one = build_tasks(read_table(paths["instructions"], "instructions"), segs, store, project_title="p")
    two = build_tasks(read_table(paths["instructions"], "instructions"), segs, store, project_title="p")
    assert [t.key for t in one.tasks] == [t.key for t in two.tasks]
    rows = instructions_rows()
    rows[0]["text"] = "a different draft"
    changed = build_tasks(pa.Table.from_pylist(rows, schema=INSTRUCTIONS), segs, store, project_title="p")
    assert changed.tasks[0].key != one.tasks[0].key
    assert [t.key for t in changed.tasks[1:]] == [t.key for t in one.tasks[1:]]
    assert review_key("s", {"concise": {"inputs_hash": "a", "draft": "x"}}) != review_key(
        "s", {"concise": {"inputs_hash": "b", "draft": "x"}}
    )


def test_only_segments_to_review_and_every_skip_is_reported(tmp_path) -> None:
    paths = write_inputs(tmp_path)
    rows = instructions_rows()
    for r in rows:
        if r["segment_id"] == "traj_a_0_s0":
            r.update(status="accepted", draft_text=r["text"], reviewer="x@y")
        if r["segment_id"] == "traj_a_0_s1" and r["style"] == "intricate":
            r.update(status="edited", draft_text=r["text"], text="human text", reviewer="r@x")
    rows.append(instructions_rows()[0] | {"segment_id": "ghost_s0"})
    rows.append(instructions_rows()[0] | {"segment_id": "traj_c_0_s0"})
    table = pa.Table.from_pylist(rows, schema=INSTRUCTIONS)
    segs = read_table(paths["segments"], "segments").to_pylist()
    segs.append(segs[0] | {"segment_id": "traj_c_0_s0", "traj_id": "traj_c_0"})
    seg_table = pa.Table.from_pylist(segs, schema=read_table(paths["segments"], "segments").schema)
    built = build_tasks(table, seg_table, paths["store"], project_title="p")
    assert [t.segment_id for t in built.tasks] == ["traj_a_0_s1", "traj_b_0_s0"]
    assert built.not_needed == 1
    assert sorted(s.split(":")[0] for s in built.skipped) == ["ghost_s0", "traj_c_0_s0"]
    assert "not in the segments table" in " ".join(built.skipped)
    assert "trajectory traj_c_0 not in" in " ".join(built.skipped)
    # The verified style shows its human text with its verdict pre-selected.
    pred = {r["from_name"]: r["value"] for r in built.tasks[0].prediction["result"]}
    assert pred["text_intricate"] == {"text": ["human text"]}
    assert pred["verdict_intricate"] == {"choices": ["edited"]}
    assert "verdict_concise" not in pred
    assert built.tasks[0].data["lcvn"]["styles"]["intricate"]["draft"] == "intricate draft v1 for traj_a_0_s1"


def test_segment_metadata_against_independent_numbers() -> None:
    t = trajectory("traj_a_0", 24, 12, 1)
    meta = segment_metadata(t.xy_m[12:], t.yaw_rad[12:])
    steps = np.hypot(*np.diff(t.xy_m[12:], axis=0).T)
    assert meta["distance_m"] == pytest.approx(round(float(steps.sum()), 2))
    assert meta["net_turn_deg"] == pytest.approx(81.0)  # 9 of the 10 turning steps lie inside [12, 24)
    # Stop point in the start frame: rotate the world offset by minus the start heading.
    dx, dy = t.xy_m[23] - t.xy_m[12]
    c, s = math.cos(-t.yaw_rad[12]), math.sin(-t.yaw_rad[12])
    assert meta["stop_xy_m"] == pytest.approx([round(c * dx - s * dy, 2), round(s * dx + c * dy, 2)])
    straight = segment_metadata(t.xy_m[:12], t.yaw_rad[:12])
    assert straight["turns"] == [] and straight["distance_m"] == pytest.approx(2.75)


def test_turn_events() -> None:
    d = math.radians
    assert turn_events([d(10)] * 9) == ["left 90°"]
    assert turn_events([d(-15)] * 3 + [0.0] * 4 + [d(15)] * 4) == ["right 45°", "left 60°"]
    assert turn_events([d(1.5), d(-1.5)] * 40) == []  # noise never adds up to a turn
    assert turn_events([d(10)] * 4 + [d(-1)] + [d(10)] * 4) == ["left 80°"]  # one wiggle inside a turn
    assert turn_events([]) == []


def test_frame_indices() -> None:
    assert frame_indices(3, 16) == [0, 1, 2]
    idx = frame_indices(100, 16)
    assert idx[0] == 0 and idx[-1] == 99 and len(idx) == 16 and idx == sorted(set(idx))


def test_table_round_trip_of_fixture(tmp_path) -> None:
    path = write_table(
        pa.Table.from_pylist(instructions_rows(), schema=INSTRUCTIONS), tmp_path / "i.parquet", "instructions"
    )
    assert read_table(path, "instructions").num_rows == 9
