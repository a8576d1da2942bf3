"""The data-collection platform's geometry: a Clearpath Husky A200 with its GPR at the rear.

One place for the physical constants that both the synthetic world and the converter use.
What the sensors record (the GPR's trace length, sample interval, trigger period, units) is
the rig's sensor description, in the topics file (``sensors``, ``topics``).

The MarsLGPR paper prints "wheel separation W = 0.165 m, wheel radius R = 0.5455 m". On a Husky
those two are swapped: its wheels are 0.33 m across (radius 0.165 m) and its track is 0.5455 m
wide. The defaults here are the physically right values; both stay parameters.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

from .errors import ConfigError


@dataclass(frozen=True)
class Platform:
    """Geometry of the rover."""

    wheel_radius: float = 0.165
    """Wheel radius R in metres."""
    wheel_separation: float = 0.5455
    """Distance W between the left and right wheel centre lines in metres."""
    ticks_per_metre: float = 78_000.0
    """Wheel encoder resolution, as stated in the paper."""
    gpr_lever_arm: tuple[float, float] = (-0.65, 0.0)
    """GPR antenna position in the body frame (x forward, y left), metres: behind the base."""

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> Platform:
        """The platform ``to_dict`` (or a file's ``parameters.platform`` attribute) describes;
        keys it lacks take the defaults. Unknown keys and values of the wrong type (a fraction
        for a count, a lever arm that is not two numbers) are refused: ``ConfigError`` naming them."""
        if not isinstance(values, Mapping):
            raise ConfigError(f"platform constants must be a table of names and values, not {values!r}")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ConfigError(f"unknown platform constants {', '.join(unknown)}; known: {', '.join(known)}")
        kwargs: dict[str, Any] = {}
        for key, value in values.items():
            default = getattr(HUSKY, key)
            if isinstance(default, tuple):
                ok = isinstance(value, list | tuple) and len(value) == len(default)
                ok = ok and all(_is_number(v) for v in value)
                kwargs[key] = tuple(float(v) for v in value) if ok else None
            elif isinstance(default, int):
                ok = isinstance(value, int) and not isinstance(value, bool)
                kwargs[key] = value
            else:
                ok = _is_number(value)
                kwargs[key] = float(value) if ok else None
            if not ok:
                raise ConfigError(f"platform constant {key} must be like {default!r}, not {value!r}")
        return cls(**kwargs)

    @property
    def radians_per_tick(self) -> float:
        """Wheel rotation of one encoder tick."""
        return 1.0 / (self.ticks_per_metre * self.wheel_radius)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


HUSKY = Platform()
"""The MarsLGPR rover with its physically right defaults."""
