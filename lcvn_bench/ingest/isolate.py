"""Decode one untrusted recording in a child process with CPU-time and memory limits.

Raw recordings are read by C code on file data (libhdf5 through h5py, lz4 / bz2 chunks of a bag,
libjpeg through OpenCV, numpy). A crash, a runaway loop or an allocation there must cost that one
recording, not the run: ``run_isolated`` runs the work item in a child with ``RLIMIT_CPU`` and
``RLIMIT_AS`` set, forked straight from this process when that is clean (no other Python thread,
no torch loaded: the ``lcvn-bench ingest`` command and its pool workers), else from a forkserver
(no threads, no torch state inherited; the server costs a second import of the pipeline), and
turns a child that dies (a signal, the CPU budget, no result) into one failed-recording line while
the rest of the tree goes on. The pickle decoder has its own, much smaller budgets
(``lcvn_bench.safepickle``); these limits are the backstop for every decoder.

The child answers in JSON, never in pickle: a child that hostile data took over cannot make the
parent run anything by what it sends back.
"""

from __future__ import annotations

import faulthandler
import json
import multiprocessing
import os
import resource
import signal
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any, TypeVar

from lcvn_bench.errors import ConfigError
from lcvn_bench.executor import fork_is_clean, native_pools_joined

T = TypeVar("T")

#: What the forkserver imports once, so each child starts in milliseconds.
PRELOAD = ["lcvn_bench.ingest.pipeline"]


@dataclass(frozen=True)
class DecodeLimits:
    """Per-recording budgets of the child that decodes it (0 = no limit of that kind)."""

    cpu_s: int = 1800  # CPU seconds (RLIMIT_CPU): a real 10-minute bag takes well under a minute
    memory_mb: int = 8192  # address space (RLIMIT_AS), MiB: decoding holds one frame at a time
    wall_s: float = 3600.0  # wall-clock seconds (a child blocked on I/O uses no CPU)

    def __post_init__(self) -> None:
        if self.cpu_s < 0 or self.memory_mb < 0 or self.wall_s < 0:
            raise ConfigError("decode limits must be >= 0 (0 = no limit)")
        if 0 < self.memory_mb < 256:
            raise ConfigError(
                f"--decode-memory-mb {self.memory_mb} is too small (the child alone needs ~200 MiB)"
            )


def _apply_limits(limits: DecodeLimits) -> None:
    if limits.cpu_s:
        # soft limit: SIGXCPU (terminates); hard limit a little later: SIGKILL if it is caught
        resource.setrlimit(resource.RLIMIT_CPU, (limits.cpu_s, limits.cpu_s + 5))
    if limits.memory_mb:
        size = limits.memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (size, size))


@dataclass(frozen=True)
class _Context:
    """What a child must share with the caller (the forkserver started with the first caller's)."""

    cwd: str
    umask: int
    environ: dict[str, str]

    @classmethod
    def here(cls) -> _Context:
        mask = os.umask(0)
        os.umask(mask)
        return cls(os.getcwd(), mask, dict(os.environ))

    def enter(self) -> None:
        os.chdir(self.cwd)
        os.umask(self.umask)
        os.environ.clear()
        os.environ.update(self.environ)


def _child(
    conn: Connection, fn: Callable[[Any], Any], arg: Any, limits: DecodeLimits, context: _Context
) -> None:
    context.enter()
    # a crash is reported by the parent in one line; a forked child would otherwise keep a
    # faulthandler the caller enabled (pytest, python -X faulthandler) and dump its stacks too
    faulthandler.disable()
    _apply_limits(limits)
    try:
        result: list[Any] = ["ok", fn(arg)]
    except MemoryError:
        result = ["error", f"over the {limits.memory_mb} MiB memory budget of one recording (MemoryError)"]
    except BaseException as exc:
        result = ["error", f"{type(exc).__name__}: {exc}"]
    conn.send_bytes(json.dumps(result).encode())
    conn.close()


@dataclass(frozen=True)
class Crashed:
    """Why the child produced no result (one line, without the recording's name)."""

    reason: str


def _death(exitcode: int | None, limits: DecodeLimits) -> str:
    if exitcode is None:
        return f"still running after the {limits.wall_s:g} s wall-clock budget of one recording (stopped)"
    if exitcode < 0:
        sig = -exitcode
        name = signal.Signals(sig).name if sig in signal.valid_signals() else f"signal {sig}"
        if sig == signal.SIGXCPU or (sig == signal.SIGKILL and limits.cpu_s):
            return f"over the {limits.cpu_s} s CPU budget of one recording (killed by {name})"
        return f"the decoder crashed (killed by {name}): the file is damaged or hostile"
    return f"the decoder exited with status {exitcode} without a result"


_CONTEXT: Any = None


def _context() -> Any:
    global _CONTEXT
    if fork_is_clean():  # a direct fork: no second import of the pipeline in a server
        return multiprocessing.get_context("fork")
    if _CONTEXT is None:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        _CONTEXT = ctx
    return _CONTEXT


def run_isolated(fn: Callable[[T], Any], arg: T, limits: DecodeLimits) -> Any:
    """``fn(arg)`` (a JSON value) from a limited child process; ``Crashed`` when the child dies
    without a result.

    ``fn`` must be a module-level function returning JSON data; an exception inside it comes back
    as ``Crashed`` too (``fn`` is expected to turn the errors it knows into results itself).
    """
    ctx = _context()
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_child, args=(send, fn, arg, limits, _Context.here()), daemon=True)
    with native_pools_joined() if ctx.get_start_method() == "fork" else nullcontext():
        proc.start()
    send.close()
    try:
        if recv.poll(limits.wall_s or None):
            try:
                status, value = json.loads(recv.recv_bytes())
            except (EOFError, OSError, ValueError):  # the child died before it could answer
                proc.join()
                return Crashed(_death(proc.exitcode, limits))
            proc.join()
            return value if status == "ok" else Crashed(value)
        proc.kill()
        proc.join()
        return Crashed(_death(None, limits))
    finally:
        recv.close()
        if proc.is_alive():
            proc.kill()
            proc.join()
