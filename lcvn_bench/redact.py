"""Masking credentials (API tokens, JWTs, Authorization headers) in text that may be printed or logged."""

from __future__ import annotations

import re

_JWT = re.compile(r"eyJ[A-Za-z0-9_-]{5,}\.[A-Za-z0-9_-]{5,}\.[A-Za-z0-9_-]*")
_AUTH = re.compile(r"((?:Token|Bearer)\s+)[A-Za-z0-9._\-]{8,}", re.IGNORECASE)


def redact(text: str, *secrets: str) -> str:
    """``text`` with the given secrets, any JWT and any ``Token``/``Bearer`` credential masked."""
    for secret in secrets:
        if secret:
            text = text.replace(secret, "***")
    text = _JWT.sub("***", text)
    return _AUTH.sub(r"\1***", text)
