"""The ROS bag source: one pass over a sequence's bag (ROS1, ROS2 MCAP or SQLite), every message
of the wanted topics into its role's rows, and its reference pose file (TUM) if it has one."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import interrupt
from ..bags.reader import BagReader, TopicInfo
from ..errors import ConfigError, DataError
from ..topics import STREAM_ROLES, TopicMap
from .poses import read_tum
from .raw import IMU_COLUMNS, ODOM_COLUMNS, POSE_COLUMNS, Progress, RawStreams, Rows
from .timeline import header_seconds


@dataclass(frozen=True)
class RosSource:
    """A sequence's bag (split files in part order, or one ROS2 bag directory) and pose file."""

    format: str
    paths: tuple[Path, ...]
    pose_file: Path | None = None
    sequence: str = ""

    def files(self) -> list[Path]:
        out: list[Path] = []
        for path in self.paths:
            out.extend([path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file()))
        if self.pose_file is not None:
            out.append(self.pose_file)
        return out

    def describe(self) -> str:
        bag = f"the {self.format} bag {', '.join(str(p) for p in self.paths)}"
        return bag + (f" and the poses {self.pose_file}" if self.pose_file is not None else "")

    def read(self, topics: TopicMap, allow_partial: bool, progress: Progress | None) -> RawStreams:
        with BagReader(list(self.paths)) as reader:
            raw = _read_bag(reader, topics, allow_partial, progress)
        if raw.reference is None:
            raw.reference = self._pose_file_rows(topics, raw.source)
            raw.reference_source = str(self.pose_file)
        else:
            raw.reference_source = f"{raw.source} topic {topics.reference_topic}"
        return raw

    def _pose_file_rows(self, topics: TopicMap, source: str) -> Rows:
        if self.pose_file is None:
            raise DataError(
                f"{source}: no reference pose file {topics.reference_path(self.sequence)} found beside the bag; "
                "put it there or name a reference topic in a topics file (topics=, --topics)"
            )
        return read_tum(self.pose_file)


def _roles_by_topic(reader: BagReader, topics: TopicMap) -> tuple[dict[str, list[str]], list[str]]:
    """The roles each wanted topic of the bag serves, and a warning for each role the bag lacks.

    The GPR topic is required; a declared role whose topic is absent is converted without it
    (the file then has no such group). A topic whose message type is not the declared one is a
    ``ConfigError`` naming both: it would decode into the wrong fields.
    """
    available = reader.topics
    by_topic: dict[str, list[str]] = {}
    missing: list[str] = []
    have = ", ".join(sorted(available)) or "none"
    for name in STREAM_ROLES:
        if name not in topics.roles:
            continue
        role = topics.role(name)
        assert role.topic is not None
        if role.topic not in available:
            if name == "gpr":
                raise DataError(
                    f"{reader.name}: no topic {role.topic} for role 'gpr'; the bag has {have}. "
                    "Give a topics file (topics=, --topics) that maps the roles to this bag's topics"
                )
            if not role.optional:
                missing.append(f"no topic {role.topic} for role '{name}' (the file has no {name} data)")
            continue
        _check_msgtype(reader.name, name, role.msgtype, available[role.topic], topics)
        by_topic.setdefault(role.topic, []).append(name)
    if topics.reference_topic is not None:
        if topics.reference_topic not in available:
            raise DataError(f"{reader.name}: no reference pose topic {topics.reference_topic}; the bag has {have}")
        by_topic.setdefault(topics.reference_topic, []).append("reference")
    return by_topic, missing


def _check_msgtype(bag: str, role: str, declared: str | None, info: TopicInfo, topics: TopicMap) -> None:
    if declared is not None and info.msgtype != declared:
        raise ConfigError(
            f"{bag}: role '{role}' is declared as {declared} in {topics.source}, but the bag's topic carries "
            f"{info.msgtype}; fix msgtype in [roles.{role}] (or map the role to another topic)"
        )


def _check_counts(
    source: str, declared: dict[str, int], read: dict[str, int], roles: dict[str, list[str]], allow_partial: bool
) -> list[str]:
    """Compare what was read with what the container declares (index, summary or metadata.yaml).

    A damaged chunk or a truncated file can make a reader stop early or skip records without
    an error; a count that does not match is then the only sign of lost messages.
    """
    lost = [
        f"{'/'.join(roles[topic])} ({topic}): read {read.get(topic, 0)} of the {count} messages the bag declares"
        for topic, count in declared.items()
        if read.get(topic, 0) != count
    ]
    if lost and not allow_partial:
        raise DataError(
            f"{source}: {'; '.join(lost)}; the bag is damaged: download it again, "
            "or convert with allow_partial (--allow-partial) to keep what can be read (recorded as a warning)"
        )
    return lost


