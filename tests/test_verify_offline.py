"""Offline route: export tasks + frames, import a Label Studio JSON export (no server)."""

from __future__ import annotations

import json
from urllib.parse import unquote

import pytest
from verify_data import choice, textarea, write_inputs

from lcvn_bench.cli.main import main
from lcvn_bench.errors import UsageError
from lcvn_bench.records import STYLES
from lcvn_bench.tables import read_meta, read_table
from lcvn_bench.verify.offline import export_tasks, import_reviews


def ls_export(tasks_file, annotations_by_segment):
    """What Label Studio's Export -> JSON gives for imported tasks: ids added, predictions as ids,
    annotations with result / completed_by (an id or, in some versions, a user object)."""
    tasks = json.loads(tasks_file.read_text())
    out = []
    for i, t in enumerate(tasks, 1):
        sid = t["data"]["segment_id"]
        out.append(
            {
                "id": i,
                "data": t["data"],
                "predictions": [100 + i],
                "meta": {},
                "annotations": annotations_by_segment.get(sid, []),
                "project": 1,
            }
        )
    return out


def test_export_writes_importable_tasks_and_the_frames(tmp_path) -> None:
    paths = write_inputs(tmp_path / "w")
    rep = export_tasks(
        paths["instructions"],
        paths["segments"],
        paths["store"],
        tmp_path / "bundle",
        project_title="team review",
    )
    tasks = json.loads((tmp_path / "bundle" / "tasks.json").read_text())
    assert rep.tasks == len(tasks) == 3 and rep.frames_written == sum(len(t["data"]["frames"]) for t in tasks)
    assert (tmp_path / "bundle" / "review_v1.xml").is_file()
    store = read_table(paths["store"], "trajectories").to_pylist()
    frames_b = next(t for t in store if t["traj_id"] == "traj_b_0")["frames_jpeg"]
    for task in tasks:
        assert set(task) == {"data", "predictions"}
        assert len(task["predictions"]) == 1 and task["predictions"][0]["result"]
        for url in task["data"]["frames"]:
            rel = unquote(url.removeprefix("/data/local-files/?d="))
            assert (tmp_path / "bundle" / "files" / rel).is_file()
    last = tasks[2]["data"]["frames"][-1]
    rel = unquote(last.removeprefix("/data/local-files/?d="))
    assert (tmp_path / "bundle" / "files" / rel).read_bytes() == frames_b[19]
    again = export_tasks(
        paths["instructions"],
        paths["segments"],
        paths["store"],
        tmp_path / "bundle",
        project_title="team review",
    )
    assert again.frames_written == 0  # same bytes are not rewritten


def test_import_of_a_label_studio_export(tmp_path) -> None:
    paths = write_inputs(tmp_path / "w")
    export_tasks(paths["instructions"], paths["segments"], paths["store"], tmp_path / "bundle")
    a, b = "traj_a_0_s0", "traj_b_0_s0"
    export = ls_export(
        tmp_path / "bundle" / "tasks.json",
        {
            a: [
                {
                    "id": 1,
                    "completed_by": {"id": 2, "email": "ann@lab.org"},
                    "was_cancelled": False,
                    "created_at": "2026-03-01T09:00:00Z",
                    "updated_at": "2026-03-01T09:05:00Z",
                    "result": [
                        textarea("concise", f"concise draft v1 for {a}"),
                        choice("concise", "accept"),
                        textarea("intricate", "Go ahead ten metres."),
                        choice("intricate", "edited"),
                        textarea("landmark", f"landmark draft v1 for {a}"),
                        choice("landmark", "reject"),
                    ],
                }
            ],
            b: [
                {
                    "id": 2,
                    "completed_by": 5,
                    "was_cancelled": False,
                    "updated_at": "2026-03-01T10:00:00Z",
                    "result": [choice(s, "accept") for s in STYLES],
                }
            ],
        },
    )
    export_file = tmp_path / "project-1-at-2026-03-01.json"
    export_file.write_text(json.dumps(export))
    out = tmp_path / "04_verified" / "instructions.parquet"
    rep = import_reviews(export_file, paths["instructions"], out)
    assert rep.tasks_fetched == 3 and rep.tasks_reviewed == 2 and rep.annotations == 2
    assert rep.merge["changed"] == {"accepted": 4, "edited": 1, "rejected": 1}
    rows = {(r["segment_id"], r["style"]): r for r in read_table(out, "instructions").to_pylist()}
    assert rows[(a, "intricate")]["text"] == "Go ahead ten metres."
    assert rows[(a, "intricate")]["reviewer"] == "ann@lab.org"
    assert rows[(b, "landmark")]["reviewer"] == "ls-user:5"
    assert rows[("traj_a_0_s1", "concise")]["status"] == "draft"
    meta = read_meta(out)
    assert meta["stage"] == "verify" and meta["reviews"]["tasks"][0]["annotations"][0]["by"] == "ann@lab.org"


