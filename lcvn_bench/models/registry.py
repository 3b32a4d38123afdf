"""Named reference models, and ``package.module:Class`` predictors.

Each model family is a sub-package of ``lcvn_bench.models`` whose ``__init__`` declares
``MODEL = ModelEntry(...)`` with dotted paths only (importing it stays light); the registry finds
them by listing the sub-packages, so a new family needs no edit here. An entry names:

- ``predictor``: a ``lcvn_bench.predictors.interface.Predictor`` subclass whose ``Config`` has a
  ``checkpoint`` field; ``lcvn-bench predict --model NAME`` runs it;
- ``trainer``: ``train(dataset, out, *, preset, split, options, train) -> TrainResult``;
  ``lcvn-bench train FAMILY`` calls it (``options``: KEY=VALUE strings of the model config);
- ``presets``: the preset names ``--preset`` accepts.

``--model`` also takes ``package.module:Class`` (any importable ``Predictor`` subclass), so a
researcher's own model runs through the same predict path (docs/models.md has an example).
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import Any

from lcvn_bench.errors import UsageError


@dataclass(frozen=True)
class ModelEntry:
    name: str  # "lcvn-wm": the name predict --model takes
    family: str  # "wm": the name train takes
    predictor: str  # "lcvn_bench.models.wm.predictor:WorldModelPredictor"
    trainer: str  # "lcvn_bench.models.wm.train:train"
    presets: tuple[str, ...]
    description: str
    demo_checkpoint: str = ""  # bundled checkpoint folder name ("" = none)


def load_object(spec: str) -> Any:
    """The object named ``package.module:Attr`` (one clear error when it is not importable)."""
    mod, sep, attr = spec.partition(":")
    if not sep or not mod or not attr:
        raise UsageError(f"{spec!r} is not package.module:Name")
    try:
        obj: Any = importlib.import_module(mod)
    except ImportError as exc:
        raise UsageError(
            f"cannot import {mod} ({exc})", hint="is the package installed / on PYTHONPATH?"
        ) from exc
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise UsageError(f"{mod} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def known_models() -> dict[str, ModelEntry]:
    """name -> entry of every model family under ``lcvn_bench.models``."""
    import lcvn_bench.models as pkg

    out: dict[str, ModelEntry] = {}
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if not info.ispkg or info.name in ("common", "checkpoints"):
            continue
        entry = getattr(importlib.import_module(f"{pkg.__name__}.{info.name}"), "MODEL", None)
        if isinstance(entry, ModelEntry):
            out[entry.name] = entry
    return out


def model_by_family(family: str) -> ModelEntry:
    models = known_models()
    for e in models.values():
        if e.family == family or e.name == family:
            return e
    fams = ", ".join(sorted(e.family for e in models.values()))
    raise UsageError(f"unknown model family {family!r}", hint=f"choose one of {fams}")


def resolve_predictor(model: str) -> tuple[type, ModelEntry | None]:
    """(predictor class, its entry or None) for a registered name or ``package.module:Class``."""
    from lcvn_bench.predictors.interface import Predictor

    if ":" in model:
        cls = load_object(model)
        if not (isinstance(cls, type) and issubclass(cls, Predictor)):
            raise UsageError(f"{model} is not a subclass of lcvn_bench.predictors.interface.Predictor")
        return cls, None
    models = known_models()
    if model not in models:
        raise UsageError(
            f"unknown model {model!r}",
            hint=f"choose one of {', '.join(sorted(models)) or 'none'}, or pass package.module:Class",
        )
    entry = models[model]
    return load_object(entry.predictor), entry
