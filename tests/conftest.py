"""Shared fixtures. Tests write their own small recordings in the real formats into tmp dirs."""

from __future__ import annotations

import os

os.environ.setdefault("LCVN_BENCH_PROGRESS", "0")
