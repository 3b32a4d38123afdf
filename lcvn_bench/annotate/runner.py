"""Run batches of backend requests on the configured executor, one backend instance per process.

The backend is built once per worker process (a local Qwen model loads once, not per batch) from
its registry name and options; batches go through ``lcvn_bench.executor.map_ordered`` so results
come back in input order for any worker count or executor kind.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any

from lcvn_bench.annotate.backends.base import (
    Backend,
    BackendRequest,
    BackendResult,
    generate_with_retries,
    make_backend,
)
from lcvn_bench.executor import ExecutorConfig, map_ordered
from lcvn_bench.hashing import canonical_json

_CACHE: dict[str, Backend] = {}


def cached_backend(name: str, options: dict[str, Any]) -> Backend:
    key = canonical_json([name, {k: str(v) for k, v in options.items()}])
    if key not in _CACHE:
        _CACHE[key] = make_backend(name, **options)
    return _CACHE[key]


def _run_batch(job: tuple[str, dict[str, Any], int, list[BackendRequest]]) -> list[BackendResult]:
    name, options, json_retries, batch = job
    return generate_with_retries(cached_backend(name, options), batch, json_retries=json_retries)


def run_batches(
    backend: str,
    options: dict[str, Any],
    batches: Iterable[list[BackendRequest]],
    *,
    json_retries: int,
    executor: ExecutorConfig,
) -> Iterator[list[BackendResult]]:
    """Yield the results of each batch, in order; ``batches`` may be lazy (consumed as workers free up)."""
    jobs = ((backend, dict(options), json_retries, b) for b in batches)
    yield from map_ordered(_run_batch, jobs, executor)


def backend_identity(backend: str, options: dict[str, Any]) -> tuple[str, str]:
    """(name, model_id) of a backend without generating anything (built in this process, cached)."""
    b = cached_backend(backend, options)
    return b.name, b.model_id
