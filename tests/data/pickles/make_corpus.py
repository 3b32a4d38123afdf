"""Crafted ``traj_data.pkl`` files, each attacking one class of hole in a restricted unpickler.

Run ``python tests/data/pickles/make_corpus.py`` to (re)write the ``*.pkl`` files and
``MANIFEST.json`` next to this script (``large_corpus()`` is built in memory by the tests instead:
hundreds of KB to 64 MB each, too big to commit); ``tests/test_safepickle.py`` checks the committed files are
exactly what this script writes, then feeds every one through ``safe_load``, ``ingest``, ``inspect``
and ``import-lcvn``. Every file is built opcode by opcode (nothing here unpickles anything), so the
corpus does not depend on what the running Python or numpy would pickle.
"""

from __future__ import annotations

import json
import struct
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

P2 = b"\x80\x02"
P4 = b"\x80\x04"
P5 = b"\x80\x05"


def glob(module: str, name: str) -> bytes:
    return b"c" + module.encode() + b"\n" + name.encode() + b"\n"


def ustr(s: str) -> bytes:
    b = s.encode()
    return b"X" + struct.pack("<I", len(b)) + b


def raw(b: bytes) -> bytes:
    return b"C" + bytes([len(b)]) + b if len(b) < 256 else b"B" + struct.pack("<I", len(b)) + b


def integer(n: int) -> bytes:
    return b"J" + struct.pack("<i", n)


def tup(*items: bytes) -> bytes:
    return b"(" + b"".join(items) + b"t"


def dtype(spec: str, state: bytes | None = None) -> bytes:
    """numpy.dtype(spec, False, True) then BUILD with ``state`` (numpy's own state when None)."""
    order = "|" if spec in ("b1", "u1", "i1", "O8", "V8") else "<"
    flags = 63 if spec == "O8" else 0
    if state is None:
        state = tup(integer(3), ustr(order), b"N", b"N", b"N", integer(-1), integer(-1), integer(flags))
    return glob("numpy", "dtype") + tup(ustr(spec), b"\x89", b"\x88") + b"R" + state + b"b"


def array(dt: bytes, shape: tuple[int, ...], data: bytes, *, build: bool = True) -> bytes:
    """numpy.core.multiarray._reconstruct(ndarray, (0,), b'b') then BUILD (1, shape, dtype, False, data)."""
    head = (
        glob("numpy.core.multiarray", "_reconstruct")
        + tup(glob("numpy", "ndarray"), tup(integer(0)), raw(b"b"))
        + b"R"
    )
    if not build:
        return head
    return head + tup(integer(1), tup(*(integer(n) for n in shape)), dt, b"\x89", data) + b"b"


def traj(position: bytes, yaw: bytes | None = None, proto: bytes = P2) -> bytes:
    """{'position': <position>, 'yaw': <yaw>} with a good (2,) float64 yaw unless given."""
    if yaw is None:
        yaw = array(dtype("f8"), (2,), raw(b"\x00" * 16))
    return proto + b"}" + b"(" + ustr("position") + position + ustr("yaw") + yaw + b"u."


GOOD_POS = array(dtype("f8"), (2, 2), raw(b"\x00" * 32))

