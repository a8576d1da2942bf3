"""Wick.*, the paper's learned baseline: its re-implementation of Wickramanayake et al.'s CNN-LSTM,
from two patches of traces two traces apart to the displacement over those two steps
(docs/baselines.md).

``WickConfig`` holds the model and its training; ``Wick`` is the ``nn.Module`` built from it.
"""

from __future__ import annotations

from ..gprformer.model import parameter_count
from .config import WickConfig
from .model import Wick

__all__ = ["Wick", "WickConfig", "parameter_count"]
