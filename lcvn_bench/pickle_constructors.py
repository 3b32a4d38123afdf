"""What a restricted pickle may build, and how: the constructors ``safepickle.safe_load`` resolves
pickle globals to. None of them is the real numpy or builtin callable.

* ``numpy.dtype(spec)``: the short string form only, for bool / integer / float / complex kinds;
  its BUILD state must equal ``np.dtype(d.str)``'s own (byte order aside). numpy's
  ``dtype.__setstate__`` is never called.
* ``_reconstruct(ndarray, (0,), b"b")`` + BUILD and protocol 5's ``_frombuffer``: ``np.frombuffer``
  over exactly ``prod(shape) * itemsize`` bytes of the file, then copied; ``ndarray.__setstate__``
  is never called, so the array's bytes can never become object pointers.
* ``scalar``, ``_codecs.encode`` (latin1 only), ``set`` / ``frozenset`` / ``bytearray`` (never from a
  number), ``complex``, empty ``bytes``, ``OrderedDict``.
* ``check_key`` / ``KeyHashes``: what may be hashed as a dict key or set item (bounded scalars,
  shallow tuples of them) and how many keys of one container may share a hash; applied to every
  key before it is hashed, by these constructors and by the unpickler's SETITEM(S) / DICT /
  ADDITEMS / FROZENSET.
"""

from __future__ import annotations

import reprlib
import warnings
from collections import OrderedDict
from typing import Any

import numpy as np

#: dtype kinds an array or scalar may have: bool, signed/unsigned integer, float, complex.
NUMERIC_KINDS = frozenset("biufc")
MAX_NDIM = 32

# What may be a dict key or set item. Keys are hashed (and compared on a hash match) in C while the
# pickle loads, so each must be cheap to hash before it is ever hashed: a scalar of bounded size,
# or a shallow, short tuple of those. A 400k-deep tuple (SIGSEGV in tuple hash) or a huge int never
# reaches ``hash``.
MAX_KEY_CHARS = 1024  # str / bytes keys
MAX_KEY_INT_BITS = 64
MAX_KEY_TUPLE_ITEMS = 16
MAX_KEY_TUPLE_DEPTH = 2  # (1, (2, 3)) is fine, ((1,),) inside a tuple no deeper
#: Keys of one dict or set sharing one full hash value. Integers, floats and tuples of them hash
#: deterministically, so a file can make every key collide (k * (2**61 - 1) all hash to 0) and turn
#: each insertion into a scan of all earlier ones; real data has at most a few equal hashes.
MAX_SAME_HASH = 16


class Refused(Exception):
    """Why a pickle is refused (turned into the one ``SourceError`` by ``safe_load``)."""


def check_key(key: object, depth: int = 0) -> None:
    """Refuse a dict key / set item that is not a bounded scalar or a shallow tuple of them.

    Looks at no more than ``MAX_KEY_TUPLE_ITEMS ** MAX_KEY_TUPLE_DEPTH`` objects whatever the key.
    """
    kind = type(key)
    if key is None or kind in (bool, float, complex):
        return
    if kind is int:
        if key.bit_length() > MAX_KEY_INT_BITS:  # type: ignore[attr-defined]
            raise Refused(f"an integer of more than {MAX_KEY_INT_BITS} bits as a dict key or set item")
        return
    if kind in (str, bytes):
        if len(key) > MAX_KEY_CHARS:  # type: ignore[arg-type]
            raise Refused(
                f"a {kind.__name__} of more than {MAX_KEY_CHARS} characters as a dict key or set item"
            )
        return
    if kind is tuple:
        if depth >= MAX_KEY_TUPLE_DEPTH or len(key) > MAX_KEY_TUPLE_ITEMS:  # type: ignore[arg-type]
            raise Refused(
                f"a tuple key nested deeper than {MAX_KEY_TUPLE_DEPTH} or longer than "
                f"{MAX_KEY_TUPLE_ITEMS} items (keys must be cheap to hash)"
            )
        for item in key:  # type: ignore[attr-defined]
            check_key(item, depth + 1)
        return
    if isinstance(key, np.generic) and key.dtype.kind in NUMERIC_KINDS:
        return
    raise Refused(f"a {kind.__name__} as a dict key or set item")


class KeyHashes:
    """The keys of one dict or set as they arrive: each checked, then its hash counted."""

    __slots__ = ("counts",)

    def __init__(self) -> None:
        self.counts: dict[int, int] = {}

    def admit(self, key: object) -> None:
        check_key(key)
        h = hash(key)  # bounded: check_key passed
        n = self.counts.get(h, 0) + 1
        if n > MAX_SAME_HASH:
            raise Refused(
                f"more than {MAX_SAME_HASH} keys of one dict or set share a hash value "
                "(a hash-collision flood)"
            )
        self.counts[h] = n


def admitted(items: list[Any] | tuple[Any, ...]) -> list[Any] | tuple[Any, ...]:
    """``items`` after each passed ``KeyHashes.admit`` (for a set / frozenset built at once)."""
    keys = KeyHashes()
    for item in items:
        keys.admit(item)
    return items


