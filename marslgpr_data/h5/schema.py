"""Layout of the per-sequence HDF5 file. This module is the only code that knows it.

Every dataset is declared once in ``SCHEMA`` with its dtype, trailing shape, units and meaning
(the root attributes in ``attributes``); ``sequence_image`` refuses arrays that do not match,
and ``docs/format.md`` documents the same table (a test keeps the two in step). A trailing size
written as a name (``samples``, ``joints``) is the file's own: every dataset of the file that
names it has the same size there. The ``imu``, ``wheels`` and ``odom`` groups are each present
whole or absent (the log had no such stream). Files of an older format version are read
through ``versions``, which turns what they record into the current layout. Datasets are
chunked, gzip-compressed (the filter every HDF5 reader has) with byte shuffling, and carry
fletcher32 checksums, so a flipped byte is caught on read.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Collection, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ..errors import DataError, ParameterError
from ..platform import Platform
from ..sensors import GPRSensor
from .attributes import GROUP_DESCRIPTIONS, Provenance

FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
STREAMS = ("gpr", "imu", "wheels", "odom", "reference")
"""The stream groups a file can hold, in the order its ``streams`` attribute lists them."""
OPTIONAL_GROUPS = ("imu", "wheels", "odom")
"""Groups a file holds only when its log had the stream."""
CHUNK_BYTES = 1 << 18
"""About 256 KiB a chunk: small enough to read one window's rows cheaply, big enough to compress."""
STAMP = "seconds since the Unix epoch (sensor header stamps)"


@dataclass(frozen=True)
class DatasetSpec:
    dtype: str
    tail: tuple[int | str, ...]
    """Shape after the first (row) axis; a name (``samples``) is a size the file decides."""
    units: str
    description: str
    stamps: str | None = None
    """The group's stamps dataset the rows align with (None: the dataset is itself stamps)."""
    optional: bool = False


def _stamps(group: str, what: str) -> tuple[str, DatasetSpec]:
    return f"{group}/stamps", DatasetSpec("float64", (), "s", f"{what}; {STAMP}, increasing")


