"""The converted wheel streams against the synthetic truth and the documented formulas, and the
per-chunk checks the format promises on every dataset.

One short sequence, driven with many turns in place and curved cruises, so that the yaw rate
is often large and of both signs.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from marslgpr_data.convert import convert
from marslgpr_data.h5 import SCHEMA, open_sequence
from marslgpr_data.platform import HUSKY
from marslgpr_data.synth import DriveProfile, SynthConfig, synthesize

from .helpers import load_manifest, load_truth

TURNY = DriveProfile(
    cruise_s=(3.0, 6.0),
    stop_s=(1.0, 2.0),
    reverse_s=(2.0, 4.0),
    curvature_std=1.0,
    segment_weights=(0.15, 0.35, 0.4, 0.1),
)


@pytest.fixture(scope="module")
def turning(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, Path]:
    """(synthetic root, sequence name, converted file) of one 30 s sequence full of turns."""
    raw = tmp_path_factory.mktemp("turning") / "raw"
    synthesize(raw, sequences=1, sites=["wash"], config=SynthConfig(duration_s=30.0, drive=TURNY), seed=19)
    name = load_manifest(raw)["sequences"][0]["name"]
    dest = tmp_path_factory.mktemp("turning-h5")
    (result,) = convert(raw, dest)
    assert result.status == "converted", result.message
    return raw, name, dest / f"{name}.h5"


def _read(path: Path, *names: str) -> dict[str, np.ndarray]:
    with open_sequence(path) as f:
        return {n: f.read(n) for n in names}


def test_wheel_yaw_rate_has_the_sign_and_shape_of_the_true_yaw_rate(turning: tuple[Path, str, Path]) -> None:
    raw, name, h5 = turning
    truth = load_truth(raw, name)
    data = _read(h5, "wheels/stamps", "wheels/angular_velocity")
    stamps, omega = data["wheels/stamps"], data["wheels/angular_velocity"]
    # Sample i is a backward difference over (t[i-1], t[i]): compare with the truth at the midpoint.
    middle = 0.5 * (stamps[1:] + stamps[:-1])
    true = np.interp(middle, truth["stamp"], truth["omega"])
    measured = omega[1:]
    turning_now = np.abs(true) > 0.1
    assert turning_now.sum() > 200, "the synthetic drive should turn for several seconds"
    assert (true[turning_now] > 0).any() and (true[turning_now] < 0).any(), "turns of both senses"
    agree = np.sign(measured[turning_now]) == np.sign(true[turning_now])
    assert agree.mean() > 0.99, f"wheel yaw rate has the wrong sign in {1 - agree.mean():.1%} of turning samples"
    assert np.corrcoef(measured[turning_now], true[turning_now])[0, 1] > 0.9
    assert np.corrcoef(measured, true)[0, 1] > 0.9
    # Slip makes the wheels turn further than the ground moves, never the other way round.
    ratio = np.median(measured[turning_now] / true[turning_now])
    assert 1.0 <= ratio < 1.6


def test_wheel_distance_and_velocities_follow_the_documented_formula_exactly(
    turning: tuple[Path, str, Path],
) -> None:
    _, _, h5 = turning
    names = ("wheels/stamps", "wheels/position", "wheels/distance", "wheels/linear_velocity", "wheels/angular_velocity")
    data = _read(h5, *names)
    with open_sequence(h5) as f:
        platform = f.attrs["parameters"]["platform"]
    radius, separation = platform["wheel_radius"], platform["wheel_separation"]
    assert (radius, separation) == (HUSKY.wheel_radius, HUSKY.wheel_separation)
    stamps, position = data["wheels/stamps"], data["wheels/position"]  # radians, in WHEEL_JOINTS order
    # docs/format.md: per side the mean of front and rear, joint angle times R, since the start.
    rolled = (position - position[0]) * radius
    left = 0.5 * (rolled[:, 0] + rolled[:, 1])  # front_left, rear_left
    right = 0.5 * (rolled[:, 2] + rolled[:, 3])  # front_right, rear_right
    # The synthetic front and rear wheels of a side do differ, so a front-only distance is wrong.
    front_only = np.column_stack([rolled[:, 0], rolled[:, 2]])
    assert np.abs(rolled[:, 0] - rolled[:, 1]).max() > 1e-3
    assert np.abs(rolled[:, 2] - rolled[:, 3]).max() > 1e-3
    assert np.abs(front_only - np.column_stack([left, right])).max() > 5e-4
    np.testing.assert_allclose(data["wheels/distance"], np.column_stack([left, right]), rtol=1e-9, atol=1e-12)
    dt = np.diff(stamps)
    v_left, v_right = np.diff(left) / dt, np.diff(right) / dt
    linear = np.concatenate([[0.0], (v_right + v_left) / 2.0])
    angular = np.concatenate([[0.0], (v_right - v_left) / separation])
    np.testing.assert_allclose(data["wheels/linear_velocity"], linear, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(data["wheels/angular_velocity"], angular, rtol=1e-9, atol=1e-10)


def test_every_dataset_is_chunked_compressed_shuffled_and_fletcher32(turning: tuple[Path, str, Path]) -> None:
    _, _, h5 = turning
    seen: dict[str, h5py.Dataset] = {}
    problems: list[str] = []

    def check(name: str, obj: object) -> None:
        if not isinstance(obj, h5py.Dataset):
            return
        seen[name] = obj
        if obj.fletcher32 is not True:
            problems.append(f"{name}: no fletcher32")
        if obj.chunks is None:
            problems.append(f"{name}: not chunked")
        if obj.compression != "gzip" or obj.compression_opts != 4:
            problems.append(f"{name}: compression {obj.compression} {obj.compression_opts}, not gzip 4")
        if obj.shuffle is not True:
            problems.append(f"{name}: no byte shuffling")

    with h5py.File(h5, "r") as f:
        f.visititems(check)
        assert set(seen) == set(SCHEMA), "the file holds every dataset of the schema (raw traces kept)"
        assert not problems, problems
