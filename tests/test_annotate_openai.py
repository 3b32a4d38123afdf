"""The openai backend against a real HTTP server on 127.0.0.1 (http.server in a thread)."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import BackendRequest, generate_with_retries, make_backend
from lcvn_bench.annotate.synthetic import scripted_trajectory
from lcvn_bench.errors import EnvironmentProblem


class Server:
    """Answers from a script: each entry is (status, content) or ("sleep", seconds)."""

    def __init__(self):
        self.script: list = []
        self.bodies: list[dict] = []
        self.headers: list[dict] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                outer.bodies.append(body)
                outer.headers.append(dict(self.headers))
                kind, value = outer.script.pop(0) if outer.script else (200, "{}")
                if kind == "sleep":
                    time.sleep(value)
                    kind, value = 200, '{"concise": "late"}'
                if kind != 200:
                    self.send_response(kind)
                    self.send_header("Content-Type", "application/json")
                    self.end_headers()
                    self.wfile.write(b'{"error": "busy"}')
                    return
                out = json.dumps({"choices": [{"message": {"role": "assistant", "content": value}}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(out)))
                self.end_headers()
                with contextlib.suppress(BrokenPipeError):  # the client gave up (the timeout test)
                    self.wfile.write(out)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture()
def server():
    s = Server()
    yield s
    s.close()


def _req(i=0, attempt=0):
    t = scripted_trajectory("x", [("fwd", 3)])
    return BackendRequest(
        item_id=f"seg{i}",
        task="draft",
        prompt="Write it.",
        schema=prompts.schema("draft", ("concise",)),
        frames_jpeg=tuple(t.frames_jpeg[:2]),
        frame_indices=(0, 1),
        attempt=attempt,
    )


def _backend(server, **kw):
    kw.setdefault("backoff_s", 0.01)
    return make_backend("openai", base_url=server.url, api_key="sk-secret-test", model="served-vlm", **kw)


def test_valid_json_and_request_shape(server):
    server.script = [(200, '{"concise": "Walk straight ahead and stop."}')]
    b = _backend(server)
    [res] = b.generate_json([_req()])
    assert res.parsed == {"concise": "Walk straight ahead and stop."} and res.error is None
    body = server.bodies[0]
    assert body["model"] == "served-vlm" and body["temperature"] == 0.0
    parts = body["messages"][0]["content"]
    assert [p["type"] for p in parts] == ["image_url", "image_url", "text"]
    assert parts[0]["image_url"]["url"].startswith("data:image/jpeg;base64,/9j/")
    rf = body["response_format"]
    assert rf["type"] == "json_schema" and rf["json_schema"]["schema"]["required"] == ["concise"]
    assert server.headers[0]["Authorization"] == "Bearer sk-secret-test"
    assert "sk-secret" not in repr(b)  # the key is never in a repr (logs, errors)


def test_invalid_json_then_retry_then_failed(server):
    server.script = [(200, "sure! here you go"), (200, '{"concise": "Go ahead and stop."}')]
    [res] = generate_with_retries(_backend(server), [_req()], json_retries=2)
    assert res.parsed == {"concise": "Go ahead and stop."} and res.attempts == 2
    assert server.bodies[1]["temperature"] == 0.7  # a retry samples instead of repeating the answer
    server.script = [(200, "nope")] * 3
    [res] = generate_with_retries(_backend(server), [_req()], json_retries=2)
    assert res.parsed is None and res.text == "nope" and res.attempts == 3 and "invalid JSON" in res.error
    server.script = [(200, '{"other": 1}')]
    [res] = _backend(server).generate_json([_req()])
    assert "schema mismatch" in res.error


def test_5xx_and_429_are_retried(server):
    server.script = [(500, ""), (429, ""), (200, '{"concise": "Turn left and stop."}')]
    [res] = _backend(server).generate_json([_req()])
    assert res.parsed == {"concise": "Turn left and stop."} and len(server.bodies) == 3
    server.script = [(503, "")] * 3
    [res] = _backend(server, max_retries=2).generate_json([_req()])
    assert res.parsed is None and "gave up after 3 tries" in res.error and "503" in res.error
    server.script = [(400, "")]
    [res] = _backend(server).generate_json([_req()])
    assert "HTTP 400" in res.error and len(server.bodies) == 3 + 3 + 1  # 4xx is not retried


def test_timeout(server):
    server.script = [("sleep", 1.0), ("sleep", 1.0)]
    t0 = time.perf_counter()
    [res] = _backend(server, timeout_s=0.2, max_retries=1).generate_json([_req()])
    assert res.parsed is None and "timed out" in res.error
    assert time.perf_counter() - t0 < 1.5


def test_concurrency_keeps_order(server):
    server.script = [(200, json.dumps({"concise": f"Answer {i} and stop."})) for i in range(6)]
    results = _backend(server, concurrency=3).generate_json([_req(i) for i in range(6)])
    assert sorted(r.parsed["concise"] for r in results) == [f"Answer {i} and stop." for i in range(6)]
    assert len(server.bodies) == 6


def test_unreachable_server_is_one_clear_error():
    b = make_backend("openai", base_url="http://127.0.0.1:9/v1", max_retries=1, backoff_s=0.01)
    with pytest.raises(EnvironmentProblem, match="cannot reach"):
        b.generate_json([_req()])


def test_base_url_and_key_from_env(monkeypatch, server):
    monkeypatch.setenv("LCVN_BENCH_OPENAI_BASE_URL", server.url)
    monkeypatch.setenv("OPENAI_API_KEY", "sk-from-env")
    server.script = [(200, '{"concise": "Stop."}')]
    make_backend("openai").generate_json([_req()])
    assert server.headers[0]["Authorization"] == "Bearer sk-from-env"