def test_bad_export_files_give_one_line_errors(tmp_path, capsys) -> None:
    paths = write_inputs(tmp_path / "w")
    out = tmp_path / "out.parquet"
    bad = tmp_path / "bad.json"
    bad.write_text('[{"data": ')
    with pytest.raises(UsageError, match=r"bad.json: not a JSON file at line 1"):
        import_reviews(bad, paths["instructions"], out)
    csv_like = tmp_path / "min.json"
    csv_like.write_text(
        json.dumps(
            [{"data": {"segment_id": "x", "frames": []}, "annotations": []}, {"id": 2, "annotations": []}]
        )
    )
    with pytest.raises(UsageError) as err:
        import_reviews(csv_like, paths["instructions"], out)
    assert "min.json: task 0: has no 'data.lcvn' block" in str(err.value)
    assert "verify push" in str(err.value)
    not_list = tmp_path / "obj.json"
    not_list.write_text(json.dumps({"tasks": []}))
    with pytest.raises(UsageError, match="expected a JSON list of tasks"):
        import_reviews(not_list, paths["instructions"], out)
    assert not out.exists()  # nothing written on a bad input
    # Through the CLI: one line on stderr, exit code 2, no traceback.
    with pytest.raises(SystemExit) as exit_info:
        main(
            [
                "verify",
                "import",
                str(csv_like),
                "--instructions",
                str(paths["instructions"]),
                "--out",
                str(out),
            ]
        )
    assert exit_info.value.code == 2
    err_text = capsys.readouterr().err.strip()
    assert err_text.count("\n") == 0 and "task 0" in err_text and "Traceback" not in err_text


def test_bad_choice_names_task_and_fix(tmp_path) -> None:
    paths = write_inputs(tmp_path / "w")
    export_tasks(paths["instructions"], paths["segments"], paths["store"], tmp_path / "bundle")
    export = ls_export(
        tmp_path / "bundle" / "tasks.json",
        {"traj_a_0_s1": [{"id": 1, "completed_by": 1, "result": [choice("concise", "maybe")]}]},
    )
    f = tmp_path / "e.json"
    f.write_text(json.dumps(export))
    with pytest.raises(UsageError, match=r"e.json: task 1: unknown choice 'maybe'.*review_v1.xml"):
        import_reviews(f, paths["instructions"], tmp_path / "o.parquet")


def test_cli_export_and_import_round_trip(tmp_path, capsys) -> None:
    paths = write_inputs(tmp_path / "w")
    with pytest.raises(SystemExit) as e:
        main(
            [
                "verify",
                "export",
                "--instructions",
                str(paths["instructions"]),
                "--segments",
                str(paths["segments"]),
                "--store",
                str(paths["store"]),
                "--out",
                str(tmp_path / "b"),
            ]
        )
    assert e.value.code == 0 and "3 tasks" in capsys.readouterr().out
    export = ls_export(
        tmp_path / "b" / "tasks.json",
        {"traj_b_0_s0": [{"id": 1, "completed_by": 1, "result": [choice("concise", "reject")]}]},
    )
    f = tmp_path / "e.json"
    f.write_text(json.dumps(export))
    out = tmp_path / "v.parquet"
    with pytest.raises(SystemExit) as e:
        main(
            [
                "verify",
                "import",
                str(f),
                "--instructions",
                str(paths["instructions"]),
                "--out",
                str(out),
                "--report",
                str(tmp_path / "r.json"),
            ]
        )
    assert e.value.code == 0
    assert "changed 1 rejected" in capsys.readouterr().out
    assert json.loads((tmp_path / "r.json").read_text())["merge"]["changed"] == {"rejected": 1}
