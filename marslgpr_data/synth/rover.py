"""The rover's motion, its wheel slip, and the wheel rotation the encoders count.

A drive is a sequence of segments, as a tele-operated survey is: cruises of 30 to 120 s at mostly
0.05 to 0.2 m/s (see ``docs/synthetic.md``), stops (about 10 % of the time), turns in place and short
reversals. The commanded speeds reach the body through a first-order lag, and the pose is
integrated at the IMU rate. Slip is longitudinal, ``s = 1 - v / (omega R)``: on sand the wheels
turn 25 to 80 % further than the ground moves, so the encoders overstate the distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

from ..platform import HUSKY, Platform
from .processes import ou_process
from .sites import Site

SEGMENT_KINDS = ("stop", "cruise", "turn", "reverse")


@dataclass(frozen=True)
class DriveProfile:
    cruise_s: tuple[float, float] = (30.0, 120.0)
    cruise_speed: tuple[float, float] = (0.05, 0.2)
    fast_speed: tuple[float, float] = (0.2, 0.5)
    fast_probability: float = 0.1
    stop_s: tuple[float, float] = (3.0, 10.0)
    reverse_s: tuple[float, float] = (5.0, 20.0)
    turn_rate: float = 0.4
    """rad/s of a turn in place."""
    curvature_std: float = 0.08
    """1/m: how much a cruise curves."""
    segment_weights: tuple[float, float, float, float] = (0.45, 0.35, 0.12, 0.08)
    """Relative chance of stop, cruise, turn, reverse after each segment."""
    time_constant_s: float = 0.5


@dataclass(frozen=True)
class Trajectory:
    """The true motion of ``base_link`` on the plane, sampled uniformly."""

    t: np.ndarray
    """Seconds since the start of the sequence."""
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    v: np.ndarray
    """Signed forward speed, m/s."""
    omega: np.ndarray
    """Yaw rate, rad/s."""
    segment: np.ndarray
    """Index into ``SEGMENT_KINDS`` of what the rover was doing."""

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0])

    @property
    def along_track(self) -> np.ndarray:
        """Signed distance driven along the body x axis since the start, metres."""
        return np.concatenate([[0.0], np.cumsum(0.5 * (self.v[1:] + self.v[:-1]) * self.dt)])

    @property
    def accel(self) -> np.ndarray:
        return np.gradient(self.v, self.dt)

    def at(self, times: np.ndarray) -> dict[str, np.ndarray]:
        """Pose and along-track distance interpolated at ``times`` (seconds)."""
        yaw = np.interp(times, self.t, np.unwrap(self.yaw))
        return {
            "x": np.interp(times, self.t, self.x),
            "y": np.interp(times, self.t, self.y),
            "yaw": yaw,
            "along_track": np.interp(times, self.t, self.along_track),
        }


def plan_commands(
    duration: float, dt: float, rng: np.random.Generator, profile: DriveProfile = DriveProfile()
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Commanded speed and yaw rate at each step, and the segment kind."""
    n = round(duration / dt) + 1
    v_cmd, w_cmd, kind = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int8)
    start = round(rng.uniform(1.0, 3.0) / dt)  # the rover idles while logging starts
    weights = np.array(profile.segment_weights) / sum(profile.segment_weights)
    previous = 0
    while start < n:
        k = int(rng.choice(4, p=weights))
        if k == previous == 0:
            k = 1
        if k == 0:
            length, v, w = rng.uniform(*profile.stop_s), 0.0, 0.0
        elif k == 1:
            fast = rng.random() < profile.fast_probability
            v = rng.uniform(*(profile.fast_speed if fast else profile.cruise_speed))
            length = rng.uniform(*profile.cruise_s)
            w = v * rng.normal(0.0, profile.curvature_std)
        elif k == 2:
            angle = rng.uniform(np.pi / 6, np.pi)
            v, w = 0.0, profile.turn_rate * rng.choice([-1.0, 1.0])
            length = angle / profile.turn_rate
        else:
            v = -rng.uniform(*profile.cruise_speed)
            length, w = rng.uniform(*profile.reverse_s), v * rng.normal(0.0, profile.curvature_std)
        stop = min(n, start + max(1, round(length / dt)))
        v_cmd[start:stop], w_cmd[start:stop], kind[start:stop] = v, w, k
        start, previous = stop, k
    return v_cmd, w_cmd, kind


