"""Topic roles: which topic of a bag carries the GPR, the IMU, the wheels, the odometry.

The mapping lives in a small TOML file; the MarsLGPR default ships in
``manifests/topics/marslgpr.toml``. Code asks for a role (``topics.role("gpr").topic``), never
for a topic by name.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ConfigError
from .resources import manifests_dir

REQUIRED_ROLES = ("gpr", "imu", "wheels", "odom")
WHEEL_JOINTS = ("front_left", "rear_left", "front_right", "rear_right")
TOPICS_FORMAT_VERSION = 1


@dataclass(frozen=True)
class TopicRole:
    """One role of a bag: its topic, its message type, and role-specific settings."""

    name: str
    topic: str
    msgtype: str
    optional: bool = False
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TopicMap:
    """All roles of one dataset's bags, and where its reference poses are."""

    name: str
    roles: Mapping[str, TopicRole]
    reference_file: str
    source: Path
    reference_topic: str | None = None
    """A ``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped`` topic to take the poses from instead."""

    def role(self, name: str) -> TopicRole:
        try:
            return self.roles[name]
        except KeyError:
            raise ConfigError(
                f"{self.source}: no topic role {name!r}; it defines {', '.join(sorted(self.roles))}"
            ) from None

    def wheel_joints(self) -> dict[str, str]:
        """Joint name of each wheel (keys from ``WHEEL_JOINTS``)."""
        joints = self.role("wheels").options.get("joints", {})
        return {wheel: joints[wheel] for wheel in WHEEL_JOINTS}

    def reference_path(self, sequence: str) -> str:
        return self.reference_file.format(sequence=sequence)

    def to_dict(self) -> dict[str, Any]:
        """Everything that shapes a conversion (recorded in each output, compared on re-runs)."""
        return {
            "name": self.name,
            "roles": {
                name: {"topic": r.topic, "msgtype": r.msgtype, "optional": r.optional, **dict(r.options)}
                for name, r in sorted(self.roles.items())
            },
            "reference": {"file": self.reference_file, "topic": self.reference_topic},
        }


def default_topics_path() -> Path:
    return manifests_dir() / "topics" / "marslgpr.toml"


def load_topics(path: str | Path | None = None) -> TopicMap:
    """Read and check a topic-role file; ``None`` reads the shipped MarsLGPR default."""
    source = Path(path) if path is not None else default_topics_path()
    try:
        raw = tomllib.loads(source.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{source}: topic file not found") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"{source}: not a readable TOML topic file ({exc})") from None

    def fail(what: str) -> ConfigError:
        return ConfigError(f"{source}: {what}; see manifests/topics/marslgpr.toml for the layout")

    if raw.get("format_version") != TOPICS_FORMAT_VERSION:
        raise fail(f"format_version must be {TOPICS_FORMAT_VERSION}, got {raw.get('format_version')!r}")
    roles_raw = raw.get("roles")
    if not isinstance(roles_raw, dict):
        raise fail("no [roles] table")
    roles: dict[str, TopicRole] = {}
    for name, spec in roles_raw.items():
        if not isinstance(spec, dict) or not isinstance(spec.get("topic"), str):
            raise fail(f"role {name!r} needs a 'topic' string")
        if not isinstance(spec.get("msgtype"), str) or "/msg/" not in spec["msgtype"]:
            raise fail(f"role {name!r} needs a 'msgtype' like 'pkg/msg/Type'")
        options = {k: v for k, v in spec.items() if k not in {"topic", "msgtype", "optional"}}
        roles[name] = TopicRole(name, spec["topic"], spec["msgtype"], bool(spec.get("optional", False)), options)
    missing = [r for r in REQUIRED_ROLES if r not in roles]
    if missing:
        raise fail(f"missing role(s) {', '.join(missing)}")
    joints = roles["wheels"].options.get("joints")
    if not isinstance(joints, dict) or any(not isinstance(joints.get(w), str) for w in WHEEL_JOINTS):
        raise fail(f"role 'wheels' needs joints = {{{', '.join(w + ' = ...' for w in WHEEL_JOINTS)}}}")
    reference = raw.get("reference", {})
    topic = reference.get("topic")
    if topic is not None and not isinstance(topic, str):
        raise fail("[reference] topic must be a string")
    file = reference.get("file", "{sequence}_poses.txt")
    if not isinstance(file, str) or "{sequence}" not in file:
        raise fail("[reference] file must look like '...{sequence}...'")
    return TopicMap(
        name=str(raw.get("name", source.stem)),
        roles=roles,
        reference_file=file,
        source=source,
        reference_topic=topic,
    )
