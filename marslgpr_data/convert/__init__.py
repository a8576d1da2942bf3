"""Raw bags to one HDF5 file per sequence: GPR cleaning, wheels, IMU, aligned reference poses."""

from .params import ConvertParams
from .run import convert, is_up_to_date, plan_jobs
from .sequence import ConvertJob, ConvertResult, convert_sequence
from .sources import FORMAT_PREFERENCE, find_sequences

__all__ = [
    "FORMAT_PREFERENCE",
    "ConvertJob",
    "ConvertParams",
    "ConvertResult",
    "convert",
    "convert_sequence",
    "find_sequences",
    "is_up_to_date",
    "plan_jobs",
]
