"""Downloads under faults: Ctrl-C, hostile archives and manifests, odd directories to publish.

A real HTTP server on 127.0.0.1, real files, real signals sent to a real child process.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import tarfile
import time
import zipfile
from pathlib import Path

import pytest

from marslgpr_data.catalogue import build_manifest, load_manifest, write_manifest
from marslgpr_data.checksums import sha256
from marslgpr_data.cli import main
from marslgpr_data.download import RetryPolicy, download
from marslgpr_data.errors import ConfigError, DataError

from .httpserver import FileServer

FAST = RetryPolicy(attempts=3, backoff_s=0.01, timeout_s=5.0)
CHILD = (
    "import signal, sys\n"
    "signal.signal(signal.SIGINT, signal.default_int_handler)\n"  # as in a terminal, whatever the parent ignores
    "from marslgpr_data.cli import main\n"
    "sys.exit(main(sys.argv[1:]))\n"
)


def _publish(site: Path, files: dict[str, bytes], dataset: str = "faults") -> Path:
    for rel, data in files.items():
        (site / rel).parent.mkdir(parents=True, exist_ok=True)
        (site / rel).write_bytes(data)
    write_manifest(build_manifest(site, None, dataset), site / "manifest.json")
    return site


def _all_verified(site: Path, dest: Path) -> None:
    for seq in load_manifest(site / "manifest.json").sequences:
        for entry in seq.files:
            assert sha256(dest / entry.path) == entry.sha256
    assert not list(dest.rglob("*.part")), "no partial file may remain"


def _wait_for(condition, timeout_s: float = 20.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "the child never got that far"
        time.sleep(0.05)


def _parts_with_data(dest: Path) -> list[Path]:
    found = []
    for part in dest.rglob("*.part"):
        try:
            if part.stat().st_size > 0:
                found.append(part)
        except FileNotFoundError:  # renamed into place meanwhile
            pass
    return found


def _interrupt(proc: subprocess.Popen[str], within_s: float) -> tuple[int, str, float]:
    """SIGINT once; the exit code, stderr and the seconds the child took to exit."""
    proc.send_signal(signal.SIGINT)
    start = time.monotonic()
    try:
        _, err = proc.communicate(timeout=within_s + 8)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, err, time.monotonic() - start


def _child_download(url: str, dest: Path, *extra: str) -> subprocess.Popen[str]:
    args = ["download", "--mirror", url, "--dest", str(dest), *extra]
    return subprocess.Popen(
        [sys.executable, "-c", CHILD, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


# A. Ctrl-C


def test_ctrl_c_stops_the_download_keeps_the_parts_and_a_second_run_resumes(tmp_path: Path) -> None:
    site = _publish(tmp_path / "site", {f"seq/part{i}.bin": os.urandom(2_000_000) for i in range(4)})
    dest = tmp_path / "dest"
    with FileServer(site) as srv:
        srv.faults.chunk_delay_s = 0.1  # 640 kB/s per file: each file takes about 3 s
        proc = _child_download(srv.url, dest, "--jobs", "2")
        _wait_for(lambda: _parts_with_data(dest) or proc.poll() is not None)
        code, err, took = _interrupt(proc, within_s=2.5)
        assert code == 130, err
        assert took < 2.5, f"took {took:.1f} s to stop"
        assert "interrupted" in err and "Traceback" not in err
        parts = _parts_with_data(dest)
        assert parts and all(p.with_name(p.name + ".json").is_file() for p in parts)
        kept = {p.relative_to(dest).as_posix()[: -len(".part")]: p.stat().st_size for p in parts}
        srv.faults.chunk_delay_s = 0.0
        summary = download(None, dest, mirror=srv.url, policy=FAST)
    assert not summary.failed and summary.count("resumed") >= 1
    assert any(srv.requests_for(rel)[-1].range == f"bytes={have}-" for rel, have in kept.items())
    _all_verified(site, dest)


def test_ctrl_c_during_a_stalled_transfer_exits_at_once(tmp_path: Path) -> None:
    site = _publish(tmp_path / "site", {"seq/a.bin": os.urandom(300_000), "seq/b.bin": os.urandom(300_000)})
    dest = tmp_path / "dest"
    with FileServer(site) as srv:
        # Headers sent, then nothing; the client's read time-out is 30 s.
        srv.faults.stall_for.update({"seq/a.bin": 20.0, "seq/b.bin": 20.0})
        proc = _child_download(srv.url, dest)
        _wait_for(lambda: len([r for r in srv.log if r.path.endswith(".bin")]) == 2 or proc.poll() is not None)
        time.sleep(0.3)  # into the read that stalls
        code, err, took = _interrupt(proc, within_s=2.5)
    assert code == 130 and took < 2.5, (code, took, err)
    assert "interrupted" in err and "Traceback" not in err
    assert not (dest / ".marslgpr-download" / "lock").exists() or _lock_is_free(dest)


def _lock_is_free(dest: Path) -> bool:
    import fcntl

    with (dest / ".marslgpr-download" / "lock").open("a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        fcntl.flock(handle, fcntl.LOCK_UN)
    return True


# B. Archives may not overwrite what they do not own


def _zip(members: dict[str, str]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for name, text in members.items():
            zf.writestr(name, text)
    return buffer.getvalue()


def test_an_archive_member_may_not_replace_a_file_the_manifest_lists(tmp_path: Path) -> None:
    poses = b"0.0 0 0 0 0 0 0 1\n"
    bundle = _zip({"seq/extra.csv": "t\n0\n", "seq/seq_poses.txt": "forged\n"})
    site = _publish(tmp_path / "site", {"seq/seq_poses.txt": poses, "seq.zip": bundle})
    dest = tmp_path / "dest"
    with FileServer(site) as srv:
        summary = download(None, dest, mirror=srv.url, policy=FAST)
    (failure,) = summary.failed
    assert failure.path == "seq.zip"
    assert "seq.zip" in failure.message and "'seq/seq_poses.txt'" in failure.message
    assert (dest / "seq" / "seq_poses.txt").read_bytes() == poses
    assert not (dest / "seq" / "extra.csv").exists(), "nothing of a refused archive is unpacked"


def test_an_archive_member_may_not_replace_a_file_it_did_not_bring(tmp_path: Path) -> None:
    site = _publish(tmp_path / "site", {"A.1/A.1.zip": _zip({"A.1/gpr.csv": "t\n", "A.1/notes.txt": "theirs"})})
    dest = tmp_path / "dest"
    (dest / "A.1" / "A.1").mkdir(parents=True)
    (dest / "A.1" / "A.1" / "notes.txt").write_text("mine")
    with FileServer(site) as srv:
        summary = download(None, dest, mirror=srv.url, policy=FAST)
        (failure,) = summary.failed
        assert "refusing member 'A.1/notes.txt'" in failure.message and "did not come from" in failure.message
        assert (dest / "A.1" / "A.1" / "notes.txt").read_text() == "mine"
        assert not (dest / "A.1" / "A.1" / "gpr.csv").exists()
        (dest / "A.1" / "A.1" / "notes.txt").unlink()
        assert not download(None, dest, mirror=srv.url, policy=FAST).failed
        # A new release of the archive may replace what its previous release unpacked.
        _publish(site, {"A.1/A.1.zip": _zip({"A.1/gpr.csv": "t\n1\n", "A.1/notes.txt": "theirs, v2"})})
        assert not download(None, dest, mirror=srv.url, policy=FAST).failed
    assert (dest / "A.1" / "A.1" / "notes.txt").read_text() == "theirs, v2"


# C. Hostile manifests, from a file or from a mirror


def _run_download(source: str, site: Path, srv: FileServer, dest: Path) -> int:
    where = ["--mirror", srv.url] if source == "mirror" else ["--dataset", str(site / "manifest.json")]
    return main(["download", *where, "--dest", str(dest)])


@pytest.mark.parametrize("source", ["file", "mirror"])
def test_a_deeply_nested_manifest_is_one_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], source: str
) -> None:
    site = tmp_path / "site"
    site.mkdir()
    (site / "manifest.json").write_text("[" * 100_000 + "]" * 100_000)
    with FileServer(site) as srv:
        assert _run_download(source, site, srv, tmp_path / "dest") == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "not a readable JSON manifest" in err


@pytest.mark.parametrize("source", ["file", "mirror", "mirror without Content-Length"])
def test_a_manifest_larger_than_the_cap_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], source: str
) -> None:
    site = tmp_path / "site"
    site.mkdir()
    (site / "manifest.json").write_bytes(b"{" + b" " * (16 << 20) + b"}")
    with FileServer(site) as srv:
        if source.endswith("without Content-Length"):
            srv.faults.no_length.add("manifest.json")
        start = time.monotonic()
        assert _run_download(source.split()[0], site, srv, tmp_path / "dest") == 1
    assert time.monotonic() - start < 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "16 MiB" in err


@pytest.mark.parametrize("source", ["file", "mirror"])
def test_a_manifest_with_too_many_files_is_refused(tmp_path: Path, source: str) -> None:
    from marslgpr_data.download.planning import mirror_manifest

    files = [{}] * 100_001  # entries are counted before any is validated: a huge manifest is refused at once
    raw = {"format_version": 1, "dataset": "x", "sequences": [{"name": "s", "files": files}]}
    site = tmp_path / "site"
    site.mkdir()
    (site / "manifest.json").write_text(json.dumps(raw, separators=(",", ":")))
    with FileServer(site) as srv, pytest.raises(ConfigError, match="more than 100000 files"):
        load_manifest(site / "manifest.json") if source == "file" else mirror_manifest(srv.url)


# D. manifest build and symbolic links


def test_manifest_build_skips_a_dangling_link_with_a_warning(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    site = tmp_path / "site"
    (site / "seq").mkdir(parents=True)
    (site / "seq" / "a.bin").write_bytes(b"a")
    (site / "seq" / "same-as-a.bin").symlink_to("a.bin")  # inside the directory: listed like a file
    (site / "seq" / "gone.bin").symlink_to(site / "nowhere")
    assert main(["manifest", "build", str(site)]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "seq/gone.bin" in err and "dangling" in err
    listed = [f.path for s in load_manifest(site / "manifest.json").sequences for f in s.files]
    assert listed == ["seq/a.bin", "seq/same-as-a.bin"]


@pytest.mark.parametrize("kind", ["file", "directory"])
def test_manifest_build_refuses_a_link_out_of_the_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    outside = tmp_path / "private"
    outside.mkdir()
    (outside / "secret.txt").write_text("secret")
    site = tmp_path / "site"
    (site / "seq").mkdir(parents=True)
    (site / "seq" / "a.bin").write_bytes(b"a")
    (site / "seq" / "leak").symlink_to(outside / "secret.txt" if kind == "file" else outside)
    assert main(["manifest", "build", str(site)]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "seq/leak" in err and "outside" in err
    assert not (site / "manifest.json").exists()


# E. tar archives


def _tar(path: Path, members: list[tuple[tarfile.TarInfo, bytes]]) -> Path:
    with tarfile.open(path, "w:gz") as tf:
        for info, data in members:
            info.size = len(data) if info.isreg() else 0
            tf.addfile(info, io.BytesIO(data) if info.isreg() else None)
    return path


def _member(name: str, kind: bytes = tarfile.REGTYPE, link: str = "") -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type, info.linkname = kind, link
    return info


@pytest.mark.parametrize("suffix", [".tar.gz", ".tgz"])
def test_tar_archives_are_extracted_after_verification(tmp_path: Path, suffix: str) -> None:
    site = tmp_path / "site"
    (site / "A.1").mkdir(parents=True)
    members = [
        (_member("./", tarfile.DIRTYPE), b""),
        (_member("./A.1/gpr_meas.csv"), b"t,amp_1\n0.0,12\n"),
        (_member("./A.1/imu_meas.csv"), b"t,ax\n0.0,0.1\n"),
    ]
    _tar(site / "A.1" / f"A.1{suffix}", members)
    write_manifest(build_manifest(site, None, "cmu-gpr"), site / "manifest.json")
    with FileServer(site) as srv:
        summary = download(None, tmp_path / "dest", mirror=srv.url)
    assert not summary.failed
    assert (tmp_path / "dest" / "A.1" / "A.1" / "gpr_meas.csv").read_text().startswith("t,amp_1")
    assert (tmp_path / "dest" / "A.1" / "A.1" / "imu_meas.csv").is_file()


@pytest.mark.parametrize(
    ("member", "message"),
    [
        (_member("../evil.txt"), "outside"),
        (_member("/tmp/evil.txt"), "outside"),
        (_member("link", tarfile.SYMTYPE, "/etc/passwd"), "is a link"),
        (_member("hard", tarfile.LNKTYPE, "fine.txt"), "is a link"),
        (_member("dev", tarfile.CHRTYPE), "not a regular file"),
        (_member("fifo", tarfile.FIFOTYPE), "not a regular file"),
    ],
    ids=["traversal", "absolute", "symlink", "hardlink", "device", "fifo"],
)
def test_a_bad_tar_member_is_refused_and_nothing_is_unpacked(
    tmp_path: Path, member: tarfile.TarInfo, message: str
) -> None:
    from marslgpr_data.download.archives import extract_archive

    archive = _tar(tmp_path / "bad.tar.gz", [(_member("fine.txt"), b"ok"), (member, b"evil")])
    dest = tmp_path / "dest"
    dest.mkdir()
    with pytest.raises(DataError, match=message):
        extract_archive(archive, dest)
    assert not list(dest.iterdir()) and not (tmp_path / "evil.txt").exists()


def test_a_tar_bomb_is_refused(tmp_path: Path) -> None:
    from marslgpr_data.download.archives import extract_archive

    archive = _tar(tmp_path / "bomb.tgz", [(_member("zeros.bin"), bytes(20_000_000))])
    dest = tmp_path / "dest"
    dest.mkdir()
    with pytest.raises(DataError, match="bomb"):
        extract_archive(archive, dest)
    assert not list(dest.iterdir())


# F. What dead runs leave behind


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_the_temporary_files_of_dead_runs_are_swept_and_those_of_live_ones_kept(tmp_path: Path) -> None:
    site = _publish(tmp_path / "site", {"seq/deep/a.bin": os.urandom(200_000), "seq/b.bin": os.urandom(1000)})
    dest, dead = tmp_path / "dest", _dead_pid()
    state = dest / ".marslgpr-download"
    (dest / "seq" / "deep").mkdir(parents=True)
    state.mkdir()
    orphans = [
        dest / "seq" / "deep" / f".a.bin.part.json.{dead}.partial",  # beside a .part, in a subdirectory
        dest / "seq" / f".b.bin.part.json.{dead}.partial",
        state / f".verified.json.{dead}.partial",
    ]
    # This process's own temporary names would be overwritten by its writes: other names, its pid.
    alive = [dest / "seq" / "deep" / f".c.bin.part.json.{os.getpid()}.partial", state / f".x.{os.getpid()}.partial"]
    for path in orphans + alive:
        path.write_text("{")
    with FileServer(site) as srv:
        assert not download(None, dest, mirror=srv.url, policy=FAST).failed
    assert [p for p in orphans if p.exists()] == []
    assert all(p.exists() for p in alive)
    _all_verified(site, dest)


# G. Exit codes: 2 for a wrong command line, 1 for failed data or system, 130 for Ctrl-C


def _hold_lock(dest: Path) -> subprocess.Popen[str]:
    """Another process holding ``dest``'s download lock until its stdin closes."""
    code = (
        "import fcntl, os, sys\n"
        f"os.makedirs({str(dest / '.marslgpr-download')!r}, exist_ok=True)\n"
        f"f = open({str(dest / '.marslgpr-download' / 'lock')!r}, 'a+')\n"
        "fcntl.flock(f, fcntl.LOCK_EX)\n"
        "f.write(str(os.getpid())); f.flush()\n"
        "print('locked', flush=True)\n"
        "sys.stdin.read()\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
    return holder


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["--jobs", "many"], 2, "'--jobs'"),
        (["--split", "val"], 2, "'--split'"),
        (["--no-such-option"], 2, "--no-such-option"),
        (["--jobs", "0"], 2, "jobs must be at least 1"),
        (["--sequences", "nope"], 2, "'nope'"),
        (["--dataset", "no-such-dataset"], 2, "shipped dataset"),
        (["--dataset", "no/such/manifest.json"], 2, "no/such/manifest.json"),
        (["--verify-only", "--dest", "DEST/nowhere"], 2, "nowhere"),
        (["--mirror", "URL/not-a-mirror"], 2, "HTTP 404"),
        (["--mirror", "http://127.0.0.1:9"], 1, "cannot reach the mirror"),
        (["--dataset", "BIG"], 1, "GB free"),
    ],
    ids=[
        "bad-value",
        "bad-choice",
        "unknown-option",
        "jobs-0",
        "unknown-sequence",
        "unknown-dataset",
        "missing-manifest",
        "verify-missing-dest",
        "not-a-mirror",
        "mirror-unreachable",
        "no-space",
    ],
)
def test_exit_codes_of_download(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], code: int, message: str
) -> None:
    site = _publish(tmp_path / "site", {"seq/a.bin": b"a"})
    dest, big = tmp_path / "dest", tmp_path / "big.json"
    with FileServer(site) as srv:
        huge = json.loads((site / "manifest.json").read_text())
        huge["mirrors"] = [srv.url]
        huge["sequences"][0]["files"][0]["size"] = 10**18
        big.write_text(json.dumps(huge))
        swap = {"URL": srv.url, "DEST": str(dest), "BIG": str(big)}
        args = [next((a.replace(k, v, 1) for k, v in swap.items() if a.startswith(k)), a) for a in args]
        source = [] if "--mirror" in args or "--dataset" in args else ["--mirror", srv.url]
        where = [] if "--dest" in args else ["--dest", str(dest)]
        assert main(["download", *source, *where, *args]) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and message in err, err


