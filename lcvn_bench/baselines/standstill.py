"""``stand-still``: stop at once (L = 0). The floor every method must beat.

Under the ``hold`` length policy its ATE is the RMS distance of the GT positions from the start, and it
succeeds exactly on the episodes whose goal lies within s̄ of the start.
"""

from __future__ import annotations

import numpy as np

from lcvn_bench.predictors.interface import EpisodeInput, Prediction, Predictor
from lcvn_bench.predictors.registry import register


@register
class StandStill(Predictor):
    name = "stand-still"
    description = "Predicts no motion: zero actions, stop at the start pose."
    learns_nothing = True

    def predict(self, episode: EpisodeInput) -> Prediction:
        return Prediction(actions=np.zeros((0, 3)), stop=True)
