"""``Wick``: the paper's Wick.* baseline, a CNN-LSTM over two patches of traces.

bscan ``(batch, patch + offset, samples)`` -> patch A (the first ``patch`` traces) and patch B
(the ``patch`` traces ``offset`` later) -> one shared CNN encoder a patch (a 7 x 7 convolution
of stride 4, then 3 x 3 ones of stride 2, each with batch norm and ReLU; adaptive average
pooling to a small grid; a linear embedding) -> an LSTM over the pair (A, B) -> a two-layer regression head on its
last hidden state -> the displacement over the window's last ``offset`` steps ``(batch,)``.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ...errors import ParameterError
from .config import WickConfig


class Wick(nn.Module):
    """The Wick.* CNN-LSTM of the MarsLGPR paper, built from a ``WickConfig``.

    ``forward(bscan)``: ``bscan`` float32 ``(batch, window, samples)``, the window of
    ``window = patch + offset`` consecutive filtered traces, oldest first. Patch A is traces
    ``[0, patch)``, patch B traces ``[offset, offset + patch)``. The output ``(batch,)`` is the
    displacement in metres over the window's last ``offset`` steps, from trace ``patch - 1`` to
    trace ``patch + offset - 1``: the target is ``step_displacement[:, -offset:].sum(-1)`` of a
    ``SequenceDataset`` sample of ``window`` traces (not its ``displacement``, which spans the
    whole window). With ``config.heteroscedastic``, the pair ``(mean, log_var)``.
    """

    def __init__(self, config: WickConfig | None = None) -> None:
        super().__init__()
        config = WickConfig() if config is None else config
        if not isinstance(config, WickConfig):
            raise ParameterError("config", f"must be a WickConfig, not {type(config).__name__}")
        self.config = config
        # Seeded here (the CPU generator, restored after), so one config gives one set of
        # initial weights whatever ran before.
        with torch.random.fork_rng(devices=[]):
            torch.random.default_generator.manual_seed(config.seed)
            layers: list[nn.Module] = []
            channels_in = 1
            for block in range(config.blocks):
                channels_out = config.channels * 2**block
                if block:
                    conv = nn.Conv2d(channels_in, channels_out, kernel_size=3, stride=2, padding=1, bias=False)
                else:
                    conv = nn.Conv2d(channels_in, channels_out, kernel_size=7, stride=4, padding=3, bias=False)
                layers += [conv, nn.BatchNorm2d(channels_out), nn.ReLU()]
                channels_in = channels_out
            layers += [nn.AdaptiveAvgPool2d(config.pooled), nn.Flatten()]
            self.encoder = nn.Sequential(*layers)
            """One patch ``(n, 1, patch, samples)`` -> its pooled feature map, flattened ``(n, features)``."""
            self.embed = nn.Sequential(nn.Linear(config.features, config.embedding), nn.ReLU())
            self.lstm = nn.LSTM(config.embedding, config.hidden, batch_first=True)
            outputs = 2 if config.heteroscedastic else 1
            self.head = nn.Sequential(
                nn.Linear(config.hidden, config.head_hidden),
                nn.ReLU(),
                nn.Dropout(config.dropout),
                nn.Linear(config.head_hidden, outputs),
            )

    def patches(self, bscan: Tensor) -> tuple[Tensor, Tensor]:
        """Patches A and B ``(batch, patch, samples)`` of a window (views of ``bscan``)."""
        config = self.config
        expected = (config.window, config.samples)
        if bscan.ndim != 3 or tuple(bscan.shape[1:]) != expected:
            raise ParameterError(
                "bscan", f"must have shape (batch, {expected[0]}, {expected[1]}), not {tuple(bscan.shape)}"
            )
        return bscan[:, : config.patch], bscan[:, config.offset : config.offset + config.patch]

    def embeddings(self, bscan: Tensor) -> Tensor:
        """The pair of patch embeddings ``(batch, 2, embedding)``, A then B: the LSTM's input.

        Both patches go through the encoder as one batch (shared weights, one batch-norm batch).
        """
        a, b = self.patches(bscan)
        both = torch.cat([a, b]).unsqueeze(1)
        return torch.stack(self.embed(self.encoder(both)).chunk(2), dim=1)

    def features(self, bscan: Tensor) -> Tensor:
        """The LSTM's last hidden state ``(batch, hidden)``, after reading A then B: what the head reads."""
        _, (hidden, _) = self.lstm(self.embeddings(bscan))
        return hidden[-1]

    def forward(self, bscan: Tensor) -> Tensor | tuple[Tensor, Tensor]:
        out = self.head(self.features(bscan))
        if self.config.heteroscedastic:
            return out[:, 0], out[:, 1]
        return out[:, 0]
