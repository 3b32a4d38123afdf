"""Run independent work items on one process, a local process pool, or a Ray cluster.

Results come back in input order whatever the executor, so a stage's output never depends on the
worker count or on which worker finished first. ``fn`` must be a module-level function (picklable).
"""

from __future__ import annotations

import sys
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from contextlib import contextmanager, nullcontext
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


def fork_is_clean() -> bool:
    """Whether a process forked from this one starts as clean as a freshly spawned one.

    Another Python thread may hold a lock (logging, a buffer) that stays held in the child, and
    torch's thread pools and CUDA state do not survive a fork; without either, a fork costs a few
    milliseconds where a spawned process imports everything again (~0.5 CPU-s for the ingest
    pipeline, plus the calling script's main module).
    """
    return threading.active_count() == 1 and "torch" not in sys.modules


@contextmanager
def native_pools_joined() -> Iterator[None]:
    """Hold OpenCV at one thread (restored after) around a fork.

    OpenCV's worker threads do not survive a fork, but its record of them does: a child that then
    sets its thread count (``single_threaded``) waits forever on their condition variable. Going
    to one thread first joins them, so the child starts with no pool to tear down.
    """
    cv2: Any = sys.modules.get("cv2")
    if cv2 is None:
        yield
        return
    before = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


def map_ordered(
    fn: Callable[[T], R], items: Iterable[T], config: ExecutorConfig, *, fork: bool = False
) -> Iterator[R]:
    """Yield ``fn(item)`` for each item, in input order, as soon as each next result is ready.

    ``items`` may be a lazy iterator: it is consumed as results are taken, at most
    ``IN_FLIGHT_PER_WORKER * workers`` items ahead of the consumer. ``fork``: the pool's workers
    are forked from this process when ``fork_is_clean()`` (a caller whose work uses no state a
    fork breaks, e.g. ingest, which runs OpenCV single-threaded), else spawned.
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
    # With fork, Python 3.11's pool starts every worker before its manager thread.
    method = "fork" if fork and fork_is_clean() else "spawn"
    with (
        native_pools_joined() if method == "fork" else nullcontext(),
        ProcessPoolExecutor(config.workers, mp_context=get_context(method)) as pool,
    ):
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
