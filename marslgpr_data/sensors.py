"""What a rig's sensors record: the GPR's trace layout and units, the wheels' encoders.

A dataset's sensor description lives beside its topics, in the topics file (``topics``), and
is validated strictly: a key this module does not know, or a value of the wrong type, is a
``ConfigError`` naming the key. Every time constant of GPR cleaning (the stack gap, the
spacing of traces split from one message) derives from the description, never from 5 Hz.

``samples`` and ``trigger_period_s`` may be left out: the converter then takes the trace length
from the data and measures the trigger period from the stamps, and records what it found.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any

from .errors import ConfigError

GPR_UNITS = ("mV", "counts")
WHEEL_UNITS = ("radians", "ticks", "metres")
"""Joint angles, encoder ticks, or one signed cumulative distance (a distance topic or file)."""
_RATIO = re.compile(r"^\s*([0-9.eE+-]+)\s*/\s*([0-9.eE+-]+)\s*$")


def is_number(value: Any) -> bool:
    """A config value that is a number (an int or a float, not a bool)."""
    return isinstance(value, int | float) and not isinstance(value, bool)


class Table:
    """One TOML table read key by key: each ``take`` checks a type; ``done`` refuses the rest.

    ``where`` names the file and the table (``topics.toml [roles.gpr]``) in every error.
    """

    def __init__(self, values: Mapping[str, Any], where: str) -> None:
        if not isinstance(values, Mapping):
            raise ConfigError(f"{where}: must be a table, not {values!r}")
        self._values, self._left, self.where = values, set(values), where

    def fail(self, what: str) -> ConfigError:
        return ConfigError(f"{self.where}: {what}")

    def has(self, key: str) -> bool:
        return key in self._values

    def take(self, key: str, kind: str, default: Any = None) -> Any:
        """The value of ``key`` as ``kind`` (str, bool, int, float, names): ``default`` if absent."""
        if key not in self._values:
            return default
        self._left.discard(key)
        value = self._values[key]
        ok = {
            "str": isinstance(value, str) and value != "",
            "bool": isinstance(value, bool),
            "int": isinstance(value, int) and not isinstance(value, bool),
            "float": is_number(value),
            "names": isinstance(value, list) and bool(value) and all(isinstance(v, str) and v for v in value),
        }[kind]
        if not ok:
            like = {"names": 'a list of names like ["left_wheel"]', "float": "a number", "int": "a whole number"}
            raise self.fail(f"{key} must be {like.get(kind, f'a {kind}')}, not {value!r}")
        if kind == "float":
            return float(value)
        return tuple(value) if kind == "names" else value

    def raw(self, key: str, default: Any = None) -> Any:
        """The value of ``key`` unchecked (the caller checks it)."""
        self._left.discard(key)
        return self._values.get(key, default)

    def positive(self, key: str, kind: str, default: Any = None) -> Any:
        value = self.take(key, kind, default)
        if value is not None and not (value > 0 and math.isfinite(value)):
            raise self.fail(f"{key} must be a positive, finite number, not {value!r}")
        return value

    def choice(self, key: str, choices: tuple[str, ...], default: str) -> str:
        value = self.take(key, "str", default)
        if value not in choices:
            raise self.fail(f"{key} must be one of {', '.join(choices)}, not {value!r}")
        return str(value)

    def done(self) -> None:
        if self._left:
            raise self.fail(f"unknown key(s) {', '.join(sorted(self._left))}")


def parse_scale(value: Any, table: Table) -> float:
    """A scale to mV: a number, or a ratio written as a string (``"50 / 32767"``)."""
    if is_number(value):
        scale = float(value)
    elif isinstance(value, str) and (match := _RATIO.match(value)):
        try:
            numerator, denominator = float(match.group(1)), float(match.group(2))
        except ValueError:
            raise table.fail(f'scale must be a number or a ratio like "50 / 32767", not {value!r}') from None
        if denominator == 0:
            raise table.fail(f"scale {value!r} divides by zero")
        scale = numerator / denominator
    else:
        raise table.fail(f'scale must be a number or a ratio like "50 / 32767", not {value!r}')
    if not (scale > 0 and math.isfinite(scale)):
        raise table.fail(f"scale must be a positive, finite number, not {value!r}")
    return scale


@dataclass(frozen=True)
class GPRSensor:
    """A GPR's traces as its driver publishes them."""

    sample_interval_ns: float
    """Time between two samples of a trace (the two-way travel time axis)."""
    samples: int | None = None
    """Samples per trace; None: taken from the data (every trace must have the same)."""
    trigger_period_s: float | None = None
    """Time between two traces; None: measured from the stamps (median step)."""
    field: str = "trace"
    """The message field that holds the samples (bag sources)."""
    units: str = "mV"
    """What the samples are: ``mV``, or ADC ``counts`` (multiplied by ``scale`` into mV)."""
    scale: float = 1.0
    """mV per unit of the samples (1 for mV; ``50 / 32767`` for int16 counts of a +-50 mV range)."""
    bound_mv: float = 50.0
    """A trace with a sample beyond +-this is dropped (the paper's +-50 mV)."""
    full_scale: int | None = None
    """Counts at which the ADC clips (32767 for int16): a sample there is dropped too, since a
    clipped sample cannot be told from one beyond the bound. None: the data never clips."""
    stack: int = 1
    """Consecutive repeats averaged into one trace (1: no stacking)."""
    interleaved: bool = False
    """Whether one message can carry several traces, interleaved (trace j is ``data[j::n]``)."""
    centre_frequency_mhz: float | None = None

    @classmethod
    def from_table(cls, table: Table) -> GPRSensor:
        interval = table.positive("sample_interval_ns", "float")
        if interval is None:
            raise table.fail("needs sample_interval_ns (the time between two samples of a trace, ns)")
        sensor = cls(
            sample_interval_ns=interval,
            samples=table.positive("samples", "int"),
            trigger_period_s=table.positive("trigger_period_s", "float"),
            field=table.take("field", "str", "trace"),
            units=table.choice("units", GPR_UNITS, "mV"),
            scale=parse_scale(table.raw("scale", 1.0), table),
            bound_mv=table.positive("bound_mv", "float", 50.0),
            full_scale=table.positive("full_scale", "int"),
            stack=table.positive("stack", "int", 1),
            interleaved=table.take("interleaved", "bool", False),
            centre_frequency_mhz=table.positive("centre_frequency_mhz", "float"),
        )
        if sensor.interleaved and (sensor.samples is None or sensor.trigger_period_s is None):
            raise table.fail(
                "interleaved traces need samples and trigger_period_s: neither can be told from the data "
                "when a message may carry several traces"
            )
        if sensor.units == "counts" and not table.has("scale"):
            raise table.fail('counts need a scale to mV (mV per count: a number or a ratio like "50 / 32767")')
        if sensor.full_scale is not None and sensor.units != "counts":
            raise table.fail('full_scale is a number of counts: give it with units = "counts"')
        if sensor.stack > 255:
            raise table.fail(f"stack must be at most 255, not {sensor.stack}")
        return sensor

    def to_dict(self) -> dict[str, Any]:
        return {k: v for k, v in asdict(self).items() if v is not None}

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], where: str = "GPR description") -> GPRSensor:
        """The sensor ``to_dict`` gave (a file's record of it); ``ConfigError`` for anything else."""
        table = Table(values, where)
        sensor = cls.from_table(table)
        table.done()
        return sensor

    def overriding(self, bound_mv: float | None, stack: int | None) -> tuple[float | None, int | None]:
        """The overrides that change something: one equal to the description's value is None, so
        a conversion asked for the description's own stack records (and compares) as one not asked."""
        return (None if bound_mv == self.bound_mv else bound_mv, None if stack == self.stack else stack)

    def with_overrides(self, bound_mv: float | None, stack: int | None) -> GPRSensor:
        """The description with a user's command-line choices in place of its own."""
        changes: dict[str, Any] = {}
        if bound_mv is not None:
            changes["bound_mv"] = bound_mv
        if stack is not None:
            changes["stack"] = stack
        return replace(self, **changes) if changes else self

    @property
    def time_window_ns(self) -> float | None:
        return None if self.samples is None else self.samples * self.sample_interval_ns


