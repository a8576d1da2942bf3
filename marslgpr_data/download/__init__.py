"""Download datasets from the mirrors their manifests list: resumable, verified, parallel.

The manifests themselves (reading, writing, building one for a mirror) are ``marslgpr_data.catalogue``.
"""

from .fetch import RetryPolicy
from .run import Plan, Summary, download, plan, verify

__all__ = ["Plan", "RetryPolicy", "Summary", "download", "plan", "verify"]
