"""One writer over ROS1 ``.bag`` and ROS2 bags with MCAP or SQLite storage (via rosbags)."""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Self

from rosbags.interfaces import Connection
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer

from .formats import BagFormat
from .types import typestore

ROS2_BAG_VERSION = 9
"""rosbag2 metadata version 9 embeds each message definition in the bag."""


class BagWriter:
    """Write serialized messages of several topics into a bag of one format."""

    def __init__(self, path: Path, fmt: BagFormat) -> None:
        self.path = path
        self.format = fmt
        self._typestore = typestore(fmt.ros_version)
        if fmt is BagFormat.ROS1:
            self._writer: Ros1Writer | Ros2Writer = Ros1Writer(path)
        else:
            plugin = StoragePlugin.MCAP if fmt is BagFormat.ROS2_MCAP else StoragePlugin.SQLITE3
            self._writer = Ros2Writer(path, version=ROS2_BAG_VERSION, storage_plugin=plugin)
        self._connections: dict[str, Connection] = {}

    def __enter__(self) -> Self:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._writer.close()

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare a topic; its message definition is generated from the typestore."""
        if topic in self._connections:
            raise ValueError(f"topic {topic} declared twice in {self.path}")
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self._typestore)

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        self._writer.write(self._connections[topic], timestamp_ns, data)
