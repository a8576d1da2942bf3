"""Window predictions, and the file one run writes per sequence: what the metrics and the EKF read.

A model (or a row that needs none: the wheel encoders, the oracle) gives one displacement per
window of a sequence: ``WindowPredictions``. A window starting at row ``s`` of the sequence's
file and spanning ``span`` steps covers steps ``s + 1 .. s + span`` (``metrics.displacement``),
the traces ``s .. s + span``. A heteroscedastic model adds a variance per window.

``write_predictions`` stores one sequence's predictions of one run as a small HDF5 file: the
windows, the GPR stamps of their first and last trace (so a consumer needs no sequence file to
place them in time), the metres, the variances, and as root attributes the model, its config
and what the run records. docs/format.md ("Predictions files") documents the layout. Files are
built in memory and renamed into place (``atomic``): a path holds a whole file or none.
``read_predictions`` gives it back, refusing a foreign or damaged file with a ``DataError``.

Numpy and h5py only: no torch, so the evaluation and the EKF read predictions without it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .. import __version__
from ..atomic import write_atomically
from ..errors import DataError, OutputError, ParameterError

FORMAT = "marslgpr-predictions"
"""The root ``format`` attribute of every predictions file."""
FORMAT_VERSION = 1
READABLE_VERSIONS = (1,)
FORMAT_DOCUMENT = "docs/format.md (Predictions files) of the marslgpr-data toolkit"

DATASETS: dict[str, tuple[str, str, str]] = {
    "starts": ("int64", "index", "first row s of each window in the sequence file; it covers steps s+1..s+span"),
    "stamps": ("float64", "s", "gpr/stamps of each window's first and last trace (rows s and s+span)"),
    "prediction": ("float64", "m", "predicted signed along-track displacement over the window"),
    "variance": ("float64", "m^2", "predicted variance of the displacement (a heteroscedastic model only)"),
}
"""Each dataset's (dtype, units, description): what the file writes in their attributes."""
REQUIRED = ("starts", "stamps", "prediction")


@dataclass(frozen=True, eq=False)
class WindowPredictions:
    """One sequence's predictions, one per window: what any model hands to the metrics.

    The arrays are normalised on construction (``starts`` int64, the others float64, copies
    only where a conversion is needed); a shape that does not fit raises ``ParameterError``
    naming the field.
    """

    sequence: str
    starts: np.ndarray
    """The first row of each window in the sequence's file (``SequenceDataset``'s ``index``), (n,)."""
    prediction: np.ndarray
    """Metres over the window, (n,); NaN where the model gives none."""
    span: int
    """Steps a window spans (a window of k traces: k - 1)."""
    variance: np.ndarray | None = field(default=None, kw_only=True)
    """m², per window, (n,): a heteroscedastic model's predicted variance; NaN where it gives none."""
    stamps: np.ndarray | None = field(default=None, kw_only=True)
    """(n, 2) seconds since the Unix epoch: the GPR stamps of rows ``s`` and ``s + span``."""

    def __post_init__(self) -> None:
        if not isinstance(self.sequence, str) or not self.sequence:
            raise ParameterError("sequence", f"must be a sequence name, not {self.sequence!r}")
        if not isinstance(self.span, int | np.integer) or isinstance(self.span, bool) or self.span < 1:
            raise ParameterError("span", f"must be a whole number of steps, at least 1, not {self.span!r}")
        object.__setattr__(self, "span", int(self.span))
        starts = np.asarray(self.starts)
        if starts.ndim != 1:
            raise ParameterError("starts", f"must be one row index per window, shape (n,), not {starts.shape}")
        whole = np.issubdtype(starts.dtype, np.integer) or (
            np.issubdtype(starts.dtype, np.floating) and bool(np.all(np.isfinite(starts) & (starts % 1 == 0)))
        )
        if starts.size and not whole:
            raise ParameterError("starts", f"must be whole row indices, not {starts.dtype} values")
        starts = starts.astype(np.int64, copy=False)
        if starts.size and starts.min() < 0:
            raise ParameterError("starts", f"must be rows of the sequence file (0 or more), not {int(starts.min())}")
        object.__setattr__(self, "starts", starts)
        n = starts.size
        object.__setattr__(self, "prediction", _per_window("prediction", self.prediction, n))
        if self.variance is not None:
            variance = _per_window("variance", self.variance, n)
            if np.any(variance < 0):  # NaN compares False: a window without a variance is allowed
                raise ParameterError("variance", f"must be 0 or more (m²), not {float(variance[variance < 0][0])}")
            object.__setattr__(self, "variance", variance)
        if self.stamps is not None:
            stamps = np.asarray(self.stamps, dtype=np.float64)
            if stamps.shape != (n, 2):
                raise ParameterError(
                    "stamps", f"must be shape ({n}, 2): each window's first and last stamp, not {stamps.shape}"
                )
            object.__setattr__(self, "stamps", stamps)

    def __len__(self) -> int:
        return int(self.starts.size)


