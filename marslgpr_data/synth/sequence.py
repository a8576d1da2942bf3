"""Simulate one sequence: a drive over a fresh random site, and every sensor stream of it."""

from __future__ import annotations

import heapq
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..platform import HUSKY, Platform
from ..sensors import GPRSensor
from ..topics import TopicMap, load_topics
from .camera import Camera
from .driver import DriverQuirks, GPRMessages, add_glitches, package
from .radar import Radar, RadarSettings
from .rover import DriveProfile, Trajectory, antenna_positions, drive, slip, wheel_angles
from .sensors import SensorSettings, duplicate_stamps, imu, reference_poses, sample_times, wheel_odometry
from .sites import Site
from .subsurface import Subsurface

TRUTH_RATE_HZ = 200.0
FRAMES = {"gpr": "gpr_link", "imu": "zed2i_imu_link", "camera": "zed2i_left_camera_optical_frame"}


@dataclass(frozen=True)
class SynthConfig:
    """Everything that shapes a synthetic sequence, besides its site and seed."""

    duration_s: float = 120.0
    cameras: bool = False
    compress: bool = False
    """Compress the bags' chunks as their recorders can (ROS1 lz4, MCAP zstd; SQLite never is)."""
    camera_size: tuple[int, int] = (1280, 720)
    quirks: DriverQuirks = field(default_factory=DriverQuirks)
    sensors: SensorSettings = field(default_factory=SensorSettings)
    radar: RadarSettings = field(default_factory=RadarSettings)
    drive: DriveProfile = field(default_factory=DriveProfile)
    platform: Platform = HUSKY
    gpr: GPRSensor = field(default_factory=lambda: load_topics().gpr)
    """The radar simulated: the MarsLGPR NOGGIN as the shipped topics file describes it."""


@dataclass(frozen=True)
class Record:
    """One message to write: its bag (log) time, role, and what the builder needs."""

    log_ns: int
    role: str
    seq: int
    stamp_ns: int
    fields: tuple[Any, ...]

    def __lt__(self, other: Record) -> bool:
        return self.log_ns < other.log_ns


