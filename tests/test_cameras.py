"""With cameras, the bags carry the ZED image topics at full size and are mostly images."""

from __future__ import annotations

from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader

from marslgpr_data.bags import BagFormat
from marslgpr_data.synth import SynthConfig, synthesize
from marslgpr_data.topics import load_topics


@pytest.fixture(scope="module")
def camera_world(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    root = tmp_path_factory.mktemp("cameras") / "out"
    manifest = synthesize(
        root,
        sequences=1,
        formats=[BagFormat.ROS1, BagFormat.ROS2_MCAP],
        config=SynthConfig(duration_s=3.0, cameras=True),
        seed=2,
    )
    return root, manifest.sequences[0].name


@pytest.mark.parametrize("fmt", [BagFormat.ROS1, BagFormat.ROS2_MCAP])
def test_image_topics_are_full_size_at_5_hz_and_dominate_the_bag(
    camera_world: tuple[Path, str], fmt: BagFormat
) -> None:
    root, name = camera_world
    topics = load_topics()
    expected = {
        topics.role("camera_rgb").topic: ("bgra8", 4),
        topics.role("camera_depth").topic: ("32FC1", 4),
    }
    path = fmt.bag_path(root / name, name)
    image_bytes = 0
    with AnyReader([path]) as reader:
        connections = [c for c in reader.connections if c.topic in expected]
        assert {c.topic for c in connections} == set(expected)
        stamps: dict[str, list[int]] = {t: [] for t in expected}
        for connection, timestamp, raw in reader.messages(connections=connections):
            msg = reader.deserialize(raw, connection.msgtype)
            encoding, depth = expected[connection.topic]
            assert (msg.width, msg.height, msg.encoding) == (1280, 720, encoding)
            assert msg.data.size == 1280 * 720 * depth == msg.step * msg.height
            image_bytes += len(raw)
            stamps[connection.topic].append(timestamp)
    for topic_stamps in stamps.values():
        assert 13 <= len(topic_stamps) <= 15  # 5 Hz over 3 s
    bag_bytes = sum(p.stat().st_size for p in ([path] if path.is_file() else path.iterdir()))
    assert image_bytes / bag_bytes > 0.95
