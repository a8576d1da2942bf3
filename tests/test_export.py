"""ONNX export of the baselines: ONNX Runtime computes what PyTorch does (every output, every
ablation that changes the graph, Wick.*), the batch axis is dynamic, the opset is the documented
one, the model's mode survives the export, and the file is whole or absent."""

from __future__ import annotations

import io
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from marslgpr_data.baselines.export import (
    BATCH_AXIS,
    INPUT_NAME,
    OPSET,
    default_example,
    export_onnx,
    max_difference,
    onnx_session,
    opset_of,
)
from marslgpr_data.baselines.gprformer import GPRFormer, GPRFormerConfig
from marslgpr_data.baselines.wick import Wick, WickConfig
from marslgpr_data.errors import OutputError, ParameterError, UsageError

onnx = pytest.importorskip("onnx", reason="the onnx extra")
pytest.importorskip("onnxruntime", reason="the onnx extra")

TOLERANCE = 1e-5
"""The largest absolute difference allowed between ONNX Runtime and PyTorch (docs/baselines.md)."""
SMALL = {"samples": 24, "window": 5, "width": 16, "layers": 2, "heads": 2, "head_hidden": 8}
"""A GPRFormer small enough to export in a fraction of a second, for what the default size does not change."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def default_model() -> GPRFormer:
    return GPRFormer().eval()


@pytest.fixture(scope="module")
def default_onnx(default_model: GPRFormer, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The paper's GPRFormer, exported once with the default example (batch 2)."""
    return export_onnx(default_model, tmp_path_factory.mktemp("onnx") / "gprformer.onnx")


def bscan(batch: int, window: int, samples: int, seed: int = 0) -> torch.Tensor:
    return torch.randn(batch, window, samples, generator=torch.Generator().manual_seed(seed))


def run(path: Path, x: torch.Tensor) -> list[np.ndarray]:
    return onnx_session(path, threads=1).run(None, {INPUT_NAME: x.numpy()})


def test_the_default_gprformer_matches(default_model: GPRFormer, default_onnx: Path) -> None:
    assert max_difference(default_model, default_onnx, bscan(4, 10, 200), threads=1) < TOLERANCE
    with torch.inference_mode():
        expected = default_model(bscan(4, 10, 200)).numpy()
    (got,) = run(default_onnx, bscan(4, 10, 200))
    np.testing.assert_allclose(got, expected, rtol=0, atol=TOLERANCE)
    assert np.ptp(expected) > 0  # the samples differ, so a constant output would not pass


@pytest.mark.parametrize(
    "switches",
    [{"pooling": "mean"}, {"encoder": False, "samples": 24, "heads": 4}, {"alpha": 0.7}],
    ids=["mean-pooling", "no-encoder", "frozen-alpha"],
)
def test_the_ablations_match(switches: dict, tmp_path: Path) -> None:
    model = GPRFormer(GPRFormerConfig(**{**SMALL, **switches})).eval()
    with torch.no_grad():  # weights away from their initialization, so that every part counts
        for p in model.parameters():
            p.add_(torch.randn(p.shape, generator=torch.Generator().manual_seed(p.numel())) * 0.1)
    path = export_onnx(model, tmp_path / "m.onnx")
    x = bscan(6, 5, 24)
    with torch.inference_mode():
        expected = model(x).numpy()
    (got,) = run(path, x)
    np.testing.assert_allclose(got, expected, rtol=0, atol=TOLERANCE)
    assert max_difference(model, path, x, threads=1) < TOLERANCE