@dataclass
class SyntheticSequence:
    name: str
    site: Site
    start_ns: int
    """Epoch time of t = 0, nanoseconds."""
    config: SynthConfig
    trajectory: Trajectory
    slip: np.ndarray
    wheels: dict[str, np.ndarray]
    gpr: GPRMessages
    gpr_acquired: np.ndarray
    """Acquisition time of each trace, seconds since start."""
    imu: dict[str, np.ndarray]
    imu_order: np.ndarray
    """Published IMU samples in order (indices into ``imu``); repeats are the wrapper's duplicates."""
    joint_times: np.ndarray
    odom: dict[str, np.ndarray]
    reference: dict[str, np.ndarray]
    camera_times: np.ndarray
    transport_seed: int
    camera_seed: int

    def ns(self, t: np.ndarray | float) -> np.ndarray:
        return self.start_ns + np.round(np.asarray(t) * 1e9).astype(np.int64)

    @property
    def imu_duplicates(self) -> int:
        return int(self.imu_order.size - np.unique(self.imu_order).size)

    def message_counts(self) -> dict[str, int]:
        counts = {
            "gpr": len(self.gpr),
            "imu": int(self.imu_order.size),
            "wheels": int(self.joint_times.size),
            "odom": int(self.odom["stamp"].size),
        }
        if self.config.cameras:
            counts["camera_rgb"] = counts["camera_depth"] = int(self.camera_times.size)
        return counts

    def records(self, topics: TopicMap) -> Iterator[Record]:
        """Every message of the sequence in bag-time order; images are rendered on the fly."""
        rng = np.random.default_rng(self.transport_seed)
        streams = [
            self._gpr_records(rng),
            self._imu_records(rng),
            self._joint_records(topics, rng),
            self._odom_records(rng),
        ]
        if self.config.cameras:
            streams.append(self._camera_records(rng))
        return heapq.merge(*streams)

    def _delays(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return np.round(rng.uniform(0.2e6, 2e6, n)).astype(np.int64)

    def _gpr_records(self, rng: np.random.Generator) -> Iterator[Record]:
        stamps = self.ns(self.gpr.stamps)
        logs = stamps + self._delays(stamps.size, rng)
        for i in range(len(self.gpr)):
            yield Record(int(logs[i]), "gpr", i, int(stamps[i]), (FRAMES["gpr"], self.gpr.payload(i)))

    def _imu_records(self, rng: np.random.Generator) -> Iterator[Record]:
        stamps = self.ns(self.imu["stamp"])
        logs = stamps + self._delays(stamps.size, rng)
        q, w, a = self.imu["orientation"], self.imu["angular_velocity"], self.imu["linear_acceleration"]
        previous = -1
        for seq, k in enumerate(self.imu_order):
            log = int(logs[k]) + (100_000 if k == previous else 0)
            previous = k
            yield Record(log, "imu", seq, int(stamps[k]), (FRAMES["imu"], q[k], w[k], a[k]))

    def _joint_records(self, topics: TopicMap, rng: np.random.Generator) -> Iterator[Record]:
        sensor = topics.wheels
        if sensor is None or sensor.units != "radians" or (len(sensor.left), len(sensor.right)) != (2, 2):
            raise ParameterError(
                "topics", f"{topics.source}: synth simulates a Husky: [roles.wheels] needs two joints a side in radians"
            )
        names = list(sensor.joints)
        traj = self.trajectory
        # The simulated wheels, left side first as the description lists them.
        wheels = ("front_left", "rear_left", "front_right", "rear_right")
        positions = np.stack([np.interp(self.joint_times, traj.t, self.wheels[w]) for w in wheels])
        velocities = np.gradient(positions, self.joint_times, axis=1) if self.joint_times.size > 1 else positions * 0
        stamps = self.ns(self.joint_times)
        logs = stamps + self._delays(stamps.size, rng)
        for i in range(stamps.size):
            yield Record(int(logs[i]), "wheels", i, int(stamps[i]), (names, positions[:, i], velocities[:, i]))

    def _odom_records(self, rng: np.random.Generator) -> Iterator[Record]:
        o = self.odom
        stamps = self.ns(o["stamp"])
        logs = stamps + self._delays(stamps.size, rng)
        for i in range(stamps.size):
            fields = (o["x"][i], o["y"][i], o["yaw"][i], o["v"][i], o["omega"][i])
            yield Record(int(logs[i]), "odom", i, int(stamps[i]), fields)

    def _camera_records(self, rng: np.random.Generator) -> Iterator[Record]:
        width, height = self.config.camera_size
        camera = Camera(width, height, np.random.default_rng(self.camera_seed))
        pose = self.trajectory.at(self.camera_times)
        stamps = self.ns(self.camera_times)
        logs = stamps + self._delays(stamps.size, rng)
        for i in range(stamps.size):
            s, yaw = float(pose["along_track"][i]), float(pose["yaw"][i])
            frame = (FRAMES["camera"], width, height)
            yield Record(int(logs[i]), "camera_rgb", i, int(stamps[i]), (*frame, "bgra8", camera.rgb(s, yaw)))
            yield Record(
                int(logs[i]) + 50_000,
                "camera_depth",
                i,
                int(stamps[i]),
                (*frame, "32FC1", camera.depth(s, yaw)),
            )

    def truth(self) -> dict[str, np.ndarray]:
        """Arrays of the truth file: high-rate motion and per-trace, per-message GPR truth."""
        traj, p = self.trajectory, self.config.platform
        antenna = antenna_positions({"x": traj.x, "y": traj.y, "yaw": traj.yaw}, p)
        at_trace = traj.at(self.gpr_acquired)
        trace_antenna = antenna_positions(at_trace, p)
        counts = self.gpr.counts
        message_of_trace = np.repeat(np.arange(len(self.gpr)), counts)
        last = self.gpr.offsets[1:] - 1
        carrying = counts > 0
        along_last = np.full(len(self.gpr), np.nan)
        along_last[carrying] = at_trace["along_track"][last[carrying]]
        previous = np.concatenate([[0.0], _ffill(along_last)[:-1]])
        displacement = np.where(carrying, along_last - np.nan_to_num(previous), 0.0)
        epoch = self.start_ns / 1e9
        return {
            "stamp": traj.t + epoch,
            "x": traj.x,
            "y": traj.y,
            "yaw": traj.yaw,
            "v": traj.v,
            "omega": traj.omega,
            "along_track": traj.along_track,
            "slip": self.slip,
            "segment": traj.segment,
            "antenna_xy": antenna,
            "gpr_trace_time": self.gpr_acquired + epoch,
            "gpr_trace_message": message_of_trace,
            "gpr_trace_along_track": at_trace["along_track"],
            "gpr_trace_antenna_xy": trace_antenna,
            "gpr_trace_glitch": self.gpr.glitch,
            "gpr_message_stamp": self.gpr.stamps + epoch,
            "gpr_message_traces": counts,
            "gpr_message_kind": self.gpr.kinds,
            "gpr_message_displacement": displacement,
            "imu_duplicates": np.array(self.imu_duplicates),
        }


def _ffill(values: np.ndarray) -> np.ndarray:
    """Carry the last finite value forward over NaNs (a leading NaN stays NaN)."""
    index = np.where(np.isfinite(values), np.arange(values.size), 0)
    np.maximum.accumulate(index, out=index)
    return values[index]


def simulate(
    name: str, site: Site, start_ns: int, config: SynthConfig, seed: np.random.SeedSequence
) -> SyntheticSequence:
    """Simulate a whole sequence (all but the images) from its own seed."""
    drive_seed, slip_seed, ground_seed, gpr_seed, sensor_seed, transport_seed, camera_seed = seed.spawn(7)
    p, s = config.platform, config.sensors
    traj = drive(config.duration_s, 1.0 / TRUTH_RATE_HZ, np.random.default_rng(drive_seed), config.drive)
    slip_rng = np.random.default_rng(slip_seed)
    slip_ratio = slip(traj, site, slip_rng, p)
    wheels = wheel_angles(traj, slip_ratio, slip_rng, p)

    rng = np.random.default_rng(gpr_seed)
    assert config.gpr.trigger_period_s is not None, "a simulated radar has a trigger period"
    period = config.gpr.trigger_period_s
    acquired = np.arange(rng.uniform(0.3, 0.3 + period), traj.t[-1] - 0.1, period)
    acquired = acquired + rng.normal(0.0, 0.001, acquired.size)
    antenna = antenna_positions(traj.at(acquired), p)
    base = np.column_stack([traj.x, traj.y])
    points = np.vstack([antenna, base])
    margin = config.radar.max_offset_m + 0.5
    bounds = (*(points.min(axis=0) - margin), *(points.max(axis=0) + margin))
    ground = Subsurface.generate(site, bounds, np.random.default_rng(ground_seed))
    radar = Radar(ground, site.noise_mv, config.gpr, config.radar)
    traces = radar.acquire(antenna, acquired, rng)
    glitch = add_glitches(traces, config.quirks.glitch_rate, rng)
    gpr = package(traces, glitch, acquired, config.quirks, rng)

    sensor_rng = np.random.default_rng(sensor_seed)
    imu_times = sample_times(traj, s.imu_rate_hz, sensor_rng)
    joint_times = sample_times(traj, s.joint_rate_hz, sensor_rng)
    odom_times = sample_times(traj, s.odom_rate_hz, sensor_rng)
    reference_times = sample_times(traj, s.reference_rate_hz, sensor_rng)
    camera_times = sample_times(traj, s.camera_rate_hz, sensor_rng)
    return SyntheticSequence(
        name=name,
        site=site,
        start_ns=start_ns,
        config=config,
        trajectory=traj,
        slip=slip_ratio,
        wheels=wheels,
        gpr=gpr,
        gpr_acquired=acquired,
        imu=imu(traj, imu_times, s, sensor_rng),
        imu_order=duplicate_stamps(imu_times, s.imu_duplicate_rate, sensor_rng),
        joint_times=joint_times,
        odom=wheel_odometry(odom_times, wheels, traj, p),
        reference=reference_poses(traj, reference_times, s, sensor_rng),
        camera_times=camera_times,
        transport_seed=int(transport_seed.generate_state(1)[0]),
        camera_seed=int(camera_seed.generate_state(1)[0]),
    )
