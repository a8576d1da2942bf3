"""``SequenceDataset``: windows of k consecutive GPR traces and how far the rover moved."""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset, default_collate

from ..catalogue import SPLITS, load_manifest
from ..errors import DataError, ParameterError
from ..h5 import open_sequence
from ..words import plural
from .filters import FilterChain, Step, resolve_filters
from .windows import check_window, window_starts

TARGETS = ("displacement", "step_displacement", "wheel_displacement")


@dataclass
class _Arrays:
    """What a sequence contributes to windows; small enough to keep in memory."""

    traces: np.ndarray
    stamps: np.ndarray
    steps: np.ndarray
    wheel: np.ndarray
    yaw: np.ndarray
    valid: np.ndarray


@dataclass
class _Windows:
    """Every window's values, one row per dataset index (filled one sequence at a time, when a
    process first needs it), so that a batch is one fancy index per field."""

    displacement: np.ndarray  # (n,) float32
    steps: np.ndarray  # (n, window) float32
    wheel: np.ndarray  # (n,) float32
    stamps: np.ndarray  # (n, window) float64
    yaw: np.ndarray  # (n, window) float32
    valid: np.ndarray  # (n,) bool
    bscan: np.ndarray | None  # (n, window, samples) float32, the filtered windows; None unless cache_filtered
    loaded: np.ndarray  # (sequences,) bool: which sequences' rows are filled (all but the B-scans)
    filtered: np.ndarray  # (sequences,) bool: which sequences' B-scans are filled


Root = str | Path | Sequence[str | Path]
"""A directory of converted sequences, one converted ``.h5`` file, or a list of such files."""


def _files(root: Root) -> list[Path]:
    if isinstance(root, str | Path):
        path = Path(root)
        if path.is_file():
            if path.suffix != ".h5":
                raise ParameterError("root", f"is {path}, not a directory or a converted .h5 file")
            return [path]
        if not path.is_dir():
            raise DataError(
                f"{path}: no such directory of converted sequences (nor .h5 file); run `marslgpr-data convert` first"
            )
        files = sorted(path.glob("*.h5"))
        if not files:
            raise DataError(f"{path}: no .h5 files; convert sequences into it with `marslgpr-data convert`")
        return files
    files = [Path(p) for p in root]
    if not files:
        raise ParameterError("root", "is an empty list; give a directory or .h5 files")
    for path in files:
        if path.suffix != ".h5":
            raise ParameterError("root", f"lists {path}, not a converted .h5 file")
        if not path.is_file():
            raise DataError(f"{path}: no such converted .h5 file; run `marslgpr-data convert` first")
    return files


def converted_sequences(root: Root, manifest: str | Path | None = None) -> dict[str, tuple[Path, str | None]]:
    """Every converted sequence of ``root`` (a directory, one .h5 file, or a list of them): its
    file and its split (the one recorded at conversion, or the one ``manifest`` gives).
    Refuses files of another format version, and two files of one sequence."""
    found: dict[str, tuple[Path, str | None]] = {}
    for path in _files(root):
        with open_sequence(path) as f:
            if f.sequence in found:
                raise DataError(f"{found[f.sequence][0]} and {path} are both sequence {f.sequence}; keep one")
            found[f.sequence] = (path, f.split)
    if manifest is not None:
        listed = {s.name: s.split for s in load_manifest(manifest).sequences}
        found = {name: (path, listed.get(name)) for name, (path, _) in found.items()}
    return found


Identity = tuple[int, int, int, int]


def _rows(block: slice) -> str:
    return f"{'' if block.start is None else block.start}:{'' if block.stop is None else block.stop}"


def _read(path: Path, identity: Identity) -> _Arrays:
    """The arrays of the file the dataset was built from; ``DataError`` if the path now holds another."""
    with open_sequence(path) as f:
        if f.identity() != identity:
            raise DataError(
                f"{path}: the file changed since the dataset was built (converted again or replaced); "
                "build the dataset again"
            )
        return _Arrays(
            traces=f.read("gpr/traces"),
            stamps=f.read("gpr/stamps"),
            steps=f.read("aligned/displacement"),
            wheel=f.read("aligned/wheel_distance"),
            yaw=f.read("aligned/yaw"),
            valid=f.read("aligned/valid"),
        )


