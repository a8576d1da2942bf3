"""The rover's other sensors: ZED2i IMU, Husky wheel odometry, RTAB-Map reference poses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..platform import HUSKY, Platform
from .processes import ou_process
from .rover import Trajectory

GRAVITY = 9.80665


@dataclass(frozen=True)
class SensorSettings:
    imu_rate_hz: float = 200.0
    imu_duplicate_rate: float = 0.002
    """Share of IMU messages the ZED wrapper publishes again with the previous stamp."""
    gyro_noise: float = 0.003
    gyro_bias_std: float = 0.002
    accel_noise: float = 0.03
    accel_bias_std: float = 0.02
    yaw_drift_deg: float = 1.0
    """Standard deviation of the slow error of the fused IMU yaw."""
    tilt_deg: float = 1.0
    """Standard deviation of roll and pitch on rough ground."""
    joint_rate_hz: float = 50.0
    odom_rate_hz: float = 50.0
    reference_rate_hz: float = 5.0
    reference_noise_m: float = 0.01
    """Centimetre-level, slowly varying error of the optimised RTAB-Map poses."""
    reference_white_m: float = 0.002
    reference_yaw_noise_deg: float = 0.3
    camera_rate_hz: float = 5.0


def sample_times(traj: Trajectory, rate_hz: float, rng: np.random.Generator) -> np.ndarray:
    """Stamps of a periodic sensor over the trajectory, with a random phase."""
    period = 1.0 / rate_hz
    start = traj.t[0] + rng.uniform(0.0, period)
    return np.arange(start, traj.t[-1], period)


def imu(traj: Trajectory, times: np.ndarray, s: SensorSettings, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Orientation (x, y, z, w), angular velocity and linear acceleration in the body frame."""
    n = times.size
    dt = 1.0 / s.imu_rate_hz
    yaw = np.interp(times, traj.t, np.unwrap(traj.yaw))
    yaw_error = ou_process(n, dt, 0.0, np.deg2rad(s.yaw_drift_deg), 120.0, rng)
    roll = ou_process(n, dt, 0.0, np.deg2rad(s.tilt_deg), 2.0, rng)
    pitch = ou_process(n, dt, 0.0, np.deg2rad(s.tilt_deg), 2.0, rng)
    attitude = Rotation.from_euler("ZYX", np.column_stack([yaw + yaw_error, pitch, roll]))
    omega = np.interp(times, traj.t, traj.omega)
    v = np.interp(times, traj.t, traj.v)
    gyro = np.column_stack([np.gradient(roll, dt), np.gradient(pitch, dt), omega])
    gyro += rng.normal(0.0, s.gyro_bias_std, 3) + rng.normal(0.0, s.gyro_noise, (n, 3))
    motion = np.column_stack([np.interp(times, traj.t, traj.accel), v * omega, np.zeros(n)])
    gravity = Rotation.from_euler("ZYX", np.column_stack([np.zeros(n), pitch, roll])).inv().apply([0.0, 0.0, GRAVITY])
    accel = motion + gravity + rng.normal(0.0, s.accel_bias_std, 3) + rng.normal(0.0, s.accel_noise, (n, 3))
    return {
        "stamp": times,
        "orientation": attitude.as_quat(),
        "angular_velocity": gyro,
        "linear_acceleration": accel,
    }


def duplicate_stamps(stamps: np.ndarray, rate: float, rng: np.random.Generator) -> np.ndarray:
    """Indices of the messages to publish, with the wrapper's repeats of the previous one."""
    index = np.arange(stamps.size)
    repeat = np.flatnonzero(rng.random(stamps.size) < rate)
    return np.sort(np.concatenate([index, repeat]), kind="stable")


def wheel_odometry(
    times: np.ndarray, angles: dict[str, np.ndarray], traj: Trajectory, platform: Platform = HUSKY
) -> dict[str, np.ndarray]:
    """What ``husky_velocity_controller`` publishes: dead-reckoned pose and twist from encoders."""
    left = np.interp(times, traj.t, 0.5 * (angles["front_left"] + angles["rear_left"]))
    right = np.interp(times, traj.t, 0.5 * (angles["front_right"] + angles["rear_right"]))
    d_left = np.diff(left, prepend=left[0]) * platform.wheel_radius
    d_right = np.diff(right, prepend=right[0]) * platform.wheel_radius
    dt = np.diff(times, prepend=times[0] - (times[1] - times[0]))
    linear = 0.5 * (d_left + d_right)
    angular = (d_right - d_left) / platform.wheel_separation
    yaw = np.cumsum(angular)
    heading = yaw - 0.5 * angular
    x, y = np.cumsum(linear * np.cos(heading)), np.cumsum(linear * np.sin(heading))
    return {"stamp": times, "x": x, "y": y, "yaw": yaw, "v": linear / dt, "omega": angular / dt}


def reference_poses(
    traj: Trajectory, times: np.ndarray, s: SensorSettings, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """RTAB-Map-like poses of ``base_link`` in the map frame: truth plus centimetre noise."""
    n = times.size
    dt = 1.0 / s.reference_rate_hz
    truth = traj.at(times)
    drift = [ou_process(n, dt, 0.0, s.reference_noise_m, 10.0, rng) for _ in range(3)]
    x = truth["x"] + drift[0] + rng.normal(0.0, s.reference_white_m, n)
    y = truth["y"] + drift[1] + rng.normal(0.0, s.reference_white_m, n)
    z = drift[2] + rng.normal(0.0, s.reference_white_m, n)
    yaw = truth["yaw"] + ou_process(n, dt, 0.0, np.deg2rad(s.reference_yaw_noise_deg), 10.0, rng)
    quat = Rotation.from_euler("z", yaw[:, None]).as_quat()
    return {"stamp": times, "position": np.column_stack([x, y, z]), "orientation": quat}
