"""One writer over ROS1 ``.bag`` and ROS2 bags with MCAP or SQLite storage (via rosbags).

ROS2 MCAP storage is written by the ``mcap`` package as rosbag2 writes it by default: chunked,
with a CRC over every chunk, the data section and the summary, so a reader can tell a damaged
chunk from a good one. rosbags writes the bag directory and its ``metadata.yaml`` around it.

``compress`` writes the chunks compressed as the recorders can: lz4 for ROS1 (``rosbag record
--lz4``), zstd for MCAP storage (``ros2 bag record --storage-preset-profile zstd_fast``).
SQLite storage is never compressed (rosbag2 compresses only whole files or single messages).
"""

from __future__ import annotations

from pathlib import Path
from types import MappingProxyType, TracebackType
from typing import IO, ClassVar, Self

from mcap.writer import CompressionType
from mcap.writer import Writer as McapFileWriter
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from ..errors import ParameterError
from .formats import BagFormat
from .types import typestore

ROS2_BAG_VERSION = 9
"""rosbag2 metadata version 9 embeds each message definition in the bag."""


MCAP_CHUNK_BYTES = 768 * 1024
"""rosbag2's default MCAP chunk size."""


class McapStorage:
    """A rosbags storage plugin that writes the ``.mcap`` file of a ROS2 bag with the mcap package."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        self.path = path / f"{path.name}.mcap"
        self._file: IO[bytes] = self.path.open("xb")
        zstd = compression == CompressionMode.STORAGE
        self._writer = McapFileWriter(
            self._file,
            chunk_size=MCAP_CHUNK_BYTES,
            compression=CompressionType.ZSTD if zstd else CompressionType.NONE,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        self._writer.start(profile="ros2", library="marslgpr-data")
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}

    def add_msgtype(self, connection: Connection) -> None:
        encoding = "ros2msg" if connection.msgdef.format == MessageDefinitionFormat.MSG else "ros2idl"
        self._schemas[connection.msgtype] = self._writer.register_schema(
            connection.msgtype, encoding, connection.msgdef.data.encode()
        )

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        self._channels[connection.id] = self._writer.register_channel(
            connection.topic,
            connection.ext.serialization_format,  # type: ignore[union-attr]
            self._schemas[connection.msgtype],
            {"offered_qos_profiles": offered_qos_profiles},
        )

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        self._writer.add_message(self._channels[connection.id], timestamp, bytes(data), timestamp)

    def close(self, version: int, metadata: str) -> None:
        self._writer.add_metadata("rosbag2", {"serialized_metadata": metadata})
        self._writer.finish()
        self._file.close()

    def abort(self) -> None:
        self._file.close()


class _Ros2BagWriter(Ros2Writer):
    STORAGE_PLUGINS: ClassVar = MappingProxyType({**Ros2Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: McapStorage})


class BagWriter:
    """Write serialized messages of several topics into a bag of one format."""

    def __init__(self, path: Path, fmt: BagFormat, compress: bool = False) -> None:
        self.path = path
        self.format = fmt
        self._typestore = typestore(fmt.ros_version)
        if fmt is BagFormat.ROS1:
            ros1 = Ros1Writer(path)
            if compress:
                ros1.set_compression(Ros1Writer.CompressionFormat.LZ4)
            self._writer: Ros1Writer | Ros2Writer = ros1
        else:
            plugin = StoragePlugin.MCAP if fmt is BagFormat.ROS2_MCAP else StoragePlugin.SQLITE3
            self._writer = _Ros2BagWriter(path, version=ROS2_BAG_VERSION, storage_plugin=plugin)
            if compress and fmt is BagFormat.ROS2_MCAP:
                self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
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
            raise ParameterError("topic", f"{topic} is declared twice in {self.path}")
        self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=self._typestore)

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        self._writer.write(self._connections[topic], timestamp_ns, data)
