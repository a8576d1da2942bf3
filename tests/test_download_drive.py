"""CMU-GPR from Google Drive: confirmation pages, pages that are not the file, published sizes,
zip CRCs and pinning, against a Drive-like server on 127.0.0.1 (``httpserver.DriveServer``)."""

from __future__ import annotations

import hashlib
import io
import json
import os
import random
import re
import zipfile
from pathlib import Path

import pytest

from marslgpr_data.catalogue import load_manifest
from marslgpr_data.cli import main
from marslgpr_data.download import RetryPolicy, download
from marslgpr_data.resources import manifests_dir

from .httpserver import DriveServer

FAST = RetryPolicy(attempts=3, backoff_s=0.01, timeout_s=5.0)
ONCE = RetryPolicy(attempts=1, backoff_s=0.0, timeout_s=5.0)
BIG, SMALL = "1BigArchiveId_AbCdEf", "1SmallArchiveId_XyZ"
"""Drive ids: one file over the server's confirmation threshold, one under it."""
COMMENT = b"CMU-GPR test archive"


def _zip(name: str, size: int, seed: int) -> bytes:
    """A stored zip of about ``size`` bytes with its sequence's files in a top directory, as CMU-GPR's."""
    rng = random.Random(seed)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr(f"{name}/gpr_meas.csv", "t,amp_1\n0.0,12\n")
        zf.writestr(f"{name}/data.bin", rng.randbytes(size))
        zf.comment = COMMENT
    return out.getvalue()


ARCHIVES = {BIG: _zip("1613063428-0-gates_g-cmu-gpr", 1_200_000, 1), SMALL: _zip("1613065150-0-gates_g", 150_000, 2)}
NAMES = {BIG: ("A.0", "A.0/1613063428-0-gates_g-cmu-gpr.zip"), SMALL: ("A.6", "A.6/1613065150-0-gates_g-cmu-gpr.zip")}


def _manifest(tmp_path: Path, server: DriveServer, published_mb: dict[str, float] | None = None) -> Path:
    """A manifest like the shipped one: each archive at its Drive link, with the size published
    in MB to 0.1 MB, and no sha256."""
    sequences = []
    for file_id, data in server.files.items():
        name, path = NAMES[file_id]
        value = (published_mb or {}).get(file_id, round(len(data) / 1e6, 1))
        entry = {
            "path": path,
            "size": None,
            "sha256": None,
            "kind": "archive",
            "url": server.link(file_id),
            "page": f"{server.url}/file/d/{file_id}/view",
            "published_size": {"value": value, "unit": "MB", "rounded_to": 0.1},
        }
        sequences.append({"name": name, "split": "train", "files": [entry]})
    path = tmp_path / "cmu-gpr-drive.json"
    path.write_text(json.dumps({"format_version": 1, "dataset": "cmu-gpr", "mirrors": [], "sequences": sequences}))
    return path


def _nothing_kept(dest: Path, path: str) -> None:
    """No file, ``.part`` or record of it, and nothing unpacked: only the downloader's state remains."""
    assert not (dest / path).exists() and not (dest / f"{path}.part").exists()
    assert not (dest / f"{path}.part.json").exists()
    leftovers = [p for p in dest.rglob("*") if p.is_file() and ".marslgpr-download" not in p.parts]
    assert leftovers == []
    record = dest / ".marslgpr-download" / "verified.json"
    assert not record.exists() or path not in json.loads(record.read_text())


def _record(dest: Path) -> dict:
    return json.loads((dest / ".marslgpr-download" / "verified.json").read_text())


