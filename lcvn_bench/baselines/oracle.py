"""``oracle``: replays the ground-truth actions of each episode, from the manifest.

Not a method: the ceiling of the metrics and an end-to-end check of the scorer, which must give it
ATE = RPE = 0 and SR = 1. Its header says so (``uses_ground_truth`` in the description and extra).
"""

from __future__ import annotations

from lcvn_bench.errors import UsageError
from lcvn_bench.predictors.interface import EpisodeInput, Prediction, Predictor
from lcvn_bench.predictors.registry import register


@register
class Oracle(Predictor):
    name = "oracle"
    description = (
        "Ground-truth actions replayed from the manifest (upper bound and scorer check, not a method)."
    )
    uses_ground_truth = True
    learns_nothing = True  # it reads the answer instead

    def predict(self, episode: EpisodeInput) -> Prediction:
        if episode.gt_actions is None:
            raise UsageError(f"oracle: episode {episode.id} has no ground truth", hint="pass --manifest")
        return Prediction(actions=episode.gt_actions.copy(), stop=True)
