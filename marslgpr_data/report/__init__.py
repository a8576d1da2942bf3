"""The paper's experiments in one report: ``reproduce`` trains what is missing, evaluates the
displacement, runs the EKF with and without each model's GPR displacements, times the models,
and writes Markdown, CSV and PNG files with the paper's published figures beside (``docs/reproduce.md``)."""

from .reproduce import BASELINES, Callbacks, Report, reproduce
from .trajectories import TrajectoryResult, TrajectoryTable, ekf_method, trajectory_table

__all__ = [
    "BASELINES",
    "Callbacks",
    "Report",
    "TrajectoryResult",
    "TrajectoryTable",
    "ekf_method",
    "reproduce",
    "trajectory_table",
]