@pytest.mark.parametrize("variant", ["form", "link", "cookie"])
def test_a_confirmation_page_is_passed_and_the_archive_unpacks_under_its_sequence(tmp_path: Path, variant: str) -> None:
    with DriveServer({BIG: ARCHIVES[BIG]}, variant=variant) as server:
        summary = download(_manifest(tmp_path, server), tmp_path / "dest", policy=FAST)
        log = [(r.endpoint, r.status, r.page) for r in server.log]
    assert not summary.failed, [o.message for o in summary.failed]
    dest, (name, path) = tmp_path / "dest", NAMES[BIG]
    assert (dest / path).read_bytes() == ARCHIVES[BIG]
    unpacked = dest / name / "1613063428-0-gates_g-cmu-gpr" / "gpr_meas.csv"
    assert unpacked.read_text().startswith("t,amp_1"), "the archive unpacks under DEST/<sequence>/"
    assert {p.relative_to(dest).parts[0] for p in dest.iterdir()} == {name, ".marslgpr-download"}
    final = "download" if variant == "form" else "uc"
    assert log == [("uc", 200, True), (final, 200, False)]
    assert _record(dest)[path]["sha256"] == hashlib.sha256(ARCHIVES[BIG]).hexdigest()
    assert _record(dest)[path]["checked"] == "size+crc"
    (outcome,) = summary.outcomes
    assert outcome.status == "downloaded" and outcome.crc_only and outcome.size == len(ARCHIVES[BIG])


@pytest.mark.parametrize("redirect", [None, 302, 303])
def test_a_small_file_comes_at_once_or_after_a_redirect(tmp_path: Path, redirect: int | None) -> None:
    with DriveServer({SMALL: ARCHIVES[SMALL]}) as server:
        server.redirect = redirect
        summary = download(_manifest(tmp_path, server), tmp_path / "dest", policy=FAST)
        log = [(r.endpoint, r.status) for r in server.log]
    assert not summary.failed, [o.message for o in summary.failed]
    assert (tmp_path / "dest" / NAMES[SMALL][1]).read_bytes() == ARCHIVES[SMALL]
    assert log == ([("uc", 200)] if redirect is None else [("uc", redirect), ("download", 200)])


@pytest.mark.parametrize(
    ("page", "says"),
    [
        ("quota", ["Too many users have viewed or downloaded this file recently", "wait a day"]),
        ("permission", ["sign-in or permission page", "signed in to an account"]),
        ("other", ["a web page (HTTP 200, title 'Wi-Fi login')"]),
    ],
)
def test_a_page_that_is_not_the_file_is_one_clear_error_and_nothing_is_kept(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], page: str, says: list[str]
) -> None:
    dest, (name, path) = tmp_path / "dest", NAMES[BIG]
    with DriveServer({BIG: ARCHIVES[BIG]}) as server:
        server.pages[BIG] = page
        manifest = _manifest(tmp_path, server)
        assert main(["download", "--dataset", str(manifest), "--dest", str(dest)]) == 1
        assert len(server.log) == 1, "a page that is not the file is not asked for again"
        (line,) = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
        assert line.startswith(f"error: {path}: sequence {name}: ")
        for words in [*says, "nothing of it was kept", f"{server.url}/file/d/{BIG}/view", str(dest / path)]:
            assert words in line
        _nothing_kept(dest, path)

        # The way out the message gives: the file saved by hand where it says, then download verifies it.
        (dest / path).write_bytes(ARCHIVES[BIG])
        assert main(["download", "--dataset", str(manifest), "--dest", str(dest)]) == 0
        assert len(server.log) == 1
    assert "skipped 1" in capsys.readouterr().out
    assert (dest / name / "1613063428-0-gates_g-cmu-gpr" / "data.bin").is_file()


def test_an_interrupted_transfer_resumes_with_range_past_the_confirmation(tmp_path: Path) -> None:
    dest, path = tmp_path / "dest", NAMES[BIG][1]
    with DriveServer({BIG: ARCHIVES[BIG]}) as server:
        manifest = _manifest(tmp_path, server)
        server.drop_after[BIG] = 400_000
        assert [o.path for o in download(manifest, dest, policy=ONCE).failed] == [path]
        have = (dest / f"{path}.part").stat().st_size
        assert 0 < have <= 400_000 and not (dest / path).exists()
        summary = download(manifest, dest, policy=FAST)
        last = server.log[-1]
    assert not summary.failed and summary.count("resumed") == 1
    assert (last.endpoint, last.status, last.range) == ("download", 206, f"bytes={have}-")
    assert last.sent == len(ARCHIVES[BIG]) - have
    assert (dest / path).read_bytes() == ARCHIVES[BIG]