@dataclass(frozen=True)
class WheelSensor:
    """Wheel encoders: joints per side (angles or ticks), or one signed distance."""

    units: str = "radians"
    left: tuple[str, ...] = ()
    right: tuple[str, ...] = ()
    """Joint names of each side (any number; their mean is the side's distance)."""
    field: str = "data"
    """The message field of a distance topic (``units = "metres"``)."""

    @classmethod
    def from_table(cls, table: Table) -> WheelSensor:
        units = table.choice("units", WHEEL_UNITS, "radians")
        left, right = table.take("left", "names", ()), table.take("right", "names", ())
        field = table.take("field", "str", "data")
        if units == "metres":
            if left or right:
                raise table.fail('a distance (units = "metres") has no joints: remove left and right')
        elif not left or not right:
            raise table.fail(
                f'units = "{units}" needs the joints of each side: left = ["..."] and right = ["..."] '
                '(or units = "metres" for a signed distance topic)'
            )
        elif set(left) & set(right):
            raise table.fail(f"joint(s) {', '.join(sorted(set(left) & set(right)))} on both sides")
        return cls(units, left, right, field)

    @property
    def joints(self) -> tuple[str, ...]:
        """Every joint, left side first: the columns of ``wheels/position``."""
        return (*self.left, *self.right)

    @property
    def columns(self) -> tuple[str, ...]:
        return self.joints if self.units != "metres" else ("distance",)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"units": self.units}
        if self.units == "metres":
            out["field"] = self.field
        else:
            out.update(left=list(self.left), right=list(self.right))
        return out
