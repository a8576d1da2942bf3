"""The raw log formats the toolkit reads and the synthetic world writes."""

from __future__ import annotations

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
