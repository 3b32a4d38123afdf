"""pull when the server fails midway: what was fetched is merged and written, the rest reported."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from verify_data import choice, instructions_rows, write_inputs

from lcvn_bench.errors import EnvironmentProblem, UsageError
from lcvn_bench.records import STYLES
from lcvn_bench.tables import read_table
from lcvn_bench.verify import client as client_mod
from lcvn_bench.verify.config import LabelStudioConfig
from lcvn_bench.verify.tasks import rows_by_segment, style_info


def _task(rows, sid, tid, verdict):
    styles = {s: style_info(r) for s, r in rows_by_segment(rows)[sid].items()}
    return {
        "id": tid,
        "data": {
            "segment_id": sid,
            "lcvn_key": "k",
            "lcvn": {"segment_id": sid, "key": "k", "styles": styles},
        },
        "annotations": [
            {
                "id": tid,
                "completed_by": 1,
                "updated_at": "2026-05-01T00:00:00Z",
                "result": [choice(s, verdict) for s in STYLES],
            }
        ],
        "predictions": [],
    }


class FlakyServer:
    """Stands in for the SDK-backed Server: the second page of tasks fails."""

    def __init__(self, config, tasks) -> None:
        self.config, self.tasks = config, tasks

    def find_project(self, title):
        return SimpleNamespace(id=1, title=title)

    def iter_tasks(self, project_id):
        yield self.tasks[0]
        raise EnvironmentProblem("Label Studio at http://x: list tasks failed with HTTP 502: bad gateway")

    def user_label(self, user_id):
        return "rev@lab.org"


def test_partial_pull_keeps_what_was_fetched(tmp_path, monkeypatch) -> None:
    paths = write_inputs(tmp_path)
    rows = instructions_rows()
    tasks = [_task(rows, "traj_a_0_s0", 1, "accept"), _task(rows, "traj_b_0_s0", 2, "reject")]
    monkeypatch.setattr(client_mod, "Server", lambda config: FlakyServer(config, tasks))
    cfg = LabelStudioConfig(url="http://x", token="t" * 40)
    out = tmp_path / "out.parquet"
    rep = client_mod.pull_reviews(paths["instructions"], config=cfg, out_path=out)
    assert not rep.complete and "HTTP 502" in (rep.error or "")
    assert rep.tasks_fetched == 1 and rep.merge["changed"] == {"accepted": 3}
    got = {(r["segment_id"], r["style"]): r for r in read_table(out, "instructions").to_pylist()}
    assert {got[("traj_a_0_s0", s)]["status"] for s in STYLES} == {"accepted"}
    assert {got[("traj_b_0_s0", s)]["status"] for s in STYLES} == {"draft"}  # not fetched: untouched
    assert got[("traj_a_0_s0", "concise")]["reviewer"] == "rev@lab.org"


def test_missing_project_is_a_clear_error(tmp_path, monkeypatch) -> None:
    paths = write_inputs(tmp_path)

    class NoProject(FlakyServer):
        def find_project(self, title):
            return None

    monkeypatch.setattr(client_mod, "Server", lambda config: NoProject(config, []))
    with pytest.raises(UsageError, match=r"no project titled 'lcvn-bench instruction review'.*verify push"):
        client_mod.pull_reviews(
            paths["instructions"],
            config=LabelStudioConfig(url="http://x", token="t"),
            out_path=tmp_path / "o.parquet",
        )
    assert not (tmp_path / "o.parquet").exists()
