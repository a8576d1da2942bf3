"""One interface over the raw log formats: ROS1 ``.bag`` and ROS2 bags (MCAP or SQLite).

The format names import nothing; the writer and the typestores (rosbags, mcap) load on first use.
"""

from typing import Any

from .formats import FORMAT_PREFERENCE, BagFormat

_LAZY = {"GPR_TRACE_MSGTYPE": "types", "serialize": "types", "typestore": "types", "BagWriter": "writer"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["FORMAT_PREFERENCE", "GPR_TRACE_MSGTYPE", "BagFormat", "BagWriter", "serialize", "typestore"]
