"""IMU, wheel and odometry streams: from a log's rows to the file's arrays, as the paper uses them."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from ..platform import Platform
from ..sensors import WheelSensor
from .raw import IMU_COLUMNS, ODOM_COLUMNS, Rows
from .timeline import in_time_order

Arrays = dict[str, np.ndarray]
Counts = dict[str, int]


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


def imu_arrays(rows: Rows) -> tuple[Arrays, Counts]:
    """Rows of ``raw.IMU_COLUMNS``."""
    ordered = in_time_order(rows.stamps, rows.values, len(IMU_COLUMNS))
    quat, yaw = orientation_and_yaw(ordered.values[:, :4])
    arrays = {
        "imu/stamps": ordered.stamps,
        "imu/orientation": quat,
        "imu/yaw": yaw,
        "imu/angular_velocity": ordered.values[:, 4:7],
        "imu/linear_acceleration": ordered.values[:, 7:10],
    }
    return arrays, ordered.counts("imu", len(rows))


def wheel_arrays(rows: Rows, sensor: WheelSensor, platform: Platform) -> tuple[Arrays, Counts]:
    """Rows of the sensor's columns: joint angles or ticks (left side first), or one distance.

    Each side's distance is the mean of its joints; from a single signed distance both sides
    get it, and the yaw rate the encoders cannot give is NaN.
    """
    ordered = in_time_order(rows.stamps, rows.values, len(sensor.columns))
    stamps, position = ordered.stamps, ordered.values
    if sensor.units == "ticks":
        metres = position / platform.ticks_per_metre
    elif sensor.units == "radians":
        metres = position * platform.wheel_radius
    else:
        metres = position
    metres = metres - metres[:1]
    if sensor.units == "metres":
        distance = np.column_stack([metres[:, 0], metres[:, 0]])
    else:
        n_left = len(sensor.left)
        distance = np.column_stack([metres[:, :n_left].mean(axis=1), metres[:, n_left:].mean(axis=1)])
    linear = np.zeros(stamps.size)
    angular = np.zeros(stamps.size) if sensor.units != "metres" else np.full(stamps.size, np.nan)
    if stamps.size > 1:
        dt = np.diff(stamps)
        v_left, v_right = (np.diff(distance, axis=0) / dt[:, None]).T
        # The paper's differential drive: v = (v_r + v_l) / 2, omega = (v_r - v_l) / W.
        linear[1:] = 0.5 * (v_right + v_left)
        if sensor.units != "metres":
            angular[1:] = (v_right - v_left) / platform.wheel_separation
    arrays = {
        "wheels/stamps": stamps,
        "wheels/position": position,
        "wheels/distance": distance,
        "wheels/linear_velocity": linear,
        "wheels/angular_velocity": angular,
    }
    return arrays, ordered.counts("wheel", len(rows))


def odom_arrays(rows: Rows) -> tuple[Arrays, Counts]:
    """Rows of ``raw.ODOM_COLUMNS``."""
    ordered = in_time_order(rows.stamps, rows.values, len(ODOM_COLUMNS))
    _, yaw = orientation_and_yaw(ordered.values[:, 3:7])
    arrays = {
        "odom/stamps": ordered.stamps,
        "odom/position": ordered.values[:, 0:3],
        "odom/yaw": yaw,
        "odom/linear_velocity": ordered.values[:, 7],
        "odom/angular_velocity": ordered.values[:, 8],
    }
    return arrays, ordered.counts("odom", len(rows))
