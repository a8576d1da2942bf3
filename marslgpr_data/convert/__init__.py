"""Raw bags to one HDF5 file per sequence: GPR cleaning, wheels, IMU, aligned reference poses."""

from ..bags.formats import FORMAT_PREFERENCE
from .jobs import ConvertJob, ConvertResult, ConvertStatus
from .params import ConvertParams
from .run import convert, is_up_to_date, plan_jobs
from .sources import find_sequences


def __getattr__(name: str) -> object:
    if name == "convert_sequence":  # imported on use: it pulls in scipy, which a skip never needs
        from .sequence import convert_sequence

        return convert_sequence
    raise AttributeError(name)


__all__ = [
    "FORMAT_PREFERENCE",
    "ConvertJob",
    "ConvertParams",
    "ConvertResult",
    "ConvertStatus",
    "convert",
    "convert_sequence",
    "find_sequences",
    "is_up_to_date",
    "plan_jobs",
]
