"""A rig that is not MarsLGPR's converts with only a user's topics file.

The bag: another GPR driver (``radar_driver/Scan``: a header and ``int16[] data``, counts of a
+-50 mV range), 201 samples a trace, 20 Hz, one trace a message, its own topic names, a
two-wheeled robot whose encoders count ticks, an IMU, no wheel odometry, and its reference as
an Odometry topic. Every misconfiguration of that topics file fails with one line naming it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbags.typesys import get_types_from_msg

from marslgpr_data.bags import BagFormat, BagWriter, serialize
from marslgpr_data.bags.types import typestore
from marslgpr_data.convert import ConvertParams, ConvertStatus, convert
from marslgpr_data.h5 import open_sequence
from marslgpr_data.platform import Platform
from marslgpr_data.synth.messages import MessageBuilder

SCAN = "radar_driver/msg/Scan"
SAMPLES, RATE_HZ, SECONDS = 201, 20.0, 12.0
SCALE = 50 / 32767
TICKS_PER_METRE = 1000.0
NAME = "run-7"

TOPICS = f"""format_version = 2
name = "rover-two"

[roles.gpr]
topic = "/radar/scan"
msgtype = "{SCAN}"
field = "data"
samples = {SAMPLES}
sample_interval_ns = 0.05
trigger_period_s = {1 / RATE_HZ}
units = "counts"
scale = "50 / 32767"
bound_mv = 50.0
full_scale = 32767
stack = 1
interleaved = false

[roles.imu]
topic = "/imu"
msgtype = "sensor_msgs/msg/Imu"

[roles.wheels]
topic = "/wheels"
msgtype = "sensor_msgs/msg/JointState"
units = "ticks"
left = ["left_wheel"]
right = ["right_wheel"]

