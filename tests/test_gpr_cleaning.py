"""Property tests of GPR cleaning: splitting interleaved messages, dropping, stacking."""

from __future__ import annotations

import numpy as np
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
    reasons,
    split_messages,
    stack_groups,
)
from marslgpr_data.convert.params import ConvertParams

PARAMS = ConvertParams()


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
    raw_stamps, raw, message, n, status = split_messages(stamps, payloads, PARAMS)
    np.testing.assert_array_equal(raw, traces)
    np.testing.assert_array_equal(n, per_message)
    np.testing.assert_array_equal(status == EMPTY, np.array(per_message) == 0)
    assert np.all(status[np.array(per_message) > 0] == OK)
    for k in range(total):  # the last trace of a message has its stamp; the others are earlier
        i = message[k]
        last = np.flatnonzero(message == i)[-1]
        np.testing.assert_allclose(raw_stamps[k], stamps[i] - (last - k) * PARAMS.gpr_period_s)


def test_wrong_length_message() -> None:
    _, raw, _, n, status = split_messages(
        np.array([1.0, 2.0]), [np.zeros(150, np.float32), np.zeros(200, np.float32)], PARAMS
    )
    assert list(status) == [WRONG_LENGTH, OK] and list(n) == [0, 1] and raw.shape == (1, 200)


def test_reasons_bound_and_finite() -> None:
    traces = np.zeros((4, 200), np.float32)
    traces[1, 7] = 50.0  # on the bound: kept
    traces[2, 9] = -50.01
    traces[3, 3] = np.nan
    assert list(reasons(traces, 50.0)) == [KEPT, KEPT, OUT_OF_RANGE, NOT_FINITE]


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
    out = clean_gpr(stamps, payloads, PARAMS)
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
    out = clean_gpr(stamps, payloads, PARAMS)
    assert np.all(np.diff(out.raw_stamps) >= 0)
    assert out.counts["gpr_held_stamps"] == 1
