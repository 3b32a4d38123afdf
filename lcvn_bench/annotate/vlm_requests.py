"""Pieces the VLM paths of segmentation and landmark extraction share (below both modules)."""

from __future__ import annotations

from typing import Any

from lcvn_bench.annotate.metadata import compute_metadata
from lcvn_bench.records import Trajectory


def chunks(items: list[Any], size: int) -> list[list[Any]]:
    return [items[i : i + size] for i in range(0, len(items), max(1, size))]


def rate_hz_of(traj: Trajectory) -> float:
    return compute_metadata(traj.xy_m[:2], traj.yaw_rad[:2], step_scale_m=1.0, t_ns=traj.t_ns).rate_hz
