"""Conversion parameters: every number that shapes the output, recorded in each file."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from ..errors import ConfigError, ParameterError
from ..platform import HUSKY, Platform
from ..sensors import GPRSensor


@dataclass(frozen=True)
class ConvertParams:
    """Choices of one conversion. ``gpr_bound_mv`` and ``stack`` override the rig's sensor
    description (``topics``) when given; None takes its values (MarsLGPR: +-50 mV, stacks of 3)."""

    gpr_bound_mv: float | None = None
    """A raw trace with any sample beyond +-this (or not finite) is dropped (the paper's +-50 mV)."""
    stack: int | None = None
    """Consecutive raw traces averaged into one (the paper's stacks of three)."""
    stack_gap_factor: float = 1.5
    """A stack never spans a gap longer than this many trigger periods."""
    max_reference_gap_s: float = 1.0
    """GPR stamps inside a longer gap of the reference poses are masked, like those outside it."""
    keep_raw: bool = True
    platform: Platform = field(default_factory=lambda: HUSKY)

    def __post_init__(self) -> None:
        if self.stack is not None and not 1 <= self.stack <= 255:
            raise ParameterError("stack", f"must be between 1 and 255, not {self.stack}")
        if self.gpr_bound_mv is not None and not self.gpr_bound_mv > 0:
            raise ParameterError("gpr_bound_mv", f"must be positive, not {self.gpr_bound_mv:g}")
        if not self.stack_gap_factor >= 1:
            raise ParameterError("stack_gap_factor", f"must be at least 1, not {self.stack_gap_factor:g}")
        if not self.max_reference_gap_s > 0:
            raise ParameterError("max_reference_gap_s", f"must be positive, not {self.max_reference_gap_s:g}")
        for name in ("wheel_radius", "wheel_separation"):
            if not getattr(self.platform, name) > 0:
                raise ParameterError(name, f"must be positive, not {getattr(self.platform, name):g}")

    def sensor(self, described: GPRSensor) -> GPRSensor:
        """The GPR description with this conversion's overrides in place."""
        return described.with_overrides(self.gpr_bound_mv, self.stack)

    def to_dict(self) -> dict[str, Any]:
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["platform"] = self.platform.to_dict()
        return out

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> ConvertParams:
        """The parameters ``to_dict`` (or a file's ``parameters`` attribute) describes; unknown
        keys are refused (``ConfigError`` naming them), missing ones take the defaults."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"conversion parameters must be a table of names and values, not {values!r}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ConfigError(f"unknown conversion parameters {', '.join(unknown)}; known: {', '.join(sorted(known))}")
        kwargs = dict(values)
        if "platform" in kwargs:
            kwargs["platform"] = Platform.from_dict(kwargs["platform"])
        for name, value in kwargs.items():
            kind = _KINDS.get(name)
            if kind is None or (value is None and name in _OVERRIDES):
                continue
            number = isinstance(value, int | float) and not isinstance(value, bool)
            ok = isinstance(value, bool) if kind is bool else number
            if not ok or (kind is int and not isinstance(value, int)):
                like = "true or false" if kind is bool else "a whole number" if kind is int else "a number"
                raise ConfigError(f"conversion parameter {name} must be {like}, not {value!r}")
        try:
            return cls(**kwargs)
        except ParameterError as exc:
            raise ConfigError(f"conversion parameters: {exc}") from None


_KINDS: dict[str, type] = {
    "gpr_bound_mv": float,
    "stack": int,
    "stack_gap_factor": float,
    "max_reference_gap_s": float,
    "keep_raw": bool,
}
_OVERRIDES = ("gpr_bound_mv", "stack")
"""Parameters that may be None: the rig's description decides."""