[reference]
topic = "/ground_truth"
"""


def _write_bag(path: Path, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """A straight drive at 0.3 m/s along x; returns the counts written."""
    store = typestore(1)
    if SCAN not in store.types:
        store.register(get_types_from_msg("std_msgs/Header header\nint16[] data\n", SCAN))
    build = MessageBuilder(1)
    start_ns = 1_700_000_000 * 10**9
    gpr_t = np.arange(0.0, SECONDS, 1 / RATE_HZ)
    counts = rng.integers(-20000, 20000, (gpr_t.size, SAMPLES)).astype(np.int16)
    counts[5, 17] = 32767  # clipped at full scale: dropped
    fast_t = np.arange(0.0, SECONDS, 0.02)
    records: list[tuple[int, str, str, object]] = []
    for i, t in enumerate(gpr_t):
        ns = start_ns + int(t * 1e9)
        msg = store.types[SCAN](header=build.header(ns, i, "radar"), data=counts[i])
        records.append((ns, "/radar/scan", SCAN, msg))
    for i, t in enumerate(fast_t):
        ns = start_ns + int(t * 1e9)
        x = 0.3 * t
        quat, zero = np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3)
        records.append((ns, "/imu", "sensor_msgs/msg/Imu", build.imu(ns, i, "imu", quat, zero, zero)))
        ticks = np.array([x, x]) * TICKS_PER_METRE
        joints = build.joint_state(ns, i, ["right_wheel", "caster", "left_wheel"], np.r_[ticks[1], 0.0, ticks[0]], zero)
        records.append((ns, "/wheels", "sensor_msgs/msg/JointState", joints))
        truth = build.odometry(ns, i, x, 0.0, 0.0, 0.3, 0.0)
        records.append((ns, "/ground_truth", "nav_msgs/msg/Odometry", truth))
        odometer = store.types["std_msgs/msg/Float64"](data=-x)  # headerless: stamped by the bag; mounted backwards
        records.append((ns, "/odometer", "std_msgs/msg/Float64", odometer))
    records.sort(key=lambda r: r[0])
    path.parent.mkdir(parents=True, exist_ok=True)
    with BagWriter(path, BagFormat.ROS1) as writer:
        for topic, msgtype in {(r[1], r[2]) for r in records}:
            writer.add_topic(topic, msgtype)
        for ns, topic, msgtype, msg in records:
            writer.write(topic, ns, serialize(msg, msgtype, 1))
    return {"counts": counts, "stamps": start_ns / 1e9 + gpr_t}


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict[str, np.ndarray]]:
    root = tmp_path_factory.mktemp("rig")
    written = _write_bag(root / "raw" / NAME / f"{NAME}.bag", np.random.default_rng(7))
    topics = root / "rover-two.toml"
    topics.write_text(TOPICS)
    return root, topics, written


PLATFORM = Platform(wheel_radius=0.1, wheel_separation=0.4, ticks_per_metre=TICKS_PER_METRE)


def test_it_converts_with_its_traces_in_mv(rig: tuple[Path, Path, dict[str, np.ndarray]], tmp_path: Path) -> None:
    root, topics, written = rig
    (result,) = convert(root / "raw", tmp_path, topics=topics, params=ConvertParams(platform=PLATFORM))
    assert result.status is ConvertStatus.CONVERTED, result.message
    with open_sequence(tmp_path / f"{NAME}.h5") as f:
        traces, raw = f.read("gpr/traces"), f.read("gpr/raw/traces")
        assert traces.shape == (written["counts"].shape[0] - 1, SAMPLES)  # the clipped trace dropped
        np.testing.assert_allclose(raw, written["counts"] * SCALE, rtol=1e-6)
        assert f.read("gpr/raw/reason")[5] == 1 and f.read("gpr/raw/reason").sum() == 1
        np.testing.assert_allclose(f.read("gpr/raw/stamps"), written["stamps"], atol=1e-6)
        assert f.streams == ("gpr", "imu", "wheels", "reference") and not f.has("odom/stamps")
        assert f.sensor.samples == SAMPLES and f.sensor.trigger_period_s == pytest.approx(0.05)
        assert f.read("wheels/position").shape[1] == 2  # left then right, the caster ignored
        distance = f.read("aligned/wheel_distance")
        along = f.read("aligned/position")[:, 0]
        np.testing.assert_allclose(distance - distance[0], along - along[0], atol=2e-3)
        assert f.provenance.heading_source == "reference"
        with pytest.raises(Exception, match="holds no odom stream"):
            f.read("odom/stamps")


def test_it_loads_into_windows_of_its_own_trace_length(
    rig: tuple[Path, Path, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    from marslgpr_data import SequenceDataset

    root, topics, _ = rig
    convert(root / "raw", tmp_path, topics=topics, params=ConvertParams(platform=PLATFORM))
    ds = SequenceDataset(tmp_path, window=10)
    assert ds.samples == SAMPLES and tuple(ds[0]["bscan"].shape) == (10, SAMPLES)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            ('msgtype = "radar_driver/msg/Scan"', 'msgtype = "husky_gpr/msg/GPRTrace"'),
            "is declared as husky_gpr/msg/GPRTrace",
        ),
        (('field = "data"', 'field = "trace"'), "a GPR message has no field 'trace' (it has data)"),
        (("samples = 201", "samples = 200"), "of 201 values, where the description says samples = 200"),
        (
            ('units = "counts"\nscale = "50 / 32767"\nbound_mv = 50.0\nfull_scale = 32767', 'units = "mV"'),
            "beyond +-50 mV",
        ),
        (('right = ["right_wheel"]', 'right = ["right_whel"]'), "wheel joints ['right_whel'] not in a joint_states"),
        (('topic = "/radar/scan"', 'topic = "/gpr/traces"'), "no topic /gpr/traces for role 'gpr'; the bag has"),
        (('topic = "/ground_truth"', 'topic = "/gt"'), "no reference pose topic /gt"),
        (
            (
                'topic = "/wheels"\nmsgtype = "sensor_msgs/msg/JointState"',
                'topic = "/imu"\nmsgtype = "sensor_msgs/msg/Imu"',
            ),
            "a wheels message (sensor_msgs/msg/Imu) cannot be read as wheels data",
        ),
        (('field = "data"', 'field = "header"'), "field 'header' of a GPR message is not an array of numbers"),
    ],
)
def test_each_misconfiguration_fails_in_one_line(
    rig: tuple[Path, Path, dict[str, np.ndarray]], tmp_path: Path, change: tuple[str, str], message: str
) -> None:
    root, _, _ = rig
    assert change[0] in TOPICS
    topics = tmp_path / "bad.toml"
    topics.write_text(TOPICS.replace(*change))
    (result,) = convert(root / "raw", tmp_path / "h5", topics=topics, params=ConvertParams(platform=PLATFORM))
    assert result.status is ConvertStatus.FAILED
    assert message in result.message and "\n" not in result.message, result.message
    assert not list((tmp_path / "h5").glob("*.h5"))


def test_a_role_the_bag_lacks_is_a_warning_and_the_file_holds_the_rest(
    rig: tuple[Path, Path, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    root, _, _ = rig
    topics = tmp_path / "with-odom.toml"
    odom = '[roles.odom]\ntopic = "/odom"\nmsgtype = "nav_msgs/msg/Odometry"\n\n[reference]'
    topics.write_text(TOPICS.replace("[reference]", odom))
    (result,) = convert(root / "raw", tmp_path / "h5", topics=topics, params=ConvertParams(platform=PLATFORM))
    assert result.status is ConvertStatus.CONVERTED
    assert any("no topic /odom for role 'odom'" in w for w in result.warnings)
    with open_sequence(tmp_path / "h5" / f"{NAME}.h5") as f:
        assert "odom" not in f.streams and any("/odom" in w for w in f.provenance.warnings)


def test_a_signed_distance_topic_is_a_wheel_encoder_too(
    rig: tuple[Path, Path, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    root, _, _ = rig
    topics = tmp_path / "odometer.toml"
    wheels = TOPICS[TOPICS.index("[roles.wheels]") : TOPICS.index("[reference]")]
    odometer = '[roles.wheels]\ntopic = "/odometer"\nmsgtype = "std_msgs/msg/Float64"\nunits = "metres"\n\n'
    topics.write_text(TOPICS.replace(wheels, odometer))
    (result,) = convert(root / "raw", tmp_path / "h5", topics=topics, params=ConvertParams(platform=PLATFORM))
    assert result.status is ConvertStatus.CONVERTED, result.message
    with open_sequence(tmp_path / "h5" / f"{NAME}.h5") as f:
        distance, along = f.read("aligned/wheel_distance"), f.read("aligned/position")[:, 0]
        np.testing.assert_allclose(distance - distance[0], -(along - along[0]), atol=2e-3)
        assert f.read("wheels/position").shape[1] == 1 and np.isnan(f.read("wheels/angular_velocity")).all()
        stamps = f.read("wheels/stamps")
        assert stamps[0] == pytest.approx(1_700_000_000.0) and np.all(np.diff(stamps) > 0)
