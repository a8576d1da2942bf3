"""GPRFormer (the paper's model) and its config: the architecture as the paper describes it,
each ablation switch changing what it names and nothing else, and the config's refusals."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
from torch import nn

from marslgpr_data.baselines.config import field_kinds
from marslgpr_data.baselines.gprformer import GPRFormer, GPRFormerConfig, SequencePool, parameter_count
from marslgpr_data.errors import ConfigError, ParameterError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def linear(n_in: int, n_out: int) -> int:
    """Weight and bias of a ``Linear(n_in, n_out)``."""
    return n_in * n_out + n_out


def layer_norm(d: int) -> int:
    return 2 * d


def expected_parameters(
    samples: int = 200,
    window: int = 10,
    encoder: bool = True,
    width: int = 256,
    layers: int = 6,
    mlp_ratio: float = 3.0,
    dual: bool = True,
    learned_alpha: bool = True,
    head_hidden: int = 128,
    outputs: int = 1,
) -> int:
    """The parameter count derived from the paper's description, term by term."""
    d = width if encoder else samples
    hidden = int(d * mlp_ratio)
    encoder_terms = linear(samples, d) if encoder else 0  # weight samples x d, bias d
    positional = window * d  # k learned embeddings of width d
    per_layer = (
        layer_norm(d)  # pre-norm before attention
        + layer_norm(d)  # pre-norm before the feed-forward network
        + 3 * d * d
        + 3 * d  # attention input projection: q, k, v with biases
        + linear(d, d)  # attention output projection
        + linear(d, hidden)  # feed-forward in
        + linear(hidden, d)  # feed-forward out
    )
    final_norm = layer_norm(d)
    pooling = 2 * linear(d, 1) if dual else 0  # the two attention-pooling scores
    alpha = 1 if dual and learned_alpha else 0
    head = linear(d, head_hidden) + linear(head_hidden, outputs)
    return encoder_terms + positional + layers * per_layer + final_norm + pooling + alpha + head


def bscan(batch: int, config: GPRFormerConfig, seed: int = 1) -> torch.Tensor:
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(batch, config.window, config.samples, generator=generator, dtype=torch.float32)


# --- the architecture


def test_the_paper_model_has_the_parameters_derived_by_hand() -> None:
    model = GPRFormer()
    # 51,456 encoder + 2,560 positions + 6 x 658,432 layers + 512 norm + 514 pooling + 1 alpha + 33,025 head
    assert expected_parameters() == 4_038_660
    assert parameter_count(model) == 4_038_660
    assert model.config == GPRFormerConfig()


