"""Extract verified archives (CMU-GPR ships zips; ``.tar.gz`` and ``.tgz`` too) without trusting them.

One function per format behind ``extract_archive``, and the same rules for every format:

- a member is a regular file or a directory (links, devices and FIFOs are refused) whose name
  stays inside the destination;
- a member is at most ``MAX_MEMBER_BYTES`` and all of them at most ``MAX_RATIO`` times the
  archive (a bomb guard);
- a member may not land on or below a path the caller protects (the files a manifest lists),
  go through a link, or replace an existing file that the caller does not say this archive
  brought before;
- every member is checked, then unpacked into a staging directory, then moved into place, so a
  refused archive leaves nothing behind;
- a zip member whose CRC-32 does not match its bytes fails the archive (``zipfile`` checks it
  as the member is read to its end); ``check_zip`` reads every member for that check alone.
"""

from __future__ import annotations

import gzip
import os
import shutil
import stat
import tarfile
import threading
import zipfile
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import IO, Any

from ..catalogue.manifest import ARCHIVE_SUFFIXES, safe_relative
from ..checksums import Cancelled
from ..errors import ConfigError, DataError, OutputError
from .fetch import CHUNK

MAX_RATIO = 200
"""An archive may unpack to at most this many times its own size (a bomb guard)."""
MAX_MEMBER_BYTES = 64 << 30
_READ_ERRORS = (
    zipfile.BadZipFile,
    tarfile.TarError,
    gzip.BadGzipFile,
    zlib.error,
    EOFError,
    RuntimeError,  # an encrypted zip member
    NotImplementedError,  # an unknown compression method
)


class UnreadableArchive(DataError):
    """The archive's bytes are bad (not an archive, a member failing its CRC-32), unlike a
    refused member, which says nothing against the bytes."""


@dataclass(frozen=True)
class Guard:
    """What an archive may not touch, and what to do just before it touches anything."""

    protected: frozenset[Path] = frozenset()
    """Paths no member may land on or below: the files a manifest lists."""
    owned: frozenset[Path] = frozenset()
    """Existing files this archive brought before: the only existing files it may replace."""
    before_move: Callable[[list[Path]], None] | None = None
    """Called with the files about to be moved into place, once every check passed."""
    stop: threading.Event | None = None
    """Once set, unpacking stops (``Cancelled``) before anything is moved into place."""


@dataclass(frozen=True)
class _Member:
    name: str
    size: int
    is_dir: bool
    handle: Any  # the format's own record (ZipInfo, TarInfo)


def extract_archive(archive: Path, dest: Path, guard: Guard | None = None) -> list[Path]:
    """Extract ``archive`` (by its suffix: zip, tar.gz, tgz) into ``dest``; the files it unpacked."""
    name = archive.name.lower()
    if name.endswith(".zip"):
        return extract_zip(archive, dest, guard)
    if name.endswith((".tar.gz", ".tgz")):
        return extract_tar(archive, dest, guard)
    raise DataError(f"{archive}: not an archive this toolkit unpacks ({', '.join(ARCHIVE_SUFFIXES)})")


def extract_zip(archive: Path, dest: Path, guard: Guard | None = None) -> list[Path]:
    guard = guard or Guard()
    with _open_zip(archive) as zf:
        members = _checked(archive, dest, (_zip_member(archive, info) for info in zf.infolist()), guard)
        return _unpack(archive, dest, members, lambda m: zf.open(m.handle), guard)


def _open_zip(archive: Path) -> zipfile.ZipFile:
    try:
        return zipfile.ZipFile(archive)
    except (zipfile.BadZipFile, OSError) as exc:
        raise UnreadableArchive(f"{archive}: not a readable zip archive ({exc})") from None


def check_zip(archive: Path) -> None:
    """Read every member of a zip to its end, so each one's CRC-32 is checked; ``DataError``
    naming the first member that fails."""
    with _open_zip(archive) as zf:
        for info in zf.infolist():
            try:
                with zf.open(info) as src:
                    while src.read(CHUNK):
                        pass
            except _READ_ERRORS as exc:
                raise _unreadable(archive, info.filename, exc) from None


def _unreadable(archive: Path, member: str, exc: BaseException) -> UnreadableArchive:
    return UnreadableArchive(f"{archive}: cannot unpack member {member!r} ({exc}); nothing of the archive was unpacked")


def _open_tar(archive: Path) -> tarfile.TarFile:
    try:
        return tarfile.open(archive, "r:gz")
    except (*_READ_ERRORS, OSError) as exc:
        raise UnreadableArchive(f"{archive}: not a readable tar.gz archive ({exc})") from None


def extract_tar(archive: Path, dest: Path, guard: Guard | None = None) -> list[Path]:
    guard = guard or Guard()
    with _open_tar(archive) as tf:

        def open_member(member: _Member) -> IO[bytes]:
            src = tf.extractfile(member.handle)
            assert src is not None, "only regular files are unpacked"
            return src

        members = _checked(archive, dest, _tar_members(archive, tf), guard)
        return _unpack(archive, dest, members, open_member, guard)


def _refuse(archive: Path, member: str, why: str) -> DataError:
    return DataError(f"{archive}: refusing member {member!r}: {why}; nothing of the archive was unpacked")