def _lag(command: np.ndarray, dt: float, time_constant: float) -> np.ndarray:
    a = np.exp(-dt / time_constant)
    return lfilter([1.0 - a], [1.0, -a], command, zi=[a * command[0]])[0]


def drive(duration: float, dt: float, rng: np.random.Generator, profile: DriveProfile = DriveProfile()) -> Trajectory:
    """Simulate a drive starting at the origin, facing +x (the reference map frame)."""
    v_cmd, w_cmd, kind = plan_commands(duration, dt, rng, profile)
    v = _lag(v_cmd, dt, profile.time_constant_s)
    omega = _lag(w_cmd, dt, profile.time_constant_s * 0.6)
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * dt)])
    heading = 0.5 * (yaw[1:] + yaw[:-1])
    step = 0.5 * (v[1:] + v[:-1]) * dt
    x = np.concatenate([[0.0], np.cumsum(step * np.cos(heading))])
    y = np.concatenate([[0.0], np.cumsum(step * np.sin(heading))])
    t = np.arange(v.size) * dt
    return Trajectory(t, x, y, yaw, v, omega, kind)


def antenna_positions(traj_pose: dict[str, np.ndarray], platform: Platform = HUSKY) -> np.ndarray:
    """GPR antenna position (N, 2) for base poses with ``x``, ``y``, ``yaw``."""
    lx, ly = platform.gpr_lever_arm
    c, s = np.cos(traj_pose["yaw"]), np.sin(traj_pose["yaw"])
    return np.column_stack([traj_pose["x"] + c * lx - s * ly, traj_pose["y"] + s * lx + c * ly])


def slip(traj: Trajectory, site: Site, rng: np.random.Generator, platform: Platform = HUSKY) -> np.ndarray:
    """Longitudinal slip at each step: the site's slowly varying slip, more in turns."""
    base = ou_process(traj.t.size, traj.dt, site.slip_mean, site.slip_std, site.slip_timescale_s, rng)
    base = np.clip(base, *site.slip_range)
    turning = np.abs(traj.omega) * platform.wheel_separation / 2.0
    share = turning / (np.abs(traj.v) + turning + 1e-3)
    return np.clip(base + site.turn_slip * share**2, 0.0, 0.9)


def wheel_angles(
    traj: Trajectory, slip_ratio: np.ndarray, rng: np.random.Generator, platform: Platform = HUSKY
) -> dict[str, np.ndarray]:
    """Joint positions (radians) of the four wheels, quantised to encoder ticks.

    The ground under each side moves at ``v -+ omega W / 2``; a slipping wheel turns
    ``1 / (1 - s)`` times further. Front and rear of a side differ by a small wandering
    share, equal and opposite, so their average is the side's motion.
    """
    half = platform.wheel_separation / 2.0
    sides = {"left": traj.v - traj.omega * half, "right": traj.v + traj.omega * half}
    angles: dict[str, np.ndarray] = {}
    for side, ground in sides.items():
        rate = ground / (1.0 - slip_ratio) / platform.wheel_radius
        spread = ou_process(traj.t.size, traj.dt, 0.0, 0.004, 5.0, rng)
        for axle, sign in (("front", 1.0), ("rear", -1.0)):
            wheel_rate = rate * (1.0 + sign * spread)
            angle = np.concatenate([[0.0], np.cumsum(0.5 * (wheel_rate[1:] + wheel_rate[:-1]) * traj.dt)])
            tick = platform.radians_per_tick
            angles[f"{axle}_{side}"] = np.round(angle / tick) * tick
    return angles