def test_the_layers_are_pre_norm_gelu_with_the_papers_widths() -> None:
    model = GPRFormer()
    assert len(model.layers) == 6
    for layer in model.layers:
        assert layer.norm_first
        assert layer.activation is torch.nn.functional.gelu
        assert layer.self_attn.num_heads == 4
        assert layer.self_attn.embed_dim == 256
        assert layer.linear1.out_features == 768
    assert isinstance(model.encoder, nn.Linear)
    assert (model.encoder.in_features, model.encoder.out_features) == (200, 256)
    assert model.positional.shape == (1, 10, 256)
    assert model.positional.requires_grad
    linears = [m for m in model.head if isinstance(m, nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linears] == [(256, 128), (128, 1)]
    assert any(isinstance(m, nn.ReLU) for m in model.head)
    assert [m.p for m in model.head if isinstance(m, nn.Dropout)] == [0.1]


@pytest.mark.parametrize("batch", [1, 7])
def test_the_output_is_one_displacement_a_window(batch: int) -> None:
    config = GPRFormerConfig()
    out = GPRFormer(config)(bscan(batch, config))
    assert out.shape == (batch,)
    assert out.dtype == torch.float32
    assert torch.isfinite(out).all()


def test_a_bscan_of_the_wrong_shape_is_refused() -> None:
    model = GPRFormer()
    for shape in [(2, 10, 201), (2, 9, 200), (10, 200)]:
        with pytest.raises(ParameterError, match=r"bscan must have shape \(batch, 10, 200\)"):
            model(torch.zeros(shape))


def test_the_dual_pooling_weighs_post_tokens_by_post_and_by_pre_weights() -> None:
    """x1: post tokens by weights of the post tokens; x2: post tokens by weights of the
    pre-transformer tokens; features = alpha x1 + (1 - alpha) x2."""
    config = GPRFormerConfig(alpha=0.3)
    model = GPRFormer(config).eval()
    x = bscan(4, config)
    with torch.no_grad():
        pre = model.encoder(x) + model.positional
        post = pre
        for layer in model.layers:
            post = layer(post)
        post = model.norm(post)
        w1 = torch.softmax(model.pool_post.score(post).squeeze(-1), dim=1)
        w2 = torch.softmax(model.pool_pre.score(pre).squeeze(-1), dim=1)
        x1 = (w1.unsqueeze(-1) * post).sum(1)
        x2 = (w2.unsqueeze(-1) * post).sum(1)
        torch.testing.assert_close(model.features(x), 0.3 * x1 + 0.7 * x2)
        torch.testing.assert_close(model(x), model.head(0.3 * x1 + 0.7 * x2)[:, 0])
        assert not torch.allclose(x1, x2)  # the two poolings differ, so the check above tells them apart


def test_sequence_pooling_weights_sum_to_one_over_the_tokens() -> None:
    pool = SequencePool(8)
    tokens = torch.randn(3, 5, 8)
    weights = pool.weights(tokens)
    assert weights.shape == (3, 5)
    torch.testing.assert_close(weights.sum(1), torch.ones(3))
    torch.testing.assert_close(pool(tokens), (weights.unsqueeze(-1) * tokens).sum(1))


# --- alpha


def test_alpha_starts_at_its_initial_value_and_is_learned() -> None:
    config = GPRFormerConfig()
    model = GPRFormer(config)
    assert model.alpha == pytest.approx(0.5)
    assert GPRFormer(GPRFormerConfig(alpha_init=0.7)).alpha == pytest.approx(0.7)
    assert any(p is model.alpha_weight for p in model.parameters())
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    loss = (model(bscan(8, config)) - 1.0).pow(2).mean()
    loss.backward()
    assert model.alpha_weight.grad is not None and model.alpha_weight.grad.abs() > 0
    optimizer.step()
    assert model.alpha != pytest.approx(0.5, abs=1e-4)


def test_a_frozen_alpha_stays_fixed_through_an_optimizer_step() -> None:
    config = GPRFormerConfig(alpha=0.7)
    model = GPRFormer(config)
    assert model.alpha == pytest.approx(0.7)
    assert all(p is not model.alpha_weight for p in model.parameters())
    assert "alpha_weight" in model.state_dict()  # saved with the model, not trained
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-2)
    before = model.encoder.weight.detach().clone()
    (model(bscan(8, config)) - 1.0).pow(2).mean().backward()
    optimizer.step()
    assert not torch.equal(model.encoder.weight, before)  # the step did train the rest
    assert model.alpha == pytest.approx(0.7)


# --- the ablation switches


def _kinds(model: nn.Module) -> list[str]:
    return sorted({type(m).__name__ for m in model.modules()})


def test_no_encoder_uses_the_raw_traces_as_tokens() -> None:
    config = GPRFormerConfig(encoder=False)
    model = GPRFormer(config)
    assert isinstance(model.encoder, nn.Identity)
    assert config.token_width == 200
    assert parameter_count(model) == expected_parameters(encoder=False)
    assert parameter_count(model) != parameter_count(GPRFormer())
    assert model.layers[0].linear1.out_features == 600  # the expansion of 3.0 on d = 200
    assert model(bscan(2, config)).shape == (2,)
    # Without the encoder the token width is samples: the heads must divide it, and are refused if not.
    with pytest.raises(
        ParameterError, match=r"heads must divide samples .*, 201, not 4; heads that do: 1, 3, 67, 201"
    ) as caught:
        GPRFormerConfig(encoder=False, samples=201)
    assert caught.value.parameter == "heads"
    cmu = GPRFormerConfig(encoder=False, samples=201, heads=3)
    assert GPRFormer(cmu)(bscan(2, cmu)).shape == (2,)


def test_no_dropout_zeroes_every_dropout_and_changes_no_weight() -> None:
    config = GPRFormerConfig(dropout=0.0)
    model = GPRFormer(config)
    assert parameter_count(model) == parameter_count(GPRFormer())
    assert _kinds(model) == _kinds(GPRFormer())
    rates = [m.p for m in model.modules() if isinstance(m, nn.Dropout)]
    rates += [layer.self_attn.dropout for layer in model.layers]
    assert rates and set(rates) == {0.0}
    default = GPRFormer()
    default_rates = [m.p for m in default.modules() if isinstance(m, nn.Dropout)]
    default_rates += [layer.self_attn.dropout for layer in default.layers]
    assert len(default_rates) == len(rates) and set(default_rates) == {0.1}
    model.train()
    x = bscan(4, config)
    torch.testing.assert_close(model(x), model(x))  # in training mode too: nothing is dropped
    default.train()
    assert not torch.allclose(default(x), default(x))