SCHEMA: dict[str, DatasetSpec] = dict(
    [
        _stamps("gpr", "time of each stacked trace: the mean stamp of its kept members"),
        ("gpr/traces", DatasetSpec("float32", ("samples",), "mV", "cleaned, stacked traces", "gpr/stamps")),
        ("gpr/stack_count", DatasetSpec("uint8", (), "1", "raw traces averaged into each trace", "gpr/stamps")),
        _stamps("gpr/raw", "time of each raw trace (split traces of one message are spread back by the period)"),
        (
            "gpr/raw/traces",
            DatasetSpec(
                "float32",
                ("samples",),
                "mV",
                "every raw trace as recorded (absent with --no-keep-raw)",
                "gpr/raw/stamps",
                True,
            ),
        ),
        ("gpr/raw/reason", DatasetSpec("uint8", (), "code", "0 kept, 1 out of range, 2 not finite", "gpr/raw/stamps")),
        (
            "gpr/raw/stack",
            DatasetSpec("int64", (), "index", "row of gpr/traces it went into, -1 if dropped", "gpr/raw/stamps"),
        ),
        ("gpr/raw/message", DatasetSpec("int64", (), "index", "row of gpr/messages it came from", "gpr/raw/stamps")),
        _stamps("gpr/messages", "header stamp of every GPR message, sorted"),
        ("gpr/messages/n_traces", DatasetSpec("int32", (), "1", "traces the message carried", "gpr/messages/stamps")),
        (
            "gpr/messages/status",
            DatasetSpec("uint8", (), "code", "0 ok, 1 empty, 2 wrong length", "gpr/messages/stamps"),
        ),
        _stamps("imu", "IMU sample time, duplicates removed"),
        (
            "imu/orientation",
            DatasetSpec("float64", (4,), "quaternion x y z w", "fused orientation, IMU frame", "imu/stamps"),
        ),
        ("imu/yaw", DatasetSpec("float64", (), "rad", "yaw of the orientation, unwrapped", "imu/stamps")),
        ("imu/angular_velocity", DatasetSpec("float64", (3,), "rad/s", "gyroscope, IMU frame", "imu/stamps")),
        ("imu/linear_acceleration", DatasetSpec("float64", (3,), "m/s^2", "accelerometer, IMU frame", "imu/stamps")),
        _stamps("wheels", "wheel joint sample time"),
        (
            "wheels/position",
            DatasetSpec(
                "float64",
                ("joints",),
                "rad, ticks or m",
                "raw encoder values, one column per joint (left side first; named by the joints attribute), "
                "or the one signed distance of a distance encoder",
                "wheels/stamps",
            ),
        ),
        (
            "wheels/distance",
            DatasetSpec(
                "float64",
                (2,),
                "m",
                "left, right side distance since start (the mean of each side's joints; a distance encoder's in both)",
                "wheels/stamps",
            ),
        ),
        ("wheels/linear_velocity", DatasetSpec("float64", (), "m/s", "(v_r + v_l) / 2, body x", "wheels/stamps")),
        ("wheels/angular_velocity", DatasetSpec("float64", (), "rad/s", "(v_r - v_l) / W, body z", "wheels/stamps")),
        _stamps("odom", "wheel odometry (husky_velocity_controller) time"),
        ("odom/position", DatasetSpec("float64", (3,), "m", "dead-reckoned position, odom frame", "odom/stamps")),
        ("odom/yaw", DatasetSpec("float64", (), "rad", "dead-reckoned yaw, odom frame, unwrapped", "odom/stamps")),
        ("odom/linear_velocity", DatasetSpec("float64", (), "m/s", "twist linear x, body frame", "odom/stamps")),
        ("odom/angular_velocity", DatasetSpec("float64", (), "rad/s", "twist angular z, body frame", "odom/stamps")),
        _stamps("reference", "reference pose time, as given"),
        ("reference/position", DatasetSpec("float64", (3,), "m", "base_link position, map frame", "reference/stamps")),
        (
            "reference/orientation",
            DatasetSpec(
                "float64",
                (4,),
                "quaternion x y z w",
                "base_link orientation, map frame (absent for a reference of positions only)",
                "reference/stamps",
                True,
            ),
        ),
        (
            "aligned/valid",
            DatasetSpec("bool", (), "1", "the reference covers this GPR stamp (never extrapolated)", "gpr/stamps"),
        ),
        (
            "aligned/position",
            DatasetSpec(
                "float64", (3,), "m", "reference position at each GPR stamp (linear); NaN if not valid", "gpr/stamps"
            ),
        ),
        (
            "aligned/orientation",
            DatasetSpec(
                "float64",
                (4,),
                "quaternion x y z w",
                "reference orientation at each GPR stamp (SLERP); NaN if not valid; absent with reference/orientation",
                "gpr/stamps",
                True,
            ),
        ),
        (
            "aligned/yaw",
            DatasetSpec(
                "float64",
                (),
                "rad",
                "heading at each GPR stamp, map frame, unwrapped (the heading_source attribute says from what); "
                "NaN if not valid",
                "gpr/stamps",
            ),
        ),
        (
            "aligned/displacement",
            DatasetSpec(
                "float64",
                (),
                "m",
                "signed along-track displacement from the previous GPR stamp (body x); "
                "NaN at the first and where either end is not valid",
                "gpr/stamps",
            ),
        ),
        (
            "aligned/wheel_distance",
            DatasetSpec(
                "float64",
                (),
                "m",
                "encoder along-track distance at each GPR stamp (linear); NaN outside the wheel data or without it",
                "gpr/stamps",
            ),
        ),
    ]
)


def shape_of(spec: DatasetSpec, dims: Mapping[str, int]) -> tuple[int, ...]:
    """The trailing shape of ``spec`` in a file whose named sizes are ``dims``."""
    return tuple(dims[d] if isinstance(d, str) else d for d in spec.tail)


def file_dims(arrays: Mapping[str, Any]) -> dict[str, int]:
    """The named sizes of a file, from its arrays (or open datasets): trace length, joints."""
    dims = {"samples": 0, "joints": 0}
    for name, dim in (("gpr/traces", "samples"), ("wheels/position", "joints")):
        if name in arrays and len(arrays[name].shape) == 2:
            dims[dim] = int(arrays[name].shape[1])
    return dims


