"""The ground under a site: layer interfaces with smooth relief and buried point scatterers."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from .sites import Site

C_M_PER_NS = 0.299792458
"""Speed of light in vacuum, metres per nanosecond."""


def reflection_coefficient(eps_above: np.ndarray | float, eps_below: np.ndarray | float) -> np.ndarray:
    """Normal-incidence reflection coefficient between two media (the paper's equation 1)."""
    a, b = np.sqrt(eps_above), np.sqrt(eps_below)
    return np.asarray((a - b) / (a + b))


@dataclass(frozen=True)
class DepthField:
    """Depth of an interface over the plane: a mean plus a sum of plane waves."""

    mean: float
    amplitudes: np.ndarray
    wavevectors: np.ndarray  # (K, 2), radians per metre
    phases: np.ndarray

    @classmethod
    def random(cls, mean: float, relief: float, rng: np.random.Generator) -> DepthField:
        # Smooth relief on 4 to 30 m scales plus centimetre roughness on 0.3 to 1 m scales.
        wavelengths = np.concatenate([rng.uniform(4.0, 30.0, 4), rng.uniform(0.3, 1.0, 3)])
        amplitudes = np.concatenate([np.full(4, relief / 2.0), np.full(3, 0.01)])
        angles = rng.uniform(0.0, 2.0 * np.pi, wavelengths.size)
        k = 2.0 * np.pi / wavelengths
        wavevectors = np.stack([k * np.cos(angles), k * np.sin(angles)], axis=1)
        return cls(mean, amplitudes, wavevectors, rng.uniform(0.0, 2.0 * np.pi, wavelengths.size))

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        return self.mean + np.sin(xy @ self.wavevectors.T + self.phases) @ self.amplitudes


@dataclass(frozen=True)
class Subsurface:
    """One random realisation of a site's ground, covering a rectangle of the plane."""

    site: Site
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax
    interfaces: tuple[DepthField, ...]
    permittivities: np.ndarray  # top layer first, then below each interface
    scatterer_xyz: np.ndarray  # (S, 3), z is depth (positive down)
    scatterer_reflectivity: np.ndarray  # (S,)
    rebar_offset: np.ndarray  # (2,) grid origin of the rebar lines, metres

    @classmethod
    def generate(cls, site: Site, bounds: tuple[float, float, float, float], rng: np.random.Generator) -> Subsurface:
        xmin, ymin, xmax, ymax = bounds
        interfaces = tuple(
            DepthField.random(i.depth_m * rng.uniform(0.85, 1.15), i.relief_m, rng) for i in site.interfaces
        )
        permittivities = np.array([site.permittivity] + [i.permittivity_below for i in site.interfaces], dtype=float)
        area = (xmax - xmin) * (ymax - ymin)
        count = int(rng.poisson(site.scatterer_density * area))
        xyz = np.column_stack(
            [
                rng.uniform(xmin, xmax, count),
                rng.uniform(ymin, ymax, count),
                rng.uniform(*site.scatterer_depth_m, count),
            ]
        )
        eps = rng.uniform(*site.scatterer_permittivity, count)
        # Size and orientation make some objects far stronger than others.
        size = rng.lognormal(0.0, 0.5, count)
        reflectivity = reflection_coefficient(site.permittivity, eps) * size
        return cls(
            site=site,
            bounds=bounds,
            interfaces=interfaces,
            permittivities=permittivities,
            scatterer_xyz=xyz,
            scatterer_reflectivity=reflectivity,
            rebar_offset=rng.uniform(0.0, site.rebar_spacing_m or 1.0, 2),
        )

    @property
    def velocities(self) -> np.ndarray:
        """Wave speed in each layer, m/ns."""
        return C_M_PER_NS / np.sqrt(self.permittivities)

    def interface_depths(self, xy: np.ndarray) -> np.ndarray:
        """Depth of every interface below each point, shape (interfaces, N); never crossing."""
        depths = np.array([field(xy) for field in self.interfaces]).reshape(len(self.interfaces), -1)
        for k in range(1, depths.shape[0]):
            depths[k] = np.maximum(depths[k], depths[k - 1] + 0.05)
        return depths

    def one_way_time(self, xy: np.ndarray, depth: np.ndarray, interfaces: np.ndarray | None = None) -> np.ndarray:
        """Vertical one-way travel time (ns) from the surface to ``depth`` below each point;
        ``interfaces`` are ``interface_depths(xy)`` when the caller has them already."""
        interfaces = self.interface_depths(xy) if interfaces is None else interfaces
        tops = np.vstack([np.zeros(len(xy)), interfaces])
        bottoms = np.vstack([tops[1:], np.full(len(xy), np.inf)])
        thickness = np.clip(depth[None, :], tops, bottoms) - tops
        return (thickness / self.velocities[:, None]).sum(axis=0)

    def mean_velocity(self, xy: np.ndarray, depth: np.ndarray) -> np.ndarray:
        return depth / np.maximum(self.one_way_time(xy, depth), 1e-9)

    @cached_property
    def scatterer_velocity(self) -> np.ndarray:
        """Mean wave speed between the surface and each scatterer, m/ns."""
        return self.mean_velocity(self.scatterer_xyz[:, :2], self.scatterer_xyz[:, 2])

    @cached_property
    def scatterer_index(self) -> cKDTree:
        return cKDTree(self.scatterer_xyz[:, :2])
