"""convert under faults: a full disk, Ctrl-C, kill -9, stale partial files, two runs at once.

Each fault is real: a file-size limit (RLIMIT_FSIZE) or a full tmpfs in a child process,
signals sent to real child processes, a lock held by another process.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from marslgpr_data.cli import main
from marslgpr_data.convert.run import LOCK_NAME
from marslgpr_data.h5.validate import validate_file
from marslgpr_data.synth import SynthConfig, synthesize

from .helpers import load_manifest

CLI = [sys.executable, "-c", "import sys; from marslgpr_data.cli import main; sys.exit(main(sys.argv[1:]))"]


@pytest.fixture(scope="module")
def raw(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three 60 s ROS1 sequences: long enough that a signal sent up to 0.7 s after the lock
    lands while one is converting, on a quiet machine too (all three take about 2 s)."""
    root = tmp_path_factory.mktemp("faults") / "raw"
    synthesize(root, sequences=3, sites=["wash"], config=SynthConfig(duration_s=60.0), seed=31)
    return root


def _names(root: Path) -> list[str]:
    return [e["name"] for e in load_manifest(root)["sequences"]]


def _leftovers(dest: Path) -> list[str]:
    """Hidden files other than the lock: unfinished outputs that must never remain."""
    if not dest.is_dir():
        return []
    return sorted(p.name for p in dest.iterdir() if p.name.startswith(".") and p.name != LOCK_NAME)


def _complete_outputs_are_valid(dest: Path) -> list[Path]:
    outputs = sorted(dest.glob("*.h5"))
    for path in outputs:
        assert validate_file(path, check_sources=False) == [], path
    assert sorted(dest.glob("*.sha256")) == [p.with_name(p.name + ".sha256") for p in outputs]
    return outputs


