"""The OpenAI-compatible key never reaches a file or a log, and one rule says what a secret is.

A loopback server echoes every request header (``Authorization: Bearer <key>`` included) into its
error bodies and answers; a whole demo build drafts through it, then every file the build wrote is
searched for the key (parquet tables decoded, so compression cannot hide it), and so is everything
printed or logged.
"""

from __future__ import annotations

import html
import json
import logging
import re
import secrets
import threading
import urllib.parse
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from lcvn_bench.annotate import prompts
from lcvn_bench.annotate.backends.base import BackendRequest, make_backend
from lcvn_bench.annotate.synthetic import scripted_trajectory
from lcvn_bench.builder.stages import BuildConfig
from lcvn_bench.cli.main import main
from lcvn_bench.redact import MIN_FRAGMENT, SECRET_WORDS, is_secret_name, mask_options, redact


class EchoServer:
    """Answers each POST in turn with: 400 + headers, 200 whose answer holds the headers, 503 + headers."""

    def __init__(self, pad: int = 0) -> None:
        self.seen: list[str] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                self.rfile.read(int(self.headers["Content-Length"]))
                echo = "x" * pad + "".join(f"{k}: {v}\n" for k, v in self.headers.items())
                outer.seen.append(echo)
                turn = len(outer.seen) % 3
                if turn == 1:
                    body = json.dumps({"choices": [{"message": {"content": "you sent " + echo}}]})
                    status = 200
                else:
                    body = json.dumps({"error": "bad request", "request_headers": echo})
                    status = 400 if turn == 2 else 503
                data = body.encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                if status == 503:
                    self.send_header("Retry-After", "0")
                self.end_headers()
                self.wfile.write(data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, args=(0.05,), daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def _key() -> str:
    # no pattern redact() knows (not sk-..., no JWT): only the given-secret rule can catch it. Base64
    # characters, not hex: an 8-character run of the key then turns up by chance in the megabytes of
    # JPEG and Parquet bytes a build writes with odds of ~1e-14 per position, not ~1e-10.
    return "lcvn" + secrets.token_urlsafe(24)


def _fragments(key: str) -> list[str]:
    """The whole key and every 8-character run of it (redact.MIN_FRAGMENT)."""
    return [key] + [key[i : i + MIN_FRAGMENT] for i in range(len(key) - MIN_FRAGMENT + 1)]


_U_ESCAPE = re.compile(r"\\u([0-9a-fA-F]{4})")


def _views(text: str) -> list[str]:
    """``text`` and what a reader could decode it to: JSON ``\\u`` escapes, percent-encoding, HTML
    references, each also with whitespace and escaped line breaks removed (a split key)."""
    decoded = [
        text,
        _U_ESCAPE.sub(lambda m: chr(int(m.group(1), 16)), text),
        urllib.parse.unquote(text),
        html.unescape(text),
    ]
    return decoded + [re.sub(r"\s|\\[nrt]", "", v) for v in decoded]


def _leaks(data: bytes, key: str) -> list[str]:
    views = _views(data.decode("latin-1"))
    return [f for f in _fragments(key) if any(f in v for v in views)]


def _scan_tree(root: Path, key: str) -> dict[str, list[str]]:
    found = {}
    files = [p for p in root.rglob("*") if p.is_file()]
    assert files
    for p in files:
        data = p.read_bytes()
        if p.suffix == ".parquet":
            f = pq.ParquetFile(p)
            meta = f.schema_arrow.metadata or {}
            data += b"".join(k + v for k, v in meta.items())
            data += json.dumps(f.read().to_pylist(), default=repr).encode()
        if hits := _leaks(data, key):
            found[str(p.relative_to(root))] = hits
    return found


def _request(i: int) -> BackendRequest:
    t = scripted_trajectory("x", [("fwd", 3)])
    return BackendRequest(
        item_id=f"seg{i}",
        task="draft",
        prompt="Write it.",
        schema=prompts.schema("draft", ("concise",)),
        frames_jpeg=tuple(t.frames_jpeg[:2]),
        frame_indices=(0, 1),
    )


@pytest.mark.parametrize("pad", [0, 270, 290])  # the key straddles the 300-character cut of error bodies
def test_backend_results_never_hold_the_key(pad: int, monkeypatch: pytest.MonkeyPatch) -> None:
    key = _key()
    monkeypatch.setenv("OPENAI_API_KEY", key)
    server = EchoServer(pad=pad)
    try:
        backend = make_backend("openai", base_url=server.url, max_retries=1, backoff_s=0.0, concurrency=2)
        results = backend.generate_json([_request(i) for i in range(6)])
    finally:
        server.close()
    assert any(key in s for s in server.seen)  # the server did get (and echo) the key
    assert all(r.error for r in results)
    for r in results:
        assert not _leaks(repr(r).encode(), key), r
    assert any("Bearer ***" in (r.error or "") + r.text for r in results)  # the echo survived, masked


def test_demo_build_through_an_echoing_server_writes_no_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    key = _key()
    server = EchoServer()
    work = tmp_path / "work"
    caplog.set_level(logging.DEBUG)
    argv = ["build-dataset", "--demo", "--max-seconds", "5", "--out", str(work), "-j", "1"]
    argv += ["--backend", "openai", "--backend-option", f"base_url={server.url}"]
    argv += ["--backend-option", f"api_key={key}", "--backend-option", "max_retries=1"]
    argv += ["--backend-option", "backoff_s=0", "--backend-option", "concurrency=2"]
    try:
        with pytest.raises(SystemExit):
            main(argv)
    finally:
        server.close()
    out = capsys.readouterr()
    assert any(key in s for s in server.seen), "the build never reached the server"
    assert _scan_tree(work, key) == {}
    logged = out.out + out.err + "\n".join(r.getMessage() for r in caplog.records)
    assert not _leaks(logged.encode(), key)
    # the failures are on record (masked), not dropped
    drafts = pq.read_table(work / "03_drafts" / "instructions.parquet").to_pylist()
    assert drafts and any("***" in json.dumps(r, default=repr) for r in drafts)
    cfg = json.loads((work / "build_config.json").read_text())
    assert cfg["backend_options"]["api_key"] == "***"


def test_one_secret_rule() -> None:
    assert SECRET_WORDS == ("key", "token", "secret", "password", "authorization", "bearer")
    for name in (
        "api_key",
        "OPENAI_API_KEY",
        "hf_token",
        "client_secret",
        "db_password",
        "Authorization",
        "bearer",
    ):
        assert is_secret_name(name), name
    for name in ("model", "base_url", "concurrency", "device"):
        assert not is_secret_name(name), name
    opts = {"api_key": "k1", "token": "k2", "model": "m"}
    assert mask_options(opts) == {"api_key": "***", "token": "***", "model": "m"}
    assert mask_options((("password", "p"),)) == {"password": "***"}
    # every place that records backend options uses that rule
    cfg = BuildConfig(
        out="w", demo=True, backend_options=(("auth_bearer", "b"), ("secret", "s"), ("model", "m"))
    )
    assert cfg.public()["backend_options"] == {"auth_bearer": "***", "secret": "***", "model": "m"}


def test_redact_masks_given_secrets_and_credential_shapes() -> None:
    assert redact("key=abcd1234 and abcd1234x", "abcd1234") == "key=*** and ***x"
    assert redact("Authorization: Bearer abcdefgh12345") == "Authorization: Bearer ***"
    assert redact("Basic dXNlcjpwYXNzd29yZA==") == "Basic ***"
    assert redact("sk-" + "a" * 40) == "***"
    assert redact("hf_" + "A" * 34) == "***"
    assert redact("eyJhbGciOi.eyJzdWIiOiIx.sig") == "***"
    assert redact("nothing secret here", None, "") == "nothing secret here"
    assert redact("abcdef", "abc", "abcdef") == "***"  # the longer secret first


# --- the key in every spelling a server can give it ------------------------------------------------


def _encode(form: str, text: str) -> str:
    """``text`` as JSON-string content in ``form`` (what the server writes between the quotes)."""
    if form == "unicode":  # JSON escapes: decoded by the answer's own JSON parse (parse_output)
        return "".join(f"\\u{ord(c):04x}" for c in text)
    if form == "percent":
        return "".join(f"%{b:02X}" for b in text.encode())
    if form == "html":
        return "".join(f"&#{ord(c)};" if i % 2 else f"&#x{ord(c):x};" for i, c in enumerate(text))
    if form == "mixed":  # plain, \\u, percent and HTML character by character
        spell = [
            lambda c: c,
            lambda c: f"\\u{ord(c):04x}",
            lambda c: f"%{ord(c):02x}",
            lambda c: f"&#{ord(c)};",
        ]
        return "".join(spell[i % 4](c) if c.isalnum() else json.dumps(c)[1:-1] for i, c in enumerate(text))
    if form == "split":  # broken across lines every 6 characters
        return json.dumps("\n".join(text[i : i + 6] for i in range(0, len(text), 6)))[1:-1]
    return json.dumps(text)[1:-1]


def _filled(schema: dict, text: str) -> object:
    """A value that matches ``schema`` (the subset our schemas use), every string being ``text``."""
    kind = schema.get("type")
    if "enum" in schema:
        return schema["enum"][0]
    if kind == "object":
        return {k: _filled(schema["properties"][k], text) for k in schema.get("required", [])}
    if kind == "array":
        return [_filled(schema.get("items", {"type": "string"}), text)] * max(1, schema.get("minItems", 1))
    if kind in ("integer", "number"):
        return 0
    if kind == "boolean":
        return False
    return text


class EncodingEchoServer:
    """Answers every POST with a valid structured answer whose strings hold the echoed headers, or
    (``form="fragment"``) 12 characters of the key, spelled in ``form``."""

    def __init__(self, form: str) -> None:
        self.seen: list[str] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args):
                pass

            def do_POST(self):
                body = json.loads(self.rfile.read(int(self.headers["Content-Length"])))
                echo = "".join(f"{k}: {v} " for k, v in self.headers.items())
                outer.seen.append(echo)
                if form == "fragment":
                    key = self.headers["Authorization"].split()[-1]
                    echo = f"route near {key[3:15]} then left"
                schema = body["response_format"]["json_schema"]["schema"]
                marker = "@@ECHO@@"
                content = json.dumps(_filled(schema, marker)).replace(
                    marker, _encode(form if form != "fragment" else "plain", echo)
                )
                data = json.dumps({"choices": [{"message": {"content": content}}]}).encode()
                self.send_response(200)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, args=(0.05,), daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