def test_a_heteroscedastic_model_exports_both_outputs(tmp_path: Path) -> None:
    model = GPRFormer(GPRFormerConfig(**SMALL, heteroscedastic=True, loss="gaussian_nll")).eval()
    path = export_onnx(model, tmp_path / "h.onnx")
    session = onnx_session(path, threads=1)
    assert [o.name for o in session.get_outputs()] == ["displacement", "log_var"]
    x = bscan(5, 5, 24)
    with torch.inference_mode():
        mean, log_var = model(x)
    got_mean, got_log_var = session.run(None, {INPUT_NAME: x.numpy()})
    np.testing.assert_allclose(got_mean, mean.numpy(), rtol=0, atol=TOLERANCE)
    np.testing.assert_allclose(got_log_var, log_var.numpy(), rtol=0, atol=TOLERANCE)
    assert not np.allclose(got_mean, got_log_var)  # two outputs, not one twice
    assert max_difference(model, path, x, threads=1) < TOLERANCE


def test_the_batch_axis_is_dynamic(default_model: GPRFormer, default_onnx: Path) -> None:
    graph = onnx.load(str(default_onnx)).graph
    for value in [*graph.input, *graph.output]:
        assert value.type.tensor_type.shape.dim[0].dim_param == BATCH_AXIS, value.name
    assert [d.dim_value for d in graph.input[0].type.tensor_type.shape.dim[1:]] == [10, 200]
    for batch in (1, 7):  # exported at batch 2
        x = bscan(batch, 10, 200, seed=batch)
        (got,) = run(default_onnx, x)
        assert got.shape == (batch,)
        assert max_difference(default_model, default_onnx, x, threads=1) < TOLERANCE


def test_the_opset_is_the_documented_one(default_onnx: Path) -> None:
    imports = {entry.domain: entry.version for entry in onnx.load(str(default_onnx)).opset_import}
    assert OPSET == 18  # docs/baselines.md, "Export to ONNX"
    assert imports == {"": 18}
    assert opset_of(default_onnx) == 18


def test_a_training_model_is_exported_in_eval_mode_and_left_training(tmp_path: Path) -> None:
    model = GPRFormer(GPRFormerConfig(**SMALL, dropout=0.5)).train()
    model.layers[0].eval()  # a submodule held in eval mode (as a frozen part would be) stays so
    path = export_onnx(model, tmp_path / "t.onnx")
    assert model.training and not model.layers[0].training and model.layers[1].training
    assert model.head[2].training
    nodes = {node.op_type for node in onnx.load(str(path)).graph.node}
    assert "Dropout" not in nodes
    x = bscan(8, 5, 24)
    (first,) = run(path, x)
    (second,) = run(path, x)
    np.testing.assert_array_equal(first, second)  # no dropout in the graph: deterministic
    with torch.inference_mode():
        np.testing.assert_allclose(first, model.eval()(x).numpy(), rtol=0, atol=TOLERANCE)


def test_the_transformer_fast_path_neither_breaks_the_export_nor_changes(tmp_path: Path) -> None:
    """In eval mode without gradients the layers take torch's fused kernel, which the exporter
    cannot write; the export switches it off for itself and puts the switch back."""
    model = GPRFormer(GPRFormerConfig(**SMALL)).eval()
    assert torch.backends.mha.get_fastpath_enabled()
    with torch.inference_mode():
        path = export_onnx(model, tmp_path / "f.onnx")
    assert torch.backends.mha.get_fastpath_enabled()
    assert "_transformer_encoder_layer_fwd" not in str(onnx.load(str(path)).graph)
    assert max_difference(model, path, bscan(3, 5, 24), threads=1) < TOLERANCE
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        export_onnx(model, tmp_path / "g.onnx")
        assert not torch.backends.mha.get_fastpath_enabled()
    finally:
        torch.backends.mha.set_fastpath_enabled(True)


