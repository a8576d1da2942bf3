"""GPR forward model: the trace a NOGGIN 500 would record at a point above a subsurface.

Each trace (200 samples, 100 ps apart) is a sum of 500 MHz Ricker wavelets:
- the direct wave (transmitter to receiver through the air) and the ground-surface reflection,
  identical at every position: the strong band that background removal takes out;
- one echo per layer interface below the antenna, at the two-way vertical travel time through
  the layers, with the normal-incidence reflection coefficient of the paper's equation 1;
- one echo per buried point scatterer within reach, at the two-way slant travel time and
  weighted by a wide beam pattern, so neighbouring positions see the same objects along
  hyperbolas: this is what makes displacement learnable from a window of traces;
- on concrete, the rebar grid (line reflectors).
Every path is attenuated by ``exp(-2 alpha r)`` and geometric spreading. An acquisition adds a
slow "wow" drift (what dewow removes) and receiver noise, and the receiver's compression keeps a
valid trace inside +-50 mV; only the driver's glitches go beyond (see ``driver.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..sensors import GPRSensor
from .processes import ou_process
from .subsurface import C_M_PER_NS, Subsurface, reflection_coefficient

_CHUNK = 128  # traces per vectorised block: bounds the memory of the echo matrix


@dataclass(frozen=True)
class RadarSettings:
    time_zero_ns: float = 2.0
    """Arrival of the direct wave in the recording window."""
    antenna_height_m: float = 0.08
    tx_amplitude_mv: float = 40.0
    direct_wave_mv: float = 22.0
    beam_half_width_deg: float = 35.0
    """Angle off nadir at which the two-way beam gain falls to one half."""
    max_offset_m: float = 2.5
    """Scatterers further than this horizontally from the antenna are not rendered."""
    spreading_m: float = 0.5
    scatterer_gain: float = 2.5
    rebar_gain: float = 0.15
    wow_mv: float = 1.5
    wow_timescale_s: float = 60.0
    receiver_limit_mv: float = 49.0


def ricker(t_ns: np.ndarray, frequency_ghz: float) -> np.ndarray:
    """Ricker (Mexican-hat) wavelet of unit peak centred on t = 0."""
    arg = (np.pi * frequency_ghz * t_ns) ** 2
    return (1.0 - 2.0 * arg) * np.exp(-arg)


class Radar:
    """Render traces for antenna positions over one subsurface."""

    def __init__(
        self,
        subsurface: Subsurface,
        noise_mv: float,
        sensor: GPRSensor,
        settings: RadarSettings = RadarSettings(),
    ) -> None:
        self.subsurface = subsurface
        self.noise_mv = noise_mv
        self.settings = settings
        if sensor.samples is None or sensor.centre_frequency_mhz is None:
            raise ParameterError("sensor", "needs samples and centre_frequency_mhz to simulate a radar")
        self.frequency_ghz = sensor.centre_frequency_mhz / 1000.0
        self.time_ns = np.arange(sensor.samples) * sensor.sample_interval_ns
        self._surface_ns = settings.time_zero_ns + 2.0 * settings.antenna_height_m / C_M_PER_NS
        self._ground_r = float(reflection_coefficient(1.0, subsurface.permittivities[0]))
        self._into_ground = 1.0 - self._ground_r**2
        self._background = self._direct_and_surface()

    def _wavelets(self, delays_ns: np.ndarray, amplitudes: np.ndarray) -> np.ndarray:
        return amplitudes[:, None] * ricker(self.time_ns[None, :] - delays_ns[:, None], self.frequency_ghz)

    def _direct_and_surface(self) -> np.ndarray:
        s = self.settings
        delays = np.array([s.time_zero_ns, self._surface_ns])
        amps = np.array([s.direct_wave_mv, s.tx_amplitude_mv * self._ground_r])
        return self._wavelets(delays, amps).sum(axis=0)

    def _path_loss(self, path_m: np.ndarray) -> np.ndarray:
        alpha = self.subsurface.site.attenuation_np_per_m
        return np.exp(-2.0 * alpha * path_m) / (1.0 + path_m / self.settings.spreading_m)

    def _beam(self, horizontal_m: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        theta = np.arctan2(horizontal_m, depth_m)
        half = np.deg2rad(self.settings.beam_half_width_deg)
        return np.exp(-np.log(2.0) * (theta / half) ** 2)

    def _layers(self, xy: np.ndarray) -> np.ndarray:
        ground = self.subsurface
        depths = ground.interface_depths(xy)
        eps = ground.permittivities
        out = np.zeros((len(xy), self.time_ns.size))
        transmission = self._into_ground
        for k in range(depths.shape[0]):
            r = float(reflection_coefficient(eps[k], eps[k + 1]))
            delay = self._surface_ns + 2.0 * ground.one_way_time(xy, depths[k], depths)
            amp = self.settings.tx_amplitude_mv * transmission * r * self._path_loss(depths[k])
            out += self._wavelets(delay, amp)
            transmission *= 1.0 - r * r
        return out

    def _scatterers(self, xy: np.ndarray) -> np.ndarray:
        ground = self.subsurface
        out = np.zeros((len(xy), self.time_ns.size))
        if ground.scatterer_xyz.shape[0] == 0:
            return out
        neighbours = ground.scatterer_index.query_ball_point(xy, r=self.settings.max_offset_m)
        counts = np.array([len(n) for n in neighbours])
        if counts.sum() == 0:
            return out
        trace = np.repeat(np.arange(len(xy)), counts)
        obj = np.concatenate([np.asarray(n, dtype=np.intp) for n in neighbours if n])
        horizontal = np.hypot(*(xy[trace] - ground.scatterer_xyz[obj, :2]).T)
        depth = ground.scatterer_xyz[obj, 2]
        slant = np.hypot(horizontal, depth)
        delay = self._surface_ns + 2.0 * slant / ground.scatterer_velocity[obj]
        amp = (
            self.settings.tx_amplitude_mv
            * self.settings.scatterer_gain
            * self._into_ground
            * ground.scatterer_reflectivity[obj]
            * self._beam(horizontal, depth)
            * self._path_loss(slant)
        )
        echoes = self._wavelets(delay, amp)
        hit = counts > 0
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])[hit]
        out[hit] = np.add.reduceat(echoes, starts, axis=0)
        return out

    def _rebar(self, xy: np.ndarray) -> np.ndarray:
        ground = self.subsurface
        spacing = ground.site.rebar_spacing_m
        out = np.zeros((len(xy), self.time_ns.size))
        if spacing is None:
            return out
        depth = ground.site.rebar_depth_m
        reach = int(np.ceil(self.settings.max_offset_m / spacing))
        offsets = np.arange(-reach, reach + 1)
        velocity = C_M_PER_NS / np.sqrt(ground.permittivities[0])
        r_steel = -1.0
        for axis in (0, 1):  # bars along y (at fixed x), then bars along x (at fixed y)
            coord = xy[:, axis] - ground.rebar_offset[axis]
            nearest = np.round(coord / spacing)
            horizontal = np.abs(coord[:, None] - (nearest[:, None] + offsets[None, :]) * spacing)
            slant = np.hypot(horizontal, depth).ravel()
            delay = self._surface_ns + 2.0 * slant / velocity
            amp = (
                self.settings.tx_amplitude_mv
                * self.settings.rebar_gain
                * self._into_ground
                * r_steel
                * self._beam(horizontal.ravel(), np.full(slant.size, depth))
                * self._path_loss(slant)
            )
            out += self._wavelets(delay, amp).reshape(len(xy), offsets.size, -1).sum(axis=1)
        return out

    def clean(self, xy: np.ndarray) -> np.ndarray:
        """Noise-free traces (mV) at antenna positions ``xy`` (N, 2), before the receiver."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.empty((len(xy), self.time_ns.size))
        for start in range(0, len(xy), _CHUNK):
            block = xy[start : start + _CHUNK]
            out[start : start + _CHUNK] = (
                self._background + self._layers(block) + self._scatterers(block) + self._rebar(block)
            )
        return out

    def wow(self, times_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Low-frequency drift of each trace: an offset, a ramp and a decay whose sizes wander."""
        times_s = np.asarray(times_s, dtype=float)
        grid_dt = 1.0
        grid = np.arange(times_s.min() - 1.0, times_s.max() + 2.0, grid_dt) if times_s.size else np.empty(0)
        s = self.settings
        coefficients = [
            np.interp(times_s, grid, ou_process(grid.size, grid_dt, 0.0, s.wow_mv, s.wow_timescale_s, rng))
            for _ in range(3)
        ]
        tau = self.time_ns / self.time_ns[-1]
        shapes = np.stack([np.ones_like(tau), tau, np.exp(-self.time_ns / 6.0)])
        return np.stack(coefficients, axis=1) @ shapes

    def acquire(self, xy: np.ndarray, times_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Recorded traces (float32 mV) at positions ``xy`` taken at ``times_s``."""
        signal = self.clean(xy) + self.wow(times_s, rng)
        signal += rng.normal(0.0, self.noise_mv, signal.shape)
        limit = self.settings.receiver_limit_mv
        return (limit * np.tanh(signal / limit)).astype(np.float32)
