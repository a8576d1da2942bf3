"""Wick.* (the paper's CNN-LSTM baseline) and its config: the architecture as docs/baselines.md
describes it, both patches read where they lie in the window, and the config's refusals."""

from __future__ import annotations

import dataclasses
import itertools
import json

import pytest
import torch
from torch import nn

from marslgpr_data.baselines.config import field_kinds
from marslgpr_data.baselines.wick import Wick, WickConfig, parameter_count
from marslgpr_data.errors import ConfigError, ParameterError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def linear(n_in: int, n_out: int) -> int:
    """Weight and bias of a ``Linear(n_in, n_out)``."""
    return n_in * n_out + n_out


def conv(n_in: int, n_out: int, kernel: int) -> int:
    """Weight of a square ``Conv2d`` without bias (the batch norm after it has the shift)."""
    return n_in * n_out * kernel * kernel


def batch_norm(channels: int) -> int:
    """Scale and shift a channel (the running statistics are buffers, not parameters)."""
    return 2 * channels


def lstm(n_in: int, hidden: int) -> int:
    """One LSTM layer: four gates, each with input and hidden weights and torch's two biases."""
    return 4 * (n_in * hidden + hidden * hidden + 2 * hidden)


def expected_parameters(
    channels: int = 8,
    blocks: int = 4,
    pooled: int = 4,
    embedding: int = 128,
    hidden: int = 128,
    head_hidden: int = 64,
    outputs: int = 1,
) -> int:
    """The parameter count derived from the layer sizes of docs/baselines.md, term by term."""
    widths = [channels * 2**b for b in range(blocks)]  # 8, 16, 32, 64
    encoder = conv(1, widths[0], 7) + batch_norm(widths[0])  # the 7 x 7 stride-4 first block
    for n_in, n_out in itertools.pairwise(widths):
        encoder += conv(n_in, n_out, 3) + batch_norm(n_out)  # the 3 x 3 stride-2 blocks
    features = widths[-1] * pooled * pooled  # the pooled map, flattened: 64 x 4 x 4 = 1,024
    embed = linear(features, embedding)
    head = linear(hidden, head_hidden) + linear(head_hidden, outputs)
    return encoder + embed + lstm(embedding, hidden) + head


def bscan(batch: int, config: WickConfig, seed: int = 1) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(batch, config.window, config.samples, generator=generator, dtype=torch.float32)


# --- the architecture


def test_the_default_model_has_the_parameters_derived_by_hand() -> None:
    model = Wick()
    # encoder: conv 1x8x7x7 392 + bn 16, conv 8x16x3x3 1,152 + bn 32, conv 16x32x3x3 4,608 + bn 64,
    #   conv 32x64x3x3 18,432 + bn 128 = 24,824
    # embedding: 1,024 x 128 + 128 = 131,200
    # LSTM: 4 x (128 x 128 + 128 x 128 + 2 x 128) = 132,096
    # head: 128 x 64 + 64 + 64 x 1 + 1 = 8,321
    assert expected_parameters() == 24_824 + 131_200 + 132_096 + 8_321 == 296_441
    assert parameter_count(model) == 296_441
    assert model.config == WickConfig()


def test_the_layers_have_the_documented_sizes() -> None:
    model = Wick()
    convs = [m for m in model.encoder if isinstance(m, nn.Conv2d)]
    assert [(c.in_channels, c.out_channels) for c in convs] == [(1, 8), (8, 16), (16, 32), (32, 64)]
    assert [(c.kernel_size, c.stride, c.padding) for c in convs] == [((7, 7), (4, 4), (3, 3))] + 3 * [
        ((3, 3), (2, 2), (1, 1))
    ]
    assert all(c.bias is None for c in convs)
    assert [m.num_features for m in model.encoder if isinstance(m, nn.BatchNorm2d)] == [8, 16, 32, 64]
    assert sum(isinstance(m, nn.ReLU) for m in model.encoder) == 4
    pool = [m for m in model.encoder if isinstance(m, nn.AdaptiveAvgPool2d)]
    assert len(pool) == 1 and pool[0].output_size == 4
    assert (model.embed[0].in_features, model.embed[0].out_features) == (1024, 128)
    assert (model.lstm.input_size, model.lstm.hidden_size, model.lstm.num_layers) == (128, 128, 1)
    assert model.lstm.batch_first
    linears = [m for m in model.head if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(128, 64), (64, 1)]
    assert [m.p for m in model.head if isinstance(m, nn.Dropout)] == [0.1]


@pytest.mark.parametrize(
    "config",
    [
        WickConfig(),
        WickConfig(samples=201),
        WickConfig(patch=203, samples=37, offset=5, blocks=2, pooled=1, channels=3),
    ],
)
def test_the_feature_map_is_the_configs_and_the_parameters_follow_the_sizes(config: WickConfig) -> None:
    model = Wick(config).eval()
    a, _ = model.patches(bscan(2, config))
    before_pooling = model.encoder[:-2](a.unsqueeze(1))
    assert tuple(before_pooling.shape) == (2, config.last_channels, *config.feature_map)
    assert model.embed[0].in_features == config.features
    assert parameter_count(model) == expected_parameters(
        channels=config.channels, blocks=config.blocks, pooled=config.pooled
    )


