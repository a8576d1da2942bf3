"""Corrupt a bag on purpose and classify what the converter makes of it.

Shared by the suite (a few variants of small bags) and ``benchmarks/bench_fuzz.py`` (hundreds).
A conversion of a damaged bag must end in one of:

- ``error``: a failed result with a one-line message (the sequence refused);
- ``identical``: the same arrays as from the pristine bag (the damage hit bytes it never uses);
- ``warned``: different arrays, and the file records a warning that says what was lost;
- ``unprotected``: different arrays without a warning, where no checksum the conversion checked
  covers the damaged byte (ROS1 and SQLite have none; MCAP has none outside its chunks' records,
  and the index reader checks the CRC only of the chunks it reads whole: the compressed ones).

Anything else is a defect: ``silent`` (different arrays although a checksum covers the byte),
``unexpected`` (the converter's catch-all caught an exception nobody foresaw), ``crash`` (an
exception escaped) or ``hang``.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

KINDS = ("flip", "zero", "truncate", "append")
DEFECTS = ("silent", "unexpected", "crash", "hang")


@dataclass(frozen=True)
class Damage:
    kind: str
    offset: int
    length: int

    def apply(self, path: Path, rng: np.random.Generator) -> None:
        data = bytearray(path.read_bytes())
        end = min(len(data), self.offset + self.length)
        if self.kind == "flip":
            for at in rng.integers(self.offset, max(self.offset + 1, end), size=4):
                data[at] ^= 1 << int(rng.integers(0, 8))
        elif self.kind == "zero":
            data[self.offset : end] = bytes(end - self.offset)
        elif self.kind == "truncate":
            del data[self.offset :]
        else:
            data += rng.integers(0, 256, self.length, dtype=np.uint8).tobytes()
        path.write_bytes(bytes(data))

    def bytes_touched(self, size: int) -> range:
        if self.kind == "append":
            return range(size, size)
        if self.kind == "truncate":
            return range(self.offset, size)
        return range(self.offset, min(size, self.offset + self.length))


def storage_file(bag: Path) -> Path:
    """The file holding a bag's messages: the bag itself, or the storage file of a ROS2 bag directory."""
    if bag.is_file():
        return bag
    (found,) = [p for p in bag.iterdir() if p.suffix in (".mcap", ".db3")]
    return found


def random_damage(size: int, rng: np.random.Generator) -> Damage:
    kind = KINDS[int(rng.integers(0, len(KINDS)))]
    if kind == "flip":
        # Half in the first 4 KiB (header, schemas, first records), half anywhere.
        where = int(rng.integers(0, min(size, 4096))) if rng.random() < 0.5 else int(rng.integers(0, size))
        return Damage(kind, where, 64)
    if kind == "zero":
        length = int(rng.integers(16 << 10, 64 << 10))
        return Damage(kind, int(rng.integers(0, max(1, size - length))), length)
    if kind == "truncate":
        return Damage(kind, int(rng.integers(0, size)), 0)
    return Damage(kind, size, int(rng.integers(1, 64 << 10)))


def mcap_covered(path: Path, reader: str = "library") -> list[range]:
    """Byte ranges of an MCAP file that a CRC covers: each chunk's records and its CRC field.
    Read by the ``index`` path, only compressed chunks are read whole and their CRC checked."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    covered = []
    for chunk in summary.chunk_indexes if summary else []:
        if reader == "index" and not chunk.compression:
            continue
        # opcode (1) + record length (8) + start, end (16) + uncompressed size (8), then the CRC (4)
        crc_at = chunk.chunk_start_offset + 1 + 8 + 16 + 8
        records_end = chunk.chunk_start_offset + chunk.chunk_length
        covered.append(range(crc_at, records_end))
    return covered


def checksummed(storage: Path, damage: Damage, reader: str) -> bool:
    """Whether a checksum that ``reader`` (a file's ``reader`` attribute) checks covers every byte
    the damage changed."""
    if storage.suffix != ".mcap":
        return False
    touched = damage.bytes_touched(storage.stat().st_size)
    if not touched:
        return False
    return any(touched.start >= r.start and touched.stop <= r.stop for r in mcap_covered(storage, reader))


def arrays_of(path: Path) -> dict[str, np.ndarray]:
    from marslgpr_data.h5 import open_sequence

    with open_sequence(path) as f:
        return {name: f.read(name) for name in f.datasets()}


def same_arrays(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k], equal_nan=True) for k in a)


def classify(
    sequence_src: Path, dest: Path, pristine: dict[str, np.ndarray], storage: Path, damage: Damage
) -> tuple[str, str]:
    """Convert the damaged sequence at ``sequence_src`` into ``dest``; (class, message or warning)."""
    from marslgpr_data.convert import convert
    from marslgpr_data.errors import MarsLGPRError
    from marslgpr_data.h5 import open_sequence

    shutil.rmtree(dest, ignore_errors=True)
    try:
        (result,) = convert(sequence_src, dest, checksums=False)
    except MarsLGPRError as exc:  # refused before any sequence was tried (e.g. the bag is unrecognisable)
        return "error", str(exc)
    except Exception as exc:
        return "crash", f"{type(exc).__name__}: {exc}"
    if result.status == "failed":
        kind = "unexpected" if "unexpected" in result.message else "error"
        return kind, result.message
    if same_arrays(arrays_of(result.output), pristine):
        return "identical", ""
    with open_sequence(result.output) as f:
        warnings = f.attrs.get("warnings", [])
        reader = f.provenance.reader
    lost = [w for w in warnings if "messages the bag declares" in w]
    if lost:
        return "warned", lost[0]
    return ("silent" if checksummed(storage, damage, reader) else "unprotected"), "; ".join(warnings)
