"""A dataset's rig: which topic carries each role (GPR, IMU, wheels, odometry) and what its
sensors record (``sensors``).

The description lives in a small TOML file; the MarsLGPR default ships in
``manifests/topics/marslgpr.toml``, the CMU-GPR one in ``manifests/topics/cmu-gpr.toml``. Code
asks for a role (``topics.role("gpr").topic``) or a sensor (``topics.gpr.samples``), never for a
topic by name. Only the GPR role is required; IMU, wheels and odometry are converted when the
file names them and the log has them. Every key is checked: an unknown one, or a value of the
wrong type, is a ``ConfigError`` naming the key and the file. Files of format version 1 (the
0.1.0 layout: four Husky wheel joints, the NOGGIN's constants implied) are still read.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .resources import manifests_dir
from .sensors import GPRSensor, Table, WheelSensor

TOPICS_FORMAT_VERSION = 2
LOG_FORMATS = ("ros", "cmu-gpr")
"""What a description is for: ROS bags (roles are topics) or CMU-GPR CSV folders (fixed files)."""
ROLES = ("gpr", "imu", "wheels", "odom", "camera_rgb", "camera_depth")
STREAM_ROLES = ("gpr", "imu", "wheels", "odom")
"""The roles the converter reads; the cameras are only written by ``synth``."""

NOGGIN_V1 = {"samples": 200, "sample_interval_ns": 0.1, "trigger_period_s": 0.2, "stack": 3, "bound_mv": 50.0}
"""What a version-1 description implied: the NOGGIN 500 as the MarsLGPR rig records it."""
HUSKY_V1_JOINTS = ("front_left", "rear_left", "front_right", "rear_right")
V1_KEYS = {"": ("topic", "msgtype", "optional"), "wheels": ("topic", "msgtype", "optional", "joints", "units")}
"""The keys of a version-1 role that 0.1.0 read; it ignored any other."""
"""The wheel keys of a version-1 ``joints`` table, left side first."""


@dataclass(frozen=True)
class TopicRole:
    """One role of a log: its topic and message type (None for a CSV log), and whether a log
    without it is expected (no warning)."""

    name: str
    topic: str | None
    msgtype: str | None
    optional: bool = False


@dataclass(frozen=True)
class TopicMap:
    """All roles of one dataset's logs, its sensors, and where its reference poses are."""

    name: str
    roles: Mapping[str, TopicRole]
    gpr: GPRSensor
    wheels: WheelSensor | None
    reference_file: str | None
    source: Path
    """The file the description was read from."""
    reference_topic: str | None = None
    """A ``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped`` topic to take the poses from instead."""
    log_format: str = "ros"

    def role(self, name: str) -> TopicRole:
        try:
            return self.roles[name]
        except KeyError:
            raise ConfigError(f"{self.source}: no role {name!r}; it defines {', '.join(sorted(self.roles))}") from None

    def reference_path(self, sequence: str) -> str:
        if self.reference_file is None:
            raise ConfigError(f"{self.source}: no [reference] file")
        return self.reference_file.format(sequence=sequence)

    def to_dict(self) -> dict[str, Any]:
        """Everything that shapes a conversion (recorded in each output, compared on re-runs), in
        the layout of the TOML file: ``parse_topics`` reads it back."""
        roles: dict[str, dict[str, Any]] = {}
        for name, r in sorted(self.roles.items()):
            entry: dict[str, Any] = {} if r.topic is None else {"topic": r.topic, "msgtype": r.msgtype}
            if r.optional:
                entry["optional"] = True
            if name == "gpr":
                entry.update(self.gpr.to_dict())
            if name == "wheels" and self.wheels is not None:
                entry.update(self.wheels.to_dict())
            roles[name] = entry
        reference = {k: v for k, v in (("file", self.reference_file), ("topic", self.reference_topic)) if v}
        out = {"format_version": TOPICS_FORMAT_VERSION, "name": self.name, "log_format": self.log_format}
        return {**out, "roles": roles, "reference": reference}


def default_topics_path(log_format: str = "ros") -> Path:
    """The shipped description: MarsLGPR's for bags, CMU-GPR's for its CSV folders."""
    return manifests_dir() / "topics" / ("cmu-gpr.toml" if log_format == "cmu-gpr" else "marslgpr.toml")


