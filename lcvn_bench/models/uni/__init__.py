"""LCVN-Uni: one autoregressive model that predicts the next action and the next observation."""

from lcvn_bench.models.registry import ModelEntry

MODEL = ModelEntry(
    name="lcvn-uni",
    family="uni",
    predictor="lcvn_bench.models.uni.predictor:UniPredictor",
    trainer="lcvn_bench.models.uni.train:train",
    presets=("tiny",),
    description="LCVN-Uni: causal transformer over bin, word and VQ tokens (next action + next frame)",
    demo_checkpoint="lcvn-uni-tiny",
)
