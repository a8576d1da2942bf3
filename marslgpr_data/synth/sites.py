"""Terrain sites of the synthetic Mars-analog world, each with its subsurface and its slip.

The figures are those of ``docs/synthetic.md``: 10 to 16 point scatterers per square metre in the top
1.5 m on the Mars-analog sites, attenuation at most 1 Np/m except clay (about 3 Np/m), slip
20 to 45 % on sand, about 10 % on rocky ground and about 1 % or less on concrete, raw noise
0.3 to 0.5 mV. Every sequence draws a new random subsurface from its site's description.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import UsageError


@dataclass(frozen=True)
class Interface:
    """A layer interface: mean depth, smooth relief around it, permittivity below it."""

    depth_m: float
    relief_m: float
    permittivity_below: float


@dataclass(frozen=True)
class Site:
    name: str
    description: str
    permittivity: float
    """Relative permittivity of the top material (sets the wave speed c / sqrt(eps))."""
    interfaces: tuple[Interface, ...]
    scatterer_density: float
    """Buried point scatterers per square metre of surface."""
    scatterer_depth_m: tuple[float, float]
    scatterer_permittivity: tuple[float, float]
    attenuation_np_per_m: float
    """Amplitude attenuation of the ground, nepers per metre of path."""
    slip_mean: float
    """Mean longitudinal wheel slip s = 1 - v / (omega R) on straight driving."""
    slip_std: float
    slip_range: tuple[float, float]
    slip_timescale_s: float
    turn_slip: float
    """Extra slip added during a pure turn (skid steering); scaled by how much the motion turns."""
    noise_mv: float
    """Standard deviation of the receiver noise on one raw trace, mV."""
    rebar_spacing_m: float | None = None
    rebar_depth_m: float = 0.06


SITES: dict[str, Site] = {
    site.name: site
    for site in (
        Site(
            name="sand",
            description="aeolian sand plain: high, variable slip, few scatterers",
            permittivity=3.2,
            interfaces=(Interface(0.55, 0.15, 5.5), Interface(1.1, 0.2, 8.0)),
            scatterer_density=10.0,
            scatterer_depth_m=(0.1, 1.5),
            scatterer_permittivity=(6.0, 9.0),
            attenuation_np_per_m=0.3,
            slip_mean=0.32,
            slip_std=0.07,
            slip_range=(0.2, 0.45),
            slip_timescale_s=25.0,
            turn_slip=0.25,
            noise_mv=0.4,
        ),
        Site(
            name="clay",
            description="cracked clay: strong attenuation, little to learn",
            permittivity=11.0,
            interfaces=(Interface(0.35, 0.1, 16.0),),
            scatterer_density=12.0,
            scatterer_depth_m=(0.05, 1.0),
            scatterer_permittivity=(5.0, 7.0),
            attenuation_np_per_m=3.0,
            slip_mean=0.08,
            slip_std=0.02,
            slip_range=(0.04, 0.14),
            slip_timescale_s=30.0,
            turn_slip=0.2,
            noise_mv=0.35,
        ),
        Site(
            name="wash",
            description="rocky wash: many scatterers, moderate slip",
            permittivity=5.0,
            interfaces=(Interface(0.6, 0.2, 9.0),),
            scatterer_density=16.0,
            scatterer_depth_m=(0.05, 1.5),
            scatterer_permittivity=(7.0, 12.0),
            attenuation_np_per_m=0.6,
            slip_mean=0.10,
            slip_std=0.02,
            slip_range=(0.06, 0.15),
            slip_timescale_s=20.0,
            turn_slip=0.2,
            noise_mv=0.4,
        ),
        Site(
            name="concrete",
            description="reinforced concrete, CMU-GPR-like: no slip, rebar grid",
            permittivity=6.5,
            interfaces=(Interface(0.2, 0.005, 9.0), Interface(0.9, 0.05, 12.0)),
            scatterer_density=8.0,
            scatterer_depth_m=(0.03, 1.2),
            scatterer_permittivity=(1.0, 4.0),
            attenuation_np_per_m=0.5,
            slip_mean=0.004,
            slip_std=0.001,
            slip_range=(0.002, 0.006),
            slip_timescale_s=30.0,
            turn_slip=0.15,
            noise_mv=0.3,
            rebar_spacing_m=0.3,
        ),
    )
}


def get_site(name: str) -> Site:
    try:
        return SITES[name]
    except KeyError:
        raise UsageError(f"unknown site {name!r}; choose from {', '.join(SITES)}") from None
