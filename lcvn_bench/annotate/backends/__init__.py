"""Drafting backends behind one interface (``base.Backend``), selected by name (``base.make_backend``)."""

from lcvn_bench.annotate.backends.base import (
    Backend,
    BackendRequest,
    BackendResult,
    backend_names,
    generate_with_retries,
    make_backend,
)

__all__ = [
    "Backend",
    "BackendRequest",
    "BackendResult",
    "backend_names",
    "generate_with_retries",
    "make_backend",
]
