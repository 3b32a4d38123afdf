"""Restricted pickle loading and numpy-1-compatible pickle writing for ``traj_data.pkl`` files.

Released LCVN and GO Stanford pickles are downloaded data. ``safe_load`` is safe by construction:

* It runs the pure-Python unpickler with a dispatch table holding only data opcodes. INST, OBJ,
  NEWOBJ, NEWOBJ_EX, EXT1/2/4, PERSID/BINPERSID and out-of-band buffers are refused by name.
* A global resolves to one of the project's own constructors (``lcvn_bench.pickle_constructors``),
  never to the real numpy or builtin callable, and nothing is ever imported (``sys.modules`` is
  the same after a load). The real ``numpy.dtype.__setstate__``, ``ndarray.__setstate__`` and
  ``_codecs.encode`` are never called: a dtype is built from its string form only, for plain
  numeric/bool kinds (no object, void, structured, string or datetime dtypes), and the dtype state
  a pickle carries must equal ``np.dtype(d.str)``'s own (byte order aside); an array is
  ``np.frombuffer`` over the exact number of bytes the pickle holds, then copied;
  ``_codecs.encode`` accepts ``latin1`` only.
* BUILD applies only to the arrays and dtypes being reconstructed, REDUCE calls only these
  constructors, APPEND/SETITEM/ADDITEMS only touch real lists, dicts and sets.
* Allocation is tied to the file: a read past the end of the data is an error before anything is
  allocated, the file size is capped (``MAX_PICKLE_BYTES``).
* Every limit holds *while* loading, before anything is hashed, compared or recursed over: the
  opcode count, the container elements created (``MAX_ITEMS``), the nesting depth of each
  container as it is built (``MAX_DEPTH``), what may be a dict key or set item and how many keys of
  one container may share a hash (``pickle_constructors.check_key`` / ``KeyHashes``: bounded
  scalars and shallow tuples only, so no key's hash or comparison can recurse in C or go
  quadratic), memo indices (``MAX_MEMO_INDEX``), and a per-file time budget (``TIME_BUDGET_S``).
  Nothing in this module recurses in C over file data: dict and set keys are the only objects
  hashed, and they are bounded before they are hashed.
* The finished object is walked once per distinct object (shared references are visited once, so
  the walk costs what the file holds, not what it expands to), with its size *over every reference*
  capped in proportion to the file size (shared references cannot expand into a billion-laughs
  structure downstream), the depth cap, and no cycles.
* Any failure at all becomes one ``SourceError`` naming the file and the reason (the reader reports
  the recording as failed, the rest of the tree goes on).

``safe_dumps`` writes pickles that numpy 1.x can read too: numpy 2 names its array constructor
``numpy._core.multiarray._reconstruct``, a module numpy 1.x does not have, while
``numpy.core.multiarray._reconstruct`` is understood by both (numpy 2 keeps it warning-free for
exactly this purpose). The loaders of the official release typically run on numpy 1.x.
"""

from __future__ import annotations

import importlib
import io
import mmap
import os
import pickle
import struct
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from lcvn_bench.errors import SourceError
from lcvn_bench.pickle_constructors import (
    ALLOWED_GLOBALS,
    CONSTRUCTOR_IDS,
    GLOBALS,
    NUMERIC_KINDS,
    KeyHashes,
    PendingArray,
    PendingDtype,
    Refused,
    check_key,
)

__all__ = ["ALLOWED_GLOBALS", "MAX_PICKLE_BYTES", "safe_dumps", "safe_load"]