def _per_window(name: str, values: Any, n: int) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.shape != (n,):
        raise ParameterError(name, f"must hold one value per window, shape ({n},), not {array.shape}")
    return array


def with_stamps(predictions: WindowPredictions, gpr_stamps: np.ndarray) -> WindowPredictions:
    """``predictions`` with the stamps of each window's first and last trace, from the sequence
    file's ``gpr/stamps`` (``SequenceFile.read("gpr/stamps")``)."""
    gpr_stamps = np.asarray(gpr_stamps, dtype=np.float64)
    if gpr_stamps.ndim != 1:
        raise ParameterError("gpr_stamps", f"must be a file's gpr/stamps, shape (N,), not {gpr_stamps.shape}")
    last = predictions.starts + predictions.span
    if last.size and last.max() >= gpr_stamps.size:
        raise ParameterError(
            "gpr_stamps",
            f"hold {gpr_stamps.size} traces, but a window of {predictions.sequence} ends at row {int(last.max())}: "
            "not that sequence's stamps",
        )
    return replace(predictions, stamps=np.stack([gpr_stamps[predictions.starts], gpr_stamps[last]], axis=1))


@dataclass(frozen=True)
class PredictionsFile:
    """What a predictions file holds."""

    predictions: WindowPredictions
    model: str
    """The model's name, e.g. ``GPRFormer``, ``Wick.*``, ``Wheel encoders``."""
    config: dict[str, Any]
    """The model's configuration (``GPRFormerConfig.to_dict()``, ...)."""
    run: dict[str, Any]
    """What the run recorded: toolkit version, seed, checkpoint, sha256 of the data, ..."""
    created: str = ""
    """When the file was written, ISO 8601 UTC."""


def _json(name: str, value: Mapping[str, Any]) -> str:
    if not isinstance(value, Mapping):
        raise ParameterError(name, f"must be a mapping (a dict), not {type(value).__name__}")
    try:
        return json.dumps(dict(value), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, f"must hold only JSON values (str, numbers, lists, dicts): {exc}") from None


def predictions_image(
    predictions: WindowPredictions, *, model: str, config: Mapping[str, Any], run: Mapping[str, Any] | None = None
) -> bytes:
    """The bytes of a predictions file, built in memory (``write_predictions`` writes them)."""
    if not isinstance(predictions, WindowPredictions):
        raise ParameterError("predictions", f"must be WindowPredictions, not {type(predictions).__name__}")
    if predictions.stamps is None:
        raise ParameterError(
            "predictions",
            f"of {predictions.sequence} have no stamps: the file records them; give them with "
            "with_stamps(predictions, sequence_file.read('gpr/stamps'))",
        )
    if not isinstance(model, str) or not model:
        raise ParameterError("model", f"must name the model, not {model!r}")
    attrs = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "description": (
            f"Window predictions of {model} on sequence {predictions.sequence}: one row per window of "
            f"{predictions.span + 1} GPR traces, the metres the rover moved over its {predictions.span} steps "
            "(starts: its first row in the sequence file; stamps: its first and last trace's gpr/stamps)."
        ),
        "format_document": FORMAT_DOCUMENT,
        "sequence": predictions.sequence,
        "span": predictions.span,
        "model": model,
        "config": _json("config", config),
        "run": _json("run", run or {}),
        "toolkit_version": __version__,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    arrays = {"starts": predictions.starts, "stamps": predictions.stamps, "prediction": predictions.prediction}
    if predictions.variance is not None:
        arrays["variance"] = predictions.variance
    with h5py.File(f"predictions-{id(predictions)}.h5", "w", driver="core", backing_store=False, libver="v110") as f:
        for key, value in attrs.items():
            f.attrs[key] = value
        for name, data in arrays.items():
            dtype, units, description = DATASETS[name]
            data = np.ascontiguousarray(data, dtype=dtype)
            dataset = f.create_dataset(
                name,
                data=data,
                maxshape=(None, *data.shape[1:]),
                chunks=(max(1, min(len(data), 1 << 15)), *data.shape[1:]),
                compression="gzip",
                compression_opts=4,
                shuffle=True,
                fletcher32=True,
            )
            dataset.attrs["units"] = units
            dataset.attrs["description"] = description
        f.flush()
        return f.id.get_file_image()


