"""``copy-last-frame``: the imagination floor. Every imagined frame is the last context frame.

One-step: frame t is GT frame t-1 (the newest of its k context frames). Rollout: the model's own
frames are fed back, so every entry is GT frame k-1. Navigation: it does not move (the stand-still
actions), so its navigation numbers equal stand-still's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lcvn_bench.errors import UsageError
from lcvn_bench.predictors.interface import EpisodeInput, ImaginationSpec, Prediction, Predictor
from lcvn_bench.predictors.registry import register


@register
class CopyLastFrame(Predictor):
    name = "copy-last-frame"
    description = (
        "Imagination floor: every imagined frame is the last context frame (256x256); "
        "navigation: no motion, like stand-still."
    )
    imagines = True
    learns_nothing = True
    tracks = ("imagination",)  # its navigation is stand-still's: not a navigation method

    @dataclass(frozen=True)
    class Config:
        context_frames: int = 4  # k, as the paper's Diamond / NWM / LCVN-WM rows
        one_step: bool = True
        rollout_steps: int = 8  # the leaderboard's @8

    def imagination_spec(self) -> ImaginationSpec:
        c = self.config
        return ImaginationSpec(
            context_frames=c.context_frames, one_step=c.one_step, rollout_steps=c.rollout_steps
        )

    def predict(self, episode: EpisodeInput) -> Prediction:
        task = episode.imagination
        if task is None:
            raise UsageError(f"copy-last-frame: episode {episode.id} has no imagination queries")
        one_step = {q.t: q.context[-1] for q in task.one_step} if task.spec.one_step else None
        rollout = None
        if task.rollout is not None:
            last = task.rollout.context[-1]
            rollout = [last for _ in range(len(task.rollout.actions))]
        return Prediction(actions=np.zeros((0, 3)), stop=True, one_step=one_step, rollout=rollout)
