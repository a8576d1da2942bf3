"""How fast the synthetic B-scan decorrelates with distance, on each site.

For each site, one random ground (seed 1) and a straight 20 m line of antenna positions 1 cm
apart, rendered and recorded by the synthetic radar (noise included). The direct wave and
surface reflection (the mean over the line) and each trace's wow (``dewow``) are removed, then
the mean correlation coefficient of two traces is printed against how far apart they were
taken. At 1.67 Hz the rover moves 3 to 12 cm between stacked traces at its cruise speeds
(0.05 to 0.2 m/s) and 12 to 30 cm at its fast ones (0.2 to 0.5 m/s): where two traces no
longer correlate, a window of them holds no more about the distance than "at least this far".

::

    python benchmarks/bench_decorrelation.py
"""

from __future__ import annotations

import numpy as np

from marslgpr_data.datasets.filters import dewow
from marslgpr_data.synth import SynthConfig
from marslgpr_data.synth.radar import Radar
from marslgpr_data.synth.sites import SITES
from marslgpr_data.synth.subsurface import Subsurface

LAGS_CM = (1, 2, 4, 6, 8, 12, 16, 24, 32)


def main() -> None:
    config = SynthConfig()
    length, spacing = 20.0, 0.01
    x = np.arange(0.0, length, spacing)
    line = np.column_stack([x, np.zeros_like(x)])
    print("mean correlation of two traces against their distance apart")
    print(f"{'site':<10}{'rms mV':>7}" + "".join(f"{lag:>6}cm" for lag in LAGS_CM))
    for name, site in SITES.items():
        ground = Subsurface.generate(site, (-3.0, -3.0, length + 3.0, 3.0), np.random.default_rng(1))
        radar = Radar(ground, site.noise_mv, config.gpr, config.radar)
        traces = radar.acquire(line, np.arange(x.size) * 0.6, np.random.default_rng(0)).astype(float)
        anomaly = dewow(traces - traces.mean(axis=0))
        anomaly -= anomaly.mean(axis=1, keepdims=True)
        unit = anomaly / np.linalg.norm(anomaly, axis=1, keepdims=True)
        row = [float((unit[:-lag] * unit[lag:]).sum(axis=1).mean()) for lag in LAGS_CM]
        print(f"{name:<10}{anomaly.std():7.2f}" + "".join(f"{c:8.2f}" for c in row))


if __name__ == "__main__":
    main()
