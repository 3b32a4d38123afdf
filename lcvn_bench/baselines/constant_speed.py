"""``constant-speed``: repeat the training split's mean action for its median length.

The control a learned agent has to beat: it knows the data's speed, drift and length but sees
neither the start frame nor the instruction. The mean action is the mean of every training step's
agent-frame [dx, dy, dyaw] (so it keeps the split's average turning, unlike ``straight``, which
drives straight at the mean step length); the length is the median number of steps per training
trajectory. With ``per_source`` (the default, as ``straight``) both come from the episode's own
source, falling back to the pooled statistics for a source absent from the training split.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from lcvn_bench.errors import UsageError
from lcvn_bench.predictors.interface import EpisodeInput, Prediction, Predictor, TrainingSet
from lcvn_bench.predictors.registry import register

POOLED = "*"


@dataclass(frozen=True)
class ActionStats:
    mean_action: tuple[float, float, float]  # dx, dy (m), dyaw (rad) per step
    median_steps: int
    n_trajectories: int


def action_stats(train: TrainingSet) -> dict[str, ActionStats]:
    """Mean action and median step count per training source, plus the pooled ``"*"`` entry."""
    groups: dict[str, list[np.ndarray]] = {}
    for t in train.trajectories:
        for key in (t.source, POOLED):
            groups.setdefault(key, []).append(np.asarray(t.actions, dtype=np.float64).reshape(-1, 3))
    out = {}
    for source, acts in sorted(groups.items()):
        lengths = np.array([len(a) for a in acts])
        mean = np.concatenate(acts).mean(axis=0)
        out[source] = ActionStats(
            mean_action=(float(mean[0]), float(mean[1]), float(mean[2])),
            # an even count's median can be x.5: round half up, as straight does
            median_steps=int(np.floor(np.median(lengths) + 0.5)),
            n_trajectories=len(acts),
        )
    return out


@register
class ConstantSpeed(Predictor):
    name = "constant-speed"
    description = (
        "Repeats the training split's mean action (dx, dy, dyaw) for the training split's median "
        "number of steps, per source (pooled over sources for a source not in training); "
        "it ignores the start frame and the instruction."
    )
    needs_training = True

    @dataclass(frozen=True)
    class Config:
        per_source: bool = True  # statistics of the episode's source (else pooled over all sources)

    def __init__(self, config: Any = None) -> None:
        super().__init__(config)
        self.stats: dict[str, ActionStats] = {}

    def fit(self, train: TrainingSet) -> None:
        self.stats = action_stats(train)

    def stats_for(self, source: str) -> ActionStats:
        if not self.stats:
            raise UsageError("constant-speed: fit() was not called with the training split")
        if self.config.per_source and source in self.stats:
            return self.stats[source]
        return self.stats[POOLED]

    def predict(self, episode: EpisodeInput) -> Prediction:
        s = self.stats_for(episode.source)
        actions = np.tile(np.asarray(s.mean_action), (s.median_steps, 1))
        return Prediction(actions=actions, stop=True)

    def header_extra(self) -> dict[str, Any]:
        extra = super().header_extra()
        extra["train_stats"] = {
            k: {
                "mean_action": list(v.mean_action),
                "median_steps": v.median_steps,
                "n_trajectories": v.n_trajectories,
            }
            for k, v in self.stats.items()
        }
        return extra