def _zip_member(archive: Path, info: zipfile.ZipInfo) -> _Member:
    kind = stat.S_IFMT(info.external_attr >> 16)  # 0 when the zip was written without Unix modes
    if kind == stat.S_IFLNK:
        raise _refuse(archive, info.filename, "it is a link")
    if kind not in (0, stat.S_IFREG, stat.S_IFDIR):
        raise _refuse(archive, info.filename, "it is not a regular file or directory")
    return _Member(info.filename, info.file_size, info.is_dir(), info)


def _tar_members(archive: Path, tf: tarfile.TarFile) -> Iterator[_Member]:
    """The members one header at a time: a bomb is refused before its data is decompressed."""
    headers = iter(tf)
    while True:
        try:
            info = next(headers)
        except StopIteration:
            return
        except _READ_ERRORS as exc:
            raise UnreadableArchive(f"{archive}: cannot unpack ({exc}); nothing of the archive was unpacked") from None
        if info.issym() or info.islnk():
            raise _refuse(archive, info.name, "it is a link")
        if not (info.isreg() or info.isdir()):
            raise _refuse(archive, info.name, "it is not a regular file or directory")
        yield _Member(info.name, info.size if info.isreg() else 0, info.isdir(), info)


def _staging(archive: Path, dest: Path) -> Path:
    return dest / f".{archive.name}.extracting"


def _checked(archive: Path, dest: Path, members: Iterable[_Member], guard: Guard) -> list[_Member]:
    """The file members, normalized, once all of them passed every rule (else ``DataError``)."""
    budget = MAX_RATIO * max(1, archive.stat().st_size) + (1 << 20)
    files: dict[str, _Member] = {}
    dirs: set[str] = set()
    total = 0
    for member in members:
        if member.is_dir and not PurePosixPath(member.name).parts:
            continue  # the archive's root ("./")
        try:
            name = safe_relative(member.name.rstrip("/") or ".", str(archive))
        except ConfigError:
            raise _refuse(archive, member.name, f"it would land outside {dest}") from None
        if member.is_dir:
            dirs.add(name)
            continue
        if member.size > MAX_MEMBER_BYTES:
            raise _refuse(archive, member.name, f"{member.size} bytes is absurd")
        total += member.size
        if total > budget:
            raise DataError(
                f"{archive}: its members add up to more than {MAX_RATIO} times its {archive.stat().st_size} "
                "bytes: an archive bomb? nothing of it was unpacked"
            )
        files[name] = _Member(name, member.size, False, member.handle)  # a repeated name: the last one wins
    folders = dirs | {str(p) for name in files for p in PurePosixPath(name).parents if str(p) != "."}
    clash = sorted(set(files) & folders)
    if clash:
        raise _refuse(archive, clash[0], "it is both a file and a directory of other members")
    for name in files:
        _check_destination(archive, dest, name, guard)
    return list(files.values())


def _check_destination(archive: Path, dest: Path, name: str, guard: Guard) -> None:
    parts = PurePosixPath(name).parts
    if parts[0] == _staging(archive, dest).name:
        raise _refuse(archive, name, "it is named like the directory it is unpacked in")
    for i in range(1, len(parts)):
        folder = dest.joinpath(*parts[:i])
        if folder in guard.protected:
            raise _refuse(archive, name, f"it would land below {folder}, a file the manifest lists")
        if folder.is_symlink() or (folder.exists() and not folder.is_dir()):
            raise _refuse(archive, name, f"it would land below {folder}, which is a link or not a directory")
    final = dest.joinpath(*parts)
    if final in guard.protected:
        raise _refuse(archive, name, f"it would replace {final}, a file the manifest lists")
    if os.path.lexists(final):
        if final not in guard.owned:
            raise _refuse(
                archive, name, f"it would replace {final}, which did not come from this archive (move it away)"
            )
        if final.is_symlink() or not final.is_file():
            raise _refuse(archive, name, f"it would replace {final}, which is not a regular file")


def _unpack(
    archive: Path, dest: Path, files: list[_Member], open_member: Callable[[_Member], IO[bytes]], guard: Guard
) -> list[Path]:
    """Unpack checked members into a staging directory, then move them into place."""
    staging = _staging(archive, dest)
    shutil.rmtree(staging, ignore_errors=True)
    try:
        for member in files:
            _copy(archive, member, open_member, staging / member.name, guard.stop)
        finals = [dest / member.name for member in files]
        if guard.before_move is not None:
            guard.before_move(finals)
        for member, final in zip(files, finals, strict=True):
            final.parent.mkdir(parents=True, exist_ok=True)
            (staging / member.name).replace(final)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return finals


def _copy(
    archive: Path,
    member: _Member,
    open_member: Callable[[_Member], IO[bytes]],
    target: Path,
    stop: threading.Event | None,
) -> None:
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        # Both formats stop reading a member at its declared size, which the bomb guard counted.
        with open_member(member) as src, target.open("wb") as out:
            while chunk := src.read(CHUNK):
                if stop is not None and stop.is_set():
                    raise Cancelled
                out.write(chunk)
    except _READ_ERRORS as exc:
        raise _unreadable(archive, member.name, exc) from None
    except OSError as exc:
        raise OutputError(
            f"{target}: cannot write ({exc.strerror or exc}) while unpacking {archive}; free space and run again"
        ) from None
