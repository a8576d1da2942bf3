"""Property tests of GPR cleaning: splitting interleaved messages, dropping, stacking."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.convert.gpr import (
    EMPTY,
    KEPT,
    NOT_FINITE,
    OK,
    OUT_OF_RANGE,
    WRONG_LENGTH,
    clean_gpr,
    measured_sensor,
    reasons,
    split_messages,
    stack_groups,
)
from marslgpr_data.errors import DataError
from marslgpr_data.sensors import GPRSensor
from marslgpr_data.topics import load_topics

NOGGIN = load_topics().gpr
"""The MarsLGPR GPR as the shipped description has it: 200 samples, 0.2 s, interleaving, mV."""
GAP = 1.5
COUNTS = GPRSensor(
    sample_interval_ns=0.2, samples=201, trigger_period_s=0.05, units="counts", scale=50 / 32767, full_scale=32767
)


@settings(max_examples=100, deadline=None)
@given(per_message=st.lists(st.integers(0, 3), min_size=1, max_size=30), seed=st.integers(0, 2**32 - 1))
def test_split_recovers_interleaved_traces_and_their_times(per_message: list[int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    total = sum(per_message)
    traces = rng.normal(size=(total, 200)).astype(np.float32)
    payloads, start = [], 0
    for n in per_message:
        payloads.append(np.ascontiguousarray(traces[start : start + n].T).ravel())  # (200, n) in C order
        start += n
    stamps = np.cumsum(np.maximum(per_message, 1)) * 0.2
    raw_stamps, raw, message, n, status = split_messages(stamps, payloads, NOGGIN)
    np.testing.assert_array_equal(raw, traces)
    np.testing.assert_array_equal(n, per_message)
    np.testing.assert_array_equal(status == EMPTY, np.array(per_message) == 0)
    assert np.all(status[np.array(per_message) > 0] == OK)
    for k in range(total):  # the last trace of a message has its stamp; the others are earlier
        i = message[k]
        last = np.flatnonzero(message == i)[-1]
        np.testing.assert_allclose(raw_stamps[k], stamps[i] - (last - k) * NOGGIN.trigger_period_s)


def test_wrong_length_message() -> None:
    _, raw, _, n, status = split_messages(
        np.array([1.0, 2.0]), [np.zeros(150, np.float32), np.zeros(200, np.float32)], NOGGIN
    )
    assert list(status) == [WRONG_LENGTH, OK] and list(n) == [0, 1] and raw.shape == (1, 200)


def test_a_sensor_that_does_not_interleave_takes_one_trace_a_message() -> None:
    payloads = [np.zeros(201, np.int16), np.zeros(402, np.int16), np.zeros(0, np.int16), np.ones(201, np.int16)]
    stamps, raw, _, n, status = split_messages(np.array([1.0, 1.05, 1.1, 1.15]), payloads, COUNTS)
    assert list(status) == [OK, WRONG_LENGTH, EMPTY, OK] and list(n) == [1, 0, 0, 1]
    assert raw.shape == (2, 201) and list(stamps) == [1.0, 1.15]  # never spread back: one trace each


def test_reasons_bound_and_finite() -> None:
    traces = np.zeros((4, 200), np.float32)
    traces[1, 7] = 50.0  # on the bound: kept
    traces[2, 9] = -50.01
    traces[3, 3] = np.nan
    assert list(reasons(traces, NOGGIN)) == [KEPT, KEPT, OUT_OF_RANGE, NOT_FINITE]


def test_counts_are_scaled_to_mv_and_a_clipped_sample_is_out_of_range() -> None:
    counts = np.zeros((3, 201), np.int16)
    counts[0, 5] = 32766  # just inside full scale: kept, 49.998 mV
    counts[1, 7] = 32767  # at the rail: clipped, so beyond +-50 mV as far as anyone can tell
    counts[2, 9] = -32767
    assert list(reasons(counts.astype(np.float32), COUNTS)) == [KEPT, OUT_OF_RANGE, OUT_OF_RANGE]
    # The bound is in mV whatever the units; the rail is dropped whatever the bound.
    half = replace(COUNTS, bound_mv=25.0)
    inside = np.zeros((3, 201), np.float32)
    inside[0, 0], inside[1, 0], inside[2, 0] = 16383, 16384, -32767  # 24.9992 mV, 25.0008 mV, the rail
    assert list(reasons(inside, half)) == [KEPT, OUT_OF_RANGE, OUT_OF_RANGE]
    assert list(reasons(inside, replace(COUNTS, bound_mv=100.0))) == [KEPT, KEPT, OUT_OF_RANGE]
    out = clean_gpr(np.array([0.0, 0.05, 0.1]), list(counts), COUNTS, GAP)
    assert out.raw_traces.dtype == np.float32 and out.raw_traces[0, 5] == pytest.approx(32766 * 50 / 32767)
    assert out.traces.shape == (1, 201)


def test_what_a_description_leaves_out_is_measured() -> None:
    open_ended = GPRSensor(sample_interval_ns=0.2, units="counts", scale=50 / 32767)
    stamps = np.arange(50) * 0.05 + 7.0
    payloads = [np.zeros(201, np.int16)] * 49 + [np.zeros(150, np.int16)]
    sensor = measured_sensor(open_ended, stamps[::-1], payloads, "x")
    assert sensor.samples == 201 and sensor.trigger_period_s == pytest.approx(0.05)
    assert measured_sensor(NOGGIN, stamps, payloads, "x") is NOGGIN  # nothing left to measure
    with pytest.raises(DataError, match="cannot be measured from 1 distinct stamp"):
        measured_sensor(open_ended, np.array([3.0, 3.0]), payloads[:2], "x")


@settings(max_examples=100, deadline=None)
@given(
    gaps=st.lists(st.sampled_from([0.2, 0.2, 0.2, 0.21, 0.5, 3.0]), min_size=0, max_size=60), stack=st.integers(1, 4)
)
def test_stack_groups_are_consecutive_short_and_never_span_a_gap(gaps: list[float], stack: int) -> None:
    stamps = np.concatenate([[0.0], np.cumsum(gaps)])
    group = stack_groups(stamps, stack, max_gap=0.3)
    assert group[0] == 0 and np.all(np.diff(group) >= 0) and np.all(np.diff(group) <= 1)
    assert np.bincount(group).max() <= stack
    for k in range(1, stamps.size):
        if stamps[k] - stamps[k - 1] > 0.3:
            assert group[k] == group[k - 1] + 1


@settings(max_examples=100, deadline=None)
@given(n=st.integers(1, 60), bad=st.lists(st.integers(0, 59), max_size=30), seed=st.integers(0, 2**32 - 1))
def test_stacks_average_what_is_left_and_drop_empty_ones(n: int, bad: list[int], seed: int) -> None:
    rng = np.random.default_rng(seed)
    traces = rng.uniform(-40, 40, (n, 200)).astype(np.float32)
    for k in {b for b in bad if b < n}:
        traces[k, 100] = 99.0  # a glitch: dropped
    stamps = np.arange(n) * 0.2 + 100.0
    payloads = list(traces)
    out = clean_gpr(stamps, payloads, NOGGIN, GAP)
    kept = out.raw_reason == KEPT
    assert out.stack_count.sum() == kept.sum()
    groups = np.arange(n) // 3
    expected = [traces[(groups == g) & kept].mean(axis=0) for g in np.unique(groups) if ((groups == g) & kept).any()]
    np.testing.assert_allclose(out.traces, np.array(expected).reshape(-1, 200), atol=1e-4)
    assert out.counts["gpr_dropped_stacks"] == len(np.unique(groups)) - len(expected)
    assert np.all(np.abs(out.traces) <= 50.0)
    rows = out.raw_stack[kept]
    np.testing.assert_allclose(out.stamps, [stamps[kept][rows == r].mean() for r in range(len(expected))])


def test_a_backlog_after_a_stall_never_moves_back_in_time() -> None:
    # The second message carries two traces but arrived only 30 ms after the first.
    payloads = [np.zeros(200, np.float32), np.zeros(400, np.float32), np.zeros(200, np.float32)]
    stamps = np.array([10.0, 10.03, 10.4])
    out = clean_gpr(stamps, payloads, NOGGIN, GAP)
    assert np.all(np.diff(out.raw_stamps) >= 0)
    assert out.counts["gpr_held_stamps"] == 1
