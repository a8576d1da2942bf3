"""Downloads from a real HTTP server on 127.0.0.1, with the faults a research network has."""

from __future__ import annotations

import fcntl
import json
import os
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from marslgpr_data.catalogue import build_manifest, load_manifest, write_manifest
from marslgpr_data.checksums import sha256
from marslgpr_data.cli import main
from marslgpr_data.download import RetryPolicy, download
from marslgpr_data.errors import BusyError, ConfigError, DataError, OutputError, ParameterError
from marslgpr_data.synth import SynthConfig, synthesize

from .httpserver import FileServer

FAST = RetryPolicy(attempts=3, backoff_s=0.01, timeout_s=5.0)


@pytest.fixture(scope="module")
def published(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A mirror directory: one synthetic sequence and its manifest (no base URL yet)."""
    root = tmp_path_factory.mktemp("mirror") / "site"
    synthesize(root, sequences=1, config=SynthConfig(duration_s=30.0), seed=4)
    write_manifest(build_manifest(root, None), root / "manifest.json")
    return root


@pytest.fixture
def server(published: Path, tmp_path: Path):  # type: ignore[no-untyped-def]
    """Serve a private copy of the mirror, so tests may change its files."""
    import shutil

    site = tmp_path / "site"
    shutil.copytree(published, site)
    with FileServer(site) as srv:
        manifest = json.loads((site / "manifest.json").read_text())
        manifest["mirrors"] = [srv.url]
        (site / "manifest.json").write_text(json.dumps(manifest))
        yield srv


def _bag(server: FileServer) -> str:
    manifest = load_manifest(server.root / "manifest.json")
    return next(f.path for f in manifest.sequences[0].files if f.kind == "bag")


def _all_verified(server: FileServer, dest: Path) -> None:
    manifest = load_manifest(server.root / "manifest.json")
    for entry in manifest.sequences[0].files:
        assert sha256(dest / entry.path) == entry.sha256
    assert not list(dest.rglob("*.part")), "no partial file may remain"


def test_fresh_download_then_everything_is_skipped(
    server: FileServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest = tmp_path / "dest"
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "--jobs", "3"]) == 0
    _all_verified(server, dest)
    first = len(server.log)
    assert main(["download", "--mirror", server.url, "--dest", str(dest)]) == 0
    assert len(server.log) == first + 1  # only the mirror's manifest.json again
    assert "skipped 3" in capsys.readouterr().out
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "--verify-only"]) == 0


def test_a_dropped_connection_resumes_with_only_the_remaining_bytes(server: FileServer, tmp_path: Path) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    size = (server.root / bag).stat().st_size
    server.faults.drop_after[bag] = 1_000_000
    summary = download(None, dest, mirror=server.url, policy=RetryPolicy(attempts=1, backoff_s=0.0))
    assert [o.path for o in summary.failed] == [bag]
    have = (dest / f"{bag}.part").stat().st_size
    assert 900_000 < have <= 1_000_000  # what arrived, to the last whole chunk
    assert not (dest / bag).exists()
    summary = download(None, dest, mirror=server.url, policy=FAST)
    assert not summary.failed and summary.count("resumed") == 1
    last = server.requests_for(bag)[-1]
    assert last.status == 206 and last.range == f"bytes={have}-" and last.sent == size - have
    _all_verified(server, dest)


def test_within_one_run_a_drop_is_retried_and_resumed(server: FileServer, tmp_path: Path) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    server.faults.drop_after[bag] = 500_000
    summary = download(None, dest, mirror=server.url, policy=FAST)
    assert not summary.failed
    assert [r.status for r in server.requests_for(bag)] == [200, 206]
    _all_verified(server, dest)


def test_a_server_ignoring_range_gives_a_clean_restart(server: FileServer, tmp_path: Path) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    size = (server.root / bag).stat().st_size
    server.faults.drop_after[bag] = 700_000
    download(None, dest, mirror=server.url, policy=RetryPolicy(attempts=1))
    server.faults.ignore_range = True
    summary = download(None, dest, mirror=server.url, policy=FAST)
    assert not summary.failed and summary.count("downloaded") == 1
    assert server.requests_for(bag)[-1].status == 200 and server.requests_for(bag)[-1].sent == size
    _all_verified(server, dest)


def test_a_file_changed_on_the_server_restarts(server: FileServer, tmp_path: Path) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    server.faults.drop_after[bag] = 600_000
    download(None, dest, mirror=server.url, policy=RetryPolicy(attempts=1))
    stat = (server.root / bag).stat()
    os.utime(server.root / bag, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))  # a new version: new ETag
    summary = download(None, dest, mirror=server.url, policy=FAST)
    assert not summary.failed
    assert server.requests_for(bag)[-1].status == 200  # If-Range did not match: whole file again
    _all_verified(server, dest)


def test_wrong_bytes_are_a_checksum_error_and_are_not_kept(server: FileServer, tmp_path: Path) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    server.faults.corrupt.add(bag)
    summary = download(None, dest, mirror=server.url, policy=FAST)
    (failure,) = summary.failed
    assert failure.path == bag and "sha256" in failure.message and "not kept" in failure.message
    assert len(server.requests_for(bag)) == 1  # a checksum mismatch is not retried
    assert not (dest / bag).exists() and not (dest / f"{bag}.part").exists()


def test_500_then_200_is_retried(server: FileServer, tmp_path: Path) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    server.faults.fail_first[bag] = 2
    summary = download(None, dest, mirror=server.url, policy=FAST)
    assert not summary.failed
    assert [r.status for r in server.requests_for(bag)] == [500, 500, 200]


def test_404_is_a_clear_error_and_the_other_files_are_fetched(
    server: FileServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    server.faults.missing.add(bag)
    assert main(["download", "--mirror", server.url, "--dest", str(dest)]) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(err) == 1 and bag in err[0] and "HTTP 404" in err[0]
    assert len(server.requests_for(bag)) == 1  # a 404 is not retried
    others = [f for f in load_manifest(server.root / "manifest.json").sequences[0].files if f.path != bag]
    assert all(sha256(dest / f.path) == f.sha256 for f in others)


def test_a_second_mirror_is_used_when_the_first_fails(server: FileServer, tmp_path: Path) -> None:
    manifest = json.loads((server.root / "manifest.json").read_text())
    manifest["mirrors"] = ["http://127.0.0.1:9", server.url]  # nothing listens on port 9
    path = tmp_path / "two-mirrors.json"
    path.write_text(json.dumps(manifest))
    summary = download(path, tmp_path / "dest", policy=RetryPolicy(attempts=2, backoff_s=0.01, timeout_s=2))
    assert not summary.failed


def test_slow_and_stalled_servers(server: FileServer, tmp_path: Path) -> None:
    server.faults.chunk_delay_s = 0.002
    assert not download(None, tmp_path / "slow", mirror=server.url, policy=FAST).failed
    server.faults.chunk_delay_s = 0.0
    server.faults.stall_s = 1.5
    summary = download(
        None, tmp_path / "stalled", mirror=server.url, policy=RetryPolicy(attempts=2, backoff_s=0, timeout_s=0.5)
    )
    assert summary.failed and all("Timeout" in o.message or "Read timed out" in o.message for o in summary.failed)


def test_a_full_disk_is_a_clear_error_and_leaves_nothing_that_looks_complete(
    server: FileServer, tmp_path: Path
) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    limit = 2_000_000  # RLIMIT_FSIZE: writes past 2 MB fail with EFBIG, as on a full disk
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n"
        "from marslgpr_data.cli import main\n"
        f"sys.exit(main(['download', '--mirror', {server.url!r}, '--dest', {str(dest)!r}]))\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 1
    errors = [line for line in run.stderr.splitlines() if line.startswith("error:")]
    assert any(bag in line and "cannot write" in line for line in errors), run.stderr
    assert not (dest / bag).exists()
    assert (dest / f"{bag}.part").stat().st_size <= limit


def test_not_enough_free_space_is_refused_before_anything_is_fetched(server: FileServer, tmp_path: Path) -> None:
    manifest = json.loads((server.root / "manifest.json").read_text())
    manifest["sequences"][0]["files"][0]["size"] = 10**18
    path = tmp_path / "huge.json"
    path.write_text(json.dumps(manifest))
    with pytest.raises(OutputError, match="GB free"):  # the system's shortage: exit 1, not 2
        download(path, tmp_path / "dest")
    assert not [r for r in server.log if r.path != "manifest.json"]


def test_a_lock_stops_two_runs_on_one_destination(server: FileServer, tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    (dest / ".marslgpr-download").mkdir(parents=True)
    with (dest / ".marslgpr-download" / "lock").open("a+") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        with pytest.raises(BusyError, match="another marslgpr-data download"):
            download(None, dest, mirror=server.url)


def test_dry_run_lists_and_fetches_nothing(
    server: FileServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["download", "--mirror", server.url, "--dest", str(tmp_path / "d"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "3 files" in out and "missing" in out
    assert [r.path for r in server.log] == ["manifest.json"]


def test_verify_only_finds_a_corrupt_file(
    server: FileServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    download(None, dest, mirror=server.url)
    data = bytearray((dest / bag).read_bytes())
    data[100] ^= 1
    (dest / bag).write_bytes(bytes(data))
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "--verify-only"]) == 1
    assert f"corrupt: {bag}" in capsys.readouterr().out


def test_archives_are_extracted_after_verification(tmp_path: Path) -> None:
    site = tmp_path / "site"
    (site / "A.1").mkdir(parents=True)
    archive = site / "A.1" / "A.1.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("A.1/gpr_meas.csv", "t,amp_1\n0.0,12\n")
        zf.writestr("A.1/imu_meas.csv", "t,ax\n0.0,0.1\n")
    write_manifest(build_manifest(site, None, "cmu-gpr"), site / "manifest.json")
    with FileServer(site) as srv:
        summary = download(None, tmp_path / "dest", mirror=srv.url)
    assert not summary.failed
    assert (tmp_path / "dest" / "A.1" / "A.1" / "gpr_meas.csv").read_text().startswith("t,amp_1")


@pytest.mark.parametrize(
    ("member", "message"),
    [("../evil.txt", "outside"), ("/etc/evil.txt", "outside")],
)
def test_a_zip_member_escaping_the_destination_is_refused(tmp_path: Path, member: str, message: str) -> None:
    from marslgpr_data.download.archives import extract_zip

    archive = tmp_path / "bad.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("fine.txt", "ok")
        zf.writestr(member, "evil")
    dest = tmp_path / "dest"
    dest.mkdir()
    with pytest.raises(DataError, match=message):
        extract_zip(archive, dest)
    assert not list(dest.iterdir()) and not (tmp_path / "evil.txt").exists()


def test_a_zip_link_is_refused(tmp_path: Path) -> None:
    from marslgpr_data.download.archives import extract_zip

    archive = tmp_path / "link.zip"
    info = zipfile.ZipInfo("link")
    info.external_attr = 0o120777 << 16
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr(info, "/etc/passwd")
    with pytest.raises(DataError, match="is a link"):
        extract_zip(archive, tmp_path)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda m: m["sequences"][0]["files"][0].update(path="../outside.bag"), "refusing file path"),
        (lambda m: m["sequences"][0]["files"][0].update(path="/abs/file.bag"), "refusing file path"),
        (lambda m: m["sequences"][0]["files"][0].update(sha256="xyz"), "sha256 must be"),
        (lambda m: m.update(format_version=7), "format_version must be 1"),
        (lambda m: m.pop("sequences"), "'sequences' must be a list"),
    ],
)
def test_bad_manifests_are_refused_with_one_line(
    published: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], edit, message: str
) -> None:  # type: ignore[no-untyped-def]
    manifest = json.loads((published / "manifest.json").read_text())
    edit(manifest)
    path = tmp_path / "m.json"
    path.write_text(json.dumps(manifest))
    with pytest.raises(ConfigError, match=message):
        load_manifest(path)
    assert main(["download", "--dataset", str(path), "--dest", str(tmp_path / "d")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"error: {path}")


def test_malformed_json_manifest(tmp_path: Path) -> None:
    path = tmp_path / "m.json"
    path.write_text("{not json")
    with pytest.raises(ConfigError, match="not a readable JSON manifest"):
        load_manifest(path)


def test_shipped_manifests_say_what_is_not_published(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    marslgpr = load_manifest("marslgpr")
    assert [s.name for s in marslgpr.select(split="test")] == [
        "01-12-17-01-44",
        "01-15-14-58-25",
        "01-15-15-42-09",
        "01-15-15-55-14",
    ]
    cmu = load_manifest("cmu-gpr")
    assert [s.name for s in cmu.select(split="test")] == ["A.1", "A.3", "A.7", "A.9"]
    assert [s.name for s in cmu.select(split="train")] == ["A.0", "A.2", "A.4", "A.5", "A.6", "A.8", "A.10"]
    assert main(["download", "--dataset", "marslgpr", "--dest", str(tmp_path), "--split", "test"]) == 1
    err = capsys.readouterr().err
    assert err.count("error:") == 4 and not err.startswith("\n")
    assert "its files are not listed in the marslgpr manifest" in err


def test_the_unpublished_message_says_the_data_is_not_listed_here(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A sequence whose files a manifest does not list (MarsLGPR's test sequences): the message
    says this manifest does not list them, what to give instead, and is the one docs/download.md quotes."""
    assert main(["download", "--dataset", "marslgpr", "--dest", str(tmp_path), "--sequences", "01-12-17-01-44"]) == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("error: 01-12-17-01-44: its files are not listed in the marslgpr manifest")
    assert "published yet" not in line and "--mirror URL" in line and "manifest file" in line
    docs = " ".join((Path(__file__).parents[1] / "docs" / "download.md").read_text().split())
    quoted = re.search(r"`error: SEQUENCE: (.*?)`", docs)
    assert quoted is not None
    assert quoted.group(1).replace("DATASET", "marslgpr") in line


def test_a_416_answer_restarts_the_file_cleanly(server: FileServer, tmp_path: Path) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    server.faults.drop_after[bag] = 400_000
    download(None, dest, mirror=server.url, policy=RetryPolicy(attempts=1))
    server.faults.refuse_range.add(bag)
    summary = download(None, dest, mirror=server.url, policy=FAST)
    assert not summary.failed
    assert [r.status for r in server.requests_for(bag)][-2:] == [416, 200]
    _all_verified(server, dest)


def test_a_garbled_part_record_restarts_instead_of_crashing(server: FileServer, tmp_path: Path) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    server.faults.drop_after[bag] = 400_000
    download(None, dest, mirror=server.url, policy=RetryPolicy(attempts=1))
    (dest / f"{bag}.part.json").write_text("[1, 2")
    assert not download(None, dest, mirror=server.url, policy=FAST).failed
    assert server.requests_for(bag)[-1].status == 200 and server.requests_for(bag)[-1].range is None
    _all_verified(server, dest)


def test_an_unwritable_destination_is_one_error_line(
    server: FileServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    assert main(["download", "--mirror", server.url, "--dest", str(blocker / "dest")]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and "cannot write" in err


def test_dry_run_writes_nothing(server: FileServer, tmp_path: Path) -> None:
    dest = tmp_path / "dest"
    download(None, dest, mirror=server.url)
    record = dest / ".marslgpr-download" / "verified.json"
    record.unlink()
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "--dry-run"]) == 0
    assert not record.exists()


def test_broken_and_updated_archives(tmp_path: Path) -> None:
    site = tmp_path / "site"
    (site / "A.1").mkdir(parents=True)
    archive = site / "A.1" / "A.1.zip"
    with zipfile.ZipFile(archive, "w") as zf:
        zf.writestr("A.1/version.txt", "1")
    write_manifest(build_manifest(site, None, "cmu-gpr"), site / "manifest.json")
    dest = tmp_path / "dest"
    with FileServer(site) as srv:
        assert not download(None, dest, mirror=srv.url).failed
        assert (dest / "A.1" / "A.1" / "version.txt").read_text() == "1"
        with zipfile.ZipFile(archive, "w") as zf:  # a new release of the archive
            zf.writestr("A.1/version.txt", "2")
        write_manifest(build_manifest(site, None, "cmu-gpr"), site / "manifest.json")
        assert not download(None, dest, mirror=srv.url).failed
        assert (dest / "A.1" / "A.1" / "version.txt").read_text() == "2"
        data = bytearray(archive.read_bytes())
        data[data.index(b"2")] = ord("3")  # breaks the member's CRC
        archive.write_bytes(bytes(data))
        write_manifest(build_manifest(site, None, "cmu-gpr"), site / "manifest.json")
        summary = download(None, dest, mirror=srv.url)
    (failure,) = summary.failed
    assert "cannot unpack" in failure.message


@pytest.mark.parametrize(
    ("paths", "message"),
    [
        (["."], "refusing file path"),
        ([".marslgpr-download/verified.json"], "refusing file path"),
        (["C:evil.bag"], "refusing file path"),
        (["a", "a/b"], "listed as a file and is also a directory"),
    ],
)
def test_more_refused_manifest_paths(tmp_path: Path, paths: list[str], message: str) -> None:
    from marslgpr_data.catalogue import parse_manifest

    files = [{"path": p, "size": 1, "sha256": "0" * 64, "kind": "bag"} for p in paths]
    raw = {"format_version": 1, "dataset": "x", "sequences": [{"name": "s", "files": files}]}
    with pytest.raises(ConfigError, match=message):
        parse_manifest(raw, "m.json")
    raw["sequences"][0]["files"] = [{"path": "ok.bag", "size": True, "sha256": "0" * 64, "kind": "bag"}]
    with pytest.raises(ConfigError, match="size must be a byte count"):
        parse_manifest(raw, "m.json")


def test_a_mirror_url_without_a_scheme_is_a_clear_failure(server: FileServer, tmp_path: Path) -> None:
    manifest = json.loads((server.root / "manifest.json").read_text())
    manifest["mirrors"] = ["127.0.0.1:1/nowhere"]
    path = tmp_path / "m.json"
    path.write_text(json.dumps(manifest))
    summary = download(path, tmp_path / "dest", policy=FAST)
    assert summary.failed and all("MissingSchema" in o.message or "InvalidSchema" in o.message for o in summary.failed)


def test_manifest_build_keeps_the_recorded_mirrors(server: FileServer) -> None:
    rebuilt = build_manifest(server.root, None)
    assert rebuilt.mirrors == (server.url,)


def test_statuses_are_enums_that_print_as_before(server: FileServer, tmp_path: Path) -> None:
    from marslgpr_data.download.outcomes import FileStatus
    from marslgpr_data.download.planning import plan
    from marslgpr_data.download.verification import DiskState, check_on_disk

    dest = tmp_path / "dest"
    the_plan = plan(None, dest, mirror=server.url)
    assert {check_on_disk(t, None) for t in the_plan.tasks} == {DiskState.MISSING}
    summary = download(None, dest, mirror=server.url, policy=FAST)
    assert {o.status for o in summary.outcomes} == {FileStatus.DOWNLOADED}
    assert all(type(o.status) is FileStatus and f"{o.status}" == "downloaded" for o in summary.outcomes)
    assert summary.count(FileStatus.DOWNLOADED) == summary.count("downloaded") == 3
    assert {check_on_disk(t, None) for t in the_plan.tasks} == {DiskState.OK} and str(DiskState.OK) == "ok"


def test_one_cancelled_exception_for_hashing_and_fetching(tmp_path: Path) -> None:
    import threading

    from marslgpr_data import checksums
    from marslgpr_data.download import archives, fetch
    from marslgpr_data.download.fetch import Transfers

    assert fetch.Cancelled is checksums.Cancelled and archives.Cancelled is checksums.Cancelled
    assert not hasattr(checksums, "HashCancelled")
    (tmp_path / "f").write_bytes(b"x" * 10)
    stop = threading.Event()
    stop.set()
    with pytest.raises(checksums.Cancelled):
        sha256(tmp_path / "f", stop)
    transfers = Transfers()
    transfers.cancel()
    with pytest.raises(checksums.Cancelled):
        transfers.check()


def test_library_errors_name_parameters_not_flags(server: FileServer, tmp_path: Path) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    cases = [
        ({"jobs": 0}, "jobs", "jobs must be at least 1, not 0"),
        ({"split": "val"}, "split", "split must be train or test, not 'val'"),
        ({"dest": blocker}, "dest", "dest must be a directory"),
    ]
    for kwargs, parameter, message in cases:
        args = {"dest": tmp_path / "dest", **kwargs}
        with pytest.raises(ParameterError, match=re.escape(message)) as caught:
            download(None, args.pop("dest"), mirror=server.url, **args)
        assert caught.value.parameter == parameter and "--" not in str(caught.value)


def test_quiet_download_prints_nothing_and_progress_shows_without_it(
    server: FileServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest = tmp_path / "dest"
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "--quiet"]) == 0
    out, err = capsys.readouterr()
    assert out == "" and err == ""
    _all_verified(server, dest)
    assert main(["download", "--mirror", server.url, "--dest", str(dest / "again")]) == 0
    out, err = capsys.readouterr()
    assert "all files" in err and "3 files: downloaded 3 (0 resumed)" in out
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "--verify-only", "-q"]) == 0
    assert capsys.readouterr() == ("", "")
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "--verify-only"]) == 0
    out, err = capsys.readouterr()
    assert "verifying" in err and "3 files: 3 ok" in out


