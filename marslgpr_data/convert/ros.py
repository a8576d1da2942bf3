"""The ROS bag source: one pass over a sequence's bag (ROS1, ROS2 MCAP or SQLite), every message
of the wanted topics into its role's rows, and its reference pose file (TUM) if it has one."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .. import interrupt
from ..bags.indexed import IndexUnusable
from ..bags.reader import LIBRARY, BagReader, RawMessage, TopicInfo
from ..errors import ConfigError, DataError
from ..topics import STREAM_ROLES, TopicMap
from .decode import Extract
from .poses import read_tum
from .raw import IMU_COLUMNS, ODOM_COLUMNS, POSE_COLUMNS, Progress, RawStreams, Rows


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

    def read(
        self, topics: TopicMap, allow_partial: bool, progress: Progress | None, reader: str = "auto"
    ) -> RawStreams:
        """The bag's streams, through its index where it can (``reader="auto"``), else the library.

        An index that turns out not to match its records mid-read is given up: the bag is read
        again from the start by the library, whose errors then say what is wrong with it.
        """
        try:
            raw = self._read_bag(topics, allow_partial, progress, reader)
        except IndexUnusable as exc:
            raw = self._read_bag(topics, allow_partial, progress, LIBRARY)
            raw.reader = f"{LIBRARY} (the index was given up mid-read: {exc})"
        if raw.reference is None:
            raw.reference = self._pose_file_rows(topics, raw.source)
            raw.reference_source = str(self.pose_file)
        else:
            raw.reference_source = f"{raw.source} topic {topics.reference_topic}"
        return raw

    def _read_bag(self, topics: TopicMap, allow_partial: bool, progress: Progress | None, reader: str) -> RawStreams:
        with BagReader(list(self.paths), reader) as bag:
            raw = _read_bag(bag, topics, allow_partial, progress)
            raw.reader, raw.read_digest = bag.path, bag.digest
        return raw

    def read_digest(self, topics: TopicMap) -> str:
        """The sha256 of the wanted messages (``RawStreams.read_digest``), read again without
        decoding a message into rows: whether a touched bag still holds what was converted.
        An index given up mid-read is read again by the library, as ``read`` does; a bag whose
        topics no longer fit the description is a ``DataError``."""
        try:
            try:
                return self._digest_of(topics, "auto")
            except IndexUnusable:
                return self._digest_of(topics, LIBRARY)
        except ConfigError as exc:
            raise DataError(str(exc)) from None

    def _digest_of(self, topics: TopicMap, reader: str) -> str:
        with BagReader(list(self.paths), reader) as bag:
            by_topic, _ = _roles_by_topic(bag, topics)
            for _ in bag.raw_batches(list(by_topic)):
                interrupt.checkpoint()
            return bag.digest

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


BATCH = 4096
"""Messages of a topic decoded together (``decode.Extract.add_batch``)."""


def _read_bag(reader: BagReader, topics: TopicMap, allow_partial: bool, progress: Progress | None) -> RawStreams:
    """One pass over the bag: every message of the wanted topics into its role's rows."""
    available = reader.topics
    by_topic, missing = _roles_by_topic(reader, topics)
    declared = {t: available[t].count for t in by_topic}
    total = sum(declared.values())
    extract = Extract(topics, reader.name)
    pending: dict[str, list[RawMessage]] = {t: [] for t in by_topic}
    read: dict[str, int] = dict.fromkeys(by_topic, 0)
    done = reported = 0
    for messages in reader.raw_batches(list(by_topic)):
        for message in messages:
            pending[message.topic].append(message)
        for topic, batch in pending.items():
            if len(batch) >= BATCH:
                extract.add_batch(by_topic[topic], batch, reader)
                read[topic] += len(batch)
                pending[topic] = []
        done += len(messages)
        if done - reported >= 5000:
            reported = done
            interrupt.checkpoint()
            if progress is not None:
                progress(done, total)
    for topic, batch in pending.items():
        extract.add_batch(by_topic[topic], batch, reader)
        read[topic] += len(batch)
    if progress is not None:
        progress(done, total)
    lost = _check_counts(reader.name, declared, read, by_topic, allow_partial)
    present = {role for roles in by_topic.values() for role in roles}
    wheels = topics.wheels
    return RawStreams(
        source=reader.name,
        gpr_stamps=extract.gpr_stamps(),
        gpr_payloads=extract.values["gpr"],
        imu=extract.rows("imu", len(IMU_COLUMNS)) if "imu" in present else None,
        wheels=extract.rows("wheels", len(wheels.columns)) if "wheels" in present and wheels else None,
        odom=extract.rows("odom", len(ODOM_COLUMNS)) if "odom" in present else None,
        reference=extract.rows("reference", len(POSE_COLUMNS)) if "reference" in present else None,
        warnings=[*lost, *missing],
    )
