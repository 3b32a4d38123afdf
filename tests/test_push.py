"""lcvn-bench push: the real huggingface_hub client against a local stand-in of the Hub endpoints it
calls (create repo, branch, tree, validate-yaml, preupload, commit), and the batched resumable path
with an injected fake client. The token must never show up in output or errors."""

from __future__ import annotations

import base64
import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from types import SimpleNamespace
from urllib.parse import unquote, urlparse

import pytest

from lcvn_bench.dataset.export import export_dataset
from lcvn_bench.dataset.push import PushConfig, push_dataset, resolve_token
from lcvn_bench.dataset.splits import split_stage
from lcvn_bench.dataset.synthetic import write_synthetic_build
from lcvn_bench.errors import EnvironmentProblem, UsageError
from lcvn_bench.hashing import sha256_file

pytest.importorskip("huggingface_hub")
TOKEN = "hf_testTOKENdoNotLeak0123456789"


class FakeHub:
    """Just enough of the Hub's HTTP API for create_repo / create_branch / upload_folder."""

    def __init__(self, fail_with: int | None = None) -> None:
        self.requests: list[tuple[str, str]] = []
        self.files: dict[str, bytes] = {}
        self.repos: dict[str, dict] = {}
        self.branches: set[str] = set()
        self.prs: list[dict] = []  # bodies of the pull requests opened
        self.auth: set[str | None] = set()
        self.validated: dict | None = None
        self.fail_with = fail_with
        hub = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def _send(self, code, obj):
                body = json.dumps(obj).encode()
                self.send_response(code)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self):
                self._do("GET")

            def do_POST(self):
                self._do("POST")

            def _do(self, method):
                path = unquote(urlparse(self.path).path)
                n = int(self.headers.get("Content-Length") or 0)
                body = self.rfile.read(n) if n else b""
                auth = self.headers.get("Authorization")
                hub.auth.add(auth)
                hub.requests.append((method, path))
                base = f"http://127.0.0.1:{self.server.server_port}"
                if hub.fail_with:  # a server that echoes the credentials back in its error
                    return self._send(hub.fail_with, {"error": f"bad credentials {auth}"})
                parts = path.strip("/").split("/")
                if method == "POST" and path == "/api/repos/create":
                    d = json.loads(body)
                    hub.repos[f"{d.get('organization')}/{d['name']}"] = d
                    return self._send(200, {"url": f"{base}/datasets/{d.get('organization')}/{d['name']}"})
                if method == "POST" and path == "/api/validate-yaml":
                    hub.validated = json.loads(body)
                    return self._send(200, {"errors": [], "warnings": []})
                if parts[:2] == ["api", "datasets"] and len(parts) >= 5:
                    op = parts[4]
                    if op == "branch":
                        hub.branches.add(parts[5])
                        return self._send(200, {})
                    if op == "discussions":  # pull requests (--create-pr): opened, then read back
                        if method == "POST":
                            hub.prs.append(json.loads(body))
                            return self._send(200, {"num": len(hub.prs)})
                        num = int(parts[5])
                        return self._send(
                            200,
                            {
                                "num": num,
                                "title": hub.prs[num - 1].get("title", ""),
                                "author": {"name": "user"},
                                "createdAt": "2026-01-01T00:00:00.000Z",
                                "status": "draft",
                                "repo": {"name": "/".join(parts[2:4]), "type": "dataset"},
                                "isPullRequest": True,
                                "changes": {"base": "refs/heads/main"},
                                "filesWithConflicts": [],
                                "events": [],
                            },
                        )
                    if op == "tree":
                        return self._send(
                            200,
                            [
                                {"type": "file", "path": p, "size": len(b), "oid": "0" * 40}
                                for p, b in hub.files.items()
                            ],
                        )
                    if op == "preupload":
                        files = json.loads(body)["files"]
                        return self._send(
                            200,
                            {
                                "files": [
                                    {"path": f["path"], "uploadMode": "regular", "shouldIgnore": False}
                                    for f in files
                                ]
                            },
                        )
                    if op == "commit":
                        for line in body.decode().splitlines():
                            o = json.loads(line)
                            if o["key"] == "file":
                                hub.files[o["value"]["path"]] = base64.b64decode(o["value"]["content"])
                            elif o["key"] == "deletedFile":
                                hub.files.pop(o["value"]["path"], None)
                        return self._send(
                            200,
                            {
                                "commitUrl": f"{base}/datasets/org/lcvn/commit/{'a' * 40}",
                                "commitOid": "a" * 40,
                            },
                        )
                return self._send(404, {"error": f"fake hub: no {method} {path}"})

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.endpoint = f"http://127.0.0.1:{self.server.server_port}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self):
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def dataset_dir(tmp_path):
    p = write_synthetic_build(tmp_path / "in")
    split_stage(p["segments"], tmp_path / "05")
    export_dataset(
        p["store"],
        p["segments"],
        p["instructions"],
        tmp_path / "05",
        tmp_path / "ds",
        private_dir=tmp_path / "priv",
    )
    return tmp_path / "ds"


@pytest.fixture
def hub():
    h = FakeHub()
    yield h
    h.close()


def test_upload_folder_through_the_real_client(dataset_dir, hub):
    res = push_dataset(dataset_dir, PushConfig("org/lcvn", endpoint=hub.endpoint, revision="v1"), token=TOKEN)
    assert res.method == "upload_folder" and res.commits == 1
    created = hub.repos["org/lcvn"]
    assert created["type"] == "dataset"
    assert created.get("visibility") == "private" or created.get("private") is True
    assert hub.branches == {"v1"}
    assert ("POST", "/api/datasets/org/lcvn/commit/v1") in hub.requests
    local = {
        f.relative_to(dataset_dir).as_posix(): f.read_bytes() for f in dataset_dir.rglob("*") if f.is_file()
    }
    assert hub.files == local  # every file arrived, byte for byte, nothing else
    assert hub.auth == {f"Bearer {TOKEN}"}
    assert "configs:" in hub.validated["content"]