#: Largest pickle ``safe_load`` reads. Released ``traj_data.pkl`` files are kilobytes to a few MB.
MAX_PICKLE_BYTES = 64 * 1024 * 1024
#: Most opcodes one pickle may run: each creates at most one object, so this bounds the memory of
#: the Python objects a file can create (arrays are bytes read from the file, not counted here). A
#: released ``traj_data.pkl`` runs a few dozen (a dict of two arrays).
MAX_OPCODES = 200_000
#: Most container elements (list / tuple / dict / set entries) one pickle may create.
MAX_ITEMS = 2_000_000
#: The finished object may expand to at most this many bytes per byte of file (plus a floor), counted
#: over every reference (a list holding one big list 1000 times counts it 1000 times).
EXPANSION_PER_BYTE = 16
EXPANSION_FLOOR = 1 << 20
MAX_DEPTH = 64
#: Largest memo index a text PUT / GET may name (the binary forms cannot name more): the memo is a
#: dict keyed by these integers, so unbounded ones could be made to collide.
MAX_MEMO_INDEX = 1 << 32
#: Wall-clock seconds one file may take to load (checked every ``_CLOCK_EVERY`` opcodes). The
#: limits above already bound the work; this is the backstop for a slow or overloaded machine.
TIME_BUDGET_S = 2.0
_CLOCK_EVERY = 1024
_CONTAINERS = (list, tuple, dict, OrderedDict, set, frozenset)

# -- the unpickler ----------------------------------------------------------------------------------

_OPCODE_NAMES: dict[int, str] = {
    getattr(pickle, n)[0]: n
    for n in dir(pickle)
    if n.isupper() and isinstance(getattr(pickle, n), bytes) and len(getattr(pickle, n)) == 1
}
#: Opcodes that only build data. Everything else (INST, OBJ, NEWOBJ, NEWOBJ_EX, EXT1/2/4, PERSID,
#: BINPERSID, NEXT_BUFFER, READONLY_BUFFER) is refused by name.
_DATA_OPCODES = frozenset({
    "PROTO", "FRAME", "STOP", "MARK", "POP", "POP_MARK", "DUP", "NONE", "NEWTRUE", "NEWFALSE", "INT",
    "BININT", "BININT1", "BININT2", "LONG", "LONG1", "LONG4", "FLOAT", "BINFLOAT", "STRING",
    "BINSTRING", "SHORT_BINSTRING", "UNICODE", "BINUNICODE", "SHORT_BINUNICODE", "BINUNICODE8",
    "BINBYTES", "SHORT_BINBYTES", "BINBYTES8", "BYTEARRAY8", "EMPTY_LIST", "APPEND", "APPENDS", "LIST",
    "EMPTY_TUPLE", "TUPLE", "TUPLE1", "TUPLE2", "TUPLE3", "EMPTY_DICT", "DICT", "SETITEM", "SETITEMS",
    "EMPTY_SET", "ADDITEMS", "FROZENSET", "GET", "BINGET", "LONG_BINGET", "PUT", "BINPUT",
    "LONG_BINPUT", "MEMOIZE", "GLOBAL", "STACK_GLOBAL", "REDUCE", "BUILD",
})  # fmt: skip


class _BoundedReader:
    """The pickle's bytes; a read past the end fails before anything of that size is allocated.

    Over bytes or a read-only ``mmap`` of the file: a file is mapped, not read, so refusing a 64 MB
    file after its first megabytes costs those megabytes, not 64.
    """

    def __init__(self, data: bytes | mmap.mmap) -> None:
        self._buf: Any = io.BytesIO(data) if isinstance(data, bytes) else data

    def read(self, n: int = -1) -> bytes:
        # a read returns at most the bytes the file holds, so a declared size allocates nothing more
        data: bytes = self._buf.read(n)
        if 0 <= n != len(data):
            raise Refused(f"truncated: an opcode wants {n} bytes, {len(data)} are left")
        return data

    def readinto(self, b: bytearray) -> int:
        data = self.read(len(b))
        b[:] = data
        return len(data)

    def readline(self) -> bytes:
        line: bytes = self._buf.readline()
        return line


class _OpcodeTable(dict[int, Callable[[Any], None]]):
    def __missing__(self, code: int) -> Callable[[Any], None]:
        name = _OPCODE_NAMES.get(code)
        if name is None:
            raise Refused(f"byte 0x{code:02x} is not a pickle opcode")
        raise Refused(f"opcode {name} is not allowed in a data pickle")


