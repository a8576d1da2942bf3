"""One interface over the raw log formats: ROS1 ``.bag`` and ROS2 bags (MCAP or SQLite)."""

from .formats import BagFormat
from .types import GPR_TRACE_MSGTYPE, serialize, typestore
from .writer import BagWriter

__all__ = ["GPR_TRACE_MSGTYPE", "BagFormat", "BagWriter", "serialize", "typestore"]
