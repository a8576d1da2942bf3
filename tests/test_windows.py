"""Property tests of window selection."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.datasets.windows import window_starts
from marslgpr_data.errors import MarsLGPRError, ParameterError


@settings(max_examples=200, deadline=None)
@given(
    steps=st.lists(st.sampled_from([0.6, 0.6, 0.6, 0.6, 1.2, 5.0]), min_size=0, max_size=80),
    invalid=st.sets(st.integers(0, 80), max_size=10),
    window=st.integers(1, 12),
    stride=st.integers(1, 4),
)
def test_windows_stay_inside_and_never_span_a_gap_or_a_masked_row(
    steps: list[float], invalid: set[int], window: int, stride: int
) -> None:
    stamps = np.concatenate([[0.0], np.cumsum(steps)])
    valid = np.ones(stamps.size, bool)
    valid[[i for i in invalid if i < stamps.size]] = False
    starts = window_starts(stamps, valid, window, stride, max_gap_s=1.0)
    for s in starts:
        rows = np.arange(s, s + window)
        assert rows[-1] < stamps.size
        assert valid[rows].all()
        assert np.all(np.diff(stamps[rows]) <= 1.0)
    every = window_starts(stamps, valid, window, 1, max_gap_s=1.0)
    for s in range(stamps.size - window + 1):  # stride 1 finds every good window
        rows = np.arange(s, s + window)
        good = valid[rows].all() and np.all(np.diff(stamps[rows]) <= 1.0)
        assert (s in every) == good
    assert set(starts) <= set(every)
    assert np.all(np.diff(starts) >= 1)


def test_a_gap_restarts_the_stride_grid_even_for_one_trace_windows() -> None:
    stamps = np.array([0.0, 0.6, 1.2, 5.0, 5.6, 6.2])  # a gap between rows 2 and 3
    assert window_starts(stamps, np.ones(6, bool), window=1, stride=2).tolist() == [0, 2, 3, 5]
    assert window_starts(stamps, np.ones(6, bool), window=2, stride=2).tolist() == [0, 3]


@pytest.mark.parametrize(
    ("arguments", "parameter"),
    [
        ({"window": 0}, "window"),
        ({"window": -3}, "window"),
        ({"window": 2.0}, "window"),
        ({"window": True}, "window"),
        ({"window": 2, "stride": 0}, "stride"),
        ({"window": 2, "max_gap_s": 0.0}, "max_gap_s"),
        ({"window": 2, "max_gap_s": float("nan")}, "max_gap_s"),
    ],
)
def test_bad_arguments_raise_a_parameter_error_naming_them(arguments: dict[str, object], parameter: str) -> None:
    stamps = np.arange(6, dtype=np.float64)
    with pytest.raises(MarsLGPRError) as caught:
        window_starts(stamps, np.ones(6, bool), **arguments)
    assert isinstance(caught.value, ParameterError) and caught.value.parameter == parameter