FORMS = ("unicode", "percent", "html", "mixed", "split", "fragment")


@pytest.mark.parametrize("form", FORMS)
def test_escaped_split_and_fragment_echoes_never_leave_the_backend(
    form: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    key = _key()
    monkeypatch.setenv("OPENAI_API_KEY", key)
    server = EncodingEchoServer(form)
    try:
        backend = make_backend("openai", base_url=server.url, max_retries=0, backoff_s=0.0, concurrency=2)
        results = backend.generate_json([_request(i) for i in range(3)])
    finally:
        server.close()
    assert any(key in s for s in server.seen)
    # the answers are valid: they become rows (this is the path that leaked: parsed after decoding)
    assert all(r.parsed is not None for r in results), results
    for r in results:
        text = repr(r) + json.dumps(r.parsed)
        assert not _leaks(text.encode(), key), (form, r)
        assert "***" in json.dumps(r.parsed)


def test_redact_masks_fragments_in_every_spelling() -> None:
    key = "lcvn" + "Q7xZ-b2_Rk9mW4pTt6yHs3Lq"
    for form in ("plain", "unicode", "percent", "html", "mixed", "split"):
        for part in (key, key[5:13], key[2:20]):
            text = "before " + _encode(form, part) + " after"
            out = redact(text, key)
            assert out.startswith("before ") and out.endswith(" after") and "***" in out, (form, part, out)
            assert not _leaks(out.encode(), key), (form, part, out)
    # 7 characters of the key are not a fragment; other text is untouched
    assert redact("a " + key[3:10] + " b", key) == "a " + key[3:10] + " b"
    assert redact("plain %41 &amp; \\u0041 text", key) == "plain %41 &amp; \\u0041 text"


def test_demo_build_through_a_unicode_escaping_server_writes_no_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], caplog: pytest.LogCaptureFixture
) -> None:
    key = _key()
    server = EncodingEchoServer("unicode")
    work = tmp_path / "work"
    caplog.set_level(logging.DEBUG)
    argv = ["build-dataset", "--demo", "--max-seconds", "5", "--out", str(work), "-j", "1"]
    argv += ["--backend", "openai", "--backend-option", f"base_url={server.url}"]
    argv += ["--backend-option", f"api_key={key}", "--backend-option", "max_retries=0"]
    argv += ["--backend-option", "concurrency=2"]
    try:
        with pytest.raises(SystemExit):
            main(argv)
    finally:
        server.close()
    out = capsys.readouterr()
    assert any(key in s for s in server.seen), "the build never reached the server"
    # the drafts were accepted (the answers are valid), so they went on into the dataset
    drafts = pq.read_table(work / "03_drafts" / "instructions.parquet").to_pylist()
    assert drafts and any("***" in json.dumps(r, default=repr) for r in drafts)
    assert _scan_tree(work, key) == {}
    logged = out.out + out.err + "\n".join(r.getMessage() for r in caplog.records)
    assert not _leaks(logged.encode(), key)
