"""The CMU-GPR source: a sequence's CSV folder (or its zip) as the pipeline's raw streams.

Its GPR amplitudes stay int16 counts here; the rig's description (``manifests/topics/cmu-gpr.toml``:
``units = "counts"``, ``scale = "50 / 32767"``) turns them into mV in cleaning, as for any rig.
The total station is the reference: positions only, so the heading is the IMU's (or the
track's), and the file says which.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..bags.cmu_gpr import CMU_GPR_FILES, CmuGprFolder, find_cmu_gpr, read_cmu_gpr
from ..bags.formats import CMU_GPR, CMU_GPR_ZIP
from ..errors import DataError
from ..topics import TopicMap
from .raw import Progress, RawStreams, Rows


@dataclass(frozen=True)
class CmuGprSource:
    """A CMU-GPR sequence: its extracted folder, or its zip (opened only when read, so a damaged
    archive fails its own sequence, not the planning of every other)."""

    path: Path

    @property
    def format(self) -> str:
        return CMU_GPR_ZIP if self.path.suffix.lower() == ".zip" else CMU_GPR

    def folder(self) -> CmuGprFolder:
        found = find_cmu_gpr(self.path)
        if found is None:
            raise DataError(f"{self.path}: no CMU-GPR sequence (no gpr_meas.csv) in it any more")
        return found

    def files(self) -> list[Path]:
        return [self.path] if self.format == CMU_GPR_ZIP else self.folder().files()

    def describe(self) -> str:
        return f"the CMU-GPR {'archive' if self.format == CMU_GPR_ZIP else 'folder'} {self.path}"

    def read(
        self, topics: TopicMap, allow_partial: bool, progress: Progress | None, reader: str = "auto"
    ) -> RawStreams:
        """The CSV files, read whole (``reader`` concerns bags only)."""
        folder = self.folder()
        log = read_cmu_gpr(folder)
        if progress is not None:
            rows = len(log.gpr_stamps) + len(log.total_station.stamps)
            progress(rows, rows)
        warnings = list(log.warnings)
        imu = wheels = None
        if log.imu is not None and "imu" in topics.roles:
            q = log.imu.orientation
            imu = Rows(log.imu.stamps, np.column_stack([q, log.imu.gyro, log.imu.accel]))
        elif "imu" in topics.roles and not topics.role("imu").optional:
            warnings.append(f"no {CMU_GPR_FILES['imu'][0]} in {folder.where} (the file has no imu data)")
        if log.wheels is not None and "wheels" in topics.roles:
            wheels = Rows(log.wheels.stamps, log.wheels.distance.reshape(-1, 1))
        elif "wheels" in topics.roles and not topics.role("wheels").optional:
            warnings.append(f"no {CMU_GPR_FILES['wheels'][0]} in {folder.where} (the file has no wheels data)")
        return RawStreams(
            source=folder.where,
            gpr_stamps=log.gpr_stamps,
            gpr_payloads=list(log.gpr_counts),
            imu=imu,
            wheels=wheels,
            reference=Rows(log.total_station.stamps, log.total_station.position),
            reference_source=folder.location(CMU_GPR_FILES["total_station"][0]),
            warnings=warnings,
            counts=dict(log.counts),
            reader="csv",
        )
