"""The review round trip against a real Label Studio server.

Uses LCVN_BENCH_LS_URL / LCVN_BENCH_LS_TOKEN / LCVN_BENCH_LS_ROOT when set (CI starts the server with
scripts/labelstudio-server.sh and exports them); otherwise starts one server for the session with that
script in a temporary data directory and stops it by its PID at the end.
"""

from __future__ import annotations

import os
import subprocess
import uuid
from pathlib import Path

import httpx
import pyarrow as pa
import pytest
from verify_data import SEGMENT_IDS, choice, instructions_rows, textarea, write_inputs

from lcvn_bench.records import SPLITS, STYLES
from lcvn_bench.tables import INSTRUCTIONS, read_table, write_table
from lcvn_bench.verify.client import Server, pull_reviews, push_for_review
from lcvn_bench.verify.config import LabelStudioConfig
from lcvn_bench.verify.merge import merge_redraft
from lcvn_bench.verify.offline import import_reviews
from lcvn_bench.verify.stats import review_stats

pytestmark = pytest.mark.labelstudio
SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "labelstudio-server.sh"


class _Env(dict):
    """The server's settings; its repr (shown in pytest failure reports) leaves the token out."""

    def __repr__(self) -> str:
        return f"<Label Studio at {self.get('url')}, token hidden>"


@pytest.fixture(scope="session")
def ls_env(tmp_path_factory):
    if os.environ.get("LCVN_BENCH_LS_URL") and os.environ.get("LCVN_BENCH_LS_TOKEN"):
        root = os.environ.get("LCVN_BENCH_LS_ROOT")
        assert root, "LCVN_BENCH_LS_ROOT must name the server's local-files document root"
        yield {
            "url": os.environ["LCVN_BENCH_LS_URL"],
            "token": os.environ["LCVN_BENCH_LS_TOKEN"],
            "root": root,
        }
        return
    data = tmp_path_factory.mktemp("labelstudio")
    started = subprocess.run(
        [str(SCRIPT), "start", "--data-dir", str(data)], capture_output=True, text=True, timeout=400
    )
    assert started.returncode == 0, f"server did not start: {started.stderr[-2000:]}"
    env = dict(
        line.removeprefix("export ").split("=", 1) for line in started.stdout.splitlines() if "=" in line
    )
    try:
        yield {
            "url": env["LCVN_BENCH_LS_URL"],
            "token": env["LCVN_BENCH_LS_TOKEN"],
            "root": env["LCVN_BENCH_LS_ROOT"],
        }
    finally:
        subprocess.run([str(SCRIPT), "stop", "--data-dir", str(data)], capture_output=True, timeout=60)


def _rows(path):
    return {(r["segment_id"], r["style"]): r for r in read_table(path, "instructions").to_pylist()}


def _tasks(server, pid):
    return {t["data"]["segment_id"]: t for t in server.iter_tasks(pid)}