def write_predictions(
    path: str | Path,
    predictions: WindowPredictions,
    *,
    model: str,
    config: Mapping[str, Any],
    run: Mapping[str, Any] | None = None,
) -> Path:
    """Write one sequence's predictions of one run to ``path``, atomically (a whole file or, on
    failure, the path as it was); ``OutputError`` if it cannot be written. Returns the path.

    ``predictions`` must carry its stamps (``with_stamps``); ``config`` and ``run`` are stored as
    JSON (``run``: whatever the run records, e.g. the toolkit version, the seed, the data's sha256).
    """
    target = Path(path)
    image = predictions_image(predictions, model=model, config=config, run=run)
    try:
        write_atomically(target, image)
    except OSError as exc:
        raise OutputError(f"{target}: cannot write the predictions ({exc.strerror or exc})") from None
    return target


_H5_ERRORS = (KeyError, OSError, RuntimeError, ValueError, TypeError)
"""What h5py raises on a corrupt or truncated file."""


def read_predictions(path: str | Path) -> PredictionsFile:
    """A predictions file that ``write_predictions`` wrote; ``DataError`` naming the file if it is
    missing, not a predictions file, of a version this toolkit does not read, or damaged."""
    path = Path(path)
    if path.is_dir():
        raise DataError(f"{path}: a directory, not a predictions file")
    if not path.exists():
        raise DataError(f"{path}: no such file")
    if path.is_file() and not h5py.is_hdf5(path):
        from ..h5.schema import _what_it_is  # the sequence reader's few words on a foreign file

        raise DataError(f"{path}: not a predictions file: not HDF5 ({_what_it_is(path)})")
    try:
        handle = h5py.File(path, "r")
    except _H5_ERRORS as exc:
        raise DataError(
            f"{path}: not a readable HDF5 file, or a corrupt one ({exc}); write the predictions again"
        ) from None
    with handle as f:
        attrs = _root_attrs(path, f)
        arrays = {}
        for name in DATASETS:
            if name not in f:
                if name in REQUIRED:
                    raise DataError(f"{path}: dataset {name} is missing; write the predictions again")
                continue
            try:
                arrays[name] = f[name][()]
            except _H5_ERRORS as exc:
                raise DataError(f"{path}: dataset {name} is corrupt ({exc}); write the predictions again") from None
    try:
        predictions = WindowPredictions(
            attrs["sequence"],
            arrays["starts"],
            arrays["prediction"],
            attrs["span"],
            variance=arrays.get("variance"),
            stamps=arrays["stamps"],
        )
    except ParameterError as exc:
        raise DataError(f"{path}: the datasets do not fit together ({exc}); write the predictions again") from None
    return PredictionsFile(predictions, attrs["model"], attrs["config"], attrs["run"], attrs["created"])


def _root_attrs(path: Path, f: h5py.File) -> dict[str, Any]:
    """The root attributes of a predictions file, checked and decoded."""
    try:
        raw = {key: f.attrs[key] for key in f.attrs}
    except _H5_ERRORS as exc:
        raise DataError(f"{path}: its attributes are corrupt ({exc}); write the predictions again") from None
    raw = {k: v.item() if isinstance(v, np.generic) else v for k, v in raw.items()}
    kind = raw.get("format")
    if kind != FORMAT:
        if kind is None and "format_version" in raw and "sequence" in raw:
            what = "a converted sequence file"
        elif kind is None:
            what = "an HDF5 file without a format attribute"
        else:
            what = f"an HDF5 file of format {kind!r}"
        raise DataError(f"{path}: not a predictions file ({what}); give a file that write_predictions wrote")
    version = raw.get("format_version")
    if version not in READABLE_VERSIONS:
        newer = isinstance(version, int) and version > FORMAT_VERSION
        raise DataError(
            f"{path}: predictions format version {version!r}, this toolkit reads versions "
            f"{', '.join(map(str, READABLE_VERSIONS))}; "
            + ("a newer marslgpr-data wrote it: upgrade the toolkit" if newer else "write the predictions again")
        )
    out: dict[str, Any] = {}
    for key, kinds in (("sequence", str), ("span", int), ("model", str), ("created", str)):
        value = raw.get(key)
        if not isinstance(value, kinds) or isinstance(value, bool):
            state = "missing" if key not in raw else "corrupt"
            raise DataError(f"{path}: attribute {key} is {state}; write the predictions again")
        out[key] = value
    for key in ("config", "run"):
        value = raw.get(key)
        try:
            decoded = json.loads(value) if isinstance(value, str) else None
        except ValueError:
            decoded = None
        if not isinstance(decoded, dict):
            state = "missing" if key not in raw else "corrupt (not a JSON object)"
            raise DataError(f"{path}: attribute {key} is {state}; write the predictions again")
        out[key] = decoded
    return out