class WindowBatch(Sequence[dict[str, Any]]):
    """A batch of samples gathered at once (``SequenceDataset.__getitems__``): one tensor a field
    over the whole batch, ``columns``, already in the form the default collate would give.

    It is a sequence of samples, so the default collate stacks it like a list of ``ds[i]``; each
    sample's tensors are views of the batch's. ``collate_windows`` returns ``columns`` directly.
    """

    def __init__(self, columns: dict[str, Any], target: str) -> None:
        self.columns = columns
        self.target = target
        """Which field ``target`` is (a sample's ``target`` is that field's own value)."""
        self._samples: list[dict[str, Any]] | None = None

    def __len__(self) -> int:
        return len(self.columns["sequence"])

    def __getitem__(self, i: int) -> dict[str, Any]:  # type: ignore[override]
        return self._unbound()[i]

    def _unbound(self) -> list[dict[str, Any]]:
        """The samples, made once, all together (``unbind`` views: one call a field, not a sample)."""
        if self._samples is None:
            fields = {
                key: column.unbind(0) if isinstance(column, torch.Tensor) else column
                for key, column in self.columns.items()
            }
            fields["index"] = self.columns["index"].tolist()
            fields["valid"] = self.columns["valid"].tolist()
            fields["target"] = fields[self.target]
            keys = list(fields)
            self._samples = [dict(zip(keys, values, strict=True)) for values in zip(*fields.values(), strict=True)]
        return self._samples


