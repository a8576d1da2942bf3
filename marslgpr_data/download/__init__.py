"""Download datasets from the mirrors their manifests list: resumable, verified, parallel.

The manifests themselves (reading, writing, building one for a mirror) are ``marslgpr_data.catalogue``.
"""

from .fetch import RetryPolicy
from .outcomes import FileOutcome, FileStatus, Summary
from .pinning import Pinned, pin
from .planning import Plan, plan
from .run import download
from .verification import DiskState, verify

__all__ = [
    "DiskState",
    "FileOutcome",
    "FileStatus",
    "Pinned",
    "Plan",
    "RetryPolicy",
    "Summary",
    "download",
    "pin",
    "plan",
    "verify",
]