def _group(pgid: int) -> list[int]:
    """Live processes of a process group (zombies excluded)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            found.append(int(entry))
    return found


def _wait_for(condition, timeout: float = 60.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.02)


def _start(args: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CLI, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True
    )


# --- a destination that cannot take the bytes -----------------------------------------------


def _convert_under_limit(raw: Path, dest: Path, limit: int) -> subprocess.CompletedProcess[str]:
    code = (
        "import resource, sys\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))\n"
        "from marslgpr_data.cli import main\n"
        f"sys.exit(main(['convert', {str(raw)!r}, {str(dest)!r}]))\n"
    )
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def test_a_file_size_limit_is_one_error_per_sequence_and_leaves_nothing(raw: Path, tmp_path: Path) -> None:
    """Used to segfault (exit 139) after dozens of h5py tracebacks, leaving a .partial behind."""
    dest = tmp_path / "h5"
    run = _convert_under_limit(raw, dest, 300_000)
    assert run.returncode == 1, run.stderr[-2000:]
    assert "Traceback" not in run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 3, run.stderr  # every sequence was still tried
    for name, line in zip(_names(raw), errors, strict=True):
        assert line.startswith(f"error: {name}: cannot write {dest / name}.h5 (File too large)"), line
        assert "free space" in line
    assert not list(dest.glob("*.h5")) and _leftovers(dest) == []


def _can_mount_tmpfs() -> bool:
    if shutil.which("unshare") is None:
        return False
    probe = subprocess.run(
        ["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"], capture_output=True, timeout=30
    )
    return probe.returncode == 0


@pytest.mark.skipif(not _can_mount_tmpfs(), reason="needs unshare and tmpfs mounts (root)")
def test_a_full_disk_is_one_error_per_sequence_and_leaves_nothing(raw: Path, tmp_path: Path) -> None:
    dest = tmp_path / "small-disk"
    dest.mkdir()
    script = (
        f"mount -t tmpfs -o size=400k tmpfs {dest} && "
        f"{sys.executable} -c 'import sys; from marslgpr_data.cli import main; "
        f'sys.exit(main(["convert", "{raw}", "{dest}"]))\'; code=$?; '
        f"ls -A {dest} > {tmp_path / 'left.txt'}; exit $code"
    )
    run = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True, timeout=300)
    assert run.returncode == 1, run.stderr[-2000:]
    assert "Traceback" not in run.stderr
    errors = [line for line in run.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 3 and all("No space left on device" in line for line in errors), errors
    left = (tmp_path / "left.txt").read_text().split()
    assert left == [LOCK_NAME], left  # nothing of any sequence, not even a partial file


# --- what a killed run leaves, and two runs at once ----------------------------------------------


def _dead_pid() -> int:
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid


def test_a_stale_partial_file_is_removed_by_the_next_run(raw: Path, tmp_path: Path) -> None:
    dest = tmp_path / "h5"
    dest.mkdir()
    name = _names(raw)[0]
    stale = dest / f".{name}.h5.{_dead_pid()}.partial"
    stale.write_bytes(b"half a file from a run that was killed")
    live = dest / f".other.h5.{os.getpid()}.partial"  # its writer is alive: not ours to remove
    live.write_bytes(b"")
    assert main(["convert", str(raw), str(dest), "--sequences", name]) == 0
    assert not stale.exists() and live.exists()


def test_a_second_run_into_the_same_destination_is_refused(
    raw: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    dest = tmp_path / "h5"
    dest.mkdir()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, sys, time\n"
            f"f = open({str(dest / LOCK_NAME)!r}, 'a+'); fcntl.flock(f, fcntl.LOCK_EX)\n"
            "f.write('4242'); f.flush(); print('held', flush=True); time.sleep(60)\n",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        code = main(["convert", str(raw), str(dest)])
    finally:
        holder.kill()
        holder.wait()
    err = capsys.readouterr().err
    assert code == 1, err
    assert f"error: {dest}: another marslgpr-data convert (pid 4242) is writing here" in err
    assert not list(dest.glob("*.h5"))
    with (dest / LOCK_NAME).open("a+") as f:  # released with its holder
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)


# --- Ctrl-C and kill -9 -------------------------------------------------------------------------


@pytest.mark.parametrize("delay_s", [0.0, 0.3, 0.7])
def test_ctrl_c_stops_a_conversion_promptly_and_cleanly(raw: Path, tmp_path: Path, delay_s: float) -> None:
    dest = tmp_path / "h5"
    child = _start(["convert", str(raw), str(dest)])
    _wait_for(lambda: (dest / LOCK_NAME).exists())  # planning is done, conversion under way
    time.sleep(delay_s)
    child.send_signal(signal.SIGINT)
    sent = time.monotonic()
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err[-2000:]
    assert time.monotonic() - sent < 3.0, "Ctrl-C must stop within a second or two"
    assert err.rstrip().endswith("interrupted") and "Traceback" not in err, err[-2000:]
    assert _leftovers(dest) == []
    assert len(_complete_outputs_are_valid(dest)) < 3


def test_ctrl_c_stops_parallel_workers_without_tracebacks(raw: Path, tmp_path: Path) -> None:
    """Used to go on converting the queued sequences and print SpawnProcess tracebacks."""
    dest = tmp_path / "h5"
    child = _start(["convert", str(raw), str(dest), "--workers", "2"])
    _wait_for(lambda: len(_group(child.pid)) >= 3)  # the parent and its worker processes
    time.sleep(0.5)
    os.killpg(child.pid, signal.SIGINT)  # a terminal's Ctrl-C reaches the whole process group
    sent = time.monotonic()
    _, err = child.communicate(timeout=60)
    assert child.returncode == 130, err[-2000:]
    assert time.monotonic() - sent < 3.0
    assert "Traceback" not in err and err.rstrip().endswith("interrupted"), err[-2000:]
    _wait_for(lambda: not _group(child.pid), timeout=3.0)
    assert _leftovers(dest) == []
    assert len(_complete_outputs_are_valid(dest)) < 3


def _listing(dest: Path) -> list[tuple[str, int]]:
    return sorted((p.name, p.stat().st_size) for p in dest.iterdir())


def test_kill_9_of_the_parent_leaves_no_orphan_workers(raw: Path, tmp_path: Path) -> None:
    """Used to leave the workers converting (and writing) the sequences they had started."""
    dest = tmp_path / "h5"
    child = _start(["convert", str(raw), str(dest), "--workers", "2", "--overwrite"])
    _wait_for(lambda: bool(_leftovers(dest)), timeout=120)  # a worker is writing its output
    child.kill()
    child.communicate(timeout=30)
    killed = time.monotonic()
    before = _listing(dest)
    _wait_for(lambda: not _group(child.pid), timeout=2.0)  # workers and helpers die with it
    assert time.monotonic() - killed < 2.0
    time.sleep(2.0)
    assert _listing(dest) == before, "nothing may go on writing"
    # The next run removes what the killed one left half-written, and converts everything.
    assert main(["convert", str(raw), str(dest)]) == 0
    assert _leftovers(dest) == [] and len(_complete_outputs_are_valid(dest)) == 3


def test_a_second_ctrl_c_exits_at_once(tmp_path: Path) -> None:
    """The first Ctrl-C starts a cleanup; a second one does not wait for it."""
    code = (
        "import time\n"
        "from marslgpr_data import interrupt\n"
        "with interrupt.handling_sigint():\n"
        "    try:\n"
        "        print('ready', flush=True); time.sleep(30)\n"
        "    except KeyboardInterrupt:\n"
        "        print('cleaning up', flush=True); time.sleep(30)  # a slow cleanup\n"
    )
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert child.stdout is not None and child.stdout.readline().strip() == "ready"
    child.send_signal(signal.SIGINT)
    assert child.stdout.readline().strip() == "cleaning up"
    child.send_signal(signal.SIGINT)
    sent = time.monotonic()
    child.wait(timeout=10)
    assert child.returncode == 130 and time.monotonic() - sent < 2.0


def test_a_ctrl_c_swallowed_by_a_library_is_raised_again_at_the_next_checkpoint() -> None:
    """Python ignores an exception raised inside ``__del__``; h5py and rosbags clean up there."""
    code = (
        "import os, signal, sys\n"
        "from marslgpr_data import interrupt\n"
        "class Cleanup:\n"
        "    def __del__(self):\n"
        "        os.kill(os.getpid(), signal.SIGINT)  # lands while __del__ runs: Python drops it\n"
        "        for _ in range(10**6): pass\n"
        "with interrupt.handling_sigint():\n"
        "    Cleanup()\n"
        "    try:\n"
        "        interrupt.checkpoint()\n"
        "    except KeyboardInterrupt:\n"
        "        sys.exit(7)\n"
        "sys.exit(0)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert run.returncode == 7, run.stderr
    # Python reports what it ignored ("Exception ignored in ... Traceback"); the interrupt is not
    # lost, so the report would only be noise in front of the one `interrupted` line.
    assert "Traceback" not in run.stderr and "Exception ignored" not in run.stderr, run.stderr


def test_other_exceptions_ignored_in_a_finalizer_are_still_reported() -> None:
    code = (
        "from marslgpr_data import interrupt\n"
        "class Broken:\n"
        "    def __del__(self):\n"
        "        raise RuntimeError('a real bug in a finalizer')\n"
        "with interrupt.handling_sigint():\n"
        "    Broken()\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert "a real bug in a finalizer" in run.stderr


def test_a_ctrl_c_inside_a_deferred_block_takes_effect_when_it_ends() -> None:
    """The rename of a new file and its .sha256 are never cut apart by a Ctrl-C."""
    code = (
        "import os, signal, sys\n"
        "from marslgpr_data import interrupt\n"
        "steps = []\n"
        "with interrupt.handling_sigint():\n"
        "    try:\n"
        "        with interrupt.deferred():\n"
        "            os.kill(os.getpid(), signal.SIGINT)\n"
        "            steps.append('renamed'); steps.append('sha256 written')\n"
        "    except KeyboardInterrupt:\n"
        "        sys.exit(7 if steps == ['renamed', 'sha256 written'] else 8)\n"
        "sys.exit(0)\n"
    )
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    assert run.returncode == 7, run.stderr
