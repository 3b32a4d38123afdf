"""Run independent work items on one process, a local process pool, or a Ray cluster.

Results come back in input order whatever the executor, so a stage's output never depends on the
worker count or on which worker finished first. ``fn`` must be a module-level function (picklable).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any, TypeVar

from lcvn_bench.errors import UsageError
from lcvn_bench.optional import require

T = TypeVar("T")
R = TypeVar("R")

EXECUTORS = ("process", "ray")


@dataclass(frozen=True)
class ExecutorConfig:
    kind: str = "process"  # "process" (local pool; 1 worker = in this process) or "ray"
    workers: int = 1  # process pool size; for Ray, the number of tasks in flight
    ray_address: str | None = None  # None: start a local Ray instance; else ray.init(address=...)

    def __post_init__(self) -> None:
        if self.kind not in EXECUTORS:
            raise UsageError(f"unknown executor '{self.kind}'", hint=f"use one of {', '.join(EXECUTORS)}")
        if self.workers < 1:
            raise UsageError(f"--workers must be at least 1 (got {self.workers})")


def map_ordered(fn: Callable[[T], R], items: Sequence[T], config: ExecutorConfig) -> Iterator[R]:
    """Yield ``fn(item)`` for each item, in input order, as soon as each next result is ready."""
    if config.kind == "ray":
        yield from _map_ray(fn, items, config)
    elif config.workers == 1 or len(items) <= 1:
        for item in items:
            yield fn(item)
    else:
        # spawn: workers never inherit a parent's torch/threads state (fork + OpenMP can deadlock).
        with ProcessPoolExecutor(config.workers, mp_context=get_context("spawn")) as pool:
            futures = [pool.submit(fn, item) for item in items]
            for fut in futures:
                yield fut.result()


def _map_ray(fn: Callable[[T], R], items: Sequence[T], config: ExecutorConfig) -> Iterator[R]:
    ray: Any = require("ray", extra="scale", purpose="--executor ray")
    started_here = not ray.is_initialized()
    if started_here:
        if config.ray_address:
            ray.init(address=config.ray_address, log_to_driver=False)
        else:
            ray.init(num_cpus=config.workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(fn)
        refs = [remote.remote(item) for item in items]
        for ref in refs:
            yield ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()
