"""The synthetic world's physics: what makes displacement learnable, and what makes wheels lie."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from marslgpr_data.bags import BagFormat
from marslgpr_data.platform import HUSKY
from marslgpr_data.synth import SITES, Radar, SynthConfig, simulate
from marslgpr_data.synth.radar import ricker
from marslgpr_data.synth.subsurface import Subsurface, reflection_coefficient
from marslgpr_data.topics import load_topics

from .helpers import load_manifest, load_truth


def _radar(site: str, seed: int = 0) -> Radar:
    rng = np.random.default_rng(seed)
    ground = Subsurface.generate(SITES[site], (-15.0, -15.0, 15.0, 15.0), rng)
    return Radar(ground, SITES[site].noise_mv, load_topics().gpr)


def _detrend(traces: np.ndarray, degree: int = 3) -> np.ndarray:
    i = np.arange(traces.shape[-1])
    coefficients = np.polynomial.polynomial.polyfit(i, traces.T, degree)
    return traces - np.polynomial.polynomial.polyval(i, coefficients)


def _corr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a - a.mean(axis=-1, keepdims=True)
    b = b - b.mean(axis=-1, keepdims=True)
    return (a * b).sum(-1) / np.sqrt((a * a).sum(-1) * (b * b).sum(-1))


def test_reflection_coefficient_is_the_papers_equation_1() -> None:
    assert reflection_coefficient(4.0, 4.0) == 0.0
    assert reflection_coefficient(1.0, 9.0) == pytest.approx((1 - 3) / (1 + 3))
    assert reflection_coefficient(9.0, 1.0) == pytest.approx(0.5)


def test_ricker_peaks_at_zero_with_500_mhz_zero_crossings() -> None:
    t = np.linspace(-3, 3, 6001)
    w = ricker(t, 0.5)
    assert w.max() == pytest.approx(1.0) and t[w.argmax()] == pytest.approx(0.0)
    # zero crossings of a Ricker at f: t = +-1 / (pi f sqrt(2))
    assert np.interp(0.0, -w[3000:3500], t[3000:3500]) == pytest.approx(1 / (np.pi * 0.5 * np.sqrt(2)), abs=1e-3)


@pytest.mark.parametrize("site", ["sand", "wash"])
def test_trace_correlation_falls_with_distance(site: str) -> None:
    radar = _radar(site)
    step = 0.01
    x = np.arange(0.0, 6.0, step)
    clean = radar.clean(np.column_stack([x, np.full_like(x, 1.0)]))
    signal = (clean - clean.mean(axis=0))[:, 40:]  # background removed, past the direct wave
    separations_cm = [1, 5, 10, 20, 40]
    mean_corr = [float(_corr(signal[:-d], signal[d:]).mean()) for d in separations_cm]
    assert all(a > b + 0.05 for a, b in itertools.pairwise(mean_corr[:4])), mean_corr
    assert mean_corr[0] > 0.95
    assert abs(mean_corr[3]) < 0.2 and abs(mean_corr[4]) < 0.2, mean_corr


def test_same_position_gives_nearly_the_same_trace_on_a_second_pass() -> None:
    radar = _radar("wash")
    rng = np.random.default_rng(1)
    # A stack of three repeats at one spot, again on a second pass 390 s later, and 30 cm away.
    here = np.repeat([[2.0, 3.0], [2.0, 3.0], [2.3, 3.0]], 3, axis=0)
    times = np.repeat([10.0, 400.0, 400.5], 3) + np.tile([0.0, 0.2, 0.4], 3)
    raw = _detrend(radar.acquire(here, times, rng).astype(float))[:, 40:]
    first, second, beside = raw.reshape(3, 3, -1).mean(axis=1)
    assert _corr(first, second) > 0.85
    assert np.std(first - beside) > 3 * np.std(first - second)
    # What differs between the passes is the receiver noise alone (the wow is removed by dewow).
    expected = radar.noise_mv * np.sqrt(2.0 / 3.0)
    assert np.std(first - second) == pytest.approx(expected, rel=0.15)


def test_clay_attenuates_more_than_the_wash() -> None:
    late = {
        site: np.abs(_radar(site).clean(np.array([[0.5 * k, 0.0] for k in range(20)]))[:, 100:]).mean()
        for site in ("clay", "wash")
    }
    assert late["clay"] < 0.3 * late["wash"]


def _encoder_and_true_distance(world: Path, name: str) -> tuple[float, float, float]:
    """Distance from the four wheel joints of the bag, and the true distance, over the drive."""
    wheels = load_topics().wheels
    assert wheels is not None
    joints = wheels.joints
    bag = BagFormat.ROS1.bag_path(world / name, name)
    positions = []
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic == "/joint_states"]
        for connection, _, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            order = [msg.name.index(j) for j in joints]
            positions.append(msg.position[order])
    mean_angle = np.array(positions).mean(axis=1)
    encoder = HUSKY.wheel_radius * np.abs(np.diff(mean_angle)).sum()
    truth = load_truth(world, name)
    true = np.abs(np.diff(truth["along_track"])).sum()
    moving = np.abs(truth["v"][1:]) > 1e-3
    weights = np.abs(np.diff(truth["along_track"]))[moving]
    expected = np.sum(weights / (1 - truth["slip"][1:][moving])) / weights.sum()
    return encoder, true, expected


def test_encoders_overstate_distance_on_sand_and_match_on_concrete(world: Path) -> None:
    sand, concrete = (entry["name"] for entry in load_manifest(world)["sequences"])
    encoder, true, expected = _encoder_and_true_distance(world, sand)
    assert true > 1.0
    assert encoder / true == pytest.approx(expected, rel=0.03)
    assert encoder / true > 1.2
    encoder, true, _ = _encoder_and_true_distance(world, concrete)
    assert encoder / true == pytest.approx(1.0, abs=0.01)


def test_quirks_appear_at_the_configured_rates() -> None:
    from marslgpr_data.synth import DriverQuirks
    from marslgpr_data.synth.driver import KIND_EMPTY, KIND_MULTI

    quirks = DriverQuirks(empty_rate=0.03, multi_rate=0.04, glitch_rate=0.02)
    seq = simulate(
        "01-10-10-00-00",
        SITES["wash"],
        0,
        SynthConfig(duration_s=1200.0, quirks=quirks),
        np.random.SeedSequence(5),
    )
    kinds = seq.gpr.kinds
    n = kinds.size
    for observed, rate, count in (
        ((kinds == KIND_EMPTY).mean(), quirks.empty_rate, n),
        ((kinds[kinds != KIND_EMPTY] == KIND_MULTI).mean(), quirks.multi_rate, (kinds != KIND_EMPTY).sum()),
        (seq.gpr.glitch.mean(), quirks.glitch_rate, seq.gpr.glitch.size),
    ):
        assert abs(observed - rate) < 4 * np.sqrt(rate * (1 - rate) / count), (observed, rate)
