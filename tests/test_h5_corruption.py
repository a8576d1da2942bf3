"""A flipped byte in a sequence file: every consumer reports it, none crashes.

The bytes are located from the file's own structure, so the cases stay meaningful however the
writer lays the file out: object headers (HDF5 then says "incorrect metadata checksum", which
h5py raises as KeyError or RuntimeError, not only OSError) and compressed chunks (fletcher32).
``validate`` must flag every case (the ``.sha256`` covers every byte, the HDF5 checksums every
header and chunk); ``info`` and ``SequenceDataset`` read only part of a file, so they must report
the parts they read and may succeed where the flipped byte lies in a part they never touch.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import h5py
import pytest

from marslgpr_data import SequenceDataset
from marslgpr_data.cli import main
from marslgpr_data.datasets.sequence_dataset import converted_sequences
from marslgpr_data.errors import DataError
from marslgpr_data.h5.validate import sidecar, validate_file

Locate = Callable[[h5py.File], int]


def _in_header(offset: int, name: str) -> Locate:
    """``offset`` itself, checked to lie in the object header of ``name``."""

    def locate(f: h5py.File) -> int:
        info = h5py.h5o.get_info(f[name].id)
        assert info.addr <= offset < info.addr + info.hdr.space.total, (name, info.addr, offset)
        return offset

    return locate


def _header(name: str, into: int = 12) -> Locate:
    return lambda f: h5py.h5o.get_info(f[name].id).addr + into


def _chunk(name: str) -> Locate:
    def locate(f: h5py.File) -> int:
        chunk = f[name].id.get_chunk_info(0)
        return chunk.byte_offset + chunk.size // 2

    return locate


CASES: dict[str, tuple[Locate, set[str]]] = {
    # where the flipped byte lies, and which of info and the dataset read that part
    "offset-100-root-header": (_in_header(100, "/"), {"info", "dataset"}),
    "offset-300-root-header": (_in_header(300, "/"), {"info", "dataset"}),
    "offset-1500-gpr-header": (_in_header(1500, "gpr"), {"info", "dataset"}),
    "gpr-traces-header": (_header("gpr/traces"), {"dataset"}),
    "aligned-header-near-the-end": (_header("aligned"), {"info", "dataset"}),
    "gpr-traces-chunk": (_chunk("gpr/traces"), {"dataset"}),
    "imu-chunk-mid-file": (_chunk("imu/orientation"), set()),
    "reference-chunk-near-the-end": (_chunk("reference/orientation"), set()),
}


def _corrupt_copy(h5_world: Path, tmp_path: Path, locate: Locate) -> tuple[Path, Path]:
    """A copy of the converted files with one byte of the first file flipped: (its directory, that file)."""
    dest = tmp_path / "h5"
    shutil.copytree(h5_world, dest)
    target = sorted(dest.glob("*.h5"))[0]
    with h5py.File(target, "r") as f:
        offset = locate(f)
    data = bytearray(target.read_bytes())
    data[offset] ^= 0xFF
    target.write_bytes(bytes(data))
    return dest, target


@pytest.mark.parametrize(("locate", "read_by"), CASES.values(), ids=CASES.keys())
def test_validate_reports_the_corrupt_file_and_checks_every_other(
    h5_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], locate: Locate, read_by: set[str]
) -> None:
    dest, target = _corrupt_copy(h5_world, tmp_path, locate)
    assert main(["validate", str(dest)]) == 1
    out, err = capsys.readouterr()
    assert f"INVALID {target}" in out and "3 valid, 1 invalid" in out
    for other in sorted(dest.glob("*.h5"))[1:]:
        assert f"ok      {other}" in out
    assert "Traceback" not in out + err
    # Without the sidecar the HDF5 layer alone catches it: a header's checksum or a chunk's fletcher32.
    problems = validate_file(target, with_sidecar=False)
    assert problems and all(p.startswith(f"{target}: ") and "corrupt" in p for p in problems), problems


@pytest.mark.parametrize(("locate", "read_by"), CASES.values(), ids=CASES.keys())
def test_info_prints_one_error_line(
    h5_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], locate: Locate, read_by: set[str]
) -> None:
    _, target = _corrupt_copy(h5_world, tmp_path, locate)
    sidecar(target).unlink()  # so that only the HDF5 layer can notice
    code = main(["info", str(target)])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert code == (1 if "info" in read_by else 0), err
    if code:
        (line,) = err.strip().splitlines()
        assert line.startswith(f"error: {target}: ") and "corrupt" in line, line


@pytest.mark.parametrize(("locate", "read_by"), CASES.values(), ids=CASES.keys())
def test_the_dataset_raises_data_error_naming_the_file(
    h5_world: Path, tmp_path: Path, locate: Locate, read_by: set[str]
) -> None:
    dest, target = _corrupt_copy(h5_world, tmp_path, locate)
    sidecar(target).unlink()  # so that only the HDF5 layer can notice
    try:
        converted_sequences(dest)
        ds = SequenceDataset(dest, filters=None)
        for name in ds.sequences:  # the first window of each sequence reads all its arrays
            ds[int(ds.windows_of(name)[0])]
    except DataError as exc:
        assert "dataset" in read_by, f"reads nothing of that part, yet: {exc}"
        assert str(exc).startswith(f"{target}: ") and "corrupt" in str(exc), exc
    else:
        assert "dataset" not in read_by, "the flipped byte went unnoticed"


@pytest.mark.parametrize("flip", [0x80, 0x01], ids=["not-utf8", "not-json"])
def test_a_damaged_attribute_string_is_one_error_line(
    h5_world: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], flip: int
) -> None:
    # Attribute strings live in HDF5's global heap, which has no checksum: only their decoding can tell.
    target = tmp_path / "one.h5"
    shutil.copy(sorted(h5_world.glob("*.h5"))[0], target)
    with h5py.File(target, "r") as f:
        text = f.attrs["counts"]
    data = bytearray(target.read_bytes())
    data[data.index(text.encode())] ^= flip  # its opening brace: not UTF-8, or a "z" that is no JSON
    target.write_bytes(bytes(data))
    assert main(["info", str(target)]) == 1
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    assert err.strip() == f"error: {target}: attribute counts is corrupt; convert the sequence again"
