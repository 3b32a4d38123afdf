"""What every source reader produces and the interface the registry holds.

A reader turns one raw recording into ``Samples``: the sampled stream (times, raw odometry yaw
before the source's heading offset, positions, processed frames) plus, per sample and per step,
the reason it cannot be used. The ingest pipeline does the rest (offset, filters, ids), the same
way for every source.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from lcvn_bench.streams.config import IngestConfig


@dataclass
class Samples:
    """One recording after sampling and frame processing, before filtering."""

    t_ns: NDArray[np.int64]  # (K,) sample times
    xy_m: NDArray[np.float64]  # (K, 2), NaN where unknown
    yaw_rad: NDArray[np.float64]  # (K,) odometry yaw as recorded (no heading offset yet)
    frames: list[bytes | None]  # K output JPEGs (None where the frame is unusable)
    frame_reasons: list[str]  # K reasons a sample is unusable ("" = usable)
    image_ordinal: NDArray[np.int64]  # (K,) which camera message each frame came from (-1 = none)
    step_reasons: list[str]  # K-1 cuts the reader found between samples (stamps), "" = none
    width: int
    height: int
    info: dict[str, str] = field(default_factory=dict)  # topics used, native rate, ...
    findings: list[str] = field(default_factory=list)  # e.g. a topic's frozen header stamps
    # rows of the recording's arrays left out before sampling (their lengths disagree: the longer
    # ones are cut to the shortest); counted in the report as dropped "length_mismatch"
    trimmed_rows: int = 0

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64).reshape(-1)
        self.xy_m = np.asarray(self.xy_m, dtype=np.float64).reshape(-1, 2)
        self.yaw_rad = np.asarray(self.yaw_rad, dtype=np.float64).reshape(-1)
        self.image_ordinal = np.asarray(self.image_ordinal, dtype=np.int64).reshape(-1)
        k = len(self.t_ns)
        if not (len(self.xy_m) == len(self.yaw_rad) == len(self.frames) == len(self.frame_reasons) == k):
            raise ValueError("Samples: per-sample arrays disagree in length")
        if len(self.step_reasons) != max(k - 1, 0):
            raise ValueError("Samples: step_reasons must have K-1 entries")


class SourceReader(Protocol):
    """One source: how its recordings are laid out, named and read."""

    @property
    def name(self) -> str: ...

    @property
    def yaw_offset_rad(self) -> float:
        """Added to the recorded yaw to get the driving direction."""
        ...

    @property
    def mean_step_m(self) -> float:
        """The source's mean step (MEAN_STEP_M), stored as Trajectory.step_scale_m."""
        ...

    def id_base(self, path: Path) -> str:
        """Trajectory id without the trailing _<i> (the reference naming); also the part file name."""
        ...

    def read(
        self, path: Path, config: IngestConfig, select: Callable[[Samples], Iterable[int]] | None = None
    ) -> Samples:
        """Sample and process one recording. Raises SourceError for a recording that cannot be read.

        ``select``, given the samples with every reason known except their frames' own, names the
        samples whose frames must be decoded; a reader may leave the other usable samples'
        frames None (their frames can end up in no trajectory). None: decode every usable one.
        """
        ...

    def backward_filter(self, config: IngestConfig) -> bool:
        """Whether the backward-motion filter applies to this source under ``config``."""
        ...


def synthetic_times(n: int, rate_hz: float) -> NDArray[np.int64]:
    """k / rate in int ns, for formats that store no timestamps (ReCon, GO Stanford)."""
    return np.arange(n, dtype=np.int64) * round(1e9 / rate_hz)
