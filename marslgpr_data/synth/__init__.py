"""A synthetic Mars-analog world that writes real ROS bags (and CMU-GPR CSV files) and knows the truth.

``synthesize(out_dir, ...)`` is the entry point; ``simulate`` gives one sequence in memory.
See ``docs/synthetic.md`` for the physics and the file layout.
"""

from .driver import DriverQuirks
from .generate import plan_sequences, synthesize
from .output import CsvFormat, OutputFormat, parse_formats
from .radar import Radar, RadarSettings
from .rover import DriveProfile
from .sensors import SensorSettings
from .sequence import SynthConfig, SyntheticSequence, simulate
from .sites import SITES, Site, get_site
from .subsurface import Subsurface

__all__ = [
    "SITES",
    "CsvFormat",
    "DriveProfile",
    "DriverQuirks",
    "OutputFormat",
    "Radar",
    "RadarSettings",
    "SensorSettings",
    "Site",
    "Subsurface",
    "SynthConfig",
    "SyntheticSequence",
    "get_site",
    "parse_formats",
    "plan_sequences",
    "simulate",
    "synthesize",
]