class _Extract:
    """Rows of each role from deserialized messages (their layout is the message type's)."""

    def __init__(self, topics: TopicMap, source: str) -> None:
        self.topics, self.source = topics, source
        self.stamps: dict[str, list[float]] = {"gpr": [], "imu": [], "wheels": [], "odom": [], "reference": []}
        self.values: dict[str, list[Any]] = {k: [] for k in self.stamps}
        self._joint_index: tuple[list[str], list[int]] | None = None

    def add(self, role: str, log_ns: int, msg: Any) -> None:
        try:
            value = getattr(self, role)(msg)
        except (AttributeError, TypeError) as exc:  # a message type without the role's fields
            what = f"[roles.{role}] of {self.topics.source}" if role != "reference" else f"{self.topics.source}"
            raise ConfigError(
                f"{self.source}: a {role} message ({getattr(msg, '__msgtype__', type(msg).__name__)}) cannot be "
                f"read as {role} data ({exc}); check the topic, msgtype and field of {what}"
            ) from None
        header = getattr(msg, "header", None)
        self.stamps[role].append(header_seconds(msg) if header is not None else log_ns * 1e-9)
        self.values[role].append(value)

    def gpr(self, msg: Any) -> np.ndarray:
        name = self.topics.gpr.field
        try:
            # A copy: the deserialized array is a view that would keep the read buffer alive.
            samples = np.array(getattr(msg, name))
            if samples.ndim != 1 or samples.dtype.kind not in "iuf":
                raise ConfigError(
                    f"{self.source}: field {name!r} of a GPR message is not an array of numbers; "
                    f"set field in [roles.gpr] of {self.topics.source} to the one holding the samples"
                )
            return samples
        except AttributeError:
            names = getattr(msg, "__dataclass_fields__", {})
            fields = ", ".join(f for f in names if not f.startswith("__") and f != "header")
            raise ConfigError(
                f"{self.source}: a GPR message has no field {name!r} (it has {fields}); "
                f"set field in [roles.gpr] of {self.topics.source}"
            ) from None

    @staticmethod
    def imu(msg: Any) -> tuple[float, ...]:
        q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        return (q.x, q.y, q.z, q.w, w.x, w.y, w.z, a.x, a.y, a.z)

    @staticmethod
    def odom(msg: Any) -> tuple[float, ...]:
        pose, twist = msg.pose.pose, msg.twist.twist
        p, q = pose.position, pose.orientation
        return (p.x, p.y, p.z, q.x, q.y, q.z, q.w, twist.linear.x, twist.angular.z)

    @staticmethod
    def reference(msg: Any) -> tuple[float, ...]:
        pose = msg.pose
        pose = getattr(pose, "pose", pose)  # Odometry: PoseWithCovariance; PoseStamped: Pose
        p, q = pose.position, pose.orientation
        return (p.x, p.y, p.z, q.x, q.y, q.z, q.w)

    def wheels(self, msg: Any) -> list[float]:
        sensor = self.topics.wheels
        assert sensor is not None
        if sensor.units == "metres":
            return [float(getattr(msg, sensor.field))]
        names = list(msg.name)
        if self._joint_index is None or self._joint_index[0] != names:
            missing = [j for j in sensor.joints if j not in names]
            if missing:
                raise DataError(
                    f"{self.source}: wheel joints {missing} not in a joint_states message (it has {names}); "
                    "set left and right in [roles.wheels] of your topics file (topics=, --topics)"
                )
            self._joint_index = (names, [names.index(j) for j in sensor.joints])
        position = msg.position
        if len(position) != len(names):
            raise DataError(
                f"{self.source}: a joint_states message names {len(names)} joints but has {len(position)} positions"
            )
        return [float(position[i]) for i in self._joint_index[1]]

    def rows(self, role: str, width: int) -> Rows:
        return Rows.of(self.stamps[role], self.values[role], width)


def _read_bag(reader: BagReader, topics: TopicMap, allow_partial: bool, progress: Progress | None) -> RawStreams:
    """One pass over the bag: every message of the wanted topics into its role's rows."""
    available = reader.topics
    by_topic, missing = _roles_by_topic(reader, topics)
    declared = {t: available[t].count for t in by_topic}
    total = sum(declared.values())
    extract = _Extract(topics, reader.name)
    read: dict[str, int] = dict.fromkeys(by_topic, 0)
    done = 0
    for topic, log_ns, msg in reader.messages(list(by_topic)):
        read[topic] += 1
        for role in by_topic[topic]:
            extract.add(role, log_ns, msg)
        done += 1
        if done % 5000 == 0:
            interrupt.checkpoint()
            if progress is not None:
                progress(done, total)
    if progress is not None:
        progress(done, total)
    lost = _check_counts(reader.name, declared, read, by_topic, allow_partial)
    present = {role for roles in by_topic.values() for role in roles}
    wheels = topics.wheels
    return RawStreams(
        source=reader.name,
        gpr_stamps=np.array(extract.stamps["gpr"], dtype=np.float64),
        gpr_payloads=extract.values["gpr"],
        imu=extract.rows("imu", len(IMU_COLUMNS)) if "imu" in present else None,
        wheels=extract.rows("wheels", len(wheels.columns)) if "wheels" in present and wheels else None,
        odom=extract.rows("odom", len(ODOM_COLUMNS)) if "odom" in present else None,
        reference=extract.rows("reference", len(POSE_COLUMNS)) if "reference" in present else None,
        warnings=[*lost, *missing],
    )
