"""The frozen protocol data file (``lcvn_bench/protocols/<name>.json``), loaded with its SHA-256."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from typing import Any

from lcvn_bench.errors import UsageError
from lcvn_bench.hashing import sha256_bytes

DEFAULT_PROTOCOL = "lcvn-v2"
#: Every shipped protocol, oldest first. Each stays scorable; the default is the board's.
PROTOCOLS: tuple[str, ...] = ("lcvn-v1", "lcvn-v2")


@dataclass(frozen=True)
class Protocol:
    """A loaded protocol: its name, the file's SHA-256 (recorded in every output) and its data."""

    name: str
    sha256: str
    data: dict[str, Any]

    @property
    def limits(self) -> dict[str, Any]:
        return dict(self.data["limits"])

    @property
    def image_size(self) -> tuple[int, int]:
        w, h = self.data["imagination"]["image_size"]
        return int(w), int(h)

    @property
    def styles(self) -> tuple[str, ...]:
        return tuple(self.data["episodes"]["styles"])

    @property
    def manifest_version(self) -> int:
        return int(self.data["manifest_format"]["format_version"])

    def record(self) -> dict[str, str]:
        """What every output stores about the protocol."""
        return {"name": self.name, "sha256": self.sha256}


@lru_cache(maxsize=8)
def load_protocol(name: str = DEFAULT_PROTOCOL) -> Protocol:
    """Load a shipped protocol by name (e.g. ``"lcvn-v2"``)."""
    if not name or "/" in name or "\\" in name or name.startswith("."):
        raise UsageError(f"bad protocol name {name!r}")
    res = resources.files("lcvn_bench").joinpath("protocols", f"{name}.json")
    if not res.is_file():
        raise UsageError(f"unknown protocol {name!r}", hint=f"this version ships {', '.join(PROTOCOLS)}")
    raw = res.read_bytes()
    data = json.loads(raw.decode("utf-8"))
    if data.get("name") != name:
        raise UsageError(f"protocol file {name}.json names itself {data.get('name')!r}")
    return Protocol(name=name, sha256=sha256_bytes(raw), data=data)
