"""The predictor interface: what a predictor sees of an episode and what it returns.

A predictor sees one episode at a time (``EpisodeInput``: the start frame, the instruction, its style
and the source dataset) and returns a ``Prediction``: agent-frame actions (L, 3) in metres / radians,
whether it stopped, and, when the run declares imagination, the imagined 256x256 RGB frames for the
teacher-forced one-step queries and the open-loop rollout of scoring.md / the protocol.

What a predictor never sees: the episode's ground-truth poses or its length. The only exception is
a predictor that declares ``uses_ground_truth`` (the oracle, an upper bound and a scorer check): the
runner then fills ``EpisodeInput.gt_actions``. Imagination queries carry GT frames and GT actions by
design (teacher forcing), but only the frames a query is allowed to condition on.

Every predictor is asked for its actions on every episode, whatever part of the split the episode
belongs to. A predictor that imagines gets an ``ImaginationTask`` on every episode; where the
episode has nothing to imagine (the navigation part of a split published without answers) the
task's queries are empty, so the predictor returns its navigation and no frames.
"""

from __future__ import annotations

import io
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from lcvn_bench.errors import ConfigError, UsageError

F64 = NDArray[np.float64]
U8 = NDArray[np.uint8]


@dataclass(frozen=True)
class ImaginationSpec:
    """The header's ``imagination`` block: context size k, whether one-step frames are given, rollout n."""

    context_frames: int = 4
    one_step: bool = True
    rollout_steps: int = 8

    def __post_init__(self) -> None:
        if not 1 <= self.context_frames <= 4:
            raise ConfigError(f"context_frames must be in 1..4 (got {self.context_frames})")
        if self.rollout_steps < 1:
            raise ConfigError(f"rollout_steps must be >= 1 (got {self.rollout_steps})")

    def header(self) -> dict[str, Any]:
        return {
            "context_frames": self.context_frames,
            "one_step": self.one_step,
            "rollout_steps": self.rollout_steps,
        }


@dataclass(frozen=True)
class OneStepQuery:
    """Predict GT frame ``t`` from GT frames t-k..t-1 and GT action a_{t-1} (teacher forced)."""

    t: int
    context: U8  # (k, 256, 256, 3) GT frames t-k..t-1, oldest first
    action: F64  # (3,) GT agent-frame action a_{t-1}: dx, dy (m), dyaw (rad)


@dataclass(frozen=True)
class RolloutQuery:
    """Imagine the rollout targets recursively from the context, feeding back the model's frames.

    With s the protocol's first target (lcvn-v2: s = k_max = 4; lcvn-v1: s = k), the context is GT
    frames s-k..s-1 and entry i (1-based) of the answer is GT index s-1+i, produced with GT action
    a_{s-2+i} (``lcvn_bench.scoring.targets``).
    """

    context: U8  # (k, 256, 256, 3) GT frames s-k..s-1
    actions: F64  # (entries, 3) GT actions a_{s-1} ..


@dataclass(frozen=True)
class ImaginationTask:
    """The imagination queries of one episode (``rollout`` is None when it has no target)."""

    spec: ImaginationSpec
    one_step: tuple[OneStepQuery, ...]
    rollout: RolloutQuery | None


@dataclass(frozen=True)
class EpisodeInput:
    """What a predictor sees of one episode."""

    id: str  # "<trajectory_id>#<style>"
    trajectory_id: str
    source: str  # source dataset (records.SOURCES, or a custom name)
    style: str  # records.STYLES
    instruction: str
    start_frame_jpeg: bytes | None  # the start observation as stored (JPEG); None if unavailable
    imagination: ImaginationTask | None = None
    gt_actions: F64 | None = None  # only for predictors with uses_ground_truth (the oracle)

    def start_frame_rgb(self) -> U8:
        """The start frame decoded to an (H, W, 3) uint8 RGB array."""
        if self.start_frame_jpeg is None:
            raise UsageError(f"episode {self.id} has no start frame")
        return decode_rgb(self.start_frame_jpeg)


@dataclass
class Prediction:
    """What a predictor returns for one episode."""

    actions: F64  # (L, 3) agent-frame dx, dy (m), dyaw (rad); the stop step is not included
    stop: bool = True
    one_step: dict[int, U8] | None = None  # GT index t -> (256, 256, 3) uint8 frame
    rollout: list[U8] | None = None  # one frame per RolloutQuery action (targets: scoring.targets)
    extra: dict[str, Any] = field(default_factory=dict)  # written to the episode's "extra"

    def __post_init__(self) -> None:
        self.actions = np.asarray(self.actions, dtype=np.float64).reshape(-1, 3)