def test_a_server_without_range_support_starts_over_cleanly(tmp_path: Path) -> None:
    dest, path = tmp_path / "dest", NAMES[BIG][1]
    with DriveServer({BIG: ARCHIVES[BIG]}) as server:
        manifest = _manifest(tmp_path, server)
        server.drop_after[BIG] = 300_000
        download(manifest, dest, policy=ONCE)
        assert (dest / f"{path}.part").is_file()
        server.ranges = False
        summary = download(manifest, dest, policy=FAST)
        last = server.log[-1]
    assert not summary.failed and summary.count("downloaded") == 1
    assert last.range is not None and last.status == 200 and last.sent == len(ARCHIVES[BIG])
    assert (dest / path).read_bytes() == ARCHIVES[BIG]


@pytest.mark.parametrize("published_mb", [1.0, 1.4], ids=["file-larger", "file-smaller"])
@pytest.mark.parametrize("announced", [True, False], ids=["announced", "no-length"])
def test_a_size_beyond_the_published_rounding_is_refused_and_nothing_kept(
    tmp_path: Path, announced: bool, published_mb: float
) -> None:
    """The archive is 1.2 MB: published as 1.0 or 1.4 MB, it is refused whether the server
    announces its size (refused before the body is read) or not (refused once it is)."""
    dest, path = tmp_path / "dest", NAMES[BIG][1]
    with DriveServer({BIG: ARCHIVES[BIG]}) as server:
        if not announced:
            server.no_length.add(BIG)
        summary = download(_manifest(tmp_path, server, {BIG: published_mb}), dest, policy=FAST)
        fetched = [r for r in server.log if not r.page]
    (failure,) = summary.failed
    rounding = "(within 0.1 MB either way, 1 MB read as 1000000 or 1048576 bytes)"
    assert f"not the published {published_mb} MB {rounding}; " in failure.message
    assert len(fetched) == 1, "a wrong size is not retried"
    _nothing_kept(dest, path)


def test_a_published_size_read_in_binary_megabytes_is_accepted(tmp_path: Path) -> None:
    """1.2 MB read as 1.2 * 2**20 bytes: the archive is 1.26 MB in decimal megabytes."""
    data = _zip("binary", 1_258_000, 3)
    assert round(len(data) / 1e6, 1) != 1.2 and abs(len(data) / 2**20 - 1.2) < 0.05
    with DriveServer({BIG: data}) as server:
        assert not download(_manifest(tmp_path, server, {BIG: 1.2}), tmp_path / "dest", policy=FAST).failed


def _bad_crc(data: bytes) -> bytes:
    """The archive with one byte of a member's stored data changed: same size, a failing CRC-32."""
    broken = bytearray(data)
    broken[data.index(b"0.0,12")] ^= 0x01
    return bytes(broken)


def test_a_bad_crc_fails_the_archive_unpacks_nothing_and_deletes_it(tmp_path: Path) -> None:
    dest, (name, path) = tmp_path / "dest", NAMES[BIG]
    with DriveServer({BIG: _bad_crc(ARCHIVES[BIG])}) as server:
        manifest = _manifest(tmp_path, server)
        (failure,) = download(manifest, dest, policy=FAST).failed
        assert failure.path == path
        assert f"{dest / path}: cannot unpack member '1613063428-0-gates_g-cmu-gpr/gpr_meas.csv'" in failure.message
        assert "Bad CRC-32" in failure.message and "deleted" in failure.message
        _nothing_kept(dest, path)
        assert not (dest / name).exists() or not any((dest / name).iterdir())

        server.files[BIG] = ARCHIVES[BIG]  # Drive serves the good archive again
        assert not download(manifest, dest, policy=FAST).failed
    assert (dest / path).read_bytes() == ARCHIVES[BIG]