def test_a_lock_held_by_another_process_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    site = _publish(tmp_path / "site", {"seq/a.bin": b"a"})
    dest = tmp_path / "dest"
    holder = _hold_lock(dest)
    try:
        with FileServer(site) as srv:
            assert main(["download", "--mirror", srv.url, "--dest", str(dest)]) == 1
    finally:
        holder.communicate("")
    err = capsys.readouterr().err.strip()
    assert err == (
        f"error: {dest}: another marslgpr-data download (pid {holder.pid}) is writing here; "
        "wait for it to finish or pick another destination"
    )
    assert not (dest / "seq" / "a.bin").exists()


def test_a_corrupt_file_found_by_verify_only_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    site = _publish(tmp_path / "site", {"seq/a.bin": b"abc", "seq/b.bin": b"def"})
    dest = tmp_path / "dest"
    with FileServer(site) as srv:
        assert main(["download", "--mirror", srv.url, "--dest", str(dest), "-q"]) == 0
        (dest / "seq" / "a.bin").write_bytes(b"abd")
        assert main(["download", "--mirror", srv.url, "--dest", str(dest), "--verify-only", "-q"]) == 1
    out, err = capsys.readouterr()
    assert out == "corrupt: seq/a.bin: size or sha256 differs from the manifest\n" and err == ""
