"""The raw log formats the toolkit reads and the synthetic world writes: their names, once."""

from __future__ import annotations

import re
from enum import StrEnum
from pathlib import Path


class BagFormat(StrEnum):
    ROS1 = "ros1"
    ROS2_MCAP = "ros2-mcap"
    ROS2_SQLITE = "ros2-sqlite"

    @property
    def ros_version(self) -> int:
        return 1 if self is BagFormat.ROS1 else 2

    def bag_path(self, sequence_dir: Path, sequence: str) -> Path:
        """Where a sequence's bag of this format lives inside its directory.

        ROS1: ``<seq>/ros1/<seq>.bag``. ROS2: a bag directory ``<seq>/ros2-mcap/<seq>/`` holding
        ``metadata.yaml`` and ``<seq>.mcap`` (or ``.db3`` for SQLite storage).
        """
        if self is BagFormat.ROS1:
            return sequence_dir / self.value / f"{sequence}.bag"
        return sequence_dir / self.value / sequence


def ros2_storage(metadata: str) -> BagFormat:
    """The storage of a ROS2 bag directory, from the text of its ``metadata.yaml``: MCAP when its
    ``storage_identifier`` says so, else SQLite."""
    mcap = re.search(r"storage_identifier:\s*['\"]?mcap", metadata)
    return BagFormat.ROS2_MCAP if mcap else BagFormat.ROS2_SQLITE


MCAP_FILE = "mcap"
"""A standalone ``.mcap`` file (no rosbag2 ``metadata.yaml`` beside it): read, never written."""

FORMAT_PREFERENCE: tuple[str, ...] = (BagFormat.ROS2_SQLITE, BagFormat.ROS1, BagFormat.ROS2_MCAP, MCAP_FILE)
"""Every bag format the converter reads, in the order it picks one when a sequence has several.

SQLite storage comes first because it indexes messages by topic, so the converter reads the
GPR, IMU and wheel rows without touching the camera images that make up most of a bag; ROS1
and MCAP interleave them in chunks.
"""

CMU_GPR = "cmu-gpr"
CMU_GPR_ZIP = "cmu-gpr-zip"
"""A CMU-GPR sequence: an extracted folder of CSV files, or its zip archive read as it is."""

SOURCE_PREFERENCE: tuple[str, ...] = (*FORMAT_PREFERENCE, CMU_GPR, CMU_GPR_ZIP)
"""Every log format the converter reads, in the order it picks one when a sequence has several."""

FILE_SUFFIXES: dict[str, str] = {".bag": BagFormat.ROS1, ".mcap": MCAP_FILE, ".db3": BagFormat.ROS2_SQLITE}
"""Bag files by suffix (a .db3 or .mcap inside a ROS2 bag directory belongs to that directory)."""
