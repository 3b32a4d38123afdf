"""A ``SourceReader`` over a ``BagPreset`` (shared by SCAND, HuRoN, TartanDrive and custom robots)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lcvn_bench.sources.base import Samples
from lcvn_bench.sources.custom_bag import BagPreset, FrameSelect, read_bag_samples
from lcvn_bench.streams.config import IngestConfig


@dataclass(frozen=True)
class BagSourceReader:
    preset: BagPreset

    @property
    def name(self) -> str:
        return self.preset.name

    @property
    def yaw_offset_rad(self) -> float:
        return self.preset.yaw_offset_rad

    @property
    def mean_step_m(self) -> float:
        return self.preset.mean_step_m

    def id_base(self, path: Path) -> str:
        return self.preset.id_base(Path(path))

    def geometry(self, config: IngestConfig) -> str:
        return self.preset.geometry

    def read(self, path: Path, config: IngestConfig, select: FrameSelect | None = None) -> Samples:
        return read_bag_samples(Path(path), self.preset, config, self.geometry(config), select)

    def backward_filter(self, config: IngestConfig) -> bool:
        return config.backward_filter
