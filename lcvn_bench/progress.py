"""Progress bars for long stages, drawn with rich on stderr (quiet when stderr is not a terminal
unless forced with LCVN_BENCH_PROGRESS=1)."""

from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")


def enabled() -> bool:
    flag = os.environ.get("LCVN_BENCH_PROGRESS")
    if flag is not None:
        return flag not in ("", "0", "false")
    return sys.stderr.isatty()


def track(items: Iterable[T], *, total: int | None = None, label: str = "working") -> Iterator[T]:
    """Iterate ``items`` while drawing a bar with count, rate and ETA."""
    if not enabled():
        yield from items
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
    ) as bar:
        task = bar.add_task(label, total=total)
        for item in items:
            yield item
            bar.advance(task)
