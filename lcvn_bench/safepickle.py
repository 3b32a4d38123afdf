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
  allocated, the opcode count is capped, the file size is capped (``MAX_PICKLE_BYTES``), and the
  finished object is walked with a budget proportional to the file size (shared references cannot
  expand into a billion-laughs structure downstream), a depth cap, and no cycles.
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
import pickle
import struct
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
    PendingArray,
    PendingDtype,
    Refused,
)

__all__ = ["ALLOWED_GLOBALS", "MAX_PICKLE_BYTES", "safe_dumps", "safe_load"]

#: Largest pickle ``safe_load`` reads. Released ``traj_data.pkl`` files are kilobytes to a few MB.
MAX_PICKLE_BYTES = 64 * 1024 * 1024
#: Most opcodes one pickle may run: each creates at most one object, so this bounds the memory of
#: the Python objects a file can create (arrays are bytes read from the file, not counted here).
MAX_OPCODES = 4_000_000
#: The finished object may expand to at most this many bytes per byte of file (plus a floor), counted
#: over every reference (a list holding one big list 1000 times counts it 1000 times).
EXPANSION_PER_BYTE = 16
EXPANSION_FLOOR = 1 << 20
MAX_DEPTH = 64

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
    """The pickle's bytes; a read past the end fails before anything of that size is allocated."""

    def __init__(self, data: bytes) -> None:
        self._buf = io.BytesIO(data)
        self._size = len(data)

    def left(self) -> int:
        return self._size - self._buf.tell()

    def read(self, n: int = -1) -> bytes:
        if n > self.left():
            raise Refused(f"truncated: an opcode wants {n} bytes, {self.left()} are left")
        return self._buf.read(n)

    def readinto(self, b: bytearray) -> int:
        if len(b) > self.left():
            raise Refused(f"truncated: an opcode wants {len(b)} bytes, {self.left()} are left")
        return self._buf.readinto(b)

    def readline(self) -> bytes:
        return self._buf.readline()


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
    def __init__(self, reader: _BoundedReader, name: str) -> None:
        super().__init__(reader, fix_imports=False, encoding="latin1")
        self._name = name
        self._ops = 0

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
        self.stack[-1] = func(*args)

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

    def op_append(self) -> None:
        value = self.stack.pop()
        self._target((list,), "APPEND").append(value)

    def op_appends(self) -> None:
        items = self.pop_mark()
        self._target((list,), "APPENDS").extend(items)

    def op_setitem(self) -> None:
        value = self.stack.pop()
        key = self.stack.pop()
        self._target((dict, OrderedDict), "SETITEM")[key] = value

    def op_setitems(self) -> None:
        items = self.pop_mark()
        target = self._target((dict, OrderedDict), "SETITEMS")
        if len(items) % 2:
            raise Refused("SETITEMS with an odd number of items")
        for i in range(0, len(items), 2):
            target[items[i]] = items[i + 1]

    def op_additems(self) -> None:
        items = self.pop_mark()
        self._target((set,), "ADDITEMS").update(items)

    def op_bytearray8(self) -> None:
        # the stock handler allocates bytearray(n) before reading; here the read comes first and
        # fails when the file (or the current frame) holds fewer than n bytes
        (n,) = struct.unpack("<Q", self.read(8))
        data = self.read(n)
        if len(data) != n:
            raise Refused(f"truncated: BYTEARRAY8 of {n} bytes, {len(data)} are left")
        self.append(bytearray(data))


def _counted(handler: Callable[[Any], None]) -> Callable[[Any], None]:
    def run(self: Any) -> None:
        self._ops += 1
        if self._ops > MAX_OPCODES:
            raise Refused(f"more than {MAX_OPCODES} opcodes")
        handler(self)

    return run


