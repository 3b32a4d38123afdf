"""ROS1 ``.bag`` and ROS2 ``.db3`` / ``.mcap`` access through rosbags.

ROS1 bags are read with ``rosbags.rosbag1.Reader`` and a type store built from the needed
connections' own definitions (what ``AnyReader`` does for ROS1, minus importing the ROS2 side and
parsing every distractor's definition); ROS2 bags through ``rosbags.highlevel.AnyReader``. Only the
connections a reader needs are read and only sampled messages are deserialised; a ROS1 bag hands
out index entries (``index``) and reads a message's bytes only when asked (``raw``). Topic names are
compared without their leading slash (real bags have both spellings). If a ROS2 bag's type
definitions as a whole cannot be loaded (a custom message type whose definition does not parse or
whose hash does not match), the bag is re-opened with the plain rosbag2 reader and a type store
built from the needed connections only, so an unknown distractor type never stops a recording.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import Any

from lcvn_bench.errors import SourceError

BAG_SUFFIXES = (".bag", ".db3", ".mcap")


def norm_topic(topic: str) -> str:
    return "/" + topic.strip().lstrip("/")


def is_ros2_dir(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


def is_bag_path(path: Path) -> bool:
    return (path.is_file() and path.suffix in BAG_SUFFIXES) or is_ros2_dir(path)


def bag_error(path: Path, exc: BaseException) -> SourceError:
    text = " ".join(str(a) for a in exc.args) or type(exc).__name__
    low = text.lower()
    if "not indexed" in low or "reindex" in low:
        return SourceError(
            f"{path}: unindexed bag (recording was not closed cleanly)",
            hint="run `rosbag reindex` on it, or `rosbags-convert` it, then ingest again",
        )
    if any(w in low for w in ("truncat", "not enough bytes", "damaged", "unexpected end", "eof")):
        return SourceError(f"{path}: truncated or damaged bag ({text})", hint="re-download or reindex it")
    return SourceError(
        f"{path}: not a readable bag ({text})",
        hint="re-copy it; a recording cut off mid-write needs `rosbag reindex` or a re-record",
    )


class _Bag:
    """What both bag readers share: the small interface the source readers use around ``reader``."""

    reader: Any

    def __exit__(self, *exc: object) -> None:
        self.reader.close()

    @property
    def connections(self) -> list[Any]:
        return list(self.reader.connections)

    @property
    def start_time(self) -> int:
        return int(self.reader.start_time)

    def messages(self, connections: Sequence[Any]) -> Iterator[tuple[Any, int, bytes]]:
        yield from self.reader.messages(connections=list(connections))

    #: Whether ``index`` hands out handles that ``raw`` reads later without holding message data.
    indexed = False

    def index(self, connections: Sequence[Any]) -> Iterator[tuple[Any, int, Any]]:
        """(connection, record time, handle) of every message of ``connections``, in the order of
        ``messages``; ``raw(handle)`` is the message's bytes. Without an index the handle *is* the
        bytes (read now); a ROS1 bag's handle is its index entry (nothing read until ``raw``)."""
        yield from self.messages(connections)

    def raw(self, handle: Any) -> bytes:
        return handle

    def read_ordinals(
        self, connections: Sequence[Any], handles: dict[int, Any]
    ) -> Iterator[tuple[int, bytes]]:
        """(ordinal, bytes) of the wanted messages of ``connections`` (ordinal: position in
        ``index(connections)``), in ordinal order: by handle when indexed, else one more pass."""
        wanted = sorted(handles)
        if not wanted:
            return
        if self.indexed:
            for o in wanted:
                yield o, self.raw(handles[o])
            return
        todo = iter(wanted)
        nxt = next(todo)
        for o, (_, _, data) in enumerate(self.messages(connections)):
            if o == nxt:
                yield o, data
                nxt = next(todo, -1)
                if nxt < 0:
                    return

    def deserialize(self, raw: bytes, msgtype: str) -> Any:
        """One message (the only place messages are decoded: tests count calls here)."""
        return self._decode(raw, msgtype)

    def _decode(self, raw: bytes, msgtype: str) -> Any:  # pragma: no cover - every subclass has one
        raise NotImplementedError


