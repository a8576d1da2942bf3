"""``EKFConfig``: every number of the EKF baseline, and the TOML file it is read from.

The packaged ``default.toml`` holds the defaults (docs/ekf.md says where each comes from);
``EKFConfig.default()`` reads it, ``EKFConfig.load(path)`` reads a user's own file of the same
layout: tables ``[filter]``, ``[wheels]``, ``[imu]`` and ``[gpr]``, each key optional. In Python
the fields are flat: the key ``rate_hz`` of ``[imu]`` is the field ``imu_rate_hz`` (``[filter]``'s
keys keep their names). TOML has no null: ``inf`` switches a rate (no averaging) or the gate off,
which the config holds as None.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, fields
from importlib import resources
from pathlib import Path
from typing import Any

from ...errors import ConfigError, ParameterError
from ...sensors import is_number

STATE: tuple[str, ...] = ("x", "y", "yaw", "vx", "vy", "yaw_rate", "ax", "ay")
"""The filter's state, in order: map-frame position and yaw, body-frame velocities and accelerations."""
WHEEL_FIELDS: tuple[str, ...] = ("vx", "vy", "yaw_rate")
"""What the wheel odometry can fuse."""
IMU_FIELDS: tuple[str, ...] = ("yaw", "yaw_rate", "ax", "ay")
"""What the IMU can fuse."""
INITIAL_POSES: tuple[str, ...] = ("reference", "zero")
SECTIONS: tuple[str, ...] = ("filter", "wheels", "imu", "gpr")
"""The tables of a config file; a field ``<section>_<key>`` is the key of its table (``filter``: the key itself)."""
DEFAULT_FILE = "default.toml"


