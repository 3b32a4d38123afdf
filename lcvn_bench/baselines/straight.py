"""``straight``: drive straight ahead at the training split's mean step for its median length.

Both statistics come from the training split: the mean step length (metres per step, pooled over all
steps) and the median number of steps per trajectory. With ``per_source`` (the default) they are
taken over the training trajectories of the episode's own source, because sources differ by a factor
of six in step size (GO Stanford 0.12 m, TartanDrive 0.72 m) and in length; a source absent from the
training split (TartanDrive in val_unseen) falls back to the pooled statistics over all sources. The
source of an episode is part of what every predictor sees, so this uses no test-time ground truth.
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
class StepStats:
    mean_step_m: float
    median_steps: int
    n_trajectories: int


def step_stats(train: TrainingSet) -> dict[str, StepStats]:
    """Mean step length and median step count per training source, plus the pooled ``"*"`` entry."""
    groups: dict[str, list[np.ndarray]] = {}
    for t in train.trajectories:
        groups.setdefault(t.source, []).append(np.linalg.norm(t.actions[:, :2], axis=1))
        groups.setdefault(POOLED, []).append(np.linalg.norm(t.actions[:, :2], axis=1))
    out = {}
    for source, steps in sorted(groups.items()):
        lengths = np.array([len(s) for s in steps])
        out[source] = StepStats(
            mean_step_m=float(np.concatenate(steps).mean()),
            # An even count's median can be x.5: round half up, so a tie never shortens the path.
            median_steps=int(np.floor(np.median(lengths) + 0.5)),
            n_trajectories=len(steps),
        )
    return out


class PerSourceStats(Predictor):
    """A baseline that fits statistics per training source (``statistics``, with the pooled ``"*"``
    entry) and predicts from its episode's source's, or the pooled ones for a source not in training."""

    needs_training = True

    @dataclass(frozen=True)
    class Config:
        per_source: bool = True  # statistics of the episode's source (else pooled over all sources)

    def __init__(self, config: Any = None) -> None:
        super().__init__(config)
        self.stats: dict[str, Any] = {}

    def statistics(self, train: TrainingSet) -> dict[str, Any]:
        raise NotImplementedError

    def fit(self, train: TrainingSet) -> None:
        self.stats = self.statistics(train)

    def stats_for(self, source: str) -> Any:
        if not self.stats:
            raise UsageError(f"{self.name}: fit() was not called with the training split")
        if self.config.per_source and source in self.stats:
            return self.stats[source]
        return self.stats[POOLED]


@register
class Straight(PerSourceStats):
    name = "straight"
    description = (
        "Drives straight ahead (no turning) at the training split's mean step for the training split's "
        "median number of steps, per source (pooled over sources for a source not in training)."
    )

    def statistics(self, train: TrainingSet) -> dict[str, StepStats]:
        return step_stats(train)

    def predict(self, episode: EpisodeInput) -> Prediction:
        s = self.stats_for(episode.source)
        actions = np.zeros((s.median_steps, 3))
        actions[:, 0] = s.mean_step_m
        return Prediction(actions=actions, stop=True)

    def header_extra(self) -> dict[str, Any]:
        extra = super().header_extra()
        extra["train_stats"] = {
            k: {
                "mean_step_m": v.mean_step_m,
                "median_steps": v.median_steps,
                "n_trajectories": v.n_trajectories,
            }
            for k, v in self.stats.items()
        }
        return extra
