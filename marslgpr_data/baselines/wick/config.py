"""``WickConfig``: every number and switch of the Wick.* model and of its training.

Wick.* is the MarsLGPR paper's re-implementation of Wickramanayake et al.'s CNN-LSTM. The paper
gives the input (two patches of 200 traces, two traces apart: 202 traces before the first
prediction) and the training (learning rate 1e-4, MSE, Adam, batch 100, 60 epochs on
MarsLGPR); neither paper gives layer sizes, so the sizes here are *not in the paper* and
docs/baselines.md explains each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

from ...errors import ParameterError
from ...sensors import is_number
from ..config import TrainingConfig, _whole


@dataclass(frozen=True)
class WickConfig(TrainingConfig):
    """The Wick.* model and its training, defaults from the MarsLGPR paper where it gives them.

    A sample is a window of ``window = patch + offset`` consecutive traces; patch A is its
    first ``patch`` traces, patch B the ``patch`` traces ``offset`` later (its last ones). The
    prediction is the displacement over the window's last ``span = offset`` steps, from trace
    ``patch - 1`` to trace ``patch + offset - 1``.

    ``samples`` must match the data (``SequenceDataset.samples``): 200 samples a trace on
    MarsLGPR, 201 on CMU-GPR; the dataset's ``window`` must be this config's ``window``.
    """

    NAME: ClassVar[str] = "Wick.*"

    # --- the input
    samples: int = 200
    """Samples a GPR trace (a patch's height in the CNN); from the data, never assumed."""
    patch: int = 200
    """Traces a patch (the paper's 200)."""
    offset: int = 2
    """Traces from patch A's first to patch B's first (the paper's 2); also the steps predicted."""

    # --- the model (*not in the paper*: docs/baselines.md)
    channels: int = 8
    """Channels of the first convolution block; each further block doubles them."""
    blocks: int = 4
    """Convolution blocks of the patch encoder: a 7 x 7 convolution of stride 4 first, then 3 x 3
    ones of stride 2, each followed by batch norm and ReLU."""
    pooled: int = 4
    """Side of the grid the last feature map is averaged to (adaptive average pooling)."""
    embedding: int = 128
    """Width of a patch's embedding, the LSTM's input."""
    hidden: int = 128
    """The LSTM's hidden width."""
    head_hidden: int = 64
    """Hidden width of the two-layer regression head."""
    dropout: float = 0.1
    """Dropout in the regression head (between its two layers)."""

    # --- its training (the rest is TrainingConfig's)
    batch_size: int = 100
    """The paper's batch of 100 for Wick.*."""
    learning_rate: float = 1e-4
    """The paper's 1e-4 for Wick.*."""
    lr_schedule: str = "constant"
    """Constant: the paper gives Wick.* one learning rate, 1e-4, and the linear scheduler only for
    GPRFormer."""
    epochs: int = 60
    """The paper's 60 epochs for Wick.* on MarsLGPR ("after which the MSE loss was no longer
    reduced"); it ran 250 on CMU-GPR."""

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in (
            "samples",
            "patch",
            "offset",
            "channels",
            "blocks",
            "pooled",
            "embedding",
            "hidden",
            "head_hidden",
        ):
            value = getattr(self, name)
            if not _whole(value):
                raise ParameterError(name, f"must be a whole number, not {value!r}")
            if value < 1:
                raise ParameterError(name, f"must be at least 1, not {value}")
        if not is_number(self.dropout) or not math.isfinite(self.dropout):
            raise ParameterError("dropout", f"must be a finite number, not {self.dropout!r}")
        if not 0 <= self.dropout < 1:
            raise ParameterError("dropout", f"must be in [0, 1), not {self.dropout:g}")
        height, width = self.feature_map
        for name, size, side in (("patch", self.patch, height), ("samples", self.samples, width)):
            if side < self.pooled:
                least = (self.pooled - 1) * 2 ** (self.blocks + 1) + 1
                raise ParameterError(
                    name,
                    f"of {size} leaves a {side}-wide feature map after {self.blocks} blocks, under the pooled "
                    f"grid of {self.pooled}: it needs at least {least} (or fewer blocks, or a smaller pooled)",
                )

    @property
    def window(self) -> int:
        """Traces a sample holds: ``patch + offset`` (the paper's 202)."""
        return self.patch + self.offset

    @property
    def span(self) -> int:
        """Steps the prediction covers, at the end of the window: ``offset``."""
        return self.offset

    @property
    def feature_map(self) -> tuple[int, int]:
        """(traces, samples) of the last block's feature map: the first convolution divides a side
        by 4, each further one by 2, rounding up (``ceil(side / 2 ** (blocks + 1))``)."""
        stride = 2 ** (self.blocks + 1)
        return -(-self.patch // stride), -(-self.samples // stride)

    @property
    def features(self) -> int:
        """Width of the flattened, pooled feature map: last block's channels x ``pooled`` squared."""
        return self.last_channels * self.pooled**2

    @property
    def last_channels(self) -> int:
        """Channels of the last convolution block, ``channels * 2 ** (blocks - 1)``."""
        return self.channels * 2 ** (self.blocks - 1)
