"""The CMU-GPR dataset's logs (Baikovitz et al. 2021): a folder (or a zip) of CSV files.

Each sequence folder holds, each with one header line, columns read by position (never by the
header's names):

- ``gpr_meas.csv``: ``t`` (epoch seconds) then S int16 amplitudes (S from the column count);
  ``mV = count / 32767 * 50``
- ``imu_meas.csv``: ``t, ax, ay, az, gx, gy, gz, w, x, y, z`` (m/s^2, rad/s, quaternion w first)
- ``we_odom_meas.csv`` (the dataset's README says ``we_odom.csv``; either, not both):
  ``t, dist_x``, the wheel encoders' signed cumulative distance in metres
- ``ts_meas.csv``: the Leica total station, ``t, px, py, pz`` (position only, metres)
- ``camera/*.png``: not read

GPR and the total station are required; the IMU and the wheels are read when present. A
sequence ships as ``<unix_s>-0-<site>-cmu-gpr.zip``, read as it is (members are found by name,
at any depth up to 3) or extracted. Rows come back in file order, unsorted.

Every malformed input is a one-line ``DataError`` naming the file, the line (the header is
line 1) and what to do. The one row dropped rather than refused is a truncated last line (no
newline at the end of the file, and the row cut short): a recording stopped mid-write.
"""

from __future__ import annotations

import csv
import io
import re
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import DataError
from ..interrupt import checkpoint
from ..words import plural

CMU_GPR_FILES: dict[str, tuple[str, ...]] = {
    "gpr": ("gpr_meas.csv",),
    "imu": ("imu_meas.csv",),
    "wheels": ("we_odom_meas.csv", "we_odom.csv"),
    "total_station": ("ts_meas.csv",),
}
"""The file name(s) of each stream, in the order they are read; the wheels have two spellings."""
REQUIRED_STREAMS = ("gpr", "total_station")
COLUMNS: dict[str, tuple[str, ...]] = {
    "imu": ("t", "ax", "ay", "az", "gx", "gy", "gz", "w", "x", "y", "z"),
    "wheels": ("t", "dist_x"),
    "total_station": ("t", "px", "py", "pz"),
}
"""The columns of each fixed-width file, by position (the GPR file is ``t`` and S amplitudes)."""
GPR_FULL_SCALE_MV = 50.0
GPR_FULL_SCALE_COUNT = 32767
"""An int16 amplitude ``c`` is ``c / 32767 * 50`` mV."""
ZIP_MAX_DEPTH = 3
"""How many folders deep inside a zip ``gpr_meas.csv`` is looked for."""

_NUMBER = re.compile(r"^\s*[+-]?((\d+\.?\d*|\.\d+)([eE][+-]?\d+)?|inf|infinity)\s*$", re.IGNORECASE)
"""A cell pandas' C engine reads as a number: no nan, no hex, no underscores (inf is refused after)."""


def counts_to_mv(counts: np.ndarray) -> np.ndarray:
    """int16 amplitudes as float32 mV."""
    return (np.asarray(counts, dtype=np.float64) * (GPR_FULL_SCALE_MV / GPR_FULL_SCALE_COUNT)).astype(np.float32)


def mv_to_counts(mv: np.ndarray) -> np.ndarray:
    """mV as int16 amplitudes: rounded, clipped to +-32767 (the +-50 mV full scale)."""
    counts = np.round(np.asarray(mv, dtype=np.float64) / GPR_FULL_SCALE_MV * GPR_FULL_SCALE_COUNT)
    return np.clip(counts, -GPR_FULL_SCALE_COUNT, GPR_FULL_SCALE_COUNT).astype(np.int16)


