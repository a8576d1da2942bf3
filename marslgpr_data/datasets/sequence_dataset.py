"""``SequenceDataset``: windows of k consecutive GPR traces and how far the rover moved."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from ..catalogue import load_manifest
from ..errors import DataError, UsageError
from ..h5 import open_sequence
from .filters import FilterChain, Step, resolve_filters
from .windows import window_starts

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


def converted_sequences(root: Path, manifest: str | Path | None = None) -> dict[str, tuple[Path, str | None]]:
    """Every converted sequence under ``root``: its file and its split (the one recorded at
    conversion, or the one ``manifest`` gives). Refuses files of another format version."""
    if not root.is_dir():
        raise DataError(f"{root}: no such directory of converted sequences; run `marslgpr-data convert` first")
    files = sorted(root.glob("*.h5"))
    if not files:
        raise DataError(f"{root}: no .h5 files; convert sequences into it with `marslgpr-data convert`")
    found = {}
    for path in files:
        with open_sequence(path) as f:
            found[f.sequence] = (path, f.split)
    if manifest is not None:
        listed = {s.name: s.split for s in load_manifest(manifest).sequences}
        found = {name: (path, listed.get(name)) for name, (path, _) in found.items()}
    return found


Identity = tuple[int, int, int, int]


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


class SequenceDataset(Dataset):
    """Windows of ``window`` consecutive stacked GPR traces from converted sequence files.

    A sample is a dict: ``bscan`` (float32 tensor ``(window, 200)``, filtered), ``displacement``
    (metres along the body x axis from the first to the last trace of the window),
    ``step_displacement`` (``(window,)``: 0, then the step to each trace from the one before),
    ``wheel_displacement`` (what the encoders say over the window), ``stamps``, ``yaw``,
    ``sequence``, ``index`` (the window's first row in the file), ``valid`` (the reference covers
    the window), and ``target`` (the one named by ``target``).

    Windows never cross a sequence's end, a gap of more than ``max_gap_s`` in the GPR stream,
    or (with ``require_reference``) a stretch where the reference is masked. Files are opened
    lazily in each process (so DataLoader workers work under fork and spawn), each sequence's
    arrays are read once, and filtered windows are cached unless ``cache_filtered=False``.

    The index of windows is built from the files as they are at construction: when a process
    first reads a sequence's arrays, it checks (one ``fstat``) that the file is still the one
    the index came from, and raises ``DataError`` if it was converted again or replaced.
    A damaged file raises ``DataError`` naming it, at construction or on that first read.
    """

    def __init__(
        self,
        root: str | Path,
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
    ) -> None:
        self.root = Path(root)
        if split not in (None, "train", "test"):
            raise UsageError(f"split must be 'train', 'test' or None, not {split!r}")
        if target not in TARGETS:
            raise UsageError(f"target must be one of {', '.join(TARGETS)}, not {target!r}")
        self.window, self.stride, self.target = window, stride, target
        self.filters = resolve_filters(filters)
        self.transforms = transforms
        self.require_reference = require_reference
        self.cache_filtered = cache_filtered
        known = converted_sequences(self.root, manifest)
        if sequences is not None:
            unknown = [s for s in sequences if s not in known]
            if unknown:
                raise UsageError(f"{self.root}: no sequence {', '.join(unknown)}; it has {', '.join(sorted(known))}")
            names = list(sequences)
        else:
            names = sorted(known, key=lambda n: known[n][0])
        if split is not None:
            names = [n for n in names if known[n][1] == split]
        self.sequences = names
        self.paths = [known[n][0] for n in names]
        self.splits = {n: known[n][1] for n in names}
        index = []
        self._identities: list[Identity] = []  # travels to DataLoader workers with the rest of the state
        for k, path in enumerate(self.paths):
            with open_sequence(path) as f:
                self._identities.append(f.identity())
                stamps = f.read("gpr/stamps")
                valid = f.read("aligned/valid") if require_reference else np.ones(stamps.size, bool)
            for start in window_starts(stamps, valid, window, stride, max_gap_s):
                index.append((k, int(start)))
        self._index = np.array(index, dtype=np.int64).reshape(-1, 2)
        self._arrays: dict[int, _Arrays] = {}
        self._filtered: dict[int, np.ndarray] = {}
        self._window_row: dict[int, dict[int, int]] = {}

    def __len__(self) -> int:
        return len(self._index)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_arrays"], state["_filtered"], state["_window_row"] = {}, {}, {}  # each worker reads its own
        return state

    def _sequence(self, k: int) -> _Arrays:
        arrays = self._arrays.get(k)
        if arrays is None:
            arrays = self._arrays[k] = _read(self.paths[k], self._identities[k])
        return arrays

    def bscan(self, i: int) -> np.ndarray:
        """The filtered window ``i``, ``(window, 200)`` float32."""
        k, start = (int(v) for v in self._index[i])
        traces = self._sequence(k).traces
        if not self.cache_filtered:
            return self.filters(traces[start : start + self.window])
        windows = self._filtered.get(k)
        if windows is None:
            # All of a sequence's windows in one vectorised call: far cheaper than one by one.
            starts = self._index[self._index[:, 0] == k, 1]
            rows = starts[:, None] + np.arange(self.window)[None, :]
            windows = self._filtered[k] = self.filters(traces[rows])
            self._window_row[k] = {int(s): n for n, s in enumerate(starts)}
        return windows[self._window_row[k][start]].copy()  # a caller may change it in place

    def __getitem__(self, i: int) -> dict[str, Any]:
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        i = int(i) % len(self)
        k, start = (int(v) for v in self._index[i])
        arrays = self._sequence(k)
        rows = slice(start, start + self.window)
        steps = arrays.steps[rows].copy()
        steps[0] = 0.0
        valid = bool(arrays.valid[rows].all())
        wheel = arrays.wheel[rows]
        sample = {
            "bscan": torch.from_numpy(self.bscan(i)),
            "displacement": torch.tensor(float(steps.sum()), dtype=torch.float32),
            "step_displacement": torch.from_numpy(steps.astype(np.float32)),
            "wheel_displacement": torch.tensor(float(wheel[-1] - wheel[0]), dtype=torch.float32),
            "stamps": torch.from_numpy(arrays.stamps[rows].copy()),
            "yaw": torch.from_numpy(arrays.yaw[rows].astype(np.float32)),
            "sequence": self.sequences[k],
            "index": start,
            "valid": valid,
        }
        sample["target"] = sample[self.target]
        return self.transforms(sample) if self.transforms is not None else sample

    def windows_of(self, sequence: str) -> np.ndarray:
        """Dataset indices of the windows of one sequence, in time order."""
        k = self.sequences.index(sequence)
        return np.flatnonzero(self._index[:, 0] == k)
