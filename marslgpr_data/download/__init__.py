"""Download datasets from the mirrors their manifests list: resumable, verified, parallel."""

from .build import build_manifest, write_manifest
from .fetch import RetryPolicy
from .manifest import FileEntry, Manifest, SequenceEntry, load_manifest, parse_manifest
from .run import Plan, Summary, download, plan, verify

__all__ = [
    "FileEntry",
    "Manifest",
    "Plan",
    "RetryPolicy",
    "SequenceEntry",
    "Summary",
    "build_manifest",
    "download",
    "load_manifest",
    "parse_manifest",
    "plan",
    "verify",
    "write_manifest",
]