# The pure-Python unpickler: its opcode table can be replaced, and its memo is a dict (the C one
# allocates an array as large as the biggest memo index a file names).
_PyUnpickler: Any = pickle._Unpickler


class _SafeUnpickler(_PyUnpickler):
    def __init__(self, reader: _BoundedReader, name: str, time_budget_s: float) -> None:
        super().__init__(reader, fix_imports=False, encoding="latin1")
        self._name = name
        self._ops = 0
        self._items = 0
        self._budget_s = time_budget_s
        self._deadline = time.monotonic() + time_budget_s
        # depth of each container built so far (by id; ``_alive`` keeps them alive so no id is
        # reused), and the key hashes of each dict / set filled key by key
        self._depth: dict[int, int] = {}
        self._alive: list[Any] = []
        self._keys: dict[int, KeyHashes] = {}

    # -- the limits, applied as each object is built ----------------------------------------------

    def _clock(self) -> None:
        self._ops += 1
        if self._ops > MAX_OPCODES:
            raise Refused(f"more than {MAX_OPCODES} opcodes")
        if self._ops % _CLOCK_EVERY == 0 and time.monotonic() > self._deadline:
            raise Refused(f"loading took longer than the {self._budget_s:g} s budget of one file")

    def _nest(self, container: Any, children: Any) -> Any:
        """Record ``container``'s depth from its new ``children``; refuse too deep or too many."""
        self._items += len(children)
        if self._items > MAX_ITEMS:
            raise Refused(f"more than {MAX_ITEMS} container elements")
        depth = self._depth
        d = 1 + max((depth.get(id(c), 0) for c in children), default=0)
        if d > MAX_DEPTH:
            raise Refused(f"nested deeper than {MAX_DEPTH} levels")
        key = id(container)
        old = depth.get(key)
        if old is None:
            self._alive.append(container)
        if old is None or d > old:
            depth[key] = d
        return container

    def _key_hashes(self, target: Any) -> KeyHashes:
        keys = self._keys.get(id(target))
        if keys is None:
            keys = self._keys[id(target)] = KeyHashes()
            self._alive.append(target)
        return keys

    # -- handlers -----------------------------------------------------------------------------------

    def find_class(self, module: str, name: str) -> Any:
        try:
            return GLOBALS[(module, name)]
        except (KeyError, TypeError):
            raise SourceError(
                f"{self._name}: refusing to load pickle global '{module}.{name}' "
                "(only numpy arrays, numpy scalars and plain containers are allowed)",
                hint="this file is not a plain data pickle; do not load it with pickle.load either",
            ) from None

    def persistent_load(self, pid: Any) -> Any:
        raise Refused("persistent ids are not allowed")

    def op_reduce(self) -> None:
        args = self.stack.pop()
        func = self.stack[-1]
        if id(func) not in CONSTRUCTOR_IDS or type(args) is not tuple:
            raise Refused(f"REDUCE calls a {type(func).__name__}, not one of the allowed constructors")
        out = func(*args)
        if type(out) in _CONTAINERS:  # set / frozenset / OrderedDict of items already counted
            self._nest(out, args)
        self.stack[-1] = out

    def op_build(self) -> None:
        state = self.stack.pop()
        target = self.stack[-1]
        if not isinstance(target, (PendingArray, PendingDtype)):
            raise Refused(f"BUILD on a {type(target).__name__} (only arrays and dtypes take a state)")
        target.build(state)

    def _target(self, kinds: tuple[type, ...], what: str) -> Any:
        target = self.stack[-1]
        if type(target) not in kinds:
            raise Refused(f"{what} on a {type(target).__name__}")
        return target

    def op_tuple(self) -> None:
        items = self.pop_mark()
        self.append(self._nest(tuple(items), items))

    def _tuple_of_top(self, n: int) -> None:
        items = tuple(self.stack[-n:])
        del self.stack[-n:]
        self.append(self._nest(items, items))

    def op_tuple1(self) -> None:
        self._tuple_of_top(1)

    def op_tuple2(self) -> None:
        self._tuple_of_top(2)

    def op_tuple3(self) -> None:
        self._tuple_of_top(3)

    def op_list(self) -> None:
        items = self.pop_mark()
        self.append(self._nest(items, items))

    def op_dict(self) -> None:
        items = self.pop_mark()
        if len(items) % 2:
            raise Refused("DICT with an odd number of items")
        out: dict[Any, Any] = {}
        keys = self._key_hashes(out)
        for i in range(0, len(items), 2):
            keys.admit(items[i])
            out[items[i]] = items[i + 1]
        self.append(self._nest(out, items))

    def op_frozenset(self) -> None:
        items = self.pop_mark()
        keys = KeyHashes()
        for item in items:
            keys.admit(item)
        self.append(self._nest(frozenset(items), items))

    def op_append(self) -> None:
        value = self.stack.pop()
        self._nest(self._target((list,), "APPEND"), (value,)).append(value)

    def op_appends(self) -> None:
        items = self.pop_mark()
        self._nest(self._target((list,), "APPENDS"), items).extend(items)

    def op_setitem(self) -> None:
        value = self.stack.pop()
        key = self.stack.pop()
        target = self._target((dict, OrderedDict), "SETITEM")
        self._key_hashes(target).admit(key)
        self._nest(target, (key, value))[key] = value

    def op_setitems(self) -> None:
        items = self.pop_mark()
        target = self._target((dict, OrderedDict), "SETITEMS")
        if len(items) % 2:
            raise Refused("SETITEMS with an odd number of items")
        keys = self._key_hashes(target)
        self._nest(target, items)
        for i in range(0, len(items), 2):
            keys.admit(items[i])
            target[items[i]] = items[i + 1]

    def op_additems(self) -> None:
        items = self.pop_mark()
        target = self._target((set,), "ADDITEMS")
        keys = self._key_hashes(target)
        for item in items:
            keys.admit(item)
        self._nest(target, items).update(items)

    def _memo_index(self) -> int:
        line = self.readline()[:-1]
        if len(line) > 10:
            raise Refused(f"memo index {_short_bytes(line)} is out of range")
        i = int(line)
        if not 0 <= i < MAX_MEMO_INDEX:
            raise Refused(f"memo index {i} is out of range")
        return i

    def op_put(self) -> None:
        self.memo[self._memo_index()] = self.stack[-1]

    def op_get(self) -> None:
        i = self._memo_index()
        if i not in self.memo:
            raise Refused(f"memo index {i} was never stored")
        self.append(self.memo[i])

    def op_bytearray8(self) -> None:
        # the stock handler allocates bytearray(n) before reading; here the read comes first and
        # fails when the file (or the current frame) holds fewer than n bytes
        (n,) = struct.unpack("<Q", self.read(8))
        data = self.read(n)
        if len(data) != n:
            raise Refused(f"truncated: BYTEARRAY8 of {n} bytes, {len(data)} are left")
        self.append(bytearray(data))