def _check(name: str, array: np.ndarray, dims: Mapping[str, int]) -> np.ndarray:
    spec = SCHEMA[name]
    array = np.asarray(array)
    tail = shape_of(spec, dims)
    if array.ndim != 1 + len(tail) or array.shape[1:] != tail:
        raise ParameterError("arrays", f"{name}: shape {array.shape} does not match (N, {', '.join(map(str, tail))})")
    return array.astype(spec.dtype, copy=False)


def dataset_attributes(provenance: Provenance) -> dict[str, dict[str, Any]]:
    """What a dataset says of itself beyond its units and description, in this file."""
    sensor, platform = provenance.sensor, provenance.platform
    trace = {
        "samples_per_trace": sensor.samples,
        "sample_interval_ns": sensor.sample_interval_ns,
        "time_window_ns": sensor.time_window_ns,
        "trigger_period_s": sensor.trigger_period_s,
        "axis_1": "sample: two-way travel time = index * sample_interval_ns",
    }
    if sensor.centre_frequency_mhz is not None:
        trace["centre_frequency_mhz"] = sensor.centre_frequency_mhz
    wheels = provenance.topics.get("roles", {}).get("wheels", {})
    units = wheels.get("units", "radians")
    position: dict[str, Any] = {"units": {"radians": "rad", "ticks": "ticks", "metres": "m"}.get(units, units)}
    position["joints"] = [*wheels.get("left", []), *wheels.get("right", [])] or ["distance"]
    position["left_joints"] = len(wheels.get("left", []))
    if units == "ticks":
        position["ticks_per_metre"] = platform.ticks_per_metre
    elif units == "radians":
        position["wheel_radius_m"] = platform.wheel_radius
    return {
        "gpr/traces": trace,
        "gpr/raw/traces": trace,
        "wheels/position": position,
        "aligned/yaw": {"heading_source": provenance.heading_source},
    }


def missing_datasets(present: Collection[str]) -> list[str]:
    """Datasets the schema requires that ``present`` lacks: an optional group counts as absent
    only when none of its datasets is there."""
    groups = {name.split("/", 1)[0] for name in present}
    absent = {g for g in OPTIONAL_GROUPS if g not in groups}
    return [
        name
        for name, spec in SCHEMA.items()
        if name not in present and not spec.optional and name.split("/", 1)[0] not in absent
    ]


