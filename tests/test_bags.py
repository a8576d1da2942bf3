"""Synthetic bags open in independent readers, with the real topic layout and embedded types."""

from __future__ import annotations

from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from marslgpr_data.bags import GPR_TRACE_MSGTYPE, BagFormat
from marslgpr_data.checksums import sha256
from marslgpr_data.synth.driver import KIND_EMPTY, KIND_MULTI
from marslgpr_data.topics import load_topics

from .helpers import load_manifest, load_truth

TOPICS = load_topics()
MIN_RATE_HZ = {"gpr": 4.5, "imu": 200.0, "wheels": 20.0, "odom": 20.0}


def _names(world: Path) -> list[str]:
    return [entry["name"] for entry in load_manifest(world)["sequences"]]


def _read_all(path: Path) -> dict[str, list]:
    """Every message of a bag, deserialized by rosbags from the definitions in the bag."""
    messages: dict[str, list] = defaultdict(list)
    with AnyReader([path]) as reader:  # no default typestore: types come from the bag
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            messages[connection.topic].append((timestamp, connection.msgtype, msg))
    return messages


@pytest.fixture(scope="module")
def decoded(world: Path) -> dict[tuple[str, BagFormat], dict[str, list]]:
    return {(name, fmt): _read_all(fmt.bag_path(world / name, name)) for name in _names(world) for fmt in BagFormat}


def test_layout_and_manifest_checksums(world: Path) -> None:
    manifest = load_manifest(world)
    assert manifest["format_version"] == 1
    for entry in manifest["sequences"]:
        name = entry["name"]
        for fmt in BagFormat:
            assert fmt.bag_path(world / name, name).exists()
        assert (world / name / f"{name}_poses.txt").is_file()
        for item in entry["files"]:
            path = world / item["path"]
            assert path.stat().st_size == item["size"]
            assert sha256(path) == item["sha256"]


def test_topics_types_and_rates(world: Path, decoded: dict) -> None:
    for name in _names(world):
        messages = decoded[(name, BagFormat.ROS1)]
        assert set(messages) == {TOPICS.role(r).topic for r in MIN_RATE_HZ}
        for role, min_rate in MIN_RATE_HZ.items():
            spec = TOPICS.role(role)
            stamps = [t for t, msgtype, _ in messages[spec.topic]]
            assert {msgtype for _, msgtype, _ in messages[spec.topic]} == {spec.msgtype}
            rate = (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)
            assert rate >= min_rate, (role, rate)
        gpr_rate = len(messages["/gpr/traces"]) / 40.0
        assert 4.5 < gpr_rate < 5.3


def test_every_gpr_message_deserializes_as_gpr_trace(world: Path, decoded: dict) -> None:
    for (_, fmt), messages in decoded.items():
        gpr = messages[TOPICS.role("gpr").topic]
        assert gpr, fmt
        for _, msgtype, msg in gpr:
            assert msgtype == GPR_TRACE_MSGTYPE
            assert msg.trace.dtype == np.float32
            assert msg.trace.size % 200 == 0


def test_the_three_formats_hold_the_same_data(world: Path, decoded: dict) -> None:
    for name in _names(world):
        reference = decoded[(name, BagFormat.ROS1)]
        for fmt in (BagFormat.ROS2_MCAP, BagFormat.ROS2_SQLITE):
            other = decoded[(name, fmt)]
            assert {t: len(m) for t, m in other.items()} == {t: len(m) for t, m in reference.items()}
            for (t1, _, a), (t2, _, b) in zip(reference["/gpr/traces"], other["/gpr/traces"], strict=True):
                assert t1 == t2
                assert a.header.stamp.sec == b.header.stamp.sec
                assert a.header.stamp.nanosec == b.header.stamp.nanosec
                np.testing.assert_array_equal(a.trace, b.trace)
            imu_a = np.array([m.angular_velocity.z for _, _, m in reference["/zed2i/zed_node/imu/data"]])
            imu_b = np.array([m.angular_velocity.z for _, _, m in other["/zed2i/zed_node/imu/data"]])
            np.testing.assert_array_equal(imu_a, imu_b)


def test_mcap_reader_with_its_ros2_decoder(world: Path, decoded: dict) -> None:
    for name in _names(world):
        bag_dir = BagFormat.ROS2_MCAP.bag_path(world / name, name)
        counts: Counter[str] = Counter()
        with (bag_dir / f"{name}.mcap").open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for schema, channel, _message, ros_msg in reader.iter_decoded_messages():
                counts[channel.topic] += 1
                if channel.topic == "/gpr/traces":
                    assert schema.name == GPR_TRACE_MSGTYPE
                    assert len(ros_msg.trace) % 200 == 0
        expected = {t: len(m) for t, m in decoded[(name, BagFormat.ROS2_MCAP)].items()}
        assert dict(counts) == expected


def test_gpr_stream_matches_the_truth(world: Path, decoded: dict) -> None:
    for name in _names(world):
        truth = load_truth(world, name)
        gpr = decoded[(name, BagFormat.ROS1)]["/gpr/traces"]
        sizes = np.array([m.trace.size // 200 for _, _, m in gpr])
        np.testing.assert_array_equal(sizes, truth["gpr_message_traces"])
        assert (sizes == 0).sum() == (truth["gpr_message_kind"] == KIND_EMPTY).sum()
        assert (sizes > 1).sum() == (truth["gpr_message_kind"] == KIND_MULTI).sum()
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for _, _, m in gpr])
        np.testing.assert_allclose(stamps, truth["gpr_message_stamp"], atol=1e-6)
        assert np.all(np.diff(stamps) > 0)
        log_times = np.array([t for t, _, _ in gpr]) / 1e9
        assert np.all(log_times >= stamps)
        traces = np.concatenate([m.trace.reshape(200, -1).T for _, _, m in gpr if m.trace.size])
        valid = ~truth["gpr_trace_glitch"]
        assert np.abs(traces[valid]).max() < 50.0
        assert np.all(np.abs(traces[~valid]).max(axis=1) > 50.0)


def test_reference_pose_file_is_tum_and_near_the_truth(world: Path) -> None:
    for name in _names(world):
        poses = np.loadtxt(world / name / f"{name}_poses.txt")
        assert poses.shape[1] == 8
        stamps = poses[:, 0]
        assert 4.5 < 1.0 / np.median(np.diff(stamps)) < 5.5
        np.testing.assert_allclose(np.linalg.norm(poses[:, 4:], axis=1), 1.0, atol=1e-5)
        truth = load_truth(world, name)
        x = np.interp(stamps, truth["stamp"], truth["x"])
        y = np.interp(stamps, truth["stamp"], truth["y"])
        error = np.hypot(poses[:, 1] - x, poses[:, 2] - y)
        assert 0.002 < np.sqrt(np.mean(error**2)) < 0.05  # centimetre noise, not none


def test_same_seed_same_data_other_seed_other_data(tmp_path: Path) -> None:
    from marslgpr_data.synth import SynthConfig, synthesize

    runs = {}
    for label, seed in (("a", 11), ("b", 11), ("c", 12)):
        synthesize(tmp_path / label, sequences=1, config=SynthConfig(duration_s=8.0), seed=seed)
        (name,) = [p.name for p in (tmp_path / label).iterdir() if p.is_dir()]
        bag = BagFormat.ROS1.bag_path(tmp_path / label / name, name)
        with AnyReader([bag]) as reader:
            runs[label] = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    assert runs["a"] == runs["b"]
    assert runs["a"] != runs["c"]
