"""Topic roles come from the shipped config, and the wheel ships it."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from marslgpr_data.errors import ConfigError
from marslgpr_data.topics import load_topics

REPO = Path(__file__).resolve().parents[1]


def test_default_topics_are_the_marslgpr_layout() -> None:
    topics = load_topics()
    assert topics.role("gpr").topic == "/gpr/traces"
    assert topics.role("gpr").msgtype == "husky_gpr/msg/GPRTrace"
    assert topics.role("imu").topic == "/zed2i/zed_node/imu/data"
    assert set(topics.wheel_joints()) == {"front_left", "rear_left", "front_right", "rear_right"}
    assert topics.reference_path("01-12-17-01-44") == "01-12-17-01-44_poses.txt"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("this is = not toml [", "not a readable TOML"),
        ("format_version = 1\n", "no [roles] table"),
        ("format_version = 2\n[roles]\n", "format_version must be 1"),
        (
            'format_version = 1\n[roles.gpr]\ntopic = "/g"\nmsgtype = "a/msg/B"\n',
            "missing role(s) imu, wheels, odom",
        ),
    ],
)
def test_bad_topic_files_name_the_file(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "topics.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=r"topics\.toml") as info:
        load_topics(path)
    assert message in str(info.value)


def test_missing_topic_file(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_topics(tmp_path / "nope.toml")


def test_wheel_ships_the_manifests(tmp_path: Path) -> None:
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(tmp_path),
            str(REPO),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = tmp_path.glob("marslgpr_data-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "marslgpr_data/manifests/topics/marslgpr.toml" in names
    assert "marslgpr_data/manifests/marslgpr.json" in names and "marslgpr_data/manifests/cmu-gpr.json" in names
    assert "marslgpr_data/synth/radar.py" in names
