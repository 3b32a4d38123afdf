"""Run independent work items on one process, a local process pool, or a Ray cluster.

Results come back in input order whatever the executor, so a stage's output never depends on the
worker count or on which worker finished first. ``fn`` must be a module-level function (picklable).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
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


#: Items in flight per worker: enough to keep every worker busy, few enough that a lazily produced
#: stream of items (frames of a whole store) is never held in memory at once.
IN_FLIGHT_PER_WORKER = 4


def map_ordered(fn: Callable[[T], R], items: Iterable[T], config: ExecutorConfig) -> Iterator[R]:
    """Yield ``fn(item)`` for each item, in input order, as soon as each next result is ready.

    ``items`` may be a lazy iterator: it is consumed as results are taken, at most
    ``IN_FLIGHT_PER_WORKER * workers`` items ahead of the consumer.
    """
    if config.kind == "ray":
        yield from _map_ray(fn, items, config)
        return
    it = iter(items)
    first = next(it, _END)
    if first is _END:
        return
    second = next(it, _END)
    if config.workers == 1 or second is _END:
        yield fn(first)
        if second is not _END:
            yield fn(second)
        for item in it:
            yield fn(item)
        return
    # spawn: workers never inherit a parent's torch/threads state (fork + OpenMP can deadlock).
    with ProcessPoolExecutor(config.workers, mp_context=get_context("spawn")) as pool:
        window: deque[Future[R]] = deque(pool.submit(fn, x) for x in (first, second))
        limit = IN_FLIGHT_PER_WORKER * config.workers
        for item in it:
            window.append(pool.submit(fn, item))
            while len(window) >= limit:
                yield window.popleft().result()
        while window:
            yield window.popleft().result()


_END: Any = object()


def _map_ray(fn: Callable[[T], R], items: Iterable[T], config: ExecutorConfig) -> Iterator[R]:
    ray: Any = require("ray", extra="scale", purpose="--executor ray")
    started_here = not ray.is_initialized()
    if started_here:
        if config.ray_address:
            ray.init(address=config.ray_address, log_to_driver=False)
        else:
            ray.init(num_cpus=config.workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(fn)
        window: deque[Any] = deque()
        for item in items:
            window.append(remote.remote(item))
            while len(window) >= IN_FLIGHT_PER_WORKER * config.workers:
                yield ray.get(window.popleft())
        while window:
            yield ray.get(window.popleft())
    finally:
        if started_here:
            ray.shutdown()