class PendingDtype:
    """``numpy.dtype(spec)`` as a pickle builds it; BUILD may only set the byte order."""

    __slots__ = ("built", "dtype")

    def __init__(self, dtype: np.dtype[Any]) -> None:
        self.dtype = dtype
        self.built = False

    def build(self, state: object) -> None:
        if self.built:
            raise Refused("a dtype's state is set twice")
        expected = self.dtype.__reduce__()[2]
        if not isinstance(state, tuple) or len(state) != len(expected) or state[0] != expected[0]:
            raise Refused(f"dtype state {_short(state)} is not that of a plain {self.dtype.str} dtype")
        order = state[1]
        if state[2:] != expected[2:] or order not in ("<", ">", "|", "="):
            raise Refused(f"dtype state {_short(state)} differs from np.dtype({self.dtype.str!r})'s")
        if order in ("<", ">") and self.dtype.itemsize > 1:
            self.dtype = self.dtype.newbyteorder(order)
        self.built = True


class PendingArray:
    """``numpy.core.multiarray._reconstruct(ndarray, ...)``: an array waiting for its BUILD state."""

    __slots__ = ("array",)

    def __init__(self) -> None:
        self.array: np.ndarray[Any, Any] | None = None

    def build(self, state: object) -> None:
        if self.array is not None:
            raise Refused("an array's state is set twice")
        if not isinstance(state, tuple) or len(state) not in (4, 5):
            raise Refused(f"array state {_short(state)} is not (version, shape, dtype, fortran, data)")
        if len(state) == 5:
            if state[0] != 1:
                raise Refused(f"array state version {_short(state[0])} (expected 1)")
            state = state[1:]
        shape, dtype, fortran, data = state
        if type(fortran) is not bool:
            raise Refused("array state: the Fortran-order flag is not a bool")
        self.array = _array_from_bytes(data, dtype, shape, "F" if fortran else "C")


# A bounded repr: a message never walks (or copies) a large or deep structure from the file.
_REPR = reprlib.Repr()  # (keyword arguments need Python 3.12)
_REPR.maxlevel, _REPR.maxtuple, _REPR.maxlist, _REPR.maxdict = 2, 9, 4, 4
_REPR.maxstring, _REPR.maxlong, _REPR.maxother = 40, 40, 20


def _short(obj: object) -> str:
    if not isinstance(obj, (tuple, list, str, bytes, int, float, type(None))):
        return type(obj).__name__
    text = _REPR.repr(obj)
    return text if len(text) <= 80 else text[:77] + "..."


def _resolved_dtype(dtype: object) -> np.dtype[Any]:
    if not isinstance(dtype, PendingDtype):
        raise Refused(f"expected a numpy dtype, got {type(dtype).__name__}")
    return dtype.dtype


def _as_bytes(data: object, what: str) -> bytes:
    # Python 2 pickles hold raw data as str (decoded with latin1 by this loader)
    if isinstance(data, str):
        try:
            return data.encode("latin-1")
        except UnicodeEncodeError as exc:
            raise Refused(f"{what}: text that is not latin1 bytes") from exc
    if isinstance(data, (bytes, bytearray)):
        return bytes(data)
    raise Refused(f"{what} is a {type(data).__name__}, expected raw bytes (object arrays are refused)")


def _array_from_bytes(data: object, dtype: object, shape: object, order: object) -> np.ndarray[Any, Any]:
    dt = _resolved_dtype(dtype)
    if (
        not isinstance(shape, tuple)
        or len(shape) > MAX_NDIM
        or not all(type(n) is int and n >= 0 for n in shape)
    ):
        raise Refused(f"array shape {_short(shape)} is not a tuple of at most {MAX_NDIM} sizes >= 0")
    if order not in ("C", "F"):
        raise Refused(f"array order {_short(order)} (expected 'C' or 'F')")
    raw = _as_bytes(data, "array data")
    count = 1
    for n in shape:
        count *= n
    if count * dt.itemsize != len(raw):
        raise Refused(
            f"array of shape {shape} {dt.str} needs {count * dt.itemsize} bytes, the pickle has {len(raw)}"
        )
    if count == 0:
        return np.zeros(shape, dtype=dt)
    flat = np.frombuffer(raw, dtype=dt, count=count)
    return flat.reshape(shape, order=order).copy(order="K")


# -- the constructors a pickle global resolves to ---------------------------------------------------


class _NdarrayClass:
    """Stands for ``numpy.ndarray`` in ``_reconstruct(ndarray, (0,), b'b')``; never instantiated."""


NDARRAY = _NdarrayClass()


def _dtype(spec: object, align: object = False, copy: object = True) -> PendingDtype:
    # older numpy writes the flags as 0 / 1
    flags_ok = all(type(f) in (bool, int) and f in (0, 1) for f in (align, copy))
    if not isinstance(spec, str) or len(spec) > 8 or not flags_ok:
        raise Refused(
            f"numpy.dtype{_short((spec, align, copy))}: only a dtype's short string form is allowed"
        )
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a deprecated alias ('a') is refused, not printed
            dt = np.dtype(spec)
    except (TypeError, ValueError, Warning) as exc:
        raise Refused(f"numpy.dtype({spec!r}) is not a dtype numpy writes") from exc
    if dt.kind not in NUMERIC_KINDS or dt.fields is not None or dt.subdtype is not None or dt.metadata:
        raise Refused(
            f"dtype {spec!r} (kind {dt.kind!r}): only bool, integer, float and complex dtypes are allowed"
        )
    return PendingDtype(dt)