def test_verbose_says_why_each_file_was_skipped_or_where_it_resumed(
    server: FileServer, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest, bag = tmp_path / "dest", _bag(server)
    server.faults.drop_after[bag] = 1_000_000
    download(None, dest, mirror=server.url, policy=RetryPolicy(attempts=1, backoff_s=0.0))
    have = (dest / f"{bag}.part").stat().st_size
    capsys.readouterr()
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "--verbose"]) == 0
    err = capsys.readouterr().err
    size = (server.root / bag).stat().st_size
    assert f"resumed {bag}: from byte {have} of {size}" in err
    assert main(["download", "--mirror", server.url, "--dest", str(dest), "-v"]) == 0
    err = capsys.readouterr().err
    for entry in load_manifest(server.root / "manifest.json").sequences[0].files:
        assert f"skipped {entry.path}: present and verified" in err
    assert main(["download", "--mirror", server.url, "--dest", str(dest)]) == 0
    assert "present and verified" not in capsys.readouterr().err  # only the summary on stdout says so


def test_manifest_build_shows_progress_and_counts_in_good_grammar(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    site = tmp_path / "site"
    (site / "seq").mkdir(parents=True)
    (site / "seq" / "a.bin").write_bytes(os.urandom(5000))
    assert main(["manifest", "build", str(site), "--base-url", "http://127.0.0.1:9"]) == 0
    out, err = capsys.readouterr()
    assert "hashing" in err
    assert "1 sequence, 1 file," in out
    assert main(["manifest", "build", str(site), "--quiet"]) == 0
    assert capsys.readouterr() == ("", "")
    assert main(["download", "--dataset", str(site / "manifest.json"), "--dest", str(tmp_path / "d"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "1 file," in out and "1 files" not in out


def test_plural() -> None:
    from marslgpr_data.cli.download import plural

    assert [plural(n, "file") for n in (0, 1, 2)] == ["0 files", "1 file", "2 files"]
