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

from lcvn_bench.baselines.straight import POOLED, PerSourceStats
from lcvn_bench.predictors.interface import EpisodeInput, Prediction, TrainingSet
from lcvn_bench.predictors.registry import register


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
class ConstantSpeed(PerSourceStats):
    name = "constant-speed"
    description = (
        "Repeats the training split's mean action (dx, dy, dyaw) for the training split's median "
        "number of steps, per source (pooled over sources for a source not in training); "
        "it ignores the start frame and the instruction."
    )

    def statistics(self, train: TrainingSet) -> dict[str, ActionStats]:
        return action_stats(train)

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