def _short_bytes(b: bytes) -> str:
    return repr(b[:20]) + ("..." if len(b) > 20 else "")


def _counted(handler: Callable[[Any], None]) -> Callable[[Any], None]:
    def run(self: Any) -> None:
        self._clock()
        handler(self)

    return run


def _opcode_table() -> _OpcodeTable:
    own = {
        "REDUCE": _SafeUnpickler.op_reduce,
        "BUILD": _SafeUnpickler.op_build,
        "TUPLE": _SafeUnpickler.op_tuple,
        "TUPLE1": _SafeUnpickler.op_tuple1,
        "TUPLE2": _SafeUnpickler.op_tuple2,
        "TUPLE3": _SafeUnpickler.op_tuple3,
        "LIST": _SafeUnpickler.op_list,
        "DICT": _SafeUnpickler.op_dict,
        "FROZENSET": _SafeUnpickler.op_frozenset,
        "APPEND": _SafeUnpickler.op_append,
        "APPENDS": _SafeUnpickler.op_appends,
        "SETITEM": _SafeUnpickler.op_setitem,
        "SETITEMS": _SafeUnpickler.op_setitems,
        "ADDITEMS": _SafeUnpickler.op_additems,
        "PUT": _SafeUnpickler.op_put,
        "GET": _SafeUnpickler.op_get,
        "BYTEARRAY8": _SafeUnpickler.op_bytearray8,
    }
    table = _OpcodeTable()
    for name in _DATA_OPCODES:
        code = getattr(pickle, name)[0]
        table[code] = _counted(own.get(name) or _PyUnpickler.dispatch[code])
    return table