def test_a_later_run_checks_by_size_and_crc_only_and_fetches_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest = tmp_path / "dest"
    with DriveServer({BIG: ARCHIVES[BIG], SMALL: ARCHIVES[SMALL]}) as server:
        manifest = _manifest(tmp_path, server)
        assert main(["download", "--dataset", str(manifest), "--dest", str(dest)]) == 0
        assert "2 files checked by size and CRC only" in capsys.readouterr().out
        before = len(server.log)
        assert main(["download", "--dataset", str(manifest), "--dest", str(dest), "--verbose"]) == 0
        assert len(server.log) == before
    out, err = capsys.readouterr()
    assert "skipped 2" in out and "2 files checked by size and CRC only (no sha256 is published)" in out
    assert f"skipped {NAMES[BIG][1]}: present; checked by size and CRC only" in err
    assert main(["download", "--dataset", str(manifest), "--dest", str(dest), "--verify-only", "-v"]) == 0
    assert f"ok: {NAMES[BIG][1]} (size and CRC only)" in capsys.readouterr().err

    # The record is what spares a later run reading the archive: one changed behind its back
    # (same size, same mtime) is trusted by a download, and only --verify-only reads it again.
    archive = dest / NAMES[BIG][1]
    stat = archive.stat()
    archive.write_bytes(_bad_crc(archive.read_bytes()))
    os.utime(archive, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    assert main(["download", "--dataset", str(manifest), "--dest", str(dest)]) == 0
    assert "skipped 2" in capsys.readouterr().out
    assert main(["download", "--dataset", str(manifest), "--dest", str(dest), "--verify-only"]) == 1


def test_verify_only_finds_a_bad_crc_in_an_unpinned_archive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    dest, path = tmp_path / "dest", NAMES[BIG][1]
    with DriveServer({BIG: ARCHIVES[BIG]}) as server:
        manifest = _manifest(tmp_path, server)
        assert not download(manifest, dest, policy=FAST).failed
    (dest / path).write_bytes(_bad_crc(ARCHIVES[BIG]))
    assert main(["download", "--dataset", str(manifest), "--dest", str(dest), "--verify-only"]) == 1
    assert f"corrupt: {path}: its size is not the published 1.2 MB" in capsys.readouterr().out


def test_manifest_pin_writes_exact_sizes_and_sha256_that_catch_a_changed_byte(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest, path, pinned = tmp_path / "dest", NAMES[BIG][1], tmp_path / "pinned.json"
    with DriveServer({BIG: ARCHIVES[BIG], SMALL: ARCHIVES[SMALL]}) as server:
        manifest = _manifest(tmp_path, server)
        assert not download(manifest, dest, policy=FAST, sequences=["A.0"]).failed
        args = ["manifest", "pin", "--dataset", str(manifest), "--dest", str(dest)]
        assert main([*args, "--out", str(pinned)]) == 0
        out, err = capsys.readouterr()
        assert f"wrote {pinned}: 1 file pinned (exact size and sha256), 1 still without a sha256" in out
        assert f"warning: {NAMES[SMALL][1]}: not pinned: not downloaded" in err
        entries = {f.path: f for s in load_manifest(pinned).sequences for f in s.files}
        assert entries[path].size == len(ARCHIVES[BIG])
        assert entries[path].sha256 == hashlib.sha256(ARCHIVES[BIG]).hexdigest()
        assert entries[path].url == server.link(BIG) and entries[NAMES[SMALL][1]].sha256 is None
        assert load_manifest(manifest).sequences[0].files[0].sha256 is None, "the source manifest is left alone"

        before = len(server.log)
        assert main(["download", "--dataset", str(pinned), "--dest", str(dest), "--sequences", "A.0", "-v"]) == 0
        assert len(server.log) == before
        assert f"skipped {path}: present and verified" in capsys.readouterr().err

    # A byte of the zip's comment: no CRC covers it, so only the pinned sha256 can tell.
    data = bytearray((dest / path).read_bytes())
    data[data.rindex(COMMENT)] ^= 0x20
    (dest / path).write_bytes(bytes(data))
    verify = ["download", "--dest", str(dest), "--sequences", "A.0", "--verify-only"]
    assert main([*verify, "--dataset", str(manifest)]) == 0
    capsys.readouterr()
    assert main([*verify, "--dataset", str(pinned)]) == 1
    assert f"corrupt: {path}: size or sha256 differs" in capsys.readouterr().out


def test_manifest_pin_never_overwrites_the_manifest_it_reads_or_a_shipped_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest = tmp_path / "dest"
    with DriveServer({SMALL: ARCHIVES[SMALL]}) as server:
        manifest = _manifest(tmp_path, server)
        assert not download(manifest, dest, policy=FAST).failed
    source = manifest.read_bytes()
    shipped = manifests_dir() / "cmu-gpr.json"
    shipped_bytes = shipped.read_bytes()
    for dataset, out in ((str(manifest), manifest), ("cmu-gpr", shipped), (str(manifest), shipped)):
        assert main(["manifest", "pin", "--dataset", dataset, "--dest", str(dest), "--out", str(out)]) == 2
        assert "--out must be a new file" in capsys.readouterr().err
    assert manifest.read_bytes() == source and shipped.read_bytes() == shipped_bytes


def test_the_shipped_manifest_lists_the_eleven_drive_archives(tmp_path: Path) -> None:
    manifest = load_manifest("cmu-gpr")
    files = [(s.name, s.split, f) for s in manifest.sequences for f in s.files]
    assert [name for name, _, _ in files] == [f"A.{i}" for i in range(11)]
    for name, _, entry in files:
        drive_id = re.fullmatch(r"https://drive\.google\.com/uc\?export=download&id=([\w-]{33})", entry.url or "")
        assert drive_id and entry.page == f"https://drive.google.com/file/d/{drive_id.group(1)}/view"
        assert entry.path.startswith(f"{name}/") and entry.path.endswith("-cmu-gpr.zip") and entry.kind == "archive"
        assert entry.size is None and entry.sha256 is None and entry.crc_checked
        assert entry.published_size is not None and entry.published_size.unit == "MB"
    a10 = files[10][2].published_size
    assert a10 is not None and str(a10) == "1193.0 MB" and a10.matches(1_193_000_000) and a10.matches(1193 << 20)
    assert not a10.matches(1_193_200_000)


def test_the_dry_run_shows_the_published_sizes_and_about_the_total(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["download", "--dataset", "cmu-gpr", "--dest", str(tmp_path / "cmu"), "--dry-run"]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "11 files, about 6.96 GB in all (some sizes only as published, rounded)" in out
    assert "596.4 MB (as published)" in out and not (tmp_path / "cmu").exists()
    assert (
        main(["download", "--dataset", "cmu-gpr", "--dest", str(tmp_path / "cmu"), "--split", "test", "--dry-run"]) == 0
    )
    assert "4 files, about 2.74 GB" in " ".join(capsys.readouterr().out.split())


def test_no_page_is_ever_written_where_the_file_goes(tmp_path: Path) -> None:
    """A page answered to a resumed request leaves the ``.part`` of the real file as it was."""
    dest, path = tmp_path / "dest", NAMES[BIG][1]
    with DriveServer({BIG: ARCHIVES[BIG]}) as server:
        manifest = _manifest(tmp_path, server)
        server.drop_after[BIG] = 200_000
        download(manifest, dest, policy=ONCE)
        part = (dest / f"{path}.part").read_bytes()
        server.pages[BIG] = "quota"
        (failure,) = download(manifest, dest, policy=FAST).failed
    assert "download quota is used up" in failure.message
    assert (dest / f"{path}.part").read_bytes() == part == ARCHIVES[BIG][: len(part)]
    assert not (dest / path).exists() and b"<html" not in b"".join(p.read_bytes() for p in dest.rglob("*.part"))