def collate_windows(batch: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The DataLoader's ``collate_fn`` for a ``SequenceDataset``: the gathered batch as it is
    (``WindowBatch.columns``, the very batch the default collate would build, without taking it
    apart and stacking it again); anything else (samples through ``transforms``) goes to the
    default collate."""
    if isinstance(batch, WindowBatch):
        return dict(batch.columns)
    return default_collate(batch)


class SequenceDataset(Dataset):
    """Windows of ``window`` consecutive stacked GPR traces from converted sequence files:
    those of a directory ``root``, or the one ``.h5`` file or list of files ``root`` names.

    A sample is a dict: ``bscan`` (float32 tensor ``(window, 200)``, filtered), ``displacement``
    (metres along the body x axis from the first to the last trace of the window),
    ``step_displacement`` (``(window,)``: 0, then the step to each trace from the one before),
    ``wheel_displacement`` (what the encoders say over the window), ``stamps``, ``yaw``,
    ``sequence``, ``index`` (the window's first row in the file), ``valid`` (the reference covers
    the window), and ``target`` (the one named by ``target``).

    Windows never cross a sequence's end, a gap of more than ``max_gap_s`` in the GPR stream,
    or (with ``require_reference``) a stretch where the reference is masked, and lie inside
    ``rows`` (``{sequence: slice}``) where it names their sequence. A window longer than every
    sequence raises ``ParameterError``; one longer than some warns, naming them. Files are opened
    lazily in each process (so DataLoader workers work under fork and spawn), each sequence's
    arrays are read once, and filtered windows are cached unless ``cache_filtered=False``.

    A DataLoader with a ``batch_size`` fetches a batch with ``__getitems__``: every field of the
    batch in one gather from arrays of every window's values, which the default collate then
    stacks into exactly the batch that ``ds[i]`` sample by sample would give. With ``transforms``
    it falls back to ``ds[i]`` for each index, so a transform still sees one sample at a time.

    The index of windows is built from the files as they are at construction: when a process
    first reads a sequence's arrays, it checks (one ``fstat``) that the file is still the one
    the index came from, and raises ``DataError`` if it was converted again or replaced.
    A damaged file raises ``DataError`` naming it, at construction or on that first read.
    """

    def __init__(
        self,
        root: Root,
        split: str | None = None,
        sequences: Sequence[str] | None = None,
        window: int = 10,
        stride: int = 1,
        filters: str | FilterChain | Sequence[Step] | None = "paper",
        target: str = "displacement",
        transforms: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
        *,
        max_gap_s: float = 1.0,
        require_reference: bool = True,
        manifest: str | Path | None = None,
        cache_filtered: bool = True,
        rows: Mapping[str, slice] | None = None,
    ) -> None:
        self.root = Path(root) if isinstance(root, str | Path) else [Path(p) for p in root]
        if split is not None and split not in SPLITS:
            raise ParameterError("split", f"must be {', '.join(map(repr, SPLITS))} or None, not {split!r}")
        if target not in TARGETS:
            raise ParameterError("target", f"must be one of {', '.join(TARGETS)}, not {target!r}")
        if transforms is not None and not callable(transforms):
            raise ParameterError("transforms", f"must be a callable taking and returning a sample, not {transforms!r}")
        if isinstance(sequences, str):
            raise ParameterError("sequences", f"must be a list of sequence names, not one name {sequences!r}")
        self.window, self.stride, max_gap_s = check_window(window, stride, max_gap_s)
        self.target = target
        self.filters = filters
        self.transforms = transforms
        self.require_reference = require_reference
        self.cache_filtered = cache_filtered
        known = converted_sequences(self.root, manifest)
        names = self._select(known, split, sequences)
        self.sequences = names
        self.paths = [known[n][0] for n in names]
        self.splits = {n: known[n][1] for n in names}
        self.rows = self._check_rows(rows)
        index = []
        self._identities: list[Identity] = []  # travels to DataLoader workers with the rest of the state
        lengths = {}
        samples: dict[int, Path] = {}
        for k, (name, path) in enumerate(zip(names, self.paths, strict=True)):
            with open_sequence(path) as f:
                self._identities.append(f.identity())
                samples.setdefault(f.length_of_row("gpr/traces"), path)
                stamps = f.read("gpr/stamps")
                valid = f.read("aligned/valid") if require_reference else np.ones(stamps.size, bool)
            first, stop, _ = self.rows.get(name, slice(None)).indices(stamps.size)
            lengths[name] = max(0, stop - first)
            usable = np.zeros(stamps.size, bool)
            usable[first:stop] = valid[first:stop]
            for start in window_starts(stamps, usable, self.window, self.stride, max_gap_s):
                index.append((k, int(start)))
        self._check_lengths(lengths)
        self.samples = self._trace_length(samples)
        """Samples per trace, the same in every file (a file says its own: 200 on MarsLGPR, 201 on CMU-GPR)."""
        self.filters.check((self.window, self.samples))
        self._index = np.array(index, dtype=np.int64).reshape(-1, 2)
        # The windows of sequence k are rows _bounds[k]:_bounds[k + 1] of the index (built in order).
        self._bounds = np.searchsorted(self._index[:, 0], np.arange(len(names) + 1))
        self._arrays: dict[int, _Arrays] = {}
        self._windows: _Windows | None = None

    @staticmethod
    def _trace_length(samples: dict[int, Path]) -> int:
        if len(samples) > 1:
            shown = ", ".join(f"{n} in {p.name}" for n, p in sorted(samples.items()))
            raise ParameterError(
                "root",
                f"holds files of different trace lengths ({shown}): windows of them cannot be batched "
                "together; make one dataset per rig",
            )
        return next(iter(samples), 0)

    def _select(
        self, known: dict[str, tuple[Path, str | None]], split: str | None, sequences: Sequence[str] | None
    ) -> list[str]:
        if sequences is None:
            return [n for n in known if split is None or known[n][1] == split]
        unknown = [s for s in sequences if s not in known]
        if unknown:
            raise ParameterError(
                "sequences", f"names no sequence {', '.join(unknown)} of {self.root}; it has {', '.join(sorted(known))}"
            )
        other = [s for s in sequences if split is not None and known[s][1] != split]
        if other:
            raise ParameterError("sequences", f"names {', '.join(other)}, not of the {split} split")
        return list(dict.fromkeys(sequences))

    def _check_rows(self, rows: Mapping[str, slice] | None) -> dict[str, slice]:
        if rows is None:
            return {}
        if not isinstance(rows, Mapping):
            raise ParameterError("rows", f"must map sequence names to slices of rows, not {rows!r}")
        for name, block in rows.items():
            if name not in self.sequences:
                raise ParameterError("rows", f"names {name!r}, not one of the dataset's sequences")
            consecutive = isinstance(block, slice) and block.step in (None, 1)
            if not consecutive or not all(
                e is None or isinstance(e, numbers.Integral) for e in (block.start, block.stop)
            ):
                raise ParameterError("rows", f"of {name} must be a slice of consecutive rows, not {block!r}")
        return dict(rows)

    def _check_lengths(self, lengths: dict[str, int]) -> None:
        """Refuse a window longer than every sequence; name the sequences it is longer than."""
        short = {name: n for name, n in lengths.items() if n < self.window}
        if not short:
            return
        described = ", ".join(
            f"{name} ({plural(n, 'trace')}{' in rows ' + _rows(self.rows[name]) if name in self.rows else ''})"
            for name, n in short.items()
        )
        if len(short) == len(lengths):
            longest = max(lengths, key=lambda name: lengths[name])
            raise ParameterError(
                "window",
                f"is {plural(self.window, 'trace')}, longer than every sequence: the longest, {longest}, has "
                f"{plural(lengths[longest], 'trace')}; choose a window of at most {lengths[longest]}",
            )
        warnings.warn(
            f"a window of {plural(self.window, 'trace')} is longer than {described}: "
            "skipped, no window of them is used",
            stacklevel=3,
        )

    def __len__(self) -> int:
        return len(self._index)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_arrays"], state["_windows"] = {}, None  # each worker reads its own
        return state

    def _sequence(self, k: int) -> _Arrays:
        arrays = self._arrays.get(k)
        if arrays is None:
            arrays = self._arrays[k] = _read(self.paths[k], self._identities[k])
        return arrays

    def window_targets(self, sequence: str) -> dict[str, np.ndarray]:
        """Every window of ``sequence`` without its B-scan (nothing is filtered): ``index`` (its
        first row), ``displacement``, ``wheel_displacement`` and ``valid``, in time order: what
        a window-level estimator is scored on, and what the wheel baselines read."""
        if sequence not in self.sequences:
            raise ParameterError("sequence", f"is {sequence!r}, not one of {', '.join(self.sequences)}")
        k = self.sequences.index(sequence)
        windows, block = self._filled(k, bscans=False), slice(self._bounds[k], self._bounds[k + 1])
        return {
            "index": self._index[block, 1].copy(),
            "displacement": windows.displacement[block].copy(),
            "wheel_displacement": windows.wheel[block].copy(),
            "valid": windows.valid[block].copy(),
        }

    def _filled(self, k: int, bscans: bool = True) -> _Windows:
        """The per-window arrays, with the rows of sequence ``k`` filled: all of its windows at
        once (and, with ``bscans`` and the cache on, their filtered B-scans)."""
        windows = self._windows
        if windows is None:
            n, w, m = len(self), self.window, len(self.sequences)
            windows = self._windows = _Windows(
                displacement=np.empty(n, np.float32),
                steps=np.empty((n, w), np.float32),
                wheel=np.empty(n, np.float32),
                stamps=np.empty((n, w), np.float64),
                yaw=np.empty((n, w), np.float32),
                valid=np.empty(n, bool),
                bscan=np.empty((n, w, self.samples), np.float32) if self.cache_filtered else None,
                loaded=np.zeros(m, bool),
                filtered=np.zeros(m, bool),
            )
        todo_bscans = bscans and windows.bscan is not None and not windows.filtered[k]
        if windows.loaded[k] and not todo_bscans:
            return windows
        block = slice(self._bounds[k], self._bounds[k + 1])
        rows = self._index[block, 1][:, None] + np.arange(self.window)[None, :]
        if not windows.loaded[k]:
            arrays = self._sequence(k)
            steps = arrays.steps[rows]
            steps[:, 0] = 0.0  # a window's displacement is the sum of its steps after the first trace
            windows.displacement[block] = steps.sum(axis=1)
            windows.steps[block] = steps
            windows.wheel[block] = arrays.wheel[rows[:, -1]] - arrays.wheel[rows[:, 0]]
            windows.stamps[block] = arrays.stamps[rows]
            windows.yaw[block] = arrays.yaw[rows]
            windows.valid[block] = arrays.valid[rows].all(axis=1)
            windows.loaded[k] = True
        if todo_bscans:
            assert windows.bscan is not None
            # All of a sequence's windows in one vectorised call: far cheaper than one by one.
            windows.bscan[block] = self.filters(self._sequence(k).traces[rows])
            windows.filtered[k] = True
        return windows

    @property
    def filters(self) -> FilterChain:
        return self._filters

    @filters.setter
    def filters(self, value: str | FilterChain | Sequence[Step] | None) -> None:
        """Another chain: windows filtered by the old one are dropped."""
        self._filters = resolve_filters(value)
        if getattr(self, "samples", None):
            self._filters.check((self.window, self.samples))
        self._windows = None

    @property
    def cache_filtered(self) -> bool:
        return self._cache_filtered

    @cache_filtered.setter
    def cache_filtered(self, value: bool) -> None:
        self._cache_filtered = bool(value)
        self._windows = None

    def bscan(self, i: int) -> np.ndarray:
        """The filtered window ``i``, ``(window, samples)`` float32, a new array each call."""
        k, start = (int(v) for v in self._index[i])
        bscans = self._filled(k).bscan if self.cache_filtered else None
        if bscans is None:
            return self.filters(self._sequence(k).traces[start : start + self.window])
        return bscans[i].copy()  # a caller may change it in place

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        i = int(i) % len(self)
        k, start = (int(v) for v in self._index[i])
        windows = self._filled(k, bscans=False)  # the B-scan comes from bscan(), cached or not
        sample = {
            "bscan": torch.from_numpy(self.bscan(i)),
            "displacement": torch.tensor(float(windows.displacement[i]), dtype=torch.float32),
            "step_displacement": torch.from_numpy(windows.steps[i].copy()),  # copies: a caller may change them
            "wheel_displacement": torch.tensor(float(windows.wheel[i]), dtype=torch.float32),
            "stamps": torch.from_numpy(windows.stamps[i].copy()),
            "yaw": torch.from_numpy(windows.yaw[i].copy()),
            "sequence": self.sequences[k],
            "index": start,
            "valid": bool(windows.valid[i]),
        }
        sample["target"] = sample[self.target]
        return self.transforms(sample) if self.transforms is not None else sample

    def __getitems__(self, indices: Sequence[int]) -> WindowBatch | list[dict[str, Any]]:
        """The samples ``[self[i] for i in indices]``, gathered at once; what a DataLoader with a
        ``batch_size`` (or a ``batch_sampler``) calls for each batch, since torch 2.1.

        The DataLoader hands what this returns to its ``collate_fn``, which the default collate
        reads as a list of samples (``batch[0]`` is the first): so it is a list of the same
        dicts, with the same keys in the same order, dtypes and shapes, and the batch the default
        collate makes of it is the one it would make of ``self[i]`` one by one. Each field is one
        fancy index of the per-window arrays over the whole batch (the B-scans from the cache of
        filtered windows; with ``cache_filtered=False``, the raw windows filtered in one call),
        held by a ``WindowBatch``, whose samples are views of those batch tensors, which the
        default collate copies into the batch; ``collate_windows`` hands the gathered batch over
        as it is, without that round trip. With ``transforms``, it falls back to ``self[i]`` for
        each index, so that a transform still sees one sample at a time, as it would without a
        batch.
        """
        if self.transforms is not None:
            return [self[i] for i in indices]
        positions = np.asarray(indices)
        if positions.size == 0:
            return []
        if positions.ndim != 1 or positions.dtype.kind not in "iu":
            raise TypeError(f"indices must be a list of whole numbers, not {indices!r}")
        n = len(self)
        outside = (positions < -n) | (positions >= n)
        if outside.any():
            raise IndexError(int(positions[outside][0]))
        positions = positions.astype(np.int64) % n
        ks = self._index[positions, 0]
        for k in np.unique(ks).tolist():
            windows = self._filled(k)
        if windows.bscan is not None:
            bscan = windows.bscan[positions]
        else:
            raw = np.empty((positions.size, self.window, self.samples), np.float32)
            for k in np.unique(ks).tolist():
                where = np.flatnonzero(ks == k)
                rows = self._index[positions[where], 1][:, None] + np.arange(self.window)[None, :]
                raw[where] = self._sequence(k).traces[rows]
            bscan = self.filters(raw)
        columns: dict[str, Any] = {
            "bscan": torch.from_numpy(bscan),
            "displacement": torch.from_numpy(windows.displacement[positions]),
            "step_displacement": torch.from_numpy(windows.steps[positions]),
            "wheel_displacement": torch.from_numpy(windows.wheel[positions]),
            "stamps": torch.from_numpy(windows.stamps[positions]),
            "yaw": torch.from_numpy(windows.yaw[positions]),
            "sequence": [self.sequences[k] for k in ks.tolist()],
            "index": torch.from_numpy(self._index[positions, 1]),
            "valid": torch.from_numpy(windows.valid[positions]),
        }
        columns["target"] = columns[self.target]
        return WindowBatch(columns, self.target)

    def plot(self, i: int, out: str | Path | None = None, **options: Any) -> Any:
        """Sample ``i`` drawn: its B-scan against two-way time and the displacement through it
        (a matplotlib ``Figure``; with ``out``, also written as a PNG). ``options`` go to
        ``datasets.plot.plot_sample``. Needs the ``plot`` extra (matplotlib)."""
        from .plot import plot_sample

        sample = self[i]
        with open_sequence(self.paths[self.sequences.index(sample["sequence"])]) as f:
            interval = f.sensor.sample_interval_ns
        options.setdefault("sample_interval_ns", interval)
        return plot_sample(sample, out, **options)

    def windows_of(self, sequence: str) -> np.ndarray:
        """Dataset indices of the windows of one sequence, in time order."""
        if sequence not in self.sequences:
            raise ParameterError("sequence", f"is {sequence!r}, not one of {', '.join(self.sequences)}")
        k = self.sequences.index(sequence)
        return np.flatnonzero(self._index[:, 0] == k)
