"""Finding sequences and their bags in the layouts users have."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from marslgpr_data.convert.sources import find_sequences
from marslgpr_data.errors import UsageError
from marslgpr_data.topics import load_topics

TOPICS = load_topics()
NAME = "01-12-17-01-44"


def _touch(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"")
    return path


def test_rosbag_reindex_backups_are_not_parts_of_the_sequence(tmp_path: Path) -> None:
    _touch(tmp_path / NAME / "ros1" / f"{NAME}.bag")
    _touch(tmp_path / NAME / "ros1" / f"{NAME}.orig.bag")
    (seq,) = find_sequences(tmp_path, TOPICS)
    assert [p.name for p in seq.sources["ros1"].paths] == [f"{NAME}.bag"]


def test_split_bags_are_read_in_part_order(tmp_path: Path) -> None:
    for i in (10, 2, 0, 1, 11):
        _touch(tmp_path / NAME / f"{NAME}_{i}.bag")
    (seq,) = find_sequences(tmp_path, TOPICS)
    assert [p.name for p in seq.sources["ros1"].paths] == [f"{NAME}_{i}.bag" for i in (0, 1, 2, 10, 11)]


def test_a_stray_bag_beside_the_sequence_bag_is_left_alone(tmp_path: Path) -> None:
    _touch(tmp_path / NAME / f"{NAME}.bag")
    _touch(tmp_path / NAME / "calibration.bag")
    (seq,) = find_sequences(tmp_path, TOPICS)
    assert [p.name for p in seq.sources["ros1"].paths] == [f"{NAME}.bag"]


def test_two_unnamed_bag_sets_are_an_error(tmp_path: Path) -> None:
    _touch(tmp_path / "run" / "a.bag")
    _touch(tmp_path / "run" / "b.bag")
    with pytest.raises(UsageError, match="several ros1 bags"):
        find_sequences(tmp_path, TOPICS)


@pytest.mark.parametrize(
    "layout",
    [
        "{n}/ros1/{n}.bag",  # the synthetic layout
        "raw/{n}/ros1/{n}.bag",  # SRC one level above the sequences
        "ros1/{n}.bag",  # format directory first
        "{n}.bag",  # loose bag
    ],
)
def test_layouts_name_the_sequence_after_its_bag_or_directory(tmp_path: Path, layout: str) -> None:
    _touch(tmp_path / layout.format(n=NAME))
    _touch(tmp_path / layout.format(n="01-13-09-00-00"))
    names = [s.name for s in find_sequences(tmp_path, TOPICS)]
    assert names == [NAME, "01-13-09-00-00"]


def test_src_is_a_format_directory_and_the_pose_file_is_found_above(tmp_path: Path) -> None:
    bag = _touch(tmp_path / NAME / "ros1" / f"{NAME}.bag")
    poses = _touch(tmp_path / NAME / f"{NAME}_poses.txt")
    for src in (bag.parent, bag):
        (seq,) = find_sequences(src, TOPICS)
        assert seq.name == NAME and seq.pose_file == poses


def test_a_pose_file_of_a_sibling_directory_is_never_taken(tmp_path: Path) -> None:
    _touch(tmp_path / "site" / NAME / f"{NAME}.bag")
    _touch(tmp_path / "elsewhere" / f"{NAME}_poses.txt")
    (seq,) = find_sequences(tmp_path / "site", TOPICS)
    assert seq.pose_file is None


def test_a_ros2_bag_directory_and_a_split_standalone_mcap(tmp_path: Path, world: Path) -> None:
    first = sorted(p for p in world.iterdir() if p.is_dir())[0]
    name = first.name
    shutil.copytree(first / "ros2-mcap" / name, tmp_path / "a" / name)
    (tmp_path / "b").mkdir()
    shutil.copy(first / "ros2-mcap" / name / f"{name}.mcap", tmp_path / "b" / f"{name}_0.mcap")
    (seq,) = find_sequences(tmp_path / "a" / name, TOPICS)
    assert seq.pick().format == "ros2-mcap"
    (seq,) = find_sequences(tmp_path / "b", TOPICS)
    assert seq.name == name and seq.pick().format == "mcap"
