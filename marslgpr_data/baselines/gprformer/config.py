"""``GPRFormerConfig``: every number and switch of the GPRFormer model and of its training.

The defaults are the paper's model (section III-B) and its training (section V-A); where the
paper gives no value the choice is marked *not in the paper* and explained in docs/baselines.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

from ...errors import ParameterError
from ...sensors import is_number
from ..config import TrainingConfig, _whole

Pooling = Literal["dual", "mean"]
POOLINGS: tuple[str, ...] = ("dual", "mean")


@dataclass(frozen=True)
class GPRFormerConfig(TrainingConfig):
    """The GPRFormer model and its training, defaults from the MarsLGPR paper.

    Each ablation of the paper's Table V is one switch here: ``encoder=False`` (no linear
    encoder), ``dropout=0.0`` (no dropout), ``pooling="mean"`` (no sequence pooling),
    ``layers=1, heads=1`` (one layer, one head), ``alpha=0.7`` (alpha frozen, Fig. 7) and
    ``window`` (the k of Fig. 6), and the B-scan-filter ablation is the training's
    ``filters=None``. The training's fields are ``TrainingConfig``'s.

    ``samples`` and ``window`` must match the data (``SequenceDataset.samples`` and
    ``.window``): 200 samples a trace on MarsLGPR, 201 on CMU-GPR.
    """

    NAME: ClassVar[str] = "GPRFormer"

    # --- the input
    samples: int = 200
    """Samples a GPR trace (the token length before the encoder); from the data, never assumed."""
    window: int = 10
    """k, the traces a window (one token each); the paper's k = 10."""

    # --- the model
    encoder: bool = True
    """A linear encoder from ``samples`` to ``width`` a trace; False (ablation): the tokens are the
    raw traces, of width ``samples``, and ``heads`` must divide ``samples``."""
    width: int = 256
    """Token width after the encoder (the paper's 256); unused when ``encoder`` is False."""
    layers: int = 6
    """Transformer encoder layers (pre-norm, GELU)."""
    heads: int = 4
    """Attention heads a layer; must divide the token width (``token_width``)."""
    mlp_ratio: float = 3.0
    """Feed-forward hidden width over the token width (3.0: 768 for 256)."""
    dropout: float = 0.1
    """One rate for every dropout: after the positional embedding, in attention, in the
    feed-forward networks and in the regression head (the paper's p = 0.1; 0 is the ablation)."""
    pooling: Pooling = "dual"
    """``"dual"``: the paper's dual sequence pooling; ``"mean"`` (ablation): the plain mean of the
    post-transformer tokens, no pooling layers and no alpha."""
    alpha: float | None = None
    """None: alpha is learned, from ``alpha_init``; a value in [0, 1]: frozen at it (Fig. 7)."""
    alpha_init: float = 0.5
    """Where a learned alpha starts (*not in the paper*: 0.5, no side preferred; the paper's
    learned alpha ends at 0.701)."""
    head_hidden: int = 128
    """Hidden width of the two-layer regression head (*not in the paper*)."""

    # --- its training (the rest is TrainingConfig's)
    epochs: int = 100
    """*Not in the paper* for GPRFormer (its Wick.* ran 250 epochs on CMU-GPR, 60 on MarsLGPR)."""
    learning_rate: float = 1e-4
    """*Not in the paper* for GPRFormer: 1e-4, the rate it gives for its other learned baseline
    (Wick.*), trained the same way (Adam, MSE)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not isinstance(self.encoder, bool):
            raise ParameterError("encoder", f"must be True or False, not {self.encoder!r}")
        for name, least in (
            ("samples", 1),
            ("window", 2),
            ("width", 1),
            ("layers", 1),
            ("heads", 1),
            ("head_hidden", 1),
        ):
            value = getattr(self, name)
            if not _whole(value):
                raise ParameterError(name, f"must be a whole number, not {value!r}")
            if value < least:
                raise ParameterError(name, f"must be at least {least}, not {value}")
        for name in ("mlp_ratio", "dropout", "alpha_init"):
            value = getattr(self, name)
            if not is_number(value) or not math.isfinite(value):
                raise ParameterError(name, f"must be a finite number, not {value!r}")
        if self.alpha is not None and (not is_number(self.alpha) or not math.isfinite(self.alpha)):
            raise ParameterError("alpha", f"must be None (learned) or a number in [0, 1], not {self.alpha!r}")

        width = self.token_width
        if self.heads > width or width % self.heads:
            where = "the width" if self.encoder else "samples (the token width without the encoder)"
            divisors = [h for h in range(1, width + 1) if width % h == 0]
            raise ParameterError(
                "heads",
                f"must divide {where}, {width}, not {self.heads}; heads that do: {', '.join(map(str, divisors))}",
            )
        if not self.mlp_ratio > 0:
            raise ParameterError("mlp_ratio", f"must be positive, not {self.mlp_ratio:g}")
        if self.ffn_hidden < 1:
            raise ParameterError("mlp_ratio", f"gives no feed-forward width ({width} x {self.mlp_ratio:g} < 1)")
        if not 0 <= self.dropout < 1:
            raise ParameterError("dropout", f"must be in [0, 1), not {self.dropout:g}")
        if self.pooling not in POOLINGS:
            raise ParameterError("pooling", f"must be one of {', '.join(POOLINGS)}, not {self.pooling!r}")
        if self.alpha is not None:
            if not 0 <= self.alpha <= 1:
                raise ParameterError("alpha", f"must be in [0, 1] (or None: learned), not {self.alpha:g}")
            if self.pooling != "dual":
                raise ParameterError(
                    "alpha", f"weighs the dual pooling: it means nothing with pooling {self.pooling!r}"
                )
        if not 0 <= self.alpha_init <= 1:
            raise ParameterError("alpha_init", f"must be in [0, 1], not {self.alpha_init:g}")

    @property
    def span(self) -> int:
        """Steps the prediction covers: from the window's first trace to its last, ``window - 1``."""
        return self.window - 1

    @property
    def token_width(self) -> int:
        """d, the width of a token through the transformer: ``width``, or ``samples`` without encoder."""
        return self.width if self.encoder else self.samples

    @property
    def ffn_hidden(self) -> int:
        """The feed-forward networks' hidden width, ``int(token_width * mlp_ratio)`` (as CCT)."""
        return int(self.token_width * self.mlp_ratio)

    @property
    def alpha_learned(self) -> bool:
        """Whether alpha is a trained parameter (dual pooling, ``alpha`` None)."""
        return self.pooling == "dual" and self.alpha is None