@pytest.mark.parametrize("batch", [1, 3])
def test_the_output_is_one_displacement_a_window(batch: int) -> None:
    config = WickConfig()
    out = Wick(config)(bscan(batch, config))
    assert out.shape == (batch,)
    assert out.dtype == torch.float32
    assert torch.isfinite(out).all()


def test_both_ends_of_the_window_change_the_output() -> None:
    """Trace 0 lies only in patch A, the last trace only in patch B."""
    config = WickConfig()
    model = Wick(config).eval()
    x = bscan(2, config)
    with torch.no_grad():
        out = model(x)
        for trace in (0, config.window - 1):
            changed = x.clone()
            changed[:, trace] += 1.0
            assert not torch.allclose(model(changed), out), trace


def test_every_trace_and_sample_of_the_window_reaches_the_output() -> None:
    config = WickConfig()
    model = Wick(config).eval()
    x = bscan(2, config).requires_grad_(True)
    model(x).sum().backward()
    grad = x.grad.abs()
    assert (grad.sum(dim=(0, 2)) > 0).all()  # every one of the 202 traces
    assert (grad.sum(dim=(0, 1)) > 0).all()  # every sample of a trace


def test_patch_b_is_the_patch_offset_traces_later_through_the_same_encoder() -> None:
    """Patch A is traces [0, patch), B traces [offset, offset + patch); one encoder embeds both,
    and the LSTM reads A then B."""
    config = WickConfig()
    model = Wick(config).eval()
    x = bscan(2, config)
    a, b = model.patches(x)
    assert torch.equal(a, x[:, :200]) and torch.equal(b, x[:, 2:202])
    later = bscan(2, config, seed=2)
    later[:, :200] = x[:, 2:]  # a window whose patch A is x's patch B
    with torch.no_grad():
        pair = model.embeddings(x)
        assert pair.shape == (2, 2, 128)
        torch.testing.assert_close(model.embeddings(later)[:, 0], pair[:, 1])
        _, (hidden, _) = model.lstm(torch.stack([pair[:, 0], pair[:, 1]], dim=1))
        torch.testing.assert_close(model.features(x), hidden[-1])
        torch.testing.assert_close(model(x), model.head(hidden[-1])[:, 0])
        swapped, _ = model.lstm(torch.stack([pair[:, 1], pair[:, 0]], dim=1))
        assert not torch.allclose(swapped[:, -1], hidden[-1])  # the order is told apart


def test_a_bscan_of_the_wrong_shape_is_refused() -> None:
    model = Wick()
    for shape in [(2, 201, 200), (2, 200, 200), (2, 202, 201), (202, 200), (1, 2, 202, 200)]:
        with pytest.raises(ParameterError, match=r"bscan must have shape \(batch, 202, 200\)") as caught:
            model(torch.zeros(shape))
        assert caught.value.parameter == "bscan"


def test_other_patches_and_offsets() -> None:
    config = WickConfig(samples=201, patch=50, offset=5, blocks=3)
    model = Wick(config)
    assert (config.window, config.span) == (55, 5)
    assert model(bscan(3, config)).shape == (3,)
    with pytest.raises(ParameterError, match=r"\(batch, 55, 201\)"):
        model(torch.zeros(3, 202, 201))


def test_the_heteroscedastic_head_adds_a_log_variance() -> None:
    config = WickConfig(heteroscedastic=True, loss="gaussian_nll")
    model = Wick(config)
    assert parameter_count(model) == expected_parameters(outputs=2)
    x = bscan(4, config)
    mean, log_var = model(x)
    assert mean.shape == log_var.shape == (4,)
    # The mean is the same function of the weights as the single output: only a second unit is added.
    single = Wick(WickConfig())
    state = model.state_dict()
    state["head.3.weight"] = state["head.3.weight"][:1]
    state["head.3.bias"] = state["head.3.bias"][:1]
    single.load_state_dict(state)
    model.eval(), single.eval()
    with torch.no_grad():
        torch.testing.assert_close(model(x)[0], single(x))
    model.train()
    loss = nn.functional.gaussian_nll_loss(mean, torch.zeros(4), log_var.exp())
    loss.backward()
    assert model.head[3].weight.grad[1].abs().sum() > 0


# --- training and determinism


def test_a_few_dozen_adam_steps_fit_eight_windows() -> None:
    config = WickConfig(dropout=0.0)
    model = Wick(config)
    x = bscan(8, config)
    target = torch.linspace(-0.1, 0.1, 8)  # zero mean: a bias alone cannot fit it
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(30):
        optimizer.zero_grad()
        loss = nn.functional.mse_loss(model(x), target)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    with torch.no_grad():
        final = nn.functional.mse_loss(model(x), target).item()
    assert final < 0.05 * losses[0], losses
    assert final < 0.1 * target.pow(2).mean().item()  # far below the best constant's MSE


