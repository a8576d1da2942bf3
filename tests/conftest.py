"""Shared fixtures: small synthetic worlds written as real bags into temporary directories."""

from __future__ import annotations

from pathlib import Path

import pytest

from marslgpr_data.bags import BagFormat
from marslgpr_data.synth import SynthConfig, synthesize


@pytest.fixture(scope="session")
def world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two 40 s sequences (sand, then concrete) in all three bag formats, without cameras."""
    root = tmp_path_factory.mktemp("world") / "out"
    synthesize(
        root,
        sequences=2,
        sites=["sand", "concrete"],
        formats=list(BagFormat),
        config=SynthConfig(duration_s=40.0),
        seed=7,
    )
    return root


@pytest.fixture(scope="session")
def h5_world(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four 40 s sequences (three train, one test) converted to HDF5."""
    from marslgpr_data.convert import convert

    raw = tmp_path_factory.mktemp("raw4") / "raw"
    synthesize(raw, sequences=4, sites=["wash", "sand"], config=SynthConfig(duration_s=40.0), seed=13, test_sequences=1)
    dest = tmp_path_factory.mktemp("h5-4")
    results = convert(raw, dest)
    assert all(r.status == "converted" for r in results), [r.message for r in results]
    return dest
