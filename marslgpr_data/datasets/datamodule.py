"""``MarsLGPRDataModule``: train, validation, test and predict loaders over converted sequences.

It subclasses Lightning's ``LightningDataModule`` when Lightning is installed (the
``lightning`` extra), so ``Trainer.fit(model, datamodule=dm)`` works; without Lightning it is
a plain class with the same methods for an ordinary PyTorch loop. Validation is split off the
training sequences by sequence, never by window, with a seeded draw; with a single training
sequence, the end of it is held out instead (see ``MarsLGPRDataModule``).
"""

from __future__ import annotations

import importlib.util
import inspect
import numbers
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, DistributedSampler, Sampler

from ..errors import ParameterError, UsageError
from ..h5 import open_sequence
from ..words import plural
from .filters import FilterChain, Step, resolve_filters
from .sequence_dataset import TARGETS, Root, SequenceDataset, collate_windows, converted_sequences
from .windows import check_window, whole_number

if importlib.util.find_spec("lightning") is not None:
    from lightning.pytorch import LightningDataModule as _Base
else:  # pragma: no cover - exercised where Lightning is not installed

    class _Base:  # type: ignore[no-redef]
        """Stand-in with Lightning's hooks, for plain PyTorch use."""

        trainer: Any = None

        def prepare_data(self) -> None: ...


STAGES = ("fit", "validate", "test", "predict")
CHECK_SAMPLES = 200
"""The trace length a filter chain is first tried on (MarsLGPR's), before any file is open."""
PER_STAGE = ("root", "split", "sequences", "rows")
"""SequenceDataset parameters the DataModule sets itself, for each stage."""
OWN = ("window", "stride", "filters", "target", "manifest")
"""SequenceDataset parameters the DataModule takes as its own."""
FORWARDED = tuple(
    name for name in list(inspect.signature(SequenceDataset.__init__).parameters)[1:] if name not in PER_STAGE + OWN
)
"""The other SequenceDataset options, passed through ``**dataset_kwargs`` to every dataset."""


def check_val_sequences(val: object) -> int | float | list[str]:
    """``val_sequences`` as a count (0 for none), a fraction in (0, 1), or a list of names."""
    if isinstance(val, str):
        raise ParameterError("val_sequences", f"must be a count, a fraction or a list of names, not one name {val!r}")
    if isinstance(val, numbers.Integral) and not isinstance(val, bool):
        if val < 0:
            raise ParameterError("val_sequences", f"must be a count of at least 0, not {val}")
        return int(val)
    if isinstance(val, numbers.Real) and not isinstance(val, bool):
        if not 0 < val < 1:
            raise ParameterError(
                "val_sequences", f"as a fraction must lie strictly between 0 and 1, not {val!r} (0 for no validation)"
            )
        return float(val)
    if isinstance(val, Sequence) and all(isinstance(v, str) for v in val):
        return list(dict.fromkeys(val))
    raise ParameterError("val_sequences", f"must be a count, a fraction or a list of names, not {val!r}")


def split_validation(names: Sequence[str], val: int | float | Sequence[str], seed: int) -> tuple[list[str], list[str]]:
    """Training and validation sequence names: ``val`` is a count, a fraction, or the names.

    At least one sequence stays for training: a count or list that leaves none, or a fraction
    of a single sequence, raises ``ParameterError`` (``MarsLGPRDataModule`` holds out the end
    of a lone sequence instead)."""
    names = sorted(names)
    val = check_val_sequences(val)
    if isinstance(val, list):
        unknown = [v for v in val if v not in names]
        if unknown:
            raise ParameterError(
                "val_sequences", f"names {', '.join(unknown)}, not among the training sequences {', '.join(names)}"
            )
        chosen = val
    else:
        if isinstance(val, float):
            if len(names) < 2:
                raise ParameterError(
                    "val_sequences", f"is a fraction, and {_sequences(len(names))} cannot give a whole one"
                )
            count = min(max(1, round(val * len(names))), len(names) - 1)
        else:
            count = val
        if count and count >= len(names):
            raise ParameterError(
                "val_sequences",
                f"is {count}, but there {_sequences(len(names), 'is', 'are')} and one must stay for training; "
                "a fraction such as 0.15 holds out the end of a lone training sequence instead",
            )
        chosen = [names[i] for i in np.random.default_rng(seed).permutation(len(names))[:count]]
    if chosen and len(chosen) == len(names):
        raise ParameterError(
            "val_sequences", f"names every training sequence ({', '.join(names)}); leave at least one for training"
        )
    return [n for n in names if n not in chosen], sorted(chosen)


