"""Backend for any OpenAI-compatible chat-completions server (vLLM, SGLang, llama.cpp server, ...).

Frames go as base64 JPEG data URLs (multi-image); the answer is constrained with
``response_format = json_schema`` (vLLM's structured output). Requests of a batch run concurrently
on a thread pool; 429 / 5xx / timeouts are retried with exponential backoff (honouring
Retry-After); other 4xx fail the item. The API key is sent in the header only: everything the server
sends back (answers, error bodies, connection errors) passes ``redact`` with the key before it becomes
a result or an error, so a server that echoes the request headers cannot put the key into a table,
a report or a log; the parsed answer is redacted again after it is decoded (escapes, fragments:
see ``lcvn_bench.redact``). Standard library HTTP only (no extra dependency).
"""

from __future__ import annotations

import base64
import json
import os
import socket
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

from lcvn_bench.annotate.backends.base import BackendRequest, BackendResult, parse_output
from lcvn_bench.errors import ConfigError, EnvironmentProblem
from lcvn_bench.redact import redact, redact_value

BASE_URL_ENV = "LCVN_BENCH_OPENAI_BASE_URL"
API_KEY_ENV = "OPENAI_API_KEY"
#: The key local servers accept when none is set (vLLM's convention); not a secret.
PLACEHOLDER_KEY = "EMPTY"
#: How much of an error body is kept (after redaction: a cut never leaves half a key behind).
ERROR_BODY_CHARS = 300
DEFAULT_MODEL = "Qwen/Qwen2.5-VL-7B-Instruct"
RETRY_STATUS = frozenset({408, 409, 429, 500, 502, 503, 504})


class _Retryable(Exception):
    def __init__(self, message: str, retry_after_s: float | None = None) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s


class _Unreachable(Exception):
    pass


