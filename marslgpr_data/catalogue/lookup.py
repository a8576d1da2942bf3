"""Which dataset a sequence belongs to, and its split, from the manifests that list it."""

from __future__ import annotations

import contextlib
from pathlib import Path

from ..errors import ConfigError
from .manifest import MANIFEST_NAME, Manifest, load_manifest


class Catalogue:
    """The manifests around a source: a ``manifest.json`` in SRC or up to two directories
    above it (written by synth, a mirror or ``manifest build``), then the shipped manifest of
    the topic file's dataset. The first that lists a sequence names its dataset and split."""

    def __init__(self, manifests: list[Manifest], fallback: str) -> None:
        self.manifests = manifests
        self.fallback = fallback

    @classmethod
    def around(cls, src: Path, dataset: str) -> Catalogue:
        found = []
        start = src if src.is_dir() else src.parent
        for place in [start, *list(start.parents)[:2]]:
            if (place / MANIFEST_NAME).is_file():
                with contextlib.suppress(ConfigError):
                    found.append(load_manifest(place / MANIFEST_NAME))
        with contextlib.suppress(ConfigError):
            found.append(load_manifest(dataset))
        return cls(found, dataset)

    def describe(self, sequence: str) -> tuple[str, str | None]:
        """(dataset, split) of ``sequence``; the fallback dataset and no split if none lists it."""
        for manifest in self.manifests:
            for entry in manifest.sequences:
                if entry.name == sequence:
                    return manifest.dataset, entry.split
        return self.fallback, None
