"""``synth --format cmu-gpr``: the synthetic world as CMU-GPR CSV files (and their zip), holding
the same data as the ROS bags of the same run, read back through the CMU-GPR reader."""

from __future__ import annotations

import hashlib
import json
import zipfile
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest

from marslgpr_data.bags import BagFormat
from marslgpr_data.bags.cmu_gpr import find_cmu_gpr, read_cmu_gpr
from marslgpr_data.bags.reader import BagReader
from marslgpr_data.cli import main
from marslgpr_data.errors import ParameterError
from marslgpr_data.synth import CsvFormat, DriverQuirks, SynthConfig, parse_formats, synthesize
from marslgpr_data.synth.cmu import trace_stamps_ns, wheel_distance
from marslgpr_data.synth.generate import CMU_GPR_BYTES_PER_S
from marslgpr_data.topics import load_topics

CSV_NAMES = ("gpr_meas.csv", "imu_meas.csv", "we_odom_meas.csv", "ts_meas.csv")
PERIOD_NS = 200_000_000
DURATION_S = 25.0


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """One 25 s sequence as a ROS1 bag and as CMU-GPR files, from one simulation; the driver's
    empty and multi-trace messages made common so that splitting is exercised."""
    out = tmp_path_factory.mktemp("cmu") / "out"
    progress: dict[str, int] = {"total": 0, "told": 0}

    def on_sequence(plan: object, total: int):  # type: ignore[no-untyped-def]
        progress["total"] += total

        def told(n: int) -> None:
            progress["told"] += n

        return told

    config = SynthConfig(duration_s=DURATION_S, quirks=DriverQuirks(empty_rate=0.05, multi_rate=0.15))
    manifest = synthesize(
        out, sequences=1, sites=["wash"], formats="ros1,cmu-gpr", config=config, seed=11, on_sequence=on_sequence
    )
    (entry,) = manifest.sequences
    return {"out": out, "name": entry.name, "entry": entry, "progress": progress}


def _ns(text: str) -> int:
    """``1704908044.003264863`` as integer nanoseconds, exactly."""
    seconds, fraction = text.split(".")
    assert len(fraction) == 9
    return int(seconds) * 1_000_000_000 + int(fraction)


def _column(path: Path, index: int = 0) -> list[str]:
    return [line.split(",")[index] for line in path.read_text().splitlines()[1:]]


def _header_ns(msg: object) -> int:
    stamp = msg.header.stamp  # type: ignore[attr-defined]
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _bag(run: dict) -> dict[str, list]:
    topics = load_topics()
    roles = {topics.role(r).topic: r for r in ("gpr", "imu", "wheels")}
    out: dict[str, list] = {r: [] for r in roles.values()}
    name = run["name"]
    with BagReader([run["out"] / name / "ros1" / f"{name}.bag"]) as reader:
        for topic, _, msg in reader.messages(list(roles)):
            out[roles[topic]].append(msg)
    return out


@pytest.fixture(scope="module")
def bag(run: dict) -> dict[str, list]:
    return _bag(run)


@pytest.fixture(scope="module")
def log(run: dict):  # type: ignore[no-untyped-def]
    folder = find_cmu_gpr(run["out"] / run["name"] / "cmu-gpr")
    assert folder is not None and folder.streams == ("gpr", "imu", "wheels", "total_station")
    return read_cmu_gpr(folder)


def _converter_stamps_ns(messages: list) -> tuple[list[int], list[np.ndarray]]:
    """The converter's rule, written out trace by trace: messages in stamp order; a message of
    n traces is stamped at its last one, trace j (``data[j::n]``) at ``stamp - (n - 1 - j) *
    period``, never before the trace before it."""
    stamps, traces, previous = [], [], None
    for msg in sorted(messages, key=_header_ns):
        data = np.asarray(msg.trace)
        n = data.size // 200
        for j in range(n):
            t = _header_ns(msg) - (n - 1 - j) * PERIOD_NS
            t = t if previous is None else max(t, previous)
            stamps.append(t)
            traces.append(data[j::n])
            previous = t
    return stamps, traces