def test_second_push_removes_stale_shards(dataset_dir, hub):
    push_dataset(dataset_dir, PushConfig("org/lcvn", endpoint=hub.endpoint), token=TOKEN)
    hub.files["data/train-00000-of-00009.parquet"] = b"old shard"
    push_dataset(dataset_dir, PushConfig("org/lcvn", endpoint=hub.endpoint), token=TOKEN)
    assert "data/train-00000-of-00009.parquet" not in hub.files


def test_token_never_in_errors_or_output(dataset_dir, monkeypatch, capsys):
    bad = FakeHub(fail_with=401)
    try:
        with pytest.raises(EnvironmentProblem) as err:
            push_dataset(dataset_dir, PushConfig("org/lcvn", endpoint=bad.endpoint), token=TOKEN)
        assert TOKEN not in str(err.value) and "push to org/lcvn failed" in str(err.value)
        # and through the CLI, token from HF_TOKEN
        from lcvn_bench.cli.main import main

        monkeypatch.setenv("HF_TOKEN", TOKEN)
        monkeypatch.setenv("HF_ENDPOINT", bad.endpoint)
        with pytest.raises(SystemExit) as exit_info:
            main(["push", str(dataset_dir), "--repo-id", "org/lcvn", "--endpoint", bad.endpoint])
        out = capsys.readouterr()
        assert exit_info.value.code != 0
        assert TOKEN not in out.out + out.err and "error" in out.err
    finally:
        bad.close()


def test_refuses_private_ground_truth(dataset_dir, tmp_path):
    (dataset_dir / "data" / "test-full-00000-of-00001.parquet").write_bytes(b"x")
    with pytest.raises(UsageError, match="refusing to push"):
        push_dataset(dataset_dir, PushConfig("org/lcvn"), api=object(), token=TOKEN)
    with pytest.raises(UsageError, match="not an exported dataset"):
        push_dataset(tmp_path / "priv", PushConfig("org/lcvn"), api=object(), token=TOKEN)


def test_token_sources(tmp_path, monkeypatch):
    monkeypatch.delenv("HF_TOKEN", raising=False)
    from huggingface_hub import constants

    # where `hf auth login` saves the token (constants are read once, when huggingface_hub is imported)
    monkeypatch.setattr(constants, "HF_TOKEN_PATH", str(tmp_path / "hf_home" / "token"))
    with pytest.raises(EnvironmentProblem, match="hf auth login"):
        resolve_token()
    # the login `hf auth login` saves (HF_HOME/token) is found, as huggingface_hub finds it
    (tmp_path / "hf_home").mkdir()
    (tmp_path / "hf_home" / "token").write_text("hf_saved_login\n")
    assert resolve_token() == "hf_saved_login"
    f = tmp_path / "tok"
    f.write_text(TOKEN + "\n")
    assert resolve_token(f) == TOKEN
    monkeypatch.setenv("HF_TOKEN", "hf_env")
    assert resolve_token() == "hf_env"
    with pytest.raises(UsageError):
        PushConfig("not-a-repo-id")


class RecordingApi:
    """A stand-in HfApi recording calls, with a remote that already has some files."""

    def __init__(self, remote: dict[str, str]) -> None:
        self.remote = remote
        self.calls: list[tuple[str, dict]] = []

    def create_repo(self, repo_id, **kw):
        self.calls.append(("create_repo", {"repo_id": repo_id, **kw}))
        return f"https://hub/datasets/{repo_id}"

    def create_branch(self, repo_id, **kw):
        self.calls.append(("create_branch", kw))

    def list_repo_tree(self, repo_id, **kw):
        return [
            SimpleNamespace(path=p, size=1, lfs=SimpleNamespace(sha256=s)) for p, s in self.remote.items()
        ]

    def create_commit(self, repo_id, operations, **kw):
        ops = [(type(o).__name__, o.path_in_repo) for o in operations]
        self.calls.append(("create_commit", {"ops": ops, **kw}))
        return SimpleNamespace(pr_url="https://hub/pr/1", pr_revision="refs/pr/1")


def test_batched_push_resumes_and_opens_one_pr(dataset_dir):
    shards = sorted((dataset_dir / "data").glob("*.parquet"))
    remote = {f"data/{shards[0].name}": sha256_file(shards[0]), "data/old-00000-of-00001.parquet": "f" * 64}
    api = RecordingApi(remote)
    cfg = PushConfig("org/lcvn", large_threshold_bytes=0, batch_bytes=1, create_pr=True, revision="main")
    res = push_dataset(dataset_dir, cfg, api=api, token=TOKEN)
    assert res.method == "batched" and res.skipped == 1 and res.pr_url == "https://hub/pr/1"
    commits = [kw for name, kw in api.calls if name == "create_commit"]
    uploaded = [p for c in commits for kind, p in c["ops"] if kind == "CommitOperationAdd"]
    assert f"data/{shards[0].name}" not in uploaded and set(uploaded) >= {
        f"data/{s.name}" for s in shards[1:]
    }
    assert commits[-1]["ops"][-2:] == [
        ("CommitOperationAdd", "README.md"),
        ("CommitOperationDelete", "data/old-00000-of-00001.parquet"),
    ]
    assert commits[0]["create_pr"] is True and all(c["revision"] == "refs/pr/1" for c in commits[1:])
    assert not any(name == "create_branch" for name, _ in api.calls)  # a PR needs no branch
