"""ONNX export of the baseline models, and the check that ONNX Runtime computes what PyTorch does.

``export_onnx(model, path)`` writes a model (GPRFormer, Wick.*, any module with a ``.config``
that names ``window`` and ``samples``) as an ONNX graph with one input, ``bscan`` ``(batch,
window, samples)`` float32, whose batch axis is dynamic, and the outputs ``displacement``
``(batch,)`` (and ``log_var`` ``(batch,)`` for a heteroscedastic model, whose ``forward``
returns a pair). ``onnx_session(path)`` opens it in ONNX Runtime, ``max_difference(model,
path, bscan)`` compares the two. docs/baselines.md ("Export to ONNX") says how to deploy it.

The exporter is torch's TorchScript-based one (``dynamo=False``), not the ``torch.export``-based
one that is torch's default since 2.9. Measured on this project's models (torch 2.13, ONNX
Runtime 1.32, 2 shared CPU cores, one interleaved run): ONNX Runtime runs both graphs about
equally fast (default GPRFormer, one thread: 1.22 ms a window from the TorchScript graph and
1.17 ms from the dynamo one at batch 1; 0.67 and 0.79 ms at batch 128), and both match PyTorch
to about 1e-7. The TorchScript exporter writes the default GPRFormer in 1-2 s, the dynamo one
in 20-30 s (it traces and decomposes every layer; 8 s even for a one-layer toy model), which
decides it for a test suite and an ``export`` command; and only the TorchScript one kept
Wick.*'s batch axis dynamic (torch.export specializes it through the model's ``chunk`` of its
two patches, and the dynamo path then wrote a fixed batch of 2 without an error). It is also
the same call in every torch the package allows (``torch>=2.2``; the ``dynamo`` keyword came
in 2.5). Its price: torch deprecates it, and two of its gaps are handled here (see
``_exportable``): the transformer layers' fused inference kernel and adaptive average pooling
to a size that does not divide the input.

onnx and onnxruntime are the ``onnx`` extra, imported only inside the functions that need them,
so this module imports without them.
"""

from __future__ import annotations

import contextlib
import inspect
import io
import math
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import Tensor, nn

from ..atomic import write_atomically
from ..errors import OutputError, ParameterError, UsageError

if TYPE_CHECKING:
    import onnxruntime

OPSET = 18
"""The ONNX opset written. 17 is the first with ``LayerNormalization`` as one operator (GPRFormer
has 13 of them; below 17 each is a chain of about ten nodes); 18 is also the lowest that torch's dynamo exporter
writes, so the files would not change opset if the exporter changed. ONNX Runtime runs opset 18
since version 1.14. A higher opset (20, with its native ``Gelu``) gave the same graph after ONNX
Runtime's optimizations (which fuse the exported erf-GELU and its bias into one ``BiasGelu``
kernel) and so no speed."""
INPUT_NAME = "bscan"
"""The ONNX graph's input: ``(batch, window, samples)`` float32, the batch axis dynamic."""
OUTPUT_NAMES = ("displacement", "log_var")
"""The ONNX graph's outputs, in order: ``displacement`` always, ``log_var`` for a model whose
``forward`` returns the pair ``(mean, log_var)`` (``heteroscedastic=True``)."""
BATCH_AXIS = "batch"
"""The name of the dynamic batch axis of the input and the outputs."""
OPTIMIZATIONS = ("disable", "basic", "extended", "all")
"""ONNX Runtime's graph optimization levels, by the names of ``onnx_session(optimization=...)``."""

_EXTRA = "install the onnx extra: pip install 'marslgpr-data[onnx]'"


