"""Progress of long stages: a bar on a terminal, plain lines in a log.

- ``LCVN_BENCH_PROGRESS`` unset: a rich bar on stderr when stderr is a terminal, nothing otherwise;
- ``LCVN_BENCH_PROGRESS=1``: also without a terminal, as plain lines on stderr (one every
  ``LINE_SECONDS``, and the last), since a bar written into a file keeps only its final state;
- ``LCVN_BENCH_PROGRESS=0`` (and ``--quiet``): nothing.

Training is a command whose progress is its output: ``step_log`` prints one plain line per logged
step on stdout whenever stdout is not a terminal (``train ... > log``), beside the bar on a terminal.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator, Sequence
from typing import Any, TextIO, TypeVar

T = TypeVar("T")

#: Seconds between two plain lines of ``track`` (a log stays readable, a long stage still shows life).
LINE_SECONDS = 30.0


def _flag() -> str | None:
    flag = os.environ.get("LCVN_BENCH_PROGRESS")
    return None if flag is None else flag.strip().lower()


def _off() -> bool:
    return _flag() in ("", "0", "false", "no", "off")


def enabled() -> bool:
    """True when a bar is drawn: stderr is a terminal (or the bar is forced), and progress is not off."""
    if _off():
        return False
    return _flag() is not None or sys.stderr.isatty()


def duration(seconds: float) -> str:
    """``4m05s``-style, for ETAs and elapsed times in plain lines."""
    s = max(0, round(seconds))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}h{m:02d}m" if h else f"{m}m{sec:02d}s" if m else f"{sec}s"


class Reporter:
    """Counts done units of ``total``: advances a bar on a terminal and/or prints plain lines.

    ``line_to`` is the stream for plain lines (None: none); ``every`` prints a line each time the
    count crosses a multiple of it, ``seconds`` at most one per that many seconds (both: either).
    Fields given to ``update`` (e.g. ``loss=0.31``) appear in the bar and the lines.
    """

    def __init__(
        self,
        total: int | None,
        *,
        label: str,
        unit: str = "",
        start: int = 0,
        bar: bool | None = None,
        line_to: TextIO | None = None,
        every: int = 0,
        seconds: float = 0.0,
    ) -> None:
        self.total, self.label, self.unit = total, label, unit
        self.start = self.done = start
        self.every, self.seconds, self.line_to = every, seconds, line_to
        self.t0 = self._last_line = time.perf_counter()
        self.fields: dict[str, Any] = {}
        self._bar: Any = None
        if enabled() if bar is None else bar:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn("[bold]{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                TextColumn("{task.fields[info]}"),
                console=Console(stderr=True),
            )
            self._bar.start()
            self._task = self._bar.add_task(label, total=total, completed=start, info="")

    def rate(self) -> float:
        """Units per second over this reporter's life (not counting ``start``)."""
        dt = time.perf_counter() - self.t0
        return (self.done - self.start) / dt if dt > 0 else 0.0

    def _fields(self) -> list[str]:
        return [f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in self.fields.items()]

    def line(self) -> str:
        """The plain line for the current count, e.g. ``training: step 120/1500 (8%) | loss 0.3121 |
        5.3 steps/s | ETA 4m20s``."""
        count = f"{self.unit + ' ' if self.unit else ''}{self.done}"
        if self.total:
            count += f"/{self.total} ({100 * self.done / self.total:.0f}%)"
        r = self.rate()
        parts = [f"{self.label}: {count}", *self._fields(), f"{r:.3g} {self.unit or 'it'}s/s"]
        if self.total and self.done < self.total and r > 0:
            parts.append(f"ETA {duration((self.total - self.done) / r)}")
        elif self.total and self.done >= self.total:
            parts.append(f"done in {duration(time.perf_counter() - self.t0)}")
        return " | ".join(parts)

    def update(self, done: int, **fields: Any) -> None:
        """Set the count to ``done`` (with the latest ``fields``)."""
        before, self.done = self.done, done
        self.fields.update(fields)
        if self._bar is not None:
            self._bar.update(self._task, completed=done, info="  ".join(self._fields()))
        if self.line_to is None:
            return
        now = time.perf_counter()
        crossed = self.every > 0 and done // self.every > before // self.every
        timed = self.seconds > 0 and now - self._last_line >= self.seconds
        last = self.total is not None and done >= self.total > before
        if crossed or timed or last:
            self._last_line = now
            print(self.line(), file=self.line_to, flush=True)

    def advance(self, n: int = 1, **fields: Any) -> None:
        self.update(self.done + n, **fields)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __enter__(self) -> Reporter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def reporter(total: int | None, *, label: str, unit: str = "") -> Reporter:
    """The reporter of a stage: a bar on a terminal; plain lines on stderr when forced without one."""
    forced_lines = not _off() and _flag() is not None and not sys.stderr.isatty()
    return Reporter(
        total,
        label=label,
        unit=unit,
        bar=False if forced_lines else None,
        line_to=sys.stderr if forced_lines else None,
        seconds=LINE_SECONDS,
    )


def track(items: Iterable[T], *, total: int | None = None, label: str = "working") -> Iterator[T]:
    """Iterate ``items`` while reporting progress (count, rate and ETA)."""
    if _off() or (not enabled() and _flag() is None):
        yield from items
        return
    with reporter(total, label=label) as rep:
        for item in items:
            yield item
            rep.advance()


def track_chunks(items: Sequence[T], size: int, *, label: str, unit: str = "") -> Iterator[Sequence[T]]:
    """``items`` in chunks of ``size``, counting progress per item (not per chunk)."""
    size = max(1, size)
    with reporter(len(items), label=label, unit=unit) as rep:
        for lo in range(0, len(items), size):
            chunk = items[lo : lo + size]
            yield chunk
            rep.advance(len(chunk))


def step_log(total: int, *, start: int, every: int, label: str = "training") -> Reporter:
    """Training progress: the bar on a terminal, and one line every ``every`` steps on stdout when
    stdout is not a terminal (a batch job's log); nothing with ``LCVN_BENCH_PROGRESS=0``."""
    lines = not _off() and not sys.stdout.isatty()
    return Reporter(
        total, label=label, unit="step", start=start, line_to=sys.stdout if lines else None, every=every
    )