@dataclass(frozen=True)
class EKFConfig:
    """The EKF baseline's settings; the defaults are the packaged ``default.toml``'s.

    Sequences (``process_noise``, the ``fuse`` lists) may be given as lists; they are held as
    tuples. A bad value raises ``ParameterError`` naming the field.
    """

    # [filter]
    process_noise: tuple[float, ...] = (0.05, 0.05, 0.06, 0.025, 0.025, 0.02, 0.01, 0.01)
    """Diagonal of the process noise Q over ``STATE``, per second: a prediction over dt adds Q dt."""
    initial_covariance: tuple[float, ...] = (1e-9,) * 8
    """Diagonal of the initial estimate covariance over ``STATE``."""
    mahalanobis_threshold: float | None = None
    """Reject a measurement whose innovation's Mahalanobis distance exceeds this (standard
    deviations); None (``inf`` in a file): no gate."""
    initial_pose: str = "reference"
    """``"reference"``: the reference's first pose at a GPR stamp, zeros without one; ``"zero"``."""
    # [wheels]
    wheels_fuse: tuple[str, ...] = WHEEL_FIELDS
    wheels_rate_hz: float | None = 10.0
    """Samples averaged into bins of 1 / rate seconds; None: every sample."""
    wheels_velocity_variance: float = 1e-3
    wheels_lateral_variance: float = 1e-3
    wheels_yaw_rate_variance: float = 0.03
    # [imu]
    imu_fuse: tuple[str, ...] = ("yaw", "yaw_rate")
    imu_rate_hz: float | None = 10.0
    """Samples averaged into bins of 1 / rate seconds; None: every sample."""
    imu_relative: bool = True
    """The IMU's yaw is taken relative to its own at the start and added to the initial yaw."""
    imu_yaw_variance: float = 3e-4
    imu_yaw_rate_variance: float = 2.5e-5
    imu_acceleration_variance: float = 0.04
    # [gpr]
    gpr_step_variance: float = 1e-4
    """m² per step between consecutive GPR traces, along and across the track."""
    gpr_turn_yaw_rate: float = 0.15
    """rad/s: above it (or with the wheel sides turning opposite ways) the rover is turning."""
    gpr_turn_factor: float = 100.0
    """The step variance is multiplied by this while the rover turns."""
    gpr_use_predicted_variance: bool = False
    """Take each step's variance from the predictions' own (a heteroscedastic model's)."""

    def __post_init__(self) -> None:
        for name in ("process_noise", "initial_covariance"):
            value = getattr(self, name)
            if isinstance(value, str | bytes | Mapping) or not hasattr(value, "__len__"):
                raise ParameterError(name, f"must be {len(STATE)} numbers ({', '.join(STATE)}), not {value!r}")
            if len(value) != len(STATE) or not all(is_number(v) and math.isfinite(v) and v >= 0 for v in value):
                raise ParameterError(
                    name, f"must be {len(STATE)} finite numbers, 0 or more ({', '.join(STATE)}), not {list(value)!r}"
                )
            object.__setattr__(self, name, tuple(float(v) for v in value))
        for name, allowed in (("wheels_fuse", WHEEL_FIELDS), ("imu_fuse", IMU_FIELDS)):
            value = getattr(self, name)
            if isinstance(value, str) or not hasattr(value, "__iter__"):
                raise ParameterError(name, f"must be a list of names among {', '.join(allowed)}, not {value!r}")
            value = tuple(value)
            wrong = [v for v in value if v not in allowed]
            if wrong or not value or len(set(value)) != len(value):
                raise ParameterError(
                    name, f"must name each of {', '.join(allowed)} at most once, and one at least, not {list(value)!r}"
                )
            object.__setattr__(self, name, tuple(v for v in allowed if v in value))
        for name in ("mahalanobis_threshold", "wheels_rate_hz", "imu_rate_hz"):
            value = getattr(self, name)
            if value is None:
                continue
            if not is_number(value) or not value > 0:
                raise ParameterError(name, f"must be a positive number, or None (inf) for none, not {value!r}")
            object.__setattr__(self, name, None if math.isinf(value) else float(value))
        for name in (
            "wheels_velocity_variance",
            "wheels_lateral_variance",
            "wheels_yaw_rate_variance",
            "imu_yaw_variance",
            "imu_yaw_rate_variance",
            "imu_acceleration_variance",
            "gpr_step_variance",
        ):
            value = getattr(self, name)
            if not is_number(value) or not math.isfinite(value) or not value > 0:
                raise ParameterError(name, f"must be a positive finite variance, not {value!r}")
            object.__setattr__(self, name, float(value))
        if not is_number(self.gpr_turn_yaw_rate) or not self.gpr_turn_yaw_rate > 0:
            raise ParameterError(
                "gpr_turn_yaw_rate", f"must be a positive rate (rad/s), not {self.gpr_turn_yaw_rate!r}"
            )
        if not is_number(self.gpr_turn_factor) or not math.isfinite(self.gpr_turn_factor) or self.gpr_turn_factor < 1:
            raise ParameterError("gpr_turn_factor", f"must be a finite number, 1 or more, not {self.gpr_turn_factor!r}")
        object.__setattr__(self, "gpr_turn_yaw_rate", float(self.gpr_turn_yaw_rate))
        object.__setattr__(self, "gpr_turn_factor", float(self.gpr_turn_factor))
        for name in ("imu_relative", "gpr_use_predicted_variance"):
            if not isinstance(getattr(self, name), bool):
                raise ParameterError(name, f"must be True or False, not {getattr(self, name)!r}")
        if self.initial_pose not in INITIAL_POSES:
            raise ParameterError(
                "initial_pose", f"must be one of {', '.join(INITIAL_POSES)}, not {self.initial_pose!r}"
            )

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The config as the tables of its file (lists for sequences, None for ``inf``);
        ``from_dict`` reads it back."""
        out: dict[str, dict[str, Any]] = {section: {} for section in SECTIONS}
        for f in fields(self):
            section, key = _section_key(f.name)
            value = getattr(self, f.name)
            out[section][key] = list(value) if isinstance(value, tuple) else value
        return out

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> EKFConfig:
        """The config that ``values`` describes: tables named as ``SECTIONS``, keys as in
        ``default.toml``; missing keys take the defaults. An unknown table or key, or a bad value,
        raises ``ParameterError`` naming it (``imu.rate_hz``)."""
        if not isinstance(values, Mapping):
            raise ParameterError("values", f"must be a table of the EKF config's tables, not {values!r}")
        known: dict[str, dict[str, str]] = {section: {} for section in SECTIONS}
        for f in fields(cls):
            section, key = _section_key(f.name)
            known[section][key] = f.name
        given: dict[str, Any] = {}
        for section, table in values.items():
            if section not in known:
                raise ParameterError(str(section), f"is not a table of the EKF config; known: {', '.join(SECTIONS)}")
            if not isinstance(table, Mapping):
                raise ParameterError(str(section), f"must be a table of keys and values, not {table!r}")
            for key, value in table.items():
                if key not in known[section]:
                    raise ParameterError(
                        f"{section}.{key}",
                        f"is not a key of the EKF config's [{section}] table; known: {', '.join(known[section])}",
                    )
                given[known[section][key]] = value
        try:
            return cls(**given)
        except ParameterError as exc:
            section, key = _section_key(exc.parameter)
            raise ParameterError(f"{section}.{key}", exc.problem) from None

    @classmethod
    def default(cls) -> EKFConfig:
        """The packaged defaults (``marslgpr_data/baselines/ekf/default.toml``)."""
        text = resources.files(__package__).joinpath(DEFAULT_FILE).read_text(encoding="utf-8")
        return cls.from_dict(tomllib.loads(text))

    @classmethod
    def load(cls, path: str | Path) -> EKFConfig:
        """A user's config file (TOML, the layout of ``default.toml``; missing keys take the
        defaults). ``ConfigError`` if it cannot be read or is not TOML; ``ParameterError`` naming
        the key and the file for an unknown key or a bad value."""
        path = Path(path)
        try:
            values = tomllib.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{path}: cannot read the EKF config ({getattr(exc, 'strerror', None) or exc})") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not a TOML file ({exc})") from None
        try:
            return cls.from_dict(values)
        except ParameterError as exc:
            raise ParameterError(exc.parameter, f"{exc.problem} (in {path})") from None


def _section_key(name: str) -> tuple[str, str]:
    """A field's table and key: ``imu_rate_hz`` -> (``imu``, ``rate_hz``)."""
    head, _, rest = name.partition("_")
    return (head, rest) if head in SECTIONS[1:] and rest else ("filter", name)
