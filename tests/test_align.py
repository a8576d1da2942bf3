"""Property tests of the alignment: linear positions, SLERP orientations, never extrapolating."""

from __future__ import annotations

import numpy as np
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from marslgpr_data.convert.align import align, along_track, coverage, reference_heading, slerp, track_heading

finite = st.floats(-100, 100, allow_nan=False)
unit_quaternion = (
    arrays(np.float64, 4, elements=st.floats(-1, 1))
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: q / np.linalg.norm(q))
)


def _angle(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    return (Rotation.from_quat(q0).inv() * Rotation.from_quat(q1)).magnitude()


@settings(max_examples=200, deadline=None)
@given(q0=unit_quaternion, q1=unit_quaternion, s=st.floats(0, 1), flip=st.booleans())
def test_slerp_is_unit_norm_and_on_the_shortest_arc(q0: np.ndarray, q1: np.ndarray, s: float, flip: bool) -> None:
    theta = float(_angle(q0, q1))
    assume(theta < np.pi - 1e-3)  # exactly opposite rotations have no unique shortest arc
    q1_given = -q1 if flip else q1  # q and -q are the same rotation: the arc must not depend on the sign
    q = slerp(np.array([0.0, 1.0]), np.stack([q0, q1_given]), np.array([s]))[0]
    assert abs(np.linalg.norm(q) - 1.0) < 1e-9
    assert abs(_angle(q0, q) - s * theta) < 1e-6
    assert abs(_angle(q, q1) - (1 - s) * theta) < 1e-6


@settings(max_examples=100, deadline=None)
@given(
    times=arrays(np.float64, st.integers(2, 30), elements=st.floats(0, 1000), unique=True).map(np.sort),
    origin=arrays(np.float64, 3, elements=finite),
    velocity=arrays(np.float64, 3, elements=st.floats(-2, 2)),
    queries=arrays(np.float64, st.integers(1, 30), elements=st.floats(-100, 1100)),
)
def test_linear_motion_is_exact_and_nothing_is_extrapolated(
    times: np.ndarray, origin: np.ndarray, velocity: np.ndarray, queries: np.ndarray
) -> None:
    positions = origin + times[:, None] * velocity
    quats = np.tile([0.0, 0.0, 0.0, 1.0], (times.size, 1))
    out = align(times, positions, quats, queries, max_gap=np.inf)
    inside = (queries >= times[0]) & (queries <= times[-1])
    np.testing.assert_array_equal(out["aligned/valid"], inside)
    np.testing.assert_allclose(out["aligned/position"][inside], origin + queries[inside, None] * velocity, atol=1e-6)
    assert np.isnan(out["aligned/position"][~inside]).all()
    assert np.isnan(out["aligned/orientation"][~inside]).all()


@settings(max_examples=100, deadline=None)
@example(gap_start=1.5, gap=1.0, queries=np.array([2.0]))  # a gap that rounds to just over 1 s
@given(
    gap_start=st.floats(1, 50),
    gap=st.floats(0.01, 10),
    queries=arrays(np.float64, st.integers(1, 50), elements=st.floats(0, 70)),
)
def test_long_reference_gaps_are_masked(gap_start: float, gap: float, queries: np.ndarray) -> None:
    before = np.arange(0.0, gap_start, 0.2)
    stamps = np.concatenate([before, before[-1] + gap + np.arange(0.0, 10.0, 0.2)])
    valid = coverage(stamps, queries, max_gap=1.0)
    after = stamps[before.size]
    in_gap = (queries > before[-1]) & (queries < after)
    inside = (queries >= stamps[0]) & (queries <= stamps[-1])
    # the gap as the stamps hold it: before[-1] + gap - before[-1] may round to either side of 1.0
    expected = inside & ~(in_gap & (after - before[-1] > 1.0))
    np.testing.assert_array_equal(valid, expected)


@settings(max_examples=100, deadline=None)
@given(heading=st.floats(-np.pi, np.pi), steps=arrays(np.float64, st.integers(2, 20), elements=st.floats(-0.5, 0.5)))
def test_along_track_is_the_signed_step_along_the_heading(heading: float, steps: np.ndarray) -> None:
    distance = np.concatenate([[0.0], np.cumsum(steps)])
    positions = np.column_stack([distance * np.cos(heading), distance * np.sin(heading), np.zeros_like(distance)])
    out = along_track(positions, np.full(distance.size, heading))
    assert np.isnan(out[0])
    np.testing.assert_allclose(out[1:], steps, atol=1e-9)


def _drive(headings: np.ndarray, forwards: np.ndarray, step: float = 0.02) -> np.ndarray:
    """Positions of a rover facing ``headings`` that moves ``step`` forwards (or backwards) each sample."""
    sign = np.where(forwards, 1.0, -1.0)
    moves = step * sign[:, None] * np.column_stack([np.cos(headings), np.sin(headings)])
    return np.column_stack([np.cumsum(moves, axis=0), np.zeros(len(headings))])


@settings(max_examples=60, deadline=None)
@given(
    start=st.floats(-np.pi, np.pi),
    turn=st.floats(-0.01, 0.01),
    offset=st.floats(-np.pi, np.pi),
    reverse_at=st.integers(100, 300),
    reverse_for=st.integers(0, 250),
)
def test_a_reference_of_positions_gets_the_imus_heading_in_its_frame(
    start: float, turn: float, offset: float, reverse_at: int, reverse_for: int
) -> None:
    """The IMU's yaw (in its own frame, ``offset`` away) plus the recovered offset is the heading,
    however much of the drive is backwards, when the wheels say where it is."""
    n = 600
    heading = start + turn * np.arange(n)
    forwards = np.ones(n, bool)
    forwards[reverse_at : reverse_at + reverse_for] = False
    positions, stamps = _drive(heading, forwards), np.arange(n) * 0.1
    wheel = np.cumsum(np.where(forwards, 0.02, -0.02))
    got, source = reference_heading(stamps, positions, (stamps, heading - offset), (stamps, wheel))
    assert source == "imu"
    # A turning drive's chords lie half a sample's turn off the heading at their middle.
    np.testing.assert_allclose(np.angle(np.exp(1j * (got - heading))), 0.0, atol=abs(turn) + 1e-6)
    # Without an IMU the track alone gives it, away from the ends and the turns between forwards and back.
    track, source = reference_heading(stamps, positions, None, (stamps, wheel))
    steady = np.ones(n, bool)
    for edge in (0, reverse_at, reverse_at + reverse_for, n):  # a chord is one-sided at an end
        steady[max(0, edge - 5) : edge + 5] = False
    assert source == "track"
    np.testing.assert_allclose(np.angle(np.exp(1j * (track - heading)))[steady], 0.0, atol=abs(turn) + 1e-6)


def test_without_wheels_a_drive_is_taken_forwards_and_a_standstill_holds_the_heading() -> None:
    n = 200
    heading = np.full(n, 0.7)
    forwards = np.ones(n, bool)
    positions = _drive(heading, forwards)
    positions[100:150] = positions[99]  # standing still for 50 samples
    track, moving = track_heading(positions)
    assert not moving[110:140].any() and moving[5:90].all()  # an end has half a chord
    np.testing.assert_allclose(track, 0.7, atol=1e-9)
    backwards = _drive(heading, ~forwards)
    np.testing.assert_allclose(np.angle(np.exp(1j * (track_heading(backwards)[0] - 0.7 - np.pi))), 0, atol=1e-9)
