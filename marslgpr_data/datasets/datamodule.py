"""``MarsLGPRDataModule``: train, validation, test and predict loaders over converted sequences.

It subclasses Lightning's ``LightningDataModule`` when Lightning is installed (the
``lightning`` extra), so ``Trainer.fit(model, datamodule=dm)`` works; without Lightning it is
a plain class with the same methods for an ordinary PyTorch loop. Validation is split off the
training sequences by sequence, never by window, with a seeded draw.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, DistributedSampler, Sampler

from ..errors import UsageError
from .filters import FilterChain, Step
from .sequence_dataset import SequenceDataset, converted_sequences

if importlib.util.find_spec("lightning") is not None:
    from lightning.pytorch import LightningDataModule as _Base
else:  # pragma: no cover - exercised where Lightning is not installed

    class _Base:  # type: ignore[no-redef]
        """Stand-in with Lightning's hooks, for plain PyTorch use."""

        trainer: Any = None

        def prepare_data(self) -> None: ...


def split_validation(names: Sequence[str], val: int | float | Sequence[str], seed: int) -> tuple[list[str], list[str]]:
    """Training and validation sequence names: ``val`` is a count, a fraction, or the names."""
    names = sorted(names)
    if isinstance(val, str):
        raise UsageError("val_sequences must be a count, a fraction or a list of names, not one name")
    if isinstance(val, Sequence):
        unknown = [v for v in val if v not in names]
        if unknown:
            raise UsageError(f"validation sequences {', '.join(unknown)} are not among the training sequences")
        chosen = list(val)
    else:
        count = round(val * len(names)) if isinstance(val, float) else int(val)
        if isinstance(val, float) and val > 0 and len(names) > 1:
            count = max(1, count)
        count = min(count, max(0, len(names) - 1))
        chosen = [names[i] for i in np.random.default_rng(seed).permutation(len(names))[:count]]
    return [n for n in names if n not in chosen], sorted(chosen)


class MarsLGPRDataModule(_Base):
    def __init__(
        self,
        root: str | Path,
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
    ) -> None:
        super().__init__()
        self.root = Path(root)
        self.batch_size, self.window, self.stride = batch_size, window, stride
        self.val_sequences, self.num_workers, self.seed = val_sequences, num_workers, seed
        self.filters, self.target, self.manifest = filters, target, manifest
        self.pin_memory = torch.cuda.is_available() if pin_memory is None else pin_memory
        self.train: SequenceDataset | None = None
        self.val: SequenceDataset | None = None
        self.test: SequenceDataset | None = None
        # One generator for the module: each call of train_dataloader() (each epoch of a plain
        # loop) continues its stream and so shuffles anew, yet the run stays reproducible.
        self._generator = torch.Generator().manual_seed(seed)
        self._epoch = 0

    def _dataset(self, split: str | None = None, sequences: Sequence[str] | None = None) -> SequenceDataset:
        return SequenceDataset(
            self.root,
            split=split,
            sequences=sequences,
            window=self.window,
            stride=self.stride,
            filters=self.filters,
            target=self.target,
            manifest=self.manifest,
        )

    def prepare_data(self) -> None:
        """Nothing to download: check that the converted files are there and readable."""
        converted_sequences(self.root, self.manifest)

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit", "validate") and self.train is None:
            names = [n for n, (_, split) in converted_sequences(self.root, self.manifest).items() if split == "train"]
            if not names:
                raise UsageError(
                    f"{self.root}: no sequence of the train split; check the files' split (marslgpr-data info)"
                )
            train, val = split_validation(names, self.val_sequences, self.seed)
            self.train = self._dataset(sequences=train)
            self.val = self._dataset(sequences=val) if val else None
        if stage in (None, "test", "predict") and self.test is None:
            self.test = self._dataset(split="test")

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
