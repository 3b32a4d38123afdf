"""Run a model (a registered name or ``package.module:Class``) over a split: predictions.jsonl.

The same path as the baselines (``predictors.runner.run_predictor``): the same episodes, imagination
queries, frame files and header; only the predictor differs. ``checkpoint`` fills the predictor
config's ``checkpoint`` field when it has one.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from lcvn_bench.errors import UsageError


def make_predictor(
    model: str, checkpoint: str | None = None, options: Mapping[str, Any] | None = None
) -> Any:
    """The predictor instance for ``model`` with ``options`` (strings allowed) and ``checkpoint``."""
    from dataclasses import fields

    from lcvn_bench.models.registry import resolve_predictor
    from lcvn_bench.predictors.options import parse_config

    cls: Any
    cls, _entry = resolve_predictor(model)
    opts = dict(options or {})
    names = {f.name for f in fields(cls.Config)}
    if checkpoint is not None:
        if "checkpoint" not in names:
            raise UsageError(f"{model} takes no checkpoint (its Config has no 'checkpoint' field)")
        opts["checkpoint"] = checkpoint
    return cls(parse_config(cls.Config, opts, what=cls.name))


def run_model(
    model: str,
    dataset: str | Path,
    split: str,
    out: str | Path,
    *,
    checkpoint: str | None = None,
    options: Mapping[str, Any] | None = None,
    manifest: str | Path | None = None,
    train_split: str = "train",
) -> Path:
    """Write ``out`` (predictions.jsonl, frames in ``<stem>.frames/``) for ``model`` on ``split``."""
    from lcvn_bench.models.registry import resolve_predictor
    from lcvn_bench.predictors.runner import run_predictor
    from lcvn_bench.scoring.heldout import checkpoint_record

    pred = make_predictor(model, checkpoint, options)
    ref = getattr(pred.config, "checkpoint", None)
    entry = resolve_predictor(model)[1]
    # what the checkpoint learned from (None: a checkpoint without a record, reported as unknown)
    trained_on = checkpoint_record(ref, entry.demo_checkpoint if entry else "") if ref else None
    return run_predictor(
        pred, dataset, split, out, manifest=manifest, train_split=train_split, trained_on=trained_on
    )
