"""One reader over ROS1 bags (one or several split files), ROS2 bag directories and standalone
``.mcap`` / ``.db3`` files, streaming, by one of two paths:

- ``index``: ROS1 bags and MCAP files (standalone or a rosbag2 bag's storage) are read through
  their own indexes, only the wanted messages' records (``ros1_index``, ``mcap_index``);
- ``library``: ``rosbags.highlevel.AnyReader``, for SQLite storage (its query already reads only
  the wanted topics), for whatever the index path does not recognise, and on request.

Both give the same messages in the same order. ``reader="auto"`` takes the index path where it
applies and falls back to the library, saying why in ``path``; the index path can also give up
mid-read (``IndexUnusable``), and the caller then reads again with ``reader="library"``.

Types come from the definitions embedded in the bag, so custom messages such as
``husky_gpr/GPRTrace`` deserialize without their package. Every failure to read becomes a
``DataError`` naming the file and saying what to do; a reader never yields half a message.
``digest`` (a ``ReadDigest``) identifies every message given: what the conversion read of the
bag, the same by either path.
"""

from __future__ import annotations

import functools
import hashlib
import heapq
import itertools
import re
import struct
from collections.abc import Collection, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import NamedTuple, Self

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.typesys.store import Typestore

from ..errors import DataError, MarsLGPRError, ParameterError
from .formats import BagFormat, ros2_storage
from .indexed import IndexedConnection, IndexReader, IndexUnusable, typestore_of
from .mcap_index import McapIndexReader
from .ros1_index import Ros1IndexReader


def _batched(items: Iterator[RawMessage], n: int) -> Iterator[list[RawMessage]]:
    """Lists of ``n`` items (the last shorter): ``itertools.batched`` before Python 3.12."""
    while batch := list(itertools.islice(items, n)):
        yield batch


class ReadDigest:
    """The sha256 of a sequence of messages: of the sha256 of their labels (topic and type, each
    ended by NUL), of their log times (int64), of their lengths (uint64, both little-endian) and
    of their bytes, each in order. Messages are added a batch at a time; where the batches end
    changes none of the four, so both read paths give the same."""

    def __init__(self) -> None:
        self._parts = [hashlib.sha256() for _ in range(4)]

    def add(self, batch: Sequence[RawMessage]) -> None:
        if not batch:
            return
        labels, stamps, sizes, data = self._parts
        labels.update("".join([self._label(m.topic, m.msgtype) for m in batch]).encode())
        stamps.update(struct.pack(f"<{len(batch)}q", *[m.log_ns for m in batch]))
        payloads = [m.data for m in batch]
        sizes.update(struct.pack(f"<{len(batch)}Q", *map(len, payloads)))
        data.update(b"".join(payloads))

    @staticmethod
    @functools.cache
    def _label(topic: str, msgtype: str) -> str:
        return f"{topic}\0{msgtype}\0"

    def hexdigest(self) -> str:
        return hashlib.sha256(b"".join(part.digest() for part in self._parts)).hexdigest()


READERS = ("auto", "library")
"""``auto``: the bag's index where it can be used, else the library; ``library``: always rosbags."""
INDEX, LIBRARY = "index", "library"


@dataclass(frozen=True)
class TopicInfo:
    msgtype: str
    count: int


class RawMessage(NamedTuple):
    topic: str
    msgtype: str
    cdr: bool
    """Serialized as CDR (ROS2), else as ROS1."""
    log_ns: int
    data: bytes | memoryview


def _advice(message: str) -> str:
    if "not indexed" in message.lower():
        return "the ROS1 bag is not indexed (was the recording interrupted?): run `rosbag reindex` on it"
    return "the file may be truncated or corrupt: download it again (`marslgpr-data download --verify-only` checks it)"