def test_push_review_pull_redraft(ls_env, tmp_path) -> None:
    cfg = LabelStudioConfig(
        url=ls_env["url"], token=ls_env["token"], project_title=f"lcvn-test-{uuid.uuid4().hex[:8]}"
    )
    root = Path(ls_env["root"])
    paths = write_inputs(tmp_path / "w")
    args = (paths["segments"], paths["store"])

    first = push_for_review(paths["instructions"], *args, config=cfg, frames_root=root)
    assert (first.project_created, first.created, first.frames_written) == (True, 3, 12 + 12 + 16)
    again = push_for_review(paths["instructions"], *args, config=cfg, frames_root=root)
    assert (again.project_created, again.created, again.unchanged, again.frames_written) == (False, 0, 3, 0)

    server = Server(cfg)
    pid = first.project_id
    tasks = _tasks(server, pid)
    assert sorted(tasks) == sorted(SEGMENT_IDS)
    # The task list of the data manager hides the raw metadata HTML (and lcvn-bench's keys).
    views = list(server.client.views.list(project=pid))
    assert len(views) == 1
    hidden = (views[0].data or {}).get("hiddenColumns") or {}
    for tab in ("explore", "labeling"):
        assert {"tasks:data.meta_html", "tasks:data.lcvn", "tasks:data.lcvn_key"} <= set(hidden[tab])
    # Frames come through local-files serving with the token.
    url = cfg.url + tasks["traj_b_0_s0"]["data"]["frames"][0]
    r = httpx.get(url, headers=server.client._client_wrapper.get_headers(), timeout=30)
    assert r.status_code == 200 and r.content[:2] == b"\xff\xd8"

    # A changed draft of an unreviewed task replaces its prediction in place.
    rows = instructions_rows()
    for row in rows:
        if row["segment_id"] == "traj_b_0_s0" and row["style"] == "concise":
            row.update(text="Go straight to the end of the path.", inputs_hash="v1b")
    changed = write_table(
        pa.Table.from_pylist(rows, schema=INSTRUCTIONS), tmp_path / "changed.parquet", "instructions"
    )
    upd = push_for_review(changed, *args, config=cfg, frames_root=root)
    assert (upd.created, upd.updated, upd.unchanged) == (0, 1, 2)
    tasks = _tasks(server, pid)
    assert len(tasks) == 3
    preds = tasks["traj_b_0_s0"]["predictions"]
    assert len(preds) == 1
    texts = {x["from_name"]: x["value"]["text"][0] for x in preds[0]["result"] if x["type"] == "textarea"}
    assert texts["text_concise"] == "Go straight to the end of the path."

    # Reviews as the UI's submit makes them: accept one task, edit in one, reject in one.
    a0, a1, b0 = (tasks[s]["id"] for s in SEGMENT_IDS)
    server.client.annotations.create(
        id=a0,
        result=[choice(s, "accept") for s in STYLES]
        + [textarea(s, f"{s} draft v1 for traj_a_0_s0") for s in STYLES],
    )
    server.client.annotations.create(
        id=a1,
        result=[
            textarea("concise", "Walk ahead, then turn left."),
            choice("concise", "edited"),
            choice("intricate", "accept"),
            choice("landmark", "accept"),
        ],
    )
    server.client.annotations.create(
        id=b0,
        result=[choice("concise", "accept"), choice("intricate", "accept"), choice("landmark", "reject")],
    )
    pulled = tmp_path / "04_verified" / "instructions.parquet"
    rep = pull_reviews(changed, config=cfg, out_path=pulled)
    assert rep.complete and rep.tasks_fetched == 3 and rep.tasks_reviewed == 3
    assert rep.merge["changed"] == {"accepted": 7, "edited": 1, "rejected": 1}
    got = _rows(pulled)
    edit = got[("traj_a_0_s1", "concise")]
    assert (edit["status"], edit["text"], edit["draft_text"]) == (
        "edited",
        "Walk ahead, then turn left.",
        "concise draft v1 for traj_a_0_s1",
    )
    assert edit["reviewer"] == "admin@lcvn-bench.local" or "@" in edit["reviewer"]
    assert got[("traj_b_0_s0", "concise")]["text"] == "Go straight to the end of the path."
    assert got[("traj_b_0_s0", "landmark")]["status"] == "rejected"
    assert push_for_review(pulled, *args, config=cfg, frames_root=root).tasks_built == 0  # nothing left
    # The offline route reads the server's own JSON export and merges exactly like pull.
    export_file = tmp_path / "export.json"
    export_file.write_bytes(b"".join(server.client.projects.exports.download_sync(pid, export_type="JSON")))
    imported = tmp_path / "imported.parquet"
    import_reviews(export_file, changed, imported)
    via_file = _rows(imported)
    # Label Studio's JSON export names the annotator by user id only (pull asks the server for the e-mail).
    assert {r["reviewer"] for r in via_file.values() if r["reviewer"]} == {"ls-user:1"} or all(
        "@" in (r["reviewer"] or "@") for r in via_file.values()
    )
    strip = lambda rows: {k: {**v, "reviewer": None} for k, v in rows.items()}  # noqa: E731
    assert strip(via_file) == strip(got)

    # Re-draft everything; the drafting stage's merge keeps verified rows, only the rejected one is new.
    v2 = pa.Table.from_pylist(instructions_rows(version="v2"), schema=INSTRUCTIONS)
    raw_v2 = write_table(v2, tmp_path / "v2_raw.parquet", "instructions")
    merged = write_table(
        merge_redraft(read_table(pulled, "instructions"), v2), tmp_path / "v2.parquet", "instructions"
    )
    # Pulling the old reviews into the raw re-draft keeps the human edit too.
    raw_pulled = tmp_path / "v2_raw_pulled.parquet"
    pull_reviews(raw_v2, config=cfg, out_path=raw_pulled)
    assert _rows(raw_pulled)[("traj_a_0_s1", "concise")]["text"] == "Walk ahead, then turn left."
    assert _rows(raw_pulled)[("traj_b_0_s0", "landmark")]["text"] == "landmark draft v2 for traj_b_0_s0"

    redo = push_for_review(merged, *args, config=cfg, frames_root=root)
    assert (redo.created, redo.updated, redo.tasks_built) == (1, 0, 1)
    tasks = [t for t in server.iter_tasks(pid) if t["data"]["segment_id"] == "traj_b_0_s0"]
    new = next(t for t in tasks if not t["annotations"])
    pre = {x["from_name"]: x["value"] for x in new["predictions"][0]["result"]}
    assert pre["verdict_concise"] == {"choices": ["accept"]} and "verdict_landmark" not in pre
    server.client.annotations.create(
        id=new["id"],
        result=[
            choice("concise", "accept"),
            choice("intricate", "accept"),
            textarea("landmark", "landmark draft v2 for traj_b_0_s0"),
            choice("landmark", "accept"),
        ],
    )
    final = tmp_path / "final.parquet"
    rep = pull_reviews(merged, config=cfg, out_path=final)
    got = _rows(final)
    assert got[("traj_a_0_s1", "concise")]["text"] == "Walk ahead, then turn left."  # the human edit is kept
    assert got[("traj_a_0_s1", "concise")]["status"] == "edited"
    assert (got[("traj_b_0_s0", "landmark")]["status"], got[("traj_b_0_s0", "landmark")]["text"]) == (
        "accepted",
        "landmark draft v2 for traj_b_0_s0",
    )
    assert all(r["status"] in ("accepted", "edited") for r in got.values())
    st = review_stats(final)
    assert st["overall"]["accepted"] == 8 and st["overall"]["edited"] == 1 and st["overall"]["pending"] == 0