# name -> (class of hole, pickle bytes, words the one-line reason must contain)
CORPUS: dict[str, tuple[str, bytes, str]] = {
    # -- memory safety of the numpy reconstruction path --------------------------------------------
    "object_dtype_flags_cleared": (
        "object dtype whose state clears its flags: raw bytes become object pointers (SIGSEGV before)",
        traj(
            array(
                dtype(
                    "O8", tup(integer(3), ustr("|"), b"N", b"N", b"N", integer(-1), integer(-1), integer(0))
                ),
                (2, 2),
                raw(b"\x41" * 32),
            )
        ),
        "only bool, integer, float and complex",
    ),
    "float_dtype_state_sets_object_flags": (
        "plain float dtype whose state claims object flags",
        traj(
            array(
                dtype(
                    "f8", tup(integer(3), ustr("<"), b"N", b"N", b"N", integer(-1), integer(-1), integer(63))
                ),
                (2, 2),
                raw(b"\x41" * 32),
            )
        ),
        "differs from np.dtype",
    ),
    "dtype_state_odd_itemsize": (
        "dtype state with another element size and alignment",
        traj(
            array(
                dtype(
                    "f8", tup(integer(3), ustr("<"), b"N", b"N", b"N", integer(64), integer(64), integer(0))
                ),
                (2, 2),
                raw(b"\x00" * 32),
            )
        ),
        "differs from np.dtype",
    ),
    "dtype_state_bad_byteorder": (
        "dtype state with an unknown byte order",
        traj(
            array(
                dtype(
                    "f8", tup(integer(3), ustr("x"), b"N", b"N", b"N", integer(-1), integer(-1), integer(0))
                ),
                (2, 2),
                raw(b"\x00" * 32),
            )
        ),
        "differs from np.dtype",
    ),
    "dtype_state_twice": (
        "a second BUILD on the same dtype",
        traj(
            array(
                dtype("f8")
                + tup(integer(3), ustr("<"), b"N", b"N", b"N", integer(-1), integer(-1), integer(0))
                + b"b",
                (2, 2),
                raw(b"\x00" * 32),
            )
        ),
        "state is set twice",
    ),
    "void_dtype": (
        "void dtype",
        traj(array(dtype("V8"), (2, 2), raw(b"\x00" * 32))),
        "only bool, integer, float and complex",
    ),
    "structured_dtype": (
        "structured dtype",
        traj(array(dtype("f8,i4"), (2,), raw(b"\x00" * 24))),
        "only bool, integer, float and complex",
    ),
    "unicode_dtype": (
        "string dtype",
        traj(array(dtype("U3"), (2,), raw(b"\x00" * 24))),
        "only bool, integer, float and complex",
    ),
    "datetime_dtype": (
        "datetime dtype",
        traj(array(dtype("M8"), (2,), raw(b"\x00" * 16))),
        "only bool, integer, float and complex",
    ),
    "object_array_list_state": (
        "array state holding a list of objects (an object array) instead of bytes",
        traj(array(dtype("f8"), (2,), b"]" + b"(" + ustr("a") + ustr("b") + b"e")),
        "object arrays are refused",
    ),
    "array_never_built": (
        "array without its BUILD state",
        traj(array(b"", (), b"", build=False)),
        "never received its state",
    ),
    "array_size_lie": (
        "shape claims 10^12 elements over 32 bytes (allocation from a declared size)",
        traj(array(dtype("f8"), (1_000_000, 1_000_000), raw(b"\x00" * 32))),
        "needs 8000000000000 bytes",
    ),
    "frombuffer_size_lie": (
        "protocol-5 _frombuffer with a shape larger than its buffer",
        traj(
            glob("numpy.core.numeric", "_frombuffer")
            + tup(raw(b"\x00" * 16), dtype("f8"), tup(integer(1 << 30), integer(2)), ustr("C"))
            + b"R",
            proto=P5,
        ),
        "needs 17179869184 bytes",
    ),
    "scalar_object_dtype": (
        "numpy scalar of object dtype",
        traj(GOOD_POS, glob("numpy.core.multiarray", "scalar") + tup(dtype("O8"), raw(b"\x41" * 8)) + b"R"),
        "only bool, integer, float and complex",
    ),
    "reconstruct_other_class": (
        "_reconstruct of a class other than ndarray (here: the dtype constructor)",
        traj(
            glob("numpy.core.multiarray", "_reconstruct")
            + tup(glob("numpy", "dtype"), tup(integer(0)), raw(b"b"))
            + b"R"
        ),
        "other than numpy.ndarray",
    ),
    # -- escapes through allow-listed callables ----------------------------------------------------
    "codecs_unknown_codec": (
        "_codecs.encode with an unknown codec (LookupError traceback before)",
        traj(GOOD_POS, glob("_codecs", "encode") + tup(ustr("x"), ustr("no-such-codec")) + b"R"),
        "only latin1",
    ),
    "codecs_imports_encodings_module": (
        "_codecs.encode with a real codec not yet imported (imports encodings.*)",
        traj(GOOD_POS, glob("_codecs", "encode") + tup(ustr("x"), ustr("cp1140")) + b"R"),
        "only latin1",
    ),
    "codecs_rot13": (
        "_codecs.encode with a str-to-str codec",
        traj(GOOD_POS, glob("_codecs", "encode") + tup(ustr("x"), ustr("rot13")) + b"R"),
        "only latin1",
    ),
    "build_on_function_defaults": (
        "BUILD on an allow-listed function, rewriting its __defaults__ for the whole process",
        P2
        + glob("numpy.core.numeric", "_frombuffer")
        + tup(b"N", b"}" + ustr("__defaults__") + tup(integer(1)) + b"s")
        + b"b.",
        "BUILD on a function",
    ),
    "build_on_dict": (
        "BUILD on a plain dict (setstate / __dict__ update path)",
        traj(GOOD_POS, b"}" + b"}" + b"b"),
        "BUILD on a dict",
    ),
    "bytearray_alloc": (
        "bytearray(n): a 35-byte pickle asking for 2 GB",
        P2 + glob("builtins", "bytearray") + tup(integer(2_000_000_000)) + b"R.",
        "only bytes are allowed",
    ),
    "bytearray8_alloc": (
        "BYTEARRAY8 declaring 2 GB with no data (the stock handler allocates first)",
        P5 + b"\x96" + struct.pack("<Q", 2_000_000_000) + b".",
        "truncated",
    ),
    "binbytes8_alloc": (
        "BINBYTES8 declaring 2^40 bytes",
        P4 + b"\x8e" + struct.pack("<Q", 1 << 40) + b".",
        "truncated",
    ),
    "frame_alloc": (
        "FRAME declaring 2^40 bytes",
        P4 + b"\x95" + struct.pack("<Q", 1 << 40) + b"N.",
        "truncated",
    ),
    "set_of_int": (
        "set(n) with an int (iteration / allocation from a number)",
        P2 + glob("builtins", "set") + tup(integer(10**9)) + b"R.",
        "expected a list",
    ),
    "shared_reference_bomb": (
        "lists sharing references: 300 bytes that expand to 10^10 elements in np.asarray",
        P2
        + b"]q\x00("
        + b"K\x00" * 100
        + b"e"
        + b"".join(b"]q" + bytes([i]) + b"(" + (b"h" + bytes([i - 1])) * 10 + b"e0" for i in range(1, 9))
        + b"}("
        + ustr("position")
        + b"h\x08"
        + ustr("yaw")
        + b"h\x08"
        + b"u.",
        "expands to more than",
    ),
    "deep_nesting": (
        "lists nested 10^4 deep (recursion in consumers)",
        P2 + b"]" * 10_000 + b"a" * 9_999 + b".",
        "nested deeper than",
    ),
    "recursive_list": ("a list that holds itself", P2 + b"]q\x00h\x00a.", "holds itself"),
    # -- keys hashed while loading (before any walk of the finished object) ------------------------
    "nested_tuple_key": (
        "a 200-deep tuple as a dict key (hashing a deep tuple recurses in C)",
        P2 + b"}" + b"N" + b"\x85" * 200 + b"Ns.",
        "nested deeper than",
    ),
    "nested_set_item": (
        "a 200-deep tuple added to a set (ADDITEMS)",
        P4 + b"\x8f(" + b"N" + b"\x85" * 200 + b"\x90.",
        "nested deeper than",
    ),
    "nested_frozenset_item": (
        "a 200-deep tuple in set() (the set constructor hashes it)",
        P2 + glob("builtins", "set") + b"(]N" + b"\x85" * 200 + b"atR.",
        "nested deeper than",
    ),
    "tuple_key_too_deep": (
        "a 3-deep tuple as a dict key (keys must be cheap to hash)",
        P2 + b"}" + b"N" + b"\x85" * 3 + b"Ns.",
        "tuple key nested deeper than",
    ),
    "list_as_key": ("a list as a dict key", P2 + b"}]Ns.", "a list as a dict key"),
    "big_int_key": (
        "a 2^200 integer key (unbounded hashing / comparison cost)",
        P2 + b"}" + b"\x8a\x1a" + b"\x00" * 25 + b"\x01" + b"Ns.",
        "integer of more than 64 bits",
    ),
    "memo_index_flood": (
        "a text PUT naming memo index k * (2^61 - 1) (colliding memo keys)",
        b"N" + b"p" + str(3 * (2**61 - 1)).encode() + b"\n.",
        "memo index",
    ),
    "setitem_on_array": (
        "SETITEM into a reconstructed array (mutates an array from the pickle)",
        traj(GOOD_POS + integer(0) + integer(7) + b"s"),
        "SETITEM on a",
    ),
    "appends_on_bytearray": (
        "APPENDS on a bytearray (extend through attribute lookup)",
        traj(GOOD_POS, glob("builtins", "bytearray") + tup(raw(b"ab")) + b"R" + b"(" + integer(1) + b"e"),
        "APPENDS on a bytearray",
    ),
    "reduce_on_non_callable": ("REDUCE on a list", traj(GOOD_POS, b"]" + b")" + b"R"), "REDUCE calls a list"),
    "pickle_global_as_value": (
        "a pickle global stored as data",
        traj(GOOD_POS, glob("numpy", "ndarray")),
        "where data was expected",
    ),
    # -- refused before: a forbidden global, opcode or persistent id --------------------------------
    "os_system_reduce": (
        "os.system via __reduce__",
        P2 + glob("posix", "system") + tup(ustr("touch /tmp/lcvn-pwned")) + b"R.",
        "posix.system",
    ),
    "os_system_os_module": (
        "os.system spelled os",
        P2 + glob("os", "system") + tup(ustr("touch /tmp/lcvn-pwned")) + b"R.",
        "os.system",
    ),
    "builtins_eval": ("eval", P2 + glob("builtins", "eval") + tup(ustr("1+1")) + b"R.", "builtins.eval"),
    "builtins_getattr": (
        "getattr on an allowed global",
        P2 + glob("builtins", "getattr") + tup(glob("numpy", "dtype"), ustr("__subclasses__")) + b"R.",
        "builtins.getattr",
    ),
    "functools_partial": (
        "functools.partial",
        P2 + glob("functools", "partial") + tup(glob("numpy", "dtype")) + b"R.",
        "functools.partial",
    ),
    "copyreg_reconstructor": (
        "copyreg._reconstructor",
        P2
        + glob("copyreg", "_reconstructor")
        + tup(glob("numpy", "ndarray"), glob("builtins", "object"), b"N")
        + b"R.",
        "copyreg._reconstructor",
    ),
    "encodings_module_global": (
        "a global naming an encodings.* module",
        P2 + glob("encodings.cp1140", "Codec") + b".",
        "encodings.cp1140.Codec",
    ),
    "numpy_load": (
        "numpy.load (file I/O)",
        P2 + glob("numpy", "load") + tup(ustr("/etc/passwd")) + b"R.",
        "numpy.load",
    ),
    "masked_array": (
        "an ndarray subclass",
        P2 + glob("numpy.ma.core", "_mareconstruct") + b".",
        "numpy.ma.core._mareconstruct",
    ),
    "stack_global_os_system": (
        "STACK_GLOBAL naming os.system",
        P4 + ustr("os") + ustr("system") + b"\x93" + tup(ustr("touch /tmp/lcvn-pwned")) + b"R.",
        "os.system",
    ),
    "stack_global_non_str": (
        "STACK_GLOBAL with a non-string name",
        P4 + ustr("os") + integer(1) + b"\x93.",
        "STACK_GLOBAL requires str",
    ),
    "inst_opcode": ("INST", b"(" + ustr("touch /tmp/lcvn-pwned") + b"ios\nsystem\n.", "opcode INST"),
    "obj_opcode": ("OBJ", P2 + b"(" + glob("builtins", "set") + b"o.", "opcode OBJ"),
    "newobj_opcode": ("NEWOBJ", P2 + glob("builtins", "set") + b")" + b"\x81.", "opcode NEWOBJ"),
    "newobj_ex_opcode": (
        "NEWOBJ_EX",
        P4 + glob("builtins", "set") + b")" + b"}" + b"\x92.",
        "opcode NEWOBJ_EX",
    ),
    "ext1_opcode": ("EXT1 (copyreg extension registry)", P2 + b"\x82\x01.", "opcode EXT1"),
    "ext4_opcode": ("EXT4", P2 + b"\x84\x01\x00\x00\x00.", "opcode EXT4"),
    "persid_opcode": ("persistent id (PERSID)", b"P1\n.", "opcode PERSID"),
    "binpersid_opcode": ("persistent id (BINPERSID)", P2 + ustr("x") + b"Q.", "opcode BINPERSID"),
    "next_buffer_opcode": ("out-of-band buffer", P5 + b"\x97.", "opcode NEXT_BUFFER"),
    # -- corrupt files ----------------------------------------------------------------------------
    "truncated": ("cut in the middle of an array's bytes", traj(GOOD_POS)[:-60], "truncated"),
    "unknown_opcode": ("a byte that is no opcode", P2 + b"\xff.", "is not a pickle opcode"),
    "no_stop": ("no STOP opcode", P2 + b"N", "truncated"),
}


