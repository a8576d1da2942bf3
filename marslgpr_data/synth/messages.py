"""Build the ROS messages of the synthetic bags, for ROS1 or ROS2 typestores alike."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..bags.types import GPR_TRACE_MSGTYPE, typestore

_NO_COVARIANCE = np.zeros(9)


def _seconds(stamp_ns: int) -> tuple[int, int]:
    return stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000


class MessageBuilder:
    """Message objects of one ROS version; the only difference is the ROS1 header's ``seq``."""

    def __init__(self, ros_version: int) -> None:
        self.ros_version = ros_version
        self._t = typestore(ros_version).types

    def header(self, stamp_ns: int, seq: int, frame_id: str) -> Any:
        sec, nanosec = _seconds(stamp_ns)
        stamp = self._t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
        header = self._t["std_msgs/msg/Header"]
        if self.ros_version == 1:
            return header(seq=seq, stamp=stamp, frame_id=frame_id)
        return header(stamp=stamp, frame_id=frame_id)

    def _vector(self, v: np.ndarray) -> Any:
        return self._t["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def _quaternion(self, q: np.ndarray) -> Any:
        return self._t["geometry_msgs/msg/Quaternion"](x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))

    def gpr_trace(self, stamp_ns: int, seq: int, frame_id: str, trace: np.ndarray) -> Any:
        return self._t[GPR_TRACE_MSGTYPE](
            header=self.header(stamp_ns, seq, frame_id), trace=trace.astype(np.float32, copy=False)
        )

    def imu(
        self,
        stamp_ns: int,
        seq: int,
        frame_id: str,
        orientation: np.ndarray,
        gyro: np.ndarray,
        accel: np.ndarray,
    ) -> Any:
        return self._t["sensor_msgs/msg/Imu"](
            header=self.header(stamp_ns, seq, frame_id),
            orientation=self._quaternion(orientation),
            orientation_covariance=np.diag([1e-4, 1e-4, 3e-4]).ravel(),
            angular_velocity=self._vector(gyro),
            angular_velocity_covariance=np.diag([1e-5] * 3).ravel(),
            linear_acceleration=self._vector(accel),
            linear_acceleration_covariance=np.diag([1e-3] * 3).ravel(),
        )

    def joint_state(self, stamp_ns: int, seq: int, names: list[str], position: np.ndarray, velocity: np.ndarray) -> Any:
        return self._t["sensor_msgs/msg/JointState"](
            header=self.header(stamp_ns, seq, ""),
            name=names,
            position=np.ascontiguousarray(position, dtype=np.float64),
            velocity=np.ascontiguousarray(velocity, dtype=np.float64),
            effort=np.zeros(len(names)),
        )

    def odometry(self, stamp_ns: int, seq: int, x: float, y: float, yaw: float, v: float, omega: float) -> Any:
        t = self._t
        quat = np.array([0.0, 0.0, np.sin(yaw / 2.0), np.cos(yaw / 2.0)])
        pose = t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
            orientation=self._quaternion(quat),
        )
        twist = t["geometry_msgs/msg/Twist"](
            linear=self._vector(np.array([v, 0.0, 0.0])), angular=self._vector(np.array([0.0, 0.0, omega]))
        )
        covariance = np.diag([1e-3, 1e-3, 1e6, 1e6, 1e6, 3e-2]).ravel()
        return t["nav_msgs/msg/Odometry"](
            header=self.header(stamp_ns, seq, "odom"),
            child_frame_id="base_link",
            pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=covariance),
            twist=t["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=covariance),
        )

    def image(
        self, stamp_ns: int, seq: int, frame_id: str, width: int, height: int, encoding: str, data: np.ndarray
    ) -> Any:
        return self._t["sensor_msgs/msg/Image"](
            header=self.header(stamp_ns, seq, frame_id),
            height=height,
            width=width,
            encoding=encoding,
            is_bigendian=0,
            step=data.size // height,
            data=data,
        )
