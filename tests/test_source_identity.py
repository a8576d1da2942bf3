"""What a conversion records of its sources without hashing a bag: the sha256 ``download``
verified (from a real download over HTTP on 127.0.0.1), and only while the file is unchanged."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from marslgpr_data.catalogue import build_manifest, load_manifest, write_manifest
from marslgpr_data.catalogue.verified import downloaded_sha256
from marslgpr_data.cli import main
from marslgpr_data.convert import convert
from marslgpr_data.h5 import open_sequence
from marslgpr_data.synth import SynthConfig, synthesize

from .httpserver import FileServer


@pytest.fixture
def downloaded(tmp_path: Path) -> tuple[Path, dict[str, str]]:
    """A synthetic sequence fetched by ``download``: (destination, manifest path -> sha256)."""
    site = tmp_path / "site"
    synthesize(site, sequences=1, config=SynthConfig(duration_s=8.0), seed=21)
    write_manifest(build_manifest(site, None), site / "manifest.json")
    dest = tmp_path / "dest"
    with FileServer(site) as server:
        assert main(["download", "--mirror", server.url, "--dest", str(dest), "--quiet"]) == 0
    manifest = load_manifest(site / "manifest.json")
    return dest, {f.path: f.sha256 for s in manifest.sequences for f in s.files if f.sha256}


def test_a_downloaded_bag_is_recorded_with_its_verified_sha256(
    downloaded: tuple[Path, dict[str, str]], tmp_path: Path
) -> None:
    dest, listed = downloaded
    (result,) = convert(dest, tmp_path / "h5")
    assert result.status == "converted", result.message
    with open_sequence(result.output) as f:
        made = f.provenance
    assert not made.checksums
    bags = [s for s in made.sources if s.partial]
    assert bags
    for source in made.sources:
        relative = source.location(made.source_root).resolve().relative_to(dest.resolve()).as_posix()
        assert source.sha256 == listed[relative], relative  # bags from the record, the pose file hashed


def test_a_bag_changed_since_its_download_has_no_recorded_sha256(
    downloaded: tuple[Path, dict[str, str]], tmp_path: Path
) -> None:
    dest, listed = downloaded
    bag = next(dest / p for p in listed if p.endswith(".bag"))
    assert downloaded_sha256(bag) == listed[bag.relative_to(dest).as_posix()]
    stat = bag.stat()
    os.utime(bag, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    assert downloaded_sha256(bag) is None
    copy = tmp_path / "elsewhere" / bag.name
    copy.parent.mkdir()
    copy.write_bytes(bag.read_bytes())
    assert downloaded_sha256(copy) is None  # no download record above it
