"""Whether a touched bag still holds what was converted, without hashing its terabyte of images.

A conversion records of each bag its size, modification time and the sha256 of the messages it
read (``Provenance.read_digest``), plus the sha256 of every file read whole and the sha256
``download`` verified. When only a bag's time changed, its wanted messages are read again
through its index (as fast as converting's read: the same bytes) and their digest compared.
"""

from __future__ import annotations

from pathlib import Path

from ..bags.formats import FORMAT_PREFERENCE, MCAP_FILE, BagFormat
from ..errors import ConfigError, DataError
from ..h5.attributes import Provenance, Reread
from ..topics import TopicMap, parse_topics
from .raw import LogSource
from .ros import RosSource


def rereader(source: LogSource, topics: TopicMap) -> Reread | None:
    """The read digest of ``source`` as it is now, computed on demand (bags only)."""
    if isinstance(source, RosSource):
        return lambda: source.read_digest(topics)
    return None


def recorded_rereader(provenance: Provenance, where: Path) -> Reread | None:
    """``rereader`` of the bag a sequence file was converted from, rebuilt from its provenance
    (for ``validate``); None when the file records no read digest or its bag is gone."""
    if provenance.read_digest is None or provenance.source_format not in FORMAT_PREFERENCE:
        return None
    storage = [s.location(provenance.source_root) for s in provenance.sources if s.partial]
    if not storage or not all(f.exists() for f in storage):
        return None
    one_file_each = provenance.source_format in (BagFormat.ROS1, MCAP_FILE)
    paths = tuple(storage) if one_file_each else (storage[0].parent,)  # else a rosbag2 directory
    try:
        topics = parse_topics(provenance.topics, where)
    except ConfigError as exc:
        raise DataError(f"{where}: attribute topics is corrupt ({exc}); convert the sequence again") from None
    return rereader(RosSource(provenance.source_format, paths), topics)
