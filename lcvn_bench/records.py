"""Core nouns shared by every stage: sources, styles, statuses and the trajectory record. numpy only."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from lcvn_bench.sources.specs import SPECS

#: The source datasets by registry name, their split roles and mean steps: all derived from the one
#: table of source facts, ``lcvn_bench.sources.specs.SPECS`` (adding a source = one entry there plus
#: its reader module ``lcvn_bench.sources.<name>``).
SOURCES: tuple[str, ...] = tuple(SPECS)

#: Sources used for train / val_seen / test ("seen") and for val_unseen / test ("unseen").
SEEN_SOURCES: tuple[str, ...] = tuple(n for n, s in SPECS.items() if s.split_role == "seen")
UNSEEN_SOURCES: tuple[str, ...] = tuple(n for n, s in SPECS.items() if s.split_role == "unseen")

#: Mean step at 4 Hz per source, metres (visualnav-transformer's ``metric_waypoint_spacing``).
#: Stored with every trajectory as ``step_scale_m`` so normalised units can be turned back into metres.
MEAN_STEP_M: dict[str, float] = {n: s.mean_step_m for n, s in SPECS.items()}

#: The three instruction styles of the LCVN paper.
STYLES: tuple[str, ...] = ("concise", "intricate", "landmark")

#: Life cycle of one instruction. Only ``accepted`` and ``edited`` are human-verified.
STATUSES: tuple[str, ...] = ("draft", "failed", "accepted", "edited", "rejected")
VERIFIED_STATUSES: frozenset[str] = frozenset({"accepted", "edited"})

#: Benchmark splits: the paper's names.
SPLITS: tuple[str, ...] = ("train", "val_seen", "val_unseen", "test")


@dataclass
class Trajectory:
    """One processed trajectory of one raw recording, sampled at a fixed rate.

    Poses are in the recording's odometry frame (world frame), metres and radians, x forward, y left.
    ``recording_id`` names the raw recording (path relative to the raw root) and is the unit that
    splits keep together, so that nothing cut from one recording lands in two splits.
    """

    traj_id: str  # reference naming, e.g. "random_mdps_A_Jackal_2021-11-01_0"
    source: str  # one of SOURCES (or a custom source name)
    recording_id: str  # raw recording, relative to the raw root, "/" separated
    segment_index: int  # which cut of the recording this is (the trailing _<i> of traj_id)
    t_ns: NDArray[np.int64]  # (T,) sample times, int nanoseconds (record time; synthetic for ReCon/GO)
    xy_m: NDArray[np.float64]  # (T, 2) positions, metres
    yaw_rad: NDArray[np.float64]  # (T,) heading, radians, wrapped to (-pi, pi]
    frames_jpeg: list[bytes]  # T encoded JPEG frames, RGB
    width: int  # frame width, pixels
    height: int  # frame height, pixels
    step_scale_m: float  # the source's mean step (MEAN_STEP_M), metres per normalised unit
    duplicate_frames: int = 0  # frames whose image repeats the previous one (camera slower than rate)
    extra: dict[str, str] = field(default_factory=dict)  # free-form provenance (topics used, ...)

    def __post_init__(self) -> None:
        self.t_ns = np.asarray(self.t_ns, dtype=np.int64)
        self.xy_m = np.asarray(self.xy_m, dtype=np.float64).reshape(-1, 2)
        self.yaw_rad = np.asarray(self.yaw_rad, dtype=np.float64).reshape(-1)
        n = len(self.t_ns)
        if not (len(self.xy_m) == len(self.yaw_rad) == len(self.frames_jpeg) == n):
            raise ValueError(
                f"{self.traj_id}: t_ns, xy_m, yaw_rad and frames_jpeg must have one entry per frame "
                f"(got {n}, {len(self.xy_m)}, {len(self.yaw_rad)}, {len(self.frames_jpeg)})"
            )

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def xy_steps(self) -> NDArray[np.float64]:
        """Positions in normalised step units (metres / step_scale_m), as the LCVN paper trains on."""
        return self.xy_m / self.step_scale_m


@dataclass
class BenchmarkTrajectory:
    """One trajectory of a published split (a sub-scene of a processed trajectory) with its instructions.

    This is what the exported dataset holds per row, what the LCVN folder format holds per folder,
    and what the scorer builds its ground truth from. Poses are world-frame metres / radians; the
    scorer re-expresses them in the start frame. ``frames_jpeg`` holds only the start frame in a
    published test split without answers (then ``xy_m`` and ``yaw_rad`` are None).
    """

    id: str  # benchmark trajectory id (keeps the reference source prefix)
    source: str
    recording_id: str  # raw recording it was cut from (the split's leakage unit)
    split: str  # one of SPLITS, or "" before splitting
    xy_m: NDArray[np.float64] | None  # (T, 2)
    yaw_rad: NDArray[np.float64] | None  # (T,)
    frames_jpeg: list[bytes]  # T JPEG frames (or just the start frame when answers are withheld)
    step_scale_m: float  # the source's mean step, metres
    instructions: dict[str, str] = field(default_factory=dict)  # style -> text
    instruction_status: dict[str, str] = field(default_factory=dict)  # style -> STATUSES entry
    parent_traj_id: str = ""  # processed trajectory it was cut from
    segment_start: int = 0  # first frame index in the parent

    @property
    def has_answers(self) -> bool:
        return self.xy_m is not None and self.yaw_rad is not None