# --- the config


def test_the_defaults_are_the_papers() -> None:
    config = WickConfig()
    assert (config.samples, config.patch, config.offset, config.window, config.span) == (200, 200, 2, 202, 2)
    assert (config.batch_size, config.learning_rate, config.epochs) == (100, 1e-4, 60)
    assert (config.optimizer, config.loss, config.lr_schedule) == ("adam", "mse", "constant")
    assert not config.heteroscedastic
    assert WickConfig.NAME == "Wick.*"


def test_every_field_has_a_checked_kind() -> None:
    kinds = field_kinds(WickConfig)
    assert set(kinds) == {f.name for f in dataclasses.fields(WickConfig)}
    assert kinds["patch"] == (int, False) and kinds["dropout"] == (float, False)
    assert kinds["heteroscedastic"] == (bool, False) and kinds["filters"] == (str, True)


@pytest.mark.parametrize(
    "config",
    [
        WickConfig(),
        WickConfig(samples=201, patch=120, offset=3, channels=4, blocks=3, pooled=2, dropout=0.0, epochs=250),
        WickConfig(embedding=32, hidden=16, head_hidden=8, heteroscedastic=True, loss="gaussian_nll", seed=3),
    ],
)
def test_the_config_round_trips(config: WickConfig) -> None:
    assert WickConfig.from_dict(config.to_dict()) == config
    assert WickConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config


def test_missing_keys_take_the_defaults() -> None:
    assert WickConfig.from_dict({}) == WickConfig()
    assert WickConfig.from_dict({"dropout": 0}) == WickConfig(dropout=0.0)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"patches": 200}, r"unknown Wick\.\* config keys patches"),
        ({"patch": "200"}, "patch must be a whole number"),
        ({"offset": 2.0}, "offset must be a whole number"),
        ({"heteroscedastic": 1}, "heteroscedastic must be true or false"),
        ({"dropout": True}, "dropout must be a number"),
        ({"lr_schedule": 1}, "lr_schedule must be a string"),
        ({"offset": 0}, "offset must be at least 1"),
        ({"patch": 20}, "patch of 20 leaves a 1-wide feature map"),
        ({"loss": "gaussian_nll"}, "loss must be 'mse'"),
    ],
)
def test_from_dict_refuses_naming_the_key(values: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        WickConfig.from_dict(values)


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"samples": 0}, "samples"),
        ({"patch": 0}, "patch"),
        ({"patch": 200.0}, "patch"),
        ({"offset": 0}, "offset"),
        ({"offset": -2}, "offset"),
        ({"channels": 0}, "channels"),
        ({"blocks": 0}, "blocks"),
        ({"pooled": 0}, "pooled"),
        ({"embedding": 0}, "embedding"),
        ({"hidden": 0}, "hidden"),
        ({"head_hidden": 0}, "head_hidden"),
        ({"dropout": 1.0}, "dropout"),
        ({"dropout": -0.1}, "dropout"),
        ({"dropout": float("nan")}, "dropout"),
        ({"heteroscedastic": "yes"}, "heteroscedastic"),
        ({"patch": 100, "pooled": 5}, "patch"),  # 100 -> 25 -> 13 -> 7 -> 4 traces, under 5
        ({"samples": 20}, "samples"),
        ({"blocks": 7}, "patch"),  # 200 traces halved into nothing
        ({"loss": "gaussian_nll"}, "loss"),
        ({"heteroscedastic": True}, "loss"),
        ({"loss": "l1"}, "loss"),
        ({"batch_size": 0}, "batch_size"),
        ({"epochs": 0}, "epochs"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"lr_schedule": "cosine"}, "lr_schedule"),
    ],
)
def test_impossible_values_are_refused_naming_the_parameter(kwargs: dict, parameter: str) -> None:
    with pytest.raises(ParameterError) as caught:
        WickConfig(**kwargs)
    assert caught.value.parameter == parameter
    assert str(caught.value).startswith(parameter)


def test_the_smallest_feature_map_is_the_pooled_grid() -> None:
    # 128 traces: 32 -> 16 -> 8 -> 4, exactly the grid of 4; 100 and 97 leave 4 too; 96 leaves 3.
    assert WickConfig(patch=128).feature_map == (4, 7)
    assert WickConfig(patch=100, samples=100).feature_map == (4, 4)
    assert WickConfig(patch=97).feature_map == (4, 7)
    with pytest.raises(ParameterError, match=r"patch of 96 leaves a 3-wide feature map after 4 blocks.*at least 97"):
        WickConfig(patch=96)
    with pytest.raises(ParameterError, match=r"samples of 64 leaves a 1-wide .* at least 65") as caught:
        WickConfig(samples=64, blocks=5, pooled=2)
    assert caught.value.parameter == "samples"


def test_the_config_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        WickConfig().patch = 100  # type: ignore[misc]


def test_a_config_is_required() -> None:
    with pytest.raises(ParameterError, match="config must be a WickConfig"):
        Wick({"patch": 100})  # type: ignore[arg-type]
