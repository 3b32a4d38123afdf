"""Reading a predictions file line by line, in bounded memory, with its SHA-256.

The file is read in fixed-size chunks; memory holds one chunk plus one line of at most the
protocol's line limit, whatever the file's size. A line over the limit is skipped to its end without
being kept, and a run of empty lines is measured at C speed (a file of a billion newlines is one
event per chunk, not a billion Python objects).
"""

from __future__ import annotations

import hashlib
import re
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from lcvn_bench.errors import Problem, ValidationFailed

CHUNK_BYTES = 1 << 20
_NEWLINES = re.compile(rb"\n+")


@dataclass(frozen=True)
class Line:
    """One event of the reader: a line (``raw``), a too-long line (``too_long`` bytes) or a run of
    ``blank_run`` empty lines starting at line ``no``."""

    no: int
    raw: bytes = b""
    too_long: int = 0
    blank_run: int = 0


class LineReader:
    """Iterate the lines of ``path``; ``sha256`` and ``n_bytes`` are complete once iteration ends."""

    def __init__(self, path: Path, max_line: int, chunk: int = CHUNK_BYTES) -> None:
        self.path = path
        self.max_line = max_line
        self.chunk = chunk
        self._hash = hashlib.sha256()
        self.n_bytes = 0

    @property
    def sha256(self) -> str:
        return self._hash.hexdigest()

    def _read(self, f: BinaryIO) -> bytes:
        try:
            b = f.read(self.chunk)
        except OSError as exc:  # e.g. an I/O error or a file truncated under us
            raise ValidationFailed(
                str(self.path),
                [
                    Problem(
                        "E_FILE_UNREADABLE", f"cannot read the file ({exc.strerror or exc}); check the disk"
                    )
                ],
            ) from None
        self._hash.update(b)
        self.n_bytes += len(b)
        return b

    def _line(self, no: int, raw: bytes) -> Line:
        return Line(no=no, too_long=len(raw)) if len(raw) > self.max_line else Line(no=no, raw=raw)

    def lines(self, f: BinaryIO) -> Iterator[Line]:
        """The lines of ``f`` (the final newline ends the last line; it is not an empty line)."""
        no = 0
        buf, pos = b"", 0
        skipping = -1  # >= 0: inside a line over the limit, this many of its bytes already dropped
        eof = False
        while True:
            nl = buf.find(b"\n", pos)
            if nl < 0:
                rest = len(buf) - pos
                if eof:
                    if skipping >= 0:
                        yield Line(no=no + 1, too_long=skipping + rest)
                    elif rest:
                        yield self._line(no + 1, buf[pos:])
                    return
                if skipping >= 0:
                    skipping += rest
                    buf, pos = b"", 0
                elif rest > self.max_line:
                    skipping = rest
                    buf, pos = b"", 0
                more = self._read(f)
                if more:
                    buf, pos = buf[pos:] + more, 0
                else:
                    eof = True
                continue
            if skipping >= 0:
                no += 1
                yield Line(no=no, too_long=skipping + nl - pos)
                skipping = -1
                pos = nl + 1
            elif nl == pos:  # empty lines: measure the whole run at once
                m = _NEWLINES.match(buf, pos)
                assert m is not None
                yield Line(no=no + 1, blank_run=m.end() - pos)
                no += m.end() - pos
                pos = m.end()
            else:
                no += 1
                yield self._line(no, buf[pos:nl])
                pos = nl + 1


def open_checked(path: Path, max_bytes: int) -> BinaryIO:
    """Open a predictions file for reading, after the checks that need no content."""
    src = str(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        raise ValidationFailed(
            src, [Problem("E_FILE_MISSING", "file does not exist; check the path")]
        ) from None
    except (OSError, ValueError) as exc:
        raise ValidationFailed(
            src, [Problem("E_FILE_UNREADABLE", f"cannot stat the file ({getattr(exc, 'strerror', exc)})")]
        ) from None
    if not stat.S_ISREG(st.st_mode):
        raise ValidationFailed(
            src, [Problem("E_FILE_UNREADABLE", "not a regular file; pass the predictions.jsonl file")]
        )
    if st.st_size > max_bytes:
        raise ValidationFailed(
            src,
            [
                Problem(
                    "E_FILE_TOO_LARGE",
                    f"file is {st.st_size} bytes, the limit is {max_bytes}; keep frames in PNG files",
                )
            ],
        )
    if st.st_size == 0:
        raise ValidationFailed(src, [Problem("E_FILE_EMPTY", "file is empty; line 1 must be the header")])
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed by the caller
    except OSError as exc:
        raise ValidationFailed(
            src, [Problem("E_FILE_UNREADABLE", f"cannot read the file ({exc.strerror}); check permissions")]
        ) from None
    if f.read(3) == b"\xef\xbb\xbf":
        f.close()
        raise ValidationFailed(
            src,
            [
                Problem(
                    "E_FILE_BOM",
                    "file starts with a UTF-8 byte order mark; save it as UTF-8 without BOM",
                    line=1,
                )
            ],
        )
    f.seek(0)
    return f


__all__ = ["Line", "LineReader", "open_checked"]