def test_mean_pooling_removes_the_pooling_layers_and_alpha() -> None:
    config = GPRFormerConfig(pooling="mean")
    model = GPRFormer(config)
    assert parameter_count(model) == expected_parameters(dual=False)
    assert parameter_count(GPRFormer()) - parameter_count(model) == 2 * (256 + 1) + 1
    assert not any(isinstance(m, SequencePool) for m in model.modules())
    assert model.alpha is None
    assert set(_kinds(GPRFormer())) - set(_kinds(model)) == {"SequencePool"}
    model.eval()
    x = bscan(3, config)
    with torch.no_grad():
        post = model.encoder(x) + model.positional
        for layer in model.layers:
            post = layer(post)
        torch.testing.assert_close(model.features(x), model.norm(post).mean(1))


def test_one_layer_one_head() -> None:
    config = GPRFormerConfig(layers=1, heads=1)
    model = GPRFormer(config)
    assert len(model.layers) == 1
    assert model.layers[0].self_attn.num_heads == 1
    assert parameter_count(model) == expected_parameters(layers=1)
    # Heads change no parameter count (they split the same projections); layers do.
    assert parameter_count(GPRFormer(GPRFormerConfig(heads=1))) == expected_parameters()
    assert parameter_count(GPRFormer(GPRFormerConfig(layers=2))) == expected_parameters(layers=2)


def test_a_frozen_alpha_removes_one_parameter() -> None:
    assert parameter_count(GPRFormer(GPRFormerConfig(alpha=0.7))) == expected_parameters(learned_alpha=False)
    assert expected_parameters() - expected_parameters(learned_alpha=False) == 1


@pytest.mark.parametrize("window", [2, 5, 40])
def test_any_window(window: int) -> None:
    config = GPRFormerConfig(window=window)
    model = GPRFormer(config)
    assert model.positional.shape == (1, window, 256)
    assert parameter_count(model) == expected_parameters(window=window)
    assert model(bscan(3, config)).shape == (3,)


def test_cmu_gpr_traces_of_201_samples() -> None:
    config = GPRFormerConfig(samples=201)
    model = GPRFormer(config)
    assert model.encoder.in_features == 201
    assert parameter_count(model) == expected_parameters(samples=201)
    assert model(bscan(5, config)).shape == (5,)
    with pytest.raises(ParameterError, match="bscan"):
        model(torch.zeros(5, 10, 200))


def test_the_heteroscedastic_head_adds_a_log_variance() -> None:
    config = GPRFormerConfig(heteroscedastic=True, loss="gaussian_nll")
    model = GPRFormer(config)
    assert parameter_count(model) == expected_parameters(outputs=2)
    x = bscan(6, config)
    mean, log_var = model(x)
    assert mean.shape == log_var.shape == (6,)
    # The mean is the same function of the weights as the single output: only a second unit is added.
    single = GPRFormer(GPRFormerConfig())
    state = model.state_dict()
    state["head.3.weight"] = state["head.3.weight"][:1]
    state["head.3.bias"] = state["head.3.bias"][:1]
    single.load_state_dict(state)
    model.eval(), single.eval()
    torch.testing.assert_close(model(x)[0], single(x))
    # The Gaussian NLL trains both outputs.
    model.train()
    target = torch.zeros(6)
    loss = nn.functional.gaussian_nll_loss(mean, target, log_var.exp())
    loss.backward()
    assert model.head[3].weight.grad[1].abs().sum() > 0


# --- training and determinism


def test_a_few_adam_steps_lower_the_mse_on_a_fixed_batch() -> None:
    config = GPRFormerConfig()
    model = GPRFormer(config)
    x = bscan(16, config)
    target = torch.linspace(0.05, 0.5, 16)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    torch.manual_seed(0)  # the dropout masks
    losses = []
    for _ in range(8):
        optimizer.zero_grad()
        loss = nn.functional.mse_loss(model(x), target)
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    model.eval()
    with torch.no_grad():
        final = nn.functional.mse_loss(model(x), target).item()
    assert final < 0.5 * losses[0], losses


# --- the config


def test_the_defaults_are_the_papers() -> None:
    config = GPRFormerConfig()
    assert (config.samples, config.window, config.width, config.layers, config.heads) == (200, 10, 256, 6, 4)
    assert (config.mlp_ratio, config.ffn_hidden, config.dropout, config.pooling) == (3.0, 768, 0.1, "dual")
    assert config.encoder and config.alpha is None and config.alpha_learned and not config.heteroscedastic
    assert (config.batch_size, config.optimizer, config.lr_schedule, config.loss) == (128, "adam", "linear", "mse")


