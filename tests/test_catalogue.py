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
    parse_manifest,
    published_bytes,
    write_manifest,
)
from marslgpr_data.cli import main
from marslgpr_data.errors import ConfigError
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


DRIVE_FILE = {
    "path": "A.0/a.zip",
    "size": None,
    "sha256": None,
    "kind": "archive",
    "url": "https://drive.google.com/uc?export=download&id=x",
    "page": "https://drive.google.com/file/d/x/view",
    "published_size": {"value": 596.4, "unit": "MB", "rounded_to": 0.1},
}


def _one_file(entry: dict) -> dict:
    return {"format_version": 1, "dataset": "d", "mirrors": [], "sequences": [{"name": "A.0", "files": [entry]}]}


def test_a_files_own_url_page_and_published_size_round_trip(tmp_path: Path) -> None:
    raw = _one_file(DRIVE_FILE)
    (entry,) = parse_manifest(raw, "m.json").sequences[0].files
    assert entry.url == DRIVE_FILE["url"] and entry.page == DRIVE_FILE["page"] and entry.crc_checked
    assert str(entry.published_size) == "596.4 MB" and entry.size_about == 596_400_000
    write_manifest(parse_manifest(raw, "m.json"), tmp_path / "m.json")
    assert json.loads((tmp_path / "m.json").read_text())["sequences"][0]["files"] == [DRIVE_FILE]
    plain = {"path": "s/a.bag", "size": 3, "sha256": "0" * 64, "kind": "bag"}
    write_manifest(parse_manifest(_one_file(plain), "m.json"), tmp_path / "plain.json")
    assert json.loads((tmp_path / "plain.json").read_text())["sequences"][0]["files"] == [plain]


def test_a_published_size_stands_for_either_reading_of_its_unit_within_one_step() -> None:
    (entry,) = parse_manifest(_one_file(DRIVE_FILE), "m.json").sequences[0].files
    size = entry.published_size
    assert size is not None
    assert size.ranges() == [(596_300_000, 596_500_000), (int(596.3 * 2**20), 625_475_584)]
    assert [entry.size_fits(n) for n in (596_300_000, 596_500_000, 596_500_001, 625_400_000, 610_000_000)] == [
        True,
        True,
        False,
        True,
        False,
    ]
    assert entry.size_at_most == 625_475_584


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("url", "ftp://example.org/a.zip", "url must be an http"),
        ("page", 7, "page must be an http"),
        ("published_size", {"value": "596.4", "unit": "MB", "rounded_to": 0.1}, "published_size must be"),
        ("published_size", {"value": 596.4, "unit": "MiB", "rounded_to": 0.1}, "published_size must be"),
        ("published_size", {"value": 596.4, "unit": "MB", "rounded_to": 0}, "published_size must be"),
        ("published_size", {"value": True, "unit": "MB", "rounded_to": 0.1}, "published_size must be"),
        ("published_size", 596.4, "published_size must be"),
    ],
)
def test_bad_optional_file_fields_are_refused(field: str, value: object, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_manifest(_one_file({**DRIVE_FILE, field: value}), "m.json")
