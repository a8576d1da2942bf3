"""The learned baselines by name: what ``train gprformer|wick`` builds, and what a run names.

A displacement model here is an ``nn.Module`` with a ``config`` (a ``TrainingConfig``
subclass) that says ``window`` (the traces a sample holds), ``span`` (the steps at the end of
the window its prediction covers) and ``samples``; ``forward(bscan)`` takes
``(batch, window, samples)`` and returns the displacement ``(batch,)``, or ``(mean, log_var)``
for a heteroscedastic model. A user's own model that keeps this contract trains and evaluates
with the same loop (docs/baselines.md).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from torch import nn

from ..errors import ParameterError
from .config import TrainingConfig


@dataclass(frozen=True)
class ModelKind:
    """One trainable baseline: its name on the command line, its title in tables, its classes."""

    name: str
    title: str
    module: str
    """Where ``config`` and ``model`` live (imported on first use)."""
    config: str
    model: str

    @property
    def config_class(self) -> type[TrainingConfig]:
        return getattr(importlib.import_module(self.module), self.config)

    @property
    def model_class(self) -> type[nn.Module]:
        return getattr(importlib.import_module(self.module), self.model)

    def configure(self, values: Mapping[str, Any] | None = None, **overrides: Any) -> TrainingConfig:
        """The model's config from a table (``from_dict``: checked key by key), then ``overrides``."""
        table = dict(values or {})
        table.update({k: v for k, v in overrides.items() if v is not None})
        return self.config_class.from_dict(table)

    def build(self, config: TrainingConfig) -> nn.Module:
        if not isinstance(config, self.config_class):
            raise ParameterError("config", f"must be a {self.config_class.__name__}, not {type(config).__name__}")
        return self.model_class(config)


MODELS: dict[str, ModelKind] = {
    "gprformer": ModelKind("gprformer", "GPRFormer", f"{__package__}.gprformer", "GPRFormerConfig", "GPRFormer"),
    "wick": ModelKind("wick", "Wick.*", f"{__package__}.wick", "WickConfig", "Wick"),
}


def model_kind(name: str) -> ModelKind:
    """The baseline called ``name`` (``gprformer``, ``wick``)."""
    if name not in MODELS:
        raise ParameterError("model", f"must be one of {', '.join(MODELS)}, not {name!r}")
    return MODELS[name]
