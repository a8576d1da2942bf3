"""``bags.bulk``: the layout worked out from one message reads every field of the others as the
typestore's deserializer does, in ROS1 and CDR, and messages of another layout are left over."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from marslgpr_data.bags import bulk
from marslgpr_data.bags.types import GPR_TRACE_MSGTYPE, serialize, typestore

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


def _header(store, sec: int, nanosec: int, frame: str):  # type: ignore[no-untyped-def]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    if "seq" in Header.__dataclass_fields__:
        return Header(seq=0, stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)
    return Header(stamp=Time(sec=sec, nanosec=nanosec), frame_id=frame)


def _joint_state(store, stamp: tuple[int, int], names: list[str], position: list[float]):  # type: ignore[no-untyped-def]
    JointState = store.types["sensor_msgs/msg/JointState"]
    return JointState(
        header=_header(store, *stamp, "base"),
        name=names,
        position=np.array(position, dtype=np.float64),
        velocity=np.zeros(len(names)),
        effort=np.zeros(0),
    )


@settings(max_examples=40, deadline=None)
@given(
    st.sampled_from([1, 2]),
    st.lists(st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999)), min_size=2, max_size=6),
    st.lists(st.text("abcdefgh_", min_size=1, max_size=12), min_size=1, max_size=5, unique=True),
    st.data(),
)
def test_joint_states_decode_in_bulk_as_one_by_one(version, stamps, names, data) -> None:  # type: ignore[no-untyped-def]
    store = typestore(version)
    msgtype = "sensor_msgs/msg/JointState"
    positions = [data.draw(st.lists(finite, min_size=len(names), max_size=len(names))) for _ in stamps]
    raws = [
        bytes(serialize(_joint_state(store, s, names, p), msgtype, version))
        for s, p in zip(stamps, positions, strict=True)
    ]
    (group,), rest = bulk.groups(store, msgtype, raws, version == 2)
    assert rest == [] and list(group.indexes) == list(range(len(raws)))
    assert [group.layout.strings[f"name[{i}]"].decode() for i in range(len(names))] == names
    np.testing.assert_array_equal(group.column("position").reshape(len(raws), -1), np.array(positions))
    assert list(group.column("header.stamp.sec")) == [s for s, _ in stamps]
    assert list(group.column("header.stamp.nanosec")) == [n for _, n in stamps]


@settings(max_examples=30, deadline=None)
@given(
    st.sampled_from([1, 2]),
    st.lists(st.lists(st.floats(width=32, allow_nan=False), min_size=3, max_size=3), min_size=2, max_size=5),
    st.lists(st.floats(width=32, allow_nan=False), min_size=5, max_size=5),
)
def test_another_layout_is_left_over(version, traces, odd) -> None:  # type: ignore[no-untyped-def]
    """GPR traces of 3 samples go in bulk; one of 5 samples, alone in its layout, is left over."""
    store = typestore(version)
    Trace = store.types[GPR_TRACE_MSGTYPE]

    def raw(samples: list[float], frame: str = "gpr_link") -> bytes:
        msg = Trace(header=_header(store, 5, 6, frame), trace=np.array(samples, dtype=np.float32))
        return bytes(serialize(msg, GPR_TRACE_MSGTYPE, version))

    raws = [raw(t) for t in traces] + [raw(odd)]
    (group,), rest = bulk.groups(store, GPR_TRACE_MSGTYPE, raws, version == 2)
    assert rest == [len(traces)]
    np.testing.assert_array_equal(group.column("trace"), np.array(traces, dtype=np.float32))
    assert group.column("trace").dtype == np.float32


def test_same_size_other_frame_is_left_over() -> None:
    """Equal lengths are not enough: a different frame id (same length) is another structure."""
    store = typestore(1)
    Trace = store.types[GPR_TRACE_MSGTYPE]
    raws = [
        bytes(serialize(Trace(header=_header(store, 1, 2, f), trace=np.ones(4, np.float32)), GPR_TRACE_MSGTYPE, 1))
        for f in ("aaaa", "aaaa", "bbbb")
    ]
    (group,), rest = bulk.groups(store, GPR_TRACE_MSGTYPE, raws, False)
    assert list(group.indexes) == [0, 1] and rest == [2]


def test_a_message_that_does_not_parse_has_no_layout() -> None:
    store = typestore(2)
    assert bulk.layout(store, "sensor_msgs/msg/Imu", b"\x00\x01\x00\x00" + b"\x05" * 10, True) is None
    assert bulk.layout(store, "no_such/msg/Type", b"\x00" * 64, False) is None


def test_byte_is_signed_as_rosbags_reads_it() -> None:
    store = typestore(1)
    Byte = store.types["std_msgs/msg/Byte"]
    raws = [bytes(serialize(Byte(data=v), "std_msgs/msg/Byte", 1)) for v in (-1, 5, -128)]
    (group,), rest = bulk.groups(store, "std_msgs/msg/Byte", raws, False)
    assert rest == [] and list(group.column("data")) == [
        store.deserialize_ros1(r, "std_msgs/msg/Byte").data for r in raws
    ]
    assert list(group.column("data")) == [-1, 5, -128]
