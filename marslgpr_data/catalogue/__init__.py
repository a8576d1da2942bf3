"""The dataset catalogue: manifests (what a dataset is, its sequences, splits and files), how
to read, write and build them, and which dataset and split a sequence belongs to.

It sits below ``convert``, ``synth``, ``download`` and ``datasets``, which all read manifests,
and imports only the package's base modules.
"""

from .build import build_manifest, published_bytes
from .lookup import Catalogue
from .manifest import (
    ARCHIVE_SUFFIXES,
    FILE_KINDS,
    MANIFEST_NAME,
    SPLITS,
    FileEntry,
    Manifest,
    PublishedSize,
    SequenceEntry,
    file_kind,
    load_manifest,
    manifest_from_bytes,
    manifest_to_json,
    parse_manifest,
    write_manifest,
)

__all__ = [
    "ARCHIVE_SUFFIXES",
    "FILE_KINDS",
    "MANIFEST_NAME",
    "SPLITS",
    "Catalogue",
    "FileEntry",
    "Manifest",
    "PublishedSize",
    "SequenceEntry",
    "build_manifest",
    "file_kind",
    "load_manifest",
    "manifest_from_bytes",
    "manifest_to_json",
    "parse_manifest",
    "published_bytes",
    "write_manifest",
]
