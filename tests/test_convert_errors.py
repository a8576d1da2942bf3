"""Bad input gets one clear error naming the file, loses nothing, and spares the other sequences."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from marslgpr_data.cli import main
from marslgpr_data.convert import convert
from marslgpr_data.convert.run import LOCK_NAME
from marslgpr_data.h5 import open_sequence
from marslgpr_data.synth import SynthConfig, synthesize

from .helpers import load_manifest, rewrite_ros1, unindex_ros1


@pytest.fixture(scope="module")
def pristine(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("pristine") / "raw"
    synthesize(root, sequences=2, sites=["wash"], config=SynthConfig(duration_s=20.0), seed=21)
    return root


@pytest.fixture
def raw(pristine: Path, tmp_path: Path) -> tuple[Path, str, str]:
    """A fresh copy of two ROS1 sequences: (root, first name, second name)."""
    root = tmp_path / "raw"
    shutil.copytree(pristine, root)
    first, second = (e["name"] for e in load_manifest(root)["sequences"])
    return root, first, second


def _bag(root: Path, name: str) -> Path:
    return root / name / "ros1" / f"{name}.bag"


def _run(root: Path, dest: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    code = main(["convert", str(root), str(dest)])
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error: ")]
    return code, errors


def _only_second_written(dest: Path, first: str, second: str) -> None:
    assert not (dest / f"{first}.h5").exists() and not (dest / f"{first}.h5.sha256").exists()
    assert (dest / f"{second}.h5").is_file() and (dest / f"{second}.h5.sha256").is_file()
    left = [p for p in dest.iterdir() if p.name.startswith(".") and p.name != LOCK_NAME]
    assert not left, "no temporary file may remain"


@pytest.mark.parametrize(
    ("damage", "expected"),
    [
        ("truncate", "truncated or corrupt"),
        ("unindex", "not indexed"),
        ("scribble", "truncated or corrupt"),
    ],
)
def test_damaged_bags(
    raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str], damage: str, expected: str
) -> None:
    root, first, second = raw
    bag = _bag(root, first)
    data = bytearray(bag.read_bytes())
    if damage == "truncate":
        bag.write_bytes(bytes(data[: len(data) * 6 // 10]))
    elif damage == "unindex":
        unindex_ros1(bag)
    else:
        rng = np.random.default_rng(0)
        middle = len(data) // 2
        data[middle : middle + 4096] = rng.integers(0, 256, 4096, dtype=np.uint8).tobytes()
        bag.write_bytes(bytes(data))
    code, errors = _run(root, tmp_path / "h5", capsys)
    assert code == 1
    assert len(errors) == 1 and str(bag) in errors[0] and expected in errors[0], errors
    _only_second_written(tmp_path / "h5", first, second)


def test_bag_without_gpr_messages(
    raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, first, second = raw
    bag = _bag(root, first)
    rewrite_ros1(bag, tmp_path / "x.bag", lambda topic, msg: None if topic == "/gpr/traces" else msg)
    shutil.move(tmp_path / "x.bag", bag)
    code, errors = _run(root, tmp_path / "h5", capsys)
    assert code == 1 and len(errors) == 1
    assert str(bag) in errors[0] and "no GPR messages on /gpr/traces" in errors[0]
    _only_second_written(tmp_path / "h5", first, second)


def test_pose_file_with_a_garbage_line(
    raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, first, second = raw
    poses = root / first / f"{first}_poses.txt"
    lines = poses.read_text().splitlines()
    lines.insert(10, "1704908050.2 0.1 oops 0 0 0 0 1")
    poses.write_text("\n".join(lines) + "\n")
    code, errors = _run(root, tmp_path / "h5", capsys)
    assert code == 1 and len(errors) == 1
    assert f"{poses}:11:" in errors[0] and "fix or remove" in errors[0]
    _only_second_written(tmp_path / "h5", first, second)


def test_pose_file_that_does_not_overlap_the_bag(
    raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, first, second = raw
    poses = root / first / f"{first}_poses.txt"
    table = np.loadtxt(poses)
    table[:, 0] += 86_400.0  # the next day
    np.savetxt(poses, table, fmt="%.9f")
    code, errors = _run(root, tmp_path / "h5", capsys)
    assert code == 1 and len(errors) == 1
    assert str(poses) in errors[0] and "do not overlap" in errors[0]
    _only_second_written(tmp_path / "h5", first, second)


@pytest.mark.parametrize(
    ("keep", "expected"),
    [("one", "one reference pose ("), ("same stamp", "reference poses, all at the same stamp")],
)
def test_a_pose_file_without_two_distinct_stamps_says_so(
    raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str], keep: str, expected: str
) -> None:
    """Used to say the poses "do not overlap the GPR data", which sent users looking elsewhere."""
    root, first, second = raw
    poses = root / first / f"{first}_poses.txt"
    table = np.loadtxt(poses)
    middle = table[len(table) // 2]
    table = middle[None, :] if keep == "one" else np.repeat(middle[None, :], 5, axis=0)
    np.savetxt(poses, table, fmt="%.9f")
    code, errors = _run(root, tmp_path / "h5", capsys)
    assert code == 1 and len(errors) == 1
    assert str(poses) in errors[0] and expected in errors[0] and "two or more distinct times" in errors[0], errors
    _only_second_written(tmp_path / "h5", first, second)


def test_a_repeated_reference_stamp_with_another_pose_is_a_warning(raw: tuple[Path, str, str], tmp_path: Path) -> None:
    root, first, _ = raw
    poses = root / first / f"{first}_poses.txt"
    table = np.loadtxt(poses)
    repeats = table[10:13].copy()
    repeats[:, 1] += 0.5  # the same stamps, half a metre elsewhere
    same = table[20:22].copy()  # the same stamps and poses: a harmless repeat, no warning
    np.savetxt(poses, np.vstack([table, repeats, same]), fmt="%.9f")
    (result,) = convert(root, tmp_path / "h5", sequences=[first])
    assert result.status == "converted"
    assert result.counts["reference_duplicates"] == 5 and result.counts["reference_conflicting_duplicates"] == 3
    assert "3 reference stamps repeated with a different pose (the first pose of each stamp kept)" in result.warnings
    with open_sequence(result.output) as f:
        np.testing.assert_array_equal(f.read("reference/position"), table[:, 1:4])


def _stamp(seconds: float, like: object) -> object:
    sec = int(seconds)
    return dataclasses.replace(like, sec=sec, nanosec=round((seconds - sec) * 1e9))


def test_non_monotonic_stamps_are_sorted_counted_and_warned(
    raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, first, _ = raw
    bag = _bag(root, first)
    seen = {"n": 0}

    def swap_some(topic: str, msg: object) -> object:
        if topic != "/gpr/traces":
            return msg
        seen["n"] += 1
        if seen["n"] in (20, 40, 60):  # three stamps pushed back before their predecessor
            stamp = msg.header.stamp
            earlier = _stamp(stamp.sec + stamp.nanosec * 1e-9 - 0.3, stamp)
            return dataclasses.replace(msg, header=dataclasses.replace(msg.header, stamp=earlier))
        return msg

    rewrite_ros1(bag, tmp_path / "x.bag", swap_some)
    shutil.move(tmp_path / "x.bag", bag)
    (result, _) = convert(root, tmp_path / "h5")
    assert result.status == "converted"
    assert result.counts["gpr_out_of_order"] == 3
    assert any("gpr stamps out of order" in w for w in result.warnings)
    with open_sequence(result.output) as f:
        assert np.all(np.diff(f.read("gpr/messages/stamps")) >= 0)
        assert np.all(np.diff(f.read("gpr/stamps")) > 0)


def test_wrong_length_traces_are_dropped_and_counted(raw: tuple[Path, str, str], tmp_path: Path) -> None:
    root, first, _ = raw
    bag = _bag(root, first)
    seen = {"n": 0}

    def shorten(topic: str, msg: object) -> object:
        if topic == "/gpr/traces":
            seen["n"] += 1
            if seen["n"] % 10 == 0 and msg.trace.size:
                return dataclasses.replace(msg, trace=msg.trace[:150].copy())
        return msg

    rewrite_ros1(bag, tmp_path / "x.bag", shorten)
    shutil.move(tmp_path / "x.bag", bag)
    (result, _) = convert(root, tmp_path / "h5")
    assert result.status == "converted"
    assert result.counts["gpr_wrong_length_messages"] == seen["n"] // 10
    assert any("wrong length" in w for w in result.warnings)


def test_unwritable_destination(raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root, _, _ = raw
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    code, errors = _run(root, blocker / "h5", capsys)
    assert code == 2 and len(errors) == 1
    assert str(blocker / "h5") in errors[0] and "cannot write" in errors[0]


def test_missing_role_topic_via_topics_file(
    raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, first, _ = raw
    from marslgpr_data.topics import default_topics_path

    custom = tmp_path / "topics.toml"
    custom.write_text(default_topics_path().read_text().replace('"/gpr/traces"', '"/noggin/trace"'))
    code = main(["convert", str(root), str(tmp_path / "h5"), "--topics", str(custom), "--sequences", first])
    err = capsys.readouterr().err
    assert code == 1 and "/noggin/trace" in err and "role 'gpr'" in err
    assert "/gpr/traces" in err and "/zed2i/zed_node/imu/data" in err  # the topics the bag has


def test_an_unexpected_failure_fails_one_sequence_not_the_run(
    raw: tuple[Path, str, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import marslgpr_data.convert.sequence as sequence

    root, first, _ = raw
    real = sequence.convert_sequence

    def flaky(job, progress=None):  # type: ignore[no-untyped-def]
        if job.name == first:
            raise RuntimeError("a bug the checks did not foresee")
        return real(job, progress)

    monkeypatch.setattr(sequence, "convert_sequence", flaky)
    results = convert(root, tmp_path / "h5")
    assert [r.status for r in results] == ["failed", "converted"]
    assert "unexpected RuntimeError" in results[0].message and str(_bag(root, first)) in results[0].message


def test_joint_states_without_positions(raw: tuple[Path, str, str], tmp_path: Path) -> None:
    root, first, _ = raw
    bag = _bag(root, first)
    rewrite_ros1(
        bag,
        tmp_path / "x.bag",
        lambda t, m: dataclasses.replace(m, position=m.position[:0]) if t == "/joint_states" else m,
    )
    shutil.move(tmp_path / "x.bag", bag)
    (result, _) = convert(root, tmp_path / "h5")
    assert result.status == "failed" and "4 joints but has 0 positions" in result.message


def test_a_changed_topic_file_is_not_skipped(raw: tuple[Path, str, str], tmp_path: Path) -> None:
    from marslgpr_data.topics import default_topics_path

    root, first, _ = raw
    assert [r.status for r in convert(root, tmp_path / "h5", sequences=[first])] == ["converted"]
    ticks = tmp_path / "ticks.toml"
    ticks.write_text(default_topics_path().read_text().replace('units = "radians"', 'units = "ticks"'))
    assert [r.status for r in convert(root, tmp_path / "h5", sequences=[first], topics=ticks)] == ["converted"]
    assert [r.status for r in convert(root, tmp_path / "h5", sequences=[first], topics=ticks)] == ["skipped"]
    # Asking for every source's sha256 makes the file again; a file that has them serves a run without.
    assert [r.status for r in convert(root, tmp_path / "h5", sequences=[first], topics=ticks, checksums=True)] == [
        "converted"
    ]
    assert [r.status for r in convert(root, tmp_path / "h5", sequences=[first], topics=ticks)] == ["skipped"]


def test_a_reference_topic_shared_with_a_role_feeds_both(raw: tuple[Path, str, str], tmp_path: Path) -> None:
    from marslgpr_data.topics import default_topics_path

    root, first, _ = raw
    custom = tmp_path / "ref.toml"
    custom.write_text(
        default_topics_path()
        .read_text()
        .replace("[reference]", '[reference]\ntopic = "/husky_velocity_controller/odom"')
    )
    (result,) = convert(root, tmp_path / "h5", sequences=[first], topics=custom)
    assert result.status == "converted", result.message
    assert result.counts["odom_messages"] > 0 and result.counts["reference_poses"] == result.counts["odom_messages"]


def test_no_checksums_outputs_validate_with_checksums_and_empty_sidecars_are_invalid(
    raw: tuple[Path, str, str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    root, first, _ = raw
    dest = tmp_path / "h5"
    assert main(["convert", str(root), str(dest), "--no-checksums", "--sequences", first]) == 0
    assert main(["validate", str(dest), "--checksums"]) == 0
    (dest / f"{first}.h5.sha256").write_text("")
    capsys.readouterr()
    assert main(["validate", str(dest)]) == 1
    assert "empty or unreadable" in capsys.readouterr().out
    (result,) = convert(root, dest, sequences=[first], checksums=False)
    assert result.status == "converted"  # an unfinished-looking output is redone, not skipped


def test_bad_scheduler_address_and_absurd_stack(raw: tuple[Path, str, str], tmp_path: Path) -> None:
    from marslgpr_data.errors import ParameterError

    root, _, _ = raw
    pytest.importorskip("distributed")
    with pytest.raises(ParameterError, match="scheduler must be an address like tcp://HOST:PORT, not 'notaurl'"):
        convert(root, tmp_path / "h5", scheduler="notaurl", scheduler_timeout_s=1.0)
    assert main(["convert", str(root), str(tmp_path / "h5"), "--stack", "300"]) == 2
