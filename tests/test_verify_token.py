"""The token never appears in errors, reports, reprs or provenance."""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, HTTPServer

import pytest
from verify_data import write_inputs

from lcvn_bench.cli.main import main
from lcvn_bench.errors import EnvironmentProblem
from lcvn_bench.redact import redact
from lcvn_bench.verify.config import LabelStudioConfig

LEGACY = "0123456789abcdef0123456789abcdef01234567"


def test_redact_masks_tokens_and_jwts() -> None:
    jwt = "eyJhbGciOiJIUzI1NiJ9.eyJ0b2tlbl90eXBlIjoicmVmcmVzaCJ9.c2lnbmF0dXJlLXNpZ25hdHVyZQ"
    text = f"failed: Token {LEGACY} / Authorization: Bearer {jwt} / raw {LEGACY}"
    out = redact(text, LEGACY)
    assert LEGACY not in out and jwt not in out and "eyJ" not in out
    assert out.count("***") == 3


def test_config_repr_and_public_hide_the_token(monkeypatch) -> None:
    monkeypatch.setenv("LCVN_BENCH_LS_URL", "http://127.0.0.1:9")
    monkeypatch.setenv("LCVN_BENCH_LS_TOKEN", LEGACY)
    cfg = LabelStudioConfig.from_env()
    assert cfg.token == LEGACY
    assert LEGACY not in repr(cfg) and LEGACY not in json.dumps(cfg.public())
    monkeypatch.delenv("LCVN_BENCH_LS_TOKEN")
    monkeypatch.setenv("LABEL_STUDIO_API_KEY", "other")
    assert LabelStudioConfig.from_env().token == "other"


class _EchoAuth(BaseHTTPRequestHandler):
    """A server that rejects every request and echoes the credentials it got (the worst case)."""

    def do_GET(self) -> None:
        body = json.dumps({"detail": f"invalid token: {self.headers.get('Authorization')}"}).encode()
        self.send_response(401)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    do_POST = do_GET

    def log_message(self, *args: object) -> None:
        pass


@pytest.fixture()
def echo_server():
    pytest.importorskip("label_studio_sdk")
    srv = HTTPServer(("127.0.0.1", 0), _EchoAuth)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{srv.server_address[1]}"
    srv.shutdown()
    srv.server_close()


def test_server_errors_never_show_the_token(tmp_path, echo_server, capsys, monkeypatch) -> None:
    from lcvn_bench.verify.client import pull_reviews, push_for_review

    paths = write_inputs(tmp_path)
    cfg = LabelStudioConfig(url=echo_server, token=LEGACY, timeout_s=5)
    with pytest.raises(EnvironmentProblem) as err:
        pull_reviews(paths["instructions"], config=cfg, out_path=tmp_path / "o.parquet")
    msg = str(err.value)
    assert "HTTP 401" in msg and "invalid token" in msg and LEGACY not in msg and "LEGACY_API_TOKEN" in msg
    with pytest.raises(EnvironmentProblem) as err:
        push_for_review(
            paths["instructions"], paths["segments"], paths["store"], config=cfg, frames_root=tmp_path
        )
    assert LEGACY not in str(err.value)
    # Through the CLI (token from the environment), stdout and stderr stay clean.
    monkeypatch.setenv("LCVN_BENCH_LS_URL", echo_server)
    monkeypatch.setenv("LCVN_BENCH_LS_TOKEN", LEGACY)
    with pytest.raises(SystemExit) as exit_info:
        main(
            [
                "verify",
                "pull",
                "--instructions",
                str(paths["instructions"]),
                "--out",
                str(tmp_path / "o.parquet"),
            ]
        )
    assert exit_info.value.code == 3
    captured = capsys.readouterr()
    assert LEGACY not in captured.out + captured.err and "HTTP 401" in captured.err


def test_unreachable_server_error_is_clean(tmp_path) -> None:
    pytest.importorskip("label_studio_sdk")
    from lcvn_bench.verify.client import pull_reviews

    paths = write_inputs(tmp_path)
    cfg = LabelStudioConfig(url="http://127.0.0.1:9", token=LEGACY, timeout_s=2)
    with pytest.raises(EnvironmentProblem, match="cannot reach Label Studio") as err:
        pull_reviews(paths["instructions"], config=cfg, out_path=tmp_path / "o.parquet")
    assert LEGACY not in str(err.value)