def test_gpr_rows_are_the_bags_traces_split_and_quantised(run: dict, bag: dict[str, list], log) -> None:  # type: ignore[no-untyped-def]
    sizes = [np.asarray(m.trace).size // 200 for m in bag["gpr"]]
    assert 0 in sizes and max(sizes) > 1, "the fixture should carry empty and multi-trace messages"
    stamps, traces = _converter_stamps_ns(bag["gpr"])
    csv = run["out"] / run["name"] / "cmu-gpr" / "gpr_meas.csv"
    texts = _column(csv)
    assert [_ns(t) for t in texts] == stamps  # to the nanosecond
    np.testing.assert_array_equal(log.gpr_stamps, [float(t) for t in texts])  # the reader parses them exactly
    mv = np.array(traces, dtype=np.float64)
    assert log.gpr_counts.shape == mv.shape == (len(stamps), 200)
    ideal = np.clip(mv / 50.0 * 32767.0, -32767, 32767)
    assert np.abs(log.gpr_counts - ideal).max() <= 0.5
    assert (np.abs(mv) > 50).any() and (np.abs(log.gpr_counts) <= 32767).all()  # glitches clip at full scale


def test_gpr_stamps_agree_with_the_converters_split(bag: dict[str, list], log) -> None:  # type: ignore[no-untyped-def]
    """The converter's own ``split_messages`` on the bag's messages (float seconds) gives the same stamps."""
    from marslgpr_data.convert.gpr import split_messages

    ordered = sorted(bag["gpr"], key=_header_ns)
    seconds = np.array([_header_ns(m) / 1e9 for m in ordered])
    stamps, traces, *_ = split_messages(seconds, [np.asarray(m.trace) for m in ordered], load_topics().gpr)
    np.testing.assert_allclose(log.gpr_stamps, stamps, rtol=0, atol=1e-6)
    np.testing.assert_allclose(log.gpr_counts / 32767 * 50, np.clip(traces, -50, 50), rtol=0, atol=50 / 32767)


def test_trace_stamps_hold_rather_than_go_back() -> None:
    """Messages (out of order) at 1.0 s (one trace) and 1.1 s (three traces, a backlog): the backlog's
    first two would precede the trace before them, so they are held at its stamp."""
    message_ns = np.array([1_100_000_000, 1_000_000_000, 1_300_000_000])
    offsets = np.array([0, 3, 4, 4])  # the third message is empty
    stamps, rows = trace_stamps_ns(message_ns, offsets, PERIOD_NS)
    assert stamps.tolist() == [1_000_000_000, 1_000_000_000, 1_000_000_000, 1_100_000_000]
    assert rows.tolist() == [3, 0, 1, 2]


def test_wheel_distance_is_relative_to_the_first_sample_and_averages_the_sides() -> None:
    angles = np.array([[1.0, 3.0, 2.0, 2.0], [2.0, 4.0, 2.0, 4.0], [1.0, 3.0, 0.0, 0.0]])  # fl rl fr rr
    np.testing.assert_allclose(wheel_distance(angles, 0.5), [0.0, 0.5 * (1 + 1) / 2, 0.5 * (0 - 2) / 2])


def test_imu_rows_are_every_imu_message(run: dict, bag: dict[str, list], log) -> None:  # type: ignore[no-untyped-def]
    msgs = sorted(bag["imu"], key=_header_ns)
    texts = _column(run["out"] / run["name"] / "cmu-gpr" / "imu_meas.csv")
    assert sorted(_ns(t) for t in texts) == [_header_ns(m) for m in msgs]
    assert len({_header_ns(m) for m in msgs}) < len(msgs), "the bag's duplicated IMU messages are rows too"
    order = np.argsort(log.imu.stamps, kind="stable")
    v = lambda m, f: [getattr(getattr(m, f), a) for a in ("x", "y", "z")]  # noqa: E731
    np.testing.assert_array_equal(log.imu.accel[order], [v(m, "linear_acceleration") for m in msgs])
    np.testing.assert_array_equal(log.imu.gyro[order], [v(m, "angular_velocity") for m in msgs])
    quaternions = [[m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w] for m in msgs]
    np.testing.assert_array_equal(log.imu.orientation[order], quaternions)
    first = (run["out"] / run["name"] / "cmu-gpr" / "imu_meas.csv").read_text().splitlines()[1].split(",")
    assert float(first[7]) == log.imu.orientation[0, 3]  # the file has w first


def test_wheel_rows_are_the_encoders_distance(run: dict, bag: dict[str, list], log) -> None:  # type: ignore[no-untyped-def]
    topics = load_topics()
    msgs = sorted(bag["wheels"], key=_header_ns)
    texts = _column(run["out"] / run["name"] / "cmu-gpr" / "we_odom_meas.csv")
    assert [_ns(t) for t in texts] == [_header_ns(m) for m in msgs]
    radius = SynthConfig().platform.wheel_radius

    def side(msg: object, joints: tuple[str, ...]) -> float:
        names = list(msg.name)  # type: ignore[attr-defined]
        return float(np.mean([msg.position[names.index(j)] for j in joints])) * radius  # type: ignore[attr-defined]

    left = np.array([side(m, topics.wheels.left) for m in msgs])
    right = np.array([side(m, topics.wheels.right) for m in msgs])
    distance = ((left - left[0]) + (right - right[0])) / 2
    assert distance[-1] > 0.5, "the rover should have driven"
    np.testing.assert_allclose(log.wheels.distance, distance, rtol=0, atol=1e-12)
    assert log.wheels.distance[0] == 0.0


def test_total_station_rows_are_the_reference_poses(run: dict, log) -> None:  # type: ignore[no-untyped-def]
    seq_dir = run["out"] / run["name"]
    poses = [line.split() for line in (seq_dir / f"{run['name']}_poses.txt").read_text().splitlines()[2:]]
    rows = [line.split(",") for line in (seq_dir / "cmu-gpr" / "ts_meas.csv").read_text().splitlines()[1:]]
    assert rows == [p[:4] for p in poses]  # the same stamps and positions, character for character
    table = np.array(poses, dtype=np.float64)
    np.testing.assert_array_equal(log.total_station.stamps, table[:, 0])
    np.testing.assert_array_equal(log.total_station.position, table[:, 1:4])


def test_the_zip_holds_the_folders_files(run: dict, log) -> None:  # type: ignore[no-untyped-def]
    seq_dir = run["out"] / run["name"]
    archive = seq_dir / f"{run['name']}-cmu-gpr.zip"
    inner = f"{run['name']}-cmu-gpr"
    start = datetime.fromisoformat(run["entry"].info["synthetic"]["start_time"]).astimezone(UTC)
    start = start.replace(second=start.second - start.second % 2)  # zip times have a 2 s resolution
    with zipfile.ZipFile(archive) as z:
        assert z.namelist() == [f"{inner}/{n}" for n in CSV_NAMES]
        for name in CSV_NAMES:
            assert z.read(f"{inner}/{name}") == (seq_dir / "cmu-gpr" / name).read_bytes()
            assert z.getinfo(f"{inner}/{name}").date_time == start.timetuple()[:6]  # not the clock: reproducible
    folder = find_cmu_gpr(archive)
    assert folder is not None and folder.is_zip and folder.inner == inner
    zipped = read_cmu_gpr(folder)
    np.testing.assert_array_equal(zipped.gpr_counts, log.gpr_counts)
    np.testing.assert_array_equal(zipped.imu.orientation, log.imu.orientation)


def test_the_manifest_lists_every_file_with_its_sha256(run: dict, log) -> None:  # type: ignore[no-untyped-def]
    out, name = run["out"], run["name"]
    listed = {f["path"]: f for s in json.loads((out / "manifest.json").read_text())["sequences"] for f in s["files"]}
    on_disk = {p.relative_to(out).as_posix(): p for p in out.rglob("*") if p.is_file() and p.name != "manifest.json"}
    assert set(listed) == set(on_disk)
    for path, entry in listed.items():
        data = on_disk[path].read_bytes()
        assert (entry["size"], entry["sha256"]) == (len(data), hashlib.sha256(data).hexdigest())
    kinds = {path: entry["kind"] for path, entry in listed.items()}
    assert {kinds[f"{name}/cmu-gpr/{n}"] for n in CSV_NAMES} == {"other"}
    assert kinds[f"{name}/{name}-cmu-gpr.zip"] == "archive"
    assert kinds[f"{name}/ros1/{name}.bag"] == "bag"
    synthetic = run["entry"].info["synthetic"]
    assert synthetic["formats"] == ["ros1", "cmu-gpr"]
    rows = synthetic["cmu_gpr_rows"]
    assert rows["gpr"] == log.gpr_counts.shape[0] and rows["imu"] == log.imu.stamps.size
    assert rows["wheels"] == log.wheels.stamps.size and rows["total_station"] == log.total_station.stamps.size


def test_progress_counts_the_rows_too(run: dict) -> None:
    counts = run["entry"].info["synthetic"]
    messages = sum(counts["message_counts"].values())
    assert run["progress"]["total"] == run["progress"]["told"] == messages + sum(counts["cmu_gpr_rows"].values())


def test_the_size_estimate_covers_the_files(run: dict) -> None:
    seq_dir = run["out"] / run["name"]
    written = sum(p.stat().st_size for p in [*(seq_dir / "cmu-gpr").iterdir(), seq_dir / f"{run['name']}-cmu-gpr.zip"])
    assert written <= CMU_GPR_BYTES_PER_S * DURATION_S


def test_the_cli_writes_bags_and_csv_from_one_simulation(tmp_path: Path) -> None:
    out = tmp_path / "out"
    argv = ["synth", str(out), "-n", "1", "--duration", "5", "--sites", "sand", "-q"]
    assert main([*argv, "--format", "ros1,cmu-gpr", "--format", "ros2-mcap"]) == 0
    (seq,) = [p for p in out.iterdir() if p.is_dir()]
    assert {p.name for p in seq.iterdir()} == {
        "ros1",
        "ros2-mcap",
        "cmu-gpr",
        f"{seq.name}-cmu-gpr.zip",
        f"{seq.name}_poses.txt",
        f"{seq.name}_truth.npz",
    }
    run = {"out": out, "name": seq.name}
    imu = sorted(_header_ns(m) for m in _bag(run)["imu"])
    assert sorted(_ns(t) for t in _column(seq / "cmu-gpr" / "imu_meas.csv")) == imu
    with np.load(seq / f"{seq.name}_truth.npz") as truth:
        assert len(_column(seq / "cmu-gpr" / "gpr_meas.csv")) == truth["gpr_trace_time"].size
    synthetic = json.loads((out / "manifest.json").read_text())["sequences"][0]["synthetic"]
    assert synthetic["formats"] == ["ros1", "cmu-gpr", "ros2-mcap"]


def test_cmu_gpr_alone_is_the_same_bytes_for_the_same_seed_and_gets_no_images(tmp_path: Path) -> None:
    digests = []
    for label in ("a", "b"):
        out = tmp_path / label
        argv = ["synth", str(out), "-n", "1", "--duration", "5", "--format", "cmu-gpr", "--cameras", "-q"]
        assert main(argv) == 0
        entry = json.loads((out / "manifest.json").read_text())["sequences"][0]
        assert entry["synthetic"]["cameras"] is False
        paths = [f["path"] for f in entry["files"]]
        assert not [p for p in paths if "ros" in p or p.endswith(".png")]
        assert sum(p.endswith("-cmu-gpr.zip") for p in paths) == 1
        digests.append([(f["path"], f["sha256"]) for f in entry["files"]])
    assert digests[0] == digests[1]


@pytest.mark.parametrize("value", ["cmu", "ros1,cmu", "ros1,", "csv"])
def test_a_bad_format_name_is_a_one_line_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str
) -> None:
    out = tmp_path / "out"
    assert main(["synth", str(out), "--format", value]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("error: Invalid value for '--format': "), err
    assert "cmu-gpr" in err  # the choices are named
    assert not out.exists()
    with pytest.raises(ParameterError, match=r"^formats "):
        synthesize(out, formats=[value])
    assert not out.exists()


def test_format_names() -> None:
    assert parse_formats("all") == list(BagFormat)  # the bags only, as before there was a CSV layout
    assert parse_formats(["ros1, cmu-gpr", "ros1"]) == [BagFormat.ROS1, CsvFormat.CMU_GPR]
    expected = [CsvFormat.CMU_GPR, BagFormat.ROS2_SQLITE, BagFormat.ROS1, BagFormat.ROS2_MCAP]
    assert parse_formats([CsvFormat.CMU_GPR, BagFormat.ROS2_SQLITE, "all"]) == expected
    with pytest.raises(ParameterError, match="must name at least one format"):
        parse_formats([])
