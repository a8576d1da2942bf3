"""Rows of each role (GPR, IMU, wheels, odometry, reference) from a bag's raw messages.

Messages come in batches per topic. A batch's messages of one fixed layout are decoded at once
with numpy (``bags.bulk``); the others, and any type whose fields are not where a role looks
for them, one by one through the typestore, exactly as before there was a bulk path. Both give
the same values in the same order: a batch's rows are put back in the order of its messages.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..bags import bulk
from ..bags.reader import BagReader, RawMessage
from ..errors import ConfigError, DataError
from ..topics import TopicMap
from .raw import IMU_COLUMNS, ODOM_COLUMNS, POSE_COLUMNS, Rows
from .timeline import header_seconds

IMU_FIELDS = tuple(
    f"{group}.{axis}"
    for group, axes in (("orientation", "xyzw"), ("angular_velocity", "xyz"), ("linear_acceleration", "xyz"))
    for axis in axes
)
ODOM_FIELDS = (
    *(f"pose.pose.position.{a}" for a in "xyz"),
    *(f"pose.pose.orientation.{a}" for a in "xyzw"),
    "twist.twist.linear.x",
    "twist.twist.angular.z",
)


class Extract:
    """Rows of each role, gathered batch by batch."""

    def __init__(self, topics: TopicMap, source: str) -> None:
        self.topics, self.source = topics, source
        self.stamps: dict[str, list[np.ndarray]] = {"gpr": [], "imu": [], "wheels": [], "odom": [], "reference": []}
        self.values: dict[str, list[Any]] = {k: [] for k in self.stamps}
        self._joint_index: tuple[list[str], list[int]] | None = None
        self.bulk_messages = 0
        """How many messages the bulk path decoded (the rest went one by one)."""

    def add_batch(self, roles: Sequence[str], messages: Sequence[RawMessage], reader: BagReader) -> None:
        """Rows of ``roles`` from ``messages``, all of one topic, in their order."""
        if not messages:
            return
        first, n = messages[0], len(messages)
        assert reader.typestore is not None
        groups, rest = bulk.groups(reader.typestore, first.msgtype, [m.data for m in messages], first.cdr)
        log_ns = np.fromiter((m.log_ns for m in messages), dtype=np.int64, count=n)
        decoded: dict[int, Any] = {}
        for role in roles:
            stamps = np.empty(n)
            rows: list[Any] | np.ndarray = [None] * n if role == "gpr" else np.empty((n, self._width(role)))
            generic = list(rest)
            for group in groups:
                got = self._bulk(role, group, log_ns[group.indexes])
                if got is not None and not self._agrees(role, got, messages, int(group.indexes[0]), decoded, reader):
                    got = None
                if got is None:
                    generic.extend(int(i) for i in group.indexes)
                    continue
                stamps[group.indexes], values = got
                if isinstance(rows, np.ndarray):
                    rows[group.indexes] = values
                else:
                    for i, row in zip(group.indexes, values, strict=True):
                        rows[i] = row
                self.bulk_messages += len(group.indexes)
            for i in sorted(generic):
                if i not in decoded:  # decoded once however many roles the topic serves
                    decoded[i] = reader.decode(messages[i])
                stamps[i], rows[i] = self._one(role, messages[i].log_ns, decoded[i])
            self.stamps[role].append(stamps)
            if isinstance(rows, np.ndarray):
                self.values[role].append(rows)
            else:
                self.values[role].extend(rows)

    def _agrees(
        self,
        role: str,
        got: tuple[np.ndarray, Sequence[Any]],
        messages: Sequence[RawMessage],
        first: int,
        decoded: dict[int, Any],
        reader: BagReader,
    ) -> bool:
        """Whether a group's first message, decoded by the typestore, gives the stamp and row the
        bulk path gave it: a layout read wrong shows there. ``decoded`` keeps what was decoded."""
        if first not in decoded:
            decoded[first] = reader.decode(messages[first])
        stamp, row = self._one(role, messages[first].log_ns, decoded[first])
        one, many = np.asarray(row), np.asarray(got[1][0])
        return stamp == got[0][0] and np.array_equal(one, many, equal_nan=one.dtype.kind == "f")

    def _width(self, role: str) -> int:
        if role == "wheels":
            assert self.topics.wheels is not None
            return len(self.topics.wheels.columns)
        return {"imu": len(IMU_COLUMNS), "odom": len(ODOM_COLUMNS), "reference": len(POSE_COLUMNS)}[role]

    def rows(self, role: str, width: int) -> Rows:
        """The role's rows, in the order of its messages (not yet sorted by stamp)."""
        stamps = np.concatenate(self.stamps[role]) if self.stamps[role] else np.empty(0)
        values = np.concatenate(self.values[role]) if self.values[role] else np.empty((0, width))
        return Rows.of(stamps, values, width)

    def gpr_stamps(self) -> np.ndarray:
        return np.concatenate(self.stamps["gpr"]) if self.stamps["gpr"] else np.empty(0)

    # --- one message at a time: the generic path ------------------------------------------

    def _one(self, role: str, log_ns: int, msg: Any) -> tuple[float, Any]:
        try:
            value = getattr(self, f"_{role}")(msg)
        except (AttributeError, TypeError) as exc:  # a message type without the role's fields
            what = f"[roles.{role}] of {self.topics.source}" if role != "reference" else f"{self.topics.source}"
            raise ConfigError(
                f"{self.source}: a {role} message ({getattr(msg, '__msgtype__', type(msg).__name__)}) cannot be "
                f"read as {role} data ({exc}); check the topic, msgtype and field of {what}"
            ) from None
        header = getattr(msg, "header", None)
        return (header_seconds(msg) if header is not None else log_ns * 1e-9), value

    def _gpr(self, msg: Any) -> np.ndarray:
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
    def _imu(msg: Any) -> tuple[float, ...]:
        q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        return (q.x, q.y, q.z, q.w, w.x, w.y, w.z, a.x, a.y, a.z)

    @staticmethod
    def _odom(msg: Any) -> tuple[float, ...]:
        pose, twist = msg.pose.pose, msg.twist.twist
        p, q = pose.position, pose.orientation
        return (p.x, p.y, p.z, q.x, q.y, q.z, q.w, twist.linear.x, twist.angular.z)

    @staticmethod
    def _reference(msg: Any) -> tuple[float, ...]:
        pose = msg.pose
        pose = getattr(pose, "pose", pose)  # Odometry: PoseWithCovariance; PoseStamped: Pose
        p, q = pose.position, pose.orientation
        return (p.x, p.y, p.z, q.x, q.y, q.z, q.w)

    def _wheels(self, msg: Any) -> list[float]:
        sensor = self.topics.wheels
        assert sensor is not None
        if sensor.units == "metres":
            return [float(getattr(msg, sensor.field))]
        names = list(msg.name)
        joints = self._joints(names)
        position = msg.position
        if len(position) != len(names):
            raise DataError(
                f"{self.source}: a joint_states message names {len(names)} joints but has {len(position)} positions"
            )
        return [float(position[i]) for i in joints]

    def _joints(self, names: list[str]) -> list[int]:
        """Where the description's wheel joints are among a message's ``names``."""
        sensor = self.topics.wheels
        assert sensor is not None
        if self._joint_index is None or self._joint_index[0] != names:
            missing = [j for j in sensor.joints if j not in names]
            if missing:
                raise DataError(
                    f"{self.source}: wheel joints {missing} not in a joint_states message (it has {names}); "
                    "set left and right in [roles.wheels] of your topics file (topics=, --topics)"
                )
            self._joint_index = (names, [names.index(j) for j in sensor.joints])
        return self._joint_index[1]

    # --- a group of one layout at once: the bulk path ---------------------------------------

    def _bulk(self, role: str, group: bulk.Group, log_ns: np.ndarray) -> tuple[np.ndarray, Sequence[Any]] | None:
        """(stamps, a row per message) of ``role`` from ``group``; None where the role's
        fields are not plain numbers of this layout (the generic path says what is wrong)."""
        if group.has("header.stamp.sec") and group.has("header.stamp.nanosec"):
            sec, nanosec = group.column("header.stamp.sec"), group.column("header.stamp.nanosec")
            stamps = sec.astype(np.float64) + nanosec.astype(np.float64) * 1e-9
        elif any(path.startswith("header.") for path in group.layout.leaves):
            return None
        else:
            stamps = log_ns.astype(np.float64) * 1e-9
        rows = self._bulk_rows(role, group)
        return None if rows is None else (stamps, rows)

    def _bulk_rows(self, role: str, group: bulk.Group) -> Sequence[Any] | None:
        if role == "gpr":
            leaf = group.layout.leaves.get(self.topics.gpr.field)
            if leaf is None or not leaf.sequence or leaf.dtype.kind not in "iuf":
                return None
            return list(group.column(self.topics.gpr.field).reshape(len(group.indexes), leaf.count))
        if role == "imu":
            return _table(group, IMU_FIELDS)
        if role == "odom":
            return _table(group, ODOM_FIELDS)
        if role == "reference":
            for prefix in ("pose.pose.", "pose."):
                fields = [f"{prefix}position.{a}" for a in "xyz"] + [f"{prefix}orientation.{a}" for a in "xyzw"]
                if all(group.has(f) for f in fields):
                    return _table(group, fields)
            return None
        return self._bulk_wheels(group)

    def _bulk_wheels(self, group: bulk.Group) -> Sequence[Any] | None:
        sensor = self.topics.wheels
        assert sensor is not None
        if sensor.units == "metres":
            return _table(group, [sensor.field])
        names = []
        while (name := group.layout.strings.get(f"name[{len(names)}]")) is not None:
            names.append(name.decode("utf-8", "replace"))
        leaf = group.layout.leaves.get("position")
        if leaf is None or leaf.count != len(names) or leaf.dtype.kind != "f":
            return None
        position = group.column("position").reshape(len(group.indexes), leaf.count).astype(np.float64)
        return position[:, self._joints(names)]


def _table(group: bulk.Group, fields: Sequence[str]) -> np.ndarray | None:
    """The scalar numeric ``fields`` of every message, as float64 columns of one table."""
    leaves = [group.layout.leaves.get(f) for f in fields]
    if any(leaf is None or leaf.count != 1 or leaf.sequence or leaf.dtype.kind not in "iuf" for leaf in leaves):
        return None
    return np.column_stack([group.column(f).astype(np.float64) for f in fields])
