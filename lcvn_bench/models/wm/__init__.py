"""LCVN-WM: the language-conditioned diffusion world model (LDiT + diffusion forcing)."""

from lcvn_bench.models.registry import ModelEntry

MODEL = ModelEntry(
    name="lcvn-wm",
    family="wm",
    predictor="lcvn_bench.models.wm.predictor:WorldModelPredictor",
    trainer="lcvn_bench.models.wm.train:train",
    presets=("tiny", "S", "B", "L", "XL"),
    description="LCVN-WM: LDiT world model (diffusion forcing, v-prediction, per-frame DDIM)",
    demo_checkpoint="lcvn-wm-tiny",
)
