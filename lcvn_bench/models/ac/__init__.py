"""LCVN-AC: the latent actor-critic (LUMOS-derived) that navigates inside LCVN-WM."""

from lcvn_bench.models.registry import ModelEntry

MODEL = ModelEntry(
    name="lcvn-wm-ac",
    family="ac",
    predictor="lcvn_bench.models.ac.predictor:WorldModelAgentPredictor",
    trainer="lcvn_bench.models.ac.train:train",
    presets=("tiny", "full"),
    description="LCVN-WM + LCVN-AC: a latent actor-critic navigating open-loop inside the frozen world model",
    demo_checkpoint="lcvn-wm-ac-tiny",
)
