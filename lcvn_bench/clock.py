"""Wall-clock stamps for provenance fields (``updated_at``, report dates).

``SOURCE_DATE_EPOCH`` (the reproducible-builds convention) pins the clock, so two runs of the same
build give byte-identical tables when a user needs that; otherwise the real UTC time is used.
"""

from __future__ import annotations

import os
from datetime import datetime, timezone


def utc_now_iso() -> str:
    """Current UTC time as ``YYYY-MM-DDTHH:MM:SSZ`` (or SOURCE_DATE_EPOCH when it is set)."""
    epoch = os.environ.get("SOURCE_DATE_EPOCH")
    now = datetime.fromtimestamp(int(epoch), timezone.utc) if epoch else datetime.now(timezone.utc)
    return now.strftime("%Y-%m-%dT%H:%M:%SZ")
