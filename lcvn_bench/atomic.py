"""The one way the project writes a file: into a hidden temporary file beside the target, then an
atomic rename, with the mode a plain ``open()`` would give (the umask respected: ``mkstemp`` alone
makes 0600 files, ``mkdtemp`` 0700 folders). Light: standard library only, so any module may use it.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from pathlib import Path


def _umask_mode(kind: int = 0o666) -> int:
    """The mode a plain ``open()`` (``kind`` 0o666) or ``mkdir()`` (0o777) would give a new file or
    folder under the process's umask (``mkstemp`` always makes 0600, ``mkdtemp`` 0700)."""
    mask = os.umask(0)
    os.umask(mask)
    return kind & ~mask


def temp_beside(path: Path) -> Path:
    """A new empty hidden temporary file next to ``path`` (same folder, so ``os.replace`` onto ``path``
    is atomic), with the mode a plain ``open()`` would give ``path``. Every writer of the project
    goes through this (or ``atomic_write_bytes``), so no output is ever left 0600."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, _umask_mode())
    finally:
        os.close(fd)
    return Path(tmp)


def temp_dir_beside(path: Path, suffix: str = ".tmp") -> Path:
    """A new empty hidden folder next to ``path`` with the mode a plain ``mkdir()`` would give it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent))
    os.chmod(tmp, _umask_mode(0o777))
    return tmp


def atomic_write_bytes(path: str | Path, data: bytes | Iterable[bytes]) -> None:
    """Write a file so that a killed process leaves either the old file or the new one, never half.
    ``data``: the bytes, or pieces of them written as they come (a file larger than is worth holding)."""
    path = Path(path)
    tmp = temp_beside(path)
    try:
        with open(tmp, "wb") as f:
            if isinstance(data, (bytes, bytearray, memoryview)):
                f.write(data)
            else:
                f.writelines(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
