"""Baselines and the predictor interface the reference models use too.

Importing this package registers every baseline; ``run_baseline`` turns one into a predictions file.
"""

from lcvn_bench.baselines import (  # noqa: F401 - registers
    constant_speed,
    copy_frame,
    oracle,
    retrieval,
    standstill,
    straight,
)
from lcvn_bench.baselines.base import (
    REGISTRY,
    EpisodeInput,
    ImaginationSpec,
    ImaginationTask,
    OneStepQuery,
    Prediction,
    Predictor,
    RolloutQuery,
    TrainingSet,
    TrainingTrajectory,
    available_predictors,
    create_predictor,
    load_training,
    register,
)

__all__ = [
    "REGISTRY",
    "EpisodeInput",
    "ImaginationSpec",
    "ImaginationTask",
    "OneStepQuery",
    "Prediction",
    "Predictor",
    "RolloutQuery",
    "TrainingSet",
    "TrainingTrajectory",
    "available_predictors",
    "create_predictor",
    "load_training",
    "register",
]
