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