@dataclass(frozen=True)
class CmuGprFolder:
    """Where a CMU-GPR sequence is: a folder on disk, or a folder inside a zip."""

    path: Path
    """The folder holding the CSV files, or the ``.zip`` archive."""
    inner: str | None
    """None for a folder on disk; in a zip, the folder of the CSV files ('' at its root, else 'a/b')."""
    file_names: tuple[tuple[str, str], ...]
    """``(stream, file name)`` of each stream present, in ``CMU_GPR_FILES`` order."""

    @property
    def is_zip(self) -> bool:
        return self.inner is not None

    @property
    def streams(self) -> tuple[str, ...]:
        return tuple(stream for stream, _ in self.file_names)

    def has(self, stream: str) -> bool:
        return stream in self.streams

    def file_name(self, stream: str) -> str | None:
        """The file name of ``stream`` here (``we_odom.csv`` or ``we_odom_meas.csv``), None if absent."""
        return dict(self.file_names).get(stream)

    def member(self, file_name: str) -> str:
        """The zip member name of a file of the sequence (zips only)."""
        return f"{self.inner}/{file_name}" if self.inner else file_name

    def location(self, file_name: str) -> str:
        """A file of the sequence as messages name it: ``/x/A.0/imu_meas.csv`` or ``/x/A.0.zip:inner/imu_meas.csv``."""
        if self.inner is None:
            return str(self.path / file_name)
        return f"{self.path}:{self.member(file_name)}"

    @property
    def where(self) -> str:
        """The sequence's folder as messages name it: ``/x/A.0``, ``/x/A.0.zip:inner/`` or ``/x/A.0.zip``."""
        return f"{self.path}:{self.inner}/" if self.inner else str(self.path)

    @property
    def name(self) -> str:
        """A short name for messages: where its GPR file is."""
        return self.location(CMU_GPR_FILES["gpr"][0])

    def files(self) -> list[Path]:
        """The files on disk a conversion reads: the CSV files it uses, or the zip."""
        if self.inner is not None:
            return [self.path]
        return [self.path / name for _, name in self.file_names]


@dataclass(frozen=True, eq=False)
class CmuGprImu:
    stamps: np.ndarray
    """(M,) float64 epoch seconds."""
    accel: np.ndarray
    """(M, 3) m/s^2."""
    gyro: np.ndarray
    """(M, 3) rad/s."""
    orientation: np.ndarray
    """(M, 4) quaternion x, y, z, w (reordered from the file's w, x, y, z)."""


@dataclass(frozen=True, eq=False)
class CmuGprWheels:
    stamps: np.ndarray
    """(K,) float64 epoch seconds."""
    distance: np.ndarray
    """(K,) signed cumulative distance, metres."""


@dataclass(frozen=True, eq=False)
class CmuGprTotalStation:
    stamps: np.ndarray
    """(L,) float64 epoch seconds."""
    position: np.ndarray
    """(L, 3) metres."""


@dataclass(frozen=True, eq=False)
class CmuGprLog:
    """Everything ``read_cmu_gpr`` read of one sequence, rows in file order."""

    folder: CmuGprFolder
    gpr_stamps: np.ndarray
    """(N,) float64 epoch seconds."""
    gpr_counts: np.ndarray
    """(N, S) int16 amplitudes (``counts_to_mv`` gives mV)."""
    imu: CmuGprImu | None
    wheels: CmuGprWheels | None
    total_station: CmuGprTotalStation
    warnings: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    """Rows dropped, per file: ``<stream>_truncated_rows``."""

    @property
    def samples(self) -> int:
        return int(self.gpr_counts.shape[1])


# --- finding a sequence -------------------------------------------------------------------------


def _present(names: set[str], prefix: str, where: str) -> tuple[tuple[str, str], ...]:
    found = []
    for stream, candidates in CMU_GPR_FILES.items():
        hits = [n for n in candidates if prefix + n in names]
        if len(hits) > 1:
            raise DataError(
                f"{where}: both {' and '.join(hits)} are there, two spellings of the wheel encoder file; "
                "remove the one that is not the sequence's"
            )
        if hits:
            found.append((stream, hits[0]))
    return tuple(found)