class _NeededTypesBag(_Bag):
    """Plain rosbag1/rosbag2 reader with a type store limited to the needed connections.

    The first choice for ROS1 ``.bag`` files (it imports and parses less than ``AnyReader``: only the
    needed connections' definitions), and the fallback for any bag whose type definitions as a
    whole do not load.
    """

    def __init__(self, path: Path) -> None:
        self.is2 = path.suffix != ".bag"
        if self.is2:
            from rosbags.rosbag2 import Reader

            self.reader: Any = Reader(path)
        else:
            from rosbags.rosbag1 import Reader as Reader1

            self.reader = Reader1(path)
        self.typestore: Any = None
        self._registered: set[str] = set()

    def __enter__(self) -> _NeededTypesBag:
        self.reader.open()
        # ROS1: messages are read from the bag's index entries, one at a time and only when asked
        # (rosbags' Reader internals: indexes, chunks, bio; pinned in requirements.lock). Without
        # them (another rosbags) every message is read in one pass as before.
        self.indexed = not self.is2 and all(hasattr(self.reader, a) for a in ("indexes", "chunks", "bio"))
        self._chunk: tuple[int, bytes] = (-1, b"")
        return self

    def index(self, connections: Sequence[Any]) -> Iterator[tuple[Any, int, Any]]:
        if not self.indexed:
            yield from self.messages(connections)
            return
        import heapq

        # the order of rosbags' Reader.messages: by time, ties in the order of ``connections``
        lists = [[(e, c) for e in self.reader.indexes[c.id]] for c in connections]
        for entry, conn in heapq.merge(*lists, key=lambda ec: ec[0].time):
            yield conn, entry.time, (entry, conn)

    def raw(self, handle: Any) -> bytes:
        if not self.indexed:
            return handle
        entry, conn = handle
        return _ros1_message(self.reader, entry, conn, self)

    def prepare(self, needed: Sequence[Any]) -> None:
        from rosbags.interfaces import MessageDefinitionFormat
        from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

        if self.typestore is None:
            # ROS1 connections carry their full definitions (as AnyReader, start from an empty store);
            # ROS2 ones may not, so the standard Humble types fill in
            self.typestore = get_typestore(Stores.ROS2_HUMBLE if self.is2 else Stores.EMPTY)
        typs: dict[str, Any] = {}
        for conn in needed:
            if conn.msgtype in self._registered:
                continue
            self._registered.add(conn.msgtype)
            if conn.msgdef.format == MessageDefinitionFormat.MSG and conn.msgdef.data:
                typs.update(get_types_from_msg(conn.msgdef.data, conn.msgtype))
            elif conn.msgdef.format == MessageDefinitionFormat.IDL and conn.msgdef.data:
                typs.update(get_types_from_idl(conn.msgdef.data))
        if typs:
            self.typestore.register(typs)

    def _decode(self, raw: bytes, msgtype: str) -> Any:
        if self.is2:
            return self.typestore.deserialize_cdr(raw, msgtype)
        return self.typestore.deserialize_ros1(raw, msgtype)


def _ros1_message(reader: Any, entry: Any, conn: Any, cache: Any) -> bytes:
    """The bytes of one ROS1 message from its index entry (what rosbags' ``Reader.messages`` does
    for each entry): straight from the file in an uncompressed chunk, else from the chunk
    decompressed once (``cache._chunk`` holds the last one: entries come in time order)."""
    from rosbags.rosbag1.reader import Header, ReaderError, RecordType, decompressors, read_bytes

    chunk = reader.chunks.get(entry.chunk_pos)
    if chunk is None:
        raise ReaderError(f"index entry points at no chunk ({entry.chunk_pos})")
    if chunk.decompressor is decompressors["none"]:
        reader.bio.seek(chunk.datapos + entry.offset)
        src: Any = _Bounded(reader.bio, chunk.datasize - entry.offset)
    else:
        if cache._chunk[0] != entry.chunk_pos:
            reader.bio.seek(chunk.datapos)
            cache._chunk = (entry.chunk_pos, chunk.decompressor(reader.bio.read(chunk.datasize)))
        import io

        src = io.BytesIO(cache._chunk[1])
        src.seek(entry.offset)
    while True:
        header = Header.read(src)
        op = header.get_uint8("op")
        if op != RecordType.CONNECTION:
            break
        src.seek(_uint32(src), 1)
    if op != RecordType.MSGDATA or header.get_uint32("conn") != conn.id:
        raise ReaderError("Expected to find message data.")
    return read_bytes(src, _uint32(src))