@dataclass(frozen=True)
class TrainingTrajectory:
    """One training trajectory as the baselines use it: start-frame poses, actions, instructions."""

    id: str
    source: str
    xy_m: F64  # (T, 2) in the start pose's frame
    yaw_rad: F64  # (T,) in the start pose's frame
    actions: F64  # (T-1, 3) agent-frame actions
    instructions: dict[str, str]  # style -> text (non-empty only)

    @property
    def n_steps(self) -> int:
        return len(self.actions)


@dataclass(frozen=True)
class TrainingSet:
    """The usable training trajectories (id order) and the rows skipped, with the reason for each."""

    trajectories: tuple[TrainingTrajectory, ...]
    skipped: tuple[tuple[str, str], ...] = ()  # (row id, reason)
    dataset: str = ""


# --------------------------------------------------------------------------------------------------
# The interface


class Predictor(ABC):
    """Base class of every predictor. Subclasses set ``name``/``description`` and a frozen ``Config``."""

    name: ClassVar[str]
    description: ClassVar[str]
    #: True when ``fit`` needs the training split.
    needs_training: ClassVar[bool] = False
    #: True when the predictor reads ``EpisodeInput.gt_actions`` (the oracle only).
    uses_ground_truth: ClassVar[bool] = False
    #: True when the predictor answers imagination queries.
    imagines: ClassVar[bool] = False
    #: Trajectories or frames beyond the LCVN training split (pretrained encoders are named instead).
    uses_external_data: ClassVar[bool] = False
    #: True when it learns from no trajectory at all (its training record is then empty). Otherwise
    #: the record comes from the split ``fit`` reads or the checkpoint; without one it is unknown.
    learns_nothing: ClassVar[bool] = False
    #: The board tracks it competes in (``navigation``, ``imagination``); None: navigation, plus
    #: imagination when it imagines. An imagination-only method's poses are not ranked.
    tracks: ClassVar[tuple[str, ...] | None] = None

    @dataclass(frozen=True)
    class Config:
        pass

    def __init__(self, config: Any = None) -> None:
        self.config: Any = config if config is not None else type(self).Config()

    def fit(self, train: TrainingSet) -> None:  # noqa: B027 - optional hook
        """Learn from the training split (optional)."""

    def prepare(self, episodes: Sequence[EpisodeInput]) -> None:  # noqa: B027 - optional hook
        """Called once with every episode (without imagination queries) before ``predict``: batch work."""

    def imagination_spec(self) -> ImaginationSpec | None:
        """The header's imagination block, or None when the predictor does not imagine."""
        return None

    @abstractmethod
    def predict(self, episode: EpisodeInput) -> Prediction:
        """Actions (and frames, when imagination is declared) for one episode."""

    def competes_in(self) -> list[str]:
        """The header's ``method.tracks``."""
        if self.tracks is not None:
            return list(self.tracks)
        return ["navigation"] + (["imagination"] if self.imagination_spec() is not None else [])

    def method(self) -> dict[str, Any]:
        """The header's ``method`` block (the run adds ``tracks`` and ``trained_on``)."""
        return {
            "name": self.name,
            "team": "lcvn-bench",
            "authors": None,
            "contact": None,
            "url": None,
            "paper": None,
            "description": self.description,
            "uses_external_data": self.uses_external_data,
        }

    def header_extra(self) -> dict[str, Any]:
        """What the header's ``extra`` records about this run: the resolved config and fitted statistics."""
        return {"config": config_dict(self.config)}


def config_dict(config: Any) -> dict[str, Any]:
    return {f.name: getattr(config, f.name) for f in fields(config)} if config is not None else {}


# --------------------------------------------------------------------------------------------------
# Images


def decode_rgb(jpeg: bytes) -> U8:
    """Decode an encoded image (JPEG, PNG) to (H, W, 3) uint8 RGB."""
    from PIL import Image

    with Image.open(io.BytesIO(jpeg)) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8)


def resize_256(jpeg: bytes) -> U8:
    """A stored frame as the protocol's GT image (the scorer's own conversion, so both agree)."""
    from lcvn_bench.scoring.images import gt_frame_u8

    return gt_frame_u8(jpeg)
