"""How the NOGGIN ROS driver turns acquired traces into ``/gpr/traces`` messages.

The driver stamps each message with the host time at receipt and drops the device's trace
number. Its known faults appear at low, configurable rates:
- an empty ``trace`` array (a short socket read), published as an extra message;
- several traces in one message (a backlog), flattened from a (200, n) array in C order, so
  trace j of the message is ``data[j::n]``;
- saturated glitch traces with samples beyond +-50 mV.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

KIND_NORMAL, KIND_EMPTY, KIND_MULTI = 0, 1, 2


@dataclass(frozen=True)
class DriverQuirks:
    empty_rate: float = 0.005
    """Share of all GPR messages that are empty."""
    multi_rate: float = 0.01
    """Share of non-empty GPR messages that carry more than one trace."""
    glitch_rate: float = 0.005
    """Share of traces with a saturated burst beyond +-50 mV."""
    latency_s: float = 0.012
    latency_jitter_s: float = 0.003

    def __post_init__(self) -> None:
        for name in ("empty_rate", "multi_rate", "glitch_rate"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise ParameterError(name, f"must lie in [0, 1), not {getattr(self, name)}")


@dataclass(frozen=True)
class GPRMessages:
    """The published GPR stream: messages in order, each a slice of the acquired traces."""

    stamps: np.ndarray
    """Header stamp of each message, seconds since the sequence start."""
    offsets: np.ndarray
    """Message i carries traces ``offsets[i]:offsets[i + 1]`` (none for an empty message)."""
    kinds: np.ndarray
    traces: np.ndarray
    """All acquired traces (K, 200) in acquisition order, glitches included, float32 mV."""
    glitch: np.ndarray
    """Which traces carry a glitch (K,)."""

    def __len__(self) -> int:
        return self.stamps.size

    @property
    def counts(self) -> np.ndarray:
        return np.diff(self.offsets)

    def payload(self, i: int) -> np.ndarray:
        """The flat ``trace`` array of message i, interleaved as the driver sends it."""
        block = self.traces[self.offsets[i] : self.offsets[i + 1]]
        return np.ascontiguousarray(block.T).ravel()


def add_glitches(traces: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    """Overwrite a burst of samples of a random share of traces with a saturated rail value."""
    glitch = rng.random(len(traces)) < rate
    samples = traces.shape[1]
    for k in np.flatnonzero(glitch):
        start = int(rng.integers(0, samples - 3))
        stop = min(samples, start + int(rng.integers(3, 40)))
        rail = rng.uniform(55.0, 120.0)
        traces[k, start:stop] = np.where(rng.random(stop - start) < 0.5, rail, -rail)
    return glitch


def package(
    traces: np.ndarray,
    glitch: np.ndarray,
    acquired_s: np.ndarray,
    quirks: DriverQuirks,
    rng: np.random.Generator,
) -> GPRMessages:
    """Group acquired traces (glitches already in) into the messages the driver publishes."""
    stamps: list[float] = []
    offsets: list[int] = [0]
    kinds: list[int] = []
    empty_after = quirks.empty_rate / (1.0 - quirks.empty_rate)
    k, total = 0, len(traces)
    while k < total:
        n = 1
        if rng.random() < quirks.multi_rate:
            n = 2 if rng.random() < 0.8 else 3
        n = min(n, total - k)
        k += n
        receipt = acquired_s[k - 1] + max(0.002, rng.normal(quirks.latency_s, quirks.latency_jitter_s))
        stamps.append(receipt)
        offsets.append(k)
        kinds.append(KIND_MULTI if n > 1 else KIND_NORMAL)
        if rng.random() < empty_after:
            stamps.append(receipt + rng.uniform(0.02, 0.15))
            offsets.append(k)
            kinds.append(KIND_EMPTY)
    return GPRMessages(
        stamps=np.array(stamps),
        offsets=np.array(offsets),
        kinds=np.array(kinds, dtype=np.int8),
        traces=traces,
        glitch=glitch,
    )
