"""Restricted pickle loading and numpy-1-compatible pickle writing for ``traj_data.pkl`` files.

Released LCVN and GO Stanford pickles are downloaded data: a plain ``pickle.load`` runs whatever
callable the file names. ``safe_load`` resolves only the globals needed to rebuild numpy arrays,
numpy scalars and plain containers; any other global is refused before anything is called, and the
error names the file and the global.

``safe_dumps`` writes pickles that numpy 1.x can read too: numpy 2 names its array constructor
``numpy._core.multiarray._reconstruct``, a module numpy 1.x does not have, while
``numpy.core.multiarray._reconstruct`` is understood by both (numpy 2 keeps it warning-free for
exactly this purpose). The loaders of the official release typically run on numpy 1.x.
"""

from __future__ import annotations

import importlib
import io
import pickle
from pathlib import Path
from typing import Any

from lcvn_bench.errors import SourceError

#: (module, name) pairs ``safe_load`` resolves. Everything here only builds data: no I/O, no imports,
#: no attribute access on arbitrary objects.
ALLOWED_GLOBALS: frozenset[tuple[str, str]] = frozenset(
    {
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        # pickle protocol 5 rebuilds contiguous arrays from a buffer
        ("numpy.core.numeric", "_frombuffer"),
        ("numpy._core.numeric", "_frombuffer"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        # protocol 0-2 pickles spell bytes as _codecs.encode(text, "latin1")
        ("_codecs", "encode"),
        ("builtins", "set"),
        ("builtins", "frozenset"),
        ("builtins", "bytearray"),
        ("builtins", "complex"),
        ("builtins", "slice"),
        ("collections", "OrderedDict"),
        # Python 2 spellings of the same (old GO Stanford pickles)
        ("__builtin__", "set"),
        ("__builtin__", "frozenset"),
        ("__builtin__", "bytearray"),
        ("__builtin__", "complex"),
    }
)


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file: io.BufferedIOBase, name: str) -> None:
        super().__init__(file, fix_imports=True, encoding="latin1")
        self._name = name

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) not in ALLOWED_GLOBALS:
            raise SourceError(
                f"{self._name}: refusing to load pickle global '{module}.{name}' "
                "(only numpy arrays, numpy scalars and plain containers are allowed)",
                hint="this file is not a plain data pickle; do not load it with pickle.load either",
            )
        return super().find_class(module, name)

    def persistent_load(self, pid: Any) -> Any:
        raise SourceError(f"{self._name}: refusing pickle persistent id {pid!r}")


def safe_load(source: str | Path | bytes, *, name: str | None = None) -> Any:
    """Unpickle a file path or bytes, allowing only numpy arrays/scalars and builtin containers.

    Raises ``SourceError`` naming the file (or ``name``) for a forbidden global, an unreadable file
    or a truncated/corrupt pickle. Nothing named by a forbidden global is ever imported or called.
    """
    if isinstance(source, (bytes, bytearray, memoryview)):
        data = bytes(source)
        label = name or "<pickle bytes>"
    else:
        path = Path(source)
        label = name or str(path)
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise SourceError(f"{label}: cannot read ({exc.strerror or exc})") from exc
    if not data:
        raise SourceError(f"{label}: empty file, not a pickle")
    try:
        return _RestrictedUnpickler(io.BytesIO(data), label).load()
    except SourceError:
        raise
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, IndexError, KeyError) as exc:
        raise SourceError(
            f"{label}: not a readable pickle ({type(exc).__name__}: {exc})",
            hint="the file is truncated or corrupt; re-download or re-export it",
        ) from exc
    except (AttributeError, ImportError, UnicodeDecodeError, OverflowError, MemoryError) as exc:
        raise SourceError(f"{label}: not a readable pickle ({type(exc).__name__}: {exc})") from exc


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