_SafeUnpickler.dispatch = _opcode_table()


class _Finish:
    """Replace the pending arrays/dtypes by what they built; refuse anything else, cycles, and
    structures that expand (over every reference) past the budget.

    Each distinct object is visited once (its result and expanded size are remembered by id), so a
    file of shared references costs what it holds, not what it expands to.
    """

    def __init__(self, budget: int) -> None:
        self.budget = budget
        self.open: set[int] = set()
        self.done: dict[int, tuple[Any, int]] = {}
        self.alive: list[Any] = []  # the originals of ``done``: their ids stay unique

    def refuse_size(self) -> Refused:
        return Refused(
            f"the data expands to more than {self.budget} bytes over its references "
            f"({EXPANSION_PER_BYTE}x the file size), e.g. one list shared many times"
        )

    def root(self, obj: Any) -> Any:
        out, size = self.value(obj, 0)
        if size > self.budget:
            raise self.refuse_size()
        return out

    def value(self, obj: Any, depth: int) -> tuple[Any, int]:
        """(the finished object, its size in bytes over every reference, capped at budget + 1)."""
        if depth > MAX_DEPTH:
            raise Refused(f"nested deeper than {MAX_DEPTH} levels")
        kind = type(obj)
        if obj is None or kind in (bool, float, complex):
            return obj, 8
        if kind is int:
            return obj, 8 + obj.bit_length() // 8
        if kind in (str, bytes, bytearray):
            return obj, 8 + len(obj)
        if kind is PendingArray:
            if obj.array is None:
                raise Refused("an array never received its state (BUILD)")
            return obj.array, 8 + obj.array.nbytes
        if kind is PendingDtype:
            return obj.dtype, 8
        if kind is np.ndarray:  # from _frombuffer: a fresh numeric array
            return obj, 8 + obj.nbytes
        if isinstance(obj, np.generic) and obj.dtype.kind in NUMERIC_KINDS:
            return obj, 8
        if kind not in _CONTAINERS:
            raise Refused(f"a {kind.__name__} where data was expected (a pickle global used as a value?)")
        key = id(obj)
        if key in self.done:
            return self.done[key]
        if key in self.open:
            raise Refused("a container holds itself (recursive structure)")
        self.open.add(key)
        size = 8
        try:
            if kind is list:
                for i, v in enumerate(obj):
                    obj[i], n = self.value(v, depth + 1)
                    size += n
            elif kind is tuple:
                parts = [self.value(v, depth + 1) for v in obj]
                size += sum(n for _, n in parts)
                if any(a is not b for (a, _), b in zip(parts, obj, strict=True)):
                    obj = tuple(a for a, _ in parts)
            elif kind in (dict, OrderedDict):
                for k in list(obj):
                    check_key(k)
                    obj[k], n = self.value(obj[k], depth + 1)
                    size += n + self.value(k, depth + 1)[1]
            else:
                for k in obj:
                    check_key(k)
                    size += self.value(k, depth + 1)[1]
        finally:
            self.open.discard(key)
        result = (obj, min(size, self.budget + 1))
        self.done[key] = result
        return result