def export_onnx(model: nn.Module, path: str | Path, *, example: Tensor | None = None, opset: int = OPSET) -> Path:
    """Write ``model`` to ``path`` as an ONNX graph in eval mode (no dropout, batch norm's running
    statistics); return the path.

    ``example``: an input the export traces the model on, ``(batch, window, samples)``; by
    default zeros of batch 2 with ``model.config.window`` and ``.samples``, on the model's device.
    The batch axis of the graph is dynamic whatever the example's batch. The file is complete
    or absent: the graph is built in memory and written atomically, an export that fails leaves
    ``path`` as it was, and a path that cannot be written raises ``OutputError`` (before any
    export work when its directory does not exist). ``model`` goes back to the mode (train or
    eval, each submodule's) it was in. ``UsageError`` without the onnx extra.
    """
    _require("onnx")
    target = Path(path)
    if not target.parent.is_dir():
        raise OutputError(f"{target}: cannot write the ONNX model: the directory {target.parent} does not exist")
    if not isinstance(model, nn.Module):
        raise ParameterError("model", f"must be a torch.nn.Module, not {type(model).__name__}")
    if not isinstance(opset, int) or isinstance(opset, bool) or opset < 17:
        raise ParameterError("opset", f"must be a whole number of at least 17 (LayerNormalization), not {opset!r}")
    if example is None:
        example = default_example(model)
    elif not isinstance(example, Tensor) or example.ndim < 1 or not example.is_floating_point():
        raise ParameterError("example", f"must be a floating-point tensor (batch, window, samples), not {example!r}")

    buffer = io.BytesIO()
    with _eval_mode(model), _exportable(opset):
        with torch.no_grad():
            outputs = model(example)
        names = _output_names(outputs)
        axes = {name: {0: BATCH_AXIS} for name in (INPUT_NAME, *names)}
        torch.onnx.export(
            model,
            (example,),
            buffer,
            input_names=[INPUT_NAME],
            output_names=list(names),
            dynamic_axes=axes,
            opset_version=opset,
            **_TORCHSCRIPT_EXPORTER,
        )
    try:
        write_atomically(target, buffer.getbuffer())
    except OSError as exc:
        raise OutputError(f"{target}: cannot write the ONNX model ({exc.strerror or exc})") from None
    return target


def default_example(model: nn.Module, batch: int = 2) -> Tensor:
    """Zeros ``(batch, config.window, config.samples)`` on ``model``'s device: the input a model's
    config says it reads. Batch 2, not 1, so that nothing in the trace can take the batch for a
    constant 1."""
    config = getattr(model, "config", None)
    window, samples = getattr(config, "window", None), getattr(config, "samples", None)
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (window, samples)):
        raise ParameterError(
            "example",
            f"is needed for a {type(model).__name__}: it has no .config with a window and samples to build one",
        )
    parameter = next(iter(model.parameters()), None)
    device = parameter.device if parameter is not None else torch.device("cpu")
    return torch.zeros(batch, window, samples, device=device)


def onnx_session(
    path: str | Path,
    *,
    threads: int | None = None,
    optimization: str = "all",
    providers: Sequence[str] = ("CPUExecutionProvider",),
) -> onnxruntime.InferenceSession:
    """An ONNX Runtime session of the model at ``path``: ``session.run(None, {"bscan": x})`` with
    ``x`` a float32 numpy array ``(batch, window, samples)`` returns ``[displacement]`` (and
    ``log_var``).

    ``threads``: the intra-op threads (None: ONNX Runtime's default, one a physical core);
    the operators run one after another (inter-op 1), the fastest for these chains of layers.
    ``optimization``: ONNX Runtime's graph optimization level, one of ``OPTIMIZATIONS``
    (``"all"``, the default: constants folded, each feed-forward network's bias and erf-GELU one
    ``BiasGelu`` kernel, a linear layer and its activation one ``FusedGemm``).
    """
    ort = _require("onnxruntime")
    if threads is not None and (not isinstance(threads, int) or isinstance(threads, bool) or threads < 1):
        raise ParameterError("threads", f"must be None or a whole number of at least 1, not {threads!r}")
    if optimization not in OPTIMIZATIONS:
        raise ParameterError("optimization", f"must be one of {', '.join(OPTIMIZATIONS)}, not {optimization!r}")
    options = ort.SessionOptions()
    if threads is not None:
        options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = {
        "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
        "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
        "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
        "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
    }[optimization]
    try:
        return ort.InferenceSession(str(path), options, providers=list(providers))
    except Exception as exc:  # onnxruntime raises its own pybind11 errors, not OSError
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise UsageError(f"{path}: ONNX Runtime cannot load it ({first})") from None