def _in_directory(path: Path) -> CmuGprFolder:
    names = {p.name for p in path.iterdir() if p.is_file()}
    return CmuGprFolder(path, None, _present(names, "", str(path)))


def _in_zip(path: Path) -> CmuGprFolder | None:
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise DataError(f"{path}: not a readable zip archive ({exc}); download it again") from None
    gpr = CMU_GPR_FILES["gpr"][0]
    folders = sorted(
        n[: -len(gpr)].rstrip("/")
        for n in names
        if (n == gpr or n.endswith("/" + gpr)) and n.count("/") <= ZIP_MAX_DEPTH and not n.startswith("__MACOSX/")
    )
    if not folders:
        return None
    if len(folders) > 1:
        shown = ", ".join(f"{f or '(the root)'}/" for f in folders)
        raise DataError(
            f"{path}: {len(folders)} folders hold a {gpr} ({shown}); a CMU-GPR archive holds one sequence: "
            "extract it and point at one folder"
        )
    inner = folders[0]
    prefix = f"{inner}/" if inner else ""
    return CmuGprFolder(path, inner, _present(names, prefix, f"{path}:{prefix}"))


def _one(path: Path, found: list[CmuGprFolder], what: str) -> CmuGprFolder | None:
    if len(found) > 1:
        shown = ", ".join(f.name for f in found)
        raise DataError(f"{path}: {len(found)} CMU-GPR sequences in {what} ({shown}); point at one of them")
    return found[0] if found else None


def find_cmu_gpr(path: Path) -> CmuGprFolder | None:
    """The CMU-GPR sequence at ``path``, or None if there is none.

    ``path`` is a folder holding ``gpr_meas.csv``, a folder whose subfolder (one level down)
    holds it, a folder holding a CMU-GPR ``.zip``, or the ``.zip`` itself (found by its member
    names, not extracted). An extracted sequence is preferred over a zip beside it; two
    candidates at the same level are a ``DataError`` naming them.
    """
    path = Path(path)
    gpr = CMU_GPR_FILES["gpr"][0]
    if path.is_file():
        return _in_zip(path) if path.suffix.lower() == ".zip" else None
    if not path.is_dir():
        return None
    if (path / gpr).is_file():
        return _in_directory(path)
    children = sorted(p for p in path.iterdir() if not p.name.startswith("."))
    folders = [_in_directory(p) for p in children if p.is_dir() and (p / gpr).is_file()]
    if folders:
        return _one(path, folders, "its subfolders")
    zips = [z for p in children if p.is_file() and p.suffix.lower() == ".zip" and (z := _in_zip(p)) is not None]
    return _one(path, zips, "its zip archives")


# --- reading ------------------------------------------------------------------------------------


def _load(folder: CmuGprFolder, file_name: str, archive: zipfile.ZipFile | None) -> bytes:
    where = folder.location(file_name)
    if archive is None:
        try:
            return (folder.path / file_name).read_bytes()
        except OSError as exc:
            raise DataError(f"{where}: cannot read ({exc.strerror or exc}); check its permissions") from None
    member = folder.member(file_name)
    try:
        return archive.read(member)
    except zipfile.BadZipFile as exc:
        problem = "fails its CRC check" if "CRC" in str(exc) else f"is damaged ({exc})"
        raise DataError(
            f"{folder.path}: member {member} {problem}; the archive is damaged: download it again"
        ) from None
    except (zlib.error, EOFError, OSError) as exc:
        raise DataError(
            f"{folder.path}: member {member} cannot be decompressed ({exc}); the archive is damaged: download it again"
        ) from None


@dataclass(frozen=True)
class _Table:
    values: np.ndarray
    """(rows, width) float64, every cell finite."""
    truncated_line: int | None
    """The line number of the truncated last row dropped, if one was."""
    counts: np.ndarray | None = None
    """The GPR file's amplitudes as int16."""


def _cells(line: bytes) -> int:
    return line.count(b",") + 1