def _indexed_files(path: Path) -> list[Path]:
    """The files of ``path`` the index path reads, or ``IndexUnusable`` saying why it cannot."""
    if path.is_file():
        if path.suffix in (".bag", ".mcap"):
            return [path]
        raise IndexUnusable(f"no index reader for {path.suffix} files")
    metadata = path / "metadata.yaml"
    text = metadata.read_text(encoding="utf-8", errors="replace") if metadata.is_file() else ""
    if ros2_storage(text) is not BagFormat.ROS2_MCAP:
        raise IndexUnusable("SQLite storage: its query reads only the wanted topics")
    if re.search(r"compression_mode:\s*['\"]?(file|message)", text, re.IGNORECASE):
        raise IndexUnusable("the bag's files or messages are compressed one by one, not its chunks")
    files = [path / name for name in _listed_files(text)]
    if not files or not all(f.suffix == ".mcap" and f.is_file() for f in files):
        raise IndexUnusable("metadata.yaml lists no MCAP file of the bag that is there")
    return files  # in the order the bag lists them: rosbag2 reads them one after another


def _listed_files(metadata: str) -> list[str]:
    """The ``relative_file_paths`` of a rosbag2 ``metadata.yaml``: the list items under the key
    (comments and blank lines skipped), up to the next key. A list in flow style (``[a, b]``)
    gives none, and the library reads the bag."""
    lines = metadata.splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip() == "relative_file_paths:"), None)
    names: list[str] = []
    for line in lines[start + 1 :] if start is not None else []:
        item = line.strip()
        if not item or item.startswith("#"):
            continue
        if not item.startswith("- "):
            break
        names.append(item[2:].split(" #", 1)[0].strip().strip("'\""))
    return names


