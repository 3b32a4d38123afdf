"""The one place that says what a secret is and masks it in text that may be printed, logged or stored.

* ``is_secret_name``: an option or field whose name contains key, token, secret, password,
  authorization or bearer holds a secret (``api_key``, ``hf_token``, ``Authorization``, ...).
* ``mask_options``: a mapping with those values replaced by ``***`` (what configs record).
* ``redact``: text with given secrets, JWTs, ``Bearer``/``Token``/``Basic`` credentials and
  ``sk-...`` style API keys masked. Backends apply it to everything a server sends back before it
  becomes a result, so a server that echoes the request headers cannot put a key in a table.
  A given secret is masked in every form a server or a later decoding step can give it: any run of
  ``MIN_FRAGMENT`` or more of its characters, written plainly or character by character as JSON
  ``\\uXXXX`` / ``\\xXX`` escapes, percent-encoding or HTML character references (mixed freely), and
  split by whitespace or line breaks.
* ``redact_value``: the same over every string (and key) of a decoded JSON value: what a backend
  decodes from an answer is redacted after that decoding, not only before it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import Any

#: A secret's characters, this many in a row, are masked wherever they appear (a fragment of a key
#: is still most of a key: 8 hex characters are 32 bits of it).
MIN_FRAGMENT = 8

#: One character of text as a server may write it: an escape (JSON ``\uXXXX``, ``\xXX``, percent,
#: HTML numeric or named reference), a separator a split may insert (whitespace, an escaped line
#: break), or itself.
_UNIT = re.compile(
    r"\\u(?P<u>[0-9a-fA-F]{4})|\\x(?P<x>[0-9a-fA-F]{2})|%(?P<pct>[0-9a-fA-F]{2})"
    r"|&#[xX](?P<hx>[0-9a-fA-F]{1,6});|&#(?P<dec>[0-9]{1,7});|&(?P<name>amp|lt|gt|quot|apos);"
    r"|(?P<skip>\s|\\[nrt])|(?P<ch>.)",
    re.S,
)
_NAMED = {"amp": "&", "lt": "<", "gt": ">", "quot": '"', "apos": "'"}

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


def _decoded_units(text: str) -> list[tuple[str, int, int]]:
    """(character, start, end) of each non-separator unit of ``text``, escapes decoded."""
    units = []
    for m in _UNIT.finditer(text):
        kind = m.lastgroup
        if kind == "skip":
            continue
        value = m.group(kind or "ch")
        if kind in ("u", "x", "pct", "hx"):
            code = int(value, 16)
        elif kind == "dec":
            code = int(value)
        elif kind == "name":
            units.append((_NAMED[value], m.start(), m.end()))
            continue
        else:
            units.append((value, m.start(), m.end()))
            continue
        units.append((chr(code) if code <= 0x10FFFF else "\ufffd", m.start(), m.end()))
    return units


def _mask_fragments(text: str, secret: str) -> str:
    """``text`` with every run of ``MIN_FRAGMENT``+ characters of ``secret`` masked, in any of the
    spellings ``_UNIT`` decodes; a masked run covers the separators inside it."""
    n = MIN_FRAGMENT
    grams = {secret[i : i + n] for i in range(len(secret) - n + 1)}
    units = _decoded_units(text)
    chars = "".join(u[0] for u in units)
    hit = [False] * len(units)
    for i in range(len(chars) - n + 1):
        if chars[i : i + n] in grams:
            hit[i : i + n] = [True] * n
    if not any(hit):
        return text
    out, pos, i = [], 0, 0
    while i < len(units):
        if not hit[i]:
            i += 1
            continue
        j = i
        while j + 1 < len(units) and hit[j + 1]:
            j += 1
        out += [text[pos : units[i][1]], MASK]
        pos = units[j][2]
        i = j + 1
    out.append(text[pos:])
    return "".join(out)


def redact(text: str, *secrets: str | None) -> str:
    """``text`` with the given secrets (whole, or any ``MIN_FRAGMENT``-character run of one, plain or
    escaped), any JWT, ``Token``/``Bearer``/``Basic`` credentials and ``sk-``/``hf_`` style keys
    masked. Longer secrets are replaced first (one may contain another)."""
    for secret in sorted((s for s in secrets if s), key=len, reverse=True):
        text = text.replace(secret, MASK)
        if len(secret) >= MIN_FRAGMENT:
            text = _mask_fragments(text, secret)
    text = _JWT.sub(MASK, text)
    text = _AUTH.sub(r"\1" + MASK, text)
    return _API_KEY.sub(MASK, text)


def redact_value(value: Any, *secrets: str | None) -> Any:
    """A decoded JSON value with ``redact`` applied to every string in it, keys included."""
    if isinstance(value, str):
        return redact(value, *secrets)
    if isinstance(value, list):
        return [redact_value(v, *secrets) for v in value]
    if isinstance(value, dict):
        return {redact(str(k), *secrets): redact_value(v, *secrets) for k, v in value.items()}
    return value