def max_difference(model: nn.Module, path: str | Path, bscan: Tensor, *, threads: int | None = None) -> float:
    """The largest absolute difference, over every output and sample, between ``model`` (in eval
    mode, ``torch.inference_mode``, as deployed in PyTorch) and the ONNX model at ``path`` run by
    ONNX Runtime on the CPU, on ``bscan``.

    Where both give NaN the values count as equal; NaN on one side only is an infinite
    difference. ``threads``: ONNX Runtime's intra-op threads (``onnx_session``). ``model`` goes
    back to the mode it was in.
    """
    session = onnx_session(path, threads=threads)
    with _eval_mode(model), torch.inference_mode():
        expected = model(bscan)
    expected = _output_tuple(expected)
    got = session.run(None, {INPUT_NAME: bscan.detach().cpu().numpy().astype(np.float32, copy=False)})
    if len(got) != len(expected):
        raise ParameterError(
            "path", f"holds a model of {len(got)} outputs, but {type(model).__name__} gives {len(expected)}"
        )
    worst = 0.0
    for ours, theirs in zip(expected, got, strict=True):
        ours = ours.detach().cpu().numpy()
        if ours.shape != theirs.shape:
            raise ParameterError("path", f"gives outputs of shape {theirs.shape}, the model {ours.shape}")
        both_nan = np.isnan(ours) & np.isnan(theirs)
        difference = np.where(both_nan, 0.0, np.abs(ours.astype(np.float64) - theirs.astype(np.float64)))
        difference = np.where(np.isnan(difference), math.inf, difference)
        worst = max(worst, float(difference.max(initial=0.0)))
    return worst


def opset_of(path: str | Path) -> int:
    """The default-domain ONNX opset the file at ``path`` imports."""
    onnx = _require("onnx")
    model = onnx.load(str(path), load_external_data=False)
    return next(entry.version for entry in model.opset_import if entry.domain in ("", "ai.onnx"))


def _require(module: str) -> Any:
    """Import ``module`` (onnx or onnxruntime), or raise the one-line ``UsageError`` naming the extra."""
    try:
        if module == "onnx":
            import onnx

            return onnx
        import onnxruntime

        return onnxruntime
    except ImportError:
        raise UsageError(f"{module} is not installed; {_EXTRA}") from None


_TORCHSCRIPT_EXPORTER: dict[str, Any] = (
    {"dynamo": False} if "dynamo" in inspect.signature(torch.onnx.export).parameters else {}
)
"""Selects the TorchScript exporter where torch has a choice (2.5 and later; the default before 2.9)."""


def _output_names(outputs: Any) -> tuple[str, ...]:
    """The ONNX output names for what the model's ``forward`` returned."""
    return OUTPUT_NAMES[: len(_output_tuple(outputs))]


def _output_tuple(outputs: Any) -> tuple[Tensor, ...]:
    """``forward``'s result as a tuple: one tensor (the displacement) or the pair (mean, log_var)."""
    if isinstance(outputs, Tensor):
        return (outputs,)
    if isinstance(outputs, tuple) and len(outputs) == 2 and all(isinstance(o, Tensor) for o in outputs):
        return outputs
    raise ParameterError(
        "model", f"must return a tensor or a pair of tensors (mean, log_var), not {type(outputs).__name__}"
    )


@contextlib.contextmanager
def _eval_mode(model: nn.Module) -> Iterator[None]:
    """Hold every submodule of ``model`` in eval mode, then give each back the mode it had."""
    modes = [(module, module.training) for module in model.modules()]
    model.eval()
    try:
        yield
    finally:
        for module, training in modes:
            module.training = training


