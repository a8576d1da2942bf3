"""A format change never forces a re-conversion: version-1 files read, and ``upgrade`` rewrites them.

``tests/data/format-v1/`` holds a real version-1 file, written by marslgpr-data 0.1.0 from a
12 s synthetic sequence (its bags are gone, as a user's would be).
"""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from marslgpr_data.cli import main
from marslgpr_data.convert import ConvertParams
from marslgpr_data.h5 import open_sequence
from marslgpr_data.h5.schema import FORMAT_VERSION
from marslgpr_data.h5.upgrade import UpgradeStatus, upgrade
from marslgpr_data.h5.validate import sidecar, validate_file
from marslgpr_data.topics import load_topics

FIXTURE = Path(__file__).parent / "data" / "format-v1"
NAME = "01-11-11-22-00"


@pytest.fixture
def old(tmp_path: Path) -> Path:
    shutil.copytree(FIXTURE, tmp_path / "h5")
    return tmp_path / "h5" / f"{NAME}.h5"


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with open_sequence(path) as f:
        return {name: f.read(name) for name in f.datasets()}


def test_a_version_1_file_reads_in_todays_terms(old: Path) -> None:
    with open_sequence(old) as f:
        assert f.format_version == 1
        made = f.provenance
        assert f.sensor.samples == 200 and f.sensor.sample_interval_ns == 0.1 and f.sensor.stack == 3
        assert f.streams == ("gpr", "imu", "wheels", "odom", "reference") and made.heading_source == "reference"
        assert "gpr_samples" not in made.parameters["platform"] and f.platform.wheel_radius == 0.165
    assert validate_file(old, check_sources=False) == []


def test_what_it_records_is_what_a_conversion_with_the_defaults_records_today(old: Path) -> None:
    """So an upgraded file whose bags are still there is not converted again for nothing."""
    with open_sequence(old) as f:
        made = f.provenance
    assert made.topics == load_topics().to_dict()
    assert made.parameters == ConvertParams().to_dict()


def test_upgrade_rewrites_it_in_place_with_the_same_data(old: Path) -> None:
    before = _arrays(old)
    (result,) = upgrade([old])
    assert result.status is UpgradeStatus.UPGRADED and result.version == 1
    with h5py.File(old) as raw:
        assert raw.attrs["format_version"] == FORMAT_VERSION
        assert raw["gpr/traces"].attrs["samples_per_trace"] == 200
    after = _arrays(old)
    assert after.keys() == before.keys()
    for name, data in before.items():
        np.testing.assert_array_equal(after[name], data, err_msg=name)
    assert validate_file(old, check_sources=False) == []  # its new .sha256 included
    with open_sequence(old) as f:
        assert f.format_version == FORMAT_VERSION
        assert len(f.provenance.history) == 1 and "upgraded from format version 1" in f.provenance.history[0]
    assert [r.status for r in upgrade([old])] == [UpgradeStatus.CURRENT]
    assert sorted(p.name for p in old.parent.iterdir() if not p.name.startswith(".")) == [old.name, sidecar(old).name]


def test_a_dry_run_changes_nothing(old: Path) -> None:
    data = old.read_bytes()
    (result,) = upgrade([old], dry_run=True)
    assert result.status is UpgradeStatus.UPGRADED and old.read_bytes() == data


def test_a_file_that_is_not_intact_is_refused_and_left_alone(old: Path) -> None:
    sidecar(old).write_text("0" * 64 + f"  {old.name}\n")
    data = old.read_bytes()
    (result,) = upgrade([old])
    assert result.status is UpgradeStatus.REFUSED and "sha256 differs" in result.reason
    assert old.read_bytes() == data


def test_the_command_says_what_it_did_and_exits_1_on_a_refusal(old: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["upgrade", str(old.parent)]) == 0
    said = capsys.readouterr()
    assert "upgraded from format version 1" in said.out and "1 file: 1 upgraded" in said.out
    shutil.copy(FIXTURE / f"{NAME}.h5", old.parent / "copy.h5")
    sidecar(old.parent / "copy.h5").write_text("0" * 64 + "  copy.h5\n")  # a .sha256 that does not match
    assert main(["upgrade", str(old.parent)]) == 1
    said = capsys.readouterr()
    assert "copy.h5: not upgraded" in said.err and "1 already current, 1 refused" in said.out
    assert main(["upgrade", str(old.parent / "nope")]) == 2


def test_roles_and_keys_version_1_ignored_are_ignored_still(old: Path) -> None:
    """0.1.0 accepted any role and any key on one, and recorded them: such a file still reads."""
    with h5py.File(old, "r+") as f:
        topics = json.loads(f.attrs["topics"])
        topics["roles"]["gps"] = {"topic": "/fix", "msgtype": "sensor_msgs/msg/NavSatFix", "optional": False}
        topics["roles"]["gpr"]["frame_id"] = "gpr_link"
        f.attrs["topics"] = json.dumps(topics)
    with open_sequence(old) as f:
        assert "gps" not in f.provenance.topics["roles"] and f.sensor.samples == 200


def test_a_file_whose_upgrade_was_killed_before_its_sha256_upgrades(old: Path) -> None:
    """The writer removes the old .sha256 before the rename: a kill there leaves a whole file without one."""
    sidecar(old).unlink()
    (result,) = upgrade([old])
    assert result.status is UpgradeStatus.UPGRADED and "had no" in result.reason
    assert validate_file(old, check_sources=False) == []


def test_an_upgrade_whose_sha256_cannot_be_written_keeps_the_new_file(
    old: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """An upgraded file may be the only copy: a full disk at its .sha256 never deletes it."""
    from marslgpr_data.errors import OutputError
    from marslgpr_data.h5 import writer

    def full(path: Path, digest: str) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(writer, "write_checksum", full)
    with pytest.raises(OutputError, match=r"is written and checked, but its \.sha256 could not be"):
        upgrade([old])
    assert not sidecar(old).exists()
    with open_sequence(old) as f:
        assert f.format_version == FORMAT_VERSION
    monkeypatch.undo()
    assert validate_file(old, check_sources=False, with_sidecar=False) == []
    assert [r.status for r in upgrade([old])] == [UpgradeStatus.CURRENT]