def _opcode_table() -> _OpcodeTable:
    own = {
        "REDUCE": _SafeUnpickler.op_reduce,
        "BUILD": _SafeUnpickler.op_build,
        "APPEND": _SafeUnpickler.op_append,
        "APPENDS": _SafeUnpickler.op_appends,
        "SETITEM": _SafeUnpickler.op_setitem,
        "SETITEMS": _SafeUnpickler.op_setitems,
        "ADDITEMS": _SafeUnpickler.op_additems,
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
    structures that expand (over every reference) past the budget."""

    def __init__(self, budget: int) -> None:
        self.left = budget
        self.budget = budget
        self.open: set[int] = set()

    def spend(self, n: int) -> None:
        self.left -= n
        if self.left < 0:
            raise Refused(
                f"the data expands to more than {self.budget} bytes over its references "
                f"({EXPANSION_PER_BYTE}x the file size), e.g. one list shared many times"
            )

    def key(self, k: object, depth: int) -> None:
        self.spend(8)
        if depth > MAX_DEPTH:
            raise Refused(f"nested deeper than {MAX_DEPTH} levels")
        if type(k) is tuple:
            for v in k:
                self.key(v, depth + 1)
        elif k is not None and type(k) not in (bool, int, float, complex, str, bytes):
            if not isinstance(k, np.generic):
                raise Refused(f"a {type(k).__name__} as a dict key or set item")
        elif isinstance(k, (str, bytes)):
            self.spend(len(k))

    def value(self, obj: Any, depth: int) -> Any:
        self.spend(8)
        if depth > MAX_DEPTH:
            raise Refused(f"nested deeper than {MAX_DEPTH} levels")
        kind = type(obj)
        if obj is None or kind in (bool, float, complex):
            return obj
        if kind is int:
            self.spend(obj.bit_length() // 8)
            return obj
        if kind in (str, bytes, bytearray):
            self.spend(len(obj))
            return obj
        if kind is PendingArray:
            if obj.array is None:
                raise Refused("an array never received its state (BUILD)")
            self.spend(obj.array.nbytes)
            return obj.array
        if kind is PendingDtype:
            return obj.dtype
        if kind is np.ndarray:  # from _frombuffer: a fresh numeric array
            self.spend(obj.nbytes)
            return obj
        if isinstance(obj, np.generic) and obj.dtype.kind in NUMERIC_KINDS:
            return obj
        if kind not in (list, tuple, dict, OrderedDict, set, frozenset):
            raise Refused(f"a {kind.__name__} where data was expected (a pickle global used as a value?)")
        if id(obj) in self.open:
            raise Refused("a container holds itself (recursive structure)")
        self.open.add(id(obj))
        try:
            if kind is list:
                for i, v in enumerate(obj):
                    obj[i] = self.value(v, depth + 1)
            elif kind is tuple:
                items = tuple(self.value(v, depth + 1) for v in obj)
                if any(a is not b for a, b in zip(items, obj, strict=True)):
                    obj = items
            elif kind in (dict, OrderedDict):
                for k in list(obj):
                    self.key(k, depth + 1)
                    obj[k] = self.value(obj[k], depth + 1)
            else:
                for k in obj:
                    self.key(k, depth + 1)
        finally:
            self.open.discard(id(obj))
        return obj


def _one_line(text: str, limit: int = 240) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def safe_load(source: str | Path | bytes, *, name: str | None = None) -> Any:
    """Unpickle a file path or bytes, allowing only numeric numpy arrays/scalars and builtin containers.

    Raises ``SourceError`` (one line, naming the file or ``name``) for anything else: a forbidden
    global or opcode, a dtype or array state numpy would not write, a truncated or corrupt file, a
    file over ``MAX_PICKLE_BYTES``, data that expands past its budget. Nothing is imported, and no
    callable other than this module's own constructors runs.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
        label = name or "<pickle bytes>"
    else:
        path = Path(source)
        label = name or str(path)
        try:
            size = path.stat().st_size
            if size > MAX_PICKLE_BYTES:
                raise SourceError(
                    f"{label}: {size} bytes, larger than the {MAX_PICKLE_BYTES} a trajectory pickle may be",
                    hint="this is not a traj_data.pkl; check the file",
                )
            data = path.read_bytes()
        except OSError as exc:
            raise SourceError(f"{label}: cannot read ({exc.strerror or exc})") from exc
    if not data:
        raise SourceError(f"{label}: empty file, not a pickle")
    if len(data) > MAX_PICKLE_BYTES:
        raise SourceError(f"{label}: {len(data)} bytes, larger than the {MAX_PICKLE_BYTES} a pickle may be")
    try:
        raw = _SafeUnpickler(_BoundedReader(data), label).load()
        return _Finish(EXPANSION_PER_BYTE * len(data) + EXPANSION_FLOOR).value(raw, 0)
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