@contextlib.contextmanager
def _exportable(opset: int) -> Iterator[None]:
    """What the TorchScript exporter needs to trace the baselines faithfully, for the export only.

    - The transformer layers' fast path off: in eval mode without gradients,
      ``nn.TransformerEncoderLayer`` calls the fused ``aten::_transformer_encoder_layer_fwd``,
      which this exporter cannot write ("not supported"); with it off the layer runs its plain
      modules (the same computation, the one training runs), which export to ordinary ONNX
      operators. The switch is global in torch, so it is put back as it was.
    - Adaptive average pooling to a size that does not divide the input (Wick.*'s 7 x 7 map to
      4 x 4), which the exporter refuses: written exactly as what it is, a fixed averaging
      matrix on each side, ``P_h @ x @ P_w^T`` (two MatMuls). Sizes that divide are written as
      the exporter writes them (one ``AveragePool``), and its translation is registered again
      afterwards.
    - The exporter's warnings about its own deprecation (this module chose it; see the module
      docstring) and the tracer's about Python-side shape checks (the models check the window
      and samples, constant in the graph; the batch axis is the dynamic one) are not shown, nor
      its warning that an LSTM exported at a batch other than 1 may fail at another: Wick.*'s
      LSTM starts from zeros that ONNX's LSTM makes at the running batch (the tests run batches
      1 and 7 of a model exported at batch 2).
    """
    mha = getattr(torch.backends, "mha", None)
    fast = mha.get_fastpath_enabled() if mha is not None else None
    if mha is not None:
        mha.set_fastpath_enabled(False)
    from torch.onnx import symbolic_helper  # the TorchScript exporter's, imported only to export

    pool = symbolic_helper.parse_args("v", "is")(_adaptive_avg_pool2d)
    torch.onnx.register_custom_op_symbolic("aten::adaptive_avg_pool2d", pool, opset)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r".*TorchScript-based ONNX export.*")
            warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"torch\.onnx\.")
            warnings.filterwarnings("ignore", category=torch.jit.TracerWarning)
            warnings.filterwarnings("ignore", message=r"Exporting a model to ONNX with a batch_size other than 1")
            yield
    finally:
        torch.onnx.unregister_custom_op_symbolic("aten::adaptive_avg_pool2d", opset)
        if mha is not None:
            mha.set_fastpath_enabled(fast)


def _pooling_matrix(size_in: int, size_out: int) -> np.ndarray:
    """``(size_out, size_in)``: row ``i`` averages the inputs of adaptive pooling's cell ``i``,
    ``[floor(i * n / m), ceil((i + 1) * n / m))``, as torch's ``adaptive_avg_pool`` does."""
    matrix = np.zeros((size_out, size_in), dtype=np.float32)
    for i in range(size_out):
        start = (i * size_in) // size_out
        end = -((-(i + 1) * size_in) // size_out)
        matrix[i, start:end] = 1.0 / (end - start)
    return matrix


def _adaptive_avg_pool2d(g: Any, x: Any, output_size: list[int]) -> Any:
    """The ONNX symbolic of ``aten::adaptive_avg_pool2d`` for an input of known height and width:
    ``P_h @ x @ P_w^T`` on ``(N, C, H, W)``; where the output size divides the input, the
    ``GlobalAveragePool`` or ``AveragePool`` the exporter itself writes."""
    from torch.onnx import symbolic_helper

    sizes = x.type().varyingSizes() if x.type().kind() == "TensorType" else None
    if sizes is None or len(sizes) != 4 or sizes[2] is None or sizes[3] is None:
        return symbolic_helper._onnx_unsupported("adaptive_avg_pool2d of an input of unknown height and width", x)
    out_h, out_w = output_size * 2 if len(output_size) == 1 else output_size
    height, width = sizes[2], sizes[3]
    if (out_h, out_w) == (1, 1):
        return g.op("GlobalAveragePool", x)
    if height % out_h == 0 and width % out_w == 0:  # uniform cells: the exporter's own translation
        kernel = [height // out_h, width // out_w]
        return g.op("AveragePool", x, kernel_shape_i=kernel, strides_i=kernel)
    rows = g.op("Constant", value_t=torch.from_numpy(_pooling_matrix(height, out_h)))
    columns = g.op("Constant", value_t=torch.from_numpy(np.ascontiguousarray(_pooling_matrix(width, out_w).T)))
    return g.op("MatMul", g.op("MatMul", rows, x), columns)
