"""``GPRFormer``: the paper's displacement model, a compact transformer over a window of traces.

bscan ``(batch, k, samples)`` -> linear encoder (a token a trace) + learned positional
embeddings -> pre-norm transformer encoder layers -> final LayerNorm -> dual sequence pooling
-> two-layer regression head -> displacement ``(batch,)``.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from ...errors import ParameterError
from .config import GPRFormerConfig


class SequencePool(nn.Module):
    """CCT's sequence pooling: softmax over the tokens of ``Linear(d, 1)`` of ``weights_from``,
    the weighted sum of ``tokens`` by them. ``weights_from`` defaults to ``tokens``."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.score = nn.Linear(width, 1)

    def weights(self, tokens: Tensor) -> Tensor:
        """``(batch, k)``: each token's weight, summing to 1 over the tokens."""
        return torch.softmax(self.score(tokens).squeeze(-1), dim=-1)

    def forward(self, tokens: Tensor, weights_from: Tensor | None = None) -> Tensor:
        weights = self.weights(tokens if weights_from is None else weights_from)
        return torch.einsum("bk,bkd->bd", weights, tokens)


class GPRFormer(nn.Module):
    """The GPRFormer of the MarsLGPR paper, built from a ``GPRFormerConfig`` (default: the paper's).

    ``forward(bscan)``: ``bscan`` float32 ``(batch, window, samples)`` -> the displacement over
    the window ``(batch,)``; with ``config.heteroscedastic``, the pair ``(mean, log_var)``.
    """

    def __init__(self, config: GPRFormerConfig | None = None) -> None:
        super().__init__()
        config = GPRFormerConfig() if config is None else config
        if not isinstance(config, GPRFormerConfig):
            raise ParameterError("config", f"must be a GPRFormerConfig, not {type(config).__name__}")
        self.config = config
        d = config.token_width
        # Seeded here (the CPU generator, restored after), so one config gives one set of
        # initial weights whatever ran before.
        with torch.random.fork_rng(devices=[]):
            torch.random.default_generator.manual_seed(config.seed)
            self.encoder: nn.Module = nn.Linear(config.samples, d) if config.encoder else nn.Identity()
            self.positional = nn.Parameter(torch.zeros(1, config.window, d))
            self.embedding_dropout = nn.Dropout(config.dropout)
            self.layers = nn.ModuleList(
                nn.TransformerEncoderLayer(
                    d,
                    config.heads,
                    dim_feedforward=config.ffn_hidden,
                    dropout=config.dropout,
                    activation="gelu",
                    batch_first=True,
                    norm_first=True,
                )
                for _ in range(config.layers)
            )
            self.norm = nn.LayerNorm(d)
            if config.pooling == "dual":
                self.pool_post = SequencePool(d)
                """Weights from the post-transformer tokens: x1."""
                self.pool_pre = SequencePool(d)
                """Weights from the pre-transformer tokens, applied to the post-transformer ones: x2."""
                if config.alpha is None:
                    self.alpha_weight = nn.Parameter(torch.tensor(float(config.alpha_init)))
                else:
                    self.register_buffer("alpha_weight", torch.tensor(float(config.alpha)))
            outputs = 2 if config.heteroscedastic else 1
            self.head = nn.Sequential(
                nn.Linear(d, config.head_hidden),
                nn.ReLU(),
                nn.Dropout(config.dropout),
                nn.Linear(config.head_hidden, outputs),
            )
            self.apply(_init_weights)
            nn.init.trunc_normal_(self.positional, std=0.2)

    @property
    def alpha(self) -> float | None:
        """alpha's current value (learned or frozen); None without dual pooling."""
        weight = getattr(self, "alpha_weight", None)
        return None if weight is None else float(weight.detach())

    def tokens(self, bscan: Tensor) -> Tensor:
        """The pre-transformer tokens ``(batch, k, d)``: encoded traces plus positional embeddings."""
        expected = (self.config.window, self.config.samples)
        if bscan.ndim != 3 or tuple(bscan.shape[1:]) != expected:
            raise ParameterError(
                "bscan", f"must have shape (batch, {expected[0]}, {expected[1]}), not {tuple(bscan.shape)}"
            )
        return self.encoder(bscan) + self.positional

    def features(self, bscan: Tensor) -> Tensor:
        """The pooled representation ``(batch, d)`` the regression head reads."""
        pre = self.tokens(bscan)
        post = self.embedding_dropout(pre)
        for layer in self.layers:
            post = layer(post)
        post = self.norm(post)
        if self.config.pooling == "mean":
            return post.mean(dim=1)
        x1 = self.pool_post(post)
        x2 = self.pool_pre(post, weights_from=pre)
        return self.alpha_weight * x1 + (1 - self.alpha_weight) * x2

    def forward(self, bscan: Tensor) -> Tensor | tuple[Tensor, Tensor]:
        out = self.head(self.features(bscan))
        if self.config.heteroscedastic:
            return out[:, 0], out[:, 1]
        return out[:, 0]


def _init_weights(module: nn.Module) -> None:
    """CCT's initialization: linear weights truncated normal (std 0.02), biases 0, LayerNorms 1, 0.

    The attention's packed input projection (``in_proj_weight``, not a ``Linear``) keeps torch's
    Xavier initialization.
    """
    if isinstance(module, nn.Linear):
        nn.init.trunc_normal_(module.weight, std=0.02)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.LayerNorm):
        nn.init.ones_(module.weight)
        nn.init.zeros_(module.bias)


def parameter_count(model: nn.Module, trainable: bool = True) -> int:
    """The number of (trainable) parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable)
