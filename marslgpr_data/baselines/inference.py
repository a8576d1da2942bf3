"""A trained model's predictions over a dataset, one ``WindowPredictions`` a sequence.

Any displacement model (``models``' contract) predicts here: a window of ``window`` traces
starting at row ``i`` gives the displacement over its last ``span`` steps, which the metrics
read as a window starting at row ``i + window - 1 - span`` spanning ``span`` steps. A model
trained with ``direction="magnitude"`` predicts a size; its sign is the wheel encoders' over
the same steps.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn
from torch.utils.data import DataLoader

from .. import interrupt
from ..datasets import SequenceDataset, collate_windows
from ..errors import DataError, ParameterError
from ..h5 import open_sequence
from .predictions import WindowPredictions
from .runs import Run
from .training import resolve_device


def load_model(run: Run, epoch: int | None = None, device: str = "cpu") -> nn.Module:
    """The run's model with the weights of ``epoch`` (default: its last), in eval mode."""
    state = run.load_checkpoint(epoch)
    net = run.kind.build(run.config)
    net.load_state_dict(state["model_state"])
    return net.to(resolve_device(device)).eval()


def dataset_for(net: nn.Module, data: str, split: str | None = "test", **kwargs: object) -> SequenceDataset:
    """The windows ``net`` reads, of the sequences of ``split`` in ``data`` (its config's window
    and filters; every window, stride 1)."""
    config = net.config
    kwargs.setdefault("cache_filtered", False)  # each window is read once: filter it as it is drawn
    try:
        ds = SequenceDataset(data, split=split, window=config.window, filters=config.filters, **kwargs)  # type: ignore[arg-type]
    except ParameterError as exc:
        if exc.parameter != "window":
            raise
        raise DataError(
            f"{data}: no sequence of the {split} split is as long as the {config.window} traces a window of "
            f"{type(net).__name__} needs ({exc.problem})"
        ) from None
    if ds.samples != config.samples:
        raise DataError(
            f"{data}: traces of {ds.samples} samples; the model was trained on traces of {config.samples}: "
            "evaluate it on data of the rig it was trained on"
        )
    return ds


@torch.inference_mode()
def predict(
    net: nn.Module, ds: SequenceDataset, *, direction: str | None = None, batch_size: int = 256
) -> list[WindowPredictions]:
    """``net``'s prediction for every window of ``ds`` (on the model's device), per sequence."""
    config = net.config
    direction = config.direction if direction is None else direction
    if ds.window != config.window:
        raise ParameterError("ds", f"has windows of {ds.window} traces; the model reads {config.window}")
    device = next(net.parameters()).device
    was_training = net.training
    net.eval()
    index, value, variance = [], [], []
    for batch in DataLoader(ds, batch_size=batch_size, shuffle=False, collate_fn=collate_windows):
        out = net(batch["bscan"].to(device))
        if isinstance(out, tuple):
            value.append(out[0].float().cpu().numpy())
            variance.append(out[1].float().exp().cpu().numpy())
        else:
            value.append(out.float().cpu().numpy())
        index.append(np.asarray(batch["index"]))
        interrupt.checkpoint()
    net.train(was_training)
    starts_all = np.concatenate(index) if index else np.empty(0, np.int64)
    values = np.concatenate(value).astype(np.float64) if value else np.empty(0)
    variances = np.concatenate(variance).astype(np.float64) if variance else None
    span = config.span
    out_predictions = []
    for k, name in enumerate(ds.sequences):
        rows = ds.windows_of(name)  # the DataLoader kept the dataset's order
        starts = starts_all[rows] + config.window - 1 - span
        prediction = values[rows]
        if direction == "magnitude":
            prediction = np.abs(prediction) * _wheel_sign(ds.paths[k], starts, span)
        out_predictions.append(
            WindowPredictions(name, starts, prediction, span, variance=None if variances is None else variances[rows])
        )
    return out_predictions


def _wheel_sign(path: Path, starts: np.ndarray, span: int) -> np.ndarray:
    """The sign of the encoders' distance over each window's span (0 where they did not turn)."""
    with open_sequence(path) as f:
        if "wheels" not in f.streams:
            raise DataError(
                f"{path}: has no wheel encoders to sign a magnitude model's predictions; use a signed model"
            )
        wheel = f.read("aligned/wheel_distance")
    return np.sign(wheel[starts + span] - wheel[starts])