def _reconstruct(cls: object, shape: object, typecode: object) -> PendingArray:
    if cls is not NDARRAY:
        raise Refused("_reconstruct of something other than numpy.ndarray")
    if shape != (0,) or typecode not in (b"b", "b"):
        raise Refused(f"_reconstruct{_short((shape, typecode))} is not numpy's own call")
    return PendingArray()


def _frombuffer(buf: object, dtype: object, shape: object, order: object) -> np.ndarray[Any, Any]:
    return _array_from_bytes(buf, dtype, shape, order)


def _scalar(dtype: object, data: object = None) -> Any:
    dt = _resolved_dtype(dtype)
    raw = _as_bytes(data, "numpy scalar data")
    if len(raw) != dt.itemsize:
        raise Refused(f"numpy scalar {dt.str} needs {dt.itemsize} bytes, the pickle has {len(raw)}")
    return np.frombuffer(raw, dtype=dt, count=1)[0].copy()


def _encode(text: object, encoding: object = None) -> bytes:
    # pickle protocols 0-2 spell bytes as _codecs.encode(text, "latin1"); nothing else is accepted
    if not isinstance(text, str) or encoding not in ("latin1", "latin-1"):
        raise Refused(f"_codecs.encode{_short((text, encoding))}: only latin1 text is allowed")
    return _as_bytes(text, "_codecs.encode text")


def _items(arg: object, what: str) -> list[Any] | tuple[Any, ...]:
    if not isinstance(arg, (list, tuple)):
        raise Refused(f"{what}() of a {type(arg).__name__}, expected a list")
    return arg


def _set(items: object = ()) -> set[Any]:
    return set(admitted(_items(items, "set")))


def _frozenset(items: object = ()) -> frozenset[Any]:
    return frozenset(admitted(_items(items, "frozenset")))


def _bytearray(data: object = b"", encoding: object = None) -> bytearray:
    # never bytearray(n): that allocates n bytes the file does not hold
    if isinstance(data, str):
        return bytearray(_encode(data, encoding))
    if isinstance(data, bytes) and encoding is None:
        return bytearray(data)
    raise Refused(f"bytearray() of a {type(data).__name__}: only bytes are allowed")


def _bytes(*args: object) -> bytes:
    # protocols 0-2 write b"" as bytes() (non-empty bytes go through _codecs.encode)
    if args:
        raise Refused("bytes() with arguments: only the empty bytes() is allowed")
    return b""


def _complex(real: object = 0.0, imag: object = 0.0) -> complex:
    if type(real) not in (int, float) or type(imag) not in (int, float):
        raise Refused("complex() of something other than two numbers")
    return complex(float(real), float(imag))  # type: ignore[arg-type]


def _ordered_dict(pairs: object = ()) -> OrderedDict[Any, Any]:
    out: OrderedDict[Any, Any] = OrderedDict()
    keys = KeyHashes()
    for pair in _items(pairs, "OrderedDict"):
        if not isinstance(pair, (list, tuple)) or len(pair) != 2:
            raise Refused("OrderedDict() of something other than (key, value) pairs")
        keys.admit(pair[0])
        out[pair[0]] = pair[1]
    return out


#: (module, name) -> what a pickle gets for it. Nothing here is the real callable.
GLOBALS: dict[tuple[str, str], Any] = {
    ("numpy.core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _reconstruct,
    ("numpy.core.multiarray", "scalar"): _scalar,
    ("numpy._core.multiarray", "scalar"): _scalar,
    # pickle protocol 5 rebuilds contiguous arrays from a buffer
    ("numpy.core.numeric", "_frombuffer"): _frombuffer,
    ("numpy._core.numeric", "_frombuffer"): _frombuffer,
    ("numpy", "ndarray"): NDARRAY,
    ("numpy", "dtype"): _dtype,
    ("_codecs", "encode"): _encode,
    ("builtins", "set"): _set,
    ("builtins", "frozenset"): _frozenset,
    ("builtins", "bytearray"): _bytearray,
    ("builtins", "complex"): _complex,
    ("builtins", "bytes"): _bytes,
    ("collections", "OrderedDict"): _ordered_dict,
    # Python 2 spellings of the same (old GO Stanford pickles)
    ("__builtin__", "set"): _set,
    ("__builtin__", "frozenset"): _frozenset,
    ("__builtin__", "bytearray"): _bytearray,
    ("__builtin__", "complex"): _complex,
    ("__builtin__", "bytes"): _bytes,
}
#: The (module, name) pairs a pickle may name.
ALLOWED_GLOBALS: frozenset[tuple[str, str]] = frozenset(GLOBALS)
CONSTRUCTOR_IDS = frozenset(id(v) for v in GLOBALS.values() if v is not NDARRAY)