# -- large files, generated where a test needs them (the repository keeps only this script) ------

_M64 = (1 << 64) - 1
_P61 = (1 << 61) - 1


def _long1(n: int) -> bytes:
    raw = n.to_bytes((n.bit_length() + 8) // 8 or 1, "little", signed=True)
    return b"\x8a" + bytes([len(raw)]) + raw


def _colliding_int_pairs(n: int, target: int = 12345) -> list[tuple[int, int]]:
    """``n`` tuples (a, b) of ints under 2^61 whose ``hash`` is ``target`` (CPython 3.8+'s tuple
    hash, xxHash-style, inverted for b: any a gives the b it needs, 1 in 4 of them a valid int)."""
    p1, p2, p5 = 11400714785074694791, 14029467366897019727, 2870177450012600261

    def rotl(x: int, r: int) -> int:
        return ((x << r) | (x >> (64 - r))) & _M64

    want = ((target - (2 ^ (p5 ^ 3527539))) & _M64) * pow(p1, -1, 1 << 64) & _M64
    want = rotl(want, 33)  # rotr 31
    pairs: list[tuple[int, int]] = []
    a = 1
    while len(pairs) < n:
        acc = rotl((p5 + a * p2) & _M64, 31) * p1 & _M64
        hb = (want - acc) * pow(p2, -1, 1 << 64) & _M64
        b = hb - (1 << 64) if hb >> 63 else hb
        if -_P61 < b < _P61 and b not in (-1, -2):
            pairs.append((a, b))
        a += 1
    return pairs


def large_corpus() -> dict[str, tuple[str, bytes, str]]:
    """The attacks that need size (hundreds of KB to 64 MB): built in memory, never committed."""
    int_flood = b"".join(_long1(k * _P61) + b"N" for k in range(1, 20_001))
    tuple_flood = b"".join(_long1(a) + _long1(b) + b"\x86N" for a, b in _colliding_int_pairs(20_000))
    # one list of 1000 items, then 32 M references to it (64 MB of BINGET / APPENDS)
    shared = (
        P2 + b"]q\x00(" + b"K\x00" * 1000 + b"e]q\x01(" + b"h\x00" * ((64 * 1024 * 1024 - 2100) // 2) + b"e."
    )
    return {
        "large_deep_tuple_key": (
            "NONE + 400k TUPLE1 as a dict key (SIGSEGV in tuple hash before)",
            P2 + b"}N" + b"\x85" * 400_000 + b"Ns.",
            "nested deeper than",
        ),
        "large_deep_set_item": (
            "NONE + 400k TUPLE1 added to a set",
            P4 + b"\x8f(N" + b"\x85" * 400_000 + b"\x90.",
            "nested deeper than",
        ),
        "large_int_hash_flood": (
            "20,000 integer keys k * (2^61 - 1), all hashing to 0 (60 s of dict inserts before)",
            P2 + b"}(" + int_flood + b"u.",
            "integer of more than 64 bits",
        ),
        "large_tuple_hash_flood": (
            "20,000 (int, int) keys under 2^61 sharing one tuple hash",
            P2 + b"}(" + tuple_flood + b"u.",
            "share a hash value",
        ),
        "large_shared_references": (
            "64 MB: 32 M references to one list (87 s of loading before)",
            shared,
            "more than 200000 opcodes",
        ),
    }


def main() -> None:
    manifest = {}
    for name, (what, data, reason) in sorted(CORPUS.items()):
        (HERE / f"{name}.pkl").write_bytes(data)
        manifest[name] = {"attack": what, "reason": reason, "bytes": len(data)}
    (HERE / "MANIFEST.json").write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    print(f"wrote {len(CORPUS)} pickles to {HERE}", file=sys.stderr)


if __name__ == "__main__":
    main()
