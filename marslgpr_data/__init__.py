"""marslgpr-data: the MarsLGPR ground-penetrating-radar rover dataset, from raw bags to training."""

from importlib.metadata import PackageNotFoundError, version

from .errors import ConfigError, DataError, MarsLGPRError, OutputError, UsageError

try:
    __version__ = version("marslgpr-data")
except PackageNotFoundError:  # running from a checkout that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["ConfigError", "DataError", "MarsLGPRError", "OutputError", "UsageError", "__version__"]
