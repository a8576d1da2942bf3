"""Extract verified zip archives (CMU-GPR ships them) without trusting their member names."""

from __future__ import annotations

import shutil
import stat
import zipfile
from pathlib import Path

from ..errors import ConfigError, DataError
from .manifest import safe_relative

MAX_RATIO = 200
"""An archive may unpack to at most this many times its own size (a zip bomb guard)."""
MAX_MEMBER_BYTES = 64 << 30


def extract_zip(archive: Path, dest: Path) -> list[Path]:
    """Extract ``archive`` into ``dest``; refuse members that escape it, links and absurd sizes.

    Members go to a temporary directory first and are moved into place only when all of them
    were extracted, so a refused archive leaves nothing behind.
    """
    try:
        zf = zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise DataError(f"{archive}: not a readable zip archive ({exc})") from None
    with zf:
        members = zf.infolist()
        total = 0
        for info in members:
            try:
                safe_relative(info.filename.rstrip("/") or ".", str(archive))
            except ConfigError:
                raise DataError(f"{archive}: refusing member {info.filename!r}: it would land outside {dest}") from None
            if stat.S_ISLNK(info.external_attr >> 16):
                raise DataError(f"{archive}: refusing member {info.filename!r}: it is a link")
            if info.file_size > MAX_MEMBER_BYTES:
                raise DataError(f"{archive}: refusing member {info.filename!r}: {info.file_size} bytes is absurd")
            total += info.file_size
        if total > MAX_RATIO * max(1, archive.stat().st_size) + (1 << 20):
            raise DataError(f"{archive}: refusing to unpack {total} bytes from {archive.stat().st_size}: a zip bomb?")
        staging = dest / f".{archive.name}.extracting"
        shutil.rmtree(staging, ignore_errors=True)
        try:
            try:
                zf.extractall(staging)
            except (zipfile.BadZipFile, RuntimeError, NotImplementedError, EOFError) as exc:  # bad CRC, encrypted
                raise DataError(f"{archive}: cannot unpack ({exc}); download it again or report the mirror") from None
            out = []
            for info in members:
                if info.is_dir():
                    continue
                final = dest / info.filename
                final.parent.mkdir(parents=True, exist_ok=True)
                (staging / info.filename).replace(final)
                out.append(final)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return out
