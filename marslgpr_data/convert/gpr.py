"""GPR cleaning: split multi-trace messages, scale to mV, drop bad traces, average stacked repeats.

Every step is counted, and every time constant comes from the sensor description (``sensors``).
Reason codes of raw traces: ``KEPT``, ``OUT_OF_RANGE`` (a sample beyond the bound),
``NOT_FINITE``. Message statuses: ``OK``, ``EMPTY``, ``WRONG_LENGTH``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from ..errors import DataError
from ..sensors import GPRSensor
from .timeline import sort_by_stamp

KEPT, OUT_OF_RANGE, NOT_FINITE = 0, 1, 2
OK, EMPTY, WRONG_LENGTH = 0, 1, 2


@dataclass(frozen=True)
class GPRResult:
    stamps: np.ndarray
    traces: np.ndarray
    stack_count: np.ndarray
    raw_stamps: np.ndarray
    raw_traces: np.ndarray
    raw_reason: np.ndarray
    raw_stack: np.ndarray
    raw_message: np.ndarray
    message_stamps: np.ndarray
    message_n_traces: np.ndarray
    message_status: np.ndarray
    counts: dict[str, int]


def measured_sensor(sensor: GPRSensor, stamps: np.ndarray, payloads: list[np.ndarray], source: str) -> GPRSensor:
    """The description with what it leaves to the data filled in: the trace length (the most
    common message length) and the trigger period (the median step between messages)."""
    changes: dict[str, float | int] = {}
    if sensor.samples is None:
        sizes = Counter(int(p.size) for p in payloads if p.size)
        if not sizes:
            raise DataError(f"{source}: every GPR message is empty; nothing to convert")
        changes["samples"] = sizes.most_common(1)[0][0]
    if sensor.trigger_period_s is None:
        steps = np.diff(np.sort(stamps))
        steps = steps[steps > 0]
        if steps.size == 0:
            raise DataError(
                f"{source}: the GPR trigger period cannot be measured from {np.unique(stamps).size} distinct "
                "stamp(s); "
                "set trigger_period_s in [roles.gpr] of the topics file"
            )
        changes["trigger_period_s"] = float(np.median(steps))
    return replace(sensor, **changes) if changes else sensor


def split_messages(
    stamps: np.ndarray, payloads: list[np.ndarray], sensor: GPRSensor
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Raw traces from messages: (stamps, traces in the sensor's units, message index, per-message n, status).

    An interleaving sensor's message of ``n * samples`` values holds n traces: trace j is
    ``data[j::n]``. It is stamped at receipt of its last trace, so trace j gets
    ``stamp - (n - 1 - j) * period``. Any other sensor's message holds exactly one trace.
    """
    samples = sensor.samples
    assert samples is not None and sensor.trigger_period_s is not None, "measured_sensor fills them in"
    sizes = np.array([p.size for p in payloads], dtype=np.int64)
    if sensor.interleaved:
        n = np.where(sizes % samples == 0, sizes // samples, 0)
    else:
        n = (sizes == samples).astype(np.int64)
    status = np.full(sizes.size, OK, dtype=np.uint8)
    status[(n == 0) & (sizes != 0)] = WRONG_LENGTH
    status[sizes == 0] = EMPTY
    if n.sum() == 0:
        return np.empty(0), np.empty((0, samples), np.float32), np.empty(0, np.int64), n, status
    blocks = [np.asarray(p, dtype=np.float32).reshape(samples, k).T for p, k in zip(payloads, n, strict=True) if k]
    traces = np.concatenate(blocks)
    message = np.repeat(np.arange(sizes.size), n)
    position = np.arange(traces.shape[0]) - np.repeat(np.cumsum(n) - n, n)
    back = (np.repeat(n, n) - 1 - position) * sensor.trigger_period_s
    # After a host stall a backlog can be spread back past the previous message: keep the
    # trace order and hold such a stamp at the one before (counted as gpr_held_stamps).
    return np.maximum.accumulate(stamps[message] - back), traces, message, n.astype(np.int64), status


def reasons(traces: np.ndarray, sensor: GPRSensor) -> np.ndarray:
    """Why each raw trace (in the sensor's units) is dropped (``KEPT`` if it is not).

    A sample beyond the bound (in mV) is out of range, and so is one at the ADC's full scale
    (counts): a clipped sample cannot be told from one beyond the bound.
    """
    reason = np.full(traces.shape[0], KEPT, dtype=np.uint8)
    with np.errstate(invalid="ignore"):
        beyond = np.abs(traces * sensor.scale) > sensor.bound_mv
        if sensor.full_scale is not None:
            beyond |= np.abs(traces) >= sensor.full_scale
        reason[beyond.any(axis=1)] = OUT_OF_RANGE
    reason[~np.isfinite(traces).all(axis=1)] = NOT_FINITE
    return reason


def stack_groups(stamps: np.ndarray, stack: int, max_gap: float) -> np.ndarray:
    """Group consecutive raw traces into stacks of ``stack``; a gap starts a new stack."""
    group = np.empty(stamps.size, dtype=np.int64)
    current, members = -1, stack
    previous = -np.inf
    for k, t in enumerate(stamps):
        if members == stack or t - previous > max_gap:
            current, members = current + 1, 0
        group[k] = current
        members += 1
        previous = t
    return group


def stack_traces(
    stamps: np.ndarray, traces: np.ndarray, keep: np.ndarray, group: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Average the kept members of each group: (stamps, traces, member count, raw -> stack row).

    A group that lost members averages what is left; a group left empty is dropped.
    """
    kept_group = group[keep]
    if kept_group.size == 0:
        return np.empty(0), np.empty((0, traces.shape[1]), np.float32), np.empty(0, np.uint8), np.full(group.size, -1)
    labels, row_of_kept, counts = np.unique(kept_group, return_inverse=True, return_counts=True)
    sums = np.zeros((labels.size, traces.shape[1]))
    np.add.at(sums, row_of_kept, traces[keep].astype(np.float64))
    stamp_sums = np.bincount(row_of_kept, weights=stamps[keep], minlength=labels.size)
    raw_stack = np.full(group.size, -1, dtype=np.int64)
    raw_stack[keep] = row_of_kept
    return (
        stamp_sums / counts,
        (sums / counts[:, None]).astype(np.float32),
        counts.astype(np.uint8),
        raw_stack,
    )


def clean_gpr(stamps: np.ndarray, payloads: list[np.ndarray], sensor: GPRSensor, stack_gap_factor: float) -> GPRResult:
    """The whole GPR step on one sequence's messages, first put in stamp order (counted).

    ``sensor`` is complete (``measured_sensor``). Traces come out in mV; a stack never spans a
    gap longer than ``stack_gap_factor`` trigger periods.
    """
    assert sensor.trigger_period_s is not None
    order, unordered = sort_by_stamp(stamps)
    stamps, payloads = stamps[order], [payloads[i] for i in order]
    raw_stamps, counted, message, n, status = split_messages(stamps, payloads, sensor)
    reason = reasons(counted, sensor)
    raw = counted if sensor.scale == 1.0 else (counted * sensor.scale).astype(np.float32)
    keep = reason == KEPT
    group = stack_groups(raw_stamps, sensor.stack, stack_gap_factor * sensor.trigger_period_s)
    stack_stamps, stacked, count, raw_stack = stack_traces(raw_stamps, raw, keep, group)
    groups_total = int(group.max()) + 1 if group.size else 0
    counts = {
        "gpr_messages": int(stamps.size),
        "gpr_empty_messages": int((status == EMPTY).sum()),
        "gpr_wrong_length_messages": int((status == WRONG_LENGTH).sum()),
        "gpr_multi_trace_messages": int((n > 1).sum()),
        "gpr_split_traces": int(n[n > 1].sum()),
        "gpr_held_stamps": int((np.diff(raw_stamps) == 0).sum()) if raw_stamps.size > 1 else 0,
        "gpr_raw_traces": int(raw.shape[0]),
        "gpr_out_of_range_traces": int((reason == OUT_OF_RANGE).sum()),
        "gpr_not_finite_traces": int((reason == NOT_FINITE).sum()),
        "gpr_traces": int(stacked.shape[0]),
        "gpr_partial_stacks": int((count < sensor.stack).sum()),
        "gpr_dropped_stacks": groups_total - int(stacked.shape[0]),
        "gpr_out_of_order": unordered,
    }
    return GPRResult(
        stamps=stack_stamps,
        traces=stacked,
        stack_count=count,
        raw_stamps=raw_stamps,
        raw_traces=raw,
        raw_reason=reason,
        raw_stack=raw_stack,
        raw_message=message,
        message_stamps=stamps,
        message_n_traces=n.astype(np.int32),
        message_status=status,
        counts=counts,
    )
