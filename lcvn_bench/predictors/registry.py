"""The registry of named predictors: ``@register`` adds a class under its ``name``."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from lcvn_bench.errors import UsageError
from lcvn_bench.predictors.interface import Predictor
from lcvn_bench.predictors.options import parse_config

P = TypeVar("P", bound=type[Predictor])

#: name -> predictor class, filled by ``register`` (importing ``lcvn_bench.baselines`` registers those).
REGISTRY: dict[str, type[Predictor]] = {}


def register(cls: P) -> P:
    """Class decorator adding a predictor to the registry under its ``name``."""
    if cls.name in REGISTRY and REGISTRY[cls.name] is not cls:
        raise ValueError(f"predictor name {cls.name!r} registered twice")
    REGISTRY[cls.name] = cls
    return cls


def available_predictors() -> list[str]:
    from lcvn_bench import baselines  # noqa: F401 - importing the package registers the baselines

    return sorted(REGISTRY)


def create_predictor(name: str, options: Mapping[str, Any] | None = None) -> Predictor:
    """Instantiate a registered predictor, building its ``Config`` from ``options`` (strings allowed)."""
    names = available_predictors()
    if name not in REGISTRY:
        raise UsageError(f"unknown predictor {name!r}", hint=f"choose one of {', '.join(names)}")
    cls = REGISTRY[name]
    return cls(parse_config(cls.Config, options or {}, what=name))
