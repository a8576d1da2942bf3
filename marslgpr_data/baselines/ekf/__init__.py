"""The EKF baseline of the MarsLGPR paper (section III-C): robot_localization's EKF in
two_d_mode, numpy only, fusing a sequence file's wheel odometry and IMU with a model's GPR
displacement (docs/ekf.md).

``run_ekf(path, predictions=...)`` gives an ``EKFTrajectory``, one state per GPR stamp;
``EKFConfig`` holds every number (``EKFConfig.default()``: the packaged ``default.toml``);
``EKF`` and ``Measurement`` are the filter itself; ``sequence_measurements`` what it fuses.
"""

from .config import STATE, EKFConfig
from .filter import EKF, Measurement, wrap_angle
from .measurements import STREAMS, GPRSteps, MeasurementStream, SequenceMeasurements, sequence_measurements
from .run import EKFTrajectory, run_ekf

__all__ = [
    "EKF",
    "STATE",
    "STREAMS",
    "EKFConfig",
    "EKFTrajectory",
    "GPRSteps",
    "Measurement",
    "MeasurementStream",
    "SequenceMeasurements",
    "run_ekf",
    "sequence_measurements",
    "wrap_angle",
]