def tail_rows(length: int, fraction: float, window: int) -> tuple[slice, slice] | None:
    """The rows of a sequence of ``length`` traces kept for training and held out for validation:
    the last ``fraction`` of them (at least one window) held out, and one window's worth of
    traces before them left to neither, so that no window of one is near a window of the other.
    None where that leaves no training window."""
    held = max(window, round(fraction * length))
    cut = length - held
    if cut - window < window:
        return None
    return slice(0, cut - window), slice(cut, length)


class MarsLGPRDataModule(_Base):
    """Loaders over converted sequences: ``setup("fit")`` splits the train split into training
    and validation, ``setup("test")`` and ``"predict"`` take the test split.

    ``val_sequences`` is a count, a fraction in (0, 1) or a list of names of training sequences
    held out whole for validation (0 for none; at least one sequence stays for training). A
    fraction with a single training sequence holds out the last ``val_sequences`` of its traces
    (at least one window) instead, with one window of unused traces before them so that no
    window is shared or adjacent, and warns saying so. ``**dataset_kwargs`` are passed to every
    ``SequenceDataset``: ``max_gap_s``, ``require_reference``, ``cache_filtered``, ``transforms``.
    """

    def __init__(
        self,
        root: Root,
        batch_size: int = 128,
        window: int = 10,
        stride: int = 1,
        val_sequences: int | float | Sequence[str] = 0.15,
        num_workers: int = 0,
        seed: int = 0,
        filters: str | FilterChain | Sequence[Step] | None = "paper",
        target: str = "displacement",
        manifest: str | Path | None = None,
        pin_memory: bool | None = None,
        **dataset_kwargs: Any,
    ) -> None:
        super().__init__()
        for name in dataset_kwargs:
            if name in PER_STAGE:
                raise ParameterError(
                    name, "is set by the DataModule for each stage; give it to SequenceDataset instead"
                )
            if name not in FORWARDED:
                raise ParameterError(
                    name, f"is not an option of MarsLGPRDataModule nor of SequenceDataset ({', '.join(FORWARDED)})"
                )
        self.root = Path(root) if isinstance(root, str | Path) else [Path(p) for p in root]
        self.batch_size = whole_number("batch_size", batch_size, 1)
        self.num_workers = whole_number("num_workers", num_workers, 0)
        self.seed = whole_number("seed", seed, 0)
        self.window, self.stride, _ = check_window(window, stride, dataset_kwargs.get("max_gap_s", 1.0))
        self.val_sequences = check_val_sequences(val_sequences)
        # Refused at once if it cannot run at all; each dataset checks it again on its files' traces.
        resolve_filters(filters).check((self.window, CHECK_SAMPLES))
        if target not in TARGETS:
            raise ParameterError("target", f"must be one of {', '.join(TARGETS)}, not {target!r}")
        transforms = dataset_kwargs.get("transforms")
        if transforms is not None and not callable(transforms):
            raise ParameterError("transforms", f"must be a callable taking and returning a sample, not {transforms!r}")
        self.filters, self.target, self.manifest = filters, target, manifest
        self.dataset_kwargs = dataset_kwargs
        self.pin_memory = torch.cuda.is_available() if pin_memory is None else bool(pin_memory)
        self.train: SequenceDataset | None = None
        self.val: SequenceDataset | None = None
        self.test: SequenceDataset | None = None
        # One generator for the module: each call of train_dataloader() (each epoch of a plain
        # loop) continues its stream and so shuffles anew, yet the run stays reproducible.
        self._generator = torch.Generator().manual_seed(self.seed)
        self._epoch = 0

    def _dataset(
        self, split: str | None = None, sequences: Sequence[str] | None = None, rows: dict[str, slice] | None = None
    ) -> SequenceDataset:
        return SequenceDataset(
            self.root,
            split=split,
            sequences=sequences,
            window=self.window,
            stride=self.stride,
            filters=self.filters,
            target=self.target,
            manifest=self.manifest,
            rows=rows,
            **self.dataset_kwargs,
        )

    def prepare_data(self) -> None:
        """Nothing to download: check that the converted files are there and readable."""
        converted_sequences(self.root, self.manifest)

    def setup(self, stage: str | None = None) -> None:
        if stage is not None and stage not in STAGES:
            raise ParameterError("stage", f"must be one of {', '.join(STAGES)} or None, not {stage!r}")
        if stage in (None, "fit", "validate") and self.train is None:
            known = converted_sequences(self.root, self.manifest)
            names = [n for n, (_, split) in known.items() if split == "train"]
            if not names:
                raise UsageError(
                    f"{self.root}: no sequence of the train split; check the files' split (marslgpr-data info)"
                )
            if isinstance(self.val_sequences, float) and len(names) < 2:
                self._hold_out_tails({n: known[n][0] for n in names}, self.val_sequences)
            else:
                train, val = split_validation(names, self.val_sequences, self.seed)
                self.train = self._dataset(sequences=train)
                self.val = self._dataset(sequences=val) if val else None
        if stage in (None, "test", "predict") and self.test is None:
            self.test = self._dataset(split="test")

    def _hold_out_tails(self, paths: dict[str, Path], fraction: float) -> None:
        """Validation from the end of each training sequence, too few to hold out whole ones."""
        train_rows, val_rows = {}, {}
        for name, path in paths.items():
            with open_sequence(path) as f:
                length = f.length("gpr/stamps")
            rows = tail_rows(length, fraction, self.window)
            if rows is None:
                raise ParameterError(
                    "val_sequences",
                    f"is {fraction:g}, and {name}, the only training sequence, has {plural(length, 'trace')}: "
                    f"too few to hold out its end and keep a window of {self.window} apart for training; "
                    "use val_sequences=0 or a smaller window",
                )
            train_rows[name], val_rows[name] = rows
        self.train = self._dataset(sequences=list(paths), rows=train_rows)
        self.val = self._dataset(sequences=list(paths), rows=val_rows)
        if not len(self.val) or not len(self.train):
            which = "validation" if not len(self.val) else "training"
            raise ParameterError(
                "val_sequences",
                f"is {fraction:g}: the {which} rows {_describe(val_rows if which == 'validation' else train_rows)} "
                "hold no window the reference covers; choose another fraction",
            )
        warnings.warn(
            f"{_sequences(len(paths))}, too few to hold out whole ones for validation: validating on the end "
            f"of {_describe(val_rows)} instead (val_sequences={fraction:g}); the {self.window} traces before "
            "it are in neither set, so no window is shared or adjacent",
            stacklevel=3,
        )

    def _sampler(self, dataset: SequenceDataset, shuffle: bool) -> Sampler | None:
        """Under plain torch.distributed each rank reads its own shard; Lightning adds its own."""
        managed = getattr(self, "trainer", None) is not None
        if not managed and torch.distributed.is_available() and torch.distributed.is_initialized():
            sampler = DistributedSampler(dataset, shuffle=shuffle, seed=self.seed, drop_last=False)
            sampler.set_epoch(self._epoch)  # a new shuffle each epoch, the same on every rank
            return sampler
        return None

    def _loader(self, dataset: SequenceDataset | None, shuffle: bool) -> DataLoader:
        if dataset is None:
            raise UsageError("call setup() first (or there is no such split)")
        sampler = self._sampler(dataset, shuffle)
        generator = self._generator if shuffle else None
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle and sampler is None,
            sampler=sampler,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            pin_memory=self.pin_memory,
            generator=generator,
            collate_fn=collate_windows,
        )

    def train_dataloader(self) -> DataLoader:
        loader = self._loader(self.train, shuffle=True)
        self._epoch += 1
        return loader

    def val_dataloader(self) -> DataLoader | list:
        if self.val is None and self.train is not None:
            return []  # no validation sequences (val_sequences=0, or a single training sequence)
        return self._loader(self.val, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test, shuffle=False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader(self.test, shuffle=False)


def _sequences(count: int, singular: str = "", plural_verb: str = "") -> str:
    """``1 training sequence``, ``are 2 training sequences``: the count, and the verb that goes with it."""
    verb = singular if count == 1 else plural_verb
    return f"{verb} {plural(count, 'training sequence')}".lstrip()


def _describe(rows: dict[str, slice]) -> str:
    return ", ".join(f"{name} (rows {r.start}:{r.stop})" for name, r in rows.items())