def sequence_image(arrays: Mapping[str, np.ndarray], provenance: Provenance) -> bytes:
    """The bytes of one sequence file, built in memory.

    HDF5 is written through its in-memory driver and the image handed to plain Python I/O:
    a write that fails (a full disk, a file-size limit, EIO) is then one ``OSError`` in the
    caller, never an HDF5 library state that crashes the process when the file is closed.
    """
    missing = missing_datasets(list(arrays))
    unknown = [n for n in arrays if n not in SCHEMA]
    if missing or unknown:
        raise ParameterError("arrays", f"do not match the schema: missing {missing}, unknown {unknown}")
    extra = dataset_attributes(provenance)
    dims = file_dims(arrays)
    with h5py.File(f"sequence-{id(arrays)}.h5", "w", driver="core", backing_store=False, libver="v110") as f:
        f.attrs["format_version"] = FORMAT_VERSION
        for key, value in provenance.to_attrs().items():
            f.attrs[key] = value if isinstance(value, str | int | float | bool | np.generic) else json.dumps(value)
        for name, spec in SCHEMA.items():
            if name not in arrays:
                continue
            data = _check(name, arrays[name], dims)
            tail = shape_of(spec, dims)
            row_bytes = data.itemsize * max(1, int(np.prod(tail)))
            rows = max(1, min(len(data), CHUNK_BYTES // row_bytes))
            dataset = f.create_dataset(
                name,
                data=data,
                maxshape=(None, *tail),
                chunks=(rows, *tail),
                compression="gzip",
                compression_opts=4,
                shuffle=True,
                fletcher32=True,
            )
            dataset.attrs["units"] = spec.units
            dataset.attrs["description"] = spec.description
            for key, value in extra.get(name, {}).items():
                if value is not None:
                    dataset.attrs[key] = value
        for group, description in GROUP_DESCRIPTIONS.items():
            if group in f:
                f[group].attrs["description"] = description
        f.flush()
        return f.id.get_file_image()


def _plain(value: Any) -> Any:
    """An attribute as Python would print it (not ``np.int64(0)``)."""
    return value.item() if isinstance(value, np.generic) else value


class SequenceFile:
    """Read access to one converted sequence; arrays are read on demand.

    The one reader of the file: whatever h5py raises on a damaged file (``OSError`` for a chunk
    that fails its fletcher32, ``KeyError`` or ``RuntimeError`` for an object header that fails
    its metadata checksum, ``ValueError`` for storage it cannot decode) comes out as a
    ``DataError`` naming the file and the part that failed, on opening as on every read.
    """

    H5_ERRORS = (KeyError, OSError, RuntimeError, ValueError)
    """What h5py raises on a corrupt or truncated file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if self.path.is_dir():
            raise DataError(f"{self.path}: a directory, not a sequence file; give one of the .h5 files in it")
        try:
            self._file = h5py.File(self.path, "r")
        except FileNotFoundError:
            raise DataError(f"{self.path}: no such file") from None
        except self.H5_ERRORS as exc:
            if self.path.is_file() and not h5py.is_hdf5(self.path):
                raise DataError(
                    f"{self.path}: not an HDF5 file ({_what_it_is(self.path)}); give a .h5 file that "
                    "`marslgpr-data convert` wrote"
                ) from None
            raise DataError(
                f"{self.path}: not a readable HDF5 file, or a corrupt one ({self._reason(exc)}); "
                "convert the sequence again"
            ) from None
        try:
            version = self._attribute("format_version")
        except DataError:
            self._file.close()
            raise
        if version not in READABLE_VERSIONS:
            self._file.close()
            newer = isinstance(version, int) and version > FORMAT_VERSION
            raise DataError(
                f"{self.path}: format version {version}, this toolkit reads versions "
                f"{', '.join(map(str, READABLE_VERSIONS))}; "
                + (
                    "a newer marslgpr-data wrote it: upgrade the toolkit (pip install -U marslgpr-data)"
                    if newer
                    else "no marslgpr-data wrote it: convert the sequence again"
                )
            )
        self.format_version: int = version

    def __enter__(self) -> SequenceFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._file.close()

    def identity(self) -> tuple[int, int, int, int]:
        """Device, inode, size and modification time of the open file (``fstat`` of what was opened,
        not of what the path holds now): converting it again, or putting another file in its place,
        changes it."""
        stat = os.fstat(int(self._file.id.get_vfd_handle()))
        return (stat.st_dev, stat.st_ino, stat.st_size, stat.st_mtime_ns)

    @staticmethod
    def _reason(exc: Exception) -> str:
        """h5py's message, without the quotes ``str()`` puts round a KeyError's."""
        return str(exc.args[0]) if len(exc.args) == 1 else str(exc)

    def _corrupt(self, what: str, exc: Exception) -> DataError:
        return DataError(f"{self.path}: {what} is corrupt ({self._reason(exc)}); convert the sequence again")

    def _attribute(self, key: str) -> Any:
        """One root attribute as Python would print it, JSON decoded; None if the file has none."""
        try:
            if key not in self._file.attrs:
                return None
            value = self._file.attrs[key]
        except self.H5_ERRORS as exc:
            raise self._corrupt(f"attribute {key}", exc) from None
        if not isinstance(value, str):
            return _plain(value)
        try:
            # Strings live in HDF5's global heap, which has no checksum: h5py hands back bytes that
            # are not UTF-8 (a flipped high bit) as surrogates, which do not encode.
            value.encode("utf-8")
            return json.loads(value) if value.startswith(("[", "{")) else value
        except ValueError:
            raise DataError(f"{self.path}: attribute {key} is corrupt; convert the sequence again") from None

    @property
    def attrs(self) -> dict[str, Any]:
        try:
            keys = list(self._file.attrs)
        except self.H5_ERRORS as exc:
            raise self._corrupt("the attribute list", exc) from None
        return {key: self._attribute(key) for key in keys}

    @functools.cached_property
    def provenance(self) -> Provenance:
        """How the file was made, typed (decoded once: the file is open read-only); ``DataError``
        if an attribute is not what the converter writes."""
        from .versions import current_attrs  # an older file's record, in today's layout

        return Provenance.from_attrs(current_attrs(self.attrs, self.format_version, self.path), self.path)

    @property
    def sensor(self) -> GPRSensor:
        """The GPR description the file was converted with: trace length, sample interval, ..."""
        try:
            return self.provenance.sensor
        except DataError as exc:
            raise DataError(f"{self.path}: {exc}") from None

    @property
    def platform(self) -> Platform:
        """The platform the file was converted with: what a consumer (the EKF) should use."""
        made = self.provenance
        try:
            return made.platform
        except DataError as exc:
            raise DataError(f"{self.path}: {exc}") from None

    @property
    def sequence(self) -> str:
        name = self._attribute("sequence")
        if name is None or name == "":
            raise DataError(f"{self.path}: no sequence name among its attributes; convert the sequence again")
        return str(name)

    @property
    def split(self) -> str | None:
        """train, test, or None: the split recorded at conversion."""
        split = self._attribute("split")
        return str(split) if split else None

    @property
    def streams(self) -> tuple[str, ...]:
        """The stream groups the file holds: ``gpr`` and ``reference``, and ``imu``, ``wheels``,
        ``odom`` when its log had them."""
        return self.provenance.streams

    def has(self, name: str) -> bool:
        try:
            return name in self._file
        except self.H5_ERRORS as exc:
            raise self._corrupt(f"the link to {name}", exc) from None

    def read(self, name: str) -> np.ndarray:
        if name not in SCHEMA:
            raise ParameterError("name", f"{name!r} is not a dataset of the sequence file format (see SCHEMA)")
        if not self.has(name):
            group = name.split("/", 1)[0]
            if group in OPTIONAL_GROUPS and group not in self.streams:
                raise DataError(
                    f"{self.path}: holds no {group} stream (the log it was converted from had none), so no {name}"
                )
            raise DataError(f"{self.path}: dataset {name} is missing; convert the sequence again")
        try:
            return self._file[name][()]
        except self.H5_ERRORS as exc:
            raise self._corrupt(f"dataset {name}", exc) from None

    def length(self, name: str) -> int:
        if not self.has(name):
            return 0
        try:
            return int(self._file[name].shape[0])
        except self.H5_ERRORS as exc:
            raise self._corrupt(f"dataset {name}", exc) from None

    def length_of_row(self, name: str) -> int:
        """The size of a two-dimensional dataset's second axis (a trace's samples, the joints)."""
        try:
            shape = self._file[name].shape
        except self.H5_ERRORS as exc:
            raise self._corrupt(f"dataset {name}", exc) from None
        return int(shape[1]) if len(shape) == 2 else -1

    def datasets(self) -> list[str]:
        return [name for name in SCHEMA if self.has(name)]


def _what_it_is(path: Path) -> str:
    """A few words on what a file that is not HDF5 looks like, for the error."""
    try:
        with path.open("rb") as f:
            head = f.read(512)
    except OSError as exc:
        return f"unreadable: {exc.strerror or exc}"
    if not head:
        return "an empty file"
    if head.startswith(b"#ROSBAG"):
        return "a ROS1 bag: convert it with `marslgpr-data convert`"
    if head.startswith(b"\x89MCAP"):
        return "an MCAP file: convert it with `marslgpr-data convert`"
    if head.startswith(b"SQLite format 3"):
        return "an SQLite database (a ROS2 .db3 bag?): convert it with `marslgpr-data convert`"
    try:
        head.decode("utf-8")
        return "a text file"
    except UnicodeDecodeError:
        return f"{path.stat().st_size} bytes of something else"


def open_sequence(path: str | Path) -> SequenceFile:
    return SequenceFile(path)
