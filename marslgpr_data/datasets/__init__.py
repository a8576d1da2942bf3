"""Loading converted sequences for training: filters, ``SequenceDataset``, the DataModule."""

from .filters import FilterChain, background_removal, dewow, resolve_filters, sec_gain, wavelet_denoise
from .sequence_dataset import SequenceDataset, WindowBatch, collate_windows
from .windows import window_starts


def __getattr__(name: str) -> object:
    if name == "MarsLGPRDataModule":  # imports Lightning when it is installed: only on use
        from .datamodule import MarsLGPRDataModule

        return MarsLGPRDataModule
    raise AttributeError(name)


__all__ = [
    "FilterChain",
    "MarsLGPRDataModule",
    "SequenceDataset",
    "WindowBatch",
    "background_removal",
    "collate_windows",
    "dewow",
    "resolve_filters",
    "sec_gain",
    "wavelet_denoise",
    "window_starts",
]