def load_topics(path: str | Path | None = None) -> TopicMap:
    """Read and check a topics file; ``None`` reads the shipped MarsLGPR default."""
    source = Path(path) if path is not None else default_topics_path()
    try:
        raw = tomllib.loads(source.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{source}: topic file not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{source}: not a readable TOML topic file ({exc})") from None
    return parse_topics(raw, source)


def parse_topics(raw: Mapping[str, Any], source: Path, platform: Mapping[str, Any] | None = None) -> TopicMap:
    """The description a topics file's table (or a sequence file's ``topics`` attribute) holds.

    A version-1 table is read as version 2 (``upgrade_v1``); ``platform`` is the version-1
    platform record its GPR constants came from, if any.
    """
    where = f"{source}"
    version = raw.get("format_version") if isinstance(raw, Mapping) else None
    if version == 1:
        raw = upgrade_v1(raw, platform)
    elif version != TOPICS_FORMAT_VERSION:
        raise ConfigError(
            f"{where}: format_version must be {TOPICS_FORMAT_VERSION} (or 1), got {version!r}; "
            "see manifests/topics/marslgpr.toml for the layout"
        )
    top = Table(raw, where)
    top.take("format_version", "int")
    name = top.take("name", "str", source.stem)
    log_format = top.choice("log_format", LOG_FORMATS, "ros")
    roles_raw = top.raw("roles")
    reference = Table(top.raw("reference", {}), f"{where} [reference]")
    top.done()
    if not isinstance(roles_raw, Mapping):
        roles_raw = {}
    unknown = [r for r in roles_raw if r not in ROLES]
    if unknown:
        raise top.fail(f"unknown role {unknown[0]!r}; the roles are {', '.join(ROLES)}")
    if "gpr" not in roles_raw:
        raise top.fail("needs a [roles.gpr] table (the GPR role is required); see manifests/topics/marslgpr.toml")
    roles: dict[str, TopicRole] = {}
    gpr: GPRSensor | None = None
    wheels: WheelSensor | None = None
    for role_name, spec in roles_raw.items():
        table = Table(spec, f"{where} [roles.{role_name}]")
        roles[role_name] = _role(role_name, table, log_format)
        if role_name == "gpr":
            gpr = GPRSensor.from_table(table)
        elif role_name == "wheels":
            wheels = WheelSensor.from_table(table)
        table.done()
    topic = reference.take("topic", "str")
    file = reference.take("file", "str", None if log_format == "cmu-gpr" else "{sequence}_poses.txt")
    reference.done()
    if log_format == "cmu-gpr":
        _check_cmu_gpr(top, roles, gpr, wheels, topic or file)
    if file is not None and "{sequence}" not in file:
        raise reference.fail(f"file must look like '...{{sequence}}...', not {file!r}")
    assert gpr is not None
    return TopicMap(name, roles, gpr, wheels, file, source, topic, log_format)


def _check_cmu_gpr(
    top: Table, roles: Mapping[str, TopicRole], gpr: GPRSensor | None, wheels: WheelSensor | None, reference: Any
) -> None:
    """What a CMU-GPR log can hold: its files fix the streams and their layout."""
    if reference:
        raise top.fail("a CMU-GPR log's reference is its total-station file: remove the [reference] table")
    extra = [r for r in roles if r not in ("gpr", "imu", "wheels")]
    if extra:
        raise top.fail(f"a CMU-GPR log has no {', '.join(extra)} stream: remove [roles.{extra[0]}]")
    if gpr is not None and gpr.interleaved:
        raise top.fail("[roles.gpr]: a CMU-GPR log holds one trace a row: interleaved must be false")
    if wheels is not None and wheels.units != "metres":
        raise top.fail('[roles.wheels]: a CMU-GPR log\'s wheel file is one signed distance: units must be "metres"')


def _role(name: str, table: Table, log_format: str) -> TopicRole:
    optional = table.take("optional", "bool", False)
    if log_format == "cmu-gpr":
        if table.has("topic") or table.has("msgtype"):
            raise table.fail("a CMU-GPR log has files, not topics: remove topic and msgtype")
        return TopicRole(name, None, None, optional)
    topic, msgtype = table.take("topic", "str"), table.take("msgtype", "str")
    if topic is None:
        raise table.fail("needs a topic")
    if msgtype is None or msgtype.count("/msg/") != 1 or msgtype.startswith("/") or msgtype.endswith("/"):
        raise table.fail(f"needs a msgtype like 'pkg/msg/Type', not {msgtype!r}")
    return TopicRole(name, topic, msgtype, optional)


def upgrade_v1(raw: Mapping[str, Any], platform: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A version-1 description (a 0.1.0 topics file, or the ``topics`` attribute of a version-1
    sequence file) as version 2: the four ``joints`` become the two sides, and the GPR gets the
    NOGGIN constants version 1 implied (those of ``platform``, the file's record, when given)."""
    platform = platform or {}
    roles: dict[str, Any] = {}
    for name, spec in dict(raw.get("roles") or {}).items():
        if name not in ROLES:
            continue  # 0.1.0 accepted any role and ignored the ones it did not know
        spec = dict(spec) if isinstance(spec, Mapping) else spec
        if isinstance(spec, dict):
            spec = {k: v for k, v in spec.items() if k in V1_KEYS.get(name, V1_KEYS[""])}
            if not spec.get("optional", False):
                spec.pop("optional", None)
            if name == "wheels" and isinstance(spec.get("joints"), Mapping):
                joints = spec.pop("joints")
                spec["left"] = [joints.get(w) for w in HUSKY_V1_JOINTS[:2]]
                spec["right"] = [joints.get(w) for w in HUSKY_V1_JOINTS[2:]]
            if name == "gpr":
                spec.update(
                    samples=platform.get("gpr_samples", NOGGIN_V1["samples"]),
                    sample_interval_ns=platform.get("gpr_sample_interval_ns", NOGGIN_V1["sample_interval_ns"]),
                    trigger_period_s=1.0 / platform["gpr_rate_hz"]
                    if platform.get("gpr_rate_hz")
                    else NOGGIN_V1["trigger_period_s"],
                    stack=platform.get("gpr_stack", NOGGIN_V1["stack"]),
                    bound_mv=NOGGIN_V1["bound_mv"],
                    interleaved=True,
                )
                if platform.get("gpr_centre_frequency_mhz"):
                    spec["centre_frequency_mhz"] = platform["gpr_centre_frequency_mhz"]
        roles[name] = spec
    reference = {k: v for k, v in dict(raw.get("reference") or {}).items() if v is not None}
    out = {k: v for k, v in raw.items() if k not in ("roles", "reference", "format_version")}
    return {**out, "format_version": TOPICS_FORMAT_VERSION, "roles": roles, "reference": reference}