def test_personal_access_token_works_and_stays_hidden(ls_env, tmp_path) -> None:
    """A personal access token (JWT refresh token) is exchanged by the SDK for access tokens."""
    legacy = LabelStudioConfig(url=ls_env["url"], token=ls_env["token"])
    tokens = Server(legacy).client.tokens
    for old in tokens.list():  # one personal token per user: revoke a leftover of an earlier run
        tokens.blacklist(refresh=old.token)
    pat = tokens.create().token
    try:
        assert pat.startswith("eyJ")
        cfg = LabelStudioConfig(
            url=ls_env["url"], token=pat, project_title=f"lcvn-pat-{uuid.uuid4().hex[:8]}"
        )
        paths = write_inputs(tmp_path / "w")
        rep = push_for_review(
            paths["instructions"],
            paths["segments"],
            paths["store"],
            config=cfg,
            frames_root=Path(ls_env["root"]),
        )
        assert rep.created == 3
        assert pat not in repr(rep.to_dict()) and pat not in repr(cfg)
        pulled = pull_reviews(paths["instructions"], config=cfg, out_path=tmp_path / "o.parquet")
        assert pulled.tasks_fetched == 3 and pat not in repr(pulled.to_dict())
        bad = LabelStudioConfig(url=ls_env["url"], token=pat[:-4] + "AAAA", project_title=cfg.project_title)
        with pytest.raises(Exception) as err:  # a tampered JWT fails in the SDK or at the server
            pull_reviews(paths["instructions"], config=bad, out_path=tmp_path / "x.parquet")
        assert pat[:-4] not in str(err.value)
    finally:
        tokens.blacklist(refresh=pat)


def test_build_dataset_with_label_studio_review(ls_env, tmp_path, monkeypatch) -> None:
    """build-dataset --verify labelstudio: the build pushes its drafts; a reviewer accepts one task;
    re-running from the verify stage pulls it, and --require-verified exports just that sub-scene."""
    from lcvn_bench.builder.pipeline import run_build
    from lcvn_bench.builder.stages import BuildConfig
    from lcvn_bench.dataset.rows import iter_export_rows

    title = f"lcvn-build-{uuid.uuid4().hex[:8]}"
    for name, value in (("URL", ls_env["url"]), ("TOKEN", ls_env["token"]), ("ROOT", ls_env["root"])):
        monkeypatch.setenv(f"LCVN_BENCH_LS_{name}", value)
    monkeypatch.setenv("LCVN_BENCH_LS_PROJECT", title)
    wd = tmp_path / "build"
    config = dict(out=str(wd), demo=True, demo_max_duration_s=5.0, verify="labelstudio")
    first = {s.name: s for s in run_build(BuildConfig(**config, until="verify")).stages}
    push = first["verify"].counts["push"]
    assert push["project_title"] == title and push["created"] > 0
    assert first["verify"].counts["verified"] == 0  # nothing reviewed yet: every row is a draft

    server = Server(LabelStudioConfig(url=ls_env["url"], token=ls_env["token"], project_title=title))
    tasks = list(server.iter_tasks(push["project_id"]))
    assert len(tasks) == push["created"]
    reviewed = tasks[0]["data"]["segment_id"]
    server.client.annotations.create(id=tasks[0]["id"], result=[choice(s, "accept") for s in STYLES])

    run_build(BuildConfig(**config, from_stage="verify", require_verified=True))
    rows = _rows(wd / "04_verified" / "instructions.parquet")
    assert {s: rows[(reviewed, s)]["status"] for s in STYLES} == dict.fromkeys(STYLES, "accepted")
    assert sum(r["status"] == "accepted" for r in rows.values()) == len(STYLES)
    exported = [r["id"] for sp in SPLITS for r in iter_export_rows(wd / "06_dataset", sp, columns=["id"])]
    assert exported == [reviewed]
