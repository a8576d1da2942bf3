"""GPRFormer, the paper's model: a compact transformer from a window of GPR traces to the
displacement over it (section III-B of the MarsLGPR paper; docs/baselines.md).

``GPRFormerConfig`` holds the model and its training, every ablation of the paper a switch;
``GPRFormer`` is the ``nn.Module`` built from it.
"""

from __future__ import annotations

from .config import GPRFormerConfig
from .model import GPRFormer, SequencePool, parameter_count

__all__ = ["GPRFormer", "GPRFormerConfig", "SequencePool", "parameter_count"]