def test_adaptive_pooling_to_a_size_that_does_not_divide_the_input(tmp_path: Path) -> None:
    """Wick.*'s 7 x 7 map averaged to 4 x 4: written as two averaging MatMuls, exactly torch's cells."""
    model = nn.Sequential(nn.Conv2d(1, 3, 3, padding=1), nn.AdaptiveAvgPool2d((4, 3)), nn.Flatten()).eval()
    x = bscan(2, 7, 5).unsqueeze(1)
    path = export_onnx(model, tmp_path / "p.onnx", example=x[:1])
    with torch.inference_mode():
        expected = model(x).numpy()
    got = onnx_session(path, threads=1).run(None, {INPUT_NAME: x.numpy()})[0]
    np.testing.assert_allclose(got, expected, rtol=0, atol=TOLERANCE)
    nodes = [node.op_type for node in onnx.load(str(path)).graph.node]
    assert nodes.count("MatMul") == 2 and "AveragePool" not in nodes
    with pytest.raises(torch.onnx.errors.SymbolicValueError, match="not factor"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's deprecation
        torch.onnx.export(model, (x,), io.BytesIO(), dynamo=False)  # torch's own translation is back
    plain = nn.Sequential(nn.AdaptiveAvgPool2d(2)).eval()  # a size that divides: the exporter's own op
    path = export_onnx(plain, tmp_path / "q.onnx", example=torch.randn(1, 3, 4, 6))
    assert "AveragePool" in [node.op_type for node in onnx.load(str(path)).graph.node]


def test_the_file_appears_only_whole(default_model: GPRFormer, tmp_path: Path) -> None:
    missing = tmp_path / "no-such-directory" / "m.onnx"
    with pytest.raises(OutputError, match="does not exist"):
        export_onnx(default_model, missing)
    assert not missing.parent.exists()

    class Broken(nn.Module):
        """Traces, then fails in the exporter: an operator without an ONNX translation."""

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.linalg.svd(x)[1].sum(-1)

    target = tmp_path / "m.onnx"
    target.write_bytes(b"the previous model")
    with pytest.raises(Exception, match="svd"):
        export_onnx(Broken(), target, example=torch.randn(2, 3, 3))
    assert target.read_bytes() == b"the previous model"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.onnx"]  # no partial file beside it

    small = GPRFormer(GPRFormerConfig(**SMALL))
    assert export_onnx(small, target) == target
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.onnx"]
    assert max_difference(small, target, bscan(2, 5, 24), threads=1) < TOLERANCE


def test_max_difference_sees_a_different_model(default_onnx: Path) -> None:
    other = GPRFormer(GPRFormerConfig(seed=1))
    assert max_difference(other, default_onnx, bscan(4, 10, 200), threads=1) > 1e-3


def test_the_example_defaults_from_the_config_and_is_refused_without_one() -> None:
    model = GPRFormer(GPRFormerConfig(**SMALL))
    assert default_example(model).shape == (2, 5, 24)
    with pytest.raises(ParameterError, match=r"example is needed for a Linear"):
        export_onnx(nn.Linear(3, 1), "unused.onnx")


def test_without_the_extra_the_error_names_it(monkeypatch: pytest.MonkeyPatch, default_onnx: Path) -> None:
    line = "install the onnx extra: pip install 'marslgpr-data[onnx]'"
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(UsageError) as caught:
        onnx_session(default_onnx)
    assert str(caught.value) == f"onnxruntime is not installed; {line}"
    monkeypatch.setitem(sys.modules, "onnx", None)
    with pytest.raises(UsageError) as caught:
        export_onnx(nn.Linear(3, 1), "unused.onnx", example=torch.zeros(2, 3))
    assert str(caught.value) == f"onnx is not installed; {line}"


@pytest.mark.parametrize("heteroscedastic", [False, True], ids=["wick", "wick-heteroscedastic"])
def test_wick_matches(heteroscedastic: bool, tmp_path: Path) -> None:
    extra = {"heteroscedastic": True, "loss": "gaussian_nll"} if heteroscedastic else {}
    model = Wick(WickConfig(**extra)).eval()
    path = export_onnx(model, tmp_path / "wick.onnx")
    session = onnx_session(path, threads=1)
    assert [o.name for o in session.get_outputs()] == ["displacement", "log_var"][: 1 + heteroscedastic]
    for batch in (1, 7):
        x = bscan(batch, model.config.window, model.config.samples, seed=batch)
        assert max_difference(model, path, x, threads=1) < TOLERANCE
        assert session.run(None, {INPUT_NAME: x.numpy()})[0].shape == (batch,)