def test_every_field_has_a_checked_kind() -> None:
    kinds = field_kinds(GPRFormerConfig)
    assert set(kinds) == {f.name for f in dataclasses.fields(GPRFormerConfig)}
    assert kinds["alpha"] == (float, True) and kinds["pooling"] == (str, False) and kinds["encoder"] == (bool, False)
    assert kinds["layers"] == (int, False) and kinds["filters"] == (str, True) and kinds["direction"] == (str, False)


@pytest.mark.parametrize(
    "config",
    [
        GPRFormerConfig(),
        GPRFormerConfig(encoder=False, samples=201, heads=3, dropout=0.0, alpha=0.7, window=20),
        GPRFormerConfig(pooling="mean", layers=1, heads=1, heteroscedastic=True, loss="gaussian_nll"),
    ],
)
def test_the_config_round_trips(config: GPRFormerConfig) -> None:
    assert GPRFormerConfig.from_dict(config.to_dict()) == config
    assert GPRFormerConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config


def test_missing_keys_take_the_defaults() -> None:
    assert GPRFormerConfig.from_dict({}) == GPRFormerConfig()
    assert GPRFormerConfig.from_dict({"dropout": 0}) == GPRFormerConfig(dropout=0.0)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"layer": 6}, "unknown GPRFormer config keys layer"),
        ({"layers": "6"}, "layers must be a whole number"),
        ({"layers": 6.0}, "layers must be a whole number"),
        ({"encoder": 1}, "encoder must be true or false"),
        ({"dropout": True}, "dropout must be a number"),
        ({"alpha": "0.7"}, "alpha must be a number or null"),
        ({"pooling": 0}, "pooling must be a string"),
        ({"heads": 3}, "heads must divide the width, 256, not 3"),
        ({"alpha": 1.5}, r"alpha must be in \[0, 1\]"),
        ({"window": 1}, "window must be at least 2"),
    ],
)
def test_from_dict_refuses_naming_the_key(values: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        GPRFormerConfig.from_dict(values)


def test_from_dict_refuses_what_is_not_a_table() -> None:
    with pytest.raises(ConfigError, match="table"):
        GPRFormerConfig.from_dict([("layers", 6)])  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"heads": 3}, "heads"),
        ({"heads": 512}, "heads"),
        ({"window": 1}, "window"),
        ({"samples": 0}, "samples"),
        ({"layers": 0}, "layers"),
        ({"layers": 2.0}, "layers"),
        ({"encoder": "yes"}, "encoder"),
        ({"alpha": -0.1}, "alpha"),
        ({"alpha": 1.01}, "alpha"),
        ({"alpha": float("nan")}, "alpha"),
        ({"alpha": 0.7, "pooling": "mean"}, "alpha"),
        ({"alpha_init": 2.0}, "alpha_init"),
        ({"dropout": 1.0}, "dropout"),
        ({"dropout": -0.1}, "dropout"),
        ({"mlp_ratio": 0.0}, "mlp_ratio"),
        ({"mlp_ratio": 0.001}, "mlp_ratio"),
        ({"pooling": "max"}, "pooling"),
        ({"head_hidden": 0}, "head_hidden"),
        ({"batch_size": 0}, "batch_size"),
        ({"epochs": 0}, "epochs"),
        ({"optimizer": "sgd"}, "optimizer"),
        ({"learning_rate": 0.0}, "learning_rate"),
        ({"learning_rate": float("inf")}, "learning_rate"),
        ({"lr_schedule": "cosine"}, "lr_schedule"),
        ({"lr_end_factor": 1.5}, "lr_end_factor"),
        ({"loss": "l1"}, "loss"),
        ({"heteroscedastic": True}, "loss"),
        ({"loss": "gaussian_nll"}, "loss"),
    ],
)
def test_impossible_values_are_refused_naming_the_parameter(kwargs: dict, parameter: str) -> None:
    with pytest.raises(ParameterError) as caught:
        GPRFormerConfig(**kwargs)
    assert caught.value.parameter == parameter
    assert str(caught.value).startswith(parameter)


def test_the_config_is_frozen() -> None:
    with pytest.raises(dataclasses.FrozenInstanceError):
        GPRFormerConfig().layers = 1  # type: ignore[misc]


def test_a_config_is_required() -> None:
    with pytest.raises(ParameterError, match="config must be a GPRFormerConfig"):
        GPRFormer({"layers": 1})  # type: ignore[arg-type]
