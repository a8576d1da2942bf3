"""The GPR driver model: message packaging and its interleaved multi-trace layout."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.synth.driver import (
    KIND_EMPTY,
    KIND_MULTI,
    KIND_NORMAL,
    DriverQuirks,
    add_glitches,
    package,
)


@settings(max_examples=60, deadline=None)
@given(
    n_traces=st.integers(0, 300),
    empty=st.floats(0.0, 0.5),
    multi=st.floats(0.0, 0.9),
    seed=st.integers(0, 2**32 - 1),
)
def test_messages_partition_the_traces_and_interleave_them(
    n_traces: int, empty: float, multi: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    traces = rng.normal(size=(n_traces, 200)).astype(np.float32)
    acquired = np.arange(n_traces) * 0.2
    msgs = package(traces, np.zeros(n_traces, bool), acquired, DriverQuirks(empty, multi, 0.0), rng)
    counts = msgs.counts
    assert counts.sum() == n_traces
    assert msgs.offsets[0] == 0 and np.all(counts >= 0)
    np.testing.assert_array_equal(counts == 0, msgs.kinds == KIND_EMPTY)
    np.testing.assert_array_equal(counts > 1, msgs.kinds == KIND_MULTI)
    assert np.all(counts[msgs.kinds == KIND_NORMAL] == 1)
    assert np.all(np.diff(msgs.stamps) > 0)
    for i in range(len(msgs)):
        data, n = msgs.payload(i), counts[i]
        assert data.size == 200 * n
        for j in range(n):  # the driver's layout: trace j of a message is data[j::n]
            np.testing.assert_array_equal(data[j::n], traces[msgs.offsets[i] + j])
        if n:  # a message is stamped after its last trace was acquired
            assert msgs.stamps[i] > acquired[msgs.offsets[i + 1] - 1]


def test_glitches_go_beyond_50_mv_and_leave_other_traces_alone() -> None:
    rng = np.random.default_rng(0)
    traces = rng.uniform(-20, 20, (2000, 200)).astype(np.float32)
    before = traces.copy()
    glitch = add_glitches(traces, 0.05, rng)
    assert 50 < glitch.sum() < 150
    assert np.all(np.abs(traces[glitch]).max(axis=1) > 50)
    np.testing.assert_array_equal(traces[~glitch], before[~glitch])
