"""The one small interface every drafting backend implements, the registry that picks one by name,
and the JSON parsing / validation / retry logic they all share.

A backend turns a batch of ``BackendRequest`` (prompt + frames + JSON schema + the structured
context the prompt was rendered from) into one ``BackendResult`` per request: the raw text, the
parsed JSON object when it parses and matches the schema, else an error. Backends never raise for
one bad output: a bad item comes back with ``error`` set and its raw text kept, so nothing is dropped.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol, runtime_checkable

from lcvn_bench.errors import ConfigError, UsageError

#: Set to "1" to make the test-only backends selectable (tests and the benchmark script set it).
TEST_BACKENDS_ENV = "LCVN_BENCH_TEST_BACKENDS"


@dataclass(frozen=True)
class BackendRequest:
    item_id: str  # segment id or traj id: also the seed of any randomness
    task: str  # "draft", "segment" or "landmarks"
    prompt: str  # the rendered user prompt (text part)
    schema: dict[str, Any]  # JSON schema the answer must match (sent as structured output where supported)
    frames_jpeg: tuple[bytes, ...] = ()  # frames shown to the model, in order
    frame_indices: tuple[int, ...] = ()  # their indices in the (sub-)trajectory
    rate_hz: float = 4.0  # frame rate of the shown frames (for video inputs)
    context: dict[str, Any] = field(default_factory=dict)  # structured inputs (metadata, landmarks, styles)
    attempt: int = 0  # 0 for the first try; retries raise it (backends may sample differently)


@dataclass(frozen=True)
class BackendResult:
    text: str  # raw model output
    parsed: dict[str, Any] | None = None  # the JSON object when valid, else None
    error: str | None = None  # why it is not valid (None when parsed)
    attempts: int = 1


@runtime_checkable
class Backend(Protocol):
    name: str
    model_id: str

    def generate_json(self, requests: Sequence[BackendRequest]) -> list[BackendResult]:
        """One result per request, in order; a failed item has ``error`` set and its raw text kept."""
        ...


# ---- JSON handling shared by all backends -------------------------------------------------------

_FENCE = re.compile(r"```(?:json)?\s*(.*?)```", re.S)


def extract_json(text: str) -> Any:
    """The JSON value in a model answer: the whole text, a fenced block, or the first {...} span."""
    candidates = [text.strip()]
    candidates += [m.strip() for m in _FENCE.findall(text)]
    first, last = text.find("{"), text.rfind("}")
    if 0 <= first < last:
        candidates.append(text[first : last + 1])
    err: Exception | None = None
    for c in candidates:
        try:
            return json.loads(c)
        except (ValueError, RecursionError) as exc:  # RecursionError: an answer nested 10^5 deep
            err = exc
    raise ValueError(f"no JSON object in the output ({err})")


def validate_json(value: Any, schema: dict[str, Any], path: str = "$") -> list[str]:
    """Problems of ``value`` against the subset of JSON Schema our schemas use."""
    problems: list[str] = []
    kind = schema.get("type")
    types: dict[str, Any] = {
        "object": dict,
        "array": list,
        "string": str,
        "integer": int,
        "number": (int, float),
    }
    if kind in types:
        ok = isinstance(value, types[kind]) and not (
            kind in ("integer", "number") and isinstance(value, bool)
        )
        if not ok:
            return [f"{path}: expected {kind}, got {type(value).__name__}"]
    if "enum" in schema and value not in schema["enum"]:
        problems.append(f"{path}: {value!r} not one of {schema['enum']}")
    if kind == "string" and len(value.strip()) < schema.get("minLength", 0):
        problems.append(f"{path}: empty string")
    if kind == "object":
        props = schema.get("properties", {})
        for key in schema.get("required", []):
            if key not in value:
                problems.append(f"{path}: missing key '{key}'")
        for key, sub in value.items():
            if key in props:
                problems += validate_json(sub, props[key], f"{path}.{key}")
            elif schema.get("additionalProperties") is False:
                problems.append(f"{path}: unexpected key '{key}'")
    if kind == "array" and "items" in schema:
        for i, item in enumerate(value):
            problems += validate_json(item, schema["items"], f"{path}[{i}]")
    return problems


def parse_output(text: str, schema: dict[str, Any], attempts: int = 1) -> BackendResult:
    """Parse and validate one raw answer."""
    try:
        value = extract_json(text)
    except ValueError as exc:
        return BackendResult(text=text, error=f"invalid JSON: {exc}", attempts=attempts)
    problems = validate_json(value, schema)
    if problems:
        return BackendResult(
            text=text, error="schema mismatch: " + "; ".join(problems[:3]), attempts=attempts
        )
    return BackendResult(text=text, parsed=value, attempts=attempts)


def generate_with_retries(
    backend: Backend, requests: Sequence[BackendRequest], *, json_retries: int = 2
) -> list[BackendResult]:
    """Run a batch; items whose output is invalid are asked again up to ``json_retries`` times.

    After the last try an item keeps its last raw output and error (the caller marks it failed).
    """
    results = list(backend.generate_json(requests))
    for attempt in range(1, json_retries + 1):
        todo = [i for i, r in enumerate(results) if r.parsed is None]
        if not todo:
            break
        again = backend.generate_json([replace(requests[i], attempt=attempt) for i in todo])
        for i, r in zip(todo, again, strict=True):
            results[i] = replace(r, attempts=attempt + 1)
    return results


# ---- registry ---------------------------------------------------------------------------------

BackendFactory = Callable[..., Backend]
_REGISTRY: dict[str, tuple[str, bool]] = {}  # name -> ("module:function", test_only)


def register_backend(name: str, target: str, *, test_only: bool = False) -> None:
    """Register a backend factory by import path (imported only when the backend is used)."""
    _REGISTRY[name] = (target, test_only)


register_backend("template", "lcvn_bench.annotate.backends.template:TemplateBackend")
register_backend("qwen", "lcvn_bench.annotate.backends.qwen:QwenBackend")
register_backend("openai", "lcvn_bench.annotate.backends.openai_compat:OpenAIBackend")
register_backend("test-stub", "lcvn_bench.annotate.backends.stub:StubBackend", test_only=True)


def test_backends_enabled() -> bool:
    return os.environ.get(TEST_BACKENDS_ENV, "") not in ("", "0", "false")


def backend_names() -> list[str]:
    """Selectable backend names (test-only ones only when LCVN_BENCH_TEST_BACKENDS=1)."""
    return [n for n, (_t, test_only) in _REGISTRY.items() if not test_only or test_backends_enabled()]


def check_backend(name: str, options: dict[str, Any], *, option: str = "--backend") -> None:
    """Raise (naming ``option``) unless ``name`` is a selectable backend that accepts ``options``:
    what ``make_backend`` would refuse, found before any work is done."""
    factory = _factory(name, option)
    import inspect

    params = inspect.signature(factory).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        unknown = sorted(set(options) - set(params))
        if unknown:
            known = ", ".join(sorted(params)) or "none"
            raise ConfigError(
                f"backend '{name}' ({option}) has no option {', '.join(unknown)}",
                hint=f"its options are: {known}",
            )


def _factory(name: str, option: str = "--backend") -> Any:
    if name not in backend_names():
        raise UsageError(
            f"{option} {name!r}: unknown drafting backend", hint=f"use one of {', '.join(backend_names())}"
        )
    import importlib

    module, func = _REGISTRY[name][0].split(":")
    return getattr(importlib.import_module(module), func)


def make_backend(name: str, **options: Any) -> Backend:
    """Build a backend by registry name with its options (the backend's config fields)."""
    check_backend(name, options)
    backend: Backend = _factory(name)(**options)
    return backend
