"""The catalogue: manifests written by one writer, and `manifest build` keeping what it says it keeps."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from marslgpr_data.catalogue import (
    Catalogue,
    FileEntry,
    build_manifest,
    load_manifest,
    published_bytes,
    write_manifest,
)
from marslgpr_data.cli import main
from marslgpr_data.synth import SynthConfig, synthesize


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("catalogue") / "raw"
    synthesize(root, sequences=2, sites=["wash"], config=SynthConfig(duration_s=4.0), seed=9)
    return root


def test_synth_writes_its_manifest_through_the_writer(synthetic: Path) -> None:
    manifest = load_manifest(synthetic / "manifest.json")
    again = synthetic.parent / "again.json"
    write_manifest(manifest, again)
    assert json.loads(again.read_text()) == json.loads((synthetic / "manifest.json").read_text())
    seq = manifest.sequences[0]
    assert seq.info["synthetic"]["site"] == "wash"
    assert all(f == FileEntry.describe(synthetic / f.path, synthetic) for f in seq.files)


def test_manifest_build_keeps_the_generator_and_each_sequences_own_fields(synthetic: Path) -> None:
    before = json.loads((synthetic / "manifest.json").read_text())
    assert main(["manifest", "build", str(synthetic), "--base-url", "http://example.org/x/"]) == 0
    after = json.loads((synthetic / "manifest.json").read_text())
    assert after["generator"] == before["generator"] and after["seed"] == before["seed"]
    assert after["mirrors"] == ["http://example.org/x"]
    for old, new in zip(before["sequences"], after["sequences"], strict=True):
        assert new["synthetic"] == old["synthetic"] and new["split"] == old["split"]
        assert new["files"] == old["files"]


def test_a_sequence_is_described_by_the_nearest_manifest_that_lists_it(synthetic: Path) -> None:
    manifest = load_manifest(synthetic / "manifest.json")
    first = manifest.sequences[0]
    catalogue = Catalogue.around(synthetic / first.name, "marslgpr")
    assert catalogue.describe(first.name) == ("marslgpr-synthetic", first.split)
    assert catalogue.describe("01-01-00-00-00") == ("marslgpr", None)


def test_build_reports_the_bytes_it_hashes(synthetic: Path) -> None:
    seen: list[int] = []
    built = build_manifest(synthetic, None, on_bytes=seen.append)
    total = sum(f.size or 0 for s in built.sequences for f in s.files)
    assert sum(seen) == total == published_bytes(synthetic)
