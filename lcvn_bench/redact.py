"""The one place that says what a secret is and masks it in text that may be printed, logged or stored.

* ``is_secret_name``: an option or field whose name contains key, token, secret, password,
  authorization or bearer holds a secret (``api_key``, ``hf_token``, ``Authorization``, ...).
* ``mask_options``: a mapping with those values replaced by ``***`` (what configs record).
* ``redact``: text with given secrets, JWTs, ``Bearer``/``Token``/``Basic`` credentials and
  ``sk-...`` style API keys masked. Backends apply it to everything a server sends back before it
  becomes a result, so a server that echoes the request headers cannot put a key in a table.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import Any

#: Words that make an option / field name secret (case-insensitive substring match).
SECRET_WORDS: tuple[str, ...] = ("key", "token", "secret", "password", "authorization", "bearer")
MASK = "***"

_JWT = re.compile(r"eyJ[A-Za-z0-9_-]{5,}\.[A-Za-z0-9_-]{5,}\.[A-Za-z0-9_-]*")
_AUTH = re.compile(r"((?:Token|Bearer|Basic)\s+)[A-Za-z0-9._~+/=\-]{8,}", re.IGNORECASE)
_API_KEY = re.compile(r"\b(?:sk-[A-Za-z0-9_\-]{20,}|hf_[A-Za-z0-9]{30,})")


def is_secret_name(name: str) -> bool:
    """Whether an option or field called ``name`` holds a secret (the one rule for masking)."""
    low = name.lower()
    return any(word in low for word in SECRET_WORDS)


def mask_options(options: Mapping[str, Any] | Iterable[tuple[str, Any]]) -> dict[str, Any]:
    """``options`` with every secret-named value replaced by ``***`` (the names are kept)."""
    items = options.items() if isinstance(options, Mapping) else options
    return {k: (MASK if is_secret_name(str(k)) else v) for k, v in items}


def redact(text: str, *secrets: str | None) -> str:
    """``text`` with the given secrets, any JWT, ``Token``/``Bearer``/``Basic`` credentials and
    ``sk-``/``hf_`` style keys masked. Longer secrets are replaced first (one may contain another)."""
    for secret in sorted((s for s in secrets if s), key=len, reverse=True):
        text = text.replace(secret, MASK)
    text = _JWT.sub(MASK, text)
    text = _AUTH.sub(r"\1" + MASK, text)
    return _API_KEY.sub(MASK, text)