def _damaged(where: str, line: int, what: str) -> DataError:
    return DataError(
        f"{where}: line {line} {what}; the file is damaged: download the sequence again, or fix or delete line {line}"
    )


def _row_layout(stream: str, width: int) -> str:
    if stream == "gpr":
        return f"a row has {width} (t, then the {width - 1} amplitudes the header names)"
    return f"a row has {width} ({', '.join(COLUMNS[stream])})"


def _short(text: str) -> str:
    """A cell's text as a message shows it: stripped, at most 40 characters."""
    text = text.strip()
    return text if len(text) <= 40 else text[:37] + "..."


def _cell(body: bytes, row: int, column: int) -> str:
    """The text of one cell (0-based row of the body, 0-based column), for a message."""
    return _short(body.split(b"\n", row + 1)[row].decode("utf-8", errors="replace").split(",")[column])


def _first_bad_line(where: str, body: bytes, stream: str, width: int, exc: Exception) -> DataError:
    """The first line pandas refused, found again in Python (only ever run on a bad file)."""
    for index, line in enumerate(body.decode("utf-8", errors="replace").split("\n")):
        number = index + 2
        line = line.removesuffix("\r")
        if not line.strip():
            return _damaged(where, number, "is blank (a CMU-GPR file has no empty rows)")
        cells = line.split(",")
        if len(cells) != width:
            few = "too few" if len(cells) < width else "too many"
            return _damaged(where, number, f"has {len(cells)} cells, {few}: {_row_layout(stream, width)}")
        for column, cell in enumerate(cells, start=1):
            if not _NUMBER.match(cell):
                return _damaged(where, number, f"column {column}: {_short(cell)!r} is not a number")
    return DataError(
        f"{where}: pandas cannot read it ({exc}); check its rows and cells, or download the sequence again"
    )


def _parse(where: str, data: bytes, stream: str) -> _Table:
    """The rows of one CSV file, by position; the GPR file's width is its header's."""
    if not data:
        raise DataError(f"{where}: the file is empty (0 bytes: line 1, the header, is missing); download it again")
    header_end = data.find(b"\n")
    header_cells = _cells(data if header_end < 0 else data[:header_end])
    if stream == "gpr":
        if header_cells < 2:
            raise _damaged(where, 1, "(the header) has 1 cell: a GPR file has t, then one column per sample")
        width = header_cells
    else:
        width = len(COLUMNS[stream])
        if header_cells != width:
            raise _damaged(where, 1, f"(the header) has {header_cells} cells, {_row_layout(stream, width)}")
    # The rows are data[start:end], found without copying the file (a GPR file is tens of MB).
    start, end = len(data) if header_end < 0 else header_end + 1, len(data)
    truncated_line = None
    if end > start and data[-1] != ord("\n"):
        cut = data.rfind(b"\n") + 1
        last = data[cut:].removesuffix(b"\r")
        cells = _cells(last)
        if last.strip() and (cells < width or (cells == width and not last.rsplit(b",", 1)[1].strip())):
            end, truncated_line = cut, data.count(b"\n", start, cut) + 2
    while end > start and data[end - 1] in b"\r\n":  # blank lines at the very end are harmless
        end -= 1
    if end == start:
        rows_text = f"a truncated line {truncated_line}" if truncated_line else "no rows"
        raise DataError(f"{where}: holds only its header (line 1) and {rows_text}; download the sequence again")
    rows = data.count(b"\n", start, end) + 1
    whole = data[end:] in (b"\n", b"\r\n")
    try:
        frame = pd.read_csv(
            io.BytesIO(data if whole else data[:end] + b"\n"),
            header=0,
            engine="c",
            dtype=np.float64,
            na_filter=False,
            skip_blank_lines=False,
            quoting=csv.QUOTE_NONE,
        )
        values = frame.to_numpy(dtype=np.float64)
    except (ValueError, pd.errors.ParserError) as exc:  # UnicodeDecodeError is a ValueError
        raise _first_bad_line(where, data[start:end], stream, width, exc) from None
    if values.shape != (rows, width):  # a lone carriage return that pandas took for a line end, say
        got = ValueError(f"pandas read {values.shape[0]} rows of {values.shape[1]} cells from {rows} lines")
        raise _first_bad_line(where, data[start:end], stream, width, got)
    finite = values[:, :1] if stream == "gpr" else values  # the amplitudes are checked as integers below
    bad = ~np.isfinite(finite)
    if bad.any():
        row, column = (int(i) for i in np.unravel_index(int(np.argmax(bad)), bad.shape))
        what = "the stamp {!r} is not a finite number of seconds" if column == 0 else "{!r} is not a finite number"
        text = _cell(data[start:end], row, column)
        raise _damaged(where, row + 2, f"column {column + 1}: " + what.format(text))
    counts = None
    if stream == "gpr":
        amplitudes = values[:, 1:]
        with np.errstate(invalid="ignore"):  # out of range: the cast wraps, and the comparison sees it
            counts = amplitudes.astype(np.int16)
            bad = counts != amplitudes
        if bad.any():
            row, column = (int(i) for i in np.unravel_index(int(np.argmax(bad)), bad.shape))
            raise _damaged(
                where,
                row + 2,
                f"column {column + 2}: {_cell(data[start:end], row, column + 1)!r} is not an int16 amplitude "
                "(a whole number from -32768 to 32767)",
            )
    return _Table(values, truncated_line, counts)