def _uint32(src: Any) -> int:
    from rosbags.rosbag1.reader import read_uint32

    return int(read_uint32(src))


class _Bounded:
    """A file read no further than ``left`` bytes on: a damaged length in an uncompressed chunk
    reads to the chunk's end and fails there, never into the rest of the bag or past memory."""

    def __init__(self, f: Any, left: int) -> None:
        self.f, self.left = f, max(int(left), 0)

    def read(self, n: int) -> bytes:
        n = min(int(n), self.left)
        data = self.f.read(n)
        self.left -= len(data)
        return data

    def seek(self, n: int, whence: int = 0) -> None:
        assert whence == 1  # only relative skips of connection records
        n = min(int(n), self.left)
        self.f.seek(n, 1)
        self.left -= n


class _AnyBag(_Bag):
    """``AnyReader`` behind the small interface the readers use."""

    def __init__(self, path: Path) -> None:
        from rosbags.highlevel import AnyReader

        self.path = path
        self.reader = AnyReader([path])

    def __enter__(self) -> _AnyBag:
        from rosbags.highlevel import AnyReader, AnyReaderError

        try:
            self.reader.open()
        except AnyReaderError as exc:
            if "no type definitions" not in " ".join(map(str, exc.args)).lower():
                raise
            # a ROS2 bag recorded without definitions: use the standard store (built only then: it is slow)
            from rosbags.typesys import Stores, get_typestore

            self.reader = AnyReader([self.path], default_typestore=get_typestore(Stores.LATEST))
            self.reader.open()
        return self

    def prepare(self, needed: Sequence[Any]) -> None:
        pass

    def _decode(self, raw: bytes, msgtype: str) -> Any:
        return self.reader.deserialize(raw, msgtype)


@contextmanager
def open_bag(path: Path) -> Iterator[Any]:
    """Open a bag; errors become one ``SourceError`` naming the file and the fix."""
    path = Path(path)
    bag = _open_ros1(path) if path.is_file() and path.suffix == ".bag" else _open_ros2(path)
    try:
        yield bag
    finally:
        with suppress(Exception):  # closing a half-read damaged bag must not mask the real error
            bag.__exit__(None, None, None)


def _open_ros1(path: Path) -> Any:
    """The plain ROS1 reader with only the needed types (imports neither AnyReader nor rosbag2)."""
    from rosbags.rosbag1 import ReaderError
    from rosbags.typesys import TypesysError

    try:
        return _NeededTypesBag(path).__enter__()
    except (ReaderError, TypesysError, OSError, ValueError, KeyError) as exc:
        raise bag_error(path, exc) from None


def _open_ros2(path: Path) -> Any:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.typesys import TypesysError

    try:
        return _AnyBag(path).__enter__()
    except AnyReaderError as exc:
        text = " ".join(map(str, exc.args)).lower()
        if not any(w in text for w in ("hash mismatch", "type", "parse", "definition")):
            raise bag_error(path, exc) from None
        try:  # a custom type's definition broke the whole-bag type store: read only what we need
            return _NeededTypesBag(path).__enter__()
        except (Reader1Error, Reader2Error, TypesysError, OSError, ValueError) as exc2:
            raise bag_error(path, exc2) from None
    except (Reader1Error, Reader2Error, TypesysError, OSError, ValueError, KeyError) as exc:
        raise bag_error(path, exc) from None


def topic_table(bag: Any) -> dict[str, tuple[str, int]]:
    """Normalised topic -> (message type, message count), over all connections."""
    out: dict[str, tuple[str, int]] = {}
    for c in bag.connections:
        name = norm_topic(c.topic)
        typ, n = out.get(name, (c.msgtype, 0))
        out[name] = (typ, n + int(c.msgcount))
    return out


def pick_topic(bag: Any, candidates: Sequence[str]) -> tuple[str, list[Any]] | None:
    """First candidate topic that has messages (reference rule), with its connections."""
    for cand in candidates:
        conns = [c for c in bag.connections if norm_topic(c.topic) == norm_topic(cand)]
        if sum(int(c.msgcount) for c in conns) > 0:
            return norm_topic(cand), conns
    return None
