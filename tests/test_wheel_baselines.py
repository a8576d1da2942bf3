"""The rows of the table without a model: raw and calibrated wheel encoders, and the oracle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from marslgpr_data import SequenceDataset
from marslgpr_data.baselines.predictions import WindowPredictions
from marslgpr_data.baselines.wheels import calibrated, oracle, score, slip_factors, wheels
from marslgpr_data.catalogue import load_manifest
from marslgpr_data.convert import convert
from marslgpr_data.errors import DataError, ParameterError
from marslgpr_data.metrics import aggregate
from marslgpr_data.synth import SynthConfig, synthesize


@pytest.fixture(scope="module")
def sites(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    raw = tmp_path_factory.mktemp("wheels") / "raw"
    synthesize(
        raw, sequences=4, sites=["sand", "concrete"], config=SynthConfig(duration_s=40.0), seed=5, test_sequences=0
    )
    h5 = raw.parent / "h5"
    assert all(r.status == "converted" for r in convert(raw, h5, checksums=False))
    site_of = {s.name: s.site for s in load_manifest(raw / "manifest.json").sequences}
    assert set(site_of.values()) == {"sand", "concrete"}
    return h5, site_of  # type: ignore[return-value]


def test_the_oracle_is_the_floor_and_the_encoders_slip_on_sand(sites: tuple[Path, dict[str, str]]) -> None:
    h5, site_of = sites
    ds = SequenceDataset(h5, filters=None)
    floor = aggregate(score(ds, oracle(ds)), site_of.__getitem__)
    raw = aggregate(score(ds, wheels(ds)), site_of.__getitem__)
    # On sand the encoders overstate every window; on concrete they are about as good as the
    # truth itself once both are spread over their windows (the paper's point: wheels win there).
    assert floor["sand"].step_rmse_mm < 0.8 * raw["sand"].step_rmse_mm
    assert floor["sand"].cumulative_rmse_mm < 0.5 * raw["sand"].cumulative_rmse_mm
    assert floor["concrete"].step_rmse_mm < 1.05 * raw["concrete"].step_rmse_mm
    # Sand slips and concrete hardly does: the encoders' cumulative error is far larger there.
    assert raw["sand"].cumulative_rmse_mm > 3 * raw["concrete"].cumulative_rmse_mm


def test_calibrated_wheels_learn_a_slip_factor_per_site(sites: tuple[Path, dict[str, str]]) -> None:
    h5, site_of = sites
    ds = SequenceDataset(h5, filters=None)
    factors = slip_factors(ds, site_of.__getitem__)
    assert factors["sand"] > 1.05 and factors["sand"] > factors["concrete"] > 0.95
    fixed = calibrated(ds, factors, site_of.__getitem__)
    for before, after in zip(wheels(ds), fixed, strict=True):
        factor = factors[site_of[before.sequence]]
        np.testing.assert_allclose(after.prediction * factor, before.prediction)
    # On the windows it was learned on, a site's calibrated distance is the reference's, in total.
    for site in factors:
        names = [n for n in ds.sequences if site_of[n] == site]
        moved = sum(np.abs(p.prediction).sum() for p in oracle(ds) if p.sequence in names)
        counted = sum(np.abs(p.prediction).sum() for p in fixed if p.sequence in names)
        assert counted == pytest.approx(moved, rel=1e-9)
    better = aggregate(score(ds, fixed), site_of.__getitem__)["sand"].cumulative_rmse_mm
    assert better < aggregate(score(ds, wheels(ds)), site_of.__getitem__)["sand"].cumulative_rmse_mm


def test_what_cannot_be_scored_says_why(sites: tuple[Path, dict[str, str]]) -> None:
    h5, site_of = sites
    ds = SequenceDataset(h5, filters=None)
    with pytest.raises(ParameterError, match="no slip factor for site 'concrete'"):
        calibrated(ds, {"sand": 1.2}, site_of.__getitem__)
    with pytest.raises(ParameterError, match="name sequence 'nope'"):
        score(ds, [WindowPredictions("nope", np.array([0]), np.array([0.1]), 9)])
    standing = SequenceDataset(h5, filters=None, sequences=[ds.sequences[0]], rows={ds.sequences[0]: slice(0, 12)})
    if not np.abs(oracle(standing)[0].prediction).sum() > 0:  # a rover that has not moved yet: nothing to learn
        with pytest.raises(DataError, match="no motion"):
            slip_factors(standing, site_of.__getitem__)