def read_cmu_gpr(folder: CmuGprFolder) -> CmuGprLog:
    """Read the GPR, IMU, wheel and total-station files of a sequence ``find_cmu_gpr`` found."""
    for stream in REQUIRED_STREAMS:
        if not folder.has(stream):
            raise DataError(
                f"{folder.where}: no {CMU_GPR_FILES[stream][0]} (the {stream.replace('_', ' ')} file, required) "
                "in this CMU-GPR sequence; download the sequence again"
            )
    tables: dict[str, _Table] = {}
    warnings: list[str] = []
    counts: dict[str, int] = {}
    archive: zipfile.ZipFile | None = None
    try:
        if folder.is_zip:
            archive = zipfile.ZipFile(folder.path)
        for stream, file_name in folder.file_names:
            checkpoint()
            where = folder.location(file_name)
            table = _parse(where, _load(folder, file_name, archive), stream)
            tables[stream] = table
            counts[f"{stream}_truncated_rows"] = int(table.truncated_line is not None)
            if table.truncated_line is not None:
                warnings.append(
                    f"{where}: dropped {plural(1, 'truncated last row')} (line {table.truncated_line} is cut short "
                    "and the file has no final newline: the recording stopped mid-write)"
                )
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise DataError(f"{folder.path}: not a readable zip archive ({exc}); download it again") from None
    finally:
        if archive is not None:
            archive.close()
    gpr, ts = tables["gpr"].values, tables["total_station"].values
    imu, wheels = tables.get("imu"), tables.get("wheels")
    return CmuGprLog(
        folder=folder,
        gpr_stamps=np.ascontiguousarray(gpr[:, 0]),
        gpr_counts=tables["gpr"].counts,
        imu=None
        if imu is None
        else CmuGprImu(
            stamps=np.ascontiguousarray(imu.values[:, 0]),
            accel=np.ascontiguousarray(imu.values[:, 1:4]),
            gyro=np.ascontiguousarray(imu.values[:, 4:7]),
            orientation=np.ascontiguousarray(imu.values[:, [8, 9, 10, 7]]),
        ),
        wheels=None
        if wheels is None
        else CmuGprWheels(np.ascontiguousarray(wheels.values[:, 0]), np.ascontiguousarray(wheels.values[:, 1])),
        total_station=CmuGprTotalStation(np.ascontiguousarray(ts[:, 0]), np.ascontiguousarray(ts[:, 1:4])),
        warnings=warnings,
        counts=counts,
    )
