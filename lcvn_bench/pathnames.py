"""File names are bytes: how one is shown in a line of text, and when one cannot become an id.

A name on disk may be any bytes but ``/`` and NUL. Python decodes an undecodable name with
``surrogateescape`` (``b"\\xff"`` becomes ``"\\udcff"``), which no UTF-8 stream, JSON writer or
Parquet column accepts, and a newline in a name splits a one-line message in two. ``shown`` is
the one conversion of a path to display text; ``id_problem`` says why a recording's name cannot
become a trajectory id or a store file name (the recording is then reported as failed, by name,
and the rest of the run goes on).
"""

from __future__ import annotations

import os
from pathlib import PurePath

#: Bytes of one path component on Linux, macOS and Windows (NAME_MAX).
NAME_MAX = 255
#: Longest recording key: its store file ``<key>.parquet`` and the per-trajectory folders
#: ``<key>_<i>`` later stages write must still fit in ``NAME_MAX``.
MAX_KEY_BYTES = 200


def shown(path: str | bytes | PurePath) -> str:
    """``path`` as one printable line: undecodable bytes as ``\\xff``, control characters escaped."""
    name = os.fspath(path)
    if isinstance(name, bytes):
        raw = name
    else:
        try:
            raw = name.encode("utf-8", "surrogateescape")  # the bytes the name was decoded from
        except UnicodeEncodeError:  # a surrogate no file name produces (e.g. from JSON)
            raw = name.encode("utf-8", "backslashreplace")
    text = raw.decode("utf-8", "backslashreplace")
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in text)


def hashable_text(text: str) -> str:
    """``text`` with undecodable file-name bytes spelled as ``\\xNN`` (unchanged for valid UTF-8),
    so it can be encoded, hashed and stored."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    return text


def id_problem(name: str, *, key: str | None = None) -> str | None:
    """Why ``name`` (a recording's path relative to its root, or a folder name) cannot be an id.

    ``key`` is the store key derived from it, whose length is also bounded.
    """
    try:
        name.encode("utf-8")
    except UnicodeEncodeError:
        return "the name is not valid UTF-8 (ids, reports and Parquet tables are text): rename it"
    if not name.isprintable():
        return "the name holds a control character (e.g. a newline): rename it"
    if key is not None and len(key.encode("utf-8")) > MAX_KEY_BYTES:
        return (
            f"the name gives a {len(key.encode('utf-8'))}-byte recording key; store files and "
            f"trajectory folders need at most {MAX_KEY_BYTES}: rename it shorter"
        )
    return None
