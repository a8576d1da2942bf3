"""What every baseline model promises the training loop: one seed gives one model, whatever ran
before, and building one leaves the global generator alone."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from marslgpr_data.baselines.gprformer import GPRFormer, GPRFormerConfig
from marslgpr_data.baselines.wick import Wick, WickConfig

pytestmark = pytest.mark.usefixtures("one_torch_thread")
MODELS = [pytest.param(GPRFormer, GPRFormerConfig, id="gprformer"), pytest.param(Wick, WickConfig, id="wick")]


@pytest.mark.parametrize(("model", "config_class"), MODELS)
def test_one_seed_gives_one_model_and_one_output(model: type, config_class: type) -> None:
    config = config_class()
    x = torch.randn(3, config.window, config.samples, generator=torch.Generator().manual_seed(1))
    torch.manual_seed(123)
    a = model(config).eval()
    torch.manual_seed(456)  # what ran before does not matter
    b = model(config).eval()
    with torch.no_grad():
        torch.testing.assert_close(a(x), b(x), rtol=0, atol=0)
        other = model(dataclasses.replace(config, seed=1)).eval()
        assert not torch.allclose(a(x), other(x))
    for (name, p), (_, q) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert torch.equal(p, q), name


@pytest.mark.parametrize(("model", "config_class"), MODELS)
def test_building_a_model_leaves_the_global_generator_alone(model: type, config_class: type) -> None:
    torch.manual_seed(7)
    expected = torch.rand(3)
    torch.manual_seed(7)
    model(config_class())
    torch.testing.assert_close(torch.rand(3), expected)
