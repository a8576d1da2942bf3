"""The paper's figures other than its Table II (which ``baselines.evaluation.PUBLISHED`` holds),
as printed: the EKF's ATE (Table III), the inference runtime (Table IV), the ablation (Table V)
and the alpha and k sweeps (Figs. 7 and 8). All are on the real data; the report prints them
beside this toolkit's figures, never in the same column."""

from __future__ import annotations

from dataclasses import dataclass

EKF_WHEELS_IMU = "Encoder + IMU EKF"
EKF_WITH = "Encoder + IMU + {model} EKF"


@dataclass(frozen=True)
class PublishedATE:
    dataset: str
    sequence: str
    """As the paper names it."""
    wheels_imu_m: float
    with_gprformer_m: float


PUBLISHED_ATE: tuple[PublishedATE, ...] = (
    PublishedATE("CMU-GPR", "Sequence 3", 3.010, 2.903),
    PublishedATE("CMU-GPR", "Sequence 7", 2.113, 2.100),
    PublishedATE("MarsLGPR", "Sequence 01-12-17-01-44", 4.947, 2.576),
    PublishedATE("MarsLGPR", "Sequence 01-15-14-58-25", 8.485, 8.136),
)
"""Table III: RMSE ATE in metres after aligning in yaw, EKF with and without GPRFormer."""

PUBLISHED_RUNTIME: dict[str, dict[str, float]] = {
    "Wick.*": {"cpu_s": 0.0706, "gpu_s": 0.0640, "cpu_gb": 1.23, "gpu_gb": 2.66},
    "GPRFormer": {"cpu_s": 0.0034, "gpu_s": 0.0032, "cpu_gb": 1.90, "gpu_gb": 1.39},
}
"""Table IV: average inference runtime (s) and memory (GB) a prediction."""

PUBLISHED_ABLATION: tuple[tuple[str, float], ...] = (
    ("GPRFormer (all components)", 15.57),
    ("no B-scan filter", 16.58),
    ("no linear encoder", 16.94),
    ("dropout 0", 16.51),
    ("no sequence pooling", 18.25),
    ("one layer, one head", 20.37),
)
"""Table V: RMSE (mm) across the four MarsLGPR test sequences, one component removed at a time."""

PUBLISHED_ALPHA: tuple[tuple[float, float], ...] = (
    (0.1, 16.9800),
    (0.2, 16.8425),
    (0.3, 16.6746),
    (0.4, 17.5096),
    (0.5, 16.4878),
    (0.6, 16.5215),
    (0.7, 15.5738),
    (0.8, 17.2281),
    (0.9, 19.7217),
)
"""Fig. 7: RMSE (mm) with alpha frozen at each value (learned, it converged to 0.70102)."""

PUBLISHED_K: tuple[tuple[int, float], ...] = (
    (5, 17.7853),
    (10, 15.5738),
    (15, 16.0005),
    (20, 16.7262),
    (30, 16.7607),
    (40, 18.1925),
)
"""Fig. 8: RMSE (mm) for each B-scan length k."""
