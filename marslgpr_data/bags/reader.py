"""One reader over ROS1 bags (one or several split files), ROS2 bag directories and standalone
``.mcap`` / ``.db3`` files, streaming, built on ``rosbags.highlevel.AnyReader``.

Types come from the definitions embedded in the bag, so custom messages such as
``husky_gpr/GPRTrace`` deserialize without their package. Every failure to read becomes a
``DataError`` naming the file and saying what to do; a reader never yields half a message.
"""

from __future__ import annotations

from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection

from ..errors import DataError, MarsLGPRError, ParameterError


@dataclass(frozen=True)
class TopicInfo:
    msgtype: str
    count: int


def _advice(message: str) -> str:
    if "not indexed" in message.lower():
        return "the ROS1 bag is not indexed (was the recording interrupted?): run `rosbag reindex` on it"
    return "the file may be truncated or corrupt: download it again (`marslgpr-data download --verify-only` checks it)"


class BagReader:
    """Messages of chosen topics from one bag source, in log-time order."""

    def __init__(self, paths: Sequence[Path]) -> None:
        if not paths:
            raise ParameterError("paths", "must name at least one bag file or directory")
        self.paths = [Path(p) for p in paths]
        self._reader: AnyReader | None = None
        self._by_topic: dict[str, list[Connection]] = {}

    @property
    def name(self) -> str:
        return ", ".join(str(p) for p in self.paths)

    def _fail(self, exc: BaseException, doing: str) -> DataError:
        detail = " ".join(str(a) for a in exc.args) or type(exc).__name__
        return DataError(f"{self.name}: cannot {doing} ({detail}); {_advice(detail)}")

    def __enter__(self) -> Self:
        try:
            reader = AnyReader(self.paths)
            reader.open()
        except MarsLGPRError:
            raise
        except FileNotFoundError as exc:
            raise DataError(f"{self.name}: not found ({exc})") from None
        except Exception as exc:  # corrupt input can fail in any library layer
            raise self._fail(exc, "open the bag") from exc
        self._reader = reader
        for connection in reader.connections:
            self._by_topic.setdefault(connection.topic, []).append(connection)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._reader is not None:
            try:
                self._reader.close()
            finally:
                self._reader = None

    @property
    def topics(self) -> dict[str, TopicInfo]:
        return {
            topic: TopicInfo(conns[0].msgtype, sum(c.msgcount for c in conns))
            for topic, conns in self._by_topic.items()
        }

    def messages(self, topics: Collection[str]) -> Iterator[tuple[str, int, object]]:
        """Yield ``(topic, log_time_ns, message)`` for the given topics, deserialized."""
        reader = self._reader
        if reader is None:
            raise RuntimeError("BagReader is not open")
        connections = [c for t in topics for c in self._by_topic.get(t, [])]
        if not connections:
            return
        cdr = {id(c): getattr(c.ext, "serialization_format", "ros1") == "cdr" for c in connections}
        store = reader.typestore
        try:
            for connection, timestamp, raw in reader.messages(connections=connections):
                if cdr[id(connection)]:
                    msg = store.deserialize_cdr(raw, connection.msgtype)
                else:
                    msg = store.deserialize_ros1(raw, connection.msgtype)
                yield connection.topic, timestamp, msg
        except MarsLGPRError:
            raise
        except Exception as exc:
            raise self._fail(exc, "read the bag") from exc
