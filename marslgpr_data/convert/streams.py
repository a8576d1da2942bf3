"""IMU, wheel and odometry streams: from messages to arrays, as the paper uses them."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import DataError
from ..platform import Platform
from ..topics import WHEEL_JOINTS
from .timeline import header_seconds, in_time_order


def yaw_of(quaternions: np.ndarray) -> np.ndarray:
    """Unwrapped yaw (rad) of x, y, z, w quaternions (ZYX convention)."""
    if len(quaternions) == 0:
        return np.empty(0)
    return np.unwrap(Rotation.from_quat(quaternions).as_euler("ZYX")[:, 0])


def orientation_and_yaw(quaternions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit quaternions and their yaw; a zero quaternion (no orientation) becomes NaN."""
    norm = np.linalg.norm(quaternions, axis=1, keepdims=True)
    good = norm[:, 0] > 1e-9
    unit = np.where(good[:, None], quaternions / np.where(good[:, None], norm, 1.0), np.nan)
    yaw = np.full(len(quaternions), np.nan)
    yaw[good] = yaw_of(unit[good])
    return unit, yaw


@dataclass
class ImuStream:
    stamps: list[float] = field(default_factory=list)
    values: list[tuple[float, ...]] = field(default_factory=list)

    def add(self, msg: object) -> None:
        q, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration  # type: ignore[attr-defined]
        self.stamps.append(header_seconds(msg))
        self.values.append((q.x, q.y, q.z, q.w, w.x, w.y, w.z, a.x, a.y, a.z))

    def finish(self) -> tuple[dict[str, np.ndarray], dict[str, int]]:
        rows = in_time_order(self.stamps, self.values, 10)
        quat, yaw = orientation_and_yaw(rows.values[:, :4])
        arrays = {
            "imu/stamps": rows.stamps,
            "imu/orientation": quat,
            "imu/yaw": yaw,
            "imu/angular_velocity": rows.values[:, 4:7],
            "imu/linear_acceleration": rows.values[:, 7:10],
        }
        return arrays, rows.counts("imu", len(self.stamps))


@dataclass
class WheelStream:
    """Wheel joints; ``units`` is ``radians`` (joint positions) or ``ticks`` (encoder counts)."""

    joints: Mapping[str, str]
    units: str = "radians"
    stamps: list[float] = field(default_factory=list)
    positions: list[list[float]] = field(default_factory=list)
    source: str = ""

    def add(self, msg: object) -> None:
        names = list(msg.name)  # type: ignore[attr-defined]
        try:
            index = [names.index(self.joints[w]) for w in WHEEL_JOINTS]
        except ValueError:
            missing = [self.joints[w] for w in WHEEL_JOINTS if self.joints[w] not in names]
            raise DataError(
                f"{self.source}: wheel joints {missing} not in a joint_states message (it has {names}); "
                "set [roles.wheels] joints in your topics file (topics=, --topics)"
            ) from None
        position = msg.position  # type: ignore[attr-defined]
        if len(position) != len(names):
            raise DataError(
                f"{self.source}: a joint_states message names {len(names)} joints but has {len(position)} positions"
            )
        self.stamps.append(header_seconds(msg))
        self.positions.append([float(position[i]) for i in index])

    def finish(self, platform: Platform) -> tuple[dict[str, np.ndarray], dict[str, int]]:
        rows = in_time_order(self.stamps, self.positions, 4)
        stamps, position = rows.stamps, rows.values
        if self.units == "ticks":
            metres = position / platform.ticks_per_metre
        elif self.units == "radians":
            metres = position * platform.wheel_radius
        else:
            raise DataError(f"{self.source}: wheel units must be 'radians' or 'ticks', not {self.units!r}")
        metres = metres - metres[:1]
        # WHEEL_JOINTS order: front_left, rear_left, front_right, rear_right; average per side.
        distance = np.column_stack([metres[:, 0:2].mean(axis=1), metres[:, 2:4].mean(axis=1)])
        linear = np.zeros(stamps.size)
        angular = np.zeros(stamps.size)
        if stamps.size > 1:
            dt = np.diff(stamps)
            v_left, v_right = (np.diff(distance, axis=0) / dt[:, None]).T
            # The paper's differential drive: v = (v_r + v_l) / 2, omega = (v_r - v_l) / W.
            linear[1:] = 0.5 * (v_right + v_left)
            angular[1:] = (v_right - v_left) / platform.wheel_separation
        arrays = {
            "wheels/stamps": stamps,
            "wheels/position": position,
            "wheels/distance": distance,
            "wheels/linear_velocity": linear,
            "wheels/angular_velocity": angular,
        }
        return arrays, rows.counts("wheel", len(self.stamps))


@dataclass
class OdomStream:
    stamps: list[float] = field(default_factory=list)
    values: list[tuple[float, ...]] = field(default_factory=list)

    def add(self, msg: object) -> None:
        pose, twist = msg.pose.pose, msg.twist.twist  # type: ignore[attr-defined]
        p, q = pose.position, pose.orientation
        self.stamps.append(header_seconds(msg))
        self.values.append((p.x, p.y, p.z, q.x, q.y, q.z, q.w, twist.linear.x, twist.angular.z))

    def finish(self) -> tuple[dict[str, np.ndarray], dict[str, int]]:
        rows = in_time_order(self.stamps, self.values, 9)
        _, yaw = orientation_and_yaw(rows.values[:, 3:7])
        arrays = {
            "odom/stamps": rows.stamps,
            "odom/position": rows.values[:, 0:3],
            "odom/yaw": yaw,
            "odom/linear_velocity": rows.values[:, 7],
            "odom/angular_velocity": rows.values[:, 8],
        }
        return arrays, rows.counts("odom", len(self.stamps))
