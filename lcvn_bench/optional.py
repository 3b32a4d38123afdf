"""The one place that imports optional (heavy) packages.

``require("torch", extra="perceptual")`` returns the module or raises ``MissingDependencyError``
whose message names the extra to install. Heavy packages are imported only inside the functions
that need them, through this helper, so ``lcvn-bench --help`` stays fast.
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from lcvn_bench.errors import MissingDependencyError


def available(module: str) -> bool:
    """True when ``module`` can be imported (without importing it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def require(module: str, *, extra: str, purpose: str = "") -> ModuleType:
    """Import ``module`` or raise an error telling which extra of lcvn-bench installs it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        what = f" (needed for {purpose})" if purpose else ""
        raise MissingDependencyError(
            f"the optional package '{module.split('.')[0]}' is not installed{what}",
            hint=f"install it with: pip install 'lcvn-bench[{extra}]'",
        ) from exc
