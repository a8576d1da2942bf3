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


@pytest.fixture(scope="module")
def one_torch_thread():
    """The models of the baselines' tests are small: one CPU thread runs them fastest, and many
    times faster than several threads on cores that other tests (xdist workers) keep busy.
    Use with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
