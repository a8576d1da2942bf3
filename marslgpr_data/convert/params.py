"""Conversion parameters: every number that shapes the output, recorded in each file."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from ..platform import HUSKY, Platform


@dataclass(frozen=True)
class ConvertParams:
    gpr_bound_mv: float = 50.0
    """A raw trace with any sample beyond +-this (or not finite) is dropped (the paper's +-50 mV)."""
    stack: int = HUSKY.gpr_stack
    """Consecutive raw traces averaged into one (the paper's stacks of three)."""
    stack_gap_factor: float = 1.5
    """A stack never spans a gap longer than this many trigger periods."""
    max_reference_gap_s: float = 1.0
    """GPR stamps inside a longer gap of the reference poses are masked, like those outside it."""
    keep_raw: bool = True
    platform: Platform = field(default_factory=lambda: HUSKY)

    def __post_init__(self) -> None:
        if not 1 <= self.stack <= 255:
            raise ValueError(f"--stack must be between 1 and 255, not {self.stack}")
        if not self.gpr_bound_mv > 0:
            raise ValueError(f"the GPR bound must be positive, not {self.gpr_bound_mv:g} mV")
        if not (self.platform.wheel_radius > 0 and self.platform.wheel_separation > 0):
            raise ValueError("wheel radius and separation must be positive")

    @property
    def gpr_samples(self) -> int:
        return self.platform.gpr_samples

    @property
    def gpr_period_s(self) -> float:
        """Trigger period of the GPR: spaces the traces of a multi-trace message back in time."""
        return 1.0 / self.platform.gpr_rate_hz

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["platform"] = {k: list(v) if isinstance(v, tuple) else v for k, v in out["platform"].items()}
        return out