class BagReader:
    """Messages of chosen topics from one bag source, in log-time order."""

    def __init__(self, paths: Sequence[Path], reader: str = "auto") -> None:
        if not paths:
            raise ParameterError("paths", "must name at least one bag file or directory")
        if reader not in READERS:
            raise ParameterError("reader", f"must be one of {', '.join(READERS)}, not {reader!r}")
        self.paths = [Path(p) for p in paths]
        self.wanted_reader = reader
        self.path = LIBRARY
        """Which path reads the bag: ``index``, or ``library`` (with why, when ``auto`` fell back)."""
        self._reader: AnyReader | None = None
        self._indexed: list[IndexReader] = []
        self._groups: list[list[int]] = []
        """The index readers of each path: split ROS1 parts are merged by time, as rosbags does;
        the files of one rosbag2 directory are read one after another."""
        self._by_topic: dict[str, list[Connection]] = {}
        self._indexed_by_topic: dict[str, list[tuple[int, IndexedConnection]]] = {}
        self._digest = ReadDigest()
        self.typestore: Typestore | None = None
        """The types of the messages of the last ``raw_messages`` (the bag's own definitions)."""

    @property
    def name(self) -> str:
        return ", ".join(str(p) for p in self.paths)

    def _fail(self, exc: BaseException, doing: str) -> DataError:
        detail = " ".join(str(a) for a in exc.args) or type(exc).__name__
        return DataError(f"{self.name}: cannot {doing} ({detail}); {_advice(detail)}")

    @property
    def digest(self) -> str:
        """The ``ReadDigest`` of the messages given so far."""
        return self._digest.hexdigest()

    @property
    def bytes_read(self) -> int | None:
        """Bytes the index path read (None on the library path, which reads whole chunks)."""
        return sum(r.bytes_read for r in self._indexed) if self.path == INDEX else None

    def __enter__(self) -> Self:
        if self.wanted_reader == "auto":
            try:
                self._open_indexed()
                self.path = INDEX
                return self
            except IndexUnusable as exc:
                self._close_indexed()
                self.path = f"{LIBRARY} ({exc})"
            except OSError:
                self._close_indexed()  # the library's open says what is wrong, its own way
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

    def _open_indexed(self) -> None:
        for path in self.paths:
            group = []
            for file in _indexed_files(path):
                opener = Ros1IndexReader if file.suffix == ".bag" else McapIndexReader
                group.append(len(self._indexed))
                self._indexed.append(opener(file))
            self._groups.append(group)
        for i, reader in enumerate(self._indexed):
            for connection in reader.connections:
                self._indexed_by_topic.setdefault(connection.topic, []).append((i, connection))

    def _close_indexed(self) -> None:
        for reader in self._indexed:
            reader.close()
        self._indexed.clear()
        self._indexed_by_topic.clear()
        self._groups.clear()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._close_indexed()
        if self._reader is not None:
            try:
                self._reader.close()
            finally:
                self._reader = None

    @property
    def topics(self) -> dict[str, TopicInfo]:
        if self.path == INDEX:
            return {
                topic: TopicInfo(conns[0][1].msgtype, sum(c.count for _, c in conns))
                for topic, conns in self._indexed_by_topic.items()
            }
        return {
            topic: TopicInfo(conns[0].msgtype, sum(c.msgcount for c in conns))
            for topic, conns in self._by_topic.items()
        }

    def raw_messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        """Every message of the given topics, serialized, in log-time order (``decode`` makes
        one a message object; ``bulk`` decodes many of one layout at once).

        On the index path a record that is not what the index says raises ``IndexUnusable``
        (nothing wrong is given): read again with ``reader="library"``.
        """
        for batch in self.raw_batches(topics):
            yield from batch

    def raw_batches(self, topics: Collection[str]) -> Iterator[list[RawMessage]]:
        """The messages of ``raw_messages``, a list at a time (a chunk's, or 4096)."""
        if self.path == INDEX:
            yield from self._indexed_raw(topics)
            return
        reader = self._reader
        if reader is None:
            raise RuntimeError("BagReader is not open")
        connections = [c for t in topics for c in self._by_topic.get(t, [])]
        if not connections:
            return
        self.typestore = reader.typestore
        kinds = {
            id(c): (c.topic, c.msgtype, getattr(c.ext, "serialization_format", "ros1") == "cdr") for c in connections
        }
        try:
            messages = (RawMessage(*kinds[id(c)], t, raw) for c, t, raw in reader.messages(connections=connections))
            for batch in _batched(messages, 4096):
                self._digest.add(batch)
                yield batch
        except MarsLGPRError:
            raise
        except Exception as exc:
            raise self._fail(exc, "read the bag") from exc

    def _indexed_raw(self, topics: Collection[str]) -> Iterator[list[RawMessage]]:
        wanted = [pair for topic in topics for pair in self._indexed_by_topic.get(topic, [])]
        if not wanted:
            return
        self.typestore = typestore_of(connection for _, connection in wanted)
        by_file: dict[int, dict[int, IndexedConnection]] = {}
        for i, connection in wanted:
            by_file.setdefault(i, {})[connection.id] = connection

        def batches(i: int) -> Iterator[list[RawMessage]]:
            if i not in by_file:
                return
            info = {cid: (c.topic, c.msgtype, c.cdr) for cid, c in by_file[i].items()}
            make = tuple.__new__  # RawMessage's own __new__, without its argument handling
            for batch in self._indexed[i].batches(list(by_file[i])):
                yield [make(RawMessage, (*info[cid], t, data)) for t, _, _, cid, data in batch]

        paths = [itertools.chain.from_iterable(map(batches, group)) for group in self._groups]
        if len(paths) > 1:  # split ROS1 parts: merged by time, message by message, as rosbags does
            merged = heapq.merge(*map(itertools.chain.from_iterable, paths), key=lambda m: m.log_ns)
            paths = [_batched(merged, 4096)]
        try:
            for batch in paths[0]:
                self._digest.add(batch)
                yield batch
        except (MarsLGPRError, IndexUnusable):
            raise
        except OSError as exc:
            raise self._fail(exc, "read the bag") from exc
        except Exception as exc:  # anything the index readers did not foresee: the library will say
            raise IndexUnusable(f"{type(exc).__name__}: {exc}") from exc

    def decode(self, message: RawMessage) -> object:
        """The message object of a raw message (the bag's own type definitions)."""
        try:
            if message.cdr:
                return self.typestore.deserialize_cdr(message.data, message.msgtype)
            return self.typestore.deserialize_ros1(message.data, message.msgtype)
        except Exception as exc:  # a damaged message fails in the deserializer, in any way
            if self.path == INDEX:  # a record the index vouched for
                raise IndexUnusable(f"a message does not deserialize ({exc})") from exc
            raise self._fail(exc, "read the bag") from exc

    def messages(self, topics: Collection[str]) -> Iterator[tuple[str, int, object]]:
        """Yield ``(topic, log_time_ns, message)`` for the given topics, deserialized."""
        for message in self.raw_messages(topics):
            yield message.topic, message.log_ns, self.decode(message)