@dataclass
class OpenAIBackend:
    """Chat completions with images and a JSON-schema response format."""

    base_url: str | None = None  # default: $LCVN_BENCH_OPENAI_BASE_URL or http://127.0.0.1:8000/v1
    model: str = DEFAULT_MODEL  # the served model name
    api_key: str | None = field(default=None, repr=False)  # default: $OPENAI_API_KEY
    concurrency: int = 4  # requests in flight
    timeout_s: float = 120.0
    max_retries: int = 4  # per request, for 429 / 5xx / timeouts / connection errors
    backoff_s: float = 1.0  # first wait; doubles each retry, capped at 30 s
    max_tokens: int = 768
    temperature: float = 0.0
    retry_temperature: float = 0.7  # after an invalid answer, sample instead of repeating it
    structured_output: bool = True  # send response_format json_schema
    name: str = "openai"

    def __post_init__(self) -> None:
        self.base_url = (self.base_url or os.environ.get(BASE_URL_ENV) or "http://127.0.0.1:8000/v1").rstrip(
            "/"
        )
        if not self.base_url.startswith(("http://", "https://")):
            raise ConfigError(f"--base-url {self.base_url!r} must start with http:// or https://")
        if self.api_key is None:
            self.api_key = os.environ.get(API_KEY_ENV, "EMPTY")
        if self.concurrency < 1 or self.max_retries < 0:
            raise ConfigError("openai: concurrency must be >= 1 and max_retries >= 0")
        self.model_id = self.model

    def _redact(self, text: str) -> str:
        key = self.api_key if self.api_key != PLACEHOLDER_KEY else None
        return redact(text, key)

    def _payload(self, req: BackendRequest) -> dict[str, Any]:
        content: list[dict[str, Any]] = [
            {
                "type": "image_url",
                "image_url": {"url": "data:image/jpeg;base64," + base64.b64encode(f).decode()},
            }
            for f in req.frames_jpeg
        ]
        content.append({"type": "text", "text": req.prompt})
        body: dict[str, Any] = {
            "model": self.model,
            "messages": [{"role": "user", "content": content}],
            "max_tokens": self.max_tokens,
            "temperature": self.temperature if req.attempt == 0 else self.retry_temperature,
        }
        if self.structured_output:
            body["response_format"] = {
                "type": "json_schema",
                "json_schema": {"name": f"lcvn_{req.task}", "schema": req.schema, "strict": True},
            }
        return body

    def _post(self, body: dict[str, Any]) -> dict[str, Any]:
        data = json.dumps(body).encode()
        http_req = urllib.request.Request(
            f"{self.base_url}/chat/completions",
            data=data,
            headers={"Content-Type": "application/json", "Authorization": f"Bearer {self.api_key}"},
            method="POST",
        )
        try:
            with urllib.request.urlopen(http_req, timeout=self.timeout_s) as resp:
                return dict(json.loads(resp.read()))
        except urllib.error.HTTPError as exc:
            # redact the whole body first, then cut it: a cut could leave a prefix of the key
            detail = self._redact(exc.read(1 << 16).decode("utf-8", "replace"))[:ERROR_BODY_CHARS]
            if exc.code in RETRY_STATUS:
                after = exc.headers.get("Retry-After") if exc.headers else None
                raise _Retryable(
                    f"HTTP {exc.code}: {detail}", float(after) if after and after.isdigit() else None
                ) from exc
            raise ValueError(f"HTTP {exc.code}: {detail}") from exc
        except TimeoutError as exc:
            raise _Retryable(f"timed out after {self.timeout_s:g} s") from exc
        except urllib.error.URLError as exc:
            if isinstance(exc.reason, (TimeoutError, socket.timeout)):
                raise _Retryable(f"timed out after {self.timeout_s:g} s") from exc
            raise _Unreachable(str(exc.reason)) from exc
        except (ConnectionError, json.JSONDecodeError) as exc:
            raise _Retryable(f"bad response: {exc}") from exc

    def _one(self, req: BackendRequest) -> BackendResult:
        body = self._payload(req)
        last = ""
        for k in range(self.max_retries + 1):
            try:
                out = self._post(body)
                text = self._redact(str(out["choices"][0]["message"]["content"] or ""))
                return parse_output(text, req.schema)
            except _Retryable as exc:
                last = self._redact(str(exc))
                wait = exc.retry_after_s if exc.retry_after_s is not None else self.backoff_s * 2**k
            except _Unreachable as exc:
                last = self._redact(f"unreachable: {exc}")
                wait = self.backoff_s * 2**k
            except (ValueError, KeyError, IndexError, TypeError) as exc:
                return BackendResult(text="", error=self._redact(f"request failed: {exc}"))
            if k < self.max_retries:
                time.sleep(min(30.0, wait))
        if last.startswith("unreachable"):
            raise EnvironmentProblem(
                f"cannot reach the OpenAI-compatible server at {self.base_url} ({last})",
                hint=f"start it (e.g. `vllm serve {self.model}`) or pass --base-url",
            )
        return BackendResult(text="", error=f"gave up after {self.max_retries + 1} tries: {last}")

    def _result(self, req: BackendRequest) -> BackendResult:
        """The backend-result boundary: nothing leaves with the key in it. It comes after the last
        decoding step (``parse_output`` turns ``\\uXXXX`` escapes of the answer into characters), so
        ``parsed`` is redacted as decoded, not only the raw text before it."""
        r = self._one(req)
        key = self.api_key if self.api_key != PLACEHOLDER_KEY else None
        return replace(
            r,
            text=self._redact(r.text),
            parsed=redact_value(r.parsed, key) if r.parsed is not None else None,
            error=self._redact(r.error) if r.error else r.error,
        )

    def generate_json(self, requests: Sequence[BackendRequest]) -> list[BackendResult]:
        if len(requests) <= 1 or self.concurrency == 1:
            return [self._result(r) for r in requests]
        with ThreadPoolExecutor(min(self.concurrency, len(requests))) as pool:
            return list(pool.map(self._result, requests))