def _one_line(text: str, limit: int = 240) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def safe_load(
    source: str | Path | bytes, *, name: str | None = None, time_budget_s: float = TIME_BUDGET_S
) -> Any:
    """Unpickle a file path or bytes, allowing only numeric numpy arrays/scalars and builtin containers.

    Raises ``SourceError`` (one line, naming the file or ``name``) for anything else: a forbidden
    global or opcode, a dtype or array state numpy would not write, a truncated or corrupt file, a
    file over ``MAX_PICKLE_BYTES``, data past a structural limit (depth, items, keys, hash
    collisions, expansion) or past ``time_budget_s`` seconds of loading. Nothing is imported, and no
    callable other than this module's own constructors runs.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        label = name or "<pickle bytes>"
        return _load(bytes(source), label, time_budget_s)
    path = Path(source)
    label = name or str(path)
    try:
        with path.open("rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > MAX_PICKLE_BYTES:
                raise SourceError(
                    f"{label}: {size} bytes, larger than the {MAX_PICKLE_BYTES} a trajectory pickle may be",
                    hint="this is not a traj_data.pkl; check the file",
                )
            if size == 0:
                raise SourceError(f"{label}: empty file, not a pickle")
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mapped:
                return _load(mapped, label, time_budget_s)
    except OSError as exc:
        raise SourceError(f"{label}: cannot read ({exc.strerror or exc})") from exc


def _load(data: bytes | mmap.mmap, label: str, time_budget_s: float) -> Any:
    if not len(data):
        raise SourceError(f"{label}: empty file, not a pickle")
    if len(data) > MAX_PICKLE_BYTES:
        raise SourceError(f"{label}: {len(data)} bytes, larger than the {MAX_PICKLE_BYTES} a pickle may be")
    try:
        raw = _SafeUnpickler(_BoundedReader(data), label, time_budget_s).load()
        return _Finish(EXPANSION_PER_BYTE * len(data) + EXPANSION_FLOOR).root(raw)
    except SourceError:
        raise
    except Refused as exc:
        raise SourceError(
            f"{label}: refused: {_one_line(str(exc))}",
            hint="this file is not a plain data pickle; do not load it with pickle.load either",
        ) from None
    except Exception as exc:
        raise SourceError(
            f"{label}: not a readable pickle ({type(exc).__name__}: {_one_line(str(exc))})",
            hint="the file is truncated or corrupt; re-download or re-export it",
        ) from None


def _numpy_multiarray() -> Any:
    try:
        return importlib.import_module("numpy._core.multiarray")  # numpy 2
    except ImportError:
        return importlib.import_module("numpy.core.multiarray")  # numpy 1: already the old spelling


_MA = _numpy_multiarray()
_NUMPY1_NAMES: dict[int, bytes] = {
    id(_MA._reconstruct): b"numpy.core.multiarray\n_reconstruct\n",
    id(_MA.scalar): b"numpy.core.multiarray\nscalar\n",
}
# The pure-Python pickler: the C one does not let a subclass change how globals are spelled.
_PyPickler: Any = pickle._Pickler


class _Numpy1CompatiblePickler(_PyPickler):
    """Pure-Python pickler that spells numpy's constructors the way numpy 1.x and 2.x both resolve."""

    def save_global(self, obj: Any, name: str | None = None) -> None:
        spelled = _NUMPY1_NAMES.get(id(obj))
        if spelled is None:
            super().save_global(obj, name)
            return
        self.write(pickle.GLOBAL + spelled)
        self.memoize(obj)


def safe_dumps(obj: Any) -> bytes:
    """Pickle plain data (dicts, str, float, int, numpy arrays) so numpy 1.x and 2.x can load it.

    Protocol 3 (Python 3 only, no out-of-band buffers), so arrays go through ``_reconstruct``.
    """
    buf = io.BytesIO()
    _Numpy1CompatiblePickler(buf, protocol=3).dump(obj)
    return buf.getvalue()
