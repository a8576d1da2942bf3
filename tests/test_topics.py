"""Topic roles come from the shipped config, and the wheel ships it."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from marslgpr_data.errors import ConfigError
from marslgpr_data.topics import default_topics_path, load_topics, parse_topics

REPO = Path(__file__).resolve().parents[1]


def test_default_topics_are_the_marslgpr_layout() -> None:
    topics = load_topics()
    assert topics.role("gpr").topic == "/gpr/traces"
    assert topics.role("gpr").msgtype == "husky_gpr/msg/GPRTrace"
    assert topics.role("imu").topic == "/zed2i/zed_node/imu/data"
    assert topics.wheels is not None and topics.wheels.left == ("front_left_wheel", "rear_left_wheel")
    assert topics.wheels.right == ("front_right_wheel", "rear_right_wheel")
    assert (topics.gpr.samples, topics.gpr.sample_interval_ns, topics.gpr.trigger_period_s) == (200, 0.1, 0.2)
    assert (topics.gpr.stack, topics.gpr.bound_mv, topics.gpr.interleaved) == (3, 50.0, True)
    assert topics.reference_path("01-12-17-01-44") == "01-12-17-01-44_poses.txt"


def test_the_cmu_gpr_description_scales_counts_and_leaves_the_rest_to_the_data() -> None:
    cmu = load_topics(default_topics_path("cmu-gpr"))
    assert cmu.log_format == "cmu-gpr" and cmu.name == "cmu-gpr"
    assert cmu.gpr.units == "counts" and cmu.gpr.scale == pytest.approx(50 / 32767)
    assert cmu.gpr.samples is None and cmu.gpr.trigger_period_s is None and cmu.gpr.stack == 1
    assert cmu.wheels is not None and cmu.wheels.units == "metres" and cmu.reference_file is None


def test_a_description_reads_back_from_what_it_records() -> None:
    for path in (None, default_topics_path("cmu-gpr")):
        topics = load_topics(path)
        assert parse_topics(topics.to_dict(), topics.source) == topics


def test_a_version_1_file_still_reads_with_the_noggin_implied(tmp_path: Path) -> None:
    v1 = tmp_path / "v1.toml"
    v1.write_text(V1_FILE)
    topics = load_topics(v1)
    assert topics.wheels is not None and topics.wheels.left == ("fl", "rl") and topics.wheels.right == ("fr", "rr")
    assert topics.wheels.units == "ticks"
    assert (topics.gpr.samples, topics.gpr.trigger_period_s, topics.gpr.stack) == (200, 0.2, 3)
    assert topics.role("gpr").topic == "/radar"


V1_FILE = """format_version = 1
[roles.gpr]
topic = "/radar"
msgtype = "husky_gpr/msg/GPRTrace"
[roles.imu]
topic = "/imu"
msgtype = "sensor_msgs/msg/Imu"
[roles.wheels]
topic = "/joints"
msgtype = "sensor_msgs/msg/JointState"
units = "ticks"
joints = { front_left = "fl", rear_left = "rl", front_right = "fr", rear_right = "rr" }
[roles.odom]
topic = "/odom"
msgtype = "nav_msgs/msg/Odometry"
"""

GPR = """format_version = 2
[roles.gpr]
topic = "/scan"
msgtype = "other_gpr/msg/Scan"
sample_interval_ns = 0.1
"""

CMU = """format_version = 2
log_format = "cmu-gpr"
[roles.gpr]
sample_interval_ns = 0.2
"""


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("this is = not toml [", "not a readable TOML"),
        ("format_version = 3\n[roles]\n", "format_version must be 2 (or 1), got 3"),
        ("format_version = 2\n", "needs a [roles.gpr] table"),
        ("format_version = 2\nname = 'x'\ncolour = 'red'\n[roles.gpr]\n", "unknown key(s) colour"),
        (GPR.replace("[roles.gpr]", "[roles.radar]"), "unknown role 'radar'"),
        (GPR + "samples = 201\nrate_hz = 20\n", "[roles.gpr]: unknown key(s) rate_hz"),
        (GPR + "samples = 200.5\n", "[roles.gpr]: samples must be a whole number, not 200.5"),
        (GPR + "samples = -3\n", "[roles.gpr]: samples must be a positive, finite number, not -3"),
        (GPR + "trigger_period_s = inf\n", "trigger_period_s must be a positive, finite number, not inf"),
        (GPR + "scale = 'fifty'\n", 'scale must be a number or a ratio like "50 / 32767"'),
        (GPR + "scale = '50 / 0'\n", "scale '50 / 0' divides by zero"),
        (GPR + "scale = '1e400 / 1'\n", "scale must be a positive, finite number"),
        (GPR + "units = 'counts'\n", "counts need a scale to mV"),
        (GPR + "full_scale = 32767\n", 'full_scale is a number of counts: give it with units = "counts"'),
        (GPR + "units = 'volts'\n", "units must be one of mV, counts, not 'volts'"),
        (GPR + "interleaved = 'yes'\n", "interleaved must be a bool, not 'yes'"),
        (GPR + "interleaved = true\nsamples = 200\n", "interleaved traces need samples and trigger_period_s"),
        (GPR + "stack = 300\n", "stack must be at most 255"),
        (GPR.replace("sample_interval_ns = 0.1\n", ""), "needs sample_interval_ns"),
        (GPR.replace('msgtype = "other_gpr/msg/Scan"', 'msgtype = "Scan"'), "needs a msgtype like 'pkg/msg/Type'"),
        (GPR.replace('topic = "/scan"\n', ""), "[roles.gpr]: needs a topic"),
        (GPR + '[roles.wheels]\ntopic = "/j"\nmsgtype = "a/msg/B"\n', 'units = "radians" needs the joints of each'),
        (
            GPR + '[roles.wheels]\ntopic = "/j"\nmsgtype = "a/msg/B"\nleft = ["l"]\nright = "r"\n',
            "right must be a list of names like [\"left_wheel\"], not 'r'",
        ),
        (
            GPR + '[roles.wheels]\ntopic = "/j"\nmsgtype = "a/msg/B"\nleft = ["a"]\nright = ["a"]\n',
            "joint(s) a on both sides",
        ),
        (
            GPR + '[roles.wheels]\ntopic = "/d"\nmsgtype = "a/msg/B"\nunits = "metres"\nleft = ["a"]\n',
            'a distance (units = "metres") has no joints',
        ),
        (GPR + "[reference]\nfile = 'poses.txt'\n", "file must look like '...{sequence}...'"),
        (GPR + "[reference]\npath = 'x'\n", "[reference]: unknown key(s) path"),
        ("format_version = 2\nlog_format = 'cmu-gpr'\n[roles.gpr]\ntopic = '/x'\n", "has files, not topics"),
        ("format_version = 2\nlog_format = 'csv'\n[roles.gpr]\n", "log_format must be one of ros, cmu-gpr"),
        (CMU + "[roles.odom]\n", "a CMU-GPR log has no odom stream: remove [roles.odom]"),
        (CMU + "[roles.wheels]\nunits = 'radians'\nleft = ['l']\nright = ['r']\n", 'units must be "metres"'),
        (
            CMU.replace("[roles.gpr]", "[roles.gpr]\ninterleaved = true\nsamples = 9\ntrigger_period_s = 1.0"),
            "interleaved must be false",
        ),
        (CMU + "[reference]\nfile = '{sequence}.txt'\n", "reference is its total-station file"),
    ],
)
def test_every_misconfiguration_is_one_line_naming_the_file_and_key(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "topics.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_topics(path)
    said = str(info.value)
    assert said.startswith(str(path)) and message in said and "\n" not in said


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
    assert "marslgpr_data/manifests/topics/cmu-gpr.toml" in names
    assert "marslgpr_data/manifests/marslgpr.json" in names and "marslgpr_data/manifests/cmu-gpr.json" in names
    assert "marslgpr_data/synth/radar.py" in names
