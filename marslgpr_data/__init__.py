"""marslgpr-data: the MarsLGPR ground-penetrating-radar rover dataset, from raw bags to training."""

from importlib.metadata import PackageNotFoundError, version

from .errors import ConfigError, DataError, MarsLGPRError, OutputError, UsageError

try:
    __version__ = version("marslgpr-data")
except PackageNotFoundError:  # running from a checkout that is not installed
    __version__ = "0.0.0+unknown"


def __getattr__(name: str) -> object:
    # The loaders pull in torch: imported on first use, so the CLI and conversion start fast.
    if name in ("SequenceDataset", "MarsLGPRDataModule", "FilterChain"):
        from . import datasets

        return getattr(datasets, name)
    raise AttributeError(f"module 'marslgpr_data' has no attribute {name!r}")


__all__ = [
    "ConfigError",
    "DataError",
    "FilterChain",
    "MarsLGPRDataModule",
    "MarsLGPRError",
    "OutputError",
    "SequenceDataset",
    "UsageError",
    "__version__",
]
